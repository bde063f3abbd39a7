//! Incremental, sharded and kill-safe indexing: the manifest, retraction, `--shard K/N` plus
//! `commit`, and `kill -9` at random moments. Each scenario's final lake is compared row for row
//! (sorted, run ids aside) with a clean single-process run over the same files.

mod common;

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use motionlake::index::IndexSummary;
use motionlake::labels::contact::{self, ContactParams};
use motionlake::lake::{read, Lake};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

fn index(root: &Path, lake: &Path) -> IndexSummary {
    common::index_dir(root, lake)
}

fn copy_sample(dir: &Path) -> Vec<PathBuf> {
    common::copy_sample(dir).1
}

fn ids_of(lake: &Lake, path_suffix: &str) -> HashSet<String> {
    read::sequences(lake).unwrap().into_iter().filter(|s| s.source_path.ends_with(path_suffix)).map(|s| s.sequence_id).collect()
}

fn label_ids(lake: &Lake) -> Vec<String> {
    common::strings(&lake.read_table("labels").unwrap(), "sequence_id").into_iter().flatten().collect()
}

/// The skeletons table holds every rig a take uses, each once (no joint twice), and no other.
fn assert_skeletons_are_the_used_rigs(lake: &Lake, when: &str) {
    let batches = lake.read_table("skeletons").unwrap();
    let ids: Vec<String> = common::strings(&batches, "skeleton_id").into_iter().flatten().collect();
    let joints = batches.iter().flat_map(|b| {
        let col = b.column_by_name("joint_index").expect("joint_index").clone();
        (0..b.num_rows()).map(move |i| common::cell(&col, i))
    });
    let mut keys: Vec<(String, String)> = ids.iter().cloned().zip(joints).collect();
    keys.sort();
    let rows = keys.len();
    keys.dedup();
    assert_eq!(keys.len(), rows, "{when}: a rig's joints are stored twice");
    let mut stored = ids;
    stored.sort();
    stored.dedup();
    let mut used: Vec<String> = common::strings(&lake.read_table("sequences").unwrap(), "skeleton_id").into_iter().flatten().collect();
    used.sort();
    used.dedup();
    assert!(!used.is_empty(), "{when}: no take has a skeleton");
    assert_eq!(stored, used, "{when}: the skeletons table is not the takes' rigs, each once");
}

#[test]
fn a_rig_no_take_uses_leaves_the_skeletons_table() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    fs::create_dir_all(&src).unwrap();
    // Two CMU takes of one subject share a rig; the games105 take has its own.
    for (set, name) in [("cmu", "16_20.bvh"), ("cmu", "16_27.bvh"), ("games105", "idle.bvh")] {
        fs::copy(common::sample_data().join(set).join(name), src.join(name)).unwrap();
    }
    let lake_dir = tmp.path().join("lake");
    let first = index(&src, &lake_dir);
    let lake = Lake::open(&lake_dir).unwrap();
    assert_eq!(first.skeletons, 2, "{first:?}");
    assert_skeletons_are_the_used_rigs(&lake, "first run");
    // A rerun that changes nothing keeps the table as it is.
    let again = index(&src, &lake_dir);
    assert_eq!(again.skeletons, 2);
    assert_skeletons_are_the_used_rigs(&lake, "unchanged rerun");
    // The only take of the games105 rig goes, and its rig with it; one CMU take goes, its rig stays.
    fs::remove_file(src.join("idle.bvh")).unwrap();
    fs::remove_file(src.join("16_27.bvh")).unwrap();
    let after = index(&src, &lake_dir);
    assert_eq!(after.skeletons, 1, "{after:?}");
    assert_skeletons_are_the_used_rigs(&lake, "after the deletions");
    // The rig comes back with its take, once.
    fs::copy(common::sample_data().join("games105/idle.bvh"), src.join("idle.bvh")).unwrap();
    let back = index(&src, &lake_dir);
    assert_eq!(back.skeletons, 2, "{back:?}");
    assert_skeletons_are_the_used_rigs(&lake, "after the additions");
}

