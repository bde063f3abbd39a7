//! One time base and augmentation on real takes (CMU at 120 fps, GAMES-105 at 60 and 100 fps):
//! inputs made from positions are the lake's images at a take's own rate, a 30 fps time base
//! resamples the positions (not the bytes) and scores in native frames, a mirrored take gets the
//! mirrored labels, a reversed take the reversed ones (or, from the contact labeller, the labels
//! of the reversed motion), a take with held legs no steps, and
//! `segment` with a 30 fps model writes rows for every native frame.

mod common;

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use indicatif::ProgressBar;
use motionlake::features::{self, mirrored, CanonicalJoint, Resampler, Scaling, TimeBase};
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::eval::classes_per_frame;
use motionlake::labels::table::{read_source, SourceRef};
use motionlake::labels::vocab::LabelMap;
use motionlake::lake::{read, Lake};
use motionlake::model::dtfcn::{image_input, Architecture};
use motionlake::model::input::{Draw, TakeSource};
use motionlake::model::onnx;
use motionlake::model::runtime::SegmentModel;
use motionlake::model::train::{self, Example, LoadOptions, TrainOptions};
use motionlake::segments::{segment_lake, SegmentOptions};
use motionlake::random::SplitMix64;

fn lake(dir: &Path) -> Option<Lake> {
    let roots = vec![common::corpus("permissive/cmu")?, common::corpus("permissive/games105")?];
    index::run(&roots, &dir.join("lake"), &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir.join("lake")).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    Some(lake)
}

fn load(lake: &Lake, map: &LabelMap, frame_rate: Option<f64>, positions: bool) -> Vec<Example> {
    let options = LoadOptions { frame_rate, positions, only: None, reversed_labels: false };
    train::load_training_data_with(lake, &SourceRef::labels(contact::SOURCE), map, &options).unwrap().examples
}

fn fps_of(lake: &Lake) -> BTreeMap<String, (f64, String)> {
    read::sequences(lake).unwrap().into_iter().map(|s| (s.sequence_id, (s.fps, s.source_path))).collect()
}

