//! The benchmark networks of thesis §7.5.1 and ch. 5 (Dense-FFN, ED-TCN, DilatedTCN, Bi-LSTM)
//! as a small graph of operations over `[channels][frames]` tensors, each with an exact forward
//! and backward pass.
//!
//! One [`Plan`] per [`Architecture`] drives everything: training ([`GraphNet::loss_and_gradient`]),
//! the gradient check (the same code in `f64`), the receptive field (by propagating frame
//! intervals backwards through the plan) and the ONNX export ([`super::onnx`] writes one ONNX node
//! or three per operation). DT-FCN keeps its own tuned implementation in [`super::dtfcn`].
//!
//! # Choices the published descriptions leave open
//! - **Dense-FFN** (thesis Table 5.1): 1 × 1 convolutions over the whole take are exactly the
//!   per-frame dense layers; training still reads whole takes (`--balance` gives the thesis'
//!   class-balanced frames). Dropout before the classifier when asked (the thesis names none).
//! - **ED-TCN** (Lea et al. 2017, their released code): per encoder layer conv (width 25, "same")
//!   → spatial dropout → ReLU → channel normalization (each frame ÷ its largest channel + 1e-5)
//!   → max-pool 2; per decoder layer upsample 2 → conv → the same activation, filters mirrored
//!   (64, 96 | 96, 64). Lea pad every sequence to one fixed length divisible by 4; here pooling
//!   keeps an odd last frame on its own (ONNX `ceil_mode`) and the decoder's output is cropped
//!   to the take's length, so any length works. The thesis quotes a receptive field of 49; the
//!   network as described sees 148 frames ([`Plan::receptive_field`] computes it).
//! - **DilatedTCN** (Lea et al. 2017): a causal width-2 input conv to 64 filters, then 4 stacks
//!   of 6 residual blocks with dilations 1, 2, …, 32. A block is causal conv (width 2) → ReLU →
//!   channel normalization → spatial dropout → 1 × 1 conv, added to its input (residual) and
//!   kept as a skip. The sum of the 24 skips → ReLU → 1 × 1 conv (64) → ReLU → 1 × 1 classifier.
//!   The thesis' "1 block with 4 layers and 3 blocks with 6 layers" does not give its 388,874
//!   parameters; 24 blocks of 64 filters give exactly that, and 4 × 6 blocks give its receptive
//!   field of 254.
//! - **Bi-LSTM**: 64 units per direction (the only size that gives Table 7.2's 378,634 with one
//!   bias per gate, as Keras counts), the two directions' outputs stacked per frame, then a 1 × 1
//!   classifier. ONNX's second (recurrence) bias is exported as zeros.
//!
//! Every benchmark reads its input scaled to [−1, 1] by default (thesis §7.5.4); the scaling is
//! part of the architecture, applied by the first operation and exported in the graph.

use super::arch::{ArchKind, Architecture, LayerShape};
use super::ops::{check_targets, loss_head, softmax_columns, uniform, Conv, LossStats, Real, Targets};
use super::lstm::{BiLstm, LstmTrace};
use super::ModelError;
use motionlake_random::SplitMix64;

/// ε of Lea et al.'s channel normalization.
pub const CHANNEL_NORM_EPSILON: f64 = 1e-5;

