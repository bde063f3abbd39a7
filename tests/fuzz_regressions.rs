//! Replays each fuzz target's corpus, `tests/fixtures/fuzz/<target>/`, through the entry point the
//! fuzz target calls (`motionlake::fuzzing`): every input must be handled (an error is fine)
//! without a panic or a hang. What the inputs are and how they were made is in
//! `tests/fixtures/fuzz/README.md`.
//!
//! Each test also checks that it replayed every input of its folder (every file except
//! `README.md`), and at least the number of inputs the corpus had when it was made, so that an
//! emptied or misplaced folder fails instead of passing with nothing replayed.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Longest one input may take (the slowest, a glTF, takes milliseconds in a release build).
const MAX_PER_INPUT: Duration = Duration::from_secs(20);

/// The input files of a target's folder: every plain file but `README.md`, sorted.
fn inputs(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.unwrap_or_else(|e| panic!("{}: {e}", dir.display())).path();
        assert!(path.is_file(), "{}: the corpus is flat; a folder would not be replayed", path.display());
        if path.file_name().is_some_and(|n| n != "README.md") {
            files.push(path);
        }
    }
    files.sort();
    files
}

/// Runs every input of `folder` (below tests/fixtures/fuzz/) through `run`; returns how many ran.
fn replay(folder: &str, run: fn(&[u8])) -> usize {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz").join(folder);
    let mut replayed = 0;
    for path in inputs(&dir) {
        let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let started = Instant::now();
        let outcome = std::panic::catch_unwind(|| run(&data));
        assert!(outcome.is_ok(), "{folder}: {} panics", path.display());
        assert!(started.elapsed() < MAX_PER_INPUT, "{folder}: {} takes {:?}", path.display(), started.elapsed());
        replayed += 1;
    }
    replayed
}

/// Replays `target` and checks the count against the folder and against `min`.
fn check(target: &str, run: fn(&[u8]), min: usize) {
    let replayed = replay(target, run);
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz").join(target);
    let present = std::fs::read_dir(&dir).unwrap().flatten().filter(|e| e.file_name() != "README.md").count();
    assert_eq!(replayed, present, "{target}: replayed {replayed} of the {present} inputs in {}", dir.display());
    assert!(replayed >= min, "{target}: only {replayed} inputs in {}, the corpus had at least {min}", dir.display());
}

#[test]
fn bvh_corpus_replays_without_panic() {
    check("bvh", motionlake::fuzzing::bvh, MIN_BVH);
}

#[test]
fn gltf_corpus_replays_without_panic() {
    check("gltf", motionlake::fuzzing::gltf, MIN_GLTF);
}

#[test]
fn archive_corpus_replays_without_panic() {
    check("archive", motionlake::fuzzing::archive, MIN_ARCHIVE);
}

#[test]
fn labels_csv_corpus_replays_without_panic() {
    check("labels_csv", motionlake::fuzzing::labels_csv, MIN_LABELS_CSV);
}

#[test]
fn labels_json_corpus_replays_without_panic() {
    check("labels_json", motionlake::fuzzing::labels_json, MIN_LABELS_JSON);
}

#[test]
fn labels_parquet_corpus_replays_without_panic() {
    check("labels_parquet", motionlake::fuzzing::labels_parquet, MIN_LABELS_PARQUET);
}

#[test]
fn node_map_corpus_replays_without_panic() {
    check("node_map", motionlake::fuzzing::node_map, MIN_NODE_MAP);
}

#[test]
fn joint_map_corpus_replays_without_panic() {
    check("joint_map", motionlake::fuzzing::joint_map, MIN_JOINT_MAP);
}

#[test]
fn ranges_corpus_replays_without_panic() {
    check("ranges", motionlake::fuzzing::ranges, MIN_RANGES);
}

#[test]
fn pipeline_corpus_replays_without_panic() {
    check("pipeline", motionlake::fuzzing::pipeline, MIN_PIPELINE);
}

// How many inputs each folder had when it was last made (scripts/fuzz-seeds.sh, plus what
// `MERGE=1 scripts/fuzz.sh` added); a folder with fewer has lost inputs.
const MIN_BVH: usize = 229;
const MIN_GLTF: usize = 125;
const MIN_ARCHIVE: usize = 101;
const MIN_LABELS_CSV: usize = 83;
const MIN_LABELS_JSON: usize = 178;
const MIN_LABELS_PARQUET: usize = 52;
const MIN_NODE_MAP: usize = 166;
const MIN_JOINT_MAP: usize = 212;
const MIN_RANGES: usize = 275;
const MIN_PIPELINE: usize = 56;
