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



pub use super::arch::{Architecture, LayerShape};
use super::ModelError;
use motionlake_random::SplitMix64;
use super::ops::{check_targets, loss_head, softmax_columns, Conv, LossStats, Real, Targets};

/// ε of NormReLU, `x / (max(x) + ε)` (thesis eq. 7.13).
pub const NORM_EPSILON: f64 = 1e-5;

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

/// Forward state kept for the backward pass.
struct Trace<R> {
    /// The input after the architecture's input range (`None`: the bytes as they are).
    scaled: Option<Vec<R>>,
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
        check_kind(&architecture)?;
        let mut rng = SplitMix64::new(seed);
        let layers = architecture
            .layers()
            .into_iter()
            .map(|shape| Conv::glorot(shape, &mut rng))
            .collect();
        Ok(Network { architecture, layers })
    }

    /// Weights from `[outputs][inputs][width]` arrays (ONNX order) and biases, layer by layer.
    pub fn from_weights(architecture: Architecture, weights: Vec<(Vec<R>, Vec<R>)>) -> Result<Network<R>, ModelError> {
        check_kind(&architecture)?;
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
        let scaled = (!self.architecture.input_range.is_bytes()).then(|| {
            let (scale, offset) = self.architecture.input_range.affine();
            let (scale, offset) = (R::from_f64(f64::from(scale)), R::from_f64(f64::from(offset)));
            input.iter().map(|&v| v * scale + offset).collect::<Vec<R>>()
        });
        let input = scaled.as_deref().unwrap_or(input);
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
        Trace { scaled, hidden, max, argmax, keep, classifier_input, probabilities: logits }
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
        check_targets(targets, frames, classes)?;
        let trace = self.trace(input, frames, dropout);
        let (d, stats) = loss_head(&trace.probabilities, classes, frames, targets, scale);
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
            let x = if l == 0 { trace.scaled.as_deref().unwrap_or(input) } else { &trace.hidden[l - 1] };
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

fn check_kind(architecture: &Architecture) -> Result<(), ModelError> {
    architecture.validate()?;
    if architecture.kind != super::arch::ArchKind::Dtfcn {
        return Err(ModelError::new(format!("{} is not a DT-FCN; build it as a graph network", architecture.kind)));
    }
    Ok(())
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
    fn causal_conv_reads_only_the_past() {
        let shape = LayerShape { causal: true, ..LayerShape::same(1, 1, 2, 3) };
        let mut c = Conv::<f64>::zeros(shape);
        c.weight = vec![10.0, 1.0]; // tap 0 reads t − 3, tap 1 reads t
        let x: Vec<f64> = (0..6).map(f64::from).collect();
        let mut y = Vec::new();
        c.forward(&x, 6, &mut y);
        assert_eq!(y, vec![0.0, 1.0, 2.0, 3.0, 14.0, 25.0]);
    }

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
        let net = Network::<f32>::new(Architecture { height: 4, filters: vec![2], ..Architecture::thesis(3, 2) }, 1).unwrap();
        assert!(net.forward(&[0.0; 11], 1).is_err());
        assert!(net.forward(&[], 0).is_err());
    }

    /// A tiny conv against a hand-written direct loop, edges included.
    #[test]
    fn conv_matches_direct_definition() {
        let shape = LayerShape::same(2, 3, 3, 2);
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
