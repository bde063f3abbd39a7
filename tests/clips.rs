//! `motionlake clips`: segments a query selects, cut into BVH files that re-index to the lake's
//! frames, and into GLB files that the Khronos glTF validator passes and whose joints, played by
//! three.js in node, are the lake's; an index
//! that lists every file; clear errors for bad queries and for source files that are gone.

mod common;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;

use indicatif::ProgressBar;
use motionlake::exports::clips::{INDEX_FILE, INDEX_HEADER, PROBLEMS_FILE};
use motionlake::exports::glb;
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::lake::{read, Lake};

/// The auto-labels of every take (CMU, games105 and glTF samples), in a stable order.
const LABELS: &str = "SELECT * FROM labels WHERE source = 'auto:contact-v2' ORDER BY sequence_id, start_frame";

/// A lake of sample_data/ with auto-labels, built once for every test of this file (which only
/// read it). It lives under the target's tmp folder and is rebuilt by the next run.
fn sample_lake() -> &'static Path {
    static LAKE: OnceLock<PathBuf> = OnceLock::new();
    LAKE.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("clips-sample-lake-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        index_and_label(&[common::sample_data().join("cmu"), common::sample_data().join("games105"), common::sample_data().join("gltf")], &dir);
        dir
    })
}

fn index_and_label(roots: &[PathBuf], dir: &Path) {
    index::run(roots, dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    contact::label_lake(&Lake::open(dir).unwrap(), &ContactParams::default(), None).unwrap();
}

fn clips(lake: &Path, out: &Path, query: &str, extra: &[&str]) -> Output {
    common::bin().args(["clips", "--quiet", "--lake"]).arg(lake).arg("-o").arg(out).args(["--query", query]).args(extra).output().unwrap()
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "clips failed ({}): {}{}", o.status, String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// `clips.csv` as rows of column → value (the sample paths need no quoting).
fn read_index(out: &Path) -> Vec<BTreeMap<String, String>> {
    let text = fs::read_to_string(out.join(INDEX_FILE)).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(INDEX_HEADER));
    let header: Vec<&str> = INDEX_HEADER.split(',').collect();
    lines
        .map(|l| {
            assert!(!l.contains('"'), "{l}");
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{l}");
            header.iter().zip(cells).map(|(h, c)| (h.to_string(), c.to_string())).collect()
        })
        .collect()
}

/// The clip files in `out` (everything but the index and the problems).
fn clip_files(out: &Path) -> HashSet<String> {
    fs::read_dir(out).unwrap().flatten().map(|e| e.file_name().to_string_lossy().to_string()).filter(|n| n != INDEX_FILE && n != PROBLEMS_FILE).collect()
}

/// A take's size: the farthest any joint is from the first root, in the clip's first frame.
fn body_size(frame: &[f32]) -> f32 {
    frame.chunks_exact(3).map(|p| ((p[0] - frame[0]).powi(2) + (p[1] - frame[1]).powi(2) + (p[2] - frame[2]).powi(2)).sqrt()).fold(0.0, f32::max)
}

/// Largest distance between the same joints (by index) of `got` and `want`, per coordinate.
fn worst(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max)
}

/// Errors are judged against the take's size: 1e-4 of it (about 0.02 cm for a CMU body of
/// 180 cm; f32 world positions of a take 5 m from the origin carry about 3e-5 cm of rounding).
const RELATIVE: f32 = 1e-4;