#[test]
fn time_base_and_mirror_on_real_takes() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(tmp.path()) else { return };
    let map = LabelMap::builtin("mixed-10").unwrap();
    let rates = fps_of(&lake);

    // At each take's own rate, an input made from its positions is the lake's image, exactly.
    let stored = load(&lake, &map, None, false);
    let rebuilt = load(&lake, &map, None, true);
    assert!(stored.len() >= 10, "{} labelled takes", stored.len());
    assert_eq!(stored.len(), rebuilt.len());
    for (a, b) in stored.iter().zip(&rebuilt) {
        assert_eq!(a.sequence_id, b.sequence_id);
        assert!(a.source.is_none() && b.source.is_some());
        assert!(a.input == b.input && a.targets == b.targets, "{}: the image made from positions differs from the lake's", rates[&a.sequence_id].1);
    }

    // On a 30 fps time base: every take here is at 60, 100 or 120 fps, so every one is
    // resampled. Column k is made from the positions at native time k·step: it stays close to
    // the lake's nearest column (the per-take ranges of the shorter take differ a little), and
    // the classes are the nearest native frame's.
    let at30 = load(&lake, &map, Some(30.0), false);
    assert_eq!(at30.len(), stored.len());
    for (e, native) in at30.iter().zip(&stored) {
        let (fps, path) = &rates[&e.sequence_id];
        let time = TimeBase::between(native.frames, *fps, 30.0).unwrap();
        assert!(!time.is_identity(), "{path} is at {fps} fps");
        assert_eq!((e.frames, e.time), (time.frames, time), "{path}");
        assert!((e.frames as f64 - native.frames as f64 * 30.0 / fps).abs() <= 1.0, "{path}: {} frames from {}", e.frames, native.frames);
        assert_eq!(e.native_targets, native.targets, "{path}: scored against its own frames");
        let h3 = e.input.len() / e.frames;
        let (mut diff, mut n) = (0.0f64, 0usize);
        for k in 0..e.frames {
            let i = time.nearest_native(k);
            assert_eq!(e.targets[k], native.targets[i], "{path} frame {k}");
            for c in 0..h3 {
                diff += f64::from((e.input[c * e.frames + k] - native.input[c * native.frames + i]).abs());
                n += 1;
            }
        }
        assert!(diff / (n as f64) < 3.0, "{path}: resampled columns differ from the native ones by {:.2} on average", diff / n as f64);
    }

    // A mirrored take gets the mirrored labels: left and right steps swap at every frame, the
    // trunk classes stay, and its image is the image of the mirrored positions.
    let mirror = map.mirror_classes();
    let class = |name: &str| map.classes.iter().position(|c| c == name).unwrap() as i32;
    let walk = rebuilt
        .iter()
        .find(|e| e.targets.contains(&class("left_step")) && e.targets.contains(&class("right_step")))
        .expect("a take with left and right steps");
    let source: &TakeSource = walk.source.as_deref().unwrap();
    let resampler = Resampler::new(224).unwrap();
    let mut rng = SplitMix64::new(1);
    let (image, targets, time) = source.input(&walk.time, Draw { mirror: true, ..Draw::NONE }, &mut rng, &resampler).unwrap();
    assert!(time.is_identity());
    assert_eq!(targets.len(), walk.targets.len());
    for (f, (&m, &o)) in targets.iter().zip(&walk.targets).enumerate() {
        let want = if o < 0 { o } else { mirror[o as usize] as i32 };
        assert_eq!(m, want, "frame {f}");
    }
    let count = |t: &[i32], c: &str| t.iter().filter(|&&x| x == class(c)).count();
    assert_eq!(count(&targets, "left_step"), count(&walk.targets, "right_step"));
    assert_eq!(count(&targets, "none"), count(&walk.targets, "none"));
    let positions = mirrored(&source.positions).unwrap();
    let (want, _) = features::motion_image(&positions, &Scaling::PerTake, &resampler).unwrap();
    assert_eq!(image_input::<f32>(&image), image_input::<f32>(&want));
    assert_ne!(image_input::<f32>(&image), walk.input, "the mirror changes the image");
    // The left foot of the mirror is the right foot of the take, with x negated.
    let (l, r) = (CanonicalJoint::LeftFoot, CanonicalJoint::RightFoot);
    let (ml, or) = (positions.joint(10, l).unwrap(), source.positions.joint(10, r).unwrap());
    assert_eq!(ml, [-or[0], or[1], or[2]]);

    // A take played backwards: the columns in reverse order (the per-take ranges do not depend
    // on the order), the classes of the frames in reverse order, with begin and end swapped.
    let reverse = map.reverse_classes();
    let begins = |t: &[i32]| count(t, "begin_left_step") + count(t, "begin_right_step");
    let ends = |t: &[i32]| count(t, "end_left_step") + count(t, "end_right_step");
    let walk = rebuilt.iter().find(|e| begins(&e.targets) > 0 && begins(&e.targets) != ends(&e.targets)).expect("a take that starts and stops unevenly");
    let source: &TakeSource = walk.source.as_deref().unwrap();
    let (image, targets, _) = source.input(&walk.time, Draw { reverse: true, ..Draw::NONE }, &mut rng, &resampler).unwrap();
    let (back, fore) = (image_input::<f32>(&image), &walk.input);
    let n = walk.frames;
    assert_eq!(back.len(), fore.len());
    for c in 0..back.len() / n {
        for k in 0..n {
            assert_eq!(back[c * n + k], fore[c * n + n - 1 - k], "row {c} frame {k}");
        }
    }
    for (f, &b) in targets.iter().enumerate() {
        let o = walk.targets[n - 1 - f];
        let want = if o < 0 { o } else { reverse[o as usize] as i32 };
        assert_eq!(b, want, "frame {f}");
    }
    assert_eq!((begins(&targets), ends(&targets)), (ends(&walk.targets), begins(&walk.targets)));
    assert_eq!(count(&targets, "left_step"), count(&walk.targets, "left_step"), "a foot stays the same foot");

    // Held legs: the image is the image of the positions with the legs at their means, and
    // every step frame is `none`; no other class changes.
    let (image, targets, _) = source.input(&walk.time, Draw { still: true, ..Draw::NONE }, &mut rng, &resampler).unwrap();
    let (want, _) = features::motion_image(&features::legs_held(&source.positions), &Scaling::PerTake, &resampler).unwrap();
    assert_eq!(image_input::<f32>(&image), image_input::<f32>(&want));
    assert_ne!(image_input::<f32>(&image), walk.input, "holding the legs changes the image");
    let still = map.still_classes();
    for (f, (&h, &o)) in targets.iter().zip(&walk.targets).enumerate() {
        let want = if o < 0 { o } else { still[o as usize] as i32 };
        assert_eq!(h, want, "frame {f}");
    }
    let steps = ["left_step", "right_step", "begin_left_step", "begin_right_step", "end_left_step", "end_right_step", "turn"];
    assert!(steps.iter().all(|c| count(&targets, c) == 0), "no step is left");
    let moving: usize = steps.iter().map(|c| count(&walk.targets, c)).sum();
    assert!(moving > 0);
    assert_eq!(count(&targets, "none"), count(&walk.targets, "none") + moving);
}

