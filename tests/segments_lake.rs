//! `segment` end to end on real takes: a model trained on the auto-labels segments the lake
//! through ONNX Runtime; the two tables match their schemas, segments tile every take, reruns
//! never duplicate, several models live side by side, and `eval` scores a model's segments.

mod common;

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use arrow_array::{Array, Float32Array, Int32Array, ListArray, StringArray};
use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::eval::evaluate_sources;
use motionlake::labels::table::SourceRef;
use motionlake::labels::vocab::LabelMap;
use motionlake::lake::schema::TableSchema;
use motionlake::lake::{read, Lake};
use motionlake::model::dtfcn::Architecture;
use motionlake::model::onnx;
use motionlake::model::runtime::SegmentModel;
use motionlake::model::train::{self, Example, TrainOptions};
use motionlake::segments::{segment_lake, SegmentOptions};

fn ort_lib() -> Option<PathBuf> {
    common::ort_lib_or_skip()
}

/// A labelled lake of the CMU and GAMES-105 takes and a model trained on it for a few epochs.
fn setup(dir: &Path, epochs: usize, seed: u64) -> Option<(Lake, PathBuf)> {
    let roots = vec![common::corpus("permissive/cmu")?, common::corpus("permissive/games105")?];
    index::run(&roots, &dir.join("lake"), &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir.join("lake")).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let model = train_model(&lake, &dir.join(format!("model-{seed}.onnx")), epochs, seed);
    Some((lake, model))
}

fn train_model(lake: &Lake, path: &Path, epochs: usize, seed: u64) -> PathBuf {
    train_model_with(lake, path, epochs, seed, |_| None)
}

/// [`train_model`] with the card's minimum durations from `min_seconds(classes)`.
fn train_model_with(lake: &Lake, path: &Path, epochs: usize, seed: u64, min_seconds: impl Fn(&[String]) -> Option<Vec<f64>>) -> PathBuf {
    let map = LabelMap::builtin("mixed-10").unwrap();
    let data = train::load_training_data(lake, &SourceRef::labels(contact::SOURCE), &map, None).unwrap();
    let examples: Vec<&Example> = data.examples.iter().collect();
    let options = TrainOptions { epochs, seed, ..TrainOptions::default() };
    let (net, _) = train::train(Architecture::thesis(3, 10), &examples, &[], &options, |_| {}).unwrap();
    let mut card = train::model_card(&net, &map, &data.image, serde_json::json!({ "test": true }));
    card.min_seconds = min_seconds(&map.classes);
    std::fs::write(path, onnx::export(&net, &card).unwrap()).unwrap();
    path.to_path_buf()
}

fn strings(lake: &Lake, table: &str, column: &str) -> Vec<String> {
    lake.read_table(table)
        .unwrap()
        .iter()
        .flat_map(|b| {
            let a = b.column_by_name(column).unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
            (0..a.len()).map(move |i| a.value(i).to_string())
        })
        .collect()
}