#[test]
fn bvh_clips_reindex_to_the_lake_frames_frame_for_frame() {
    let lake_dir = sample_lake();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("clips");
    let started = std::time::Instant::now();
    let text = ok(clips(lake_dir, &out, LABELS, &["--max-clips", "100000"]));
    let seconds = started.elapsed().as_secs_f64();
    let index = read_index(&out);
    assert!(index.len() > 50, "{} clips: {text}", index.len());
    assert!(text.contains(&format!("wrote {} BVH clips of {} selected segments to {}", index.len(), index.len(), out.display())), "{text}");
    assert!(text.contains(&format!("index: {}", out.join(INDEX_FILE).display())), "{text}");
    assert_eq!(fs::read_to_string(out.join(PROBLEMS_FILE)).unwrap(), "path,stage,message\n");

    // Re-index the clips: every file is a take of its own.
    let clip_lake_dir = tmp.path().join("clip-lake");
    index::run(std::slice::from_ref(&out), &clip_lake_dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let (lake, clip_lake) = (Lake::open(lake_dir).unwrap(), Lake::open(&clip_lake_dir).unwrap());
    let clip_infos = read::sequences(&clip_lake).unwrap();
    assert_eq!(clip_infos.len(), index.len());
    assert!(clip_infos.iter().all(|i| i.ok), "a clip failed to index");
    let by_file: HashMap<String, &BTreeMap<String, String>> = index.iter().map(|r| (r["file"].clone(), r)).collect();
    let (infos, clip_skeletons, skeletons) = (read::sequences_by_id(&lake).unwrap(), read::skeletons(&clip_lake).unwrap(), read::skeletons(&lake).unwrap());
    let (source_positions, clip_positions) = (read::positions(&lake, None).unwrap(), read::positions(&clip_lake, None).unwrap());
    let (mut worst_abs, mut worst_rel, mut frames) = (0f32, 0f32, 0usize);
    for ci in &clip_infos {
        let file = Path::new(&ci.source_path).file_name().unwrap().to_string_lossy().to_string();
        let row = by_file[&file];
        let source = &infos[&row["sequence_id"]];
        let start: usize = row["start_frame"].parse().unwrap();
        assert_eq!(ci.frame_count, row["frames"].parse::<usize>().unwrap(), "{file}");
        // BVH stores the frame time, 1 / fps, in shortest round-trip digits.
        assert!((ci.fps - source.fps).abs() <= 1e-9 * source.fps, "{file}: {} fps, the source {}", ci.fps, source.fps);
        // Joints by name: a glTF skin written as BVH may come back in depth-first order.
        let (want_skeleton, got_skeleton) = (&skeletons[&source.skeleton_id], &clip_skeletons[&ci.skeleton_id]);
        assert_eq!(want_skeleton.len(), got_skeleton.len(), "{file}");
        let order: Vec<usize> = want_skeleton.joints.iter().map(|j| got_skeleton.find(&j.name).unwrap_or_else(|| panic!("{file}: no joint {}", j.name))).collect();
        let (src, clip) = (&source_positions[&source.sequence_id], &clip_positions[&ci.sequence_id]);
        let size = body_size(src.frame(start)).max(1e-6);
        for f in 0..ci.frame_count {
            let got: Vec<f32> = order.iter().flat_map(|&k| clip.joint(f, k).to_array()).collect();
            let e = worst(&got, src.frame(start + f));
            worst_abs = worst_abs.max(e);
            worst_rel = worst_rel.max(e / size);
            frames += 1;
        }
    }
    eprintln!("{} BVH clips ({frames} frames) written in {seconds:.1} s re-index to the lake's frames within {worst_abs:.2e} file units, {worst_rel:.2e} of the body size", index.len());
    assert!(worst_rel <= RELATIVE, "re-indexed clips differ from the lake by up to {worst_rel:.2e} of the body size ({worst_abs} file units)");
}

/// The node_modules folder with three and gltf-validator (`MOTIONLAKE_NODE_MODULES`, set by `make test`),
/// when node runs; else None after a SKIP (a failure under `make test`).
fn three() -> Option<PathBuf> {
    let Some(dir) = std::env::var_os("MOTIONLAKE_NODE_MODULES").map(PathBuf::from) else {
        common::skip("MOTIONLAKE_NODE_MODULES is not set (make test installs three.js and sets it)");
        return None;
    };
    for package in ["three", "gltf-validator"] {
        if !dir.join(package).join("package.json").is_file() {
            common::skip(&format!("{} has no {package} (make test installs it)", dir.display()));
            return None;
        }
    }
    if !std::process::Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success()) {
        common::skip("node is not installed");
        return None;
    }
    Some(dir)
}

