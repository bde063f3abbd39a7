//! motionlake: motion-capture archives (BVH, glTF) in, a queryable Parquet motion lake out.
//!
//! The flow is one-way and the modules follow it:
//! [`crawl`] → [`decode`] ([`decode::bvh`], [`decode::gltf`]) → [`kinematics`] → [`features`] →
//! [`lake`]; then [`labels`] → [`model`] → [`segments`] → [`exports`] (motion graphs, Morphable
//! Graphs packages). [`index`] wires the first stages together for `motionlake index`, and [`pipeline`] runs
//! a pipeline file's stages in order. The in-memory model shared by all
//! stages is [`motion`]; its module doc states units, axes and quaternion order once.
//!
//! Each stage is a crate of its own (`crates/`); this crate gathers them under one name, so that
//! `motionlake::decode::bvh` is the decoder wherever it lives, and holds the command line.
#![deny(missing_docs)]

pub use motionlake_decode::{archive, config, crawl, decode, limits, motion};
pub use motionlake_features::{features, kinematics};
pub use motionlake_lake::{index, lake};
pub use motionlake_labels::labels;
pub use motionlake_model::{model, segments};
pub use motionlake_exports::exports;
pub use motionlake_random as random;
pub use motionlake_viz as viz;
pub use motionlake_view as view;
pub mod pipeline;
#[doc(hidden)]
pub mod fuzzing;
