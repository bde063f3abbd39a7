//! The cross-dataset protocol: train on some sources, test on a source the model never saw.
//!
//! A studio runs motionlake on its own archive, which no shipped model was trained on, so the
//! figure that matters is how segments hold on an unseen source. Each [`Split`] names the
//! sources it trains on and the ones it tests on by parts of their paths (`bandai1/`,
//! `permissive/cmu/`); each [`Recipe`] is a frame rate and an augmentation. Every (split, recipe,
//! label map, network) cell trains one model on the clean labels of the training takes, with the
//! same seed, and scores it on every test take in the take's own frames.

use std::collections::HashMap;

use serde::Serialize;

use super::experiment::ArchSpec;
use super::input::Augmentation;
use super::train::{self, Example, LoadOptions, TrainOptions, TrainingData};
use super::ModelError;
use crate::labels::eval::{evaluate, Metrics, TakeFrames};
use crate::segments::decode::{Grammar, DEFAULT_MIN_SECONDS};
use crate::labels::table::SourceRef;
use crate::labels::vocab::LabelMap;
use crate::lake::{read, Lake};

/// Training and test sources, each a list of path parts: a take belongs to a side when its
/// `source_path` (with `/` separators) contains one of them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Split {
    /// `TRAIN>TEST` as given.
    pub name: String,
    /// Path parts of the training sources.
    pub train: Vec<String>,
    /// Path parts of the test sources.
    pub test: Vec<String>,
}

impl Split {
    /// Parses `a,b>c`: train on paths containing `a` or `b`, test on those containing `c`.
    pub fn parse(text: &str) -> Result<Split, ModelError> {
        let (train, test) = text.split_once('>').ok_or_else(|| ModelError::new(format!("split '{text}' is not TRAIN>TEST (e.g. 'permissive/>bandai1/')")))?;
        let parts = |s: &str| s.split(',').map(str::trim).filter(|p| !p.is_empty()).map(str::to_string).collect::<Vec<_>>();
        let (train, test) = (parts(train), parts(test));
        if train.is_empty() || test.is_empty() {
            return Err(ModelError::new(format!("split '{text}' needs path parts on both sides of '>'")));
        }
        if let Some(p) = train.iter().find(|p| test.contains(p)) {
            return Err(ModelError::new(format!("split '{text}' trains and tests on '{p}'")));
        }
        Ok(Split { name: text.to_string(), train, test })
    }

    fn side(parts: &[String], path: &str) -> bool {
        let path = path.replace('\\', "/");
        parts.iter().any(|p| path.contains(p.as_str()))
    }
}

/// How the networks of a cell are trained: a time base and an augmentation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recipe {
    /// As given: `native`, or `<R>fps`, then any of `+mirror`, `+reverse`, `+still`, `+speed`,
    /// `+noise`.
    pub name: String,
    /// The time base (`None`: each take's own rate).
    pub frame_rate: Option<f64>,
    /// The augmentation.
    pub augment: Augmentation,
}

impl Recipe {
    /// Parses `30fps+mirror+speed`: a rate (`native` or `<R>fps`), then augmentations (`mirror`; `reverse`;
    /// `still` for held legs; `speed` for 0.8–1.25×; `noise` for σ = 0.01 leg lengths).
    pub fn parse(text: &str) -> Result<Recipe, ModelError> {
        let mut parts = text.split('+');
        let rate = parts.next().unwrap_or_default().trim();
        let frame_rate = match rate {
            "native" => None,
            r => Some(
                r.strip_suffix("fps")
                    .and_then(|n| n.parse::<f64>().ok())
                    .filter(|n| n.is_finite() && *n > 0.0)
                    .ok_or_else(|| ModelError::new(format!("recipe '{text}': '{r}' is neither 'native' nor a rate like '30fps'")))?,
            ),
        };
        let mut augment = Augmentation::default();
        let defaults = Augmentation::recipe();
        for p in parts {
            match p.trim() {
                "mirror" => augment.mirror = true,
                "reverse" => augment.reverse = true,
                "still" => augment.still = true,
                "speed" => augment.speed = defaults.speed,
                "noise" => augment.noise = 0.01,
                other => return Err(ModelError::new(format!("recipe '{text}': unknown part '{other}' (mirror, reverse, still, speed, noise)"))),
            }
        }
        Ok(Recipe { name: text.to_string(), frame_rate, augment })
    }
}

