//! motionlake's features: forward kinematics ([`kinematics`]) and what is computed from the
//! joint positions it gives: canonical joints, motion images, structure and pictures of them
//! ([`features`]).
#![deny(missing_docs)]

// Upstream modules under the names the whole workspace uses, so that a path such as
// `crate::motion::Take` reads the same in every crate.
use motionlake_decode::{limits, motion};

pub mod kinematics;
pub mod features;
