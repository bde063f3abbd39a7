//! Every network family (DT-FCN, Dense-FFN, ED-TCN, DilatedTCN, Bi-LSTM) end to end through the
//! public API: the exported ONNX graph run by ONNX Runtime equals our own forward pass (small
//! instances at odd lengths, and the thesis sizes), the input scaling is part of the graph, the
//! analytic gradient equals finite differences, a short training run learns a two-class task
//! that needs the image, and class balancing keeps exactly `S_min` frames per class.
//!
//! Tests that need ONNX Runtime skip with a message when the library cannot be resolved, and fail
//! under `MOTIONLAKE_REQUIRE_ORT=1` (`make test`).

mod common;

use common::card_for;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use indicatif::ProgressBar;
use motionlake::features::MotionImage;
use motionlake::index::{self, IndexOptions};
use motionlake::random::SplitMix64;
use motionlake::lake::{read, Lake};
use motionlake::model::dtfcn::image_input;
use motionlake::model::ops::IGNORE_TARGET;
use motionlake::model::onnx;
use motionlake::model::runtime::SegmentModel;
use motionlake::model::train::{self, Example, TrainOptions};
use motionlake::model::{ArchKind, Architecture, InputRange, Model, Net};

// ---------------------------------------------------------------------------------------------
// Inputs

/// The motion image of a real take (sample_data's CMU 16_27, indexed into a fresh lake).
fn real_image() -> &'static MotionImage {
    static IMAGE: OnceLock<MotionImage> = OnceLock::new();
    IMAGE.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        let lake_dir = tmp.path().join("lake");
        let files = [common::sample_data().join("cmu/16_27.bvh")];
        let options = IndexOptions { jobs: 2, ..IndexOptions::default() };
        index::run(&files, &lake_dir, &options, &ProgressBar::hidden()).expect("index run");
        let lake = Lake::open(&lake_dir).unwrap();
        let seqs = read::sequences(&lake).unwrap();
        assert_eq!(seqs.len(), 1);
        let image = read::motion_image(&lake, &seqs[0].sequence_id).unwrap().expect("16_27 has a motion image");
        assert!(image.frames > 50 && image.height == 224, "{} frames, {} rows", image.frames, image.height);
        image
    })
}

/// A `height`-row, `frames`-frame image made of the real take's bytes: evenly spaced rows of its
/// image, its frames from `offset` on, cycled when the take is shorter.
fn image_of(height: usize, frames: usize, offset: usize) -> MotionImage {
    let src = real_image();
    let mut pixels = Vec::with_capacity(frames * height * 3);
    for f in 0..frames {
        let column = src.column((offset + f) % src.frames);
        for r in 0..height {
            let row = r * src.height / height;
            pixels.extend_from_slice(&column[row * 3..row * 3 + 3]);
        }
    }
    MotionImage { height, frames, pixels }
}

