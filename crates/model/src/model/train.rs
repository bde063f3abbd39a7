//! Training: labelled takes from the lake, whole-sequence mini-batches, Adam, held-out
//! evaluation by take.
//!
//! One step reads `batch` whole takes. Each take's loss and gradient is computed independently
//! (exact: no padding to a common length, so NormReLU's max is each take's own, as at
//! inference) on the rayon pool, and the gradients are summed. The loss is the mean
//! cross-entropy over the batch's scored frames; frames without a class (unlabelled, `ignore`,
//! masked boundaries) get zero loss.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::arch::Architecture;
use super::dtfcn::image_input;
use super::input::{time_base, Augmentation, Draw, TakeSource};
use super::ops::{LossStats, IGNORE_TARGET};
use super::net::Model;
use super::ModelError;
use crate::features::{MotionImage, Resampler, Scaling, TimeBase};
use crate::labels::contact;
use crate::labels::eval::{classes_per_frame, evaluate, Metrics, TakeFrames};
use motionlake_random::{take_rng, SplitMix64};
use crate::labels::table::{read_source, SourceRef};
use crate::labels::vocab::LabelMap;
use crate::labels::Segment;
use crate::lake::{read, Lake};

/// One labelled take, ready for the network.
#[derive(Debug, Clone)]
pub struct Example {
    /// The take.
    pub sequence_id: String,
    /// Frames of the input (on the model's time base).
    pub frames: usize,
    /// Network input `[3·H][frames]`, 0..255.
    pub input: Vec<f32>,
    /// Class per input frame, or [`IGNORE_TARGET`].
    pub targets: Vec<i32>,
    /// How the input's frames sit on the take's own (identity unless resampled).
    pub time: TimeBase,
    /// Class per native frame: what held-out predictions are scored against, after they are
    /// mapped back onto the take's own frames.
    pub native_targets: Vec<i32>,
    /// The take as indexed, when it was loaded with its positions: training draws augmented
    /// inputs from it.
    pub source: Option<Arc<TakeSource>>,
}

impl Example {
    /// Builds an example from an image and per-frame classes (`None` = no loss).
    pub fn new(sequence_id: impl Into<String>, image: &MotionImage, classes: &[Option<usize>]) -> Example {
        let targets: Vec<i32> = (0..image.frames).map(|f| classes.get(f).copied().flatten().map_or(IGNORE_TARGET, |c| c as i32)).collect();
        let time = TimeBase { native_frames: image.frames, step: 1.0, frames: image.frames };
        Example { sequence_id: sequence_id.into(), frames: image.frames, input: image_input(image), native_targets: targets.clone(), targets, time, source: None }
    }

    /// The example of `source` on time base `base`, drawn with `draw` (noise seeded by `seed`).
    pub fn from_source(sequence_id: &str, source: &Arc<TakeSource>, base: &TimeBase, draw: Draw, resampler: &Resampler, seed: u64) -> Result<Example, ModelError> {
        let mut rng = take_rng(seed, sequence_id);
        let (image, targets, time) = source.input(base, draw, &mut rng, resampler)?;
        Ok(Example {
            sequence_id: sequence_id.to_string(),
            frames: image.frames,
            input: image_input(&image),
            targets,
            time,
            native_targets: source.targets.clone(),
            source: Some(Arc::clone(source)),
        })
    }

    /// Frames with a class.
    pub fn scored(&self) -> usize {
        self.targets.iter().filter(|&&t| t != IGNORE_TARGET).count()
    }
}

/// What [`load_training_data_with`] loads besides images and labels.
#[derive(Debug, Clone, Copy, Default)]
pub struct LoadOptions<'a> {
    /// Only these takes.
    pub only: Option<&'a HashSet<String>>,
    /// Put every take on this frame rate's time base (`None`: each its own).
    pub frame_rate: Option<f64>,
    /// Keep each take's positions ([`Example::source`]), which augmentation needs.
    pub positions: bool,
    /// Label each take played backwards too ([`TakeSource::reversed_targets`]), with the
    /// labeller that made the source where it is one of [`contact::DEFINITIONS`]; other sources'
    /// reversed takes keep their labels reversed.
    pub reversed_labels: bool,
}

