//! Shared helpers for the `features_*` tests: corpus paths and loading takes.
//!
//! Included by the other test files with `mod features_common;`; as a test target of its own it
//! holds no tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use motionlake::decode::{self, DecodeOptions, Format};
use motionlake::limits::Limits;
use motionlake::motion::Take;

// The helpers every test crate shares; this file is included by the features tests and also
// builds as a target of its own, so it names the file rather than relying on the includer.
#[path = "common/mod.rs"]
pub mod common;
pub use common::corpus;

/// A file under `tests/fixtures/features/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/features").join(name)
}

/// Decodes a BVH file with the project's decoder.
pub fn load_bvh(path: &Path) -> Take {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    decode::bvh::decode(&bytes, &Limits::default()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Decodes a glTF/GLB file with the project's decoder.
pub fn load_gltf(path: &Path) -> Vec<Take> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    decode::decode(Format::Gltf, &bytes, path, &DecodeOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every `.bvh` file directly in a directory, sorted.
pub fn bvh_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|e| e == "bvh")).collect())
        .unwrap_or_default();
    v.sort();
    v
}
