//! The graph export end to end: hand-made labels give exactly the expected graph, real takes give
//! clips that re-index to the source's positions, and the Morphable Graphs package obeys its
//! loader's rules (checked by our validator, and read back the loader's way with scipy).

mod common;

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::path::Path;
use std::process::Command;

use arrow_array::{Array, Int32Array};
use indicatif::ProgressBar;
use motionlake::exports::graph::{self, GraphOptions};
use motionlake::exports::node_map::{NodeMap, Side};
use motionlake::exports::{self, morphable, ExportOptions};
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::table::{LabelRow, SourceRef};
use motionlake::lake::{read, Lake};

fn row(id: &str, primitive: &str, start: usize, end: usize, confidence: Option<f32>) -> LabelRow {
    LabelRow {
        sequence_id: id.into(),
        source: "hand".into(),
        primitive: primitive.into(),
        start_frame: start,
        end_frame: end,
        start_time: 0.0,
        end_time: 0.0,
        annotator: None,
        confidence,
        source_row: None,
        run_id: String::new(),
    }
}

fn hand_made() -> BTreeMap<String, Vec<LabelRow>> {
    let mut takes = BTreeMap::new();
    takes.insert(
        "a".to_string(),
        vec![
            row("a", "none", 0, 10, None),
            row("a", "begin_left_step", 10, 20, None),
            row("a", "right_step", 20, 30, None),
            row("a", "left_step", 30, 40, None),
            row("a", "right_step", 40, 50, None),
            row("a", "end_left_step", 50, 60, None),
            row("a", "none", 60, 90, None),
        ],
    );
    takes.insert(
        "b".to_string(),
        vec![
            row("b", "none", 0, 5, None),
            row("b", "begin_right_step", 5, 15, None),
            row("b", "left_step", 15, 25, None),
            row("b", "end_right_step", 25, 35, None),
            // A gap: no transition from end_right_step to this turn.
            row("b", "turn", 40, 55, None),
            row("b", "right_step", 55, 57, None),
            row("b", "left_step", 57, 70, None),
        ],
    );
    takes
}