/// One operation of a [`Plan`]; operands are indices of earlier operations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Op {
    /// The motion image `[3·H][frames]`, scaled by the architecture's input range.
    Input,
    /// A convolution: `convs[conv]` of the network applied to `x`.
    Conv {
        /// Operand.
        x: usize,
        /// Index into the network's convolutions.
        conv: usize,
    },
    /// `max(x, 0)`.
    Relu(usize),
    /// Each frame divided by its largest channel + ε (Lea et al.'s "NormReLU" after a ReLU).
    ChannelNorm(usize),
    /// Dropout while training (identity otherwise): whole channels when `spatial`, else elements.
    Dropout {
        /// Operand.
        x: usize,
        /// Drop whole channels of the take (Keras' SpatialDropout1D).
        spatial: bool,
    },
    /// Element-wise sum of two or more operands.
    Sum(Vec<usize>),
    /// Max over frame pairs, stride 2; an odd last frame is pooled alone.
    MaxPool2(usize),
    /// Every frame twice (nearest-neighbour upsampling).
    Upsample2(usize),
    /// The first frames of `x`, as many as the take has.
    CropToInput(usize),
    /// A bidirectional LSTM: `lstms[lstm]` of the network over `x`; output `[2·units][frames]`.
    BiLstm {
        /// Operand.
        x: usize,
        /// Index into the network's LSTMs.
        lstm: usize,
    },
}

impl Op {
    /// The operands.
    pub fn operands(&self) -> Vec<usize> {
        match self {
            Op::Input => Vec::new(),
            Op::Conv { x, .. } | Op::Dropout { x, .. } | Op::BiLstm { x, .. } => vec![*x],
            Op::Relu(x) | Op::ChannelNorm(x) | Op::MaxPool2(x) | Op::Upsample2(x) | Op::CropToInput(x) => vec![*x],
            Op::Sum(xs) => xs.clone(),
        }
    }
}

/// The operations of a network, the shapes of its parameters, and each operation's channels.
/// The last operation is the logits `[classes][frames]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    /// Operations in evaluation order.
    pub ops: Vec<Op>,
    /// Channels of each operation's output.
    pub channels: Vec<usize>,
    /// Convolution shapes, in parameter order.
    pub convs: Vec<LayerShape>,
    /// Bi-LSTM shapes `(inputs, units)`, in parameter order.
    pub lstms: Vec<(usize, usize)>,
}

/// Builds a plan operation by operation.
struct Builder {
    plan: Plan,
}

impl Builder {
    fn push(&mut self, op: Op, channels: usize) -> usize {
        self.plan.ops.push(op);
        self.plan.channels.push(channels);
        self.plan.ops.len() - 1
    }

    fn conv(&mut self, x: usize, outputs: usize, width: usize, dilation: usize, causal: bool) -> usize {
        let inputs = self.plan.channels[x];
        self.plan.convs.push(LayerShape { causal, ..LayerShape::same(inputs, outputs, width, dilation) });
        let conv = self.plan.convs.len() - 1;
        self.push(Op::Conv { x, conv }, outputs)
    }

    fn unary(&mut self, op: fn(usize) -> Op, x: usize) -> usize {
        let c = self.plan.channels[x];
        self.push(op(x), c)
    }

    fn dropout(&mut self, x: usize, spatial: bool) -> usize {
        let c = self.plan.channels[x];
        self.push(Op::Dropout { x, spatial }, c)
    }

    /// ReLU then channel normalization.
    fn norm_relu(&mut self, x: usize) -> usize {
        let r = self.unary(Op::Relu, x);
        self.unary(Op::ChannelNorm, r)
    }
}