/// Image settings shared by every example (a model is trained on one kind of image).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageSettings {
    /// Rows H.
    pub height: usize,
    /// Local frame (`body`, ...).
    pub frame: String,
    /// Scaling mode (`per_take`, `dataset`).
    pub scaling: String,
    /// Dataset ranges when `scaling` is `dataset`.
    pub dataset_ranges: Option<([f32; 3], [f32; 3])>,
    /// The frame rate every input was put on (`None`: each take's own).
    pub frame_rate: Option<f64>,
}

/// Labelled takes of a lake and what was left out.
#[derive(Debug, Clone)]
pub struct TrainingData {
    /// One per take that has an image and at least one scored frame, sorted by id.
    pub examples: Vec<Example>,
    /// Image settings.
    pub image: ImageSettings,
    /// Labelled takes without a motion image (not mapped).
    pub without_image: Vec<String>,
    /// Labelled takes with no frame of a class the map knows.
    pub without_classes: Vec<String>,
}

/// Reads the takes `source` labels (restricted to `only` when given) with their motion images,
/// each at its own frame rate.
pub fn load_training_data(lake: &Lake, source: &SourceRef, map: &LabelMap, only: Option<&HashSet<String>>) -> Result<TrainingData, ModelError> {
    load_training_data_with(lake, source, map, &LoadOptions { only, ..LoadOptions::default() })
}

