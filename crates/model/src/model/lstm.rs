//! A bidirectional LSTM layer with exact forward and backward passes, in the semantics of ONNX's
//! `LSTM` operator (opset 17, `direction = "bidirectional"`, default activations σ/tanh/tanh, no
//! peepholes, no clip, `input_forget = 0`, zero initial states).
//!
//! Per direction, with gates in ONNX order i, o, f, c:
//!
//! ```text
//! i = σ(W_i x_t + R_i h + Wb_i)    o = σ(W_o x_t + R_o h + Wb_o)    f = σ(W_f x_t + R_f h + Wb_f)
//! c̃ = tanh(W_c x_t + R_c h + Wb_c) C = f ⊙ C_prev + i ⊙ c̃            H = o ⊙ tanh(C)
//! ```
//!
//! The forward direction runs t = 0, 1, …, T−1 and the reverse direction t = T−1, …, 0.
//!
//! Activations are `[channels][frames]` row-major, as in [`crate::model::dtfcn`]. The input projection
//! `W·x + Wb` of both directions is one matrix product over all frames (`W` of both directions is
//! one `[8h][inputs]` matrix); only the recurrence `R·h` is per step. The backward pass likewise
//! turns `∂W`, `∂R` and `∂x` into single products over all frames once the per-step recurrence has
//! produced the pre-activation gradients.
//!
//! Internally the per-frame state (gates, cells, hidden states) is frame-major, `[frames][·]`, so
//! that each step of the recurrence reads and writes contiguous memory.

use super::ops::{normal, uniform, Real};
use motionlake_random::SplitMix64;

/// Gates per direction (i, o, f, c).
const GATES: usize = 4;
/// Index of the forget gate in ONNX's gate order i, o, f, c.
const FORGET: usize = 2;
/// Index of the cell candidate c̃.
const CELL: usize = 3;

/// A bidirectional LSTM's parameters, in ONNX LSTM layout.
#[derive(Debug, Clone, PartialEq)]
pub struct BiLstm<R> {
    /// Input channels per frame.
    pub inputs: usize,
    /// Hidden units per direction.
    pub hidden: usize,
    /// ONNX `W`: `[2][4·hidden][inputs]`, gate order i, o, f, c; direction 0 = forward, 1 = reverse.
    pub w: Vec<R>,
    /// ONNX `R`: `[2][4·hidden][hidden]`, same gate order.
    pub r: Vec<R>,
    /// Input biases `Wb`: `[2][4·hidden]` (the first half of ONNX `B`; the recurrence biases `Rb`,
    /// its second half, are exported as zeros: one bias per gate, as Keras counts parameters).
    pub b: Vec<R>,
}

/// Forward state the backward pass needs (gates, cell states, hidden states per direction and frame).
#[derive(Debug, Clone)]
pub struct LstmTrace<R> {
    /// Frames of the sequence this trace was recorded on.
    frames: usize,
    /// Activated gates `[frames][2][4·hidden]` (i, o, f after σ; c̃ after tanh).
    gates: Vec<R>,
    /// Cell states `C_t`, `[frames][2][hidden]`.
    cells: Vec<R>,
    /// Hidden states `H_t`, `[frames][2][hidden]`.
    hiddens: Vec<R>,
}

/// σ(x), without overflow for large |x|: e^x is only ever taken of a non-positive number.
fn sigmoid<R: Real>(x: R) -> R {
    if x >= R::ZERO {
        R::ONE / (R::ONE + (R::ZERO - x).exp())
    } else {
        let e = x.exp();
        e / (R::ONE + e)
    }
}