#[test]
fn segments_tile_every_take_and_reruns_never_duplicate() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = ort_lib() else { return };
    let Some((lake, model_path)) = setup(tmp.path(), 5, 1) else { return };
    let model = SegmentModel::load(&model_path, Some(&lib), 1).unwrap();
    let id = model.card().model_id.clone();
    let summary = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    let sequences = read::sequences(&lake).unwrap();
    let mapped: Vec<_> = sequences.iter().filter(|s| s.ok && s.frame_count > 0).collect();
    assert_eq!(summary.takes, mapped.len(), "{:?}", summary.skipped);
    assert!(summary.skipped.is_empty());
    let frames: usize = mapped.iter().map(|s| s.frame_count).sum();
    assert_eq!(summary.frames, frames);

    // Both tables match their schema files.
    for table in ["segments", "frame_predictions"] {
        let schema = TableSchema::load(table).unwrap().arrow();
        for b in lake.read_table(table).unwrap() {
            assert_eq!(b.schema(), schema, "{table}");
        }
    }
    // frame_predictions: one row per frame, probabilities in label order summing to 1, the
    // primitive is their arg-max and confidence its probability.
    let mut per_take: BTreeMap<String, Vec<i32>> = BTreeMap::new();
    let mut stored: BTreeMap<String, Vec<(i32, Vec<f32>)>> = BTreeMap::new();
    for b in lake.read_table("frame_predictions").unwrap() {
        let ids = b.column_by_name("sequence_id").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
        let frame = b.column_by_name("frame").unwrap().as_any().downcast_ref::<Int32Array>().unwrap();
        let prim = b.column_by_name("primitive").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
        let conf = b.column_by_name("confidence").unwrap().as_any().downcast_ref::<Float32Array>().unwrap();
        let probs = b.column_by_name("probabilities").unwrap().as_any().downcast_ref::<ListArray>().unwrap();
        for i in 0..b.num_rows() {
            let p = probs.value(i);
            let p = p.as_any().downcast_ref::<Float32Array>().unwrap();
            assert_eq!(p.len(), 10);
            let sum: f32 = p.values().iter().sum();
            assert!((sum - 1.0).abs() < 1e-4, "probabilities sum to {sum}");
            let best = (0..10).fold(0, |b, k| if p.value(k) > p.value(b) { k } else { b });
            assert_eq!(prim.value(i), model.card().labels[best]);
            assert_eq!(conf.value(i), p.value(best));
            per_take.entry(ids.value(i).to_string()).or_default().push(frame.value(i));
            stored.entry(ids.value(i).to_string()).or_default().push((frame.value(i), p.values().to_vec()));
        }
    }
    // The rows are the model's own numbers for each take, bit for bit: what the parallel run
    // with its overlapped writer stored equals one plain `predict` of the take's image.
    for (take, mut rows) in stored {
        rows.sort_by_key(|r| r.0);
        let image = read::motion_image(&lake, &take).unwrap().unwrap();
        let direct = model.predict(&image).unwrap();
        let got: Vec<f32> = rows.into_iter().flat_map(|r| r.1).collect();
        assert!(got.iter().zip(&direct).all(|(a, b)| a.to_bits() == b.to_bits()) && got.len() == direct.len(), "{take}: stored probabilities differ from predict()");
    }
    assert_eq!(per_take.len(), mapped.len());
    for s in &mapped {
        let mut f = per_take[&s.sequence_id].clone();
        f.sort();
        assert_eq!(f, (0..s.frame_count as i32).collect::<Vec<_>>(), "{}", s.source_path);
    }
    // segments tile 0..frame_count per take, in index order, with consistent confidences.
    let segs = motionlake::labels::table::read_source(&lake, &SourceRef::in_table("segments", id.clone())).unwrap();
    assert_eq!(segs.len(), mapped.len());
    for s in &mapped {
        let list = &segs[&s.sequence_id];
        assert_eq!(list.first().unwrap().start, 0);
        assert_eq!(list.last().unwrap().end, s.frame_count);
        for w in list.windows(2) {
            assert_eq!(w[0].end, w[1].start);
            assert_ne!(w[0].primitive, w[1].primitive, "adjacent segments of one class are merged");
        }
    }
    let rows = strings(&lake, "segments", "model_id").len();
    assert_eq!(rows, summary.segments);

    // A rerun does nothing; --force replaces, never adds.
    let again = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    assert_eq!((again.takes, again.already_segmented, again.run_id.clone()), (0, mapped.len(), None));
    let forced = segment_lake(&lake, &model, &SegmentOptions { force: true, ..Default::default() }, &ProgressBar::hidden()).unwrap();
    assert_eq!(forced.takes, mapped.len());
    assert_eq!(forced.replaced_segments, rows);
    assert_eq!(strings(&lake, "segments", "model_id").len(), rows);
    assert_eq!(strings(&lake, "frame_predictions", "model_id").len(), frames);
    // Forcing one take rewrites only that take's rows.
    let one = mapped[0].sequence_id.clone();
    let only = SegmentOptions { force: true, only: Some(HashSet::from([one.clone()])), ..Default::default() };
    let partial = segment_lake(&lake, &model, &only, &ProgressBar::hidden()).unwrap();
    assert_eq!(partial.takes, 1);
    assert_eq!(strings(&lake, "frame_predictions", "model_id").len(), frames);
    let run_ids: HashSet<String> = strings(&lake, "segments", "run_id").into_iter().collect();
    assert_eq!(run_ids.len(), 2, "one take from the partial run, the rest from the forced run");

    // A second model lives beside the first.
    let second = train_model(&lake, &tmp.path().join("second.onnx"), 2, 2);
    let model2 = SegmentModel::load(&second, Some(&lib), 1).unwrap();
    assert_ne!(model2.card().model_id, id);
    segment_lake(&lake, &model2, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    let models: HashSet<String> = strings(&lake, "frame_predictions", "model_id").into_iter().collect();
    assert_eq!(models.len(), 2);
    assert_eq!(strings(&lake, "frame_predictions", "model_id").len(), 2 * frames);
    assert_eq!(strings(&lake, "segments", "model_id").iter().filter(|m| **m == id).count(), rows);

    // eval reads a model's segments as a label source.
    let map = LabelMap::builtin("mixed-10").unwrap();
    let r = evaluate_sources(&lake, &SourceRef::labels(contact::SOURCE), &SourceRef::in_table("segments", id), &map, None).unwrap();
    assert!(r.metrics.all.frames > 0 && r.metrics.takes > 5);
}

