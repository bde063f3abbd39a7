//! motionlake: motion-capture archives (BVH, glTF) in, a queryable Parquet motion lake out.
//!
//! The flow is one-way and the modules follow it:
//! [`crawl`] → [`decode`] ([`decode::bvh`], [`decode::gltf`]) → [`kinematics`] → [`features`] →
//! [`lake`]; then [`labels`] → [`model`] → [`segments`] → [`exports`] (motion graphs, Morphable
//! Graphs packages). [`index`] wires the first stages together for `motionlake index`. The in-memory model shared by all
//! stages is [`motion`]; its module doc states units, axes and quaternion order once.
#![deny(missing_docs)]

pub mod decode;
pub mod exports;
pub mod features;
#[doc(hidden)]
pub mod fuzzing;
pub mod kinematics;
pub mod labels;
pub mod limits;
pub mod model;
pub mod motion;
pub mod segments;
pub mod archive;
pub mod crawl;
pub mod index;
pub mod lake;
