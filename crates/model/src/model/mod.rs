//! The segmentation models: the DT-FCN of thesis ch. 7 ([`dtfcn`]) and the benchmarks it is
//! compared with ([`graph`]: Dense-FFN, ED-TCN, DilatedTCN, Bi-LSTM), behind one [`Net`]; their
//! training ([`train`]), ONNX export ([`onnx`]) and inference through ONNX Runtime ([`runtime`]).
//!
//! Training runs on our own forward/backward passes (exact, gradient-checked in `f64`); inference
//! runs the exported ONNX graph, so the file a user ships is the model the lake was segmented with.

pub mod arch;
pub mod calibrate;
pub mod card;
pub mod config;
pub mod crossdata;
pub mod dtfcn;
pub mod experiment;
pub mod graph;
pub mod input;
pub mod lstm;
pub mod net;
pub mod onnx;
pub mod ops;
pub mod runtime;
pub mod train;

pub use card::ModelCard;
pub use arch::{ArchKind, Architecture, InputRange};
pub use dtfcn::{DtFcn, Network};
pub use net::{Model, Net};

/// Anything that goes wrong building, training, exporting or running a model.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ModelError {
    /// What went wrong, for people.
    pub message: String,
}

impl ModelError {
    /// An error with a message.
    pub fn new(message: impl Into<String>) -> ModelError {
        ModelError { message: message.into() }
    }
}
