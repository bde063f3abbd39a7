//! The arithmetic every network shares: the [`Real`] number types, one dilated convolution
//! ([`Conv`]) with its exact backward pass, the loss head and the softmax. `dtfcn` (the tuned
//! DT-FCN), `graph` (the benchmark networks) and `lstm` build on it.

use super::arch::LayerShape;
use super::ModelError;
use motionlake_random::SplitMix64;

/// Floating-point types the network runs in.
pub trait Real:
    Copy
    + Default
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::MulAssign
    + 'static
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// Conversion from `f64` (rounding for `f32`).
    fn from_f64(v: f64) -> Self;
    /// Conversion to `f64`.
    fn to_f64(self) -> f64;
    /// `e^self`.
    fn exp(self) -> Self;
    /// Hyperbolic tangent.
    fn tanh(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// `C ← α·A·B + β·C` with arbitrary row/column strides (`matrixmultiply`'s contract).
    ///
    /// # Safety
    /// The pointers must address `m×k`, `k×n` and `m×n` matrices with the given strides, and
    /// `c` must not overlap `a` or `b`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    );
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    const ONE: f32 = 1.0;
    fn from_f64(v: f64) -> f32 {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    fn exp(self) -> f32 {
        f32::exp(self)
    }
    fn tanh(self) -> f32 {
        f32::tanh(self)
    }
    fn sqrt(self) -> f32 {
        f32::sqrt(self)
    }
    unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: f32,
        a: *const f32,
        rsa: isize,
        csa: isize,
        b: *const f32,
        rsb: isize,
        csb: isize,
        beta: f32,
        c: *mut f32,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded contract.
        unsafe { matrixmultiply::sgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
    }
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    const ONE: f64 = 1.0;
    fn from_f64(v: f64) -> f64 {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn exp(self) -> f64 {
        f64::exp(self)
    }
    fn tanh(self) -> f64 {
        f64::tanh(self)
    }
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    unsafe fn gemm(
        m: usize,
        k: usize,
        n: usize,
        alpha: f64,
        a: *const f64,
        rsa: isize,
        csa: isize,
        b: *const f64,
        rsb: isize,
        csb: isize,
        beta: f64,
        c: *mut f64,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded contract.
        unsafe { matrixmultiply::dgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc) }
    }
}

/// One convolution's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Conv<R> {
    /// Shape.
    pub shape: LayerShape,
    /// Weights, tap-major: `weight[(j · outputs + o) · inputs + i]`.
    pub weight: Vec<R>,
    /// One bias per output channel.
    pub bias: Vec<R>,
}

impl<R: Real> Conv<R> {
    /// All-zero weights and biases.
    pub fn zeros(shape: LayerShape) -> Conv<R> {
        Conv { shape, weight: vec![R::ZERO; shape.outputs * shape.inputs * shape.width], bias: vec![R::ZERO; shape.outputs] }
    }

    /// Glorot-uniform weights (Keras' default: limit `√(6 / ((inputs + outputs)·width))`) and
    /// zero biases.
    pub fn glorot(shape: LayerShape, rng: &mut SplitMix64) -> Conv<R> {
        let mut c = Conv::zeros(shape);
        let fan = ((shape.inputs + shape.outputs) * shape.width) as f64;
        let limit = (6.0 / fan).sqrt();
        for w in &mut c.weight {
            *w = R::from_f64((2.0 * uniform(rng) - 1.0) * limit);
        }
        c
    }

    /// The weights in ONNX/PyTorch order `[outputs][inputs][width]`.
    pub fn weight_oiw(&self) -> Vec<R> {
        let LayerShape { inputs, outputs, width, .. } = self.shape;
        let mut out = vec![R::ZERO; self.weight.len()];
        for j in 0..width {
            for o in 0..outputs {
                for i in 0..inputs {
                    out[(o * inputs + i) * width + j] = self.weight[(j * outputs + o) * inputs + i];
                }
            }
        }
        out
    }

