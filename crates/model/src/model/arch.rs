//! What a segmentation network is, before it has weights: its family ([`ArchKind`]), input
//! scaling ([`InputRange`]) and sizes ([`Architecture`]).
//!
//! | `--arch` | network | source | thesis `#P` (C = 10, H = 224) |
//! |---|---|---|---|
//! | `dtfcn` | dilated temporal FCN, acausal, `d = w^l`, NormReLU over the take | thesis ch. 7.4 | 663,562 (w = 3), 225,290 (w = 1) |
//! | `ffn` | Dense-FFN: one frame column → 512 → 512 → C | thesis ch. 5, Table 5.1 | 612,362 (not in Table 7.2) |
//! | `edtcn` | encoder-decoder TCN: 2 × (conv 25, max-pool), 2 × (upsample, conv 25), NormReLU per frame | Lea et al. 2017 | 1,613,770 |
//! | `dilatedtcn` | causal WaveNet-style TCN: 4 stacks × 6 residual blocks, `d = 2^i`, skip connections | Lea et al. 2017 | 388,874 |
//! | `bilstm` | bidirectional LSTM, 64 units per direction, then a dense softmax | thesis §7.5.1 | 378,634 |
//!
//! Every count above is reproduced exactly by [`Architecture::parameter_count`] (unit test).
//! Where the descriptions leave a choice open, the choice is documented on the builder in
//! [`super::graph`].

use serde::{Deserialize, Serialize};

use super::ModelError;

/// The most layers and the widest DT-FCN kernel accepted: `width^(layers−1)` must stay a sane
/// dilation.
const MAX_WIDTH: usize = 15;
const MAX_LAYERS: usize = 8;
/// The widest ED-TCN kernel and the deepest DilatedTCN stack.
const MAX_TCN_WIDTH: usize = 101;
const MAX_STACK_DEPTH: usize = 12;

/// A network family (`motionlake train --arch`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ArchKind {
    /// The dilated temporal fully-convolutional network of the thesis (ch. 7.4).
    #[default]
    Dtfcn,
    /// The per-frame Dense-FFN of thesis ch. 5.
    Ffn,
    /// Lea et al.'s encoder-decoder TCN.
    Edtcn,
    /// Lea et al.'s causal dilated TCN (WaveNet-style).
    Dilatedtcn,
    /// A bidirectional LSTM.
    Bilstm,
}

impl ArchKind {
    /// Every family, in the order the comparison reports them.
    pub const ALL: [ArchKind; 5] = [ArchKind::Dtfcn, ArchKind::Ffn, ArchKind::Edtcn, ArchKind::Dilatedtcn, ArchKind::Bilstm];

    /// The `--arch` spelling.
    pub fn id(self) -> &'static str {
        match self {
            ArchKind::Dtfcn => "dtfcn",
            ArchKind::Ffn => "ffn",
            ArchKind::Edtcn => "edtcn",
            ArchKind::Dilatedtcn => "dilatedtcn",
            ArchKind::Bilstm => "bilstm",
        }
    }

    /// The name the thesis' tables use.
    pub fn display_name(self) -> &'static str {
        match self {
            ArchKind::Dtfcn => "DT-FCN",
            ArchKind::Ffn => "Dense-FFN",
            ArchKind::Edtcn => "ED-TCN",
            ArchKind::Dilatedtcn => "DilatedTCN",
            ArchKind::Bilstm => "Bi-LSTM",
        }
    }

    /// Parses an `--arch` spelling.
    pub fn parse(s: &str) -> Result<ArchKind, ModelError> {
        ArchKind::ALL.into_iter().find(|k| k.id() == s).ok_or_else(|| {
            ModelError::new(format!("unknown architecture '{s}'; one of {}", ArchKind::ALL.map(ArchKind::id).join(", ")))
        })
    }

    /// Dropout rate used when training does not name one: 0.5 before DT-FCN's classifier (thesis
    /// ch. 7.4), Lea et al.'s spatial dropout of 0.3 for the TCNs, none for the FFN and Bi-LSTM
    /// (their descriptions name none).
    pub fn default_dropout(self) -> f64 {
        match self {
            ArchKind::Dtfcn => 0.5,
            ArchKind::Edtcn | ArchKind::Dilatedtcn => 0.3,
            ArchKind::Ffn | ArchKind::Bilstm => 0.0,
        }
    }

    /// The input range new networks read: [−1, 1] for every family. The thesis fed DT-FCN the
    /// bytes ([`thesis_input_range`](Self::thesis_input_range)); on the same folds and seeds
    /// DT-FCN on [−1, 1] reaches 79.9 % held-out after 20 epochs against 55.3 % on bytes
    /// (docs/model.md), because a first layer of 2,016 inputs at 0..255 starts far from where Adam's
    /// step of 1e-3 moves it in a few hundred steps.
    pub fn default_input_range(self) -> InputRange {
        InputRange::Symmetric
    }

    /// The input range the thesis used (§7.5.4): [0, 255] for its own models, [−1, 1] for the
    /// benchmarks. Its tables compare only with networks that read it.
    pub fn thesis_input_range(self) -> InputRange {
        match self {
            ArchKind::Dtfcn => InputRange::Bytes,
            _ => InputRange::Symmetric,
        }
    }
}

