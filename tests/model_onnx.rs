//! ONNX export and ONNX Runtime inference: the exported graph run by ONNX Runtime equals our own
//! forward pass on real takes' motion images, chunked inference equals whole-take inference, bad
//! model files are clear errors, and the ONNX checker accepts what we write.
//!
//! Tests that need ONNX Runtime skip with a message when the library cannot be resolved
//! (`make test` installs it and sets ORT_DYLIB_PATH).

mod common;

use common::card_for;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Instant;

use indicatif::ProgressBar;
use motionlake::features::MotionImage;
use motionlake::index::{self, IndexOptions};
use motionlake::lake::{read, Lake};
use motionlake::model::card::CARD_FORMAT;
use motionlake::model::dtfcn::image_input;
use motionlake::model::onnx::{self, Attr, Dim, Proto};
use motionlake::model::runtime::{self, InferenceOptions, SegmentModel};
use motionlake::model::{Architecture, Model, ModelCard};

/// The ONNX Runtime library, or None with a SKIP message (a failure under `make test`).
fn ort_lib() -> Option<PathBuf> {
    common::ort_lib_or_skip()
}

/// Motion images of real takes (indexed into a fresh lake), by file stem.
fn images() -> &'static [(String, MotionImage)] {
    static IMAGES: OnceLock<Vec<(String, MotionImage)>> = OnceLock::new();
    IMAGES.get_or_init(|| {
        let Some(cmu) = common::corpus("permissive/cmu") else {
            // sample_data has 16_27 too; the long take is only in the corpus.
            return load_images(&[common::sample_data().join("cmu/16_27.bvh")]);
        };
        load_images(&[cmu.join("16_27.bvh"), cmu.join("131_02.bvh")])
    })
}

fn load_images(files: &[PathBuf]) -> Vec<(String, MotionImage)> {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let options = IndexOptions { jobs: 2, ..IndexOptions::default() };
    index::run(files, &lake_dir, &options, &ProgressBar::hidden()).expect("index run");
    let lake = Lake::open(&lake_dir).unwrap();
    let mut out = Vec::new();
    for s in read::sequences(&lake).unwrap() {
        let stem = Path::new(&s.source_path).file_stem().unwrap().to_string_lossy().into_owned();
        let image = read::motion_image(&lake, &s.sequence_id).unwrap().unwrap_or_else(|| panic!("{stem} has no motion image"));
        out.push((stem, image));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(!out.is_empty());
    out
}

fn longest() -> &'static MotionImage {
    &images().iter().max_by_key(|(_, i)| i.frames).unwrap().1
}


/// Exports a random network of kernel width `w` into `dir`.
fn export_random(dir: &Path, w: usize, seed: u64) -> (Model, ModelCard, PathBuf) {
    let arch = Architecture::thesis(w, 10);
    let net = Model::new(arch.clone(), seed).unwrap();
    let card = card_for(&arch);
    let bytes = onnx::export(&net, &card).unwrap();
    let path = dir.join(format!("dtfcn-w{w}.onnx"));
    std::fs::write(&path, bytes).unwrap();
    (net, card, path)
}

/// max |a − b| between ONNX Runtime's `[frames][classes]` and our `[classes][frames]`.
fn max_diff(ort: &[f32], ours: &[f32], frames: usize, classes: usize) -> f32 {
    assert_eq!(ort.len(), frames * classes);
    assert_eq!(ours.len(), frames * classes);
    let mut d = 0f32;
    for t in 0..frames {
        for c in 0..classes {
            d = d.max((ort[t * classes + c] - ours[c * frames + t]).abs());
        }
    }
    d
}

fn parity(w: usize) {
    let Some(lib) = ort_lib() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let (net, card, path) = export_random(tmp.path(), w, 42 + w as u64);
    let model = SegmentModel::load(&path, Some(&lib), 1).unwrap();
    assert_eq!(model.card().labels, card.labels);
    assert_eq!(model.card().model_id, onnx::model_id(&net, &card).unwrap());
    assert_eq!(model.halo(), (card.receptive_field - 1) / 2);
    for (name, image) in images() {
        let ort = model.predict_whole(image).unwrap();
        let ours = net.forward(&image_input::<f32>(image), image.frames).unwrap();
        let d = max_diff(&ort, &ours, image.frames, card.labels.len());
        eprintln!("parity w={w} {name} ({} frames): max |ort − forward| = {d:.3e}", image.frames);
        assert!(d < 1e-4, "w={w} {name}: {d}");
        // Rows are distributions.
        for row in ort.chunks_exact(card.labels.len()) {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        }
    }
}

