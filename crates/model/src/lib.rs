//! motionlake's model: the DT-FCN and its peer networks, training, ONNX export and inference
//! ([`model`]), and the segment stage that runs a model over the lake ([`segments`]).
#![deny(missing_docs)]

// Upstream modules under the names the whole workspace uses (see motionlake-features).
use motionlake_decode::{config, limits};
use motionlake_features::features;
use motionlake_labels::labels;
use motionlake_lake::lake;

pub mod model;
pub mod segments;