fn unit(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Adds `±amplitude` uniform noise to every parameter: biases become non-zero, so every bias
/// (and the export of each) matters.
fn jitter<R: motionlake::model::ops::Real>(net: &mut Net<R>, seed: u64, amplitude: f64) {
    let mut rng = SplitMix64::new(seed);
    for s in net.parameters_mut() {
        for p in s.iter_mut() {
            *p += R::from_f64(amplitude * (2.0 * unit(&mut rng) - 1.0));
        }
    }
}

/// A small instance of each family, with every structural feature present: DT-FCN with three
/// dilations, a two-layer FFN, a two-level ED-TCN (pools twice), a DilatedTCN of two stacks.
fn small(kind: ArchKind, classes: usize) -> Architecture {
    let base = Architecture { height: 8, ..Architecture::default_for(kind, classes) };
    match kind {
        ArchKind::Dtfcn => Architecture { filters: vec![6, 5, 4], ..base },
        ArchKind::Ffn => Architecture { filters: vec![7, 5], ..base },
        ArchKind::Edtcn => Architecture { width: 5, filters: vec![6, 5], ..base },
        ArchKind::Dilatedtcn => Architecture { filters: vec![6], stacks: 2, depth: 3, ..base },
        ArchKind::Bilstm => Architecture { filters: vec![5], ..base },
    }
}

// ---------------------------------------------------------------------------------------------
// ONNX

/// The ONNX Runtime library, or None with a SKIP message (a failure under `make test`).
fn ort_lib() -> Option<PathBuf> {
    common::ort_lib_or_skip()
}


/// Exports `net` into `dir/name.onnx` and loads it with ONNX Runtime; checks the card came back.
fn export_and_load(net: &Model, dir: &Path, name: &str, lib: &Path) -> SegmentModel {
    let arch = net.architecture();
    let card = card_for(arch);
    let bytes = onnx::export(net, &card).unwrap_or_else(|e| panic!("{name}: export: {e}"));
    let path = dir.join(format!("{name}.onnx"));
    std::fs::write(&path, bytes).unwrap();
    let model = SegmentModel::load(&path, Some(lib), 1).unwrap_or_else(|e| panic!("{name}: load: {e}"));
    let back = model.card();
    assert_eq!(back.architecture, *arch, "{name}: the card's architecture");
    assert_eq!(back.receptive_field, arch.receptive_field(), "{name}");
    assert_eq!(back.labels, card.labels, "{name}");
    assert_eq!(back.model_id, onnx::model_id(net, &card).unwrap(), "{name}");
    model
}

/// max |a − b| between ONNX Runtime's `[frames][classes]` and our `[classes][frames]`; checks the
/// ONNX rows are distributions.
fn max_diff(ort: &[f32], ours: &[f32], frames: usize, classes: usize, what: &str) -> f32 {
    assert_eq!(ort.len(), frames * classes, "{what}: ONNX output size");
    assert_eq!(ours.len(), frames * classes, "{what}: forward output size");
    let mut d = 0f32;
    for t in 0..frames {
        let mut sum = 0f32;
        for c in 0..classes {
            let (a, b) = (ort[t * classes + c], ours[c * frames + t]);
            assert!(a.is_finite() && b.is_finite(), "{what}: frame {t} class {c}: {a} vs {b}");
            d = d.max((a - b).abs());
            sum += a;
        }
        assert!((sum - 1.0).abs() < 1e-4, "{what}: frame {t} sums to {sum}");
    }
    d
}

/// ONNX Runtime on `image` against `net.forward`, the largest difference.
fn parity(net: &Model, model: &SegmentModel, image: &MotionImage, what: &str) -> f32 {
    let classes = net.architecture().classes;
    let ort = model.predict(image).unwrap_or_else(|e| panic!("{what}: predict: {e}"));
    let ours = net.forward(&image_input::<f32>(image), image.frames).unwrap();
    max_diff(&ort, &ours, image.frames, classes, what)
}

#[test]
fn onnx_export_matches_training_forward_for_every_architecture() {
    let Some(lib) = ort_lib() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let started = Instant::now();
    let mut failures = Vec::new();
    // Odd lengths matter: ED-TCN pools by 2 twice (an odd last frame pooled alone) and crops.
    let lengths = [1, 2, 3, 7, 50, 333];
    for (k, kind) in ArchKind::ALL.into_iter().enumerate() {
        let arch = small(kind, 3);
        let mut net = Model::new(arch.clone(), 40 + k as u64).unwrap();
        jitter(&mut net, 90 + k as u64, 0.3);
        let model = export_and_load(&net, tmp.path(), &format!("small-{kind}"), &lib);
        if kind != ArchKind::Dtfcn {
            assert_eq!(model.card().architecture.input_range, InputRange::Symmetric, "{kind}: the thesis' [-1, 1] for the benchmarks");
        }
        let mut worst = 0f32;
        for (i, &frames) in lengths.iter().enumerate() {
            let image = image_of(arch.height, frames, 17 * i);
            let what = format!("{kind} H={} {frames} frames", arch.height);
            let d = parity(&net, &model, &image, &what);
            worst = worst.max(d);
            if !(d < 1e-4) {
                failures.push(format!("{what}: max |onnx − forward| = {d:.3e}"));
            }
        }
        eprintln!("{kind:>10} small ({} parameters, rf {}): max |onnx − forward| = {worst:.3e} over {lengths:?} frames", arch.parameter_count(), arch.receptive_field());
    }
    // The thesis sizes (H = 224, C = 10), on a few hundred frames of the real take.
    let frames = 301;
    for (k, kind) in ArchKind::ALL.into_iter().enumerate() {
        let t0 = Instant::now();
        let arch = Architecture::default_for(kind, 10);
        let mut net = Model::new(arch.clone(), 7 + k as u64).unwrap();
        jitter(&mut net, 70 + k as u64, 0.05);
        let model = export_and_load(&net, tmp.path(), &format!("thesis-{kind}"), &lib);
        let image = image_of(arch.height, frames, 5);
        let what = format!("{kind} thesis size, {frames} frames");
        let d = parity(&net, &model, &image, &what);
        if !(d < 1e-4) {
            failures.push(format!("{what}: max |onnx − forward| = {d:.3e}"));
        }
        eprintln!("{kind:>10} thesis ({} parameters): max |onnx − forward| = {d:.3e} on {frames} frames ({:.2} s)", arch.parameter_count(), t0.elapsed().as_secs_f64());
    }
    eprintln!("parity took {:.1} s", started.elapsed().as_secs_f64());
    assert!(failures.is_empty(), "ONNX Runtime disagrees with the forward pass:\n  {}", failures.join("\n  "));
}

/// The same weights read as bytes and as [−1, 1] are different functions, in our forward pass and
/// in the exported graph alike: the scaling is in the network, not a flag beside it. A family
/// that cannot honour a range must refuse it rather than record it and ignore it.
#[test]
fn input_range_is_part_of_the_graph_for_every_architecture() {
    let Some(lib) = ort_lib() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let image = image_of(8, 40, 3);
    let input = image_input::<f32>(&image);
    let mut failures = Vec::new();
    for (k, kind) in ArchKind::ALL.into_iter().enumerate() {
        let base = small(kind, 3);
        let archs = [InputRange::Bytes, InputRange::Symmetric].map(|input_range| Architecture { input_range, ..base.clone() });
        let nets: Vec<Result<Model, _>> = archs.iter().map(|a| Model::new(a.clone(), 60 + k as u64)).collect();
        let (bytes, symmetric) = match (&nets[0], &nets[1]) {
            (Ok(b), Ok(s)) => (b.clone(), s.clone()),
            (b, s) => {
                // Refusing a range is acceptable; the family's default range must build.
                let default = archs.iter().position(|a| a.input_range == kind.default_input_range()).unwrap();
                assert!(nets[default].is_ok(), "{kind}: its default range does not build: {:?}", nets[default]);
                eprintln!("{kind:>10}: refuses a range: bytes {:?}, symmetric {:?}", b.as_ref().err(), s.as_ref().err());
                continue;
            }
        };
        assert_eq!(bytes.parameters(), symmetric.parameters(), "{kind}: the seed alone picks the weights");
        let (pb, ps) = (bytes.forward(&input, image.frames).unwrap(), symmetric.forward(&input, image.frames).unwrap());
        let forward_gap = pb.iter().zip(&ps).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        let mb = export_and_load(&bytes, tmp.path(), &format!("bytes-{kind}"), &lib);
        let ms = export_and_load(&symmetric, tmp.path(), &format!("symmetric-{kind}"), &lib);
        assert_eq!(ms.card().architecture.input_range, InputRange::Symmetric, "{kind}");
        assert_eq!(mb.card().architecture.input_range, InputRange::Bytes, "{kind}");
        let (ob, os) = (mb.predict(&image).unwrap(), ms.predict(&image).unwrap());
        let onnx_gap = ob.iter().zip(&os).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        let db = max_diff(&ob, &pb, image.frames, 3, &format!("{kind} bytes"));
        let ds = max_diff(&os, &ps, image.frames, 3, &format!("{kind} symmetric"));
        eprintln!("{kind:>10}: bytes vs symmetric differ by {forward_gap:.3e} (forward), {onnx_gap:.3e} (onnx); onnx − forward {db:.1e} / {ds:.1e}");
        if !(forward_gap > 1e-3 && onnx_gap > 1e-3) {
            failures.push(format!("{kind}: input_range Bytes and Symmetric give the same probabilities (forward gap {forward_gap:.3e}, onnx gap {onnx_gap:.3e}): the range is recorded in the card but not applied"));
        }
        if !(db < 1e-4 && ds < 1e-4) {
            failures.push(format!("{kind}: onnx − forward {db:.3e} (bytes), {ds:.3e} (symmetric)"));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

// ---------------------------------------------------------------------------------------------
// Gradients

/// A tiny instance of each family for the finite-difference check.
fn tiny(kind: ArchKind) -> Architecture {
    let base = Architecture { height: 2, ..Architecture::default_for(kind, 3) };
    match kind {
        ArchKind::Dtfcn => Architecture { width: 3, filters: vec![3, 4], ..base },
        ArchKind::Ffn => Architecture { filters: vec![4, 3], ..base },
        ArchKind::Edtcn => Architecture { width: 3, filters: vec![3, 4], ..base },
        ArchKind::Dilatedtcn => Architecture { filters: vec![3], stacks: 2, depth: 2, ..base },
        ArchKind::Bilstm => Architecture { filters: vec![3], ..base },
    }
}

/// Worst relative error of the analytic gradient against central differences (h = 1e-5), with a
/// floor of 1e-4 × the largest gradient; dropout re-seeded identically for every evaluation.
fn gradient_error(net: &mut Net<f64>, input: &[f64], frames: usize, targets: &[i32], p: f64) -> (f64, usize) {
    let eval = |net: &Net<f64>, grad: &mut Net<f64>| {
        let mut rng = SplitMix64::new(5);
        let dropout = (p > 0.0).then_some((&mut rng, p));
        net.loss_and_gradient(input, frames, targets, 1.0, dropout, grad).unwrap().loss_sum
    };
    let mut grad = net.zeros_like();
    eval(net, &mut grad);
    let analytic: Vec<f64> = grad.parameters().iter().flat_map(|s| s.iter().copied()).collect();
    let count: usize = net.parameters().iter().map(|s| s.len()).sum();
    assert_eq!(analytic.len(), count);
    let largest = analytic.iter().fold(0f64, |m, g| m.max(g.abs()));
    assert!(largest > 0.0, "the gradient is zero");
    let bump = |net: &mut Net<f64>, mut k: usize, delta: f64| {
        for s in net.parameters_mut() {
            if k < s.len() {
                s[k] += delta;
                return;
            }
            k -= s.len();
        }
        unreachable!()
    };
    // Not 1e-6: there the rounding of a loss of ~7 (≈ 1e-9 absolute in the quotient) alone reaches
    // 0.97 of the tolerance on DilatedTCN's smallest gradients; at 1e-5 the worst error of every
    // family is 6× below it, and a wrong gradient is off by far more.
    let h = 1e-5;
    let mut worst = 0f64;
    let mut scratch = net.zeros_like();
    for k in 0..count {
        bump(net, k, h);
        let up = eval(net, &mut scratch);
        bump(net, k, -2.0 * h);
        let down = eval(net, &mut scratch);
        bump(net, k, h);
        let numeric = (up - down) / (2.0 * h);
        let err = (numeric - analytic[k]).abs() / numeric.abs().max(analytic[k].abs()).max(1e-4 * largest);
        worst = worst.max(err);
    }
    (worst, count)
}

#[test]
fn gradients_match_finite_differences_for_every_architecture() {
    let mut failures = Vec::new();
    for (k, kind) in ArchKind::ALL.into_iter().enumerate() {
        let arch = tiny(kind);
        let mut net = Net::<f64>::new(arch.clone(), 3 + k as u64).unwrap();
        jitter(&mut net, 11 + k as u64, 0.2);
        // An odd length (ED-TCN's odd last frame pooled alone), an unscored frame.
        let frames = 7;
        let image = image_of(arch.height, frames, 29);
        let input: Vec<f64> = image_input(&image);
        let targets: Vec<i32> = (0..frames).map(|t| if t == 2 { IGNORE_TARGET } else { (t % 3) as i32 }).collect();
        for p in [0.0, 0.3] {
            let (worst, count) = gradient_error(&mut net, &input, frames, &targets, p);
            eprintln!("{kind:>10}: {count} parameters, dropout {p}: worst relative error {worst:.2e}");
            if !(worst < 1e-5) {
                failures.push(format!("{kind} (dropout {p}): worst relative error {worst:e}"));
            }
        }
    }
    assert!(failures.is_empty(), "analytic gradients disagree with finite differences:\n  {}", failures.join("\n  "));
}

// ---------------------------------------------------------------------------------------------
// Training

/// A synthetic take: segments of 12..=40 frames alternating between class 0 and 1. Rows 2..5 of
/// the green plane are high (170..255) in class-1 frames and low (0..85) in class-0 frames; every
/// other byte is uniform noise, so the class can be read from the image only.
fn synthetic_take(seed: u64, frames: usize) -> (MotionImage, Vec<Option<usize>>) {
    let height = 8;
    let mut rng = SplitMix64::new(seed);
    let mut classes = Vec::with_capacity(frames + 40);
    let mut c = rng.below(2) as usize;
    while classes.len() < frames {
        let len = 12 + rng.below(29) as usize;
        classes.extend(std::iter::repeat_n(c, len));
        c = 1 - c;
    }
    classes.truncate(frames);
    let mut pixels = Vec::with_capacity(frames * height * 3);
    for &class in &classes {
        for row in 0..height {
            for channel in 0..3 {
                let v = if (2..5).contains(&row) && channel == 1 {
                    if class == 1 {
                        170 + rng.below(86)
                    } else {
                        rng.below(86)
                    }
                } else {
                    rng.below(256)
                };
                pixels.push(v as u8);
            }
        }
    }
    (MotionImage { height, frames, pixels }, classes.into_iter().map(Some).collect())
}

/// Small sizes that train in well under a second per epoch.
fn trainable(kind: ArchKind) -> Architecture {
    let base = Architecture { height: 8, ..Architecture::default_for(kind, 2) };
    match kind {
        ArchKind::Dtfcn => Architecture { filters: vec![8, 8], ..base },
        ArchKind::Ffn => Architecture { filters: vec![16], ..base },
        ArchKind::Edtcn => Architecture { width: 5, filters: vec![8, 8], ..base },
        ArchKind::Dilatedtcn => Architecture { filters: vec![8], stacks: 1, depth: 3, ..base },
        ArchKind::Bilstm => Architecture { filters: vec![8], ..base },
    }
}

fn accuracy(net: &Model, examples: &[&Example]) -> f64 {
    let (mut correct, mut scored) = (0usize, 0usize);
    for ex in examples {
        let predicted = train::predict_classes(net, ex).unwrap();
        for (&p, &t) in predicted.iter().zip(&ex.targets) {
            if t != IGNORE_TARGET {
                scored += 1;
                correct += usize::from(p as i32 == t);
            }
        }
    }
    100.0 * correct as f64 / scored as f64
}

#[test]
fn a_small_training_run_separates_two_classes_for_every_architecture() {
    let examples: Vec<Example> = (0..10)
        .map(|i| {
            let (image, classes) = synthetic_take(1000 + i, 120 + 7 * i as usize);
            Example::new(format!("take{i:02}"), &image, &classes)
        })
        .collect();
    let (train_set, held_out): (Vec<&Example>, Vec<&Example>) = (examples[..7].iter().collect(), examples[7..].iter().collect());
    // Balanced classes: predicting one class everywhere scores about half.
    for (name, set) in [("training", &train_set), ("held-out", &held_out)] {
        let (ones, all) = set.iter().flat_map(|e| &e.targets).fold((0, 0), |(o, a), &t| (o + usize::from(t == 1), a + 1));
        let share = 100.0 * ones as f64 / all as f64;
        eprintln!("{name}: {all} frames, {share:.1} % class 1");
        assert!((35.0..65.0).contains(&share), "{name}: {share} % class 1");
    }
    let mut failures = Vec::new();
    for kind in ArchKind::ALL {
        let arch = trainable(kind);
        let untrained = accuracy(&Model::new(arch.clone(), 1).unwrap(), &held_out);
        let options = TrainOptions { epochs: 30, batch: 2, learning_rate: 1e-2, dropout: Some(0.0), seed: 1, ..TrainOptions::default() };
        let t0 = Instant::now();
        let (net, reports) = train::train(arch.clone(), &train_set, &held_out, &options, |_| {}).unwrap();
        let seconds = t0.elapsed().as_secs_f64();
        let last = reports.last().unwrap();
        let (train_acc, held_acc) = (accuracy(&net, &train_set), accuracy(&net, &held_out));
        eprintln!(
            "{kind:>10}: untrained {untrained:.1} %, after {} epochs loss {:.4}, training {train_acc:.1} %, held-out {held_acc:.1} % (report {:.1} %) in {seconds:.2} s",
            reports.len(),
            last.loss,
            last.holdout_accuracy.unwrap_or(f64::NAN)
        );
        assert_eq!(reports.len(), options.epochs);
        assert!((last.holdout_accuracy.unwrap() - held_acc).abs() < 1e-9, "{kind}: the report's held-out accuracy");
        if !(held_acc >= 95.0 && train_acc >= 95.0) {
            failures.push(format!("{kind}: training {train_acc:.1} %, held-out {held_acc:.1} % (untrained {untrained:.1} %)"));
        }
        if !(last.loss < reports[0].loss) {
            failures.push(format!("{kind}: the loss did not fall ({} → {})", reports[0].loss, last.loss));
        }
    }
    assert!(failures.is_empty(), "training did not separate the classes:\n  {}", failures.join("\n  "));
}

// ---------------------------------------------------------------------------------------------
// Class balancing

#[test]
fn ffn_balance_masks_all_but_s_min_frames_per_class() {
    // Three takes, 4 classes of which class 3 never occurs; class 1 is the rarest (13 frames);
    // some frames are unscored.
    let plan: [&[(Option<usize>, usize)]; 3] = [
        &[(Some(0), 20), (Some(1), 5), (None, 4), (Some(2), 10)],
        &[(Some(2), 15), (Some(0), 25), (Some(1), 3)],
        &[(None, 6), (Some(1), 5), (Some(0), 9), (Some(2), 12)],
    ];
    let examples: Vec<Example> = plan
        .iter()
        .enumerate()
        .map(|(i, segments)| {
            let classes: Vec<Option<usize>> = segments.iter().flat_map(|&(c, n)| std::iter::repeat_n(c, n)).collect();
            Example::new(format!("take{i}"), &image_of(2, classes.len(), 10 * i), &classes)
        })
        .collect();
    let refs: Vec<&Example> = examples.iter().collect();
    let count = |targets: &[Vec<i32>], c: i32| targets.iter().flatten().filter(|&&t| t == c).count();
    let original: Vec<Vec<i32>> = examples.iter().map(|e| e.targets.clone()).collect();
    assert_eq!([0, 1, 2, 3].map(|c| count(&original, c)), [54, 13, 37, 0]);
    let s_min = 13;
    let mut rng = SplitMix64::new(3);
    let mut draws = Vec::new();
    for _ in 0..20 {
        let balanced = train::balanced_targets(&refs, 4, &mut rng);
        assert_eq!(balanced.len(), examples.len());
        for (b, e) in balanced.iter().zip(&examples) {
            assert_eq!(b.len(), e.frames);
            for (t, (&kept, &was)) in b.iter().zip(&e.targets).enumerate() {
                assert!(kept == IGNORE_TARGET || kept == was, "{} frame {t}: class {was} became {kept}", e.sequence_id);
            }
        }
        assert_eq!([0, 1, 2, 3].map(|c| count(&balanced, c)), [s_min, s_min, s_min, 0], "S_min frames of each present class");
        assert_eq!(balanced.iter().flatten().filter(|&&t| t != IGNORE_TARGET).count(), 3 * s_min);
        // The rarest class keeps every one of its frames.
        for (b, e) in balanced.iter().zip(&examples) {
            for (&kept, &was) in b.iter().zip(&e.targets) {
                if was == 1 {
                    assert_eq!(kept, 1);
                }
            }
        }
        draws.push(balanced);
    }
    // A random sample, redrawn every call (every epoch), and reproducible from the seed.
    assert!(draws.windows(2).any(|w| w[0] != w[1]), "every draw kept the same frames");
    let mut again = SplitMix64::new(3);
    assert_eq!(train::balanced_targets(&refs, 4, &mut again), draws[0]);
    // Over the draws, frames of every take and of both ends of the common classes get picked.
    for c in [0, 2] {
        let picked: std::collections::HashSet<(usize, usize)> =
            draws.iter().flat_map(|d| d.iter().enumerate().flat_map(move |(e, b)| b.iter().enumerate().filter(move |&(_, &t)| t == c).map(move |(t, _)| (e, t)))).collect();
        let total = count(&original, c);
        assert!(picked.len() > total * 3 / 4, "class {c}: only {} of its {total} frames were ever drawn in 20 draws", picked.len());
    }

    // Training with `balance` runs on the FFN and is reproducible.
    let arch = Architecture { height: 2, filters: vec![4], ..Architecture::default_for(ArchKind::Ffn, 4) };
    let options = TrainOptions { epochs: 3, batch: 2, balance: true, seed: 9, ..TrainOptions::default() };
    let (a, ra) = train::train(arch.clone(), &refs, &[], &options, |_| {}).unwrap();
    let (b, rb) = train::train(arch.clone(), &refs, &[], &options, |_| {}).unwrap();
    assert_eq!(a, b);
    assert_eq!(ra.iter().map(|r| r.loss.to_bits()).collect::<Vec<_>>(), rb.iter().map(|r| r.loss.to_bits()).collect::<Vec<_>>());
    let (unbalanced, _) = train::train(arch, &refs, &[], &TrainOptions { balance: false, ..options }, |_| {}).unwrap();
    assert_ne!(a, unbalanced, "balancing changes what is trained on");
}

/// Every family's export is standard ONNX: the reference checker (full shape inference) accepts
/// it, and it declares only the default opset.
#[test]
fn onnx_checker_accepts_every_architecture() {
    let Some(python) = common::python_with(&["onnx"]) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let script = r#"
import sys, onnx
for path in sys.argv[1:]:
    m = onnx.load(path)
    onnx.checker.check_model(m, full_check=True)
    assert [(o.domain, o.version) for o in m.opset_import] == [("", 17)], path
    print(path, sorted({n.op_type for n in m.graph.node}))
"#;
    let mut paths = Vec::new();
    for kind in ArchKind::ALL {
        for range in [InputRange::Bytes, InputRange::Symmetric] {
            let arch = Architecture { input_range: range, ..small(kind, 3) };
            let net = Model::new(arch.clone(), 11).unwrap();
            let path = tmp.path().join(format!("{kind}-{range:?}.onnx"));
            std::fs::write(&path, onnx::export(&net, &card_for(&arch)).unwrap()).unwrap();
            paths.push(path);
        }
    }
    let out = std::process::Command::new(&python).arg("-c").arg(script).args(&paths).output().unwrap();
    assert!(out.status.success(), "onnx.checker: {}", String::from_utf8_lossy(&out.stderr));
    let listing = String::from_utf8_lossy(&out.stdout);
    assert_eq!(listing.lines().count(), paths.len(), "{listing}");
    for op in ["'LSTM'", "'MaxPool'", "'Resize'", "'Slice'", "'Sum'", "'ReduceMax'"] {
        assert!(listing.contains(op), "{op} missing: {listing}");
    }
}