#[test]
fn ort_matches_forward_w3() {
    parity(3);
}

#[test]
fn ort_matches_forward_w1() {
    parity(1);
}

#[test]
fn ort_matches_forward_w5() {
    parity(5);
}

#[test]
fn chunked_inference_equals_whole_take() {
    let Some(lib) = ort_lib() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let (_, _, path) = export_random(tmp.path(), 3, 7);
    let mut model = SegmentModel::load(&path, Some(&lib), 1).unwrap();
    let image = longest();
    let whole = model.predict_whole(image).unwrap();
    let chunk = 300;
    assert!(image.frames > 3 * chunk, "the long take has only {} frames", image.frames);
    let chunked = model.predict_chunked(image, chunk).unwrap();
    let d = whole.iter().zip(&chunked).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    eprintln!("chunked ({chunk}-frame cores, halo {}) vs whole on {} frames: max diff {d:.3e}", model.halo(), image.frames);
    assert_eq!(whole.len(), chunked.len());
    assert!(d < 1e-5, "{d}");
    // The global maximum is what makes this exact: the first window run alone normalizes by its
    // own maximum and gives other probabilities.
    let first = MotionImage { height: image.height, frames: chunk + model.halo(), pixels: image.pixels[..(chunk + model.halo()) * image.height * 3].to_vec() };
    let alone = model.predict_whole(&first).unwrap();
    let d_alone = alone[..chunk * 10].iter().zip(&whole).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    eprintln!("first window alone vs whole: max diff {d_alone:.3e}");
    // predict() chunks past max_whole_frames.
    model.set_options(InferenceOptions { max_whole_frames: 500, chunk_frames: 250 });
    let via_predict = model.predict(image).unwrap();
    let d2 = whole.iter().zip(&via_predict).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(d2 < 1e-5, "{d2}");
    // Odd chunk sizes: a last chunk of one frame, a chunk size of one.
    let short = &images()[0].1;
    let whole_short = model.predict_whole(short).unwrap();
    for chunk in [short.frames - 1, 1] {
        let c = model.predict_chunked(short, chunk).unwrap();
        let d = whole_short.iter().zip(&c).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d < 1e-5, "chunk {chunk}: {d}");
    }
}

/// A model that is valid ONNX but whose input is `[1, 3, frames]` (rank 3): an Identity graph.
fn wrong_rank_model(card: &ModelCard) -> Vec<u8> {
    let mut g = Proto::new();
    g.string(onnx::graph_field::NAME, "identity");
    g.message(onnx::graph_field::NODE, |n| onnx::node(n, "id", "Identity", &["motion_image"], &["probabilities"], &[]));
    g.message(onnx::graph_field::NODE, |n| {
        onnx::node(n, "fm", "ReduceMax", &["motion_image"], &["frame_max"], &[Attr::Ints("axes", &[1]), Attr::Int("keepdims", 0)])
    });
    let shape = [Dim::Value(1), Dim::Value(3), Dim::Param("frames")];
    g.message(onnx::graph_field::INPUT, |v| onnx::value_info(v, "motion_image", onnx::ELEM_FLOAT, &shape));
    g.message(onnx::graph_field::OUTPUT, |v| onnx::value_info(v, "probabilities", onnx::ELEM_FLOAT, &shape));
    g.message(onnx::graph_field::OUTPUT, |v| onnx::value_info(v, "frame_max", onnx::ELEM_FLOAT, &[Dim::Value(1), Dim::Param("frames")]));
    onnx::model(&g, "wrong rank", &onnx::card_metadata(card).unwrap())
}

