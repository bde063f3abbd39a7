//! Replays every input the fuzzers (scripts/fuzz.sh) ever found through the same entry points
//! the fuzz targets use: each must be handled (an error is fine) without a panic or a hang.

use std::path::Path;
use std::time::{Duration, Instant};

fn replay(target: &str, run: fn(&[u8])) -> usize {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/fuzz").join(target);
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())).flatten() {
        let path = entry.path();
        if path.extension().is_some_and(|e| e == "md") {
            continue;
        }
        let data = std::fs::read(&path).unwrap();
        let started = Instant::now();
        let outcome = std::panic::catch_unwind(|| run(&data));
        assert!(outcome.is_ok(), "{target}: {} panics", path.display());
        assert!(started.elapsed() < Duration::from_secs(20), "{target}: {} takes {:?}", path.display(), started.elapsed());
        n += 1;
    }
    n
}

#[test]
fn bvh_inputs_found_by_fuzzing() {
    replay("bvh", motionlake::fuzzing::bvh);
}

#[test]
fn gltf_inputs_found_by_fuzzing() {
    replay("gltf", motionlake::fuzzing::gltf);
}

#[test]
fn archive_inputs_found_by_fuzzing() {
    replay("archive", motionlake::fuzzing::archive);
}