/// `motionlake segment --lake LAKE --model MODEL --ort-lib LIB`.
fn segment_cmd(lake: &Path, model: &Path, lib: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_motionlake"));
    c.args(["segment", "--lake"]).arg(lake).arg("--model").arg(model).arg("--ort-lib").arg(lib);
    c
}

#[test]
fn cli_segment_and_index_with_model() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = ort_lib() else { return };
    let Some((lake, model)) = setup(tmp.path(), 2, 3) else { return };
    let bin = env!("CARGO_BIN_EXE_motionlake");
    let out = segment_cmd(lake.root(), &model, &lib).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["takes"].as_u64().unwrap() > 5);

    // A model file that is not ONNX: a clear error and exit status 2, the lake untouched.
    let bad = tmp.path().join("bad.onnx");
    std::fs::write(&bad, b"not a model").unwrap();
    let before = std::fs::read_link(lake.root().join("segments")).unwrap();
    let out = segment_cmd(lake.root(), &bad, &lib).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.onnx"), "{err}");
    assert_eq!(std::fs::read_link(lake.root().join("segments")).unwrap(), before);

    // index --model segments a fresh lake in the same run.
    let lake2 = tmp.path().join("lake2");
    let out = Command::new(bin)
        .arg("index")
        .arg(common::corpus("permissive/games105").unwrap())
        .arg("--lake")
        .arg(&lake2)
        .arg("--model")
        .arg(&model)
        .arg("--ort-lib")
        .arg(&lib)
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("segmented 6 takes"), "{stdout}");
    let lake2 = Lake::open(&lake2).unwrap();
    assert_eq!(strings(&lake2, "segments", "sequence_id").iter().collect::<HashSet<_>>().len(), 6);

    // Without a library the error says how to get one.
    let out = segment_cmd(lake.root(), &model, &tmp.path().join("missing/libonnxruntime.so")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("onnxruntime==1.31.1") || err.contains("make setup"), "{err}");
}

#[test]
fn a_changed_file_is_segmented_again_and_replaced() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = ort_lib() else { return };
    let Some(games) = common::corpus("permissive/games105") else { return };
    // A private copy of the GAMES-105 takes, so one file can change.
    let root = tmp.path().join("archive");
    std::fs::create_dir_all(&root).unwrap();
    for e in std::fs::read_dir(&games).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "bvh") {
            std::fs::copy(e.path(), root.join(e.file_name())).unwrap();
        }
    }
    let lake_dir = tmp.path().join("lake");
    let opts = IndexOptions { jobs: 2, ..IndexOptions::default() };
    index::run(std::slice::from_ref(&root), &lake_dir, &opts, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&lake_dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let model_path = train_model(&lake, &tmp.path().join("m.onnx"), 2, 4);
    let model = SegmentModel::load(&model_path, Some(&lib), 1).unwrap();
    let first = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    assert_eq!((first.takes, first.changed), (6, 0));
    let rows = strings(&lake, "frame_predictions", "model_id").len();

    // Edit one take: drop its last frame (and fix its frame count), then re-index.
    let file = root.join("walkF.bvh");
    let text = std::fs::read_to_string(&file).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    while lines.last().is_some_and(|l| l.trim().is_empty()) {
        lines.pop();
    }
    lines.pop();
    let frames_line = lines.iter().position(|l| l.trim_start().starts_with("Frames:")).unwrap();
    let n: usize = lines[frames_line].split_whitespace().nth(1).unwrap().parse().unwrap();
    let fixed = format!("Frames: {}", n - 1);
    lines[frames_line] = &fixed;
    std::fs::write(&file, lines.join("\n") + "\n").unwrap();
    let walk_frames = n;
    index::run(std::slice::from_ref(&root), &lake_dir, &opts, &ProgressBar::hidden()).unwrap();
    // Re-indexing retracts the edited take's predictions and segments at once.
    assert_eq!(strings(&lake, "frame_predictions", "model_id").len(), rows - walk_frames, "index retracts the changed take's rows");

    let again = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    assert_eq!((again.takes, again.already_segmented), (1, 5), "only the edited take runs again");
    assert_eq!(strings(&lake, "frame_predictions", "model_id").len(), rows - 1, "its old rows are replaced, one frame fewer");
    let hashes: HashSet<String> = strings(&lake, "segments", "content_hash").into_iter().collect();
    let current: HashSet<String> = read::sequences(&lake).unwrap().into_iter().map(|s| s.content_hash).collect();
    assert!(hashes.is_subset(&current), "every segment row names its take's current file");
}