/// Reads the takes `source` labels with their motion images, on one time base and with their
/// positions where `options` asks. A take at the model's rate whose positions are not needed uses
/// the lake's image as stored; every other input is made from the take's positions.
pub fn load_training_data_with(lake: &Lake, source: &SourceRef, map: &LabelMap, options: &LoadOptions) -> Result<TrainingData, ModelError> {
    let lake_err = |e: crate::lake::LakeError| ModelError::new(format!("reading the lake: {e}"));
    let labels = read_source(lake, source).map_err(|e| ModelError::new(format!("reading labels '{source}': {e}")))?;
    if labels.is_empty() {
        return Err(ModelError::new(format!("label source '{source}' has no rows; see `motionlake labels auto` or `labels import`")));
    }
    let only = options.only;
    let wanted: HashSet<String> = labels.keys().filter(|k| only.is_none_or(|o| o.contains(*k))).cloned().collect();
    let rates: HashMap<String, (f64, usize)> = read::sequences(lake).map_err(lake_err)?.into_iter().map(|s| (s.sequence_id, (s.fps, s.frame_count))).collect();
    // Takes whose input is made from positions: all with `positions`, else those off the rate.
    let from_positions: HashSet<String> = wanted
        .iter()
        .filter(|id| {
            options.positions
                || options.frame_rate.is_some_and(|r| rates.get(*id).is_none_or(|&(fps, n)| time_base(n, fps, Some(r)).is_ok_and(|t| !t.is_identity())))
        })
        .cloned()
        .collect();
    let stored: HashSet<String> = wanted.difference(&from_positions).cloned().collect();
    let mut images = read::motion_images(lake, Some(&stored)).map_err(lake_err)?;
    let mut positions = if from_positions.is_empty() { HashMap::new() } else { read::canonical_positions_of(lake, Some(&from_positions)).map_err(lake_err)? };
    let infos = read::image_infos(lake).map_err(lake_err)?;
    let reversed_labels = if options.reversed_labels && !from_positions.is_empty() { labelled_backwards(lake, source, &from_positions)? } else { HashMap::new() };
    let mirror_classes = map.mirror_classes();
    let reverse_classes = map.reverse_classes();
    let still_classes = map.still_classes();
    let mut examples = Vec::new();
    let (mut without_image, mut without_classes) = (Vec::new(), Vec::new());
    let mut settings: Option<(ImageSettings, String)> = None;
    for (id, segments) in &labels {
        if !wanted.contains(id) {
            continue;
        }
        let Some(info) = infos.get(id) else {
            without_image.push(id.clone());
            continue;
        };
        let this = ImageSettings {
            height: info.height,
            frame: info.frame.clone(),
            scaling: info.scaling.clone(),
            dataset_ranges: (info.scaling == "dataset").then_some((info.min, info.max)),
            frame_rate: options.frame_rate,
        };
        match &settings {
            None => settings = Some((this, id.clone())),
            Some((s, first)) if *s != this => {
                return Err(ModelError::new(format!(
                    "takes {first} and {id} have different motion images ({} {} {} vs {} {} {}); index the lake with one setting",
                    s.height, s.frame, s.scaling, this.height, this.frame, this.scaling
                )))
            }
            Some(_) => {}
        }
        let example = if let Some(image) = images.remove(id) {
            let classes = classes_per_frame(segments, image.frames, map);
            Example::new(id.clone(), &image, &classes)
        } else if let Some(p) = positions.remove(id) {
            let &(fps, _) = rates.get(id).ok_or_else(|| ModelError::new(format!("take {id} has images but no sequences row")))?;
            let classes = classes_per_frame(segments, p.frames, map);
            let resampler = Resampler::new(info.height).ok_or_else(|| ModelError::new(format!("take {id}: image height {} is not usable", info.height)))?;
            let scaling = scaling_of(info);
            let target = |c: &Option<usize>| c.map_or(IGNORE_TARGET, |c| c as i32);
            let targets = classes.iter().map(target).collect();
            // The labeller's segments are in the reversed take's frames; stored in the take's own.
            let reversed_targets = reversed_labels.get(id).map(|segments| classes_per_frame(segments, p.frames, map).iter().rev().map(target).collect());
            let source = Arc::new(TakeSource {
                positions: p,
                fps,
                scaling,
                targets,
                reversed_targets,
                mirror_classes: mirror_classes.clone(),
                reverse_classes: reverse_classes.clone(),
                still_classes: still_classes.clone(),
            });
            let built = time_base(source.positions.frames, fps, options.frame_rate).and_then(|base| Example::from_source(id, &source, &base, Draw::NONE, &resampler, 0));
            match built {
                Ok(mut e) => {
                    if !options.positions {
                        e.source = None;
                    }
                    e
                }
                Err(e) => return Err(ModelError::new(format!("take {id}: {e}"))),
            }
        } else {
            without_image.push(id.clone());
            continue;
        };
        if example.scored() == 0 {
            without_classes.push(id.clone());
        } else {
            examples.push(example);
        }
    }
    let Some((image, _)) = settings else {
        return Err(ModelError::new(format!("no take labelled by '{source}' has a motion image (index with features on)")));
    };
    if examples.is_empty() {
        return Err(ModelError::new(format!("no take labelled by '{source}' has a frame of a class of label map '{}'", map.name)));
    }
    Ok(TrainingData { examples, image, without_image, without_classes })
}

/// The segments the labeller that made `source` finds on each of `takes` played backwards
/// (none where `source` is not one of [`contact::DEFINITIONS`], or a take cannot be labelled).
fn labelled_backwards(lake: &Lake, source: &SourceRef, takes: &HashSet<String>) -> Result<HashMap<String, Vec<Segment>>, ModelError> {
    let Some(params) = (source.table == "labels").then(|| contact::definition(&source.source)).flatten() else {
        return Ok(HashMap::new());
    };
    let (labelled, _) = contact::label_takes_reversed(lake, &params, Some(takes)).map_err(|e| ModelError::new(format!("labelling the takes played backwards: {e}")))?;
    Ok(labelled.into_iter().map(|(info, labels)| (info.sequence_id, labels.segments)).collect())
}

