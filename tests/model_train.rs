//! DT-FCN training on real takes: the analytic gradient of the exact layer stack (w = 3,
//! dilations up to 81, 663,562 parameters) against central finite differences in f64, at the
//! training batch size; splits by take; and a short training run that must learn.

mod common;

use std::collections::HashSet;
use std::path::Path;

use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::random::take_rng;
use motionlake::labels::table::SourceRef;
use motionlake::labels::vocab::LabelMap;
use motionlake::lake::Lake;
use motionlake::model::dtfcn::{Architecture, Network};
use motionlake::model::ops::IGNORE_TARGET;
use motionlake::model::train::{self, Example, Holdout, TrainOptions};

/// A lake of the CMU and GAMES-105 takes with contact auto-labels.
fn labelled_lake(dir: &Path) -> Option<Lake> {
    let roots = vec![common::corpus("permissive/cmu")?, common::corpus("permissive/games105")?];
    index::run(&roots, dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    Some(lake)
}

fn examples(lake: &Lake) -> Vec<Example> {
    let map = LabelMap::builtin("mixed-10").unwrap();
    let data = train::load_training_data(lake, &SourceRef::labels(contact::SOURCE), &map, None).unwrap();
    assert_eq!(data.image.height, 224);
    assert!(data.examples.len() >= 10, "{} labelled takes", data.examples.len());
    data.examples
}

/// The first `frames` frames of an example (inputs are `[channels][frames]`).
fn crop(ex: &Example, frames: usize) -> Example {
    let frames = frames.min(ex.frames);
    let channels = ex.input.len() / ex.frames;
    let input = (0..channels).flat_map(|c| ex.input[c * ex.frames..c * ex.frames + frames].iter().copied()).collect();
    let targets = ex.targets[..frames].to_vec();
    let time = motionlake::features::TimeBase { native_frames: frames, step: 1.0, frames };
    Example { sequence_id: ex.sequence_id.clone(), frames, input, native_targets: targets.clone(), targets, time, source: None }
}

/// Central differences at h = 1e-7 on a loss of ~2.3 carry ~1e-9 of f64 rounding: agreement is
/// 1e-4 relative above that floor.
fn agrees(analytic: f64, numeric: f64) -> bool {
    (analytic - numeric).abs() <= 1e-4 * analytic.abs().max(numeric.abs()) + 1e-8
}

/// Relative error, for gradients well above the rounding floor.
fn relative(analytic: f64, numeric: f64) -> f64 {
    if analytic.abs() < 1e-5 {
        0.0
    } else {
        (analytic - numeric).abs() / analytic.abs()
    }
}

#[test]
fn gradient_matches_finite_differences_on_the_exact_stack() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = labelled_lake(&tmp.path().join("lake")) else { return };
    let options = TrainOptions::default();
    // One training batch of real takes, cropped to 180..330 frames: longer than the 163 frames
    // the d = 81 taps need to touch, short enough for f64.
    let batch: Vec<Example> = examples(&lake).iter().take(options.batch).enumerate().map(|(i, e)| crop(e, 180 + 21 * i)).collect();
    assert_eq!(batch.len(), options.batch);
    let arch = Architecture::thesis(3, 10);
    assert_eq!(arch.receptive_field(), 243);
    let net: Network<f64> = Network::<f32>::new(arch, 7).unwrap().convert();
    let inputs: Vec<Vec<f64>> = batch.iter().map(|e| e.input.iter().map(|&v| f64::from(v)).collect()).collect();
    let scored: usize = batch.iter().map(Example::scored).sum();
    let scale = 1.0 / scored as f64;
    // Same dropout masks on every evaluation: each take's generator is re-seeded.
    let loss = |net: &Network<f64>, grad: &mut Network<f64>| -> f64 {
        let mut total = 0.0;
        for (ex, x) in batch.iter().zip(&inputs) {
            let mut rng = take_rng(99, &ex.sequence_id);
            let s = net.loss_and_gradient(x, ex.frames, &ex.targets, scale, Some((&mut rng, options.dropout_for(&net.architecture))), grad).unwrap();
            total += s.loss_sum;
        }
        total * scale
    };
    let mut analytic = net.zeros_like();
    let base = loss(&net, &mut analytic);
    assert!(base.is_finite() && base > 0.5, "loss {base}");

    // Small steps: ReLU and the max are kinked, and a step of h moves a first-layer
    // pre-activation by up to ~255·h·taps; f64 rounding is still ~1e-9 of the gradient.
    let h = 1e-7;
    let mut worst = 0.0f64;
    let mut checked = 0;
    let layers = net.layers.len();
    for l in 0..layers {
        let shape = net.layers[l].shape;
        let block = shape.outputs * shape.inputs;
        // Per layer: the largest gradients of the first and last tap (the d = 81 layer's outer
        // taps reach ±81 frames), a few seeded random weights, and two biases.
        let g = &analytic.layers[l].weight;
        let mut picks: Vec<usize> = Vec::new();
        for tap in [0, shape.width - 1] {
            let mut idx: Vec<usize> = (tap * block..(tap + 1) * block).collect();
            idx.sort_by(|&a, &b| g[b].abs().total_cmp(&g[a].abs()));
            picks.extend(idx.into_iter().take(3));
        }
        let mut rng = take_rng(l as u64, "picks");
        picks.extend((0..3).map(|_| rng.below(g.len() as u64) as usize));
        for &i in &picks {
            let mut plus = net.clone();
            plus.layers[l].weight[i] += h;
            let mut minus = net.clone();
            minus.layers[l].weight[i] -= h;
            let mut scratch = net.zeros_like();
            let numeric = (loss(&plus, &mut scratch) - loss(&minus, &mut scratch)) / (2.0 * h);
            let a = g[i];
            assert!(agrees(a, numeric), "layer {l} weight {i}: analytic {a:e}, numeric {numeric:e}");
            worst = worst.max(relative(a, numeric));
            checked += 1;
        }
        for o in [0, shape.outputs - 1] {
            let mut plus = net.clone();
            plus.layers[l].bias[o] += h;
            let mut minus = net.clone();
            minus.layers[l].bias[o] -= h;
            let mut scratch = net.zeros_like();
            let numeric = (loss(&plus, &mut scratch) - loss(&minus, &mut scratch)) / (2.0 * h);
            let a = analytic.layers[l].bias[o];
            assert!(agrees(a, numeric), "layer {l} bias {o}: analytic {a:e}, numeric {numeric:e}");
            worst = worst.max(relative(a, numeric));
            checked += 1;
        }
    }
    eprintln!("gradient check: {checked} parameters over {layers} layers, batch {}, worst relative error {worst:.2e} (gradients > 1e-5)", batch.len());
    // The gradient is not trivially zero anywhere: every layer learns.
    for (l, c) in analytic.layers.iter().enumerate() {
        assert!(c.weight.iter().any(|&v| v.abs() > 1e-8), "layer {l} has a zero gradient");
    }
}

