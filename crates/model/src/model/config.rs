//! The settings of `motionlake train`: the keys of a `--config` TOML file and the command line's
//! flags, one struct with one validation.
//!
//! Every value is optional, so that a file and a command line can be layered
//! ([`TrainConfig::over`]: the command line wins) before the defaults fill the rest.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::input::{Augmentation, DEFAULT_FRAME_RATE};
use super::train::TrainOptions;
use super::{ArchKind, Architecture, InputRange};
use crate::config::ConfigError;
use crate::labels::contact;
use crate::labels::table::SourceRef;
use crate::labels::vocab::DEFAULT_MAP;

const STAGE: &str = "train";

/// What to train on, which network, and how.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The lake to read (needs motion images and a label source).
    #[arg(long, value_name = "DIR")]
    pub lake: Option<PathBuf>,

    /// The label source to learn, as `graph --source` names one [default: auto:contact-v2].
    #[arg(long, value_name = "SOURCE")]
    pub labels: Option<String>,

    /// Read --labels verbatim as a source of this table.
    #[arg(long, value_name = "TABLE")]
    pub labels_table: Option<String>,

    /// Classes: a built-in map (walk-3, walk-7, mixed-3, mixed-5, mixed-6, mixed-10) or a TOML
    /// file [default: mixed-10].
    #[arg(long, value_name = "MAP")]
    pub label_map: Option<String>,

    /// Where to write the model (ONNX).
    #[arg(short, long, value_name = "FILE")]
    pub output: Option<PathBuf>,

    /// Network family [default: dtfcn].
    #[arg(long, value_name = "ARCH", value_enum)]
    pub arch: Option<ArchKind>,

    /// Kernel width: DT-FCN's w (odd), ED-TCN's (odd), DilatedTCN's [default: 3, 25, 2].
    #[arg(long, value_name = "W")]
    pub width: Option<usize>,

    /// Layer sizes, comma-separated: DT-FCN filters per hidden layer, FFN hidden widths, ED-TCN
    /// encoder filters, DilatedTCN filters, Bi-LSTM units [default: 64,64,128,256,512 | 512,512 |
    /// 64,96 | 64 | 64].
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub filters: Option<Vec<usize>>,

    /// Input scaling: bytes (0..255) or symmetric ([-1, 1]) [default: bytes for dtfcn,
    /// symmetric for the others].
    #[arg(long, value_name = "RANGE", value_enum)]
    pub input_range: Option<InputRange>,

    /// Class-balanced frames: each epoch scores as many random frames per class as the rarest
    /// class has (thesis §5.2.2).
    #[arg(long)]
    #[serde(default)]
    pub balance: bool,

    /// Put every take on this frame rate's time base before the network, and record it in the
    /// model: `segment` then resamples each take to it and maps the results back onto the take's
    /// own frames [default: 30].
    #[arg(long, value_name = "FPS", conflicts_with = "native_rate")]
    pub frame_rate: Option<f64>,

    /// No time base: train and segment every take at its own frame rate (models before 0.1
    /// worked so).
    #[arg(long)]
    #[serde(default)]
    pub native_rate: bool,

    /// Do not mirror takes in training (by default half the takes of every epoch are mirrored:
    /// left and right joints and classes swapped).
    #[arg(long)]
    #[serde(default)]
    pub no_mirror: bool,

    /// Also play half the takes backwards in training, labelled again by the contact labeller on
    /// the reversed motion (labels from elsewhere: reversed, with begin and end steps, reach and
    /// retrieve swapped) [default: off; docs/cross-dataset/reverse-and-still has why].
    #[arg(long)]
    #[serde(default)]
    pub reverse: bool,

    /// Also hold the legs of a quarter of the takes still in training, their steps and turns
    /// relabelled none [default: off; docs/cross-dataset/reverse-and-still has why].
    #[arg(long)]
    #[serde(default)]
    pub still_legs: bool,

    /// Speed factors, drawn per take and epoch, log-uniform in LO,HI [default: 0.8,1.25].
    #[arg(long, value_name = "LO,HI", value_delimiter = ',', num_args = 2, conflicts_with = "no_speed")]
    pub speed: Option<Vec<f64>>,

    /// Do not change the speed of takes in training.
    #[arg(long)]
    #[serde(default)]
    pub no_speed: bool,

    /// Gaussian noise on every position in training, σ in leg lengths [default: 0, off].
    #[arg(long, value_name = "SIGMA")]
    pub noise: Option<f64>,

    /// Passes over the training takes [default: 100].
    #[arg(long, value_name = "N")]
    pub epochs: Option<usize>,

    /// Takes per optimizer step [default: 8].
    #[arg(long, value_name = "N")]
    pub batch: Option<usize>,

    /// Adam's learning rate [default: 0.001].
    #[arg(long, value_name = "RATE")]
    pub learning_rate: Option<f64>,

    /// Dropout rate [default: 0.5 for dtfcn (before the classifier), 0.3 spatial for edtcn and
    /// dilatedtcn (Lea et al.), 0 for ffn and bilstm].
    #[arg(long, value_name = "P")]
    pub dropout: Option<f64>,

    /// Seed for weights, shuffling, dropout and the split [default: 1].
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,

    /// Hold out this fraction of the takes (0 trains on all) [default: 0.2].
    #[arg(long, value_name = "FRACTION")]
    pub holdout: Option<f64>,

    /// K-fold cross-validation by take before training the exported model on all takes.
    #[arg(long, value_name = "K", conflicts_with = "holdout")]
    pub folds: Option<usize>,

    /// Only these takes (sequence_id or a unique part of "source_path clip"); repeatable.
    #[arg(long, value_name = "ID")]
    #[serde(default)]
    pub sequence: Vec<String>,

    /// Free text for people, in a file only.
    #[arg(skip)]
    pub description: Option<String>,
}