/// The model `make run` ships: it loads, says what it is, and segments the sample takes.
#[test]
fn the_shipped_sample_model_segments_sample_data() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = ort_lib() else { return };
    let path = common::sample_data().join("models/dtfcn-sample.onnx");
    let model = SegmentModel::load(&path, Some(&lib), 1).unwrap();
    let card = model.card();
    assert_eq!((card.label_map.as_str(), card.architecture.width, card.receptive_field), ("mixed-10", 3, 243));
    assert_eq!(card.labels, LabelMap::builtin("mixed-10").unwrap().classes);
    assert_eq!(card.training["label_source"], "auto:contact-v2");
    // Minimum durations learned from its labels: its plain steps' are above the 0.1 s default.
    let mins = card.min_seconds.clone().expect("the shipped model carries learned minimum durations");
    assert_eq!(mins.len(), card.labels.len());
    let of = |name: &str| mins[card.labels.iter().position(|l| l == name).unwrap()];
    assert!(of("left_step") > 0.15 && of("right_step") > 0.15 && of("none") >= 0.1, "{mins:?}");
    assert!(card.training["cross_validation"]["accuracy"].as_f64().unwrap() > 50.0, "{}", card.training);

    let cmu = common::sample_data().join("cmu");
    index::run(&[cmu], &tmp.path().join("lake"), &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&tmp.path().join("lake")).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let s = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    assert_eq!(s.takes, 6);
    // 16_27 trained the model: its steps come back, alternating as in the auto-labels.
    let id = read::sequences(&lake).unwrap().into_iter().find(|t| t.source_path.ends_with("16_27.bvh")).unwrap().sequence_id;
    let segs = &motionlake::labels::table::read_source(&lake, &SourceRef::in_table("segments", "*")).unwrap()[&id];
    let steps: Vec<&str> = segs.iter().map(|s| s.primitive.as_str()).filter(|p| p.ends_with("step")).collect();
    assert!(steps.len() >= 5, "{steps:?}");
    let map = LabelMap::builtin("mixed-10").unwrap();
    let only = HashSet::from([id]);
    let r = evaluate_sources(&lake, &SourceRef::labels(contact::SOURCE), &SourceRef::in_table("segments", "*"), &map, Some(&only)).unwrap();
    assert!(r.metrics.all.accuracy > 90.0, "{}", r.metrics.all.accuracy);
}