/// The scaling a take's image was made with, from its `sequences` row.
pub fn scaling_of(info: &read::ImageInfo) -> Scaling {
    if info.scaling == "dataset" {
        Scaling::Dataset { min: info.min, max: info.max }
    } else {
        Scaling::PerTake
    }
}

/// Which takes are held out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Holdout {
    /// Train on everything.
    None,
    /// A seeded fraction of the takes (0 < f < 1).
    Fraction(f64),
    /// Fold `index` of `k` (takes sorted by id, dealt round-robin after a seeded shuffle).
    Fold {
        /// Folds.
        k: usize,
        /// This fold (0-based).
        index: usize,
    },
}

/// One fold of a k-fold split by take.
#[derive(Debug)]
pub struct Fold<'a> {
    /// This fold, 0-based.
    pub index: usize,
    /// Folds in all.
    pub k: usize,
    /// The takes it trains on.
    pub train: Vec<&'a Example>,
    /// The takes it holds out (each take is held out by exactly one fold).
    pub held_out: Vec<&'a Example>,
}

/// The `k` folds of `examples`, split by take as [`split`] does with [`Holdout::Fold`]: the
/// cross-validation of `motionlake train --folds` and of every experiment cell.
pub fn k_folds(examples: &[Example], k: usize, seed: u64) -> Result<Vec<Fold<'_>>, ModelError> {
    (0..k)
        .map(|index| {
            let (train, held) = split(examples, Holdout::Fold { k, index }, seed)?;
            Ok(Fold { index, k, train: train.iter().map(|&i| &examples[i]).collect(), held_out: held.iter().map(|&i| &examples[i]).collect() })
        })
        .collect()
}

/// Splits example indices into (train, held out), by take, reproducibly.
pub fn split(examples: &[Example], holdout: Holdout, seed: u64) -> Result<(Vec<usize>, Vec<usize>), ModelError> {
    let mut order: Vec<usize> = (0..examples.len()).collect();
    // Rank takes by a seeded hash of their id: independent of the lake's row order.
    order.sort_by_key(|&i| take_rng(seed, &examples[i].sequence_id).next_u64());
    match holdout {
        Holdout::None => Ok((order, Vec::new())),
        Holdout::Fraction(f) => {
            if !(f > 0.0 && f < 1.0) {
                return Err(ModelError::new(format!("held-out fraction must be between 0 and 1, not {f}")));
            }
            let n = ((examples.len() as f64 * f).round() as usize).clamp(1, examples.len().saturating_sub(1));
            if examples.len() < 2 {
                return Err(ModelError::new("holding takes out needs at least 2 labelled takes"));
            }
            let held = order.split_off(order.len() - n);
            Ok((order, held))
        }
        Holdout::Fold { k, index } => {
            if k < 2 || index >= k || k > examples.len() {
                return Err(ModelError::new(format!("fold {index} of {k} over {} takes is not possible", examples.len())));
            }
            let (mut train, mut held) = (Vec::new(), Vec::new());
            for (rank, i) in order.into_iter().enumerate() {
                if rank % k == index {
                    held.push(i);
                } else {
                    train.push(i);
                }
            }
            Ok((train, held))
        }
    }
}

/// How training runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    /// Passes over the training takes.
    pub epochs: usize,
    /// Takes per optimizer step.
    pub batch: usize,
    /// Adam's α.
    pub learning_rate: f64,
    /// Adam's β₁.
    pub beta1: f64,
    /// Adam's β₂.
    pub beta2: f64,
    /// Adam's ε.
    pub epsilon: f64,
    /// Dropout rate where the architecture drops (DT-FCN: before the classifier, 0.5 in the
    /// thesis); `None` takes the architecture's default ([`super::ArchKind::default_dropout`]).
    pub dropout: Option<f64>,
    /// Class-balanced frames (thesis §5.2.2): every epoch, each class scores only as many
    /// randomly chosen frames as the rarest class has; the others carry no loss that epoch.
    #[serde(default)]
    pub balance: bool,
    /// Seed of weights, shuffling, dropout and the split.
    pub seed: u64,
    /// Evaluate the held-out takes every this many epochs (and after the last).
    pub eval_every: usize,
    /// Augmentation drawn per take and epoch (takes loaded with their positions only).
    #[serde(default)]
    pub augment: Augmentation,
}