impl TrainConfig {
    /// Reads a `--config` file: keys and types (an unknown key names its line), not values.
    pub fn load(path: &Path) -> Result<TrainConfig, ConfigError> {
        let origin = path.display();
        let text = crate::config::read_settings_file(path).map_err(|e| ConfigError::new(STAGE, "", format!("reading {origin}: {e}")))?;
        let mut c: TrainConfig = toml::from_str(&text).map_err(|e| ConfigError::new(STAGE, "", format!("{origin}: {}", crate::limits::clip_lines(&e.to_string(), 160, 12))))?;
        // An empty lake path means "none given" (the command line must say it).
        if c.lake.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            c.lake = None;
        }
        Ok(c)
    }

    /// These settings over `file`'s: every value given here wins, the rest come from `file`.
    /// A fold count here drops the file's hold-out fraction and the other way round, since the
    /// two exclude each other.
    pub fn over(self, file: TrainConfig) -> TrainConfig {
        let (folds, holdout) = match (self.folds, self.holdout) {
            (None, None) => (file.folds, file.holdout),
            given => given,
        };
        TrainConfig {
            lake: self.lake.or(file.lake),
            labels: self.labels.or(file.labels),
            labels_table: self.labels_table.or(file.labels_table),
            label_map: self.label_map.or(file.label_map),
            output: self.output.or(file.output),
            arch: self.arch.or(file.arch),
            width: self.width.or(file.width),
            filters: self.filters.or(file.filters),
            input_range: self.input_range.or(file.input_range),
            balance: self.balance || file.balance,
            frame_rate: if self.native_rate { None } else { self.frame_rate.or(file.frame_rate) },
            native_rate: self.native_rate || (self.frame_rate.is_none() && file.native_rate),
            no_mirror: self.no_mirror || file.no_mirror,
            reverse: self.reverse || file.reverse,
            still_legs: self.still_legs || file.still_legs,
            no_speed: self.no_speed || (self.speed.is_none() && file.no_speed),
            speed: if self.no_speed { None } else { self.speed.or(file.speed) },
            noise: self.noise.or(file.noise),
            epochs: self.epochs.or(file.epochs),
            batch: self.batch.or(file.batch),
            learning_rate: self.learning_rate.or(file.learning_rate),
            dropout: self.dropout.or(file.dropout),
            seed: self.seed.or(file.seed),
            holdout,
            folds,
            sequence: if self.sequence.is_empty() { file.sequence } else { self.sequence },
            description: self.description.or(file.description),
        }
    }

    /// Checks the values that need no lake: counts, rates, fractions and the network's shape.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key: &'static str, message: String| ConfigError::new(STAGE, key, message);
        let o = self.options();
        if o.epochs == 0 {
            return Err(bad("epochs", "must be at least 1".into()));
        }
        if o.batch == 0 {
            return Err(bad("batch", "must be at least 1".into()));
        }
        if !(o.learning_rate.is_finite() && o.learning_rate > 0.0) {
            return Err(bad("learning_rate", format!("must be a positive number, not {}", o.learning_rate)));
        }
        if let Some(p) = o.dropout.filter(|p| !(0.0..1.0).contains(p)) {
            return Err(bad("dropout", format!("must be at least 0 and below 1, not {p}")));
        }
        if let Some(r) = self.frame_rate.filter(|r| !(r.is_finite() && *r > 0.0 && *r <= 1000.0)) {
            return Err(bad("frame_rate", format!("must be a rate above 0 and at most 1000 fps, not {r}")));
        }
        if self.speed.as_ref().is_some_and(|s| s.len() != 2) {
            return Err(bad("speed", "takes two factors, LO,HI".into()));
        }
        o.augment.validate().map_err(|e| bad(if self.noise.is_some() && o.augment.noise != 0.0 { "noise" } else { "speed" }, e.to_string()))?;
        if let Some(f) = self.holdout.filter(|f| !(0.0..1.0).contains(f)) {
            return Err(bad("holdout", format!("must be a fraction at least 0 and below 1, not {f}")));
        }
        if let Some(k) = self.folds.filter(|&k| k < 2) {
            return Err(bad("folds", format!("must be at least 2, not {k}")));
        }
        // The shape, for any image height and class count (the lake decides both).
        self.architecture(224, 10).validate().map_err(|e| bad(if self.filters.is_some() { "filters" } else { "width" }, e.to_string()))?;
        Ok(())
    }

    /// The label source: `labels` in the one grammar of sources, or verbatim in `labels_table`.
    pub fn source(&self) -> SourceRef {
        let name = self.labels.clone().unwrap_or_else(|| contact::SOURCE.to_string());
        match &self.labels_table {
            Some(table) => SourceRef::in_table(table.clone(), name),
            None => SourceRef::parse(&name),
        }
    }

    /// The label map's name or file.
    pub fn label_map(&self) -> &str {
        self.label_map.as_deref().unwrap_or(DEFAULT_MAP)
    }

    /// The time base: `frame_rate`, else [`DEFAULT_FRAME_RATE`], or `None` with `native_rate`.
    pub fn frame_rate(&self) -> Option<f64> {
        (!self.native_rate).then(|| self.frame_rate.unwrap_or(DEFAULT_FRAME_RATE))
    }

    /// The augmentation: [`Augmentation::recipe`] less what is turned off, plus reversal and held
    /// legs where asked; none with `balance`, whose per-epoch frame draw needs every take's frames
    /// as they are.
    pub fn augmentation(&self) -> Augmentation {
        if self.balance {
            return Augmentation::default();
        }
        let recipe = Augmentation::recipe();
        let speed = match (&self.speed, self.no_speed) {
            (_, true) => [1.0, 1.0],
            (Some(s), false) if s.len() == 2 => [s[0], s[1]],
            _ => recipe.speed,
        };
        Augmentation { mirror: recipe.mirror && !self.no_mirror, reverse: recipe.reverse || self.reverse, still: recipe.still || self.still_legs, speed, noise: self.noise.unwrap_or(recipe.noise) }
    }

    /// The training options, defaults filled in.
    pub fn options(&self) -> TrainOptions {
        let defaults = TrainOptions::default();
        TrainOptions {
            augment: self.augmentation(),
            epochs: self.epochs.unwrap_or(defaults.epochs),
            batch: self.batch.unwrap_or(defaults.batch),
            learning_rate: self.learning_rate.unwrap_or(defaults.learning_rate),
            dropout: self.dropout,
            balance: self.balance,
            seed: self.seed.unwrap_or(defaults.seed),
            ..defaults
        }
    }

    /// The network family.
    pub fn kind(&self) -> ArchKind {
        self.arch.unwrap_or_default()
    }

    /// The network for images of `height` rows and `classes` classes, at the configured width.
    pub fn architecture(&self, height: usize, classes: usize) -> Architecture {
        self.architecture_with_width(height, classes, None)
    }

    /// [`TrainConfig::architecture`] at another kernel width (the receptive-field study).
    pub fn architecture_with_width(&self, height: usize, classes: usize, width: Option<usize>) -> Architecture {
        let base = Architecture::default_for(self.kind(), classes);
        Architecture {
            width: width.or(self.width).unwrap_or(base.width),
            height,
            filters: self.filters.clone().unwrap_or_else(|| base.filters.clone()),
            classes,
            input_range: self.input_range.unwrap_or(base.input_range),
            ..base
        }
    }

    /// The hold-out fraction (0.2 unless given).
    pub fn holdout_fraction(&self) -> f64 {
        self.holdout.unwrap_or(0.2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_command_line_wins_over_the_file_and_folds_exclude_holdout() {
        let file = TrainConfig { epochs: Some(150), batch: Some(4), folds: Some(5), labels: Some("auto:contact-v2".into()), ..TrainConfig::default() };
        let line = TrainConfig { epochs: Some(2), holdout: Some(0.3), ..TrainConfig::default() };
        let c = line.over(file.clone());
        assert_eq!((c.epochs, c.batch, c.folds, c.holdout), (Some(2), Some(4), None, Some(0.3)));
        assert_eq!(TrainConfig::default().over(file.clone()), file, "an empty command line keeps the file");
    }

    #[test]
    fn time_base_and_augmentation_default_on_and_turn_off() {
        let c = TrainConfig::default();
        assert_eq!((c.frame_rate(), c.options().augment), (Some(30.0), Augmentation::recipe()));
        let off = TrainConfig { native_rate: true, no_mirror: true, no_speed: true, ..TrainConfig::default() };
        assert_eq!((off.frame_rate(), off.options().augment.is_off()), (None, true));
        let file = TrainConfig { native_rate: true, speed: Some(vec![0.9, 1.1]), ..TrainConfig::default() };
        let line = TrainConfig { frame_rate: Some(60.0), ..TrainConfig::default() };
        let c = line.over(file);
        assert_eq!((c.frame_rate(), c.options().augment.speed), (Some(60.0), [0.9, 1.1]), "a rate on the line beats the file's native_rate");
        assert!(TrainConfig { balance: true, ..TrainConfig::default() }.options().augment.is_off());
        let more = TrainConfig::default().over(TrainConfig { reverse: true, still_legs: true, ..TrainConfig::default() }).options().augment;
        assert_eq!(more, Augmentation { reverse: true, still: true, ..Augmentation::recipe() }, "reversal and held legs are opt-in, from the file too");
        assert!(TrainConfig { speed: Some(vec![2.0, 1.0]), ..TrainConfig::default() }.validate().is_err());
        assert!(TrainConfig { frame_rate: Some(0.0), ..TrainConfig::default() }.validate().is_err());
    }

    #[test]
    fn the_shipped_recipe_parses_and_is_valid() {
        let c = TrainConfig::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../pipelines/train-sample.toml"))).unwrap();
        assert_eq!(c.validate(), Ok(()));
        assert_eq!((c.options().epochs, c.source().to_string()), (150, "auto:contact-v2".to_string()));
    }

    #[test]
    fn values_training_cannot_use_name_their_key() {
        let cases: [(TrainConfig, &str); 6] = [
            (TrainConfig { epochs: Some(0), ..TrainConfig::default() }, "[train] epochs (--epochs) must be at least 1"),
            (TrainConfig { learning_rate: Some(-1.0), ..TrainConfig::default() }, "[train] learning_rate (--learning-rate) must be a positive number"),
            (TrainConfig { dropout: Some(1.0), ..TrainConfig::default() }, "[train] dropout (--dropout) must be at least 0 and below 1"),
            (TrainConfig { holdout: Some(1.5), ..TrainConfig::default() }, "[train] holdout (--holdout)"),
            (TrainConfig { folds: Some(1), ..TrainConfig::default() }, "[train] folds (--folds) must be at least 2"),
            (TrainConfig { width: Some(2), ..TrainConfig::default() }, "[train] width (--width)"),
        ];
        for (c, expected) in cases {
            let e = c.validate().expect_err(expected).to_string();
            assert!(e.starts_with(expected), "{e}");
        }
    }
}
