//! motionlake's lake: Parquet tables with atomic commits, readers and writers ([`lake`]), and the
//! index stage that fills the first tables from archives ([`index`]).
#![deny(missing_docs)]

// Upstream modules under the names the whole workspace uses (see motionlake-features).
use motionlake_decode::{archive, config, crawl, decode, limits, motion};
use motionlake_features::{features, kinematics};

pub mod lake;
pub mod index;