#[test]
fn hand_made_labels_give_exactly_the_expected_graph() {
    let map = NodeMap::builtin().unwrap();
    let mut sides = HashMap::new();
    sides.insert(("b".to_string(), 40), Side::Right);
    let g = graph::build("hand", &hand_made(), &map, &HashMap::new(), &sides, &HashMap::new(), &GraphOptions::default()).unwrap();
    let nodes: Vec<(&str, usize)> = g.nodes.iter().map(|n| (n.node.as_str(), n.clip_count)).collect();
    assert_eq!(
        nodes,
        [
            ("walk:beginLeftStance", 1),
            ("walk:beginRightStance", 1),
            ("walk:endLeftStance", 1),
            ("walk:endRightStance", 1),
            ("walk:idle", 3),
            ("walk:leftStance", 3),
            ("walk:rightStance", 3),
            ("walk:turnRightLeftStance", 1),
        ]
    );
    let edges: Vec<(&str, &str, usize, f64, &str)> =
        g.edges.iter().map(|e| (e.from.as_str(), e.to.as_str(), e.count, e.probability, e.transition_type.as_str())).collect();
    assert_eq!(
        edges,
        [
            ("walk:beginLeftStance", "walk:rightStance", 1, 1.0, "standard"),
            ("walk:beginRightStance", "walk:leftStance", 1, 1.0, "standard"),
            ("walk:endLeftStance", "walk:idle", 1, 1.0, "idle"),
            ("walk:idle", "walk:beginLeftStance", 1, 0.5, "start"),
            ("walk:idle", "walk:beginRightStance", 1, 0.5, "start"),
            ("walk:leftStance", "walk:endRightStance", 1, 0.5, "end"),
            ("walk:leftStance", "walk:rightStance", 1, 0.5, "standard"),
            ("walk:rightStance", "walk:endLeftStance", 1, 1.0 / 3.0, "end"),
            ("walk:rightStance", "walk:leftStance", 2, 2.0 / 3.0, "standard"),
            ("walk:turnRightLeftStance", "walk:rightStance", 1, 1.0, "standard"),
        ]
    );
    let idle = g.node("walk:idle").unwrap();
    assert_eq!((idle.min_frames, idle.median_frames, idle.max_frames), (5, 10.0, 30));
    assert_eq!(idle.mean_confidence, None);
    assert_eq!(g.start_node.as_deref(), Some("walk:idle"));

    // Filters drop clips and break chains: the 2-frame right step goes, and with it the
    // turn → right and right → left transitions of take b.
    let g = graph::build("hand", &hand_made(), &map, &HashMap::new(), &sides, &HashMap::new(), &GraphOptions { min_frames: 3, min_confidence: None }).unwrap();
    assert_eq!(g.segments_filtered, 1);
    assert!(g.edge("walk:turnRightLeftStance", "walk:rightStance").is_none());
    assert_eq!(g.edge("walk:rightStance", "walk:leftStance").unwrap().count, 1);
    // Without a known side, the turn goes to the map's `unknown` node.
    let g = graph::build("hand", &hand_made(), &map, &HashMap::new(), &HashMap::new(), &HashMap::new(), &GraphOptions::default()).unwrap();
    assert!(g.node("walk:turnLeftRightStance").is_some());

    // Confidence filtering, and mean confidence per node.
    let mut takes = BTreeMap::new();
    takes.insert("c".to_string(), vec![row("c", "left_step", 0, 10, Some(0.9)), row("c", "right_step", 10, 20, Some(0.4)), row("c", "left_step", 20, 30, Some(0.7))]);
    let g = graph::build("m", &takes, &map, &HashMap::new(), &HashMap::new(), &HashMap::new(), &GraphOptions { min_frames: 1, min_confidence: Some(0.5) }).unwrap();
    assert_eq!(g.clips.len(), 2);
    assert!(g.edges.is_empty(), "the dropped right step breaks left → right → left");
    assert!((g.node("walk:leftStance").unwrap().mean_confidence.unwrap() - 0.8).abs() < 1e-6);
}

#[test]
fn garbage_inputs_give_clear_errors() {
    let map = NodeMap::builtin().unwrap();
    let e = graph::build("empty", &BTreeMap::new(), &map, &HashMap::new(), &HashMap::new(), &HashMap::new(), &GraphOptions::default()).unwrap_err().to_string();
    assert!(e.contains("no segments"), "{e}");
    let small = NodeMap::parse("[nodes]\nnone = \"walk:idle\"\n", "small.toml").unwrap();
    let e = graph::build("hand", &hand_made(), &small, &HashMap::new(), &HashMap::new(), &HashMap::new(), &GraphOptions::default()).unwrap_err().to_string();
    assert!(e.contains("'begin_left_step' is not in the node map"), "{e}");
    let e = graph::build("hand", &hand_made(), &map, &HashMap::new(), &HashMap::new(), &HashMap::new(), &GraphOptions { min_frames: 1000, min_confidence: None }).unwrap_err().to_string();
    assert!(e.contains("filtered out"), "{e}");
}