#[test]
fn a_take_played_backwards_is_labelled_by_the_labeller_on_the_reversed_motion() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(tmp.path()) else { return };
    let map = LabelMap::builtin("mixed-10").unwrap();
    let options = LoadOptions { positions: true, reversed_labels: true, ..LoadOptions::default() };
    let examples = train::load_training_data_with(&lake, &SourceRef::labels(contact::SOURCE), &map, &options).unwrap().examples;
    let step = |c: i32| c >= 0 && map.classes[c as usize].contains("step");
    let walk = examples.iter().max_by_key(|e| e.targets.iter().filter(|&&t| step(t)).count()).expect("a take with steps");
    let source: &TakeSource = walk.source.as_deref().unwrap();
    let n = walk.frames;
    assert!(walk.time.is_identity() && source.reversed_targets.as_ref().is_some_and(|r| r.len() == n), "{}", walk.sequence_id);
    let mut rng = SplitMix64::new(1);
    let resampler = Resampler::new(224).unwrap();
    let (_, targets, _) = source.input(&walk.time, Draw { reverse: true, ..Draw::NONE }, &mut rng, &resampler).unwrap();

    // What the labeller finds on the motion played backwards, frame by frame of the reversed take.
    let one: HashSet<String> = [walk.sequence_id.clone()].into();
    let (back, _) = contact::label_takes_reversed(&lake, &ContactParams::default(), Some(&one)).unwrap();
    let want: Vec<i32> = classes_per_frame(&back[0].1.segments, n, &map).iter().map(|c| c.map_or(-1, |c| c as i32)).collect();
    assert_eq!(targets.iter().map(|&t| t.max(-1)).collect::<Vec<_>>(), want);

    // Backwards, a swing lands where it lifted off going forwards (at frame n − lift-off), so
    // the reversed take's steps end there (within the few frames by which the contact
    // thresholds' hysteresis differs both ways), not a double support away, where the forward
    // labels' reversed steps end.
    let (fore, _) = contact::label_takes(&lake, &ContactParams::default(), Some(&one)).unwrap();
    let lift_offs: Vec<usize> = (0..2).flat_map(|side| fore[0].1.analysis.lift_offs(side)).map(|l| n - l).collect();
    let step_ends = |t: &[i32]| (1..n).filter(|&f| step(t[f - 1]) && t[f] != t[f - 1]).collect::<Vec<usize>>();
    let at_lift_off = |ends: &[usize]| ends.iter().filter(|&&e| lift_offs.iter().any(|&l| l.abs_diff(e) <= 5)).count();
    let ends = step_ends(&targets);
    assert!(ends.len() >= 4, "{ends:?}");
    assert!(at_lift_off(&ends) * 10 >= ends.len() * 9, "steps end at the reversed lift-offs: {ends:?} vs {lift_offs:?}");
    let naive: Vec<i32> = walk.targets.iter().rev().copied().collect();
    let naive_ends = step_ends(&naive);
    assert!(at_lift_off(&naive_ends) * 2 < naive_ends.len(), "reversed labels end a double support away: {naive_ends:?}");
}

