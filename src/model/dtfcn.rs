//! The dilated temporal fully-convolutional network of thesis ch. 7.4, with its own exact
//! forward and backward passes.
//!
//! Activations are `[channels][frames]` row-major. A convolution with kernel width `k` and
//! dilation `d` is `k` matrix products, one per tap, each reading the input shifted by
//! `(j − (k−1)/2)·d` frames; frames shifted past either end read zeros ("same" padding of
//! `d·(k−1)/2` on both sides, so every layer keeps the sequence length). No im2col copy: the
//! shifted input is a strided view handed straight to `matrixmultiply`.
//!
//! The code is generic over [`Real`] so that the gradient check runs the very same code in
//! `f64` (finite differences in `f32` drown in rounding); training and export use `f32`.

use serde::{Deserialize, Serialize};

use super::ModelError;
use crate::labels::noise::SplitMix64;

/// ε of NormReLU, `x / (max(x) + ε)` (thesis eq. 7.13).
pub const NORM_EPSILON: f64 = 1e-5;

/// The most layers and the widest kernel accepted: `width^(layers−1)` must stay a sane dilation.
const MAX_WIDTH: usize = 15;
const MAX_LAYERS: usize = 8;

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

/// The shape of a DT-FCN: everything but the weights.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Architecture {
    /// Kernel width `w` of every hidden layer (odd; the thesis studies 1, 3, 5).
    pub width: usize,
    /// Motion-image height `H`: the first layer's kernel is `H × w` over 3 channels.
    pub height: usize,
    /// Filters per hidden layer: the first (2-D) conv, then the dilated 1-D convs.
    pub filters: Vec<usize>,
    /// Output classes `C` (the label map's class count).
    pub classes: usize,
}

/// One convolution's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerShape {
    /// Input channels.
    pub inputs: usize,
    /// Output channels (filters).
    pub outputs: usize,
    /// Kernel width in frames.
    pub width: usize,
    /// Dilation in frames.
    pub dilation: usize,
}

impl LayerShape {
    /// Weights plus biases.
    pub fn parameters(&self) -> usize {
        self.outputs * self.inputs * self.width + self.outputs
    }

    /// Zero padding on each side that keeps the length.
    pub fn padding(&self) -> usize {
        self.dilation * (self.width - 1) / 2
    }
}

impl Architecture {
    /// The thesis network: `H = 224`, filters 64-64-128-256-512 (the only VGG-like widths that
    /// reproduce Table 7.1's parameter counts).
    pub fn thesis(width: usize, classes: usize) -> Architecture {
        Architecture { width, height: 224, filters: vec![64, 64, 128, 256, 512], classes }
    }