/// A lake of the CMU sample takes with their auto-labels.
fn labelled_lake(dir: &Path) -> Lake {
    let cmu = common::sample_data().join("cmu");
    index::run(&[cmu], dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    lake
}

fn strings(lake: &Lake, table: &str, column: &str) -> Vec<String> {
    common::strings(&lake.read_table(table).unwrap(), column).into_iter().map(|s| s.unwrap_or_default()).collect()
}

fn ints(lake: &Lake, table: &str, column: &str) -> Vec<i32> {
    let mut out = Vec::new();
    for b in lake.read_table(table).unwrap() {
        let c = b.column_by_name(column).unwrap().as_any().downcast_ref::<Int32Array>().unwrap();
        out.extend((0..c.len()).map(|i| c.value(i)));
    }
    out
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

#[test]
fn sample_takes_export_clips_that_reindex_to_the_source_positions_and_a_valid_package() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = labelled_lake(&tmp.path().join("lake"));
    let out = tmp.path().join("out");
    let options = ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap();
    let summary = exports::export(&lake, &options, &out, &ProgressBar::hidden()).unwrap();
    // Every take exported; the only problem rows are Stage-A clips set aside for DFKI's builder.
    assert!(summary.problems.iter().all(|p| p.stage == exports::STAGE_A), "{:?}", summary.problems);
    assert_eq!(summary.failures(), 0);
    assert!(summary.package_problems.is_empty(), "{:?}", summary.package_problems);
    for f in ["graph.json", "graph.svg", "segments.csv", "problems.csv", "motion_graph.zip", "motion_graph/graph_definition.json", "motion_graph/skeleton.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    assert!(fs::read_dir(&out).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().starts_with(".motionlake-staging")));

    // Tables: one row per node / edge / clip, as graph.json says; probabilities sum to 1 per node.
    let json: serde_json::Value = serde_json::from_str(&fs::read_to_string(out.join("graph.json")).unwrap()).unwrap();
    assert_eq!(common::rows(&lake.read_table("graph_nodes").unwrap()), json["nodes"].as_array().unwrap().len());
    assert_eq!(common::rows(&lake.read_table("graph_edges").unwrap()), json["edges"].as_array().unwrap().len());
    assert_eq!(common::rows(&lake.read_table("graph_clips").unwrap()), summary.clips);
    let mut out_sum: BTreeMap<String, f64> = BTreeMap::new();
    for e in json["edges"].as_array().unwrap() {
        *out_sum.entry(e["from"].as_str().unwrap().to_string()).or_default() += e["probability"].as_f64().unwrap();
    }
    assert!(out_sum.values().all(|s| (s - 1.0).abs() < 1e-9), "{out_sum:?}");
    let csv = fs::read_to_string(out.join("segments.csv")).unwrap();
    assert!(csv.starts_with("file,frame_start,frame_end,label,confidence\n"));
    assert_eq!(csv.lines().count() - 1, summary.segments[0]);
    assert!(fs::read_to_string(out.join("graph.svg")).unwrap().contains("walk:leftStance"));

    // The package: valid, every graph node of the package's skeleton is in it, and the loader
    // would give each node the type the graph has.
    let zip = out.join("motion_graph.zip");
    assert_eq!(morphable::validate(&zip).unwrap(), Vec::<String>::new());
    assert_eq!(morphable::validate(&out.join("motion_graph")).unwrap(), Vec::<String>::new());
    let types = morphable::loader_node_types(&zip).unwrap();
    let package = summary.package.as_ref().unwrap();
    assert_eq!(types.len(), package.nodes);
    for n in json["nodes"].as_array().unwrap() {
        if let Some(t) = types.get(n["node"].as_str().unwrap()) {
            assert_eq!(t, n["node_type"].as_str().unwrap(), "{n}");
        }
    }
    assert!(types.get("walk:idle").is_some_and(|t| t == "idle"));

    // Stage A: every clip written re-indexes to exactly the frames it was cut from.
    let clip_lake_dir = tmp.path().join("clips");
    let mg = out.join("mg");
    index::run(std::slice::from_ref(&mg), &clip_lake_dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let clip_lake = Lake::open(&clip_lake_dir).unwrap();
    let clip_infos = read::sequences(&clip_lake).unwrap();
    assert_eq!(clip_infos.len(), summary.clips_written - summary.clips_unsectioned);
    assert!(clip_infos.iter().all(|i| i.ok));
    let names = strings(&lake, "graph_clips", "clip_name");
    let ids = strings(&lake, "graph_clips", "sequence_id");
    let starts = ints(&lake, "graph_clips", "start_frame");
    let source_positions = read::positions(&lake, None).unwrap();
    let clip_positions = read::positions(&clip_lake, None).unwrap();
    let mut worst = 0f32;
    for info in &clip_infos {
        let stem = Path::new(&info.source_path).file_stem().unwrap().to_string_lossy().to_string();
        let k = names.iter().position(|n| *n == stem).unwrap_or_else(|| panic!("{stem} is not in graph_clips"));
        let (src, clip) = (&source_positions[&ids[k]], &clip_positions[&info.sequence_id]);
        assert_eq!(src.joint_count, clip.joint_count);
        for f in 0..clip.frame_count() {
            for (a, b) in clip.frame(f).iter().zip(src.frame(f + starts[k] as usize)) {
                worst = worst.max((a - b).abs());
            }
        }
    }
    assert!(worst < 1e-3, "re-indexed clips differ from their source frames by up to {worst} cm");

    // Sections: one shape per folder, or none.
    for dir in fs::read_dir(&mg).unwrap().flatten() {
        let mut shapes = std::collections::BTreeSet::new();
        let (mut bvh, mut sections) = (0, 0);
        for f in fs::read_dir(dir.path()).unwrap().flatten() {
            let name = f.file_name().to_string_lossy().to_string();
            if name.ends_with("_sections.json") {
                let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(f.path()).unwrap()).unwrap();
                let keys: Vec<String> = v["semantic_annotation"].as_object().unwrap().keys().cloned().collect();
                for r in v["semantic_annotation"].as_object().unwrap().values() {
                    let r = r.as_array().unwrap();
                    assert!(r[0].as_u64().unwrap() <= r[1].as_u64().unwrap());
                }
                shapes.insert(keys);
                sections += 1;
            } else if name.ends_with(".bvh") {
                bvh += 1;
            }
        }
        assert!(sections == 0 || (sections == bvh && shapes.len() == 1), "{}: {bvh} clips, {sections} sections, shapes {shapes:?}", dir.path().display());
    }

    // A second export replaces the first in place, and clears what a killed run left.
    fs::create_dir_all(out.join(".motionlake-staging-killed/mg")).unwrap();
    let again = exports::export(&lake, &options, &out, &ProgressBar::hidden()).unwrap();
    assert_eq!(again.clips, summary.clips);
    assert_eq!(common::rows(&lake.read_table("graph_clips").unwrap()), summary.clips);
    assert!(!out.join(".motionlake-staging-killed").exists());
}

#[test]
fn spline_models_give_back_their_clips() {
    // A steady walking clip of 16_27 (CMU, 120 fps): the representative left step.
    let tmp = tempfile::tempdir().unwrap();
    let file = common::sample_data().join("cmu/16_27.bvh");
    let bytes = fs::read(&file).unwrap();
    let take = motionlake::decode::bvh::decode(&bytes, &motionlake::limits::Limits::default()).unwrap();
    let node = motionlake::exports::node_map::NodeName::parse("walk:leftStance").unwrap();
    let model = morphable::node_model(&node, "clip", &take, 100..160, Vec::new()).unwrap();
    eprintln!("fit of 16_27 frames 100..160: {:?}", model.fit);
    assert!(model.fit.root < 1e-6, "root path off by {} cm", model.fit.root);
    assert!(model.fit.rotation_deg < 1e-3, "rotations off by {}°", model.fit.rotation_deg);
    assert_eq!(model.spline.knots.len(), model.spline.coeffs.len() + 4);
    assert_eq!(*model.spline.knots.last().unwrap(), 59.0);

    // The loader's way, with scipy: splev at the canonical frames gives back the clip.
    let Some(python) = common::python_with(&["numpy", "scipy"]) else { return };
    let frames = morphable::quaternion_frames(&take, 100..160);
    let expected = tmp.path().join("expected.json");
    fs::write(&expected, serde_json::to_string(&frames).unwrap()).unwrap();
    let mm = tmp.path().join("mm.json");
    fs::write(&mm, serde_json::json!({"spatial_coeffs": model.spline.coeffs, "knots": model.spline.knots, "n_canonical_frames": model.frames}).to_string()).unwrap();
    let script = r#"
import json, sys
import numpy as np
import scipy.interpolate as si
mm = json.load(open(sys.argv[1])); want = np.array(json.load(open(sys.argv[2])))
coeffs = np.array(mm["spatial_coeffs"]).T
t = np.arange(mm["n_canonical_frames"])
got = np.array([si.splev(t, (np.array(mm["knots"]), c, 3)) for c in coeffs]).T
print(np.abs(got[:, :3] - want[:, :3]).max(), np.abs(got[:, 3:] - want[:, 3:]).max())
"#;
    let out = Command::new(python).arg("-c").arg(script).arg(&mm).arg(&expected).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let errs: Vec<f64> = text.split_whitespace().map(|v| v.parse().unwrap()).collect();
    assert!(errs[0] < 1e-6 && errs[1] < 1e-6, "scipy's splev gives back the clip within {errs:?}");
}

fn copy_dir(from: &Path, to: &Path) {
    for e in walkdir::WalkDir::new(from) {
        let e = e.unwrap();
        let dest = to.join(e.path().strip_prefix(from).unwrap());
        if e.file_type().is_dir() {
            fs::create_dir_all(&dest).unwrap();
        } else {
            fs::copy(e.path(), &dest).unwrap();
        }
    }
}

fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    fs::write(path, v.to_string()).unwrap();
}

#[test]
fn the_validator_catches_every_loader_rule() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = labelled_lake(&tmp.path().join("lake"));
    let out = tmp.path().join("out");
    exports::export(&lake, &ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap(), &out, &ProgressBar::hidden()).unwrap();
    let good = out.join("motion_graph");
    let walk = "elementary_action_models/elementary_action_walk";
    let broken = |name: &str, edit: &dyn Fn(&Path)| -> Vec<String> {
        let dir = tmp.path().join(name);
        copy_dir(&good, &dir);
        edit(&dir);
        morphable::validate(&dir).unwrap()
    };
    let expect = |problems: Vec<String>, needle: &str| {
        assert!(problems.iter().any(|p| p.contains(needle)), "expected a problem with '{needle}', got {problems:?}");
    };
    expect(broken("no-model", &|d| fs::remove_file(d.join(walk).join("walk_leftStance_quaternion_mm.json")).unwrap()), "has no model file");
    expect(broken("old-version", &|d| edit_json(&d.join("graph_definition.json"), |v| v["formatVersion"] = "2.0".into())), "below 4.0");
    expect(broken("no-version", &|d| edit_json(&d.join("graph_definition.json"), |v| v["formatVersion"] = serde_json::Value::Null)), "empty graph");
    expect(
        broken("underscore", &|d| fs::rename(d.join(walk), d.join("elementary_models_x").join("x")).or_else(|_| fs::rename(d.join(walk), d.join("elementary_action_models/elementary_action_walk_fast"))).unwrap()),
        "free of '_'",
    );
    expect(
        broken("separator", &|d| {
            edit_json(&d.join("graph_definition.json"), |v| {
                v["transitions"]["walk_idle"] = serde_json::json!(["walk:leftStance"]);
            })
        }),
        "has no ':'",
    );
    expect(
        broken("meta", &|d| edit_json(&d.join(walk).join("meta_information.json"), |v| v["start_states"] = serde_json::json!(["beginLeftStance", "sidestep"]))),
        "names 'sidestep'",
    );
    expect(broken("meta-missing", &|d| edit_json(&d.join(walk).join("meta_information.json"), |v| v.as_object_mut().unwrap().retain(|k, _| k != "end_states"))), "asserts it");
    expect(broken("start", &|d| edit_json(&d.join("graph_definition.json"), |v| v["startNode"] = serde_json::json!(["walk", "fly"]))), "startNode");
    expect(broken("coeffs", &|d| edit_json(&d.join(walk).join("walk_idle_quaternion_mm.json"), |v| v["knots"] = serde_json::json!([0, 1]))), "knots");
    expect(broken("skeleton", &|d| edit_json(&d.join("skeleton.json"), |v| v.as_object_mut().unwrap().retain(|k, _| k != "animated_joints"))), "animated_joints");
}

