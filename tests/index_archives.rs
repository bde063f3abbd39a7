//! Archives read in place: members of .zip, .tar and .tar.gz become takes named
//! `archive!/member`, a changed archive re-reads only changed members, and hostile archives
//! (traversal, bombs, deep nesting, damage) become error rows while the run goes on.

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::Path;

use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions, IndexSummary};
use motionlake::lake::{read, Lake};

fn index(root: &Path, lake: &Path) -> IndexSummary {
    index::run(&[root.to_path_buf()], lake, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).expect("index run")
}

fn zip_bytes(members: &[(&str, &[u8])]) -> Vec<u8> {
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in members {
        w.start_file(*name, options).unwrap();
        w.write_all(bytes).unwrap();
    }
    w.finish().unwrap().into_inner()
}

fn tar_bytes(members: &[(&str, &[u8])]) -> Vec<u8> {
    let mut b = tar::Builder::new(Vec::new());
    for (name, bytes) in members {
        let mut h = tar::Header::new_gnu();
        h.set_size(bytes.len() as u64);
        h.set_mode(0o644);
        h.set_cksum();
        b.append_data(&mut h, name, *bytes).unwrap();
    }
    b.into_inner().unwrap()
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

fn sample(name: &str) -> Vec<u8> {
    fs::read(common::sample_data().join(name)).unwrap()
}

/// sequences rows by source path: (status, error_kind, frame_count, content_hash).
fn takes(lake: &Lake) -> BTreeMap<String, (bool, usize, String)> {
    read::sequences(lake).unwrap().into_iter().map(|s| (format!("{}#{}", s.source_path, s.clip), (s.ok, s.frame_count, s.content_hash))).collect()
}

fn error_kinds(lake: &Lake) -> BTreeMap<String, String> {
    let b = lake.read_table("sequences").unwrap();
    let paths = common::strings(&b, "source_path");
    let kinds = common::strings(&b, "error_kind");
    paths.into_iter().zip(kinds).filter_map(|(p, k)| Some((p?, k?))).collect()
}

#[test]
fn members_of_zip_tar_and_tgz_index_like_the_files_themselves() {
    let tmp = tempfile::tempdir().unwrap();
    let (src, plain) = (tmp.path().join("archives"), tmp.path().join("plain"));
    fs::create_dir_all(&src).unwrap();
    fs::create_dir_all(&plain).unwrap();
    let (idle, walk, robot) = (sample("games105/idle.bvh"), sample("cmu/16_27.bvh"), sample("gltf/RobotExpressive.glb"));
    fs::write(src.join("set.zip"), zip_bytes(&[("takes/idle.bvh", &idle), ("README.txt", b"not motion"), ("robot.glb", &robot)])).unwrap();
    fs::write(src.join("set.tar"), tar_bytes(&[("walk.bvh", &walk)])).unwrap();
    let inner = zip_bytes(&[("deep/idle.bvh", &idle)]);
    fs::write(src.join("set.tgz"), gzip(&tar_bytes(&[("walk.bvh", &walk), ("inner.zip", &inner)]))).unwrap();
    for (name, bytes) in [("idle.bvh", &idle), ("walk.bvh", &walk), ("robot.glb", &robot)] {
        fs::write(plain.join(name), bytes).unwrap();
    }
    let (lake_dir, plain_dir) = (tmp.path().join("lake"), tmp.path().join("plain-lake"));
    let summary = index(&src, &lake_dir);
    assert_eq!(summary.files_failed, 0, "{:?}", summary.failures);
    index(&plain, &plain_dir);
    let (got, want) = (takes(&Lake::open(&lake_dir).unwrap()), takes(&Lake::open(&plain_dir).unwrap()));
    let p = |s: &str| src.join(s).display().to_string();
    let q = |s: &str| plain.join(s).display().to_string();
    let pairs = [
        (format!("{}!/takes/idle.bvh#", p("set.zip")), format!("{}#", q("idle.bvh"))),
        (format!("{}!/walk.bvh#", p("set.tar")), format!("{}#", q("walk.bvh"))),
        (format!("{}!/walk.bvh#", p("set.tgz")), format!("{}#", q("walk.bvh"))),
        (format!("{}!/inner.zip!/deep/idle.bvh#", p("set.tgz")), format!("{}#", q("idle.bvh"))),
    ];
    for (member, file) in &pairs {
        assert_eq!(got.get(member), want.get(file), "{member} indexes like {file}");
        assert!(got[member].0, "{member} is ok");
    }
    // All 14 RobotExpressive clips come from the zip member, with the file's hash and frames.
    let robot_clips: Vec<_> = got.iter().filter(|(k, _)| k.starts_with(&format!("{}!/robot.glb#", p("set.zip")))).collect();
    let plain_clips: Vec<_> = want.iter().filter(|(k, _)| k.starts_with(&format!("{}#", q("robot.glb")))).collect();
    assert_eq!(robot_clips.len(), 14);
    for ((_, a), (_, b)) in robot_clips.iter().zip(&plain_clips) {
        assert_eq!(a, b);
    }
    assert_eq!(got.len(), 4 + 14, "no README, no directory rows: {:?}", got.keys().collect::<Vec<_>>());
    // Frames are the same values too.
    let frames = |dir: &Path| common::rows(&Lake::open(dir).unwrap().read_table("frames").unwrap());
    assert_eq!(frames(&lake_dir), frames(&plain_dir) + (idle_frames(&plain_dir) + walk_frames(&plain_dir)));
}

fn frames_of(dir: &Path, name: &str) -> usize {
    read::sequences(&Lake::open(dir).unwrap()).unwrap().into_iter().filter(|s| s.source_path.ends_with(name)).map(|s| s.frame_count).sum()
}
fn idle_frames(dir: &Path) -> usize {
    frames_of(dir, "idle.bvh")
}
fn walk_frames(dir: &Path) -> usize {
    frames_of(dir, "walk.bvh")
}

#[test]
fn a_changed_archive_rereads_only_changed_members_and_matches_a_clean_run() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    fs::create_dir_all(&src).unwrap();
    let names = ["idle.bvh", "walk_forward.bvh", "run_forward.bvh", "walkF.bvh"];
    let files: Vec<(String, Vec<u8>)> = names.iter().map(|n| (n.to_string(), sample(&format!("games105/{n}")))).collect();
    let members: Vec<(&str, &[u8])> = files.iter().map(|(n, b)| (n.as_str(), b.as_slice())).collect();
    let archive = src.join("night.zip");
    fs::write(&archive, zip_bytes(&members)).unwrap();
    let lake_dir = tmp.path().join("lake");
    let first = index(&src, &lake_dir);
    assert_eq!((first.files, first.takes), (1, 4));

    // Night two: walkF replaced by another take, run_forward removed, the rest byte-identical.
    let other = sample("cmu/16_27.bvh");
    let changed: Vec<(&str, &[u8])> = vec![(names[0], &files[0].1), (names[1], &files[1].1), (names[3], &other)];
    std::thread::sleep(std::time::Duration::from_millis(20));
    fs::write(&archive, zip_bytes(&changed)).unwrap();
    let second = index(&src, &lake_dir);
    assert_eq!(second.takes, 1, "only the changed member is decoded");
    assert_eq!(second.files_touched, 2, "identical members keep their rows");
    assert_eq!(second.files_deleted, 1, "the removed member is retracted");
    let lake = Lake::open(&lake_dir).unwrap();
    let clean_dir = tmp.path().join("clean");
    index(&src, &clean_dir);
    common::assert_same_lake(&lake, &Lake::open(&clean_dir).unwrap(), "changed archive");
    let b = lake.read_table("sequences").unwrap();
    for (path, run) in common::strings(&b, "source_path").into_iter().zip(common::strings(&b, "run_id")) {
        let (path, run) = (path.unwrap(), run.unwrap());
        let expect = if path.ends_with("walkF.bvh") { &second.run_id } else { &first.run_id };
        assert_eq!(&run, expect, "{path}");
    }
    // The archive gone: every member retracted.
    fs::remove_file(&archive).unwrap();
    let third = index(&src, &lake_dir);
    assert_eq!(third.files_deleted, 4, "the archive and its three members");
    assert!(read::sequences(&lake).unwrap().is_empty());
    assert!(lake.read_table("manifest").unwrap().iter().all(|b| b.num_rows() == 0));
}