/// A random `n × n` orthogonal matrix, row-major: Gram–Schmidt on Gaussian rows.
fn orthogonal(n: usize, rng: &mut SplitMix64) -> Vec<f64> {
    let mut q = vec![0.0; n * n];
    let mut row = 0;
    while row < n {
        let mut v: Vec<f64> = (0..n).map(|_| normal(rng)).collect();
        // Twice, so the rows stay orthogonal to rounding ("twice is enough", Kahan/Parlett).
        for _ in 0..2 {
            for prev in q[..row * n].chunks_exact(n) {
                let dot: f64 = prev.iter().zip(&v).map(|(a, b)| a * b).sum();
                for (x, p) in v.iter_mut().zip(prev) {
                    *x -= dot * p;
                }
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        // A draw (numerically) inside the span of the previous rows has probability ~0: redraw.
        if norm < 1e-8 {
            continue;
        }
        for (dst, x) in q[row * n..(row + 1) * n].iter_mut().zip(&v) {
            *dst = x / norm;
        }
        row += 1;
    }
    q
}

impl<R: Real> BiLstm<R> {
    /// All-zero parameters.
    pub fn zeros(inputs: usize, hidden: usize) -> BiLstm<R> {
        let g = 2 * GATES * hidden;
        BiLstm { inputs, hidden, w: vec![R::ZERO; g * inputs], r: vec![R::ZERO; g * hidden], b: vec![R::ZERO; g] }
    }

    /// Keras-like initialization (Keras' `LSTM` defaults): `W` Glorot-uniform with
    /// fan_in = inputs and fan_out = 4·hidden; `R` orthogonal, one independent random orthogonal
    /// `hidden × hidden` matrix per gate block and direction (Keras makes the whole
    /// `hidden × 4·hidden` recurrent kernel orthogonal at once; per block keeps every gate's
    /// recurrence norm-preserving and is the common PyTorch-side practice); biases zero except
    /// the forget gate's, which are 1 (Keras `unit_forget_bias`).
    pub fn new(inputs: usize, hidden: usize, rng: &mut SplitMix64) -> BiLstm<R> {
        let mut lstm = BiLstm::zeros(inputs, hidden);
        let limit = (6.0 / (inputs + GATES * hidden).max(1) as f64).sqrt();
        for w in &mut lstm.w {
            *w = R::from_f64((2.0 * uniform(rng) - 1.0) * limit);
        }
        for block in lstm.r.chunks_exact_mut(hidden * hidden) {
            for (dst, q) in block.iter_mut().zip(orthogonal(hidden, rng)) {
                *dst = R::from_f64(q);
            }
        }
        for d in 0..2 {
            let f = (d * GATES + FORGET) * hidden;
            lstm.b[f..f + hidden].fill(R::ONE);
        }
        lstm
    }

    /// Trainable parameter count: 2·(4h·inputs + 4h·h + 4h).
    pub fn parameter_count(&self) -> usize {
        self.w.len() + self.r.len() + self.b.len()
    }

    /// Parameter slices (w, r, b) for optimizers.
    pub fn parameters(&self) -> [&[R]; 3] {
        [&self.w, &self.r, &self.b]
    }

    /// Mutable parameter slices (w, r, b) for optimizers, in the order of [`BiLstm::parameters`].
    pub fn parameters_mut(&mut self) -> [&mut [R]; 3] {
        [&mut self.w, &mut self.r, &mut self.b]
    }

    /// Panics unless the parameter vectors have the lengths `inputs` and `hidden` imply: the
    /// matrix products below read through raw pointers, so this is what keeps them in bounds.
    fn check_shape(&self) {
        let g = 2 * GATES * self.hidden;
        assert!(
            self.w.len() == g * self.inputs && self.r.len() == g * self.hidden && self.b.len() == g,
            "BiLstm parameter lengths (w {}, r {}, b {}) do not match inputs {} and hidden {}",
            self.w.len(),
            self.r.len(),
            self.b.len(),
            self.inputs,
            self.hidden
        );
    }

    /// y: `[2·hidden][frames]`: rows 0..hidden are the forward direction's H_t, rows hidden..2·hidden
    /// the reverse direction's (each at its own frame t, as ONNX's `Y[t, dir]`). x: `[inputs][frames]`.
    ///
    /// # Panics
    /// If `x.len() != inputs · frames` or the parameter vectors do not match `inputs`/`hidden`
    /// (shape contracts between layers, not properties of input data).
    pub fn forward(&self, x: &[R], frames: usize) -> (Vec<R>, LstmTrace<R>) {
        self.check_shape();
        assert_eq!(x.len(), self.inputs * frames, "LSTM input is not [inputs][frames]");
        let (h, inputs) = (self.hidden, self.inputs);
        let g4 = GATES * h;
        let g8 = 2 * g4;

        // Pre-activations of every frame, both directions: bias, then + W·x as Gᵀ = xᵀ·Wᵀ so
        // the result lands frame-major ([frames][8h]).
        let mut gates = Vec::with_capacity(frames * g8);
        for _ in 0..frames {
            gates.extend_from_slice(&self.b);
        }
        if frames > 0 && g8 > 0 && inputs > 0 {
            // SAFETY: xᵀ is frames×inputs with element (t, i) at x[i·frames + t] (x has
            // inputs·frames elements, asserted above); Wᵀ is inputs×8h with (i, g) at
            // w[g·inputs + i] (w has 8h·inputs, check_shape); gates is a distinct frames×8h
            // row-major buffer.
            unsafe {
                R::gemm(
                    frames,
                    inputs,
                    g8,
                    R::ONE,
                    x.as_ptr(),
                    1,
                    frames as isize,
                    self.w.as_ptr(),
                    1,
                    inputs as isize,
                    R::ONE,
                    gates.as_mut_ptr(),
                    g8 as isize,
                    1,
                );
            }
        }

        // Rᵀ per direction ([h][4h]), so R·h is a sum of contiguous, vectorizable axpys.
        let mut rt = vec![R::ZERO; 2 * h * g4];
        for d in 0..2 {
            for g in 0..g4 {
                for k in 0..h {
                    rt[(d * h + k) * g4 + g] = self.r[(d * g4 + g) * h + k];
                }
            }
        }

        let mut cells = vec![R::ZERO; frames * 2 * h];
        let mut hiddens = vec![R::ZERO; frames * 2 * h];
        let mut pre = vec![R::ZERO; g4];
        for d in 0..2 {
            let rt = &rt[d * h * g4..(d + 1) * h * g4];
            for step in 0..frames {
                let t = if d == 0 { step } else { frames - 1 - step };
                let prev = (step > 0).then(|| if d == 0 { t - 1 } else { t + 1 });
                pre.copy_from_slice(&gates[t * g8 + d * g4..t * g8 + (d + 1) * g4]);
                if let Some(p) = prev {
                    let hp = &hiddens[(p * 2 + d) * h..(p * 2 + d + 1) * h];
                    for (&hk, col) in hp.iter().zip(rt.chunks_exact(g4)) {
                        for (z, &rv) in pre.iter_mut().zip(col) {
                            *z += rv * hk;
                        }
                    }
                }
                let act = &mut gates[t * g8 + d * g4..t * g8 + (d + 1) * g4];
                for (a, &z) in act[..CELL * h].iter_mut().zip(&pre[..CELL * h]) {
                    *a = sigmoid(z);
                }
                for (a, &z) in act[CELL * h..].iter_mut().zip(&pre[CELL * h..]) {
                    *a = z.tanh();
                }
                let (i, o, f, c) = (&act[..h], &act[h..2 * h], &act[2 * h..3 * h], &act[3 * h..]);
                let here = (t * 2 + d) * h;
                for j in 0..h {
                    let c_prev = prev.map_or(R::ZERO, |p| cells[(p * 2 + d) * h + j]);
                    let cell = f[j] * c_prev + i[j] * c[j];
                    cells[here + j] = cell;
                    hiddens[here + j] = o[j] * cell.tanh();
                }
            }
        }

        // y is channel-major: [dir·h + j][t] ← hiddens[t][dir][j].
        let mut y = vec![R::ZERO; 2 * h * frames];
        for (t, row) in hiddens.chunks_exact(2 * h).enumerate() {
            for (ch, &v) in row.iter().enumerate() {
                y[ch * frames + t] = v;
            }
        }
        (y, LstmTrace { frames, gates, cells, hiddens })
    }

    /// Accumulates (+=) ∂L/∂w, ∂L/∂r, ∂L/∂b into `grad`, and ∂L/∂x into `dx` when given (added,
    /// dx is `[inputs][frames]`). `dy` is ∂L/∂y, shaped like `forward`'s y.
    ///
    /// # Panics
    /// If `x`, `dy`, `dx` or `trace` do not match `frames` and this layer's shape, or `grad` is
    /// not shaped like `self` (shape contracts between layers, not properties of input data).
    pub fn backward(&self, x: &[R], frames: usize, trace: &LstmTrace<R>, dy: &[R], dx: Option<&mut [R]>, grad: &mut BiLstm<R>) {
        self.check_shape();
        let (h, inputs) = (self.hidden, self.inputs);
        let g4 = GATES * h;
        let g8 = 2 * g4;
        assert_eq!(x.len(), inputs * frames, "LSTM input is not [inputs][frames]");
        assert_eq!(dy.len(), 2 * h * frames, "LSTM output gradient is not [2·hidden][frames]");
        assert!(
            trace.frames == frames
                && trace.gates.len() == frames * g8
                && trace.cells.len() == frames * 2 * h
                && trace.hiddens.len() == frames * 2 * h,
            "LSTM trace is not from a forward pass over {frames} frames of this layer"
        );
        assert!(grad.inputs == inputs && grad.hidden == h, "LSTM gradient is not shaped like the layer");
        grad.check_shape();
        if let Some(dx) = dx.as_deref() {
            assert_eq!(dx.len(), inputs * frames, "LSTM input gradient is not [inputs][frames]");
        }
        if frames == 0 || h == 0 {
            return;
        }

        // Pre-activation gradients ∂L/∂z, frame-major like the trace's gates: [frames][8h].
        let mut dz = vec![R::ZERO; frames * g8];
        let mut dh = vec![R::ZERO; h]; // ∂L/∂H through the recurrence, from the later step
        let mut dc = vec![R::ZERO; h]; // ∂L/∂C through f ⊙ C_prev, from the later step
        for d in 0..2 {
            let r = &self.r[d * g4 * h..(d + 1) * g4 * h];
            dh.fill(R::ZERO);
            dc.fill(R::ZERO);
            // The forward recurrence's steps, last first.
            for step in (0..frames).rev() {
                let t = if d == 0 { step } else { frames - 1 - step };
                let prev = (step > 0).then(|| if d == 0 { t - 1 } else { t + 1 });
                let act = &trace.gates[t * g8 + d * g4..t * g8 + (d + 1) * g4];
                let (i, o, f, c) = (&act[..h], &act[h..2 * h], &act[2 * h..3 * h], &act[3 * h..]);
                let here = (t * 2 + d) * h;
                let out = &mut dz[t * g8 + d * g4..t * g8 + (d + 1) * g4];
                for j in 0..h {
                    let one = R::ONE;
                    let dhj = dy[(d * h + j) * frames + t] + dh[j];
                    let tc = trace.cells[here + j].tanh();
                    let dcj = dhj * o[j] * (one - tc * tc) + dc[j];
                    let c_prev = prev.map_or(R::ZERO, |p| trace.cells[(p * 2 + d) * h + j]);
                    out[j] = dcj * c[j] * i[j] * (one - i[j]);
                    out[h + j] = dhj * tc * o[j] * (one - o[j]);
                    out[2 * h + j] = dcj * c_prev * f[j] * (one - f[j]);
                    out[3 * h + j] = dcj * i[j] * (one - c[j] * c[j]);
                    dc[j] = dcj * f[j];
                }
                // ∂L/∂H_prev = Rᵀ·dz: rows of R are contiguous over the hidden index.
                dh.fill(R::ZERO);
                for (&z, row) in out.iter().zip(r.chunks_exact(h)) {
                    for (a, &rv) in dh.iter_mut().zip(row) {
                        *a += rv * z;
                    }
                }
            }
        }

        // ∂b = Σ_t dz_t.
        for row in dz.chunks_exact(g8) {
            for (db, &z) in grad.b.iter_mut().zip(row) {
                *db += z;
            }
        }
        // SAFETY (all products): dz is frames×8h row-major, read as its transpose (8h×frames,
        // element (g, t) at g + t·8h); x is inputs×frames (asserted); w and grad.w are 8h×inputs,
        // r and grad.r 2×(4h×h) (check_shape on both); hiddens is frames×2h (asserted); dx is
        // inputs×frames (asserted). Every output buffer is distinct from the inputs it is computed from.
        unsafe {
            // ∂R_d = Σ_t dz_{d,t} · H_{d,prev(t)}ᵀ: the forward direction pairs t = 1..T with
            // H_{t−1}, the reverse one t = 0..T−1 with H_{t+1}; one product each over T−1 frames.
            if frames > 1 {
                for d in 0..2 {
                    let (z0, h0) = if d == 0 { (1, 0) } else { (0, 1) };
                    R::gemm(
                        g4,
                        frames - 1,
                        h,
                        R::ONE,
                        dz.as_ptr().add(z0 * g8 + d * g4),
                        1,
                        g8 as isize,
                        trace.hiddens.as_ptr().add((h0 * 2 + d) * h),
                        2 * h as isize,
                        1,
                        R::ONE,
                        grad.r.as_mut_ptr().add(d * g4 * h),
                        h as isize,
                        1,
                    );
                }
            }
            if inputs > 0 {
                // ∂W = dzᵀ·xᵀ, both directions at once ([8h][inputs]).
                R::gemm(
                    g8,
                    frames,
                    inputs,
                    R::ONE,
                    dz.as_ptr(),
                    1,
                    g8 as isize,
                    x.as_ptr(),
                    1,
                    frames as isize,
                    R::ONE,
                    grad.w.as_mut_ptr(),
                    inputs as isize,
                    1,
                );
                // ∂x += Wᵀ·dzᵀ ([inputs][frames]).
                if let Some(dx) = dx {
                    R::gemm(
                        inputs,
                        g8,
                        frames,
                        R::ONE,
                        self.w.as_ptr(),
                        1,
                        inputs as isize,
                        dz.as_ptr(),
                        1,
                        g8 as isize,
                        R::ONE,
                        dx.as_mut_ptr(),
                        frames as isize,
                        1,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_lstm(inputs: usize, hidden: usize, scale: f64, rng: &mut SplitMix64) -> BiLstm<f64> {
        let mut l = BiLstm::<f64>::zeros(inputs, hidden);
        for p in l.parameters_mut() {
            for v in p.iter_mut() {
                *v = (2.0 * uniform(rng) - 1.0) * scale;
            }
        }
        l
    }

    fn random_vec(n: usize, rng: &mut SplitMix64) -> Vec<f64> {
        (0..n).map(|_| 2.0 * uniform(rng) - 1.0).collect()
    }

    /// The equations, written out per gate with plain loops: returns y as [2h][frames].
    // Indexed loops on purpose: the reference should read like the equations, not like `forward`.
    #[allow(clippy::needless_range_loop)]
    fn naive(l: &BiLstm<f64>, x: &[f64], frames: usize) -> Vec<f64> {
        let (n, h) = (l.inputs, l.hidden);
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let mut y = vec![0.0; 2 * h * frames];
        for d in 0..2 {
            let w = |gate: usize, j: usize, i: usize| l.w[((d * 4 + gate) * h + j) * n + i];
            let r = |gate: usize, j: usize, k: usize| l.r[((d * 4 + gate) * h + j) * h + k];
            let b = |gate: usize, j: usize| l.b[(d * 4 + gate) * h + j];
            let mut hs = vec![0.0; h];
            let mut cs = vec![0.0; h];
            let order: Vec<usize> = if d == 0 { (0..frames).collect() } else { (0..frames).rev().collect() };
            for t in order {
                let pre = |gate: usize, j: usize| {
                    let mut s = b(gate, j);
                    for i in 0..n {
                        s += w(gate, j, i) * x[i * frames + t];
                    }
                    for k in 0..h {
                        s += r(gate, j, k) * hs[k];
                    }
                    s
                };
                let mut new_h = vec![0.0; h];
                let mut new_c = vec![0.0; h];
                for j in 0..h {
                    let ig = sig(pre(0, j));
                    let og = sig(pre(1, j));
                    let fg = sig(pre(2, j));
                    let cg = pre(3, j).tanh();
                    new_c[j] = fg * cs[j] + ig * cg;
                    new_h[j] = og * new_c[j].tanh();
                }
                hs = new_h;
                cs = new_c;
                for j in 0..h {
                    y[(d * h + j) * frames + t] = hs[j];
                }
            }
        }
        y
    }

    #[test]
    fn forward_matches_the_equations() {
        let mut rng = SplitMix64::new(7);
        for &(inputs, hidden, frames) in &[(3, 2, 6), (5, 4, 9), (1, 1, 1), (4, 3, 2)] {
            let l = random_lstm(inputs, hidden, 0.8, &mut rng);
            let x = random_vec(inputs * frames, &mut rng);
            let (y, _) = l.forward(&x, frames);
            let want = naive(&l, &x, frames);
            let err = y.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "{inputs}/{hidden}/{frames}: max |Δ| {err:e}");
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (inputs, hidden, frames) = (3, 2, 6);
        let mut rng = SplitMix64::new(11);
        let l = random_lstm(inputs, hidden, 0.9, &mut rng);
        let x = random_vec(inputs * frames, &mut rng);
        let weights = random_vec(2 * hidden * frames, &mut rng);
        let loss = |l: &BiLstm<f64>, x: &[f64]| -> f64 { l.forward(x, frames).0.iter().zip(&weights).map(|(a, b)| a * b).sum() };

        let (_, trace) = l.forward(&x, frames);
        let mut grad = BiLstm::zeros(inputs, hidden);
        // Start dx and grad away from zero: backward must add, not overwrite.
        let mut dx = vec![0.5; inputs * frames];
        for p in grad.parameters_mut() {
            p.fill(0.25);
        }
        l.backward(&x, frames, &trace, &weights, Some(&mut dx), &mut grad);

        let step = 1e-6;
        let mut worst = 0.0f64;
        let mut check = |analytic: f64, plus: f64, minus: f64, what: &str| {
            let numeric = (plus - minus) / (2.0 * step);
            let rel = (analytic - numeric).abs() / analytic.abs().max(numeric.abs()).max(1e-300);
            assert!(rel < 1e-6, "{what}: analytic {analytic:e}, numeric {numeric:e}, rel {rel:e}");
            worst = worst.max(rel);
        };
        for which in 0..3 {
            for k in 0..l.parameters()[which].len() {
                let mut p = l.clone();
                p.parameters_mut()[which][k] += step;
                let plus = loss(&p, &x);
                p.parameters_mut()[which][k] -= 2.0 * step;
                let minus = loss(&p, &x);
                check(grad.parameters()[which][k] - 0.25, plus, minus, &format!("parameter {which}[{k}]"));
            }
        }
        for k in 0..x.len() {
            let mut xp = x.clone();
            xp[k] += step;
            let plus = loss(&l, &xp);
            xp[k] -= 2.0 * step;
            let minus = loss(&l, &xp);
            check(dx[k] - 0.5, plus, minus, &format!("x[{k}]"));
        }
        eprintln!("LSTM gradient check: max relative error {worst:e}");
    }

    #[test]
    fn keras_parameter_count() {
        let l = BiLstm::<f32>::zeros(672, 64);
        assert_eq!(l.parameter_count(), 2 * (256 * 672 + 256 * 64 + 256));
        assert_eq!(l.parameter_count(), 377_344);
    }

    #[test]
    fn initialization_is_glorot_orthogonal_with_unit_forget_bias() {
        let mut rng = SplitMix64::new(3);
        let l = BiLstm::<f64>::new(10, 5, &mut rng);
        let limit = (6.0 / 30.0f64).sqrt();
        assert!(l.w.iter().all(|w| w.abs() <= limit));
        for block in l.r.chunks_exact(25) {
            for a in 0..5 {
                for b in 0..5 {
                    let dot: f64 = (0..5).map(|k| block[a * 5 + k] * block[b * 5 + k]).sum();
                    assert!((dot - f64::from(u8::from(a == b))).abs() < 1e-12);
                }
            }
        }
        for (g, &b) in l.b.iter().enumerate() {
            assert_eq!(b, if (g / 5) % 4 == FORGET { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn empty_sequence() {
        let l = BiLstm::<f32>::zeros(3, 2);
        let (y, trace) = l.forward(&[], 0);
        assert!(y.is_empty());
        let mut grad = BiLstm::zeros(3, 2);
        l.backward(&[], 0, &trace, &[], Some(&mut []), &mut grad);
        assert_eq!(grad, BiLstm::zeros(3, 2));
    }

    #[test]
    fn sigmoid_is_stable() {
        assert_eq!(sigmoid(-1000.0f32), 0.0);
        assert_eq!(sigmoid(1000.0f32), 1.0);
        assert!((sigmoid(0.3f64) - 1.0 / (1.0 + (-0.3f64).exp())).abs() < 1e-16);
    }
}