#[test]
fn the_command_line_reports_bad_inputs_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let lake = labelled_lake(&lake_dir);
    drop(lake);
    // A source with no segments.
    let none = bin().args(["graph", "--quiet", "--lake"]).arg(&lake_dir).args(["--source", "import:nothing", "-o"]).arg(tmp.path().join("o1")).output().unwrap();
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("no label source matching 'import:nothing'"), "{}", String::from_utf8_lossy(&none.stderr));
    // A map without a primitive the labels use.
    let map = tmp.path().join("map.toml");
    fs::write(&map, "[nodes]\nnone = \"walk:idle\"\n").unwrap();
    let unknown = bin().args(["graph", "--quiet", "--lake"]).arg(&lake_dir).args(["--source", "labels", "--node-map"]).arg(&map).arg("-o").arg(tmp.path().join("o2")).output().unwrap();
    assert_eq!(unknown.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("is not in the node map"), "{}", String::from_utf8_lossy(&unknown.stderr));
    // An output that cannot be created.
    let blocker = tmp.path().join("file");
    fs::write(&blocker, "x").unwrap();
    let unwritable = bin().args(["graph", "--quiet", "--lake"]).arg(&lake_dir).args(["--source", "labels", "-o"]).arg(blocker.join("out")).output().unwrap();
    assert_eq!(unwritable.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&unwritable.stderr).contains("creating the output folder"), "{}", String::from_utf8_lossy(&unwritable.stderr));
    // And the happy path prints where things went.
    let ok = bin().args(["graph", "--lake"]).arg(&lake_dir).args(["--source", "labels", "-q", "-o"]).arg(tmp.path().join("o3")).output().unwrap();
    assert_eq!(ok.status.code(), Some(0), "{}", String::from_utf8_lossy(&ok.stderr));
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(text.contains("Morphable Graphs:") && text.contains("wrote"), "{text}");
    // --no-clips: the graph only.
    let graph_only = bin().args(["graph", "--lake"]).arg(&lake_dir).args(["--source", "labels", "-q", "--no-clips", "-o"]).arg(tmp.path().join("o4")).output().unwrap();
    assert_eq!(graph_only.status.code(), Some(0), "{}", String::from_utf8_lossy(&graph_only.stderr));
    assert!(tmp.path().join("o4/graph.json").is_file() && tmp.path().join("o4/graph.svg").is_file());
    assert!(!tmp.path().join("o4/mg").exists() && !tmp.path().join("o4/motion_graph.zip").exists());
}

