//! Segment tables: a model's per-frame probabilities become `frame_predictions` rows and
//! `segments` (maximal runs of the arg-max class), written into the lake.
//!
//! Input: a loaded [`SegmentModel`] and the lake's motion images. Output: the two tables, one
//! snapshot per run. Rows of other models are carried over untouched (their part files are
//! hard-linked into the new snapshot); a rerun of the same model segments only the takes it has
//! not segmented yet or whose file changed since (`sequences.content_hash`), or, with `force`,
//! every take — replacing its rows for the takes it segments again, so reruns never duplicate.
//!
//! A model with a frame rate ([`crate::model::ModelCard::frame_rate`]) sees every take on that
//! time base: a take at another rate gets its input made from its canonical positions,
//! resampled, and its probabilities mapped back onto its own frames, so both tables stay in the
//! take's frames and tile it exactly.

pub mod decode;
pub mod table;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::time::Instant;

use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::Serialize;

use crate::features::{Resampler, TimeBase};
use decode::{Decoder, Grammar};
use crate::lake::{read, Lake, LakeError};
use crate::model::input::{image_on, time_base, Draw};
use crate::model::runtime::SegmentModel;
use crate::model::train::scaling_of;
use crate::model::ModelError;

/// One segment: a run of frames given one class (by arg-max or by [`decode::Grammar`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PredictedSegment {
    /// Class index in the model's label order.
    pub class: usize,
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
    /// Mean probability of `class` over the frames.
    pub confidence: f32,
    /// Lowest probability of `class` over the frames.
    pub min_confidence: f32,
}

/// Per-frame arg-max (first class on ties) of frame-major probabilities `[frames][classes]`.
pub fn argmax_per_frame(probabilities: &[f32], classes: usize) -> Vec<usize> {
    probabilities
        .chunks_exact(classes.max(1))
        .map(|p| p.iter().enumerate().fold(0, |b, (k, &v)| if v > p[b] { k } else { b }))
        .collect()
}

/// Segments from frame-major probabilities: maximal runs of the arg-max; they tile the take.
pub fn segments_from_probabilities(probabilities: &[f32], classes: usize) -> Vec<PredictedSegment> {
    segments_of_path(probabilities, classes, &argmax_per_frame(probabilities, classes))
}

/// Segments of the class path `best` (one class per frame, e.g. from [`decode::Grammar::decode`]),
/// with each segment's mean and lowest probability of its class; they tile the take.
pub fn segments_of_path(probabilities: &[f32], classes: usize, best: &[usize]) -> Vec<PredictedSegment> {
    let mut out: Vec<PredictedSegment> = Vec::new();
    let mut sum = 0.0f64;
    for (f, &c) in best.iter().enumerate() {
        let p = probabilities[f * classes + c];
        match out.last_mut() {
            Some(s) if s.class == c => {
                s.end = f + 1;
                s.min_confidence = s.min_confidence.min(p);
                sum += f64::from(p);
            }
            _ => {
                if let Some(s) = out.last_mut() {
                    s.confidence = (sum / s.end.saturating_sub(s.start).max(1) as f64) as f32;
                }
                out.push(PredictedSegment { class: c, start: f, end: f + 1, confidence: p, min_confidence: p });
                sum = f64::from(p);
            }
        }
    }
    if let Some(s) = out.last_mut() {
        s.confidence = (sum / s.end.saturating_sub(s.start).max(1) as f64) as f32;
    }
    out
}