    /// Taps that touch the sequence: (tap, first output frame, frame count, input shift).
    fn taps(&self, frames: usize) -> impl Iterator<Item = (usize, usize, usize, usize)> + '_ {
        let anchor = self.shape.anchor() as isize;
        (0..self.shape.width).filter_map(move |j| {
            let shift = j as isize * self.shape.dilation as isize - anchor;
            let t0 = (-shift).max(0) as usize;
            let t1 = (frames as isize).min(frames as isize - shift);
            (t1 > t0 as isize).then(|| (j, t0, t1 as usize - t0, (t0 as isize + shift) as usize))
        })
    }

    /// `y = conv(x)`, `x: [inputs][frames]`, `y: [outputs][frames]`.
    pub fn forward(&self, x: &[R], frames: usize, y: &mut Vec<R>) {
        let LayerShape { inputs, outputs, .. } = self.shape;
        debug_assert_eq!(x.len(), inputs * frames);
        y.clear();
        y.reserve(outputs * frames);
        for &b in &self.bias {
            y.extend(std::iter::repeat_n(b, frames));
        }
        for (j, t0, n, s0) in self.taps(frames) {
            let w = &self.weight[j * outputs * inputs..(j + 1) * outputs * inputs];
            // SAFETY: w is outputs×inputs row-major; x[:, s0..s0+n] and y[:, t0..t0+n] lie inside
            // their [channels][frames] buffers (taps() keeps both ranges in 0..frames); y is a
            // distinct buffer.
            unsafe {
                R::gemm(
                    outputs,
                    inputs,
                    n,
                    R::ONE,
                    w.as_ptr(),
                    inputs as isize,
                    1,
                    x.as_ptr().add(s0),
                    frames as isize,
                    1,
                    R::ONE,
                    y.as_mut_ptr().add(t0),
                    frames as isize,
                    1,
                );
            }
        }
    }

    /// Accumulates `∂L/∂W`, `∂L/∂b` and, when asked, `∂L/∂x` (added into `dx`).
    pub fn backward(&self, x: &[R], frames: usize, dy: &[R], dx: Option<&mut [R]>, grad: &mut Conv<R>) {
        let LayerShape { inputs, outputs, .. } = self.shape;
        for (o, db) in grad.bias.iter_mut().enumerate() {
            let mut s = R::ZERO;
            for &v in &dy[o * frames..(o + 1) * frames] {
                s += v;
            }
            *db += s;
        }
        let mut dx = dx;
        for (j, t0, n, s0) in self.taps(frames) {
            let block = j * outputs * inputs..(j + 1) * outputs * inputs;
            // SAFETY (both calls): as in forward; dW_j is outputs×inputs, distinct from dy and x;
            // dx is a distinct [inputs][frames] buffer.
            unsafe {
                R::gemm(
                    outputs,
                    n,
                    inputs,
                    R::ONE,
                    dy.as_ptr().add(t0),
                    frames as isize,
                    1,
                    x.as_ptr().add(s0),
                    1,
                    frames as isize,
                    R::ONE,
                    grad.weight[block.clone()].as_mut_ptr(),
                    inputs as isize,
                    1,
                );
                if let Some(dx) = dx.as_deref_mut() {
                    R::gemm(
                        inputs,
                        outputs,
                        n,
                        R::ONE,
                        self.weight[block].as_ptr(),
                        1,
                        inputs as isize,
                        dy.as_ptr().add(t0),
                        frames as isize,
                        1,
                        R::ONE,
                        dx.as_mut_ptr().add(s0),
                        frames as isize,
                        1,
                    );
                }
            }
        }
    }
}

/// Per-frame targets: a class index, or [`IGNORE_TARGET`] for frames with zero loss.
pub type Targets = [i32];

/// Target of a frame that contributes no loss (unlabelled, masked boundary).
pub const IGNORE_TARGET: i32 = -1;

/// What one sample's loss pass reports.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossStats {
    /// Σ −ln p(target) over the scored frames.
    pub loss_sum: f64,
    /// Frames with a target.
    pub scored: usize,
    /// Scored frames whose arg-max is the target.
    pub correct: usize,
}

impl LossStats {
    /// Adds another sample's figures.
    pub fn add(&mut self, other: LossStats) {
        self.loss_sum += other.loss_sum;
        self.scored += other.scored;
        self.correct += other.correct;
    }
}

/// A uniform draw in [0, 1) with 53 random bits.
pub fn uniform(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// A standard normal draw (Box–Muller; `1 − u` keeps the logarithm's argument in (0, 1]).
pub fn normal(rng: &mut SplitMix64) -> f64 {
    let u1 = 1.0 - uniform(rng);
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Checks targets: one per frame, each a class or [`IGNORE_TARGET`].
pub fn check_targets(targets: &Targets, frames: usize, classes: usize) -> Result<(), ModelError> {
    if targets.len() != frames || targets.iter().any(|&t| t != IGNORE_TARGET && !(0..classes as i32).contains(&t)) {
        return Err(ModelError::new(format!("{} targets for {frames} frames, or a target outside 0..{classes}", targets.len())));
    }
    Ok(())
}

/// The loss head every network shares: mean cross-entropy of softmax `probabilities`
/// `[classes][frames]` against `targets`. Returns `∂L/∂logits = scale · (p − onehot)` on scored
/// frames (zero on ignored ones) and the sample's figures.
pub fn loss_head<R: Real>(probabilities: &[R], classes: usize, frames: usize, targets: &Targets, scale: f64) -> (Vec<R>, LossStats) {
    let mut stats = LossStats::default();
    let mut d = probabilities.to_vec();
    let s = R::from_f64(scale);
    for (t, &target) in targets.iter().enumerate() {
        if target == IGNORE_TARGET {
            for c in 0..classes {
                d[c * frames + t] = R::ZERO;
            }
            continue;
        }
        let target = target as usize;
        let p = probabilities[target * frames + t].to_f64();
        stats.loss_sum -= p.max(1e-30).ln();
        stats.scored += 1;
        let best = (0..classes).fold(0, |b, c| if probabilities[c * frames + t] > probabilities[b * frames + t] { c } else { b });
        stats.correct += usize::from(best == target);
        for c in 0..classes {
            let v = d[c * frames + t] - if c == target { R::ONE } else { R::ZERO };
            d[c * frames + t] = v * s;
        }
    }
    (d, stats)
}

/// Softmax over classes for every frame of a `[classes][frames]` buffer, in place.
pub fn softmax_columns<R: Real>(v: &mut [R], classes: usize, frames: usize) {
    for t in 0..frames {
        let mut max = v[t];
        for c in 1..classes {
            if v[c * frames + t] > max {
                max = v[c * frames + t];
            }
        }
        let mut sum = R::ZERO;
        for c in 0..classes {
            let e = (v[c * frames + t] - max).exp();
            v[c * frames + t] = e;
            sum += e;
        }
        let inv = R::ONE / sum;
        for c in 0..classes {
            v[c * frames + t] *= inv;
        }
    }
}