#[test]
fn segment_puts_takes_on_the_models_time_base_and_writes_native_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = common::ort_lib_or_skip() else { return };
    let Some(lake) = lake(tmp.path()) else { return };
    let map = LabelMap::builtin("mixed-10").unwrap();
    let data = train::load_training_data_with(&lake, &SourceRef::labels(contact::SOURCE), &map, &LoadOptions { frame_rate: Some(30.0), ..LoadOptions::default() }).unwrap();
    assert_eq!(data.image.frame_rate, Some(30.0));
    let examples: Vec<&Example> = data.examples.iter().collect();
    let (net, _) = train::train(Architecture::thesis(3, 10), &examples, &[], &TrainOptions { epochs: 2, ..TrainOptions::default() }, |_| {}).unwrap();
    let card = train::model_card(&net, &map, &data.image, serde_json::json!({ "test": true }));
    let path = tmp.path().join("m30.onnx");
    std::fs::write(&path, onnx::export(&net, &card).unwrap()).unwrap();
    let model = SegmentModel::load(&path, Some(&lib), 1).unwrap();
    assert_eq!(model.card().frame_rate, Some(30.0), "the rate travels in the ONNX file");

    let summary = segment_lake(&lake, &model, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    let mapped: Vec<_> = read::sequences(&lake).unwrap().into_iter().filter(|s| s.ok && s.frame_count > 0).collect();
    assert!(summary.skipped.is_empty(), "{:?}", summary.skipped);
    assert_eq!((summary.takes, summary.resampled, summary.frame_rate), (mapped.len(), mapped.len(), Some(30.0)));
    assert_eq!(summary.frames, mapped.iter().map(|s| s.frame_count).sum::<usize>(), "frames are counted on the takes' own rate");

    // Every native frame has a row whose probabilities are the network's at 30 fps read back in
    // time, and segments tile each take in its own frames.
    let segs = read_source(&lake, &SourceRef::in_table("segments", model.card().model_id.clone())).unwrap();
    let rows: BTreeMap<String, usize> = lake
        .read_table("frame_predictions")
        .unwrap()
        .iter()
        .flat_map(|b| common::strings(std::slice::from_ref(b), "sequence_id"))
        .fold(BTreeMap::new(), |mut m, id| {
            *m.entry(id.unwrap_or_default()).or_default() += 1;
            m
        });
    for s in &mapped {
        assert_eq!(rows.get(&s.sequence_id), Some(&s.frame_count), "{}", s.source_path);
        let list = &segs[&s.sequence_id];
        assert_eq!((list.first().unwrap().start, list.last().unwrap().end), (0, s.frame_count), "{}", s.source_path);
        assert!(list.windows(2).all(|w| w[0].end == w[1].start));
    }
    // The stored probabilities of a 120 fps take are the 30 fps prediction mapped back.
    let cmu = mapped.iter().find(|s| s.fps > 100.0).unwrap();
    let positions = read::canonical_positions(&lake).unwrap().remove(&cmu.sequence_id).unwrap();
    let time = TimeBase::between(cmu.frame_count, cmu.fps, 30.0).unwrap();
    let (image, _) = features::motion_image(&time.resample_positions(&positions), &Scaling::PerTake, &Resampler::new(224).unwrap()).unwrap();
    let direct = time.to_native(&model.predict(&image).unwrap(), 10);
    assert_eq!(direct.len(), cmu.frame_count * 10);
    let best = |p: &[f32]| (0..10).fold(0, |b, k| if p[k] > p[b] { k } else { b });
    let first = &segs[&cmu.sequence_id][0];
    assert_eq!(first.primitive, model.card().labels[best(&direct[..10])], "frame 0's class is the mapped-back arg-max");

    // A model from before the time base keeps running every take at its own rate.
    let old = train::load_training_data(&lake, &SourceRef::labels(contact::SOURCE), &map, None).unwrap();
    assert_eq!(old.image.frame_rate, None);
    let card = train::model_card(&net, &map, &old.image, serde_json::json!({ "test": "old" }));
    let path = tmp.path().join("native.onnx");
    std::fs::write(&path, onnx::export(&net, &card).unwrap()).unwrap();
    let native = SegmentModel::load(&path, Some(&lib), 1).unwrap();
    let s = segment_lake(&lake, &native, &SegmentOptions::default(), &ProgressBar::hidden()).unwrap();
    assert_eq!((s.takes, s.resampled, s.frame_rate), (mapped.len(), 0, None));
}