impl TrainOptions {
    /// The dropout rate for `architecture`: the one asked for, else its default.
    pub fn dropout_for(&self, architecture: &Architecture) -> f64 {
        self.dropout.unwrap_or_else(|| architecture.kind.default_dropout())
    }
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions { epochs: 100, batch: 8, learning_rate: 1e-3, beta1: 0.9, beta2: 0.999, epsilon: 1e-8, dropout: None, balance: false, seed: 1, eval_every: 1, augment: Augmentation::default() }
    }
}

/// One epoch's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpochReport {
    /// 1-based.
    pub epoch: usize,
    /// Mean training cross-entropy (with dropout).
    pub loss: f64,
    /// Training frame accuracy with dropout, %.
    pub train_accuracy: f64,
    /// Held-out frame accuracy, %, when evaluated this epoch.
    pub holdout_accuracy: Option<f64>,
    /// Seconds since training started.
    pub seconds: f64,
}

/// Adam (Kingma & Ba 2015), with the bias correction folded into the step size.
struct Adam {
    m: Model,
    v: Model,
    t: i32,
}

impl Adam {
    fn new(net: &Model) -> Adam {
        Adam { m: net.zeros_like(), v: net.zeros_like(), t: 0 }
    }

    fn step(&mut self, net: &mut Model, grad: &Model, o: &TrainOptions) {
        self.t += 1;
        let (b1, b2) = (o.beta1, o.beta2);
        let alpha = (o.learning_rate * (1.0 - b2.powi(self.t)).sqrt() / (1.0 - b1.powi(self.t))) as f32;
        let (b1, b2, eps) = (b1 as f32, b2 as f32, o.epsilon as f32);
        let params = net.parameters_mut().into_iter().zip(grad.parameters()).zip(self.m.parameters_mut().into_iter().zip(self.v.parameters_mut()));
        for ((p, g), (m, v)) in params {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = b1 * *m + (1.0 - b1) * g;
                *v = b2 * *v + (1.0 - b2) * g * g;
                *p -= alpha * *m / (v.sqrt() + eps);
            }
        }
    }
}

/// The loss and gradient of one batch (mean over its scored frames), computed on the rayon pool.
/// `targets` replaces the examples' own targets when given (one per example, e.g. balanced).
pub fn batch_gradient(net: &Model, batch: &[&Example], targets: Option<&[&[i32]]>, dropout: Option<(u64, f64)>) -> Result<(Model, LossStats), ModelError> {
    let target_of = |k: usize| targets.and_then(|t| t.get(k).copied()).unwrap_or(&batch[k].targets);
    let scored: usize = (0..batch.len()).map(|k| target_of(k).iter().filter(|&&t| t != IGNORE_TARGET).count()).sum();
    if scored == 0 {
        return Ok((net.zeros_like(), LossStats::default()));
    }
    let scale = 1.0 / scored as f64;
    let parts: Vec<(Model, LossStats)> = (0..batch.len())
        .into_par_iter()
        .map(|k| {
            let ex = batch[k];
            let mut grad = net.zeros_like();
            let mut rng = dropout.map(|(seed, _)| take_rng(seed, &ex.sequence_id));
            let d = rng.as_mut().zip(dropout.map(|(_, p)| p));
            let stats = net.loss_and_gradient(&ex.input, ex.frames, target_of(k), scale, d, &mut grad)?;
            Ok((grad, stats))
        })
        .collect::<Result<_, ModelError>>()?;
    // Summed in batch order, not in whatever order the threads finish: training is bit-for-bit
    // reproducible from its seed.
    let mut parts = parts.into_iter();
    let Some((mut grad, mut stats)) = parts.next() else {
        return Ok((net.zeros_like(), LossStats::default()));
    };
    for (g, s) in parts {
        grad.accumulate(&g);
        stats.add(s);
    }
    Ok((grad, stats))
}