#[test]
fn bad_models_are_clear_errors() {
    let Some(lib) = ort_lib() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let arch = Architecture { filters: vec![4, 4], ..Architecture::thesis(3, 3) };
    let net = Model::new(arch.clone(), 1).unwrap();
    let card = card_for(&arch);
    let load = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = SegmentModel::load(&p, Some(&lib), 1).expect_err(name).message;
        eprintln!("{name}: {e}");
        assert!(e.contains(name), "{name}: the message should name the file: {e}");
        e
    };

    // The small model itself loads.
    let good = dir.join("good.onnx");
    std::fs::write(&good, onnx::export(&net, &card).unwrap()).unwrap();
    SegmentModel::load(&good, Some(&lib), 1).unwrap();

    let e = load("garbage.onnx", b"this is not a protobuf at all, just some text\x00\xff\xfe");
    assert!(e.contains("not an ONNX model"), "{e}");
    let e = load("empty.onnx", b"");
    assert!(e.contains("empty"), "{e}");

    let mut nine = card.clone();
    nine.labels.pop();
    let e = load("two-labels.onnx", &onnx::export_with_metadata(&net, &onnx::card_metadata(&nine).unwrap()).unwrap());
    assert!(e.contains("2 labels") && e.contains("3 output classes"), "{e}");

    // A card valid by itself (4 labels, 4 classes) on a 3-class network.
    let mut four = card_for(&Architecture { classes: 4, ..arch.clone() });
    four.model_id = "x".into();
    let e = load("four-classes.onnx", &onnx::export_with_metadata(&net, &onnx::card_metadata(&four).unwrap()).unwrap());
    assert!(e.contains("4 labels") && e.contains("3 classes"), "{e}");

    let e = load("no-card.onnx", &onnx::export_with_metadata(&net, &[]).unwrap());
    assert!(e.contains("no model card"), "{e}");

    let e = load("bad-card.onnx", &onnx::export_with_metadata(&net, &[(onnx::CARD_KEY.to_string(), "{\"labels\": 3}".to_string())]).unwrap());
    assert!(e.contains("not valid"), "{e}");

    let e = load("rank3.onnx", &wrong_rank_model(&card));
    assert!(e.contains("rank 4"), "{e}");

    let e = SegmentModel::load(&dir.join("absent.onnx"), Some(&lib), 1).unwrap_err().message;
    assert!(e.contains("cannot read"), "{e}");

    // The wrong library: never a panic.
    let fake = dir.join("libonnxruntime.so.0.0.0");
    std::fs::write(&fake, b"not a library").unwrap();
    let e = runtime::runtime(Some(&fake)).unwrap_err().message;
    eprintln!("fake library: {e}");
    let e = runtime::resolve_library(Some(&dir.join("nope.so"))).unwrap_err().message;
    assert!(e.contains("make setup"), "{e}");

    // An image of the wrong height.
    let model = SegmentModel::load(&good, Some(&lib), 1).unwrap();
    let e = model.predict(&MotionImage { height: 10, frames: 2, pixels: vec![0; 60] }).unwrap_err().message;
    assert!(e.contains("10 rows"), "{e}");
    assert!(model.predict(&MotionImage { height: 224, frames: 0, pixels: vec![] }).is_err());
}

#[test]
fn export_fills_and_records_the_card() {
    let arch = Architecture { filters: vec![4, 4], ..Architecture::thesis(3, 3) };
    let net = Model::new(arch.clone(), 1).unwrap();
    let card = card_for(&arch);
    let a = onnx::export(&net, &card).unwrap();
    assert_eq!(a, onnx::export(&net, &card).unwrap(), "export is deterministic");
    let id = onnx::model_id(&net, &card).unwrap();
    assert_eq!(id.len(), 16);
    assert!(a.windows(id.len()).any(|w| w == id.as_bytes()), "the model id is in the file");
    let other = Model::new(arch.clone(), 2).unwrap();
    assert_ne!(id, onnx::model_id(&other, &card).unwrap());
    // A card for another shape is refused.
    let wrong = card_for(&Architecture { width: 5, ..arch });
    assert!(onnx::export(&net, &wrong).is_err());
}