/// One trained and tested cell.
#[derive(Debug, Clone, Serialize)]
pub struct CrossResult {
    /// The split's name.
    pub split: String,
    /// The recipe's name.
    pub recipe: String,
    /// The label map.
    pub label_map: String,
    /// The network's name.
    pub network: String,
    /// Takes trained on, and their frames on the model's time base.
    pub train_takes: usize,
    /// See `train_takes`.
    pub train_frames: usize,
    /// Takes tested on.
    pub test_takes: usize,
    /// Training accuracy at the last epoch, %.
    pub train_accuracy: f64,
    /// The test takes' metrics, in their own frames, segments by arg-max.
    pub test: Metrics,
    /// The same with segments decoded by Viterbi ([`crate::segments::decode`]), every class at
    /// least [`DEFAULT_MIN_SECONDS`].
    pub decoded: Metrics,
    /// Viterbi with each class's minimum learned from the training side's labels
    /// ([`train::learned_min_seconds`]; the default minimum where the recipe has no time base).
    pub learned: Metrics,
    /// Those minimum durations, seconds per class.
    pub learned_min_seconds: Vec<f64>,
    /// Expected calibration error of the arg-max's probability on the test frames, % (15 bins).
    pub ece: f64,
    /// Seconds of training.
    pub seconds: f64,
}

/// Everything a cross-dataset run needs.
#[derive(Debug, Clone)]
pub struct CrossSettings<'a> {
    /// The clean label source.
    pub labels: &'a SourceRef,
    /// Label maps, each trained separately.
    pub label_maps: &'a [LabelMap],
    /// The networks.
    pub networks: &'a [ArchSpec],
    /// The splits.
    pub splits: &'a [Split],
    /// The recipes.
    pub recipes: &'a [Recipe],
    /// Epochs, batch and seed (augmentation comes from the recipe).
    pub options: &'a TrainOptions,
}

impl CrossSettings<'_> {
    /// Training runs in all.
    pub fn cells(&self) -> usize {
        self.label_maps.len() * self.networks.len() * self.splits.len() * self.recipes.len()
    }
}

/// Runs every cell; `on_epoch(cell name, epoch)` reports progress and `checkpoint` sees the
/// results after each cell.
pub fn run(
    lake: &Lake,
    s: &CrossSettings,
    mut on_epoch: impl FnMut(&str, usize),
    mut checkpoint: impl FnMut(&[CrossResult]) -> Result<(), ModelError>,
) -> Result<Vec<CrossResult>, ModelError> {
    let sequences = read::sequences(lake).map_err(|e| ModelError::new(format!("reading the lake: {e}")))?;
    let paths: HashMap<String, String> = sequences.iter().map(|q| (q.sequence_id.clone(), q.source_path.clone())).collect();
    let rates: HashMap<String, f64> = sequences.iter().map(|q| (q.sequence_id.clone(), q.fps)).collect();
    let mut out = Vec::new();
    for map in s.label_maps {
        for recipe in s.recipes {
            let data = train::load_training_data_with(lake, s.labels, map, &LoadOptions { frame_rate: recipe.frame_rate, positions: !recipe.augment.is_off(), reversed_labels: recipe.augment.reverse, only: None })?;
            for split in s.splits {
                let (tr, te) = sides(&data, split, &paths)?;
                for spec in s.networks {
                    let architecture = ArchSpec::parse(&spec.name, data.image.height, map.classes.len())?.architecture;
                    let balance = spec.balance || s.options.balance;
                    let augment = if balance { Augmentation::default() } else { recipe.augment };
                    let options = TrainOptions { balance, augment, eval_every: s.options.epochs, ..s.options.clone() };
                    let cell = format!("{} {} {} {}", map.name, recipe.name, split.name, spec.name);
                    let (net, reports) = train::train(architecture, &tr, &[], &options, |r| on_epoch(&cell, r.epoch)).map_err(|e| ModelError::new(format!("{cell}: {e}")))?;
                    let learned = train::learned_min_seconds(&tr, map.classes.len(), recipe.frame_rate).unwrap_or_else(|| vec![DEFAULT_MIN_SECONDS; map.classes.len()]);
                    let scored = score(&net, &te, map, &rates, &learned)?;
                    let last = reports.last();
                    out.push(CrossResult {
                        split: split.name.clone(),
                        recipe: recipe.name.clone(),
                        label_map: map.name.clone(),
                        network: spec.name.clone(),
                        train_takes: tr.len(),
                        train_frames: tr.iter().map(|e| e.frames).sum(),
                        test_takes: te.len(),
                        train_accuracy: last.map_or(0.0, |r| r.train_accuracy),
                        test: scored.argmax,
                        decoded: scored.viterbi,
                        learned: scored.learned,
                        learned_min_seconds: learned,
                        ece: scored.ece,
                        seconds: last.map_or(0.0, |r| r.seconds),
                    });
                    checkpoint(&out)?;
                }
            }
        }
    }
    Ok(out)
}

struct Scored {
    argmax: Metrics,
    viterbi: Metrics,
    learned: Metrics,
    ece: f64,
}