impl Plan {
    /// The plan of a non-DT-FCN architecture (module doc).
    pub fn new(arch: &Architecture) -> Result<Plan, ModelError> {
        arch.validate()?;
        let mut b = Builder { plan: Plan { ops: Vec::new(), channels: Vec::new(), convs: Vec::new(), lstms: Vec::new() } };
        let input = b.push(Op::Input, arch.input_channels());
        let last = match arch.kind {
            ArchKind::Dtfcn => return Err(ModelError::new("DT-FCN is not a graph network; build it with dtfcn::Network")),
            ArchKind::Ffn => {
                let mut x = input;
                for &f in &arch.filters {
                    let c = b.conv(x, f, 1, 1, false);
                    x = b.unary(Op::Relu, c);
                }
                b.dropout(x, false)
            }
            ArchKind::Edtcn => {
                let mut x = input;
                for &f in &arch.filters {
                    let c = b.conv(x, f, arch.width, 1, false);
                    let d = b.dropout(c, true);
                    let n = b.norm_relu(d);
                    x = b.unary(Op::MaxPool2, n);
                }
                for &f in arch.filters.iter().rev() {
                    let u = b.unary(Op::Upsample2, x);
                    let c = b.conv(u, f, arch.width, 1, false);
                    let d = b.dropout(c, true);
                    x = b.norm_relu(d);
                }
                b.unary(Op::CropToInput, x)
            }
            ArchKind::Dilatedtcn => {
                let f = arch.filters[0];
                let mut x = b.conv(input, f, arch.width, 1, true);
                let mut skips = Vec::with_capacity(arch.stacks * arch.depth);
                for _ in 0..arch.stacks {
                    for i in 0..arch.depth {
                        let c = b.conv(x, f, arch.width, 1 << i, true);
                        let n = b.norm_relu(c);
                        let d = b.dropout(n, true);
                        let skip = b.conv(d, f, 1, 1, false);
                        skips.push(skip);
                        x = b.push(Op::Sum(vec![x, skip]), f);
                    }
                }
                let s = b.push(Op::Sum(skips), f);
                let r = b.unary(Op::Relu, s);
                let c = b.conv(r, f, 1, 1, false);
                b.unary(Op::Relu, c)
            }
            ArchKind::Bilstm => {
                let units = arch.filters[0];
                b.plan.lstms.push((arch.input_channels(), units));
                let l = b.push(Op::BiLstm { x: input, lstm: 0 }, 2 * units);
                b.dropout(l, false)
            }
        };
        b.conv(last, arch.classes, 1, 1, false);
        Ok(b.plan)
    }

    /// Trainable parameters: convolution weights and biases, LSTM `W`, `R` and one bias per gate.
    pub fn parameter_count(&self) -> usize {
        let convs: usize = self.convs.iter().map(LayerShape::parameters).sum();
        let lstms: usize = self.lstms.iter().map(|&(d, h)| 2 * (4 * h * d + 4 * h * h + 4 * h)).sum();
        convs + lstms
    }

    /// Frames of each operation's output for a take of `frames` frames.
    pub fn frames(&self, frames: usize) -> Vec<usize> {
        let mut out: Vec<usize> = Vec::with_capacity(self.ops.len());
        for op in &self.ops {
            let n = match op {
                Op::Input | Op::CropToInput(_) => frames,
                Op::MaxPool2(x) => out[*x].div_ceil(2),
                Op::Upsample2(x) => 2 * out[*x],
                Op::Sum(xs) => xs.first().map_or(frames, |&x| out[x]),
                Op::Conv { x, .. } | Op::Dropout { x, .. } | Op::BiLstm { x, .. } | Op::Relu(x) | Op::ChannelNorm(x) => out[*x],
            };
            out.push(n);
        }
        out
    }

    /// Input frames one output frame can depend on, the widest over frame alignments (pooling
    /// makes it depend on the frame's parity); 0 when unbounded (an LSTM).
    pub fn receptive_field(&self) -> usize {
        if !self.lstms.is_empty() {
            return 0;
        }
        let far = 1 << 20; // far from both ends: no clipping
        (far..far + 16).map(|t| self.input_span(t).map_or(0, |(lo, hi)| (hi - lo + 1) as usize)).max().unwrap_or(0)
    }

