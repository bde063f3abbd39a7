//! `motionlake compact`: fewer part files, the same rows.

mod common;

use std::process::Command;

use motionlake::lake::Lake;

#[test]
fn compaction_keeps_every_row_and_merges_the_parts() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let bin = || Command::new(env!("CARGO_BIN_EXE_motionlake"));
    let ok = |c: &mut Command| {
        let out = c.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    ok(bin().args(["index", "--quiet", "--jobs", "2", "--lake"]).arg(&lake_dir).arg(common::sample_data()));
    ok(bin().args(["labels", "auto", "--lake"]).arg(&lake_dir));
    let lake = Lake::open(&lake_dir).unwrap();
    let tables = ["sequences", "frames", "motion_images", "joint_maps", "skeletons", "labels"];
    let before: Vec<(usize, Vec<String>)> = tables.iter().map(|t| (lake.table_files(t).unwrap().len(), common::sorted_rows(&lake, t))).collect();
    assert!(before.iter().any(|(files, _)| *files > 1), "the two workers should have left several parts");

    let text = ok(bin().args(["compact", "--lake"]).arg(&lake_dir));
    assert!(text.contains("frames"), "{text}");
    for (t, (files, rows)) in tables.iter().zip(&before) {
        let after = lake.table_files(t).unwrap().len();
        assert!(after <= 1.max(*files) && (after == 1 || *files <= 1), "{t}: {files} → {after} files");
        assert_eq!(&common::sorted_rows(&lake, t), rows, "{t}: rows changed");
    }
    // Compacting again has nothing to do.
    assert!(ok(bin().args(["compact", "--lake"]).arg(&lake_dir)).contains("nothing to compact"));
}
