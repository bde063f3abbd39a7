//! A take's identity survives a move: ids come from the ROOT's name and the path below it, an
//! archive moved or mounted elsewhere is not read again, and a lake written before identities
//! existed migrates at its next run, labels included.

use std::collections::{BTreeMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::{Array, RecordBatch, StringArray};
use indicatif::ProgressBar;
use motionlake_lake::index::{self, IndexConfig, IndexError, IndexSummary};
use motionlake_lake::lake::{manifest, read, Lake};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn games105(name: &str) -> PathBuf {
    repo().join("sample_data/games105").join(name)
}

/// `index ROOT...` with the command line's defaults.
fn index(roots: &[PathBuf], lake: &Path) -> IndexSummary {
    try_index(roots, lake).expect("index run")
}

fn try_index(roots: &[PathBuf], lake: &Path) -> Result<IndexSummary, IndexError> {
    // The settings of the first ROOT alone, so that the run itself is what checks the ROOTs.
    let options = IndexConfig::new(roots[..1].to_vec()).options(2, false, false).expect("default settings");
    index::run(roots, lake, &options, &ProgressBar::hidden())
}

fn strings(batches: &[RecordBatch], column: &str) -> Vec<String> {
    let mut out = Vec::new();
    for b in batches {
        let c = b.column_by_name(column).unwrap_or_else(|| panic!("no column {column}"));
        let c = c.as_any().downcast_ref::<StringArray>().expect("utf8");
        out.extend((0..c.len()).map(|i| c.value(i).to_string()));
    }
    out
}

/// Rows per sequence id in `table`.
fn rows_per_take(lake: &Lake, table: &str) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for id in strings(&lake.read_table(table).unwrap(), "sequence_id") {
        *out.entry(id).or_insert(0) += 1;
    }
    out
}

/// Every take: identity#clip → (id, source_path, root).
fn takes(lake: &Lake) -> BTreeMap<String, (String, String, String)> {
    read::take_identities(lake)
        .unwrap()
        .into_iter()
        .map(|t| (format!("{}#{}", t.source_key, t.clip), (t.sequence_id, t.source_path, t.root)))
        .collect()
}

fn tar_of(members: &[(&str, PathBuf)]) -> Vec<u8> {
    let mut b = tar::Builder::new(Vec::new());
    for (name, file) in members {
        let bytes = fs::read(file).unwrap();
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        b.append_data(&mut h, name, bytes.as_slice()).unwrap();
    }
    b.into_inner().unwrap()
}

/// `dir/mocap`: two BVH files (one in a subdirectory) and a tar of two more.
fn archive_in(dir: &Path) -> PathBuf {
    let root = dir.join("mocap");
    fs::create_dir_all(root.join("walks")).unwrap();
    fs::copy(games105("run_forward.bvh"), root.join("run_forward.bvh")).unwrap();
    fs::copy(games105("walk_forward.bvh"), root.join("walks/walk_forward.bvh")).unwrap();
    let tar = tar_of(&[("a/idle.bvh", games105("idle.bvh")), ("walkF.bvh", games105("walkF.bvh"))]);
    fs::write(root.join("more.tar"), tar).unwrap();
    root
}

fn assert_ids_follow_identities(lake: &Lake) {
    for t in read::take_identities(lake).unwrap() {
        assert!(t.key_recorded, "{} has no recorded identity", t.source_path);
        assert_eq!(t.sequence_id, index::sequence_id(&t.source_key, &t.clip), "{}", t.source_key);
    }
}