    /// The input frames output frame `t` depends on, `(first, last)`.
    fn input_span(&self, t: isize) -> Option<(isize, isize)> {
        let mut span: Vec<Option<(isize, isize)>> = vec![None; self.ops.len()];
        *span.last_mut()? = Some((t, t));
        let merge = |span: &mut Vec<Option<(isize, isize)>>, x: usize, lo: isize, hi: isize| {
            span[x] = Some(span[x].map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
        };
        for i in (0..self.ops.len()).rev() {
            let Some((lo, hi)) = span[i] else { continue };
            match &self.ops[i] {
                Op::Input => return Some((lo, hi)),
                Op::Conv { x, conv } => {
                    let s = self.convs[*conv];
                    let anchor = s.anchor() as isize;
                    merge(&mut span, *x, lo - anchor, hi + ((s.width - 1) * s.dilation) as isize - anchor);
                }
                Op::MaxPool2(x) => merge(&mut span, *x, 2 * lo, 2 * hi + 1),
                Op::Upsample2(x) => merge(&mut span, *x, lo.div_euclid(2), hi.div_euclid(2)),
                Op::BiLstm { .. } => return None,
                op => {
                    for x in op.operands() {
                        merge(&mut span, x, lo, hi);
                    }
                }
            }
        }
        None
    }

    /// Multiply-adds × 2 per input frame (pooled layers run at their own rate).
    pub fn flops_per_frame(&self) -> usize {
        let long = 1 << 12;
        let frames = self.frames(long);
        let mut flops = 0usize;
        for (op, &n) in self.ops.iter().zip(&frames) {
            match op {
                Op::Conv { conv, .. } => {
                    let s = self.convs[*conv];
                    flops += 2 * s.inputs * s.outputs * s.width * n / long;
                }
                Op::BiLstm { lstm, .. } => {
                    let (d, h) = self.lstms[*lstm];
                    flops += 2 * 2 * 4 * h * (d + h);
                }
                _ => {}
            }
        }
        flops
    }
}

/// A graph network's weights: its plan's convolutions and LSTMs.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphNet<R> {
    /// Shape.
    pub architecture: Architecture,
    /// What runs, in order.
    pub plan: Plan,
    /// `plan.convs.len()` convolutions.
    pub convs: Vec<Conv<R>>,
    /// `plan.lstms.len()` bidirectional LSTMs.
    pub lstms: Vec<BiLstm<R>>,
}

/// Auxiliary forward state per operation, for the backward pass.
enum Aux<R> {
    None,
    /// Dropout factors (0 or 1/(1−p)) per element, or per channel when spatial; empty = identity.
    Keep(Vec<R>),
    /// Channel normalization: per frame, the denominator and the channel that held the max.
    Norm(Vec<R>, Vec<usize>),
    /// Max-pool: per output element, which of the pair won (0 or 1).
    Pool(Vec<u8>),
    /// LSTM internals.
    Lstm(Box<LstmTrace<R>>),
}

/// Every operation's output of one forward pass, with what backward needs.
struct Trace<R> {
    values: Vec<Vec<R>>,
    frames: Vec<usize>,
    aux: Vec<Aux<R>>,
}

impl<R: Real> GraphNet<R> {
    /// A network with Glorot-uniform convolutions (Keras' default), Keras-like LSTMs and zero
    /// biases, from a seed.
    pub fn new(architecture: Architecture, seed: u64) -> Result<GraphNet<R>, ModelError> {
        let plan = Plan::new(&architecture)?;
        let mut rng = SplitMix64::new(seed);
        let convs = plan.convs.iter().map(|&s| Conv::glorot(s, &mut rng)).collect();
        let lstms = plan.lstms.iter().map(|&(d, h)| BiLstm::new(d, h, &mut rng)).collect();
        Ok(GraphNet { architecture, plan, convs, lstms })
    }

    /// A zeroed gradient of the same shape.
    pub fn zeros_like(&self) -> GraphNet<R> {
        GraphNet {
            architecture: self.architecture.clone(),
            plan: self.plan.clone(),
            convs: self.convs.iter().map(|c| Conv::zeros(c.shape)).collect(),
            lstms: self.lstms.iter().map(|l| BiLstm::zeros(l.inputs, l.hidden)).collect(),
        }
    }

    /// Every parameter slice: convolutions (weights, biases), then LSTMs (`W`, `R`, biases).
    pub fn parameters(&self) -> Vec<&[R]> {
        let mut out: Vec<&[R]> = self.convs.iter().flat_map(|c| [c.weight.as_slice(), c.bias.as_slice()]).collect();
        for l in &self.lstms {
            out.extend(l.parameters());
        }
        out
    }