impl std::fmt::Display for ArchKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.id())
    }
}

/// How the network scales the motion image's bytes before its first layer. Part of the model
/// (the exported graph applies it), so inference needs no flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum InputRange {
    /// The bytes as they are, 0..255.
    #[default]
    Bytes,
    /// `x · 2/255 − 1`, i.e. [−1, 1].
    Symmetric,
}

impl InputRange {
    /// `(scale, offset)`: the network reads `x · scale + offset`.
    pub fn affine(self) -> (f32, f32) {
        match self {
            InputRange::Bytes => (1.0, 0.0),
            InputRange::Symmetric => (2.0 / 255.0, -1.0),
        }
    }

    /// Whether the bytes pass unchanged.
    pub fn is_bytes(&self) -> bool {
        *self == InputRange::Bytes
    }
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

fn is_dtfcn(k: &ArchKind) -> bool {
    *k == ArchKind::Dtfcn
}

/// The shape of a network: everything but the weights.
///
/// DT-FCN cards written before other families existed have no `kind`, `input_range`, `stacks`
/// or `depth`; they read back as DT-FCN on bytes, and a DT-FCN card still writes none of them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Architecture {
    /// The family.
    #[serde(default, skip_serializing_if = "is_dtfcn")]
    pub kind: ArchKind,
    /// Kernel width: DT-FCN's `w` (odd; the thesis studies 1, 3, 5), ED-TCN's 25, DilatedTCN's 2;
    /// 1 for the FFN and Bi-LSTM.
    pub width: usize,
    /// Motion-image height `H`: the network reads `3·H` values per frame.
    pub height: usize,
    /// Layer sizes: DT-FCN's filters per hidden layer; the FFN's hidden widths; ED-TCN's encoder
    /// filters (the decoder mirrors them); DilatedTCN's one filter count; Bi-LSTM's units per
    /// direction.
    pub filters: Vec<usize>,
    /// Output classes `C` (the label map's class count).
    pub classes: usize,
    /// Input scaling.
    #[serde(default, skip_serializing_if = "InputRange::is_bytes")]
    pub input_range: InputRange,
    /// DilatedTCN: stacks of residual blocks (0 elsewhere).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub stacks: usize,
    /// DilatedTCN: blocks per stack, dilations `1, 2, …, 2^(depth−1)` (0 elsewhere).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub depth: usize,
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
    /// Causal: output frame `t` reads frames `t − (width−1)·dilation ..= t` only.
    pub causal: bool,
}

impl LayerShape {
    /// An acausal ("same") convolution.
    pub fn same(inputs: usize, outputs: usize, width: usize, dilation: usize) -> LayerShape {
        LayerShape { inputs, outputs, width, dilation, causal: false }
    }

    /// Weights plus biases.
    pub fn parameters(&self) -> usize {
        self.outputs * self.inputs * self.width + self.outputs
    }

    /// Zero padding on each side that keeps the length (acausal convolutions).
    pub fn padding(&self) -> usize {
        self.dilation * (self.width - 1) / 2
    }

    /// Zero padding `(before, after)` that keeps the length.
    pub fn pads(&self) -> (usize, usize) {
        let total = self.dilation * (self.width - 1);
        if self.causal {
            (total, 0)
        } else {
            (self.padding(), total - self.padding())
        }
    }

    /// Frames before `t` that tap `0` reads: the kernel's anchor.
    pub fn anchor(&self) -> usize {
        self.pads().0
    }
}

impl Architecture {
    /// The thesis network: `H = 224`, filters 64-64-128-256-512 (the only VGG-like widths that
    /// reproduce Table 7.1's parameter counts).
    pub fn thesis(width: usize, classes: usize) -> Architecture {
        Architecture {
            kind: ArchKind::Dtfcn,
            width,
            height: 224,
            filters: vec![64, 64, 128, 256, 512],
            classes,
            input_range: InputRange::Bytes,
            stacks: 0,
            depth: 0,
        }
    }

