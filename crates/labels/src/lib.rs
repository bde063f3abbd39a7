//! motionlake's labels: vocabularies and label maps, the contact auto-labeller, import,
//! evaluation, label noise and label pictures ([`labels`]).
#![deny(missing_docs)]

// Upstream modules under the names the whole workspace uses (see motionlake-features).
use motionlake_decode::{config, limits, motion};
use motionlake_features::{features, kinematics};
use motionlake_lake::lake;

pub mod labels;