#[test]
fn onnx_checker_accepts_the_export() {
    let Some(python) = common::python_with(&["onnx"]) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let (_, card, path) = export_random(tmp.path(), 3, 3);
    let script = r#"
import json, sys, onnx
m = onnx.load(sys.argv[1])
onnx.checker.check_model(m, full_check=True)
meta = {p.key: p.value for p in m.metadata_props}
g = m.graph
dims = lambda v: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
print(json.dumps({
    "ir": m.ir_version, "opset": [(o.domain, o.version) for o in m.opset_import],
    "producer": m.producer_name, "inputs": {i.name: dims(i) for i in g.input},
    "outputs": {o.name: dims(o) for o in g.output}, "meta": meta,
}))
"#;
    let out = Command::new(&python).arg("-c").arg(script).arg(&path).output().unwrap();
    assert!(out.status.success(), "onnx.checker: {}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["ir"], 8);
    assert_eq!(v["opset"], serde_json::json!([["", 17]]));
    assert_eq!(v["producer"], "motionlake");
    assert_eq!(v["inputs"]["motion_image"], serde_json::json!([1, 3, 224, "frames"]));
    assert_eq!(v["inputs"]["norm_max"], serde_json::json!([1]));
    assert_eq!(v["outputs"]["probabilities"], serde_json::json!([1, "frames", 10]));
    assert_eq!(v["outputs"]["frame_max"], serde_json::json!([1, "frames"]));
    let meta = &v["meta"];
    assert_eq!(meta["motionlake.format"], CARD_FORMAT);
    assert_eq!(meta["motionlake.label_map"], "test-random");
    assert_eq!(meta["motionlake.receptive_field"], "243");
    let back: ModelCard = serde_json::from_str(meta["motionlake.card"].as_str().unwrap()).unwrap();
    assert_eq!(back.labels, card.labels);
    assert_eq!(back.model_id.len(), 16);
}

/// Throughput, not a test: `cargo test --release --test model_onnx -- --ignored --nocapture`.
/// Set MOTIONLAKE_ORT_THREADS (default 2) and MOTIONLAKE_ORT_FRAMES (default 32768);
/// MOTIONLAKE_ORT_SAVE=<path> keeps the model file (for profiling with onnxruntime in Python).
#[test]
#[ignore]
fn throughput() {
    let Some(lib) = ort_lib() else { return };
    let threads: usize = std::env::var("MOTIONLAKE_ORT_THREADS").ok().and_then(|v| v.parse().ok()).unwrap_or(2);
    let frames: usize = std::env::var("MOTIONLAKE_ORT_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(32_768);
    let tmp = tempfile::tempdir().unwrap();
    let (net, _, path) = export_random(tmp.path(), 3, 5);
    if let Some(keep) = std::env::var_os("MOTIONLAKE_ORT_SAVE") {
        std::fs::copy(&path, keep).unwrap();
    }
    let model = SegmentModel::load(&path, Some(&lib), threads).unwrap();
    // A long take: the real takes' columns repeated.
    let src = longest();
    let n = src.height * 3;
    let pixels: Vec<u8> = (0..frames).flat_map(|f| src.column(f % src.frames).iter().copied()).collect();
    let image = MotionImage { height: src.height, frames, pixels };
    assert_eq!(image.pixels.len(), frames * n);
    model.predict(&image).unwrap(); // warm-up
    let flops = net.architecture().flops_per_frame() as f64;
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t0 = Instant::now();
        model.predict(&image).unwrap();
        best = best.min(t0.elapsed().as_secs_f64());
    }
    let fps = frames as f64 / best;
    eprintln!(
        "ort w=3 threads={threads}: {frames} frames, best of 5 {:.3} s = {:.0} frames/s, {:.1} GFLOP/s ({:.3} MFLOP/frame)",
        best,
        fps,
        fps * flops / 1e9,
        flops / 1e6
    );
    let mut input = Vec::new();
    for pass in ["fresh", "reused"] {
        let t0 = Instant::now();
        runtime::input_window_into(&image, 0, frames, &mut input);
        eprintln!("input conversion into a {pass} buffer: {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
    }
    drop(input);
    let t0 = Instant::now();
    let x = image_input::<f32>(&image);
    net.forward(&x, frames).unwrap();
    let s = t0.elapsed().as_secs_f64();
    eprintln!("Network::forward (matrixmultiply, 1 thread): {:.0} frames/s, {:.1} GFLOP/s", frames as f64 / s, frames as f64 * flops / s / 1e9);
}