    /// Every parameter slice, as [`parameters`](Self::parameters).
    pub fn parameters_mut(&mut self) -> Vec<&mut [R]> {
        let mut out: Vec<&mut [R]> = self.convs.iter_mut().flat_map(|c| [c.weight.as_mut_slice(), c.bias.as_mut_slice()]).collect();
        for l in &mut self.lstms {
            out.extend(l.parameters_mut());
        }
        out
    }

    /// The same network in another precision.
    pub fn convert<S: Real>(&self) -> GraphNet<S> {
        let cv = |v: &[R]| v.iter().map(|x| S::from_f64(x.to_f64())).collect::<Vec<S>>();
        GraphNet {
            architecture: self.architecture.clone(),
            plan: self.plan.clone(),
            convs: self.convs.iter().map(|c| Conv { shape: c.shape, weight: cv(&c.weight), bias: cv(&c.bias) }).collect(),
            lstms: self.lstms.iter().map(|l| BiLstm { inputs: l.inputs, hidden: l.hidden, w: cv(&l.w), r: cv(&l.r), b: cv(&l.b) }).collect(),
        }
    }

    fn check_input(&self, input: &[R], frames: usize) -> Result<(), ModelError> {
        let want = self.architecture.input_channels().checked_mul(frames);
        if frames == 0 || want != Some(input.len()) {
            return Err(ModelError::new(format!("input has {} values; {frames} frames × {} channels expected", input.len(), self.architecture.input_channels())));
        }
        Ok(())
    }

    /// Inference: class probabilities `[classes][frames]` for an input `[3·H][frames]` (the
    /// motion image's bytes as floats, 0..255; the network applies its own input range).
    pub fn forward(&self, input: &[R], frames: usize) -> Result<Vec<R>, ModelError> {
        self.check_input(input, frames)?;
        let mut trace = self.trace(input, frames, None);
        let mut logits = trace.values.pop().unwrap_or_default();
        softmax_columns(&mut logits, self.architecture.classes, frames);
        Ok(logits)
    }

