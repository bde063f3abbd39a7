//! The robustness protocol of thesis §7.5: train on corrupted labels, test on the clean ones,
//! k-fold by take.
//!
//! For each condition (random noise at p %, random labels in boundary windows of 2n + 1 frames,
//! or those windows masked out of the loss) a noisy copy of the clean source is written with
//! [`crate::labels::noise::corrupt_source`] (seeded, so reruns see the same noise). The folds are
//! drawn once from the clean takes, so every condition trains and tests on the same takes; each
//! fold trains on the noisy labels of its training takes and is scored against the *clean*
//! labels of its held-out takes. Held-out predictions of all folds are pooled into one set of
//! metrics per condition.

use serde::Serialize;

use super::dtfcn::{Architecture, IGNORE_TARGET};
use super::train::{self, Example, Holdout, TrainOptions};
use super::ModelError;
use crate::labels::eval::{evaluate, Metrics};
use crate::labels::noise::{corrupt_source, Corruption};
use crate::labels::table::SourceRef;
use crate::labels::vocab::LabelMap;
use crate::lake::Lake;

/// One training-label condition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Condition {
    /// The clean labels themselves.
    Clean,
    /// A corrupted copy.
    Corrupted(Corruption),
}

impl Condition {
    /// A short name, also the suffix of the written source (`noise:exp-<name>`).
    pub fn name(&self) -> String {
        match self {
            Condition::Clean => "clean".into(),
            Condition::Corrupted(Corruption::Random { percent }) => format!("random-{percent}"),
            Condition::Corrupted(Corruption::BoundaryNoise { n }) => format!("boundary-{}", 2 * n + 1),
            Condition::Corrupted(Corruption::MaskBoundaries { n }) => format!("masked-{}", 2 * n + 1),
        }
    }
}

/// One condition's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct ConditionResult {
    /// The condition.
    pub condition: Condition,
    /// Its name.
    pub name: String,
    /// Frame accuracy of the noisy training labels against the clean ones, % (how wrong the
    /// training data is).
    pub label_accuracy: f64,
    /// Held-out accuracy of every fold against the clean labels, %.
    pub fold_accuracy: Vec<f64>,
    /// Mean training accuracy (against the noisy labels) at the last epoch, %.
    pub train_accuracy: f64,
    /// Held-out predictions of all folds against the clean labels.
    pub pooled: Metrics,
    /// Seconds for all folds.
    pub seconds: f64,
}

/// Runs one condition. `on_epoch(fold, epoch)` reports progress.
#[allow(clippy::too_many_arguments)]
pub fn run_condition(
    lake: &Lake,
    clean: &SourceRef,
    condition: Condition,
    map: &LabelMap,
    architecture: &Architecture,
    options: &TrainOptions,
    folds: usize,
    noise_seed: u64,
    mut on_epoch: impl FnMut(usize, usize),
) -> Result<ConditionResult, ModelError> {
    let started = std::time::Instant::now();
    let clean_data = train::load_training_data(lake, clean, map, None)?;
    let noisy_data = match condition {
        Condition::Clean => clean_data.clone(),
        Condition::Corrupted(c) => {
            let name = format!("noise:exp-{}", condition.name());
            corrupt_source(lake, clean, &name, c, noise_seed, map, false).map_err(|e| ModelError::new(format!("corrupting '{clean}': {e}")))?;
            train::load_training_data(lake, &SourceRef::labels(name), map, None)?
        }
    };
    let noisy_by_id: std::collections::HashMap<&str, &Example> = noisy_data.examples.iter().map(|e| (e.sequence_id.as_str(), e)).collect();
    // How wrong the training labels are.
    let (mut agree, mut total) = (0usize, 0usize);
    for e in &clean_data.examples {
        if let Some(n) = noisy_by_id.get(e.sequence_id.as_str()) {
            for (&c, &t) in e.targets.iter().zip(&n.targets) {
                if c != IGNORE_TARGET {
                    total += 1;
                    agree += usize::from(c == t);
                }
            }
        }
    }
    let mut pooled = Vec::new();
    let mut fold_accuracy = Vec::new();
    let mut train_accuracy = 0.0;
    for index in 0..folds {
        let (tr, held) = train::split(&clean_data.examples, Holdout::Fold { k: folds, index }, options.seed)?;
        let tr: Vec<&Example> = tr.iter().filter_map(|&i| noisy_by_id.get(clean_data.examples[i].sequence_id.as_str()).copied()).collect();
        let held: Vec<&Example> = held.iter().map(|&i| &clean_data.examples[i]).collect();
        let (net, reports) = train::train(architecture.clone(), &tr, &[], options, |r| on_epoch(index, r.epoch))?;
        train_accuracy += reports.last().map_or(0.0, |r| r.train_accuracy) / folds as f64;
        let takes = train::predict_takes(&net, &held)?;
        fold_accuracy.push(train::frame_accuracy(&takes));
        pooled.extend(takes);
    }
    Ok(ConditionResult {
        condition,
        name: condition.name(),
        label_accuracy: if total == 0 { 0.0 } else { 100.0 * agree as f64 / total as f64 },
        fold_accuracy,
        train_accuracy,
        pooled: evaluate(&pooled, &map.classes),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The thesis' own per-frame test accuracy of DT-FCN w = 3 (Tables 7.3–7.5, Mixed 10-labels,
/// 7-fold, 100 epochs) for a condition, when it reports one.
pub fn thesis_accuracy(condition: &Condition) -> Option<f64> {
    match condition {
        Condition::Clean => Some(90.81),
        Condition::Corrupted(Corruption::Random { percent }) => {
            const T73: [f64; 11] = [90.81, 90.99, 90.75, 91.20, 91.13, 91.04, 92.99, 90.11, 89.55, 81.18, 11.24];
            let k = (percent / 10.0).round();
            ((percent - k * 10.0).abs() < 1e-9 && (0.0..=10.0).contains(&k)).then(|| T73[k as usize])
        }
        Condition::Corrupted(Corruption::BoundaryNoise { n }) => match n {
            5 => Some(91.45),
            10 => Some(89.03),
            15 => Some(83.59),
            _ => None,
        },
        Condition::Corrupted(Corruption::MaskBoundaries { n }) => match n {
            5 => Some(92.42),
            10 => Some(91.93),
            15 => Some(90.48),
            _ => None,
        },
    }
}

/// A markdown table of results.
pub fn markdown(results: &[ConditionResult]) -> String {
    let mut s = String::from(
        "| training labels | labels right | train acc. | held-out acc. (folds) | edit | F1@10 | F1@25 | F1@50 | thesis acc. |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in results {
        let folds: Vec<String> = r.fold_accuracy.iter().map(|a| format!("{a:.1}")).collect();
        let f1 = |k: usize| r.pooled.all.f1.get(k).copied().unwrap_or(0.0);
        s.push_str(&format!(
            "| {} | {:.1} | {:.1} | **{:.1}** ({}) | {:.1} | {:.1} | {:.1} | {:.1} | {} |\n",
            r.name,
            r.label_accuracy,
            r.train_accuracy,
            r.pooled.all.accuracy,
            folds.join(", "),
            r.pooled.all.edit,
            f1(0),
            f1(1),
            f1(2),
            thesis_accuracy(&r.condition).map_or("–".into(), |a| format!("{a:.2}")),
        ));
    }
    s
}
