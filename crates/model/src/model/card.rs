//! What a model file says about itself: everything inference needs to rebuild its input and
//! name its output, stored in the ONNX file's `metadata_props`.

use serde::{Deserialize, Serialize};

use super::dtfcn::Architecture;
use super::ModelError;

/// Format tag of the metadata; bumped when a key's meaning changes.
pub const CARD_FORMAT: &str = "motionlake-dtfcn/1";

/// The metadata of a trained DT-FCN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// [`CARD_FORMAT`].
    pub format: String,
    /// Content hash of weights and card (hex, 16 digits): the `model_id` of its predictions.
    pub model_id: String,
    /// Class names in output order.
    pub labels: Vec<String>,
    /// The label map the classes come from (`mixed-10`, a file name, ...).
    pub label_map: String,
    /// Network shape (width, H, filters, classes).
    pub architecture: Architecture,
    /// Receptive field in frames.
    pub receptive_field: usize,
    /// Canonical joint names in image row order (before the resize to H rows).
    pub canonical_joints: Vec<String>,
    /// Local frame of the image (`body`, `root`, `heading`).
    pub image_frame: String,
    /// Image scaling (`per_take` or `dataset`).
    pub image_scaling: String,
    /// Dataset ranges (leg lengths) when `image_scaling` is `dataset`: min then max per axis.
    pub dataset_ranges: Option<([f32; 3], [f32; 3])>,
    /// The frame rate the network works at: inference resamples each take to it and maps the
    /// probabilities back onto the take's own frames. `None` for models trained before the time
    /// base, which run every take at its own rate (and whose cards, without the key, hash as before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_rate: Option<f64>,
    /// The temperature its probabilities are read at ([`super::calibrate`]), fitted on held-out
    /// takes; `None` (as 1) for models trained without held-out takes or before calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f64>,
    /// Per class (in `labels` order), the shortest segment the Viterbi decoder makes, in
    /// seconds, learned from the training labels ([`crate::segments::decode::learned_min_seconds`]);
    /// `None` for models trained before, which decode with one minimum for every class.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_seconds: Option<Vec<f64>>,
    /// How it was trained: a free-form summary (takes, frames, epochs, seed, label source, metrics).
    pub training: serde_json::Value,
    /// The motionlake version that wrote it.
    pub motionlake_version: String,
}

impl ModelCard {
    /// Checks the card against itself: label count, shape.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.format != CARD_FORMAT {
            return Err(ModelError::new(format!("model format '{}' is not '{CARD_FORMAT}'", self.format)));
        }
        self.architecture.validate()?;
        if self.labels.len() != self.architecture.classes {
            return Err(ModelError::new(format!(
                "the model names {} labels but has {} output classes",
                self.labels.len(),
                self.architecture.classes
            )));
        }
        if let Some(r) = self.frame_rate.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(ModelError::new(format!("the model's frame rate {r} is not a positive number")));
        }
        if let Some(t) = self.temperature.filter(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(ModelError::new(format!("the model's temperature {t} is not a positive number")));
        }
        if let Some(m) = &self.min_seconds {
            if m.len() != self.labels.len() || m.iter().any(|s| !(s.is_finite() && *s > 0.0 && *s <= 3600.0)) {
                return Err(ModelError::new(format!("the model's minimum durations ({} values) must be one positive number of seconds per label ({})", m.len(), self.labels.len())));
            }
        }
        if self.receptive_field != self.architecture.receptive_field() {
            return Err(ModelError::new(format!("receptive field {} does not match the architecture's {}", self.receptive_field, self.architecture.receptive_field())));
        }
        Ok(())
    }
}