    /// A family's thesis configuration (Table 5.1, Table 7.2 and Lea et al.'s sizes), `H = 224`,
    /// its default input range. DT-FCN is `w = 3`.
    pub fn default_for(kind: ArchKind, classes: usize) -> Architecture {
        let base = Architecture { kind, input_range: kind.default_input_range(), ..Architecture::thesis(3, classes) };
        match kind {
            ArchKind::Dtfcn => base,
            ArchKind::Ffn => Architecture { width: 1, filters: vec![512, 512], ..base },
            ArchKind::Edtcn => Architecture { width: 25, filters: vec![64, 96], ..base },
            ArchKind::Dilatedtcn => Architecture { width: 2, filters: vec![64], stacks: 4, depth: 6, ..base },
            ArchKind::Bilstm => Architecture { width: 1, filters: vec![64], ..base },
        }
    }

    /// Checks the shape is buildable.
    pub fn validate(&self) -> Result<(), ModelError> {
        let kind = self.kind.id();
        if self.height == 0 || self.height > 4096 {
            return Err(ModelError::new(format!("image height must be 1..=4096, not {}", self.height)));
        }
        if self.classes < 2 || self.classes > 4096 {
            return Err(ModelError::new(format!("a model needs 2..=4096 classes, not {}", self.classes)));
        }
        if self.filters.iter().any(|&f| f == 0 || f > 4096) {
            return Err(ModelError::new(format!("{kind}: layer sizes must be 1..=4096, not {:?}", self.filters)));
        }
        let layers = |range: std::ops::RangeInclusive<usize>, what: &str| {
            if range.contains(&self.filters.len()) {
                Ok(())
            } else {
                Err(ModelError::new(format!("{kind} takes {what}, not {:?}", self.filters)))
            }
        };
        let width = |ok: bool, what: &str| if ok { Ok(()) } else { Err(ModelError::new(format!("{kind}: kernel width must be {what}, not {}", self.width))) };
        let no_stacks = || {
            if self.stacks == 0 && self.depth == 0 {
                Ok(())
            } else {
                Err(ModelError::new(format!("{kind} has no stacks or depth (only dilatedtcn does)")))
            }
        };
        match self.kind {
            ArchKind::Dtfcn => {
                width(self.width % 2 == 1 && self.width <= MAX_WIDTH, &format!("odd and 1..={MAX_WIDTH}"))?;
                layers(1..=MAX_LAYERS, &format!("1 to {MAX_LAYERS} filter counts"))?;
                no_stacks()
            }
            ArchKind::Ffn => {
                width(self.width == 1, "1 (it reads one frame)")?;
                layers(1..=MAX_LAYERS, &format!("1 to {MAX_LAYERS} hidden widths"))?;
                no_stacks()
            }
            ArchKind::Edtcn => {
                width(self.width % 2 == 1 && self.width <= MAX_TCN_WIDTH, &format!("odd and 1..={MAX_TCN_WIDTH}"))?;
                layers(1..=4, "1 to 4 encoder filter counts")?;
                no_stacks()
            }
            ArchKind::Dilatedtcn => {
                width((2..=8).contains(&self.width), "2..=8")?;
                layers(1..=1, "one filter count")?;
                if !(1..=16).contains(&self.stacks) || !(1..=MAX_STACK_DEPTH).contains(&self.depth) {
                    return Err(ModelError::new(format!("dilatedtcn needs 1..=16 stacks of 1..={MAX_STACK_DEPTH} blocks, not {} of {}", self.stacks, self.depth)));
                }
                Ok(())
            }
            ArchKind::Bilstm => {
                width(self.width == 1, "1 (it has no kernel)")?;
                layers(1..=1, "one unit count")?;
                no_stacks()
            }
        }
    }

    /// Input channels of the first layer: `3·H` (the image's RGB planes stacked).
    pub fn input_channels(&self) -> usize {
        3 * self.height
    }

    /// DT-FCN: dilation of hidden layer `l` (0-based): `w^l`, i.e. the thesis' `d = w^(l−1)`
    /// 1-based.
    pub fn dilation(&self, layer: usize) -> usize {
        self.width.pow(layer as u32)
    }

    /// DT-FCN: every convolution, hidden layers then the 1 × 1 classifier.
    pub fn layers(&self) -> Vec<LayerShape> {
        let mut inputs = self.input_channels();
        let mut out = Vec::with_capacity(self.filters.len() + 1);
        for (l, &f) in self.filters.iter().enumerate() {
            out.push(LayerShape::same(inputs, f, self.width, self.dilation(l)));
            inputs = f;
        }
        out.push(LayerShape::same(inputs, self.classes, 1, 1));
        out
    }