/// The test takes' metrics by arg-max, by Viterbi and by Viterbi with `learned` minimum
/// durations, and the calibration error.
fn score(net: &super::Model, test: &[&Example], map: &LabelMap, rates: &HashMap<String, f64>, learned: &[f64]) -> Result<Scored, ModelError> {
    use rayon::prelude::*;
    let c = map.classes.len();
    let per_take: Vec<(TakeFrames, TakeFrames, TakeFrames, Vec<(f32, bool)>)> = test
        .par_iter()
        .map(|ex| {
            let p = train::native_probabilities(net, ex)?;
            let argmax = crate::segments::argmax_per_frame(&p, c);
            let fps = rates.get(&ex.sequence_id).copied().unwrap_or(30.0);
            let viterbi = Grammar::steps(&map.classes, DEFAULT_MIN_SECONDS, fps).decode(&p);
            let with_learned = Grammar::steps_with(&map.classes, learned, fps).decode(&p);
            let confidence: Vec<(f32, bool)> = ex
                .native_targets
                .iter()
                .zip(&argmax)
                .enumerate()
                .filter(|(_, (&t, _))| t >= 0)
                .map(|(f, (&t, &a))| (p[f * c + a], t as usize == a))
                .collect();
            Ok((train::take_frames(ex, argmax), train::take_frames(ex, viterbi), train::take_frames(ex, with_learned), confidence))
        })
        .collect::<Result<_, ModelError>>()?;
    let (mut a, mut v, mut l, mut conf) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (x, y, w, z) in per_take {
        a.push(x);
        v.push(y);
        l.push(w);
        conf.extend(z);
    }
    Ok(Scored {
        argmax: evaluate(&a, &map.classes),
        viterbi: evaluate(&v, &map.classes),
        learned: evaluate(&l, &map.classes),
        ece: super::calibrate::expected_calibration_error(&conf, 15),
    })
}

/// The training and test examples of a split; each side must have takes.
fn sides<'a>(data: &'a TrainingData, split: &Split, paths: &HashMap<String, String>) -> Result<(Vec<&'a Example>, Vec<&'a Example>), ModelError> {
    let path = |e: &Example| paths.get(&e.sequence_id).map(String::as_str).unwrap_or_default();
    let tr: Vec<&Example> = data.examples.iter().filter(|e| Split::side(&split.train, path(e))).collect();
    let te: Vec<&Example> = data.examples.iter().filter(|e| Split::side(&split.test, path(e))).collect();
    if tr.is_empty() || te.is_empty() {
        return Err(ModelError::new(format!(
            "split '{}' has {} labelled training takes and {} test takes; each side needs at least one (path parts match `sequences.source_path`)",
            split.name,
            tr.len(),
            te.len()
        )));
    }
    Ok((tr, te))
}

/// The results as markdown: one table per label map, a row per (split, recipe, network).
pub fn markdown(results: &[CrossResult], preamble: &str) -> String {
    let mut out = format!("# Cross-dataset protocol\n\n{preamble}\n");
    let mut maps: Vec<&str> = results.iter().map(|r| r.label_map.as_str()).collect();
    maps.dedup();
    for map in maps {
        out.push_str(&format!(
            "\n## {map}\n\nSegments by arg-max, then by Viterbi (minimum {DEFAULT_MIN_SECONDS} s, step grammar), then by Viterbi with each class's minimum learned from the training side's labels; ECE of the arg-max's probability (15 bins).\n\n| split (train > test) | recipe | network | train takes | test takes | train acc. | test acc. | Edit | F1@10 | F1@25 | F1@50 | Viterbi Edit | Viterbi F1@50 | learned Edit | learned F1@50 | ECE | s |\n|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n"
        ));
        for r in results.iter().filter(|r| r.label_map == map) {
            let f = |i: usize| r.test.all.f1.get(i).copied().unwrap_or(0.0);
            out.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} |\n",
                r.split.replace('>', " > "),
                r.recipe,
                r.network,
                r.train_takes,
                r.test_takes,
                r.train_accuracy,
                r.test.all.accuracy,
                r.test.all.edit,
                f(0),
                f(1),
                f(2),
                r.decoded.all.edit,
                r.decoded.all.f1.get(2).copied().unwrap_or(0.0),
                r.learned.all.edit,
                r.learned.all.f1.get(2).copied().unwrap_or(0.0),
                r.ece,
                r.seconds
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_and_recipes_parse() {
        let s = Split::parse("permissive/cmu/, permissive/games105/>bandai1/").unwrap();
        assert_eq!((s.train.len(), s.test.as_slice()), (2, ["bandai1/".to_string()].as_slice()));
        assert!(Split::side(&s.train, "../shared/corpus/permissive/cmu/16_27.bvh"));
        assert!(!Split::side(&s.test, "../shared/corpus/permissive/cmu/16_27.bvh"));
        for bad in ["bandai1", ">x", "a>", "a>a"] {
            assert!(Split::parse(bad).is_err(), "{bad}");
        }
        let r = Recipe::parse("30fps+mirror+speed").unwrap();
        assert_eq!((r.frame_rate, r.augment.mirror, r.augment.speed, r.augment.noise), (Some(30.0), true, [0.8, 1.25], 0.0));
        assert_eq!(Recipe::parse("native").unwrap().frame_rate, None);
        assert!(Recipe::parse("native+noise").unwrap().augment.noise > 0.0);
        for bad in ["30", "fast", "30fps+flip", "0fps"] {
            assert!(Recipe::parse(bad).is_err(), "{bad}");
        }
    }
}