/// Class-balanced targets (thesis §5.2.2): per class, `S_min` frames drawn at random from all
/// of the examples' frames of that class, where `S_min` is the rarest present class's count;
/// every other frame becomes [`IGNORE_TARGET`].
pub fn balanced_targets(examples: &[&Example], classes: usize, rng: &mut SplitMix64) -> Vec<Vec<i32>> {
    let mut frames_of: Vec<Vec<(usize, usize)>> = vec![Vec::new(); classes];
    for (e, ex) in examples.iter().enumerate() {
        for (t, &c) in ex.targets.iter().enumerate() {
            if c != IGNORE_TARGET {
                if let Some(list) = frames_of.get_mut(c as usize) {
                    list.push((e, t));
                }
            }
        }
    }
    let s_min = frames_of.iter().map(Vec::len).filter(|&n| n > 0).min().unwrap_or(0);
    let mut out: Vec<Vec<i32>> = examples.iter().map(|ex| vec![IGNORE_TARGET; ex.frames]).collect();
    for (c, list) in frames_of.iter_mut().enumerate() {
        // A partial Fisher-Yates shuffle: the first s_min are a uniform sample.
        for i in 0..s_min.min(list.len()) {
            let j = i + rng.below((list.len() - i) as u64) as usize;
            list.swap(i, j);
            let (e, t) = list[i];
            out[e][t] = c as i32;
        }
    }
    out
}

/// Arg-max class per frame.
pub fn predict_classes(net: &Model, ex: &Example) -> Result<Vec<usize>, ModelError> {
    let p = net.forward(&ex.input, ex.frames)?;
    let c = net.architecture().classes;
    Ok((0..ex.frames).map(|t| (0..c).fold(0, |b, k| if p[k * ex.frames + t] > p[b * ex.frames + t] { k } else { b })).collect())
}

/// The network's probabilities for an example on the take's own frames, frame-major
/// (`[native frames][classes]`): a resampled example's are mapped back in time.
pub fn native_probabilities(net: &Model, ex: &Example) -> Result<Vec<f32>, ModelError> {
    let p = net.forward(&ex.input, ex.frames)?;
    let c = net.architecture().classes;
    let frame_major: Vec<f32> = (0..ex.frames).flat_map(|t| (0..c).map(move |k| (t, k))).map(|(t, k)| p[k * ex.frames + t]).collect();
    Ok(ex.time.to_native(&frame_major, c))
}

/// An example's native classes as the reference of a [`TakeFrames`] whose candidate is `path`.
pub fn take_frames(ex: &Example, path: Vec<usize>) -> TakeFrames {
    TakeFrames {
        sequence_id: ex.sequence_id.clone(),
        reference: ex.native_targets.iter().map(|&t| (t != IGNORE_TARGET).then_some(t as usize)).collect(),
        candidate: path.into_iter().map(Some).collect(),
    }
}

/// Predicted (candidate) against target (reference) classes of every example, in order, on
/// each take's own frames: a resampled example's probabilities are mapped back first.
pub fn predict_takes(net: &Model, examples: &[&Example]) -> Result<Vec<TakeFrames>, ModelError> {
    examples
        .par_iter()
        .map(|ex| {
            let predicted = if ex.time.is_identity() {
                predict_classes(net, ex)?
            } else {
                let c = net.architecture().classes;
                let native = native_probabilities(net, ex)?;
                native.chunks_exact(c).map(|f| (0..c).fold(0, |b, k| if f[k] > f[b] { k } else { b })).collect()
            };
            Ok(take_frames(ex, predicted))
        })
        .collect()
}