#[test]
fn changed_deleted_added_and_touched_files_match_a_clean_run() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let files = copy_sample(&src);
    let lake_dir = tmp.path().join("lake");
    let first = index(&src, &lake_dir);
    let lake = Lake::open(&lake_dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let labels_before = label_ids(&lake);

    let name = |p: &PathBuf| p.file_name().unwrap().to_string_lossy().into_owned();
    let (changed, deleted, touched) = (&files[0], &files[1], &files[2]);
    let (changed_ids, deleted_ids, touched_ids) = (ids_of(&lake, &name(changed)), ids_of(&lake, &name(deleted)), ids_of(&lake, &name(touched)));
    assert!(!changed_ids.is_empty() && !deleted_ids.is_empty());
    // Changed: another take's bytes under this name. Deleted. Touched: same bytes, new mtime. Added.
    let other = files.iter().find(|f| f.extension().is_some_and(|x| x == "bvh") && *f != changed).unwrap();
    fs::copy(other, changed).unwrap();
    fs::remove_file(deleted).unwrap();
    let bytes = fs::read(touched).unwrap();
    std::thread::sleep(Duration::from_millis(20));
    fs::write(touched, bytes).unwrap();
    fs::copy(common::sample_data().join("games105/idle.bvh"), src.join("added-idle.bvh")).unwrap();

    let second = index(&src, &lake_dir);
    assert_eq!(second.files_deleted, 1);
    assert_eq!(second.files_touched, 1);
    assert_eq!(second.files, 3, "changed, added and touched files are read; the rest are not");
    assert_eq!(second.files_unchanged, first.files - 3);

    let clean_dir = tmp.path().join("clean");
    index(&src, &clean_dir);
    common::assert_same_lake(&lake, &Lake::open(&clean_dir).unwrap(), "after changes");

    // Labels of the changed and deleted takes are retracted; every other take keeps its labels.
    let gone: HashSet<&String> = changed_ids.iter().chain(&deleted_ids).collect();
    let labels_after = label_ids(&lake);
    assert!(labels_after.iter().all(|id| !gone.contains(id)), "labels of changed or deleted takes remain");
    let kept: Vec<&String> = labels_before.iter().filter(|id| !gone.contains(id)).collect();
    assert_eq!(labels_after.len(), kept.len(), "other takes keep exactly their labels");
    // The touched file's rows were not rewritten.
    let touched_runs: HashSet<String> = read::sequences(&lake).unwrap().into_iter().filter(|s| touched_ids.contains(&s.sequence_id)).map(|s| s.sequence_id).collect();
    assert_eq!(touched_runs, touched_ids);
    let runs = common::strings(&lake.read_table("sequences").unwrap(), "run_id");
    let ids = common::strings(&lake.read_table("sequences").unwrap(), "sequence_id");
    for (id, run) in ids.iter().zip(&runs) {
        if touched_ids.contains(id.as_ref().unwrap()) {
            assert_eq!(run.as_deref(), Some(first.run_id.as_str()), "a touched file keeps its rows");
        }
    }
}

#[test]
fn three_shards_committed_equal_one_process() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let files = copy_sample(&src);
    let lake_dir = tmp.path().join("lake");
    let stage = |k: u32| {
        bin().args(["index", "-q", "-j", "1", "--shard", &format!("{k}/3"), "--lake"]).arg(&lake_dir).arg(&src).stdout(Stdio::null()).spawn().unwrap()
    };
    // Two of three staged: commit refuses and names the missing shard; nothing is published.
    for mut child in [stage(1), stage(3)] {
        assert!(child.wait().unwrap().success());
    }
    let early = bin().args(["commit", "--lake"]).arg(&lake_dir).output().unwrap();
    assert_eq!(early.status.code(), Some(2));
    let err = String::from_utf8_lossy(&early.stderr);
    assert!(err.contains("2/3") && err.contains("not staged"), "{err}");
    assert!(Lake::open(&lake_dir).unwrap().read_table("sequences").unwrap().is_empty());
    assert!(stage(2).wait().unwrap().success());
    let out = bin().args(["commit", "--json", "--lake"]).arg(&lake_dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["files"].as_u64(), Some(files.len() as u64));
    assert_eq!(summary["shard"], "3 shards");

    let single_dir = tmp.path().join("single");
    index(&src, &single_dir);
    let (sharded, single) = (Lake::open(&lake_dir).unwrap(), Lake::open(&single_dir).unwrap());
    common::assert_same_lake(&sharded, &single, "3 shards");
    assert_skeletons_are_the_used_rigs(&sharded, "3 shards");
    assert!(!lake_dir.join(".lake/shards/1of3").exists(), "committed shards are cleaned up");

    // Incremental across shards too: change one file, delete another, stage and commit again.
    fs::copy(common::sample_data().join("games105/idle.bvh"), &files[0]).unwrap();
    fs::remove_file(&files[1]).unwrap();
    for mut child in [stage(1), stage(2), stage(3)] {
        assert!(child.wait().unwrap().success());
    }
    assert!(bin().args(["commit", "--json", "--lake"]).arg(&lake_dir).output().unwrap().status.success());
    index(&src, &single_dir);
    common::assert_same_lake(&Lake::open(&lake_dir).unwrap(), &Lake::open(&single_dir).unwrap(), "3 shards, second night");
    assert_skeletons_are_the_used_rigs(&Lake::open(&lake_dir).unwrap(), "3 shards, second night");
}