/// What can stop a segment run (a single take's failure is not one of them).
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// Reading or writing the lake.
    #[error("lake: {0}")]
    Lake(#[from] LakeError),
    /// The model.
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// A table schema.
    #[error(transparent)]
    Schema(#[from] crate::lake::schema::SchemaError),
    /// Building a batch.
    #[error("building a '{table}' batch: {message}")]
    Arrow {
        /// Table.
        table: String,
        /// What went wrong.
        message: String,
    },
}

/// The settings of the segment stage: `[segment]` of a pipeline file, and the same flags of
/// `motionlake segment`.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct SegmentConfig {
    /// The model (an ONNX file written by `motionlake train`).
    #[arg(long, value_name = "FILE")]
    pub model: std::path::PathBuf,

    /// Segment again takes this model already segmented, replacing its rows.
    #[arg(long)]
    #[serde(default)]
    pub force: bool,

    /// How per-frame probabilities become segments: viterbi (minimum durations and the step
    /// grammar: steps alternate, a begin step follows none, an end step precedes it) or argmax
    /// (maximal runs of each frame's most probable class). frame_predictions keep the raw
    /// probabilities either way [default: viterbi].
    #[arg(long, value_enum, value_name = "DECODER")]
    #[serde(default)]
    pub decode: Option<Decoder>,

    /// Viterbi's minimum duration of every primitive, in seconds [default: the model's, learned
    /// per primitive from its training labels; 0.1 for models trained before].
    #[arg(long, value_name = "SECONDS")]
    #[serde(default)]
    pub min_duration: Option<f64>,
}

impl SegmentConfig {
    /// The run's options: `force`, the decoder and its minimum duration, defaults filled in.
    pub fn options(&self) -> SegmentOptions {
        SegmentOptions { force: self.force, decoder: self.decode.unwrap_or(decode::DEFAULT_DECODER), min_seconds: self.min_duration, ..SegmentOptions::default() }
    }

    /// Checks that the model file exists (loading it needs ONNX Runtime, which
    /// [`SegmentModel::load`] does before any work), and the minimum duration.
    pub fn validate(&self) -> Result<(), crate::config::ConfigError> {
        if let Some(d) = self.min_duration.filter(|d| !(d.is_finite() && (0.0..=2.0).contains(d))) {
            return Err(crate::config::ConfigError::new("segment", "min_duration", format!("must be 0 to 2 seconds, not {d}")));
        }
        if self.model.is_file() {
            Ok(())
        } else {
            Err(crate::config::ConfigError::new("segment", "model", format!("names {}, which is not a file", self.model.display())))
        }
    }
}

/// How a segment run behaves.
#[derive(Debug, Clone, Default)]
pub struct SegmentOptions {
    /// Segment again takes this model already segmented (replacing its rows).
    pub force: bool,
    /// Only these takes (all mapped takes when `None`).
    pub only: Option<HashSet<String>>,
    /// The run id (a fresh one when `None`).
    pub run_id: Option<String>,
    /// How probabilities become segments.
    pub decoder: Decoder,
    /// [`Decoder::Viterbi`]'s minimum duration of every class, in seconds; `None`: the model
    /// card's per-class minimums, or [`decode::DEFAULT_MIN_SECONDS`] for a card without them.
    pub min_seconds: Option<f64>,
}

/// A take the run could not segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkippedTake {
    /// The take.
    pub sequence_id: String,
    /// Why.
    pub reason: String,
}

/// What a segment run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentSummary {
    /// The model.
    pub model_id: String,
    /// The run id of the published snapshot (`None` when there was nothing to do).
    pub run_id: Option<String>,
    /// Takes segmented now.
    pub takes: usize,
    /// Their frames.
    pub frames: usize,
    /// Segments written.
    pub segments: usize,
    /// Takes this model had segmented before (skipped unless `force`).
    pub already_segmented: usize,
    /// Takes segmented again because their file changed since (their old rows replaced).
    pub changed: usize,
    /// Takes whose image does not fit the model, or whose inference failed.
    pub skipped: Vec<SkippedTake>,
    /// Rows of this model replaced (with `force`).
    pub replaced_segments: usize,
    /// Segments per class over this run's takes.
    pub per_class: BTreeMap<String, usize>,
    /// The frame rate the model works at (`None`: a model from before the time base, run on
    /// every take at the take's own rate).
    pub frame_rate: Option<f64>,
    /// Takes of this run resampled to `frame_rate` (their results mapped back to their frames).
    pub resampled: usize,
    /// How the segments were decoded from the probabilities.
    pub decoder: Decoder,
    /// Inference time, seconds (wall).
    pub inference_seconds: f64,
    /// Whole run, seconds.
    pub seconds: f64,
}