#[test]
fn splits_are_by_take_disjoint_and_reproducible() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = labelled_lake(&tmp.path().join("lake")) else { return };
    let ex = examples(&lake);
    let mut seen = HashSet::new();
    for index in 0..3 {
        let (tr, held) = train::split(&ex, Holdout::Fold { k: 3, index }, 5).unwrap();
        assert_eq!(tr.len() + held.len(), ex.len());
        assert!(tr.iter().all(|i| !held.contains(i)));
        for &i in &held {
            assert!(seen.insert(ex[i].sequence_id.clone()), "take held out twice");
        }
    }
    assert_eq!(seen.len(), ex.len(), "every take is held out exactly once over the folds");
    let a = train::split(&ex, Holdout::Fraction(0.25), 5).unwrap();
    assert_eq!(a, train::split(&ex, Holdout::Fraction(0.25), 5).unwrap());
    assert_ne!(a, train::split(&ex, Holdout::Fraction(0.25), 6).unwrap());
    assert!(train::split(&ex, Holdout::Fraction(1.5), 5).is_err());
    assert!(train::split(&ex, Holdout::Fold { k: 1, index: 0 }, 5).is_err());
}

#[test]
fn training_learns_the_auto_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = labelled_lake(&tmp.path().join("lake")) else { return };
    let ex = examples(&lake);
    let all: Vec<&Example> = ex.iter().collect();
    // The majority class is the baseline a network that learned nothing reaches.
    let mut counts = [0usize; 10];
    for e in &ex {
        for &t in &e.targets {
            if t != IGNORE_TARGET {
                counts[t as usize] += 1;
            }
        }
    }
    let majority = 100.0 * *counts.iter().max().unwrap() as f64 / counts.iter().sum::<usize>() as f64;
    let options = TrainOptions { epochs: 40, seed: 3, ..TrainOptions::default() };
    let mut epochs = Vec::new();
    let (net, reports) = train::train(Architecture::thesis(3, 10), &all, &[], &options, |r| epochs.push(r.epoch)).unwrap();
    assert_eq!(epochs, (1..=40).collect::<Vec<_>>());
    let first = reports.first().unwrap();
    let last = reports.last().unwrap();
    eprintln!(
        "training: {} takes, loss {:.3} -> {:.3}, train acc {:.1}% -> {:.1}% (majority {majority:.1}%), {:.1} s",
        ex.len(),
        first.loss,
        last.loss,
        first.train_accuracy,
        last.train_accuracy,
        last.seconds
    );
    assert!(last.loss < 0.6 * first.loss, "loss {} -> {}", first.loss, last.loss);
    let classes: Vec<String> = LabelMap::builtin("mixed-10").unwrap().classes;
    let m = train::evaluate_examples(&net, &all, &classes).unwrap();
    assert!(m.all.accuracy > majority + 15.0, "accuracy {:.1}% vs majority {majority:.1}%", m.all.accuracy);
}