/// `motionlake train` with its defaults records the 30 fps time base, the augmentation and a
/// temperature fitted on its held-out takes; `segment` writes the probabilities at that
/// temperature, on the takes' own frames.
#[test]
fn train_records_time_base_augmentation_and_temperature_and_segment_applies_them() {
    use motionlake::model::calibrate;
    let tmp = tempfile::tempdir().unwrap();
    let Some(lib) = common::ort_lib_or_skip() else { return };
    let Some(lake) = lake(tmp.path()) else { return };
    let dir = tmp.path().join("lake");
    let model_path = tmp.path().join("m.onnx");
    let out = common::bin().args(["train", "--epochs", "3", "--holdout", "0.3", "--quiet", "--lake"]).arg(&dir).arg("-o").arg(&model_path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("calibration: temperature"), "{stdout}");
    let model = SegmentModel::load(&model_path, Some(&lib), 1).unwrap();
    let card = model.card();
    assert_eq!(card.frame_rate, Some(30.0));
    assert_eq!(card.architecture.input_range, motionlake::model::InputRange::Symmetric);
    assert_eq!(card.training["augmentation"]["mirror"], true);
    assert_eq!(card.training["augmentation"]["speed"], serde_json::json!([0.8, 1.25]));
    let t = card.temperature.expect("a temperature");
    assert!(t > 0.0 && t != 1.0 && card.training["calibration"]["temperature"].as_f64() == Some(t), "{}", card.training);

    let out = common::bin().args(["segment", "--decode", "argmax", "--lake"]).arg(&dir).arg("--model").arg(&model_path).arg("--ort-lib").arg(&lib).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("time base 30 fps") && stdout.contains("decoded by argmax"), "{stdout}");
    // A 120 fps take's stored probabilities: the 30 fps prediction, mapped back, at temperature t.
    let take = read::sequences(&lake).unwrap().into_iter().find(|s| s.fps > 100.0).unwrap();
    let positions = read::canonical_positions(&lake).unwrap().remove(&take.sequence_id).unwrap();
    let time = TimeBase::between(take.frame_count, take.fps, 30.0).unwrap();
    let (image, _) = features::motion_image(&time.resample_positions(&positions), &Scaling::PerTake, &Resampler::new(224).unwrap()).unwrap();
    let mut want = time.to_native(&model.predict(&image).unwrap(), 10);
    let raw = want.clone();
    calibrate::apply(&mut want, 10, t);
    let mut stored: Vec<(i32, Vec<f32>)> = Vec::new();
    for b in lake.read_table("frame_predictions").unwrap() {
        use arrow_array::{Array, Float32Array, Int32Array, ListArray, StringArray};
        let ids = b.column_by_name("sequence_id").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
        let frame = b.column_by_name("frame").unwrap().as_any().downcast_ref::<Int32Array>().unwrap();
        let probs = b.column_by_name("probabilities").unwrap().as_any().downcast_ref::<ListArray>().unwrap();
        for i in (0..b.num_rows()).filter(|&i| ids.value(i) == take.sequence_id) {
            let p = probs.value(i);
            stored.push((frame.value(i), p.as_any().downcast_ref::<Float32Array>().unwrap().values().to_vec()));
        }
    }
    stored.sort_by_key(|r| r.0);
    let got: Vec<f32> = stored.into_iter().flat_map(|r| r.1).collect();
    assert_eq!(got.len(), want.len());
    let gap = got.iter().zip(&want).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    let raw_gap = got.iter().zip(&raw).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(gap < 1e-5 && raw_gap > 1e-3, "stored vs calibrated {gap:.2e}, vs raw {raw_gap:.2e}");
}