impl SegmentSummary {
    /// Inference throughput, frames per second.
    pub fn frames_per_second(&self) -> f64 {
        if self.inference_seconds > 0.0 {
            self.frames as f64 / self.inference_seconds
        } else {
            0.0
        }
    }
}

/// Images are read and inferred in groups of at most this many frames, bounding memory.
const FRAMES_PER_GROUP: usize = 1 << 20;

/// Why a take's image does not fit the model, if it does not.
fn image_mismatch(model: &SegmentModel, info: &read::ImageInfo) -> Option<String> {
    let card = model.card();
    if info.height != card.architecture.height || info.frame != card.image_frame || info.scaling != card.image_scaling {
        return Some(format!(
            "its motion image is {} rows, '{}' frame, '{}' scaling; the model reads {} rows, '{}', '{}' (re-index with matching --image-* options)",
            info.height, info.frame, info.scaling, card.architecture.height, card.image_frame, card.image_scaling
        ));
    }
    if let Some((min, max)) = card.dataset_ranges {
        let close = |a: &[f32; 3], b: &[f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-4 * x.abs().max(1.0));
        if !close(&min, &info.min) || !close(&max, &info.max) {
            return Some(format!("its dataset ranges {:?}..{:?} differ from the model's {min:?}..{max:?}", info.min, info.max));
        }
    }
    None
}