/// Every published table reads back whole.
fn assert_readable(lake_dir: &Path) -> usize {
    let lake = Lake::open(lake_dir).unwrap();
    for table in lake.published_tables().unwrap() {
        lake.read_table(&table).unwrap_or_else(|e| panic!("{table} unreadable after kill: {e}"));
    }
    common::rows(&lake.read_table("sequences").unwrap())
}

#[test]
fn kill_9_at_random_moments_then_rerun_matches_a_clean_run() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    let files = copy_sample(&src);
    // Make the run long enough to be killed inside: more copies of the sample under one root.
    for copy in 0..3 {
        for f in &files {
            fs::copy(f, src.join(format!("copy{copy}-{}", f.file_name().unwrap().to_string_lossy()))).unwrap();
        }
    }
    let lake_dir = tmp.path().join("lake");
    let run = || bin().args(["index", "-q", "-j", "2", "--lake"]).arg(&lake_dir).arg(&src).stdout(Stdio::null()).spawn().unwrap();
    // --force makes every killed run redo all the work, so each kill lands inside real work.
    let forced = || bin().args(["index", "-q", "-j", "2", "--force", "--lake"]).arg(&lake_dir).arg(&src).stdout(Stdio::null()).spawn().unwrap();

    // A clean run's duration sets the kill points (an earlier published state exists from the
    // first night: half the files).
    let half = tmp.path().join("half");
    fs::create_dir_all(&half).unwrap();
    let clean_dir = tmp.path().join("clean");
    let t0 = Instant::now();
    assert!(bin().args(["index", "-q", "-j", "2", "--lake"]).arg(&clean_dir).arg(&src).output().unwrap().status.success());
    let full = t0.elapsed();

    // Night one: a part of the archive, published.
    let mut all: Vec<PathBuf> = fs::read_dir(&src).unwrap().flatten().map(|e| e.path()).collect();
    all.sort();
    let held_back: Vec<PathBuf> = all.iter().skip(all.len() / 2).cloned().collect();
    for f in &held_back {
        fs::rename(f, half.join(f.file_name().unwrap())).unwrap();
    }
    assert!(run().wait().unwrap().success());
    let published = assert_readable(&lake_dir);
    for f in &held_back {
        fs::rename(half.join(f.file_name().unwrap()), f).unwrap();
    }

    // Night two, killed again and again at pseudo-random moments (fixed seed, so a failure replays).
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut kills = 0;
    for _ in 0..8 {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        let fraction = (seed >> 33) as f64 / (1u64 << 31) as f64;
        let mut child = forced();
        std::thread::sleep(full.mul_f64(0.05 + 0.9 * fraction));
        if child.try_wait().unwrap().is_none() {
            // SAFETY: kill(2) with a pid this test spawned and has not reaped.
            unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
            kills += 1;
        }
        child.wait().unwrap();
        let rows = assert_readable(&lake_dir);
        assert!(rows == published || rows == common::rows(&Lake::open(&clean_dir).unwrap().read_table("sequences").unwrap()), "a reader sees night one or night two, never a mix ({rows} rows)");
    }
    assert!(kills >= 4, "only {kills} of 8 runs were killed before they finished");
    // The next ordinary run completes the work.
    assert!(run().wait().unwrap().success());
    common::assert_same_lake(&Lake::open(&lake_dir).unwrap(), &Lake::open(&clean_dir).unwrap(), "after kills");
    let snapshots = fs::read_dir(lake_dir.join(".lake/snapshots")).unwrap().count();
    assert_eq!(snapshots, 1, "killed runs' snapshots are collected");
}