    /// Trainable parameters (thesis Table 7.1 and 7.2, `#P`).
    pub fn parameter_count(&self) -> usize {
        match self.kind {
            ArchKind::Dtfcn => self.layers().iter().map(LayerShape::parameters).sum(),
            _ => super::graph::Plan::new(self).map_or(0, |p| p.parameter_count()),
        }
    }

    /// Receptive field in frames: how many input frames one output frame can depend on. 0 for
    /// the Bi-LSTM, whose output depends on the whole take.
    pub fn receptive_field(&self) -> usize {
        match self.kind {
            // 1 + Σ (w − 1)·d (thesis eq. 7.14)
            ArchKind::Dtfcn => 1 + self.layers().iter().map(|l| (l.width - 1) * l.dilation).sum::<usize>(),
            _ => super::graph::Plan::new(self).map_or(0, |p| p.receptive_field()),
        }
    }

    /// Multiply-adds × 2 per frame of inference, ignoring edges (and, for the Bi-LSTM, gate
    /// nonlinearities).
    pub fn flops_per_frame(&self) -> usize {
        match self.kind {
            ArchKind::Dtfcn => self.layers().iter().map(|l| 2 * l.inputs * l.outputs * l.width).sum(),
            _ => super::graph::Plan::new(self).map_or(0, |p| p.flops_per_frame()),
        }
    }

    /// A one-line description for logs and reports.
    pub fn describe(&self) -> String {
        let rf = match self.receptive_field() {
            0 => "the whole take".to_string(),
            n => format!("{n} frames"),
        };
        let shape = match self.kind {
            ArchKind::Dtfcn => format!("w={}", self.width),
            ArchKind::Dilatedtcn => format!("{} stacks x {} blocks, {} filters, kernel {}", self.stacks, self.depth, self.filters[0], self.width),
            ArchKind::Edtcn => format!("filters {:?}, kernel {}", self.filters, self.width),
            ArchKind::Ffn => format!("hidden {:?}", self.filters),
            ArchKind::Bilstm => format!("{} units per direction", self.filters[0]),
        };
        format!("{} {shape} ({} parameters, receptive field {rf}, input {})", self.kind.display_name(), self.parameter_count(), match self.input_range {
            InputRange::Bytes => "0..255",
            InputRange::Symmetric => "-1..1",
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_7_2_parameter_counts() {
        let count = |k| Architecture::default_for(k, 10).parameter_count();
        assert_eq!(count(ArchKind::Bilstm), 378_634);
        assert_eq!(count(ArchKind::Edtcn), 1_613_770);
        assert_eq!(count(ArchKind::Dilatedtcn), 388_874);
        assert_eq!(count(ArchKind::Dtfcn), 663_562);
        assert_eq!(count(ArchKind::Ffn), 672 * 512 + 512 + 512 * 512 + 512 + 512 * 10 + 10);
        assert_eq!(Architecture::thesis(1, 10).parameter_count(), 225_290);
    }

    #[test]
    fn every_default_validates_and_bad_shapes_do_not() {
        for k in ArchKind::ALL {
            Architecture::default_for(k, 10).validate().unwrap();
            assert_eq!(ArchKind::parse(k.id()).unwrap(), k);
        }
        assert!(ArchKind::parse("cnn").is_err());
        assert!(Architecture { width: 3, ..Architecture::default_for(ArchKind::Ffn, 10) }.validate().is_err());
        assert!(Architecture { stacks: 0, ..Architecture::default_for(ArchKind::Dilatedtcn, 10) }.validate().is_err());
        assert!(Architecture { filters: vec![64, 64], ..Architecture::default_for(ArchKind::Bilstm, 10) }.validate().is_err());
        assert!(Architecture { width: 24, ..Architecture::default_for(ArchKind::Edtcn, 10) }.validate().is_err());
    }

    #[test]
    fn a_dtfcn_card_serializes_as_before() {
        let json = serde_json::to_value(Architecture::thesis(3, 10)).unwrap();
        assert_eq!(json, serde_json::json!({"width": 3, "height": 224, "filters": [64, 64, 128, 256, 512], "classes": 10}));
        let back: Architecture = serde_json::from_value(json).unwrap();
        assert_eq!(back, Architecture::thesis(3, 10));
        let lstm = serde_json::to_value(Architecture::default_for(ArchKind::Bilstm, 10)).unwrap();
        assert_eq!(lstm["kind"], "bilstm");
        assert_eq!(lstm["input_range"], "symmetric");
    }
}