/// Segments the lake's mapped takes with `model` and publishes `segments` and
/// `frame_predictions`. `progress` counts frames.
pub fn segment_lake(lake: &Lake, model: &SegmentModel, options: &SegmentOptions, progress: &ProgressBar) -> Result<SegmentSummary, SegmentError> {
    let started = Instant::now();
    let model_id = model.card().model_id.clone();
    if !table::valid_model_id(&model_id) {
        return Err(ModelError::new(format!("model id '{model_id}' is not 1 to 64 letters, digits, '-' or '_'")).into());
    }
    // Held from the first read: an index or another segment run that publishes meanwhile would
    // otherwise be overwritten by rows computed from what it replaced.
    let lock = lake.lock()?;
    let lake = &lake.live();
    let sequences = read::sequences(lake)?;
    let infos = read::image_infos(lake)?;
    let existing = table::existing(lake, &model_id)?;
    let mut summary = SegmentSummary {
        model_id: model_id.clone(),
        run_id: None,
        takes: 0,
        frames: 0,
        segments: 0,
        already_segmented: 0,
        changed: 0,
        skipped: Vec::new(),
        replaced_segments: 0,
        per_class: BTreeMap::new(),
        frame_rate: model.card().frame_rate,
        resampled: 0,
        decoder: options.decoder,
        inference_seconds: 0.0,
        seconds: 0.0,
    };
    // (sequence_id, fps, frames, content hash)
    let mut todo: Vec<(String, f64, usize, String)> = Vec::new();
    // Takes off the model's rate: their input is made from their positions on its time base.
    let mut resample: HashMap<String, TimeBase> = HashMap::new();
    for s in &sequences {
        if options.only.as_ref().is_some_and(|o| !o.contains(&s.sequence_id)) {
            continue;
        }
        let Some(info) = infos.get(&s.sequence_id) else { continue };
        match existing.segmented.get(&s.sequence_id) {
            Some(hash) if *hash == s.content_hash && !options.force => {
                summary.already_segmented += 1;
                continue;
            }
            Some(hash) if *hash != s.content_hash => summary.changed += 1,
            _ => {}
        }
        if let Some(reason) = image_mismatch(model, info) {
            summary.skipped.push(SkippedTake { sequence_id: s.sequence_id.clone(), reason });
            continue;
        }
        match time_base(s.frame_count, s.fps, model.card().frame_rate) {
            Ok(t) if t.is_identity() => {}
            Ok(t) => {
                resample.insert(s.sequence_id.clone(), t);
            }
            Err(e) => {
                summary.skipped.push(SkippedTake { sequence_id: s.sequence_id.clone(), reason: e.to_string() });
                continue;
            }
        }
        todo.push((s.sequence_id.clone(), s.fps, s.frame_count, s.content_hash.clone()));
    }
    summary.resampled = resample.len();
    let resampler = Resampler::new(model.card().architecture.height).ok_or_else(|| ModelError::new("the model's image height is not usable"))?;
    if todo.is_empty() {
        summary.seconds = started.elapsed().as_secs_f64();
        return Ok(summary);
    }
    progress.set_length(todo.iter().map(|t| t.2 as u64).sum());
    let run_id = options.run_id.clone().unwrap_or_else(|| lake.fresh_run_id());
    let replacing: HashSet<String> = todo.iter().map(|t| t.0.clone()).collect();
    let mut writer = table::SegmentWriter::begin(lake, lock, &run_id, &model_id, &existing, &replacing)?;
    summary.replaced_segments = writer.replaced_segments;
    let labels = model.card().labels.clone();
    let classes = labels.len();
    // A minimum given for the run holds for every class; else the model's learned ones.
    let min_seconds: Vec<f64> = match (options.min_seconds, &model.card().min_seconds) {
        (Some(m), _) => vec![m; classes],
        (None, Some(learned)) => learned.clone(),
        (None, None) => vec![decode::DEFAULT_MIN_SECONDS; classes],
    };
    let (decoder, min_seconds) = (options.decoder, &min_seconds);
    let temperature = model.card().temperature;
    let mut group: Vec<&(String, f64, usize, String)> = Vec::new();
    let mut group_frames = 0;
    let mut groups: Vec<Vec<&(String, f64, usize, String)>> = Vec::new();
    for t in &todo {
        if !group.is_empty() && group_frames + t.2 > FRAMES_PER_GROUP {
            groups.push(std::mem::take(&mut group));
            group_frames = 0;
        }
        group_frames += t.2;
        group.push(t);
    }
    groups.push(group);
    for group in groups {
        let wanted: HashSet<String> = group.iter().filter(|t| !resample.contains_key(&t.0)).map(|t| t.0.clone()).collect();
        let images = read::motion_images(lake, Some(&wanted))?;
        let moved: HashSet<String> = group.iter().filter(|t| resample.contains_key(&t.0)).map(|t| t.0.clone()).collect();
        let positions = if moved.is_empty() { HashMap::new() } else { read::canonical_positions_of(lake, Some(&moved))? };
        let t0 = Instant::now();
        // The pool infers while this thread's helper writes finished takes, in order: encoding a
        // take's rows overlaps the next takes' inference instead of following all of it (on short
        // takes, reading and writing were a third of the run).
        let (done, finished) = std::sync::mpsc::channel::<(usize, Result<Vec<f32>, ModelError>)>();
        let failed = std::sync::atomic::AtomicBool::new(false);
        let (totals, writer, labels, failed, group) = (&mut summary, &mut writer, &labels, &failed, &group);
        let written = std::thread::scope(|scope| {
            let helper = scope.spawn(move || -> Result<(), SegmentError> {
                let mut waiting: BTreeMap<usize, Result<Vec<f32>, ModelError>> = BTreeMap::new();
                let mut next = 0;
                for (i, result) in finished {
                    waiting.insert(i, result);
                    while let Some(result) = waiting.remove(&next) {
                        let (id, fps, _, hash) = group[next];
                        next += 1;
                        let probabilities = match result {
                            Ok(mut p) => {
                                if let Some(t) = temperature {
                                    crate::model::calibrate::apply(&mut p, classes, t);
                                }
                                p
                            }
                            Err(e) => {
                                totals.skipped.push(SkippedTake { sequence_id: id.clone(), reason: e.to_string() });
                                continue;
                            }
                        };
                        let frames = probabilities.len() / classes.max(1);
                        let segments = match decoder {
                            Decoder::Argmax => segments_from_probabilities(&probabilities, classes),
                            Decoder::Viterbi => {
                                let path = Grammar::steps_with(labels, min_seconds, *fps).decode(&probabilities);
                                segments_of_path(&probabilities, classes, &path)
                            }
                        };
                        for s in &segments {
                            *totals.per_class.entry(labels[s.class].clone()).or_default() += 1;
                        }
                        if let Err(e) = writer.write_take(id, hash, *fps, labels, &probabilities, &segments) {
                            failed.store(true, std::sync::atomic::Ordering::Relaxed);
                            return Err(e);
                        }
                        totals.takes += 1;
                        totals.frames += frames;
                        totals.segments += segments.len();
                    }
                }
                Ok(())
            });
            group.par_iter().enumerate().for_each_with(done, |done, (i, t)| {
                if failed.load(std::sync::atomic::Ordering::Relaxed) {
                    return; // the writer stopped; the run fails with its error
                }
                let r = match (images.get(&t.0), resample.get(&t.0), positions.get(&t.0), infos.get(&t.0)) {
                    (Some(image), ..) => model.predict(image),
                    (None, Some(time), Some(p), Some(info)) => {
                        // Noise is off, so the generator is never read.
                        let mut rng = motionlake_random::SplitMix64::new(0);
                        image_on(p, &scaling_of(info), time, Draw::NONE, &mut rng, &resampler)
                            .and_then(|image| model.predict(&image))
                            .map(|probabilities| time.to_native(&probabilities, classes))
                    }
                    (None, None, ..) => Err(ModelError::new("the take has no rows in motion_images")),
                    // A take resampled to the model's rate is made from its canonical positions.
                    (None, Some(_), None, _) => Err(ModelError::new("the take has no canonical positions (motion_images.local_positions) to resample")),
                    (None, Some(_), Some(_), None) => Err(ModelError::new("the take has no image scaling (sequences.image_scaling) to resample with")),
                };
                progress.inc(t.2 as u64);
                // Fails only once the helper has returned with an error, which the join reports.
                let _ = done.send((i, r));
            });
            let inferred = t0.elapsed().as_secs_f64();
            let written = helper.join().unwrap_or_else(|_| Err(ModelError::new("the segment writer thread panicked").into()));
            (inferred, written)
        });
        summary.inference_seconds += written.0;
        written.1?;
    }
    writer.publish()?;
    summary.run_id = Some(run_id);
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_the_argmax_tile_the_take() {
        // 6 frames, 3 classes.
        let p = [
            0.7, 0.2, 0.1, //
            0.6, 0.3, 0.1, //
            0.2, 0.5, 0.3, //
            0.4, 0.4, 0.2, // tie: first class wins
            0.1, 0.1, 0.8, //
            0.1, 0.2, 0.7,
        ];
        assert_eq!(argmax_per_frame(&p, 3), vec![0, 0, 1, 0, 2, 2]);
        let s = segments_from_probabilities(&p, 3);
        let spans: Vec<(usize, usize, usize)> = s.iter().map(|s| (s.class, s.start, s.end)).collect();
        assert_eq!(spans, vec![(0, 0, 2), (1, 2, 3), (0, 3, 4), (2, 4, 6)]);
        assert!((s[0].confidence - 0.65).abs() < 1e-6 && (s[0].min_confidence - 0.6).abs() < 1e-6);
        assert!((s[3].confidence - 0.75).abs() < 1e-6 && (s[3].min_confidence - 0.7).abs() < 1e-6);
        assert!(segments_from_probabilities(&[], 3).is_empty());
    }
}