#[test]
fn a_moved_archive_keeps_every_id_and_no_file_is_read_again() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let first_root = archive_in(&tmp.path().join("nas-a"));
    let first = index(&[first_root.clone()], &lake_dir);
    assert_eq!((first.files_ok, first.takes, first.files_failed), (3, 4, 0));
    let lake = Lake::open(&lake_dir).unwrap();
    let before = takes(&lake);
    let keys: Vec<&str> = before.keys().map(String::as_str).collect();
    assert_eq!(keys, ["mocap/more.tar!/a/idle.bvh#", "mocap/more.tar!/walkF.bvh#", "mocap/run_forward.bvh#", "mocap/walks/walk_forward.bvh#"]);
    assert_ids_follow_identities(&lake);
    let frames = rows_per_take(&lake, "frames");
    let images = rows_per_take(&lake, "motion_images");

    // The whole archive moves to another mount point (a rename keeps every mtime).
    fs::create_dir_all(tmp.path().join("nas-b/share")).unwrap();
    let moved_root = tmp.path().join("nas-b/share/mocap");
    fs::rename(&first_root, &moved_root).unwrap();
    let moved = index(&[moved_root.clone()], &lake_dir);
    assert_eq!((moved.files, moved.files_unchanged, moved.files_moved, moved.files_deleted), (0, 3, 3, 0), "{moved:?}");
    assert_eq!((moved.takes, moved.ids_renamed), (0, 0));
    let after = takes(&lake);
    assert_eq!(after.len(), before.len());
    let shown = moved_root.to_string_lossy().into_owned();
    for (key, (id, path, root)) in &after {
        assert_eq!(id, &before[key].0, "{key} changed id");
        assert!(path.starts_with(&format!("{shown}/")), "{path} is not under the new mount point");
        assert_eq!(root, &shown);
    }
    for (key, row) in manifest::read(&lake).unwrap() {
        assert!(row.source_path.starts_with(&format!("{shown}/")), "manifest {key}: {}", row.source_path);
    }
    assert_eq!(rows_per_take(&lake, "frames"), frames, "frames keep their takes");
    assert_eq!(rows_per_take(&lake, "motion_images"), images);

    // The same archive spelled another way (as a relative path would be): the ids hold again.
    let spelled = tmp.path().join("nas-b/share/../share/mocap");
    let again = index(&[spelled], &lake_dir);
    assert_eq!((again.files, again.files_moved, again.takes), (0, 3, 0), "{again:?}");
    assert_eq!(takes(&lake).values().map(|v| &v.0).collect::<Vec<_>>(), before.values().map(|v| &v.0).collect::<Vec<_>>());

    // Moved, and one file touched (same bytes, new mtime), another changed: only those two are read.
    let last_root = tmp.path().join("mocap");
    fs::rename(&moved_root, &last_root).unwrap();
    let walk = last_root.join("walks/walk_forward.bvh");
    fs::write(&walk, fs::read(&walk).unwrap()).unwrap();
    let run = last_root.join("run_forward.bvh");
    let text = fs::read_to_string(&run).unwrap();
    let trimmed: Vec<&str> = text.lines().collect();
    let frames_line = trimmed.iter().position(|l| l.starts_with("Frames:")).unwrap();
    let count: usize = trimmed[frames_line]["Frames:".len()..].trim().parse().unwrap();
    let mut shorter: Vec<String> = trimmed[..trimmed.len() - 1].iter().map(|l| l.to_string()).collect();
    shorter[frames_line] = format!("Frames: {}", count - 1);
    fs::write(&run, shorter.join("\n") + "\n").unwrap();
    let last = index(&[last_root.clone()], &lake_dir);
    assert_eq!((last.files, last.files_touched, last.takes, last.files_unchanged), (2, 1, 1, 1), "{last:?}");
    assert_eq!(last.files_moved, 2, "the tar and the touched file (the changed one is read anew): {last:?}");
    let now = takes(&lake);
    assert_eq!(now.keys().collect::<Vec<_>>(), before.keys().collect::<Vec<_>>());
    for (key, (id, path, _)) in &now {
        assert_eq!(id, &before[key].0, "{key} changed id");
        assert!(path.starts_with(&last_root.to_string_lossy().into_owned()), "{path}");
    }
    let run_id = &now["mocap/run_forward.bvh#"].0;
    assert_eq!(rows_per_take(&lake, "frames")[run_id], frames[run_id] - 1, "the changed file was read again");
    assert_ids_follow_identities(&lake);

    // Deletions are still seen under the new mount point: the tar and its two members go.
    fs::remove_file(last_root.join("more.tar")).unwrap();
    let gone = index(&[last_root], &lake_dir);
    assert_eq!(gone.files_deleted, 3, "{gone:?}");
    assert_eq!(takes(&lake).len(), 2);
    // Skeletons are those the remaining takes use, each once.
    let used: HashSet<String> = read::take_identities(&lake).unwrap().into_iter().map(|t| t.skeleton_id).collect();
    let stored = read::skeleton_ids(&lake).unwrap();
    assert_eq!(stored, used, "skeletons pruned to the takes left");
}

