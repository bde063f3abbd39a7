//! motionlake's sources: what a take is ([`motion`]), how large an input may say it is
//! ([`limits`]), the decoders ([`decode::bvh`], [`decode::gltf`]), archives read in place
//! ([`archive`]), the crawler that finds takes under a root ([`crawl`]), and the error every
//! stage's settings give for a value it cannot use ([`config`]).
//!
//! This crate knows nothing of Parquet, models or pictures; everything downstream reads takes
//! through it.
#![deny(missing_docs)]

pub mod motion;
pub mod limits;
pub mod decode;
pub mod archive;
pub mod crawl;
pub mod config;