#[test]
fn hostile_archives_become_error_rows_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    fs::create_dir_all(&src).unwrap();
    let idle = sample("games105/idle.bvh");
    let zeros = vec![b'0'; 64 << 20];
    fs::write(src.join("evil.zip"), zip_bytes(&[("../escape.bvh", &idle), ("ok.bvh", &idle), ("bomb.bvh", &zeros)])).unwrap();
    let level2 = zip_bytes(&[("x.bvh", &idle)]);
    let level1 = zip_bytes(&[("level2.zip", &level2), ("y.bvh", &idle)]);
    fs::write(src.join("nested.zip"), zip_bytes(&[("level1.zip", &level1)])).unwrap();
    let good = zip_bytes(&[("a.bvh", &idle)]);
    fs::write(src.join("truncated.zip"), &good[..good.len() / 2]).unwrap();
    fs::write(src.join("garbage.tgz"), b"\x1f\x8b this is not gzip").unwrap();
    fs::write(src.join("plain.bvh"), &idle).unwrap();
    let lake_dir = tmp.path().join("lake");
    let out = common::bin().args(["index", "-q", "--json", "--lake"]).arg(&lake_dir).arg(&src).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let lake = Lake::open(&lake_dir).unwrap();
    let kinds = error_kinds(&lake);
    let at = |s: &str| src.join(s).display().to_string();
    assert_eq!(kinds.get(&format!("{}!/../escape.bvh", at("evil.zip"))).map(String::as_str), Some("unsafe_path"), "{kinds:?}");
    assert_eq!(kinds.get(&format!("{}!/bomb.bvh", at("evil.zip"))).map(String::as_str), Some("limit"), "{kinds:?}");
    assert_eq!(kinds.get(&format!("{}!/level1.zip!/level2.zip", at("nested.zip"))).map(String::as_str), Some("limit"), "{kinds:?}");
    assert!(kinds.get(&at("truncated.zip")).is_some_and(|k| k == "corrupt_archive"), "{kinds:?}");
    assert!(kinds.get(&at("garbage.tgz")).is_some_and(|k| k == "corrupt_archive"), "{kinds:?}");
    let ok: Vec<String> = read::sequences(&lake).unwrap().into_iter().filter(|s| s.ok).map(|s| s.source_path).collect();
    for path in [format!("{}!/ok.bvh", at("evil.zip")), format!("{}!/level1.zip!/y.bvh", at("nested.zip")), at("plain.bvh")] {
        assert!(ok.contains(&path), "{path} was indexed despite its neighbours: {ok:?}");
    }
    // A stricter limit from the command line: no nesting at all.
    let out = common::bin().args(["index", "-q", "--max-depth", "0", "--lake"]).arg(tmp.path().join("flat")).arg(&src).output().unwrap();
    assert!(out.status.success());
    let flat = error_kinds(&Lake::open(&tmp.path().join("flat")).unwrap());
    assert_eq!(flat.get(&format!("{}!/level1.zip", at("nested.zip"))).map(String::as_str), Some("limit"));
}