#[test]
fn the_same_archive_under_two_mount_points_gives_the_same_ids() {
    let tmp = tempfile::tempdir().unwrap();
    let one = archive_in(&tmp.path().join("mnt"));
    let other = archive_in(&tmp.path().join("Volumes/x/y"));
    index(&[one], &tmp.path().join("lake-1"));
    index(&[other], &tmp.path().join("lake-2"));
    let ids = |dir: &str| -> Vec<(String, String)> {
        takes(&Lake::open(&tmp.path().join(dir)).unwrap()).into_iter().map(|(k, v)| (k, v.0)).collect()
    };
    assert_eq!(ids("lake-1").len(), 4);
    assert_eq!(ids("lake-1"), ids("lake-2"));
}

#[test]
fn two_different_roots_with_one_name_are_refused_before_anything_is_read() {
    let tmp = tempfile::tempdir().unwrap();
    let a = archive_in(&tmp.path().join("a"));
    let b = archive_in(&tmp.path().join("b"));
    let lake_dir = tmp.path().join("lake");
    let err = try_index(&[a.clone(), b.clone()], &lake_dir).expect_err("two ROOTs named mocap");
    let text = err.to_string();
    assert!(text.contains("both named 'mocap'"), "{text}");
    // The settings check (`run --check`, the flags) says the same.
    let checked = IndexConfig::new(vec![a.clone(), b]).validate().expect_err("refused by the settings check");
    assert!(checked.to_string().contains("both named 'mocap'"), "{checked}");
    assert!(!lake_dir.join("sequences").exists(), "nothing was published");
    // The same directory given twice, spelled two ways, is one ROOT.
    let twice = index(&[a.clone(), tmp.path().join("a/../a/mocap")], &lake_dir);
    assert_eq!(twice.takes, 4);
}

#[test]
fn named_roots_keep_two_archives_of_one_name_apart_across_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let a = archive_in(&tmp.path().join("a"));
    let b = archive_in(&tmp.path().join("b"));
    let named = |name: &str, path: &Path| PathBuf::from(format!("{name}={}", path.display()));
    let lake_dir = tmp.path().join("lake");
    // Indexed in separate runs, each under its own name: neither replaces the other.
    let first = index(&[named("studio-a", &a)], &lake_dir);
    let second = index(&[named("studio-b", &b)], &lake_dir);
    assert_eq!((first.takes, second.takes, second.files_deleted), (4, 4, 0));
    let lake = Lake::open(&lake_dir).unwrap();
    let all = takes(&lake);
    assert_eq!(all.len(), 8);
    assert!(all.keys().filter(|k| k.starts_with("studio-a/")).count() == 4 && all.keys().filter(|k| k.starts_with("studio-b/")).count() == 4, "{all:?}");
    for (_, path, root) in all.values() {
        assert!(root == &a.to_string_lossy() || root == &b.to_string_lossy(), "the ROOT column is the path: {root}");
        assert!(path.starts_with(root.as_str()), "{path}");
    }
    assert_ids_follow_identities(&lake);
    // Moved, studio-b keeps its name and its ids, and studio-a is left alone.
    let moved = tmp.path().join("elsewhere");
    fs::rename(&b, &moved).unwrap();
    let again = index(&[named("studio-b", &moved)], &lake_dir);
    assert_eq!((again.files, again.files_moved, again.files_deleted), (0, 3, 0), "{again:?}");
    let after = takes(&lake);
    assert_eq!(after.keys().collect::<Vec<_>>(), all.keys().collect::<Vec<_>>());
    assert!(after.iter().all(|(k, v)| v.0 == all[k].0));
    // Both at once are fine too.
    let both = index(&[named("studio-a", &a), named("studio-b", &moved)], &lake_dir);
    assert_eq!((both.files, both.files_unchanged), (0, 6));
}

