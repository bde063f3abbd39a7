//! motionlake's exports: motion graphs, cut BVH clips, DFKI Morphable Graphs packages, pictures
//! and the run report ([`exports`]).
#![deny(missing_docs)]

// Upstream modules under the names the whole workspace uses (see motionlake-features).
use motionlake_decode::{archive, config, crawl, decode, limits, motion};
use motionlake_features::{features, kinematics};
use motionlake_labels::labels;
use motionlake_lake::lake;

pub mod exports;