    /// Checks the shape is buildable.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.width == 0 || self.width % 2 == 0 || self.width > MAX_WIDTH {
            return Err(ModelError::new(format!("kernel width must be odd and 1..={MAX_WIDTH}, not {}", self.width)));
        }
        if self.filters.is_empty() || self.filters.len() > MAX_LAYERS || self.filters.iter().any(|&f| f == 0 || f > 4096) {
            return Err(ModelError::new(format!("filters must be 1 to {MAX_LAYERS} layers of 1..=4096, not {:?}", self.filters)));
        }
        if self.height == 0 || self.height > 4096 {
            return Err(ModelError::new(format!("image height must be 1..=4096, not {}", self.height)));
        }
        if self.classes < 2 || self.classes > 4096 {
            return Err(ModelError::new(format!("a model needs 2..=4096 classes, not {}", self.classes)));
        }
        Ok(())
    }

    /// Input channels of the first layer: `3·H` (the image's RGB planes stacked).
    pub fn input_channels(&self) -> usize {
        3 * self.height
    }

    /// Dilation of hidden layer `l` (0-based): `w^l`, i.e. the thesis' `d = w^(l−1)` 1-based.
    pub fn dilation(&self, layer: usize) -> usize {
        self.width.pow(layer as u32)
    }

    /// Every convolution, hidden layers then the 1 × 1 classifier.
    pub fn layers(&self) -> Vec<LayerShape> {
        let mut inputs = self.input_channels();
        let mut out = Vec::with_capacity(self.filters.len() + 1);
        for (l, &f) in self.filters.iter().enumerate() {
            out.push(LayerShape { inputs, outputs: f, width: self.width, dilation: self.dilation(l) });
            inputs = f;
        }
        out.push(LayerShape { inputs, outputs: self.classes, width: 1, dilation: 1 });
        out
    }

    /// Trainable parameters (thesis Table 7.1, `#P`).
    pub fn parameter_count(&self) -> usize {
        self.layers().iter().map(LayerShape::parameters).sum()
    }

    /// Receptive field in frames, `1 + Σ (w − 1)·d` (thesis eq. 7.14).
    pub fn receptive_field(&self) -> usize {
        1 + self.layers().iter().map(|l| (l.width - 1) * l.dilation).sum::<usize>()
    }

    /// Multiply-adds × 2 per frame of inference, ignoring the edges' skipped taps.
    pub fn flops_per_frame(&self) -> usize {
        self.layers().iter().map(|l| 2 * l.inputs * l.outputs * l.width).sum()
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
    fn zeros(shape: LayerShape) -> Conv<R> {
        Conv { shape, weight: vec![R::ZERO; shape.outputs * shape.inputs * shape.width], bias: vec![R::ZERO; shape.outputs] }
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
        let half = (self.shape.width - 1) / 2;
        (0..self.shape.width).filter_map(move |j| {
            let shift = (j as isize - half as isize) * self.shape.dilation as isize;
            let t0 = (-shift).max(0) as usize;
            let t1 = (frames as isize).min(frames as isize - shift);
            (t1 > t0 as isize).then(|| (j, t0, t1 as usize - t0, (t0 as isize + shift) as usize))
        })
    }

    /// `y = conv(x)`, `x: [inputs][frames]`, `y: [outputs][frames]`.
    fn forward(&self, x: &[R], frames: usize, y: &mut Vec<R>) {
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
    fn backward(&self, x: &[R], frames: usize, dy: &[R], dx: Option<&mut [R]>, grad: &mut Conv<R>) {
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

/// A DT-FCN's weights: hidden convolutions, then the 1 × 1 classifier.
#[derive(Debug, Clone, PartialEq)]
pub struct Network<R> {
    /// Shape.
    pub architecture: Architecture,
    /// `filters.len() + 1` convolutions.
    pub layers: Vec<Conv<R>>,
}

/// The network trained and exported: `f32`.
pub type DtFcn = Network<f32>;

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

/// Forward state kept for the backward pass.
struct Trace<R> {
    /// Post-ReLU output of every hidden layer.
    hidden: Vec<Vec<R>>,
    /// NormReLU's max and its position in the last hidden layer.
    max: R,
    argmax: usize,
    /// Dropout's per-element factor (0 or 1/(1−p)); empty without dropout.
    keep: Vec<R>,
    /// The classifier's input (normalized, dropped out).
    classifier_input: Vec<R>,
    /// Softmax output `[classes][frames]`.
    probabilities: Vec<R>,
}

impl<R: Real> Network<R> {
    /// A network with Glorot-uniform weights (Keras' default) and zero biases, from a seed.
    pub fn new(architecture: Architecture, seed: u64) -> Result<Network<R>, ModelError> {
        architecture.validate()?;
        let mut rng = SplitMix64::new(seed);
        let layers = architecture
            .layers()
            .into_iter()
            .map(|shape| {
                let mut c = Conv::zeros(shape);
                let fan = ((shape.inputs + shape.outputs) * shape.width) as f64;
                let limit = (6.0 / fan).sqrt();
                for w in &mut c.weight {
                    let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                    *w = R::from_f64((2.0 * u - 1.0) * limit);
                }
                c
            })
            .collect();
        Ok(Network { architecture, layers })
    }

    /// Weights from `[outputs][inputs][width]` arrays (ONNX order) and biases, layer by layer.
    pub fn from_weights(architecture: Architecture, weights: Vec<(Vec<R>, Vec<R>)>) -> Result<Network<R>, ModelError> {
        architecture.validate()?;
        let shapes = architecture.layers();
        if weights.len() != shapes.len() {
            return Err(ModelError::new(format!("{} layers of weights for a {}-layer network", weights.len(), shapes.len())));
        }
        let mut layers = Vec::with_capacity(shapes.len());
        for (l, (shape, (w, b))) in shapes.into_iter().zip(weights).enumerate() {
            let LayerShape { inputs, outputs, width, .. } = shape;
            if w.len() != inputs * outputs * width || b.len() != outputs {
                return Err(ModelError::new(format!("layer {l}: {} weights and {} biases, expected {} and {outputs}", w.len(), b.len(), inputs * outputs * width)));
            }
            let mut c = Conv::zeros(shape);
            for o in 0..outputs {
                for i in 0..inputs {
                    for j in 0..width {
                        c.weight[(j * outputs + o) * inputs + i] = w[(o * inputs + i) * width + j];
                    }
                }
            }
            c.bias = b;
            layers.push(c);
        }
        Ok(Network { architecture, layers })
    }

    /// The same network in another precision.
    pub fn convert<S: Real>(&self) -> Network<S> {
        let cv = |v: &[R]| v.iter().map(|x| S::from_f64(x.to_f64())).collect::<Vec<S>>();
        Network {
            architecture: self.architecture.clone(),
            layers: self.layers.iter().map(|c| Conv { shape: c.shape, weight: cv(&c.weight), bias: cv(&c.bias) }).collect(),
        }
    }

    /// A zeroed gradient of the same shape.
    pub fn zeros_like(&self) -> Network<R> {
        Network { architecture: self.architecture.clone(), layers: self.layers.iter().map(|c| Conv::zeros(c.shape)).collect() }
    }

    /// Every parameter, layer by layer (weights then biases), for optimizers and checks.
    pub fn parameters_mut(&mut self) -> impl Iterator<Item = &mut [R]> {
        self.layers.iter_mut().flat_map(|c| [c.weight.as_mut_slice(), c.bias.as_mut_slice()])
    }

    /// Every parameter, as [`parameters_mut`](Self::parameters_mut).
    pub fn parameters(&self) -> impl Iterator<Item = &[R]> {
        self.layers.iter().flat_map(|c| [c.weight.as_slice(), c.bias.as_slice()])
    }

    /// Adds `other` into `self` (gradient reduction).
    pub fn accumulate(&mut self, other: &Network<R>) {
        for (a, b) in self.parameters_mut().zip(other.parameters()) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += *y;
            }
        }
    }

    fn check_input(&self, input: &[R], frames: usize) -> Result<(), ModelError> {
        let want = self.architecture.input_channels().checked_mul(frames);
        if frames == 0 || want != Some(input.len()) {
            return Err(ModelError::new(format!(
                "input has {} values; {} frames × {} channels expected",
                input.len(),
                frames,
                self.architecture.input_channels()
            )));
        }
        Ok(())
    }

    /// Inference: class probabilities `[classes][frames]` for an input `[3·H][frames]` (the
    /// motion image's R plane rows, then G, then B; values 0..255).
    pub fn forward(&self, input: &[R], frames: usize) -> Result<Vec<R>, ModelError> {
        self.check_input(input, frames)?;
        Ok(self.trace(input, frames, None).probabilities)
    }

    fn trace(&self, input: &[R], frames: usize, dropout: Option<(&mut SplitMix64, f64)>) -> Trace<R> {
        let (hidden_layers, classifier) = self.layers.split_at(self.layers.len() - 1);
        let mut hidden: Vec<Vec<R>> = Vec::with_capacity(hidden_layers.len());
        for conv in hidden_layers {
            let x = hidden.last().map_or(input, Vec::as_slice);
            let mut y = Vec::new();
            conv.forward(x, frames, &mut y);
            for v in &mut y {
                if !(*v > R::ZERO) {
                    *v = R::ZERO; // also maps NaN to 0, as ONNX Relu would not; inputs are finite bytes
                }
            }
            hidden.push(y);
        }
        let last = hidden.last().map_or(&[][..], Vec::as_slice);
        let (mut max, mut argmax) = (R::ZERO, 0);
        for (i, &v) in last.iter().enumerate() {
            if v > max {
                (max, argmax) = (v, i);
            }
        }
        let scale = R::ONE / (max + R::from_f64(NORM_EPSILON));
        let mut classifier_input: Vec<R> = last.iter().map(|&v| v * scale).collect();
        let mut keep = Vec::new();
        if let Some((rng, p)) = dropout {
            let factor = R::from_f64(1.0 / (1.0 - p));
            let threshold = (p * (1u64 << 53) as f64) as u64;
            keep = (0..classifier_input.len()).map(|_| if (rng.next_u64() >> 11) < threshold { R::ZERO } else { factor }).collect();
            for (v, k) in classifier_input.iter_mut().zip(&keep) {
                *v *= *k;
            }
        }
        let mut logits = Vec::new();
        classifier[0].forward(&classifier_input, frames, &mut logits);
        softmax_columns(&mut logits, self.architecture.classes, frames);
        Trace { hidden, max, argmax, keep, classifier_input, probabilities: logits }
    }

    /// One sample's loss (mean cross-entropy gets `scale = 1 / scored frames of the batch`) and
    /// its gradient, added into `grad`. `dropout` is the generator and drop probability.
    pub fn loss_and_gradient(
        &self,
        input: &[R],
        frames: usize,
        targets: &Targets,
        scale: f64,
        dropout: Option<(&mut SplitMix64, f64)>,
        grad: &mut Network<R>,
    ) -> Result<LossStats, ModelError> {
        self.check_input(input, frames)?;
        let classes = self.architecture.classes;
        if targets.len() != frames || targets.iter().any(|&t| t != IGNORE_TARGET && !(0..classes as i32).contains(&t)) {
            return Err(ModelError::new(format!("{} targets for {frames} frames, or a target outside 0..{classes}", targets.len())));
        }
        let trace = self.trace(input, frames, dropout);
        let mut stats = LossStats::default();
        // ∂L/∂logits = scale · (p − onehot) on scored frames.
        let mut d = trace.probabilities.clone();
        let s = R::from_f64(scale);
        for (t, &target) in targets.iter().enumerate() {
            if target == IGNORE_TARGET {
                for c in 0..classes {
                    d[c * frames + t] = R::ZERO;
                }
                continue;
            }
            let target = target as usize;
            let p = trace.probabilities[target * frames + t].to_f64();
            stats.loss_sum -= p.max(1e-30).ln();
            stats.scored += 1;
            let best = (0..classes).fold(0, |b, c| if trace.probabilities[c * frames + t] > trace.probabilities[b * frames + t] { c } else { b });
            stats.correct += usize::from(best == target);
            for c in 0..classes {
                let v = d[c * frames + t] - if c == target { R::ONE } else { R::ZERO };
                d[c * frames + t] = v * s;
            }
        }
        let n = self.layers.len();
        let (hidden_layers, classifier) = self.layers.split_at(n - 1);
        let (hidden_grads, classifier_grad) = grad.layers.split_at_mut(n - 1);
        let last = trace.hidden.last().map_or(&[][..], Vec::as_slice);
        let mut dh = vec![R::ZERO; last.len()];
        classifier[0].backward(&trace.classifier_input, frames, &d, Some(&mut dh), &mut classifier_grad[0]);
        drop(d);
        if !trace.keep.is_empty() {
            for (g, k) in dh.iter_mut().zip(&trace.keep) {
                *g *= *k;
            }
        }
        // NormReLU: n = h / (m + ε), m = max h.
        let denom = trace.max + R::from_f64(NORM_EPSILON);
        let mut through_max = R::ZERO;
        for (g, &h) in dh.iter_mut().zip(last) {
            through_max += *g * h;
            *g = *g / denom;
        }
        if !last.is_empty() {
            dh[trace.argmax] += R::ZERO - through_max / (denom * denom);
        }
        for l in (0..hidden_layers.len()).rev() {
            let h = &trace.hidden[l];
            for (g, &v) in dh.iter_mut().zip(h) {
                if !(v > R::ZERO) {
                    *g = R::ZERO;
                }
            }
            let x = if l == 0 { input } else { &trace.hidden[l - 1] };
            if l == 0 {
                hidden_layers[0].backward(x, frames, &dh, None, &mut hidden_grads[0]);
            } else {
                let mut dx = vec![R::ZERO; x.len()];
                hidden_layers[l].backward(x, frames, &dh, Some(&mut dx), &mut hidden_grads[l]);
                dh = dx;
            }
        }
        Ok(stats)
    }
}

/// Softmax over classes for every frame of a `[classes][frames]` buffer, in place.
fn softmax_columns<R: Real>(v: &mut [R], classes: usize, frames: usize) {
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

/// The network's input for a motion image: `[3·H][frames]`, plane R rows, then G, then B.
pub fn image_input<R: Real>(image: &crate::features::MotionImage) -> Vec<R> {
    let (h, t) = (image.height, image.frames);
    let mut out = vec![R::ZERO; 3 * h * t];
    for f in 0..t {
        for (k, &b) in image.column(f).iter().enumerate() {
            let (row, channel) = (k / 3, k % 3);
            out[(channel * h + row) * t + f] = R::from_f64(f64::from(b));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_7_1_parameter_counts_and_receptive_fields() {
        let counts: Vec<(usize, usize)> = [1, 3, 5]
            .iter()
            .map(|&w| {
                let a = Architecture::thesis(w, 10);
                (a.parameter_count(), a.receptive_field())
            })
            .collect();
        assert_eq!(counts, vec![(225_290, 1), (663_562, 243), (1_101_834, 3_125)]);
        let a = Architecture::thesis(3, 10);
        assert_eq!(a.layers().iter().map(|l| l.dilation).collect::<Vec<_>>(), vec![1, 3, 9, 27, 81, 1]);
        assert_eq!(a.layers().iter().map(LayerShape::padding).collect::<Vec<_>>(), vec![1, 3, 9, 27, 81, 0]);
        // 1.33 MFLOP per frame at w = 3, C = 10 (2 × multiply-adds; biases not counted).
        assert_eq!(a.flops_per_frame(), 2 * (663_562 - (64 + 64 + 128 + 256 + 512 + 10)));
    }

    #[test]
    fn bad_shapes_are_errors() {
        assert!(Architecture::thesis(2, 10).validate().is_err());
        assert!(Architecture::thesis(3, 1).validate().is_err());
        assert!(Network::<f32>::new(Architecture::thesis(17, 10), 1).is_err());
        let net = Network::<f32>::new(Architecture { width: 3, height: 4, filters: vec![2], classes: 2 }, 1).unwrap();
        assert!(net.forward(&[0.0; 11], 1).is_err());
        assert!(net.forward(&[], 0).is_err());
    }

    /// A tiny conv against a hand-written direct loop, edges included.
    #[test]
    fn conv_matches_direct_definition() {
        let shape = LayerShape { inputs: 2, outputs: 3, width: 3, dilation: 2 };
        let mut c = Conv::<f64>::zeros(shape);
        for (k, w) in c.weight.iter_mut().enumerate() {
            *w = (k as f64 * 0.37).sin();
        }
        c.bias = vec![0.1, -0.2, 0.3];
        let frames = 7;
        let x: Vec<f64> = (0..2 * frames).map(|k| (k as f64 * 0.91).cos()).collect();
        let mut y = Vec::new();
        c.forward(&x, frames, &mut y);
        for o in 0..3 {
            for t in 0..frames {
                let mut want = c.bias[o];
                for j in 0..3 {
                    let s = t as isize + (j as isize - 1) * 2;
                    if (0..frames as isize).contains(&s) {
                        for i in 0..2 {
                            want += c.weight[(j * 3 + o) * 2 + i] * x[i * frames + s as usize];
                        }
                    }
                }
                assert!((y[o * frames + t] - want).abs() < 1e-12, "o {o} t {t}");
            }
        }
    }
}