/// Segmentation metrics of `net` on `examples` (reference = their targets).
pub fn evaluate_examples(net: &Model, examples: &[&Example], classes: &[String]) -> Result<Metrics, ModelError> {
    Ok(evaluate(&predict_takes(net, examples)?, classes))
}

/// Frame accuracy (%) over takes' scored frames; 0 without any.
pub fn frame_accuracy(takes: &[TakeFrames]) -> f64 {
    let (mut correct, mut scored) = (0usize, 0usize);
    for t in takes {
        for (r, c) in t.reference.iter().zip(&t.candidate) {
            if let Some(r) = r {
                scored += 1;
                correct += usize::from(Some(*r) == *c);
            }
        }
    }
    if scored == 0 {
        0.0
    } else {
        100.0 * correct as f64 / scored as f64
    }
}

/// Trains a fresh network on `train`, reporting every epoch to `on_epoch`.
pub fn train(
    architecture: Architecture,
    train: &[&Example],
    holdout: &[&Example],
    options: &TrainOptions,
    mut on_epoch: impl FnMut(&EpochReport),
) -> Result<(Model, Vec<EpochReport>), ModelError> {
    if train.is_empty() {
        return Err(ModelError::new("no training takes"));
    }
    if options.batch == 0 || options.epochs == 0 {
        return Err(ModelError::new("epochs and batch must be at least 1"));
    }
    let dropout = options.dropout_for(&architecture);
    if !(0.0..1.0).contains(&dropout) {
        return Err(ModelError::new(format!("dropout must be in [0, 1), not {dropout}")));
    }
    let inputs = architecture.input_channels();
    if let Some(bad) = train.iter().chain(holdout).find(|e| e.input.len() != inputs * e.frames) {
        return Err(ModelError::new(format!("take {} has {}-row images; the network reads {}", bad.sequence_id, bad.input.len() / bad.frames.max(1) / 3, architecture.height)));
    }
    options.augment.validate()?;
    let augment = !options.augment.is_off();
    if augment && options.balance {
        return Err(ModelError::new("class-balanced frames do not combine with augmentation (it changes which frames a take has); turn one off"));
    }
    let resampler = match augment {
        true => Some(Resampler::new(architecture.height).ok_or_else(|| ModelError::new(format!("image height {} is not usable", architecture.height)))?),
        false => None,
    };
    let classes = architecture.classes;
    let mut net = Model::new(architecture, options.seed)?;
    let mut balance_rng = SplitMix64::new(options.seed ^ 0xBA1A_2CE5_u64);
    let mut adam = Adam::new(&net);
    let mut shuffle = SplitMix64::new(options.seed ^ 0x5EED_0F0F_u64);
    let started = std::time::Instant::now();
    let mut reports = Vec::with_capacity(options.epochs);
    let mut order: Vec<usize> = (0..train.len()).collect();
    for epoch in 1..=options.epochs {
        for i in (1..order.len()).rev() {
            order.swap(i, shuffle.below(i as u64 + 1) as usize);
        }
        let mut stats = LossStats::default();
        let balanced = options.balance.then(|| balanced_targets(train, classes, &mut balance_rng));
        for (step, chunk) in order.chunks(options.batch).enumerate() {
            let drawn: Vec<Example> = match &resampler {
                Some(r) => chunk.par_iter().map(|&i| augmented(train[i], &options.augment, epoch, options.seed, r)).collect::<Result<_, _>>()?,
                None => Vec::new(),
            };
            let batch: Vec<&Example> = if drawn.is_empty() { chunk.iter().map(|&i| train[i]).collect() } else { drawn.iter().collect() };
            let targets: Option<Vec<&[i32]>> = balanced.as_ref().map(|b| chunk.iter().map(|&i| b[i].as_slice()).collect());
            let dropout_seed = options.seed ^ ((epoch as u64) << 32) ^ step as u64;
            let dropout = (dropout > 0.0).then_some((dropout_seed, dropout));
            let (grad, s) = batch_gradient(&net, &batch, targets.as_deref(), dropout)?;
            if !s.loss_sum.is_finite() {
                return Err(ModelError::new(format!("the loss diverged at epoch {epoch} (not finite)")));
            }
            adam.step(&mut net, &grad, options);
            stats.add(s);
        }
        let evaluate_now = !holdout.is_empty() && (epoch % options.eval_every.max(1) == 0 || epoch == options.epochs);
        let report = EpochReport {
            epoch,
            loss: stats.loss_sum / stats.scored.max(1) as f64,
            train_accuracy: 100.0 * stats.correct as f64 / stats.scored.max(1) as f64,
            holdout_accuracy: if evaluate_now { Some(frame_accuracy(&predict_takes(&net, holdout)?)) } else { None },
            seconds: started.elapsed().as_secs_f64(),
        };
        on_epoch(&report);
        reports.push(report);
    }
    Ok((net, reports))
}