#[test]
fn glb_clips_played_by_three_js_match_the_lake_frames() {
    let lake_dir = sample_lake();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("glb");
    // Every auto-label, and every glTF take whole (its scales and folded armature included).
    let text = ok(clips(lake_dir, &out, LABELS, &["--format", "glb", "--max-clips", "100000"]));
    let whole = tmp.path().join("whole");
    ok(clips(lake_dir, &whole, "SELECT sequence_id, 0 AS start_frame, frame_count AS end_frame FROM sequences WHERE status = 'ok' AND format = 'gltf'", &["--format", "glb"]));
    let mut index = read_index(&out);
    let whole_index = read_index(&whole);
    assert!(whole_index.len() >= 3, "{whole_index:?}");
    assert!(whole_index.iter().all(|r| r["file"].contains("_segment_0-")), "{whole_index:?}");
    assert!(text.contains(&format!("wrote {} GLB clips", index.len())), "{text}");
    let mut files: Vec<PathBuf> = index.iter().map(|r| out.join(&r["file"])).collect();
    files.extend(whole_index.iter().map(|r| whole.join(&r["file"])));
    index.extend(whole_index);

    // The container and document rules, by the library's own reader of what it wrote.
    let sizes: Vec<u64> = files.iter().map(|f| fs::metadata(f).unwrap().len()).collect();
    for f in &files {
        let bytes = fs::read(f).unwrap();
        let (doc, bin) = glb::split_glb(&bytes).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize, bin.len());
        assert_eq!(doc["asset"]["version"], "2.0");
    }

    let Some(modules) = three() else { return };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js/sample_glb.mjs");
    let started = std::time::Instant::now();
    let o = std::process::Command::new("node").arg(&script).args(&files).env("MOTIONLAKE_NODE_MODULES", &modules).output().unwrap();
    assert!(o.status.success(), "node {}: {}", script.display(), String::from_utf8_lossy(&o.stderr));
    let seconds = started.elapsed().as_secs_f64();
    let sampled: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(sampled.len(), files.len());

    let lake = Lake::open(lake_dir).unwrap();
    let infos = read::sequences_by_id(&lake).unwrap();
    let positions = read::positions(&lake, None).unwrap();
    let (mut worst_abs, mut worst_rel, mut worst_skin, mut frames) = (0f32, 0f32, 0f32, 0usize);
    for (s, row) in sampled.iter().zip(&index) {
        let file = &row["file"];
        let v = &s["validator"];
        assert!(v["errors"] == 0 && v["warnings"] == 0, "{file}: the Khronos glTF validator {} finds {v}", v["version"]);
        let info = &infos[&row["sequence_id"]];
        let src = &positions[&info.sequence_id];
        let (start, n): (usize, usize) = (row["start_frame"].parse().unwrap(), row["frames"].parse().unwrap());
        assert_eq!(s["joints"].as_array().unwrap().len(), src.joint_count, "{file}");
        assert_eq!(s["bones"].as_u64().unwrap() as usize, src.joint_count, "{file}");
        assert_eq!(s["name"].as_str().unwrap(), file.trim_end_matches(".glb"));
        let times = s["times"].as_array().unwrap();
        assert_eq!(times.len(), n, "{file}");
        for (k, t) in times.iter().enumerate() {
            assert!((t.as_f64().unwrap() - k as f64 / info.fps).abs() < 1e-5, "{file}: key {k} at {t}");
        }
        let size = body_size(src.frame(start)).max(1e-6);
        for (f, got) in s["frames"].as_array().unwrap().iter().enumerate() {
            let got: Vec<f32> = got.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as f32).collect();
            let e = worst(&got, src.frame(start + f));
            worst_abs = worst_abs.max(e);
            worst_rel = worst_rel.max(e / size);
            frames += 1;
        }
        worst_skin = worst_skin.max(s["skin_error"].as_f64().unwrap() as f32 / size);
    }
    let (total, largest) = (sizes.iter().sum::<u64>(), sizes.iter().max().copied().unwrap_or(0));
    eprintln!(
        "glTF validator {}: no errors or warnings; three.js r{} played {} GLB clips ({frames} frames, {total} bytes, largest {largest}) in {seconds:.1} s: joints within {worst_abs:.2e} file units of the lake, {worst_rel:.2e} of the body size; bone meshes within {worst_skin:.2e}",
        sampled[0]["validator"]["version"],
        sampled[0]["three"].as_str().unwrap_or("?"),
        files.len()
    );
    assert!(worst_rel <= RELATIVE, "three.js puts joints up to {worst_rel:.2e} of the body size ({worst_abs} file units) from the lake");
    assert!(worst_skin <= RELATIVE, "skinned bone meshes leave their joints by {worst_skin:.2e} of the body size");
}