/// Takes whose source file is gone become problem rows; the export goes on.
#[test]
fn a_missing_source_file_is_a_problem_row_not_a_failure() {
    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    fs::create_dir_all(&src).unwrap();
    for f in ["16_27.bvh", "16_34.bvh"] {
        fs::copy(common::sample_data().join("cmu").join(f), src.join(f)).unwrap();
    }
    let lake_dir = tmp.path().join("lake");
    index::run(std::slice::from_ref(&src), &lake_dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&lake_dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    fs::write(src.join("16_34.bvh"), "changed").unwrap();
    let summary = exports::export(&lake, &ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap(), &tmp.path().join("out"), &ProgressBar::hidden()).unwrap();
    // Beside Stage-A clips kept out for DFKI's builder, one problem: the file.
    let read: Vec<_> = summary.problems.iter().filter(|p| p.stage != exports::STAGE_A).collect();
    assert_eq!(summary.failures(), 1);
    assert_eq!(read.len(), 1, "{:?}", summary.problems);
    assert!(read[0].message.contains("changed since it was indexed"));
    assert!(summary.clips_written > 0);
    let csv = fs::read_to_string(tmp.path().join("out/problems.csv")).unwrap();
    assert!(csv.contains("16_34.bvh"));
}


/// A take that only reads under raised limits (a zip member compressed 1000:1, over the default
/// `max_ratio` of 200) is read again by the export with the limits `index` used, which the
/// manifest records; with the defaults the same member would be refused.
#[test]
fn exports_read_sources_again_with_the_options_they_were_indexed_with() {
    use motionlake::archive::ArchiveLimits;
    use motionlake::exports::takes::{self, SourceIndex};
    use std::io::Write;

    let tmp = tempfile::tempdir().unwrap();
    let src = tmp.path().join("src");
    fs::create_dir_all(&src).unwrap();
    // CMU 16_27's skeleton holding its rest pose (every channel 0) for 40,000 frames, 400 to a
    // line (the decoder reads values as one stream): a member of several MB (the ratio is checked
    // past the first MiB) that deflate squeezes far past 200:1.
    let text = fs::read_to_string(common::sample_data().join("cmu/16_27.bvh")).unwrap();
    let (head, motion) = text.split_once("MOTION").unwrap();
    let first_pose = motion.lines().map(str::trim).find(|l| l.starts_with(|c: char| c.is_ascii_digit() || c == '-') && l.contains(' ')).unwrap();
    let frame_time = motion.lines().find(|l| l.trim_start().starts_with("Frame Time")).unwrap();
    let rest_pose = vec!["0"; first_pose.split_whitespace().count()].join(" ");
    let line = format!("{}\n", vec![rest_pose.as_str(); 400].join(" "));
    let still = format!("{head}MOTION\nFrames: 40000\n{frame_time}\n{}", line.repeat(100));
    let mut w = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    w.start_file("takes/still.bvh", zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated)).unwrap();
    w.write_all(still.as_bytes()).unwrap();
    fs::write(src.join("still.zip"), w.finish().unwrap().into_inner()).unwrap();

    let raised = ArchiveLimits { max_ratio: 100_000, ..ArchiveLimits::default() };
    let lake_dir = tmp.path().join("lake");
    let defaults = index::run(std::slice::from_ref(&src), &tmp.path().join("default-lake"), &IndexOptions { jobs: 1, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    assert_eq!(defaults.takes, 0, "the default max_ratio refuses the member");
    let s = index::run(std::slice::from_ref(&src), &lake_dir, &IndexOptions { jobs: 1, archive: raised, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    assert_eq!(s.takes, 1, "{:?}", s.failures);
    let lake = Lake::open(&lake_dir).unwrap();

    let sources = SourceIndex::read(&lake).unwrap();
    let row = &sources.manifest.values().next().unwrap();
    assert_eq!(row.read_options().archive, raised);
    let infos = read::sequences(&lake).unwrap();
    let info: Vec<&read::SequenceInfo> = infos.iter().collect();
    let loaded = takes::load_file(&info, &sources).unwrap_or_else(|p| panic!("{p:?}"));
    assert_eq!(loaded.len(), 1);
    assert_eq!(loaded[0].1.take.motion.frame_count(), 40_000);

    let unrecorded = SourceIndex { manifest: BTreeMap::new(), ..sources };
    let refused = takes::load_file(&info, &unrecorded).unwrap_err();
    // Refused by the default ratio limit, and said so: the member is there, not missing.
    assert_eq!(refused.stage, "read", "{refused:?}");
    assert!(refused.message.contains("member takes/still.bvh was not read") && refused.message.contains("max_ratio"), "{refused:?}");
    assert!(!refused.message.contains("no longer has"), "{refused:?}");
}