/// `example` as training sees it in `epoch`: a fresh draw of `augment` from its source (seeded by
/// seed, epoch and take), or itself where it has no source.
fn augmented(example: &Example, augment: &Augmentation, epoch: usize, seed: u64, resampler: &Resampler) -> Result<Example, ModelError> {
    let Some(source) = &example.source else { return Ok(example.clone()) };
    let epoch_seed = seed ^ 0xA06_3E27 ^ ((epoch as u64) << 40);
    let draw = Draw::from(augment, &mut take_rng(epoch_seed, &example.sequence_id));
    let base = TimeBase::with_step(example.time.native_frames, example.time.step).map_err(ModelError::new)?;
    Example::from_source(&example.sequence_id, source, &base, draw, resampler, epoch_seed ^ 1)
        .map_err(|e| ModelError::new(format!("augmenting take {}: {e}", example.sequence_id)))
}

/// A short summary of a set of examples for the model card.
pub fn describe(examples: &[&Example]) -> BTreeMap<&'static str, serde_json::Value> {
    let frames: usize = examples.iter().map(|e| e.frames).sum();
    let scored: usize = examples.iter().map(|e| e.scored()).sum();
    BTreeMap::from([("takes", examples.len().into()), ("frames", frames.into()), ("scored_frames", scored.into())])
}

/// The Viterbi decoder's minimum duration per class (seconds), learned from the labels of
/// `examples` on the model's time base at `frame_rate`
/// ([`crate::segments::decode::learned_min_seconds`]); `None` without a time base, whose takes
/// each run at their own rate.
pub fn learned_min_seconds(examples: &[&Example], classes: usize, frame_rate: Option<f64>) -> Option<Vec<f64>> {
    let rate = frame_rate.filter(|r| r.is_finite() && *r > 0.0)?;
    let durations = crate::segments::decode::class_durations(examples.iter().map(|e| e.targets.as_slice()), classes, rate);
    Some(crate::segments::decode::learned_min_seconds(&durations))
}

/// The card of a network trained on images made with `image`, classes from `map`.
pub fn model_card(net: &Model, map: &LabelMap, image: &ImageSettings, training: serde_json::Value) -> super::ModelCard {
    super::ModelCard {
        format: super::card::CARD_FORMAT.to_string(),
        model_id: String::new(),
        labels: map.classes.clone(),
        label_map: map.name.clone(),
        architecture: net.architecture().clone(),
        receptive_field: net.architecture().receptive_field(),
        canonical_joints: crate::features::CanonicalJoint::ALL.iter().map(|j| j.id().to_string()).collect(),
        image_frame: image.frame.clone(),
        image_scaling: image.scaling.clone(),
        dataset_ranges: image.dataset_ranges,
        frame_rate: image.frame_rate,
        temperature: None,
        min_seconds: None,
        training,
        motionlake_version: env!("CARGO_PKG_VERSION").to_string(),
    }
}
