//! Memory stays bounded: indexing 5,000 files peaks within the same order as indexing 50.
//!
//! Alone in its own test binary, because it reads the peak RSS of its child processes
//! (getrusage(RUSAGE_CHILDREN)), which other tests' children would disturb.

use std::fmt::Write as _;
use std::fs;
use std::path::Path;
use std::process::Command;

/// A small, valid BVH file whose motion depends on `seed`: a 12-joint skeleton, 100 frames.
fn generated_bvh(seed: u64) -> String {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut s = String::from("HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    let joints = 11;
    for j in 0..joints {
        let _ = write!(s, "{}JOINT J{j}\n{}{{\n{}OFFSET 0 {:.3} 0\n{}CHANNELS 3 Zrotation Xrotation Yrotation\n", "\t".repeat(j + 1), "\t".repeat(j + 1), "\t".repeat(j + 2), 5.0 + next(), "\t".repeat(j + 2));
    }
    let _ = writeln!(s, "{}End Site\n{}{{\n{}OFFSET 0 1 0\n{}}}", "\t".repeat(joints + 1), "\t".repeat(joints + 1), "\t".repeat(joints + 2), "\t".repeat(joints + 1));
    for j in (0..joints).rev() {
        let _ = writeln!(s, "{}}}", "\t".repeat(j + 1));
    }
    s.push_str("}\nMOTION\nFrames: 100\nFrame Time: 0.0333333\n");
    for f in 0..100 {
        let _ = write!(s, "{:.3} 90 {:.3}", f as f64 * 0.5, next());
        for _ in 0..(3 + 3 * joints) {
            let _ = write!(s, " {:.3}", (next() - 0.5) * 40.0);
        }
        s.push('\n');
    }
    s
}

fn write_archive(dir: &Path, files: u64) {
    for k in 0..files {
        // Spread over folders like a real archive.
        let sub = dir.join(format!("batch{:03}", k / 500));
        fs::create_dir_all(&sub).unwrap();
        fs::write(sub.join(format!("take{k:05}.bvh")), generated_bvh(k)).unwrap();
    }
}

/// Peak resident set size of all waited-for children so far, in KiB (Linux).
fn children_max_rss_kib() -> i64 {
    // SAFETY: getrusage only writes into the struct we pass.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) };
    assert_eq!(rc, 0);
    usage.ru_maxrss
}

fn index(root: &Path, lake: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_motionlake")).args(["index", "--quiet", "--jobs", "2", "--lake"]).arg(lake).arg(root).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn indexing_5000_files_peaks_within_the_order_of_50() {
    let tmp = tempfile::tempdir().unwrap();
    let (small, large) = (tmp.path().join("small"), tmp.path().join("large"));
    write_archive(&small, 50);
    write_archive(&large, 5000);
    index(&small, &tmp.path().join("lake-small"));
    let after_small = children_max_rss_kib();
    index(&large, &tmp.path().join("lake-large"));
    // The maximum over both runs: if the large run peaked lower, this is the small run's peak.
    let after_large = children_max_rss_kib();
    eprintln!("peak RSS: 50 files {after_small} KiB, 5000 files ≤ {after_large} KiB");
    // Measured: 14 MB for 50 files, 50 MB for 5,000 (100× the files). What grows is the part
    // writers' buffered row groups, which are capped; a leak per file would be hundreds of MB.
    assert!(after_large < 10 * after_small, "5,000 files peaked at {after_large} KiB, 50 files at {after_small} KiB: not the same order");
}
