//! Stage A for DFKI's model builder: every primitive folder cut from the sample data and from
//! Bandai Namco's takes passes the builder's rules; the validator catches each rule broken on
//! its own; Bandai clips keep their root motion.

mod common;

use std::fs;
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use motionlake::exports::builder::{self, MIN_REFERENCE_FRAMES};
use motionlake::exports::{self, ExportOptions, ExportSummary};
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::table::SourceRef;
use motionlake::lake::{read, Lake};

fn labelled(roots: &[PathBuf], dir: &Path) -> Lake {
    index::run(roots, dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    lake
}

/// Exports the auto-labels for every skeleton that has clips; returns (skeleton, summary, out).
fn export_every_skeleton(lake: &Lake, out: &Path) -> Vec<(String, ExportSummary, PathBuf)> {
    let options = ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap();
    let first = exports::export(lake, &options, &out.join("0"), &ProgressBar::hidden()).unwrap();
    let mut all = vec![(first.skeleton.clone(), first.clone(), out.join("0"))];
    for (k, (skeleton, _, _)) in first.other_skeletons.iter().enumerate() {
        let dir = out.join((k + 1).to_string());
        let options = ExportOptions { skeleton: Some(skeleton.clone()), ..options.clone() };
        let s = exports::export(lake, &options, &dir, &ProgressBar::hidden()).unwrap();
        all.push((skeleton.clone(), s, dir));
    }
    all
}

/// Prints the folder table and asserts the validator passes every folder.
fn assert_builder_takes_all(what: &str, exports: &[(String, ExportSummary, PathBuf)]) -> usize {
    println!("{what}: | skeleton | folder | clips | frames min/median/max | sections | lift-off inside |");
    let mut folders = 0;
    for (skeleton, s, out) in exports {
        let checked = builder::validate_stage_a(&out.join("mg")).unwrap();
        assert_eq!(checked.len(), s.stage_a.len(), "{what}: the summary lists other folders than mg/ holds");
        for (folder, breaches) in &checked {
            assert!(breaches.is_empty(), "{what}: {folder} breaks the builder's rules: {breaches:?}");
        }
        for f in &s.stage_a {
            println!("{what}: | {} | {} | {} | {}/{}/{} | {} | {}/{} |", &skeleton[..8.min(skeleton.len())], f.folder, f.clips, f.frames[0], f.frames[1], f.frames[2], f.sections, f.lift_offs[0], f.lift_offs[1]);
            assert!(f.frames[0] >= builder::MIN_CLIP_FRAMES);
        }
        println!("{what}: {} clips aside in mg-unsectioned/, {} not written, sections omitted for {:?}", s.clips_unsectioned, s.clips_not_written, s.sections_omitted);
        folders += checked.len();
    }
    folders
}

#[test]
fn every_folder_cut_from_the_sample_data_passes_the_builders_rules() {
    let tmp = tempfile::tempdir().unwrap();
    let sample = common::sample_data();
    let lake = labelled(&[sample.join("cmu"), sample.join("games105"), sample.join("gltf")], &tmp.path().join("lake"));
    let exports = export_every_skeleton(&lake, &tmp.path().join("out"));
    assert!(exports.len() >= 3, "CMU's two rigs and GAMES-105's at least: {}", exports.len());
    let folders = assert_builder_takes_all("sample_data", &exports);
    assert!(folders >= 8, "only {folders} folders");
    // Steps are cut at the swing foot's lift-off: two sections, and clips at 120 fps.
    let steps = exports.iter().flat_map(|e| &e.1.stage_a).filter(|f| f.folder.ends_with("Stance") && !f.folder.contains("begin")).collect::<Vec<_>>();
    assert!(steps.iter().any(|f| f.sections == 2), "{steps:?}");
}

#[test]
fn bandai_clips_keep_root_motion_split_walk_from_run_and_pass_the_builders_rules() {
    let Some(bandai) = common::corpus("bandai1/data") else {
        assert!(std::env::var_os("MOTIONLAKE_REQUIRE_ORT").is_none(), "make test needs ../shared/corpus/bandai1");
        return;
    };
    // Every take of bandai1: walks, runs, dashes, bows, punches, dances.
    let tmp = tempfile::tempdir().unwrap();
    let lake = labelled(&[bandai.clone()], &tmp.path().join("lake"));
    let exports = export_every_skeleton(&lake, &tmp.path().join("out"));
    assert_builder_takes_all("bandai1", &exports);
    let (_, summary, out) = &exports[0];
    let folders: Vec<&str> = summary.stage_a.iter().map(|f| f.folder.as_str()).collect();
    assert!(folders.contains(&"walk_leftStance") && folders.contains(&"run_leftStance"), "walk and run steps apart: {folders:?}");
    for f in &summary.stage_a {
        assert!(f.frames[0] >= MIN_REFERENCE_FRAMES, "{f:?}");
    }
    // Running steps are cut at their lift-off (at 30 fps the walking steps' toe-off often falls
    // before the detected landing that starts the step: those folders warp whole clips).
    for folder in ["run_leftStance", "run_rightStance"] {
        assert!(summary.stage_a.iter().any(|f| f.folder == folder && f.sections == 2), "{folder} is not sectioned: {:?}", summary.stage_a);
    }

    // Root motion: a clip's ROOT is the pelvis, and its world trajectory is the source's.
    let mg = out.join("mg/walk_leftStance");
    let clip_path = fs::read_dir(&mg).unwrap().flatten().map(|e| e.path()).find(|p| p.extension().is_some_and(|e| e == "bvh")).unwrap();
    let text = fs::read_to_string(&clip_path).unwrap();
    let head: Vec<&str> = text.lines().take(5).map(str::trim).collect();
    assert_eq!(head[..4], ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0"], "{}", &text[..200]);
    assert!(head[4].starts_with("CHANNELS 6 Xposition Yposition Zposition"), "{}", head[4]);
    let clip = motionlake::decode::bvh::decode(text.as_bytes(), &motionlake::limits::Limits::default()).unwrap();
    let clip_world = motionlake::kinematics::world_positions(&clip.skeleton, &clip.motion);
    let stem = clip_path.file_stem().unwrap().to_string_lossy().into_owned();
    // <source stem>_<start>_<end>
    let parts: Vec<&str> = stem.rsplitn(3, '_').collect();
    let (start, source_stem) = (parts[1].parse::<usize>().unwrap(), parts[2]);
    let infos = read::sequences(&lake).unwrap();
    let info = infos.iter().find(|i| Path::new(&i.source_path).file_stem().unwrap().to_string_lossy() == source_stem).unwrap();
    let source = &read::positions(&lake, None).unwrap()[&info.sequence_id];
    // Bandai's frame time is 0.0333333 s: 4 clip frames to a source frame, within 1e-6.
    let ratio = builder::DEFAULT_CLIP_FPS / info.fps;
    assert!((ratio - 4.0).abs() < 1e-5, "{ratio}");
    let mut worst = 0f32;
    for k in 0..clip.motion.frame_count() / 4 {
        // Hips: joint 1 of the source (below joint_Root), joint 0 of the clip.
        let at = (k as f64 * ratio).round() as usize;
        let (a, b) = (&clip_world.frame(at)[0..3], &source.frame(start + k)[3..6]);
        worst = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(worst, f32::max);
    }
    assert!(worst < 1e-2, "the clip's pelvis leaves the source's trajectory by {worst} cm");
    let travelled = (clip_world.frame(0)[0] - clip_world.frame(clip.motion.frame_count() - 1)[0]).abs() + (clip_world.frame(0)[2] - clip_world.frame(clip.motion.frame_count() - 1)[2]).abs();
    assert!(travelled > 10.0, "a step moves the root: {travelled} cm");
}

/// A copy of `from` in which `change` broke one rule, and the breaches the validator reports.
fn broken(from: &Path, to: &Path, change: impl FnOnce(&Path)) -> Vec<String> {
    let _ = fs::remove_dir_all(to);
    fs::create_dir_all(to).unwrap();
    for e in fs::read_dir(from).unwrap().flatten() {
        fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
    change(to);
    builder::validate_folder(to).unwrap()
}

fn files(dir: &Path, suffix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).filter(|p| p.to_string_lossy().ends_with(suffix)).collect();
    v.sort();
    v
}

fn sections_of(path: &Path) -> (i64, i64) {
    let body: serde_json::Value = serde_json::from_str(&fs::read_to_string(path).unwrap()).unwrap();
    let (s, _) = builder::derived_sections(&body).unwrap();
    (s[0].1, s[1].1)
}

#[test]
fn the_validator_catches_each_rule_broken_on_its_own() {
    let tmp = tempfile::tempdir().unwrap();
    let sample = common::sample_data();
    let lake = labelled(&[sample.join("cmu")], &tmp.path().join("lake"));
    let options = ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap();
    let out = tmp.path().join("out");
    let summary = exports::export(&lake, &options, &out, &ProgressBar::hidden()).unwrap();
    let valid = summary.stage_a.iter().find(|f| f.sections == 2 && f.clips >= 3).unwrap_or_else(|| panic!("no sectioned folder: {:?}", summary.stage_a));
    let good = out.join("mg").join(&valid.folder);
    assert_eq!(builder::validate_folder(&good).unwrap(), Vec::<String>::new());
    let work = tmp.path().join("broken");
    let write_sections = |dir: &Path, k: usize, body: serde_json::Value| fs::write(&files(dir, "_sections.json")[k], body.to_string()).unwrap();
    let (at, end) = sections_of(&files(&good, "_sections.json")[0]);
    let cases: Vec<(&str, Box<dyn FnOnce(&Path)>)> = vec![
        ("drops it", Box::new(|d: &Path| fs::remove_file(&files(d, "_sections.json")[0]).unwrap())),
        ("an overlap", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"support": [0, at + 1], "swing": [at, end]}})))),
        ("a gap", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"support": [0, at - 1], "swing": [at, end]}})))),
        ("the sections end at", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"support": [0, at], "swing": [at, end - 1]}})))),
        ("collapse", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"support": [0, at], "swing": [0, end]}})))),
        ("fewer than 2 frames", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"a": [0, 1], "b": [1, at], "c": [at, end]}})))),
        ("different section counts", Box::new(move |d: &Path| write_sections(d, 0, serde_json::json!({"semantic_annotation": {"a": [0, 2], "b": [2, at], "c": [at, end]}})))),
        ("first three channels", Box::new(|d: &Path| {
            let p = &files(d, ".bvh")[0];
            let text = fs::read_to_string(p).unwrap().replacen("Xposition Yposition Zposition", "Zposition Yposition Xposition", 1);
            fs::write(p, text).unwrap();
        })),
        ("not in the folder", Box::new(|d: &Path| fs::write(d.join("keyframes.json"), r#"{"no_such_clip": 5}"#).unwrap())),
        ("does not decode", Box::new(|d: &Path| fs::write(&files(d, ".bvh")[0], "HIERARCHY\nROOT x\n").unwrap())),
    ];
    for (expected, change) in cases {
        let breaches = broken(&good, &work, change);
        assert!(breaches.iter().any(|b| b.contains(expected)), "breaking '{expected}' gave {breaches:?}");
    }

    // Too short for the builder: a folder of 10-frame clips.
    let take = motionlake::decode::bvh::decode(&fs::read(sample.join("cmu/16_27.bvh")).unwrap(), &motionlake::limits::Limits::default()).unwrap();
    let short = tmp.path().join("short");
    fs::create_dir_all(&short).unwrap();
    for k in 0..3 {
        let text = motionlake::exports::bvh_write::write_bvh(&take.skeleton, &take.motion, 10 * k + 40..10 * k + 50).unwrap();
        fs::write(short.join(format!("c{k}.bvh")), text).unwrap();
    }
    let breaches = builder::validate_folder(&short).unwrap();
    assert!(breaches.iter().any(|b| b.contains("reference clip")), "{breaches:?}");

    // Root motion below an identity ROOT (a Bandai take written as it is).
    if let Some(bandai) = common::corpus("bandai1/data/dataset-1_walk_normal_001.bvh") {
        let take = motionlake::decode::bvh::decode(&fs::read(bandai).unwrap(), &motionlake::limits::Limits::default()).unwrap();
        let raw = tmp.path().join("raw");
        fs::create_dir_all(&raw).unwrap();
        fs::write(raw.join("c.bvh"), motionlake::exports::bvh_write::write_bvh(&take.skeleton, &take.motion, 0..40).unwrap()).unwrap();
        let breaches = builder::validate_folder(&raw).unwrap();
        assert!(breaches.iter().any(|b| b.contains("never moves while its child Hips does")), "{breaches:?}");
        let (s, m) = builder::root_at_moving_joint(&take.skeleton, &take.motion).unwrap();
        fs::write(raw.join("c.bvh"), motionlake::exports::bvh_write::write_bvh(&s, &m, 0..40).unwrap()).unwrap();
        assert_eq!(builder::validate_folder(&raw).unwrap(), Vec::<String>::new());
    } else {
        assert!(std::env::var_os("MOTIONLAKE_REQUIRE_ORT").is_none(), "make test needs ../shared/corpus/bandai1");
    }
}