    fn trace(&self, input: &[R], frames: usize, mut dropout: Option<(&mut SplitMix64, f64)>) -> Trace<R> {
        let sizes = self.plan.frames(frames);
        let mut values: Vec<Vec<R>> = Vec::with_capacity(self.plan.ops.len());
        let mut aux: Vec<Aux<R>> = Vec::with_capacity(self.plan.ops.len());
        for (i, op) in self.plan.ops.iter().enumerate() {
            let n = sizes[i];
            let channels = self.plan.channels[i];
            let (value, a) = match op {
                Op::Input => {
                    let (scale, offset) = self.architecture.input_range.affine();
                    let (scale, offset) = (R::from_f64(f64::from(scale)), R::from_f64(f64::from(offset)));
                    (input.iter().map(|&v| v * scale + offset).collect(), Aux::None)
                }
                Op::Conv { x, conv } => {
                    let mut y = Vec::new();
                    self.convs[*conv].forward(&values[*x], sizes[*x], &mut y);
                    (y, Aux::None)
                }
                Op::Relu(x) => (values[*x].iter().map(|&v| if v > R::ZERO { v } else { R::ZERO }).collect(), Aux::None),
                Op::ChannelNorm(x) => {
                    let v = &values[*x];
                    let mut denominators = Vec::with_capacity(n);
                    let mut argmax = Vec::with_capacity(n);
                    for t in 0..n {
                        let mut best = 0;
                        for c in 1..channels {
                            if v[c * n + t] > v[best * n + t] {
                                best = c;
                            }
                        }
                        argmax.push(best);
                        denominators.push(v[best * n + t] + R::from_f64(CHANNEL_NORM_EPSILON));
                    }
                    let y = (0..channels * n).map(|k| v[k] / denominators[k % n]).collect();
                    (y, Aux::Norm(denominators, argmax))
                }
                Op::Dropout { x, spatial } => match dropout.as_mut() {
                    Some((rng, p)) if *p > 0.0 => {
                        let factor = R::from_f64(1.0 / (1.0 - *p));
                        let draws = if *spatial { channels } else { channels * n };
                        let keep: Vec<R> = (0..draws).map(|_| if uniform(rng) < *p { R::ZERO } else { factor }).collect();
                        let v = &values[*x];
                        let y = if *spatial { (0..channels * n).map(|k| v[k] * keep[k / n]).collect() } else { v.iter().zip(&keep).map(|(&a, &k)| a * k).collect() };
                        (y, Aux::Keep(keep))
                    }
                    _ => (values[*x].clone(), Aux::Keep(Vec::new())),
                },
                Op::Sum(xs) => {
                    let mut y = values[xs[0]].clone();
                    for &x in &xs[1..] {
                        for (a, &b) in y.iter_mut().zip(&values[x]) {
                            *a += b;
                        }
                    }
                    (y, Aux::None)
                }
                Op::MaxPool2(x) => {
                    let (v, m) = (&values[*x], sizes[*x]);
                    let mut y = Vec::with_capacity(channels * n);
                    let mut which = Vec::with_capacity(channels * n);
                    for c in 0..channels {
                        let row = &v[c * m..(c + 1) * m];
                        for i in 0..n {
                            let second = 2 * i + 1 < m && row[2 * i + 1] > row[2 * i];
                            which.push(u8::from(second));
                            y.push(row[2 * i + usize::from(second)]);
                        }
                    }
                    (y, Aux::Pool(which))
                }
                Op::Upsample2(x) => {
                    let (v, m) = (&values[*x], sizes[*x]);
                    let y = (0..channels * n).map(|k| v[(k / n) * m + (k % n) / 2]).collect();
                    (y, Aux::None)
                }
                Op::CropToInput(x) => {
                    let (v, m) = (&values[*x], sizes[*x]);
                    let y = (0..channels).flat_map(|c| v[c * m..c * m + n].iter().copied()).collect();
                    (y, Aux::None)
                }
                Op::BiLstm { x, lstm } => {
                    let (y, t) = self.lstms[*lstm].forward(&values[*x], n);
                    (y, Aux::Lstm(Box::new(t)))
                }
            };
            values.push(value);
            aux.push(a);
        }
        Trace { values, frames: sizes, aux }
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
        grad: &mut GraphNet<R>,
    ) -> Result<LossStats, ModelError> {
        self.check_input(input, frames)?;
        let classes = self.architecture.classes;
        check_targets(targets, frames, classes)?;
        let mut trace = self.trace(input, frames, dropout);
        let last = self.plan.ops.len() - 1;
        let mut probabilities = std::mem::take(&mut trace.values[last]);
        softmax_columns(&mut probabilities, classes, frames);
        let (d, stats) = loss_head(&probabilities, classes, frames, targets, scale);
        drop(probabilities);
        self.backward(&trace, d, grad);
        Ok(stats)
    }