/// Viterbi's segments, on real takes and a briefly trained (so flickering) model: they tile every
/// take, every segment inside a take lasts at least the minimum, and adjacent segments obey the
/// step grammar read from the class names; arg-max runs of the same probabilities are more.
#[test]
fn viterbi_segments_obey_the_step_grammar_and_the_minimum_duration() {
    use motionlake::segments::decode::Decoder;
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = ort_lib() else { return };
    let Some((lake, model_path)) = setup(tmp.path(), 3, 5) else { return };
    let model = SegmentModel::load(&model_path, Some(&lib), 1).unwrap();
    let id = model.card().model_id.clone();
    let viterbi = SegmentOptions { decoder: Decoder::Viterbi, min_seconds: Some(0.1), ..SegmentOptions::default() };
    let s = segment_lake(&lake, &model, &viterbi, &ProgressBar::hidden()).unwrap();
    assert_eq!(s.decoder, Decoder::Viterbi);
    let segs = motionlake::labels::table::read_source(&lake, &SourceRef::in_table("segments", id.clone())).unwrap();
    let side = |p: &str| if p.contains("left") { Some('L') } else if p.contains("right") { Some('R') } else { None };
    let step = |p: &str| p.ends_with("_step");
    let mut checked = 0;
    for take in read::sequences(&lake).unwrap().into_iter().filter(|t| t.ok && t.frame_count > 0) {
        let list = &segs[&take.sequence_id];
        let min = (0.1 * take.fps).round() as usize;
        assert_eq!((list.first().unwrap().start, list.last().unwrap().end), (0, take.frame_count), "{}", take.source_path);
        for (i, seg) in list.iter().enumerate() {
            if i > 0 && i + 1 < list.len() {
                assert!(seg.end - seg.start >= min, "{}: {} lasts {} frames, under {min}", take.source_path, seg.primitive, seg.end - seg.start);
            }
        }
        for w in list.windows(2) {
            let (a, b) = (w[0].primitive.as_str(), w[1].primitive.as_str());
            assert_eq!(w[0].end, w[1].start);
            assert!(!(step(a) && step(b) && side(a) == side(b)), "{}: {a} then {b} at frame {}", take.source_path, w[1].start);
            assert!(!b.starts_with("begin_") || a == "none", "{}: {a} then {b}", take.source_path);
            assert!(!a.starts_with("end_") || b == "none", "{}: {a} then {b}", take.source_path);
            checked += 1;
        }
    }
    assert!(checked > 20, "{checked} boundaries");
    let decoded = s.segments;
    let argmax = segment_lake(&lake, &model, &SegmentOptions { force: true, ..SegmentOptions::default() }, &ProgressBar::hidden()).unwrap();
    assert_eq!(argmax.decoder, Decoder::Argmax);
    assert!(decoded < argmax.segments, "Viterbi {decoded} segments, arg-max {}", argmax.segments);

    // A model whose card carries a minimum per class decodes with them, unless the run gives one.
    // 0.6 s for steps is more than most steps here last (0.45-0.6 s), so the 0.1 s decoding above
    // has inner steps under it and the per-class one must not. A minimum is at most the
    // decoder's chain cap in frames (64: 0.53 s at CMU's 120 fps).
    let step_min = |p: &str| if p.ends_with("step") { 0.6 } else { 0.1 };
    // `MAX_CHAIN` in crates/model/src/segments/decode.rs.
    const CHAIN_CAP: usize = 64;
    let min_frames = |p: &str, fps: f64| ((step_min(p) * fps).round() as usize).min(CHAIN_CAP);
    let short_inner_steps = |segs: &std::collections::BTreeMap<String, Vec<motionlake::labels::Segment>>| -> (usize, usize) {
        let (mut inner, mut short) = (0, 0);
        for take in read::sequences(&lake).unwrap().into_iter().filter(|t| t.ok && t.frame_count > 0) {
            let list = &segs[&take.sequence_id];
            for seg in list.iter().skip(1).take(list.len().saturating_sub(2)) {
                let min = min_frames(&seg.primitive, take.fps);
                if step(&seg.primitive) {
                    inner += 1;
                    short += usize::from(seg.end - seg.start < min);
                }
            }
        }
        (inner, short)
    };
    let (inner, short) = short_inner_steps(&segs);
    assert!(inner > 5 && short > 0, "the 0.1 s decoding: {inner} inner steps, {short} under 0.6 s");
    let per_class = train_model_with(&lake, &tmp.path().join("per-class.onnx"), 3, 5, |classes| Some(classes.iter().map(|c| step_min(c)).collect()));
    let model = SegmentModel::load(&per_class, Some(&lib), 1).unwrap();
    let id = model.card().model_id.clone();
    let learned = SegmentOptions { decoder: Decoder::Viterbi, ..SegmentOptions::default() };
    let s = segment_lake(&lake, &model, &learned, &ProgressBar::hidden()).unwrap();
    let per_class_segs = motionlake::labels::table::read_source(&lake, &SourceRef::in_table("segments", id)).unwrap();
    for take in read::sequences(&lake).unwrap().into_iter().filter(|t| t.ok && t.frame_count > 0) {
        let list = &per_class_segs[&take.sequence_id];
        for seg in list.iter().skip(1).take(list.len().saturating_sub(2)) {
            let min = min_frames(&seg.primitive, take.fps);
            assert!(seg.end - seg.start >= min, "{}: {} lasts {} frames, under its {min}", take.source_path, seg.primitive, seg.end - seg.start);
        }
    }
    let (inner, short) = short_inner_steps(&per_class_segs);
    assert!(inner > 0 && short == 0, "the card's minimums: {inner} inner steps, {short} under 0.6 s");
    assert!(s.segments <= decoded, "longer minimums never make more segments: {} vs {decoded}", s.segments);
}