#[test]
fn the_index_lists_every_file_and_bad_queries_and_missing_sources_are_clear() {
    let lake_dir = sample_lake();
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("steps");

    // The index lists exactly the files written, each once, with the rows' values.
    let query = "SELECT *, end_frame - start_frame AS n FROM labels WHERE source = 'auto:contact-v2' AND primitive LIKE '%step' ORDER BY n DESC, sequence_id, start_frame LIMIT 12";
    let text = ok(clips(lake_dir, &out, query, &["--json"]));
    let summary: serde_json::Value = serde_json::from_str(&text).unwrap();
    let index = read_index(&out);
    assert_eq!(index.len(), 12);
    assert_eq!(summary["clips"].as_array().unwrap().len(), 12);
    let listed: HashSet<String> = index.iter().map(|r| r["file"].clone()).collect();
    assert_eq!(listed.len(), 12, "names repeat");
    assert_eq!(clip_files(&out), listed);
    let lake = Lake::open(lake_dir).unwrap();
    let infos = read::sequences_by_id(&lake).unwrap();
    let mut previous = usize::MAX;
    for r in &index {
        let (start, end, frames): (usize, usize, usize) = (r["start_frame"].parse().unwrap(), r["end_frame"].parse().unwrap(), r["frames"].parse().unwrap());
        assert_eq!(end - start, frames);
        assert!(frames <= previous, "not in the query's order");
        previous = frames;
        assert!(r["primitive"].ends_with("step") && r["source"] == "auto:contact-v2", "{r:?}");
        let info = &infos[&r["sequence_id"]];
        assert_eq!(r["source_path"], info.source_path);
        assert!(r["file"].ends_with(&format!("_{}_{start}-{end}.bvh", r["primitive"])), "{r:?}");
        assert!(r["file"].chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)), "{r:?}");
    }
    // A second run replaces the output whole: no file of the first is left.
    ok(clips(lake_dir, &out, "SELECT * FROM labels WHERE source = 'auto:contact-v2' LIMIT 2", &[]));
    assert_eq!(read_index(&out).len(), 2);
    assert_eq!(clip_files(&out).len(), 2);
    assert!(fs::read_dir(tmp.path()).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().contains(".staging-")));

    // Bad queries: exit 2, a message that says what to do, nothing written.
    let refused = |query: &str, extra: &[&str], want: &[&str]| {
        let dir = tmp.path().join("refused");
        let o = clips(lake_dir, &dir, query, extra);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(2), "{query}: {err}");
        for w in want {
            assert!(err.contains(w), "{query}: wanted {w:?} in: {err}");
        }
        assert!(!dir.exists(), "{query}: wrote {}", dir.display());
    };
    refused("SELECT sequence_id, start_frame FROM labels", &[], &["must return the columns sequence_id, start_frame and end_frame", "lacks end_frame"]);
    refused("SELECT * FROM labels", &["--max-clips", "3"], &["more than the limit of 3", "raise --max-clips"]);
    refused("SELECT * FROM labels WHERE no_such_column = 1", &[], &["no_such_column"]);
    refused("SELECT 'nope' AS sequence_id, 0 AS start_frame, 5 AS end_frame FROM sequences LIMIT 1", &[], &["no take has sequence_id 'nope'"]);
    // A folder that is not a clips output is not replaced.
    let mine = tmp.path().join("mine");
    fs::create_dir(&mine).unwrap();
    fs::write(mine.join("notes.txt"), "keep").unwrap();
    let o = clips(lake_dir, &mine, "SELECT * FROM labels LIMIT 1", &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a clips output"));
    assert_eq!(fs::read_to_string(mine.join("notes.txt")).unwrap(), "keep");

    // Source files gone or changed since `index`: problem rows, the other takes are cut, and
    // --strict exits 1.
    let root = tmp.path().join("takes");
    fs::create_dir(&root).unwrap();
    for (from, to) in [("16_27.bvh", "gone.bvh"), ("16_20.bvh", "changed.bvh"), ("131_01.bvh", "kept.bvh")] {
        fs::copy(common::sample_data().join("cmu").join(from), root.join(to)).unwrap();
    }
    let small = tmp.path().join("small-lake");
    index_and_label(std::slice::from_ref(&root), &small);
    fs::remove_file(root.join("gone.bvh")).unwrap();
    let mut changed = fs::read(root.join("changed.bvh")).unwrap();
    changed.extend_from_slice(b"\n");
    fs::write(root.join("changed.bvh"), changed).unwrap();
    let cut = tmp.path().join("cut");
    let every = "SELECT * FROM labels ORDER BY sequence_id, start_frame";
    let o = clips(&small, &cut, every, &["--strict"]);
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(o.status.code(), Some(1), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("2 problems"), "{stdout}");
    let problems = fs::read_to_string(cut.join(PROBLEMS_FILE)).unwrap();
    let lines: Vec<&str> = problems.lines().collect();
    assert_eq!(lines.len(), 3, "{problems}");
    assert!(lines.iter().any(|l| l.contains("changed.bvh,read,the file changed since it was indexed")), "{problems}");
    assert!(lines.iter().any(|l| l.contains("gone.bvh,read,")), "{problems}");
    let kept = read_index(&cut);
    assert!(!kept.is_empty() && kept.iter().all(|r| r["source_path"].ends_with("kept.bvh")), "{kept:?}");
    assert_eq!(clip_files(&cut).len(), kept.len());
    // Without --strict the same run exits 0.
    assert!(clips(&small, &cut, every, &[]).status.success());
}