/// Copies a directory tree, links as links (a lake's tables are links into its snapshot).
fn copy_tree(from: &Path, to: &Path) {
    fs::create_dir_all(to).unwrap();
    for entry in fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let kind = entry.file_type().unwrap();
        let dest = to.join(entry.file_name());
        if kind.is_symlink() {
            std::os::unix::fs::symlink(fs::read_link(entry.path()).unwrap(), &dest).unwrap();
        } else if kind.is_dir() {
            copy_tree(&entry.path(), &dest);
        } else {
            fs::copy(entry.path(), &dest).unwrap();
        }
    }
}

/// `tests/fixtures/legacy-lake` was written by motionlake before identities existed (main at
/// 2e27b26): `index sample_data/games105` run from the repository root, then `labels auto`. Its
/// ids are BLAKE3(source_path, clip), and its tables have no `source_key`.
#[test]
fn a_lake_from_before_identities_migrates_on_its_next_run() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    copy_tree(&repo().join("tests/fixtures/legacy-lake"), &lake_dir);
    let lake = Lake::open(&lake_dir).unwrap();
    let old = read::take_identities(&lake).unwrap();
    assert_eq!(old.len(), 6);
    assert!(old.iter().all(|t| !t.key_recorded), "the fixture predates source_key");
    // Its keys are derived from what it recorded; its ids are the old ones.
    for t in &old {
        assert!(t.source_path.starts_with("sample_data/games105/"), "{}", t.source_path);
        assert_eq!(t.source_key, t.source_path.trim_start_matches("sample_data/"));
        assert_eq!(t.sequence_id, index::sequence_id(&t.source_path, &t.clip), "old ids hash the path");
    }
    let by_name = |lake: &Lake, table: &str| -> BTreeMap<String, usize> {
        let names: BTreeMap<String, String> = read::take_identities(lake).unwrap().into_iter().map(|t| (t.sequence_id, t.source_key)).collect();
        let mut out = BTreeMap::new();
        for (id, n) in rows_per_take(lake, table) {
            let name = names.get(&id).unwrap_or_else(|| panic!("{table} row of unknown take {id}"));
            *out.entry(name.clone()).or_insert(0) += n;
        }
        out
    };
    let tables = ["frames", "motion_images", "joint_maps", "labels"];
    let before: Vec<BTreeMap<String, usize>> = tables.iter().map(|t| by_name(&lake, t)).collect();
    assert_eq!(before[3].values().sum::<usize>(), 30, "the fixture's auto labels");

    // Indexed again from another working directory's point of view: an absolute ROOT.
    let root = repo().join("sample_data/games105").canonicalize().unwrap();
    let run = index(&[root.clone()], &lake_dir);
    assert_eq!(run.takes, 0, "no file is decoded again: {run:?}");
    assert_eq!(run.files_unchanged + run.files_touched, 6, "{run:?}");
    assert_eq!(run.ids_renamed, 6, "{run:?}");
    assert_ids_follow_identities(&lake);
    let after: Vec<BTreeMap<String, usize>> = tables.iter().map(|t| by_name(&lake, t)).collect();
    for ((table, b), a) in tables.iter().zip(&before).zip(&after) {
        assert_eq!(a, b, "{table}: every row kept, under the take's new id");
    }
    let shown = root.to_string_lossy().into_owned();
    let paths: HashSet<String> = read::take_identities(&lake).unwrap().into_iter().map(|t| t.source_path).collect();
    assert!(paths.iter().all(|p| p.starts_with(&shown)), "{paths:?}");

    // The next run has nothing left to migrate.
    let next = index(&[root], &lake_dir);
    assert_eq!((next.files, next.takes, next.ids_renamed, next.files_moved), (0, 0, 0, 0), "{next:?}");
}