    fn backward(&self, trace: &Trace<R>, d_logits: Vec<R>, grad: &mut GraphNet<R>) {
        let n_ops = self.plan.ops.len();
        let mut grads: Vec<Option<Vec<R>>> = (0..n_ops).map(|_| None).collect();
        grads[n_ops - 1] = Some(d_logits);
        let sizes = &trace.frames;
        for i in (1..n_ops).rev() {
            let Some(dy) = grads[i].take() else { continue };
            let n = sizes[i];
            let channels = self.plan.channels[i];
            // Adds `d` into the gradient of operand `x` (none is kept for the input image).
            let add = |grads: &mut Vec<Option<Vec<R>>>, x: usize, d: Vec<R>| {
                if matches!(self.plan.ops[x], Op::Input) {
                    return;
                }
                match &mut grads[x] {
                    Some(g) => {
                        for (a, b) in g.iter_mut().zip(d) {
                            *a += b;
                        }
                    }
                    slot => *slot = Some(d),
                }
            };
            let wants = |x: usize| !matches!(self.plan.ops[x], Op::Input);
            match &self.plan.ops[i] {
                Op::Input => {}
                Op::Conv { x, conv } => {
                    let xv = &trace.values[*x];
                    if wants(*x) {
                        let mut dx = vec![R::ZERO; xv.len()];
                        self.convs[*conv].backward(xv, sizes[*x], &dy, Some(&mut dx), &mut grad.convs[*conv]);
                        add(&mut grads, *x, dx);
                    } else {
                        self.convs[*conv].backward(xv, sizes[*x], &dy, None, &mut grad.convs[*conv]);
                    }
                }
                Op::Relu(x) => {
                    let y = &trace.values[i];
                    let dx = dy.iter().zip(y).map(|(&g, &v)| if v > R::ZERO { g } else { R::ZERO }).collect();
                    add(&mut grads, *x, dx);
                }
                Op::ChannelNorm(x) => {
                    let Aux::Norm(den, argmax) = &trace.aux[i] else { continue };
                    let xv = &trace.values[*x];
                    let mut dx: Vec<R> = (0..channels * n).map(|k| dy[k] / den[k % n]).collect();
                    // y = x / (x_max + ε): the max's own channel also moves every output.
                    for t in 0..n {
                        let mut through = R::ZERO;
                        for c in 0..channels {
                            through += dy[c * n + t] * xv[c * n + t];
                        }
                        dx[argmax[t] * n + t] += R::ZERO - through / (den[t] * den[t]);
                    }
                    add(&mut grads, *x, dx);
                }
                Op::Dropout { x, spatial } => {
                    let Aux::Keep(keep) = &trace.aux[i] else { continue };
                    let dx = if keep.is_empty() {
                        dy
                    } else if *spatial {
                        dy.iter().enumerate().map(|(k, &g)| g * keep[k / n]).collect()
                    } else {
                        dy.iter().zip(keep).map(|(&g, &k)| g * k).collect()
                    };
                    add(&mut grads, *x, dx);
                }
                Op::Sum(xs) => {
                    for &x in xs {
                        add(&mut grads, x, dy.clone());
                    }
                }
                Op::MaxPool2(x) => {
                    let Aux::Pool(which) = &trace.aux[i] else { continue };
                    let m = sizes[*x];
                    let mut dx = vec![R::ZERO; channels * m];
                    for c in 0..channels {
                        for j in 0..n {
                            dx[c * m + 2 * j + usize::from(which[c * n + j])] += dy[c * n + j];
                        }
                    }
                    add(&mut grads, *x, dx);
                }
                Op::Upsample2(x) => {
                    let m = sizes[*x];
                    let mut dx = vec![R::ZERO; channels * m];
                    for (k, &g) in dy.iter().enumerate() {
                        dx[(k / n) * m + (k % n) / 2] += g;
                    }
                    add(&mut grads, *x, dx);
                }
                Op::CropToInput(x) => {
                    let m = sizes[*x];
                    let mut dx = vec![R::ZERO; channels * m];
                    for c in 0..channels {
                        dx[c * m..c * m + n].copy_from_slice(&dy[c * n..(c + 1) * n]);
                    }
                    add(&mut grads, *x, dx);
                }
                Op::BiLstm { x, lstm } => {
                    let Aux::Lstm(t) = &trace.aux[i] else { continue };
                    let xv = &trace.values[*x];
                    if wants(*x) {
                        let mut dx = vec![R::ZERO; xv.len()];
                        self.lstms[*lstm].backward(xv, n, t, &dy, Some(&mut dx), &mut grad.lstms[*lstm]);
                        add(&mut grads, *x, dx);
                    } else {
                        self.lstms[*lstm].backward(xv, n, t, &dy, None, &mut grad.lstms[*lstm]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny(kind: ArchKind) -> Architecture {
        let base = Architecture::default_for(kind, 3);
        match kind {
            ArchKind::Ffn => Architecture { height: 2, filters: vec![4, 3], ..base },
            ArchKind::Edtcn => Architecture { height: 2, width: 3, filters: vec![3, 4], ..base },
            ArchKind::Dilatedtcn => Architecture { height: 2, filters: vec![3], stacks: 2, depth: 2, ..base },
            ArchKind::Bilstm => Architecture { height: 2, filters: vec![2], ..base },
            ArchKind::Dtfcn => base,
        }
    }

    #[test]
    fn receptive_fields() {
        let rf = |k| Architecture::default_for(k, 10).receptive_field();
        assert_eq!(rf(ArchKind::Ffn), 1);
        assert_eq!(rf(ArchKind::Dilatedtcn), 254);
        assert_eq!(rf(ArchKind::Bilstm), 0);
        assert_eq!(rf(ArchKind::Edtcn), 148);
    }

    #[test]
    fn frame_counts_survive_odd_lengths() {
        let plan = Plan::new(&tiny(ArchKind::Edtcn)).unwrap();
        for t in [1, 2, 3, 5, 7, 8, 13] {
            let f = plan.frames(t);
            assert_eq!(*f.last().unwrap(), t);
        }
    }

    /// Finite differences in f64 against the analytic gradient, dropout on (same seed both ways).
    #[test]
    fn gradients_match_finite_differences() {
        for kind in [ArchKind::Ffn, ArchKind::Edtcn, ArchKind::Dilatedtcn, ArchKind::Bilstm] {
            let arch = tiny(kind);
            let mut net = GraphNet::<f64>::new(arch.clone(), 3).unwrap();
            // Non-zero biases so every path carries gradient.
            let mut rng = SplitMix64::new(9);
            for c in &mut net.convs {
                for b in &mut c.bias {
                    *b = uniform(&mut rng) - 0.3;
                }
            }
            let frames = 7;
            let input: Vec<f64> = (0..arch.input_channels() * frames).map(|k| (k * 37 % 255) as f64).collect();
            let targets: Vec<i32> = (0..frames).map(|t| if t == 2 { -1 } else { (t % 3) as i32 }).collect();
            let p = if kind == ArchKind::Bilstm { 0.0 } else { 0.3 };
            let loss = |net: &GraphNet<f64>| {
                let mut g = net.zeros_like();
                let mut rng = SplitMix64::new(5);
                net.loss_and_gradient(&input, frames, &targets, 1.0, Some((&mut rng, p)), &mut g).unwrap().loss_sum
            };
            let mut grad = net.zeros_like();
            let mut rng = SplitMix64::new(5);
            net.loss_and_gradient(&input, frames, &targets, 1.0, Some((&mut rng, p)), &mut grad).unwrap();
            let analytic: Vec<f64> = grad.parameters().iter().flat_map(|s| s.iter().copied()).collect();
            let largest = analytic.iter().fold(0f64, |m, g| m.max(g.abs()));
            let mut worst = 0f64;
            for (k, &want) in analytic.iter().enumerate() {
                let h = 1e-6;
                let bump = |net: &mut GraphNet<f64>, delta: f64| {
                    let mut k = k;
                    for s in net.parameters_mut() {
                        if k < s.len() {
                            s[k] += delta;
                            return;
                        }
                        k -= s.len();
                    }
                };
                bump(&mut net, h);
                let up = loss(&net);
                bump(&mut net, -2.0 * h);
                let down = loss(&net);
                bump(&mut net, h);
                let numeric = (up - down) / (2.0 * h);
                // Relative, with a floor of 1e-4 of the largest gradient: finite differences of
                // a loss near 1 cannot resolve smaller ones.
                let err = (numeric - want).abs() / numeric.abs().max(want.abs()).max(1e-4 * largest);
                worst = worst.max(err);
            }
            assert!(worst < 1e-5, "{kind}: worst relative error {worst:e}");
        }
    }
}
