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

use super::arch::{ArchKind, Architecture, InputRange};
use super::crossdata::{self, CrossResult, CrossSettings, Recipe, Split};
use super::ops::IGNORE_TARGET;
use super::train::{self, Example, TrainOptions};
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

/// Runs one condition for one architecture. `on_epoch(fold, epoch)` reports progress.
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
    let data = ConditionData::load(lake, clean, condition, map, noise_seed)?;
    data.run(architecture, options, folds, &map.classes, &mut on_epoch).map(|(r, _)| r)
}

/// A condition's clean and noisy examples, loaded once for every architecture.
pub struct ConditionData {
    condition: Condition,
    clean: train::TrainingData,
    noisy: train::TrainingData,
}

impl ConditionData {
    /// Writes the condition's noisy source (seeded) and reads both sources' examples.
    pub fn load(lake: &Lake, clean: &SourceRef, condition: Condition, map: &LabelMap, noise_seed: u64) -> Result<ConditionData, ModelError> {
        let clean_data = train::load_training_data(lake, clean, map, None)?;
        let noisy = match condition {
            Condition::Clean => clean_data.clone(),
            Condition::Corrupted(c) => {
                let name = format!("noise:exp-{}", condition.name());
                corrupt_source(lake, clean, &name, c, noise_seed, map, false).map_err(|e| ModelError::new(format!("corrupting '{clean}': {e}")))?;
                train::load_training_data(lake, &SourceRef::labels(name), map, None)?
            }
        };
        Ok(ConditionData { condition, clean: clean_data, noisy })
    }

    /// Trains and scores `architecture` on every fold; also returns the seconds spent training
    /// (prediction excluded) and the epochs trained.
    pub fn run(
        &self,
        architecture: &Architecture,
        options: &TrainOptions,
        folds: usize,
        classes: &[String],
        on_epoch: &mut dyn FnMut(usize, usize),
    ) -> Result<(ConditionResult, f64), ModelError> {
        let started = std::time::Instant::now();
        let noisy_by_id: std::collections::HashMap<&str, &Example> = self.noisy.examples.iter().map(|e| (e.sequence_id.as_str(), e)).collect();
        // How wrong the training labels are.
        let (mut agree, mut total) = (0usize, 0usize);
        for e in &self.clean.examples {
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
        let mut train_seconds = 0.0;
        for fold in train::k_folds(&self.clean.examples, folds, options.seed)? {
            // Trained on the noisy labels of the fold's takes, scored on the clean ones.
            let tr: Vec<&Example> = fold.train.iter().filter_map(|e| noisy_by_id.get(e.sequence_id.as_str()).copied()).collect();
            let held = fold.held_out;
            let (net, reports) = train::train(architecture.clone(), &tr, &[], options, |r| on_epoch(fold.index, r.epoch))?;
            train_seconds += reports.last().map_or(0.0, |r| r.seconds);
            train_accuracy += reports.last().map_or(0.0, |r| r.train_accuracy) / folds as f64;
            let takes = train::predict_takes(&net, &held)?;
            fold_accuracy.push(train::frame_accuracy(&takes));
            pooled.extend(takes);
        }
        let result = ConditionResult {
            condition: self.condition,
            name: self.condition.name(),
            label_accuracy: if total == 0 { 0.0 } else { 100.0 * agree as f64 / total as f64 },
            fold_accuracy,
            train_accuracy,
            pooled: evaluate(&pooled, classes),
            seconds: started.elapsed().as_secs_f64(),
        };
        Ok((result, train_seconds))
    }
}

/// One network of a comparison: a name (`dtfcn`, `dtfcn-w1`, `ffn-balanced`, ...), its shape
/// and whether it trains on class-balanced frames.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArchSpec {
    /// As given.
    pub name: String,
    /// The network.
    pub architecture: Architecture,
    /// Class-balanced frames (thesis §5.2.2).
    pub balance: bool,
}

impl ArchSpec {
    /// Parses a name: a family (`dtfcn`, `ffn`, `edtcn`, `dilatedtcn`, `bilstm`) with its thesis
    /// sizes, `dtfcn-w<W>` for another kernel width, then `-bytes` for input 0..255 (the thesis'
    /// choice for DT-FCN) and `-balanced` for balanced frames.
    pub fn parse(name: &str, height: usize, classes: usize) -> Result<ArchSpec, ModelError> {
        let (base, balance) = match name.strip_suffix("-balanced") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let (base, bytes) = match base.strip_suffix("-bytes") {
            Some(b) => (b, true),
            None => (base, false),
        };
        let (family, width) = match base.split_once("-w") {
            Some((f, w)) => (f, Some(w.parse::<usize>().map_err(|_| ModelError::new(format!("architecture '{name}': '{w}' is not a kernel width")))?)),
            None => (base, None),
        };
        let kind = ArchKind::parse(family).map_err(|e| ModelError::new(format!("architecture '{name}': {e}")))?;
        if width.is_some() && kind != ArchKind::Dtfcn {
            return Err(ModelError::new(format!("architecture '{name}': only dtfcn takes -w<W>")));
        }
        let mut architecture = Architecture { height, ..Architecture::default_for(kind, classes) };
        if let Some(w) = width {
            architecture.width = w;
        }
        if bytes {
            architecture.input_range = InputRange::Bytes;
        }
        architecture.validate().map_err(|e| ModelError::new(format!("architecture '{name}': {e}")))?;
        Ok(ArchSpec { name: name.to_string(), architecture, balance })
    }
}

/// One network's results over every condition.
#[derive(Debug, Clone, Serialize)]
pub struct ArchResult {
    /// The network.
    pub spec: ArchSpec,
    /// Trainable parameters.
    pub parameters: usize,
    /// Receptive field in frames (0 = the whole take).
    pub receptive_field: usize,
    /// One per condition run so far, in order.
    pub conditions: Vec<ConditionResult>,
    /// Seconds spent training (all conditions and folds, prediction excluded).
    pub train_seconds: f64,
    /// Epochs trained (all conditions and folds).
    pub epochs_trained: usize,
}

impl ArchResult {
    /// Mean training seconds per epoch.
    pub fn seconds_per_epoch(&self) -> f64 {
        self.train_seconds / self.epochs_trained.max(1) as f64
    }
}

/// Runs every architecture on every condition with the same folds, seeds and noisy labels.
/// `on_epoch(architecture, condition, fold, epoch)` reports progress; `checkpoint` sees the
/// results after each (condition, architecture) cell, so a stopped run keeps what it finished.
#[allow(clippy::too_many_arguments)]
pub fn compare(
    lake: &Lake,
    clean: &SourceRef,
    conditions: &[Condition],
    map: &LabelMap,
    specs: &[ArchSpec],
    options: &TrainOptions,
    folds: usize,
    noise_seed: u64,
    mut on_epoch: impl FnMut(&str, &str, usize, usize),
    mut checkpoint: impl FnMut(&[ArchResult]) -> Result<(), ModelError>,
) -> Result<Vec<ArchResult>, ModelError> {
    let mut results: Vec<ArchResult> = specs
        .iter()
        .map(|s| ArchResult {
            spec: s.clone(),
            parameters: s.architecture.parameter_count(),
            receptive_field: s.architecture.receptive_field(),
            conditions: Vec::new(),
            train_seconds: 0.0,
            epochs_trained: 0,
        })
        .collect();
    for &condition in conditions {
        let data = ConditionData::load(lake, clean, condition, map, noise_seed)?;
        let cname = condition.name();
        for (spec, result) in specs.iter().zip(results.iter_mut()) {
            let opts = TrainOptions { balance: spec.balance || options.balance, ..options.clone() };
            let mut report = |fold: usize, epoch: usize| on_epoch(&spec.name, &cname, fold, epoch);
            let (r, seconds) = data.run(&spec.architecture, &opts, folds, &map.classes, &mut report).map_err(|e| ModelError::new(format!("{} on {cname}: {e}", spec.name)))?;
            result.conditions.push(r);
            result.train_seconds += seconds;
            result.epochs_trained += folds * options.epochs;
        }
        checkpoint(&results)?;
    }
    Ok(results)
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


/// The thesis' per-frame test accuracy (Tables 7.2–7.5; Mixed 10-labels, 7-fold, 100 epochs)
/// of a network under a condition, when it reports one: Bi-LSTM, ED-TCN, DilatedTCN and DT-FCN
/// w = 3 (the Dense-FFN and w = 1 appear only as curves or other tables).
pub fn thesis_table_accuracy(spec: &ArchSpec, condition: &Condition) -> Option<f64> {
    const RANDOM: [(ArchKind, [f64; 11]); 3] = [
        (ArchKind::Bilstm, [81.95, 83.70, 79.94, 85.02, 84.29, 81.72, 83.08, 82.16, 81.91, 71.74, 8.76]),
        (ArchKind::Edtcn, [88.69, 89.16, 89.46, 89.40, 89.02, 87.40, 88.65, 87.66, 80.46, 54.91, 10.39]),
        (ArchKind::Dilatedtcn, [88.47, 89.37, 88.86, 88.90, 88.64, 87.93, 86.14, 79.46, 61.82, 34.99, 11.85]),
    ];
    // (boundary noise 11/21/31, masked 11/21/31)
    const BOUNDARY: [(ArchKind, [f64; 3], [f64; 3]); 3] = [
        (ArchKind::Bilstm, [84.57, 81.47, 78.94], [81.02, 80.05, 76.71]),
        (ArchKind::Edtcn, [88.15, 83.82, 75.75], [88.25, 85.88, 84.88]),
        (ArchKind::Dilatedtcn, [87.50, 85.48, 80.62], [89.04, 86.80, 86.01]),
    ];
    let a = &spec.architecture;
    if spec.balance || a.input_range != a.kind.thesis_input_range() {
        return None;
    }
    if a.kind == ArchKind::Dtfcn {
        return (a.width == 3).then(|| thesis_accuracy(condition)).flatten();
    }
    let window = |n: usize| match n {
        5 => Some(0),
        10 => Some(1),
        15 => Some(2),
        _ => None,
    };
    match condition {
        Condition::Clean => RANDOM.iter().find(|(k, _)| *k == a.kind).map(|(_, v)| v[0]),
        Condition::Corrupted(Corruption::Random { percent }) => {
            let k = (percent / 10.0).round();
            if (percent - k * 10.0).abs() > 1e-9 || !(0.0..=10.0).contains(&k) {
                return None;
            }
            RANDOM.iter().find(|(kind, _)| *kind == a.kind).map(|(_, v)| v[k as usize])
        }
        Condition::Corrupted(Corruption::BoundaryNoise { n }) => BOUNDARY.iter().find(|(k, ..)| *k == a.kind).and_then(|(_, b, _)| window(*n).map(|i| b[i])),
        Condition::Corrupted(Corruption::MaskBoundaries { n }) => BOUNDARY.iter().find(|(k, ..)| *k == a.kind).and_then(|(_, _, m)| window(*n).map(|i| m[i])),
    }
}

/// The thesis' training accuracy on clean labels (Table 7.2).
fn thesis_train_accuracy(spec: &ArchSpec) -> Option<f64> {
    let a = &spec.architecture;
    match a.kind {
        ArchKind::Bilstm => Some(86.32),
        ArchKind::Edtcn => Some(90.05),
        ArchKind::Dilatedtcn => Some(90.64),
        ArchKind::Dtfcn if a.width == 3 => Some(95.42),
        _ => None,
    }
    .filter(|_| !spec.balance && a.input_range == a.kind.thesis_input_range())
}

/// The thesis' `#P` (Tables 7.1, 7.2) for the shapes it reports, at C = 10.
fn thesis_parameters(spec: &ArchSpec) -> Option<usize> {
    let a = &spec.architecture;
    if a.classes != 10 || a.height != 224 {
        return None;
    }
    match (a.kind, a.width) {
        (ArchKind::Bilstm, _) => Some(378_634),
        (ArchKind::Edtcn, 25) => Some(1_613_770),
        (ArchKind::Dilatedtcn, 2) => Some(388_874),
        (ArchKind::Dtfcn, 1) => Some(225_290),
        (ArchKind::Dtfcn, 3) => Some(663_562),
        (ArchKind::Dtfcn, 5) => Some(1_101_834),
        _ => None,
    }
}

fn causality(kind: ArchKind) -> &'static str {
    match kind {
        ArchKind::Dilatedtcn => "causal",
        ArchKind::Ffn => "one frame",
        _ => "acausal",
    }
}

fn with_thesis(ours: f64, thesis: Option<f64>) -> String {
    match thesis {
        Some(t) => format!("{ours:.1} ({t:.2})"),
        None => format!("{ours:.1}"),
    }
}

/// The comparison as markdown in the shape of thesis Tables 7.2–7.6: the clean-label table
/// (accuracy, Edit, F1@{10,25,50}, parameters, receptive field, training time), one table per
/// kind of corruption, and every metric of every cell. `preamble` (what ran, on what data, the
/// command) goes first.
pub fn comparison_markdown(results: &[ArchResult], preamble: &str) -> String {
    let mut s = String::new();
    s.push_str(preamble);
    s.push_str("\n\nHeld-out per-frame accuracy in %, pooled over the folds; the thesis' figure, where it has one, in parentheses (its data are private, so only the shape of the comparison carries over).\n");
    let header = |s: &mut String, first: &str| {
        s.push_str(&format!("\n| {first} |"));
        for r in results {
            s.push_str(&format!(" {} |", r.spec.name));
        }
        s.push_str("\n|---|");
        for _ in results {
            s.push_str("---:|");
        }
        s.push('\n');
    };
    let conditions: Vec<Condition> = results.first().map(|r| r.conditions.iter().map(|c| c.condition).collect()).unwrap_or_default();

    if conditions.contains(&Condition::Clean) {
        s.push_str("\n### Clean labels (thesis Table 7.2)\n");
        header(&mut s, "");
        let row = |s: &mut String, name: &str, f: &dyn Fn(&ArchResult) -> String| {
            s.push_str(&format!("| {name} |"));
            for r in results {
                s.push_str(&format!(" {} |", f(r)));
            }
            s.push('\n');
        };
        let clean = |r: &ArchResult| cell(r, &Condition::Clean).cloned();
        row(&mut s, "train", &|r| clean(r).map_or("–".into(), |c| with_thesis(c.train_accuracy, thesis_train_accuracy(&r.spec))));
        row(&mut s, "test", &|r| clean(r).map_or("–".into(), |c| format!("**{}**", with_thesis(c.pooled.all.accuracy, thesis_table_accuracy(&r.spec, &Condition::Clean)))));
        row(&mut s, "edit", &|r| clean(r).map_or("–".into(), |c| format!("{:.1}", c.pooled.all.edit)));
        for (k, tau) in [10, 25, 50].iter().enumerate() {
            row(&mut s, &format!("F1@{tau}"), &|r| clean(r).map_or("–".into(), |c| format!("{:.1}", c.pooled.all.f1.get(k).copied().unwrap_or(0.0))));
        }
        row(&mut s, "# param.", &|r| match thesis_parameters(&r.spec) {
            Some(t) if t == r.parameters => format!("{} (=)", group(r.parameters)),
            Some(t) => format!("{} ({})", group(r.parameters), group(t)),
            None => group(r.parameters),
        });
        row(&mut s, "RFS", &|r| if r.receptive_field == 0 { "∞".into() } else { r.receptive_field.to_string() });
        row(&mut s, "causality", &|r| causality(r.spec.architecture.kind).into());
        row(&mut s, "s / epoch", &|r| format!("{:.2}", r.seconds_per_epoch()));
        row(&mut s, "100 epochs", &|r| format!("{:.1} min", r.seconds_per_epoch() * 100.0 / 60.0));
    }

    type Member = fn(&Condition) -> bool;
    let groups: [(&str, Member); 3] = [
        ("Random label noise (thesis Table 7.3)", |c| matches!(c, Condition::Clean | Condition::Corrupted(Corruption::Random { .. }))),
        ("Random labels in boundary windows (thesis Table 7.4)", |c| matches!(c, Condition::Corrupted(Corruption::BoundaryNoise { .. }))),
        ("Masked boundary windows: no loss there (thesis Tables 7.5, 7.6)", |c| matches!(c, Condition::Clean | Condition::Corrupted(Corruption::MaskBoundaries { .. }))),
    ];
    for (title, member) in groups {
        let rows: Vec<&Condition> = conditions.iter().filter(|c| member(c)).collect();
        if rows.iter().all(|c| **c == Condition::Clean) {
            continue;
        }
        s.push_str(&format!("\n### {title}\n"));
        header(&mut s, "training labels");
        for c in rows {
            s.push_str(&format!("| {} |", c.name()));
            for r in results {
                let v = cell(r, c).map_or("–".into(), |x| with_thesis(x.pooled.all.accuracy, thesis_table_accuracy(&r.spec, c)));
                s.push_str(&format!(" {v} |"));
            }
            s.push('\n');
        }
    }

    s.push_str("\n### Every cell\n\n| network | training labels | labels right | train acc. | held-out acc. (folds) | edit | F1@10 | F1@25 | F1@50 |\n|---|---|---:|---:|---:|---:|---:|---:|---:|\n");
    for r in results {
        for c in &r.conditions {
            let folds: Vec<String> = c.fold_accuracy.iter().map(|a| format!("{a:.1}")).collect();
            let f1 = |k: usize| c.pooled.all.f1.get(k).copied().unwrap_or(0.0);
            s.push_str(&format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} ({}) | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                r.spec.name,
                c.name,
                c.label_accuracy,
                c.train_accuracy,
                c.pooled.all.accuracy,
                folds.join(", "),
                c.pooled.all.edit,
                f1(0),
                f1(1),
                f1(2)
            ));
        }
    }
    s
}

fn cell<'a>(r: &'a ArchResult, c: &Condition) -> Option<&'a ConditionResult> {
    r.conditions.iter().find(|x| x.condition == *c)
}

/// `1234567` → `1,234,567`.
fn group(n: usize) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, ch) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

/// Held-out accuracy against random label noise per network (thesis Fig. 7.16), when the
/// comparison ran random-noise conditions; the clean condition is the 0 % point.
pub fn noise_plot(results: &[ArchResult]) -> Option<crate::labels::plot::Canvas> {
    use crate::labels::plot::{line_chart, Series};
    const COLOURS: [[u8; 3]; 8] = [[214, 39, 40], [31, 119, 180], [44, 160, 44], [255, 127, 14], [148, 103, 189], [140, 86, 75], [23, 190, 207], [127, 127, 127]];
    let series: Vec<Series> = results
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut points: Vec<(f64, f64)> = r
                .conditions
                .iter()
                .filter_map(|c| match c.condition {
                    Condition::Clean => Some((0.0, c.pooled.all.accuracy)),
                    Condition::Corrupted(Corruption::Random { percent }) => Some((percent, c.pooled.all.accuracy)),
                    _ => None,
                })
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            Series { name: r.spec.name.clone(), colour: COLOURS[i % COLOURS.len()], points }
        })
        .collect();
    if series.iter().all(|s| s.points.len() < 2) {
        return None;
    }
    Some(line_chart("Held-out accuracy vs. random noise in the training labels", "noise in training labels (%)", "accuracy (%)", (0.0, 100.0, 10.0), (0.0, 100.0, 10.0), &series))
}

fn default_clean_source() -> String {
    crate::labels::contact::SOURCE.to_string()
}
fn default_label_map() -> String {
    crate::labels::vocab::DEFAULT_MAP.to_string()
}
fn default_architectures() -> Vec<String> {
    vec!["dtfcn".to_string()]
}
fn default_recipes() -> Vec<String> {
    vec!["30fps+mirror+speed".to_string()]
}
fn default_true() -> bool {
    true
}
fn default_folds() -> usize {
    3
}
fn default_epochs() -> usize {
    30
}
fn default_batch() -> usize {
    8
}
fn default_seed() -> u64 {
    1
}

/// What an experiment runs: `motionlake experiment`'s flags (clap flattens it), and a pipeline's
/// `[experiment]` table (pipelines/README.md documents each key): one field, one default, for both.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSettings {
    /// The clean label source.
    #[arg(long, value_name = "SOURCE", default_value = crate::labels::contact::SOURCE)]
    #[serde(default = "default_clean_source")]
    pub labels: String,
    /// Classes (built-in map or TOML file).
    #[arg(long, value_name = "MAP", default_value = crate::labels::vocab::DEFAULT_MAP)]
    #[serde(default = "default_label_map")]
    pub label_map: String,
    /// Networks to compare, comma-separated (`motionlake train --help` describes each).
    #[arg(long = "arch", value_name = "ARCH", value_delimiter = ',', default_value = "dtfcn")]
    #[serde(default = "default_architectures")]
    pub architectures: Vec<String>,
    /// Run the clean baseline (`--no-clean` leaves it out).
    #[arg(long = "no-clean", action = clap::ArgAction::SetFalse, help = "Leave out the clean baseline")]
    #[serde(default = "default_true")]
    pub clean: bool,
    /// Random-noise levels in percent, comma-separated.
    #[arg(long, value_name = "P", value_delimiter = ',')]
    #[serde(default)]
    pub random: Vec<f64>,
    /// Boundary-noise half-widths n (windows of 2n + 1 frames), comma-separated.
    #[arg(long, value_name = "N", value_delimiter = ',')]
    #[serde(default)]
    pub boundary_noise: Vec<usize>,
    /// Masked-boundary half-widths n, comma-separated.
    #[arg(long, value_name = "N", value_delimiter = ',')]
    #[serde(default)]
    pub mask_boundaries: Vec<usize>,
    /// Folds (k-fold by take).
    #[arg(long, value_name = "K", default_value_t = default_folds())]
    #[serde(default = "default_folds")]
    pub folds: usize,
    /// Epochs per training run.
    #[arg(long, value_name = "N", default_value_t = default_epochs())]
    #[serde(default = "default_epochs")]
    pub epochs: usize,
    /// Takes per optimizer step.
    #[arg(long, value_name = "N", default_value_t = default_batch())]
    #[serde(default = "default_batch")]
    pub batch: usize,
    /// Seed of weights, shuffling and folds.
    #[arg(long, value_name = "N", default_value_t = default_seed())]
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Seed of the label noise.
    #[arg(long, value_name = "N", default_value_t = default_seed())]
    #[serde(default = "default_seed")]
    pub noise_seed: u64,
    /// Write comparison.md, comparison.json and accuracy-vs-noise.png into this folder
    /// (cross-dataset.md and cross-dataset.json with --split).
    #[arg(long, short, value_name = "DIR")]
    #[serde(default)]
    pub output: Option<std::path::PathBuf>,
    /// Run the cross-dataset protocol instead of the label-noise comparison: train on the takes
    /// whose path contains one of TRAIN's parts, test on TEST's (`permissive/>bandai1/`);
    /// repeatable.
    #[arg(long = "split", value_name = "TRAIN>TEST")]
    #[serde(default)]
    pub splits: Vec<String>,
    /// Cross-dataset recipes, comma-separated: `native` or `<R>fps`, then `+mirror`, `+reverse`
    /// (half the takes played backwards), `+still` (a quarter with the legs held still), `+speed`,
    /// `+noise` (e.g. `native,30fps,30fps+mirror+speed`).
    #[arg(long = "recipe", value_name = "RECIPE", value_delimiter = ',', default_value = "30fps+mirror+speed")]
    #[serde(default = "default_recipes")]
    pub recipes: Vec<String>,
    /// Cross-dataset label maps, comma-separated [default: --label-map].
    #[arg(long, value_name = "MAP", value_delimiter = ',')]
    #[serde(default)]
    pub label_maps: Vec<String>,
}

impl ExperimentSettings {
    /// The conditions in run order: clean, random levels, boundary noise, masked boundaries.
    pub fn conditions(&self) -> Vec<Condition> {
        let mut out = Vec::new();
        if self.clean {
            out.push(Condition::Clean);
        }
        out.extend(self.random.iter().map(|&percent| Condition::Corrupted(Corruption::Random { percent })));
        out.extend(self.boundary_noise.iter().map(|&n| Condition::Corrupted(Corruption::BoundaryNoise { n })));
        out.extend(self.mask_boundaries.iter().map(|&n| Condition::Corrupted(Corruption::MaskBoundaries { n })));
        out
    }

    /// True when this runs the cross-dataset protocol (splits given).
    pub fn is_cross_dataset(&self) -> bool {
        !self.splits.is_empty()
    }

    /// The label maps the cross-dataset protocol trains with.
    pub fn cross_label_maps(&self) -> Vec<String> {
        if self.label_maps.is_empty() {
            vec![self.label_map.clone()]
        } else {
            self.label_maps.clone()
        }
    }

    /// Checks values that need no lake: conditions, counts, architecture names.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.is_cross_dataset() {
            for s in &self.splits {
                Split::parse(s)?;
            }
            if self.recipes.is_empty() {
                return Err(ModelError::new("the cross-dataset protocol needs at least one recipe"));
            }
            for r in &self.recipes {
                Recipe::parse(r)?;
            }
            if !self.random.is_empty() || !self.boundary_noise.is_empty() || !self.mask_boundaries.is_empty() {
                return Err(ModelError::new("the cross-dataset protocol trains on the clean labels: leave out random, boundary_noise and mask_boundaries"));
            }
        }
        if self.conditions().is_empty() {
            return Err(ModelError::new("no condition to run: keep clean, or give random / boundary_noise / mask_boundaries"));
        }
        if self.random.iter().any(|p| !(0.0..=100.0).contains(p)) {
            return Err(ModelError::new(format!("random noise levels must be 0..=100 %, not {:?}", self.random)));
        }
        if self.folds < 2 || self.epochs == 0 || self.batch == 0 {
            return Err(ModelError::new(format!("folds must be at least 2 and epochs and batch at least 1 (got {}, {}, {})", self.folds, self.epochs, self.batch)));
        }
        if self.architectures.is_empty() {
            return Err(ModelError::new("no architecture to run"));
        }
        for a in &self.architectures {
            ArchSpec::parse(a, 224, 10)?;
        }
        Ok(())
    }
}

/// What ran, on which data, how: the comparison's first lines, ending in the command that
/// reproduces it.
pub fn preamble(lake: &Lake, s: &ExperimentSettings, command: &str) -> Result<String, ModelError> {
    let infos = crate::lake::read::image_infos(lake).map_err(|e| ModelError::new(e.to_string()))?;
    let conditions: Vec<String> = s.conditions().iter().map(|c| c.name()).collect();
    Ok(format!(
        "Networks {} trained on noisy copies of '{}' ({}), scored on the clean labels of held-out takes; \
         {}-fold by take, {} epochs, batch {}, seed {}, noise seed {}; conditions {}; {} takes with motion images.\n\n\
         Reproduce with:\n\n```\n{command}\n```",
        s.architectures.join(", "),
        s.labels,
        s.label_map,
        s.folds,
        s.epochs,
        s.batch,
        s.seed,
        s.noise_seed,
        conditions.join(", "),
        infos.len()
    ))
}

/// Runs an experiment from its settings (`motionlake experiment` and a pipeline's
/// `[experiment]`): every network under every condition, one `bar` step per epoch, and after
/// every cell a checkpoint of the results so far into `report` (JSON) and `settings.output`
/// (comparison.json, comparison.md, accuracy-vs-noise.png), each written atomically. `command`
/// is the line that reproduces it.
pub fn run_settings(lake: &Lake, settings: &ExperimentSettings, command: &str, report: Option<&std::path::Path>, bar: &indicatif::ProgressBar) -> Result<Vec<ArchResult>, ModelError> {
    let err = |e: &dyn std::fmt::Display| ModelError::new(e.to_string());
    settings.validate()?;
    let map = LabelMap::load(&settings.label_map).map_err(|e| err(&e))?;
    let clean = SourceRef::labels(settings.labels.clone());
    let infos = crate::lake::read::image_infos(lake).map_err(|e| err(&e))?;
    let height = infos.values().next().map(|i| i.height).ok_or_else(|| ModelError::new("the lake has no motion images: index with images on"))?;
    let specs: Vec<ArchSpec> = settings.architectures.iter().map(|a| ArchSpec::parse(a, height, map.classes.len())).collect::<Result<_, _>>()?;
    let conditions = settings.conditions();
    let options = TrainOptions { epochs: settings.epochs, batch: settings.batch, seed: settings.seed, eval_every: settings.epochs, ..TrainOptions::default() };
    bar.set_length((conditions.len() * specs.len() * settings.folds * settings.epochs) as u64);
    create_output(settings)?;
    let head = preamble(lake, settings, command)?;
    let write = |results: &[ArchResult]| -> Result<(), ModelError> {
        checkpoint(settings, command, report, "comparison", results, &comparison_markdown(results, &head))?;
        if let (Some(dir), Some(plot)) = (&settings.output, noise_plot(results)) {
            write_file(&dir.join("accuracy-vs-noise.png"), &plot.png_bytes().map_err(|e| err(&e))?)?;
        }
        Ok(())
    };
    let results = compare(
        lake,
        &clean,
        &conditions,
        &map,
        &specs,
        &options,
        settings.folds,
        settings.noise_seed,
        |arch, condition, fold, epoch| {
            bar.set_message(format!("{arch} {condition} fold {}/{} epoch {epoch}", fold + 1, settings.folds));
            bar.inc(1);
        },
        write,
    )?;
    bar.finish_and_clear();
    Ok(results)
}

/// Runs the cross-dataset protocol from its settings ([`ExperimentSettings::is_cross_dataset`]),
/// one `bar` step per epoch, checkpointing cross-dataset.json and cross-dataset.md into
/// `settings.output` (and the JSON into `report`) after every cell.
pub fn run_cross_settings(lake: &Lake, settings: &ExperimentSettings, command: &str, report: Option<&std::path::Path>, bar: &indicatif::ProgressBar) -> Result<Vec<CrossResult>, ModelError> {
    let err = |e: &dyn std::fmt::Display| ModelError::new(e.to_string());
    settings.validate()?;
    let maps: Vec<LabelMap> = settings.cross_label_maps().iter().map(|m| LabelMap::load(m).map_err(|e| err(&e))).collect::<Result<_, _>>()?;
    let clean = SourceRef::labels(settings.labels.clone());
    let splits: Vec<Split> = settings.splits.iter().map(|s| Split::parse(s)).collect::<Result<_, _>>()?;
    let recipes: Vec<Recipe> = settings.recipes.iter().map(|r| Recipe::parse(r)).collect::<Result<_, _>>()?;
    let specs: Vec<ArchSpec> = settings.architectures.iter().map(|a| ArchSpec::parse(a, 224, 10)).collect::<Result<_, _>>()?;
    let options = TrainOptions { epochs: settings.epochs, batch: settings.batch, seed: settings.seed, ..TrainOptions::default() };
    let cross = CrossSettings { labels: &clean, label_maps: &maps, networks: &specs, splits: &splits, recipes: &recipes, options: &options };
    bar.set_length((cross.cells() * settings.epochs) as u64);
    create_output(settings)?;
    let head = cross_preamble(settings, command);
    let write = |results: &[CrossResult]| checkpoint(settings, command, report, "cross-dataset", results, &crossdata::markdown(results, &head));
    let results = crossdata::run(
        lake,
        &cross,
        |cell, epoch| {
            bar.set_message(format!("{cell} epoch {epoch}"));
            bar.inc(1);
        },
        write,
    )?;
    bar.finish_and_clear();
    Ok(results)
}

/// Creates the experiment's output folder, if it has one.
fn create_output(settings: &ExperimentSettings) -> Result<(), ModelError> {
    match &settings.output {
        Some(dir) => std::fs::create_dir_all(dir).map_err(|e| ModelError::new(format!("creating {}: {e}", dir.display()))),
        None => Ok(()),
    }
}

/// Writes `bytes` to `path` atomically.
fn write_file(path: &std::path::Path, bytes: &[u8]) -> Result<(), ModelError> {
    crate::lake::write_atomic(path, bytes).map_err(|e| ModelError::new(format!("writing {}: {e}", path.display())))
}

/// One checkpoint of an experiment's results: the JSON (settings, command, results) into
/// `report`, and `<stem>.json` with `<stem>.md` (`markdown`) into the output folder, each
/// written atomically.
fn checkpoint<R: Serialize>(settings: &ExperimentSettings, command: &str, report: Option<&std::path::Path>, stem: &str, results: &[R], markdown: &str) -> Result<(), ModelError> {
    let json = serde_json::to_string_pretty(&serde_json::json!({ "settings": settings, "command": command, "results": results })).map_err(|e| ModelError::new(e.to_string()))?;
    if let Some(path) = report {
        write_file(path, json.as_bytes())?;
    }
    if let Some(dir) = &settings.output {
        write_file(&dir.join(format!("{stem}.json")), json.as_bytes())?;
        write_file(&dir.join(format!("{stem}.md")), markdown.as_bytes())?;
    }
    Ok(())
}

/// What the cross-dataset run was, ending in the command that reproduces it.
pub fn cross_preamble(s: &ExperimentSettings, command: &str) -> String {
    format!(
        "Networks {} trained on the clean labels '{}' of the training sources and scored on every take of the test sources, \
         in the takes' own frames; {} epochs, batch {}, seed {}; label maps {}; recipes {}.\n\nReproduce with:\n\n```\n{command}\n```",
        s.architectures.join(", "),
        s.labels,
        s.epochs,
        s.batch,
        s.seed,
        s.cross_label_maps().join(", "),
        s.recipes.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn architecture_names_parse() {
        let s = ArchSpec::parse("dtfcn-w1", 224, 10).unwrap();
        assert_eq!((s.architecture.kind, s.architecture.width, s.balance), (ArchKind::Dtfcn, 1, false));
        assert_eq!(s.architecture.parameter_count(), 225_290);
        assert_eq!(s.architecture.input_range, InputRange::Symmetric);
        let s = ArchSpec::parse("dtfcn-w1-bytes", 224, 10).unwrap();
        assert_eq!((s.architecture.width, s.architecture.input_range), (1, InputRange::Bytes));
        let s = ArchSpec::parse("ffn-balanced", 224, 10).unwrap();
        assert_eq!((s.architecture.kind, s.balance), (ArchKind::Ffn, true));
        assert_eq!(ArchSpec::parse("bilstm", 224, 10).unwrap().architecture.parameter_count(), 378_634);
        for bad in ["cnn", "edtcn-w3", "dtfcn-w2", "dtfcn-wx"] {
            assert!(ArchSpec::parse(bad, 224, 10).is_err(), "{bad}");
        }
    }

    #[test]
    fn thesis_figures_are_looked_up_by_network_and_condition() {
        let spec = |n: &str| ArchSpec::parse(n, 224, 10).unwrap();
        let random = |p: f64| Condition::Corrupted(Corruption::Random { percent: p });
        assert_eq!(thesis_table_accuracy(&spec("edtcn"), &Condition::Clean), Some(88.69));
        assert_eq!(thesis_table_accuracy(&spec("dilatedtcn"), &random(90.0)), Some(34.99));
        assert_eq!(thesis_table_accuracy(&spec("bilstm"), &Condition::Corrupted(Corruption::MaskBoundaries { n: 15 })), Some(76.71));
        assert_eq!(thesis_table_accuracy(&spec("dtfcn-bytes"), &Condition::Corrupted(Corruption::BoundaryNoise { n: 10 })), Some(89.03));
        assert_eq!(thesis_table_accuracy(&spec("dtfcn"), &Condition::Clean), None, "the thesis' DT-FCN read bytes");
        assert_eq!(thesis_table_accuracy(&spec("dtfcn-w1"), &Condition::Clean), None);
        assert_eq!(thesis_table_accuracy(&spec("ffn"), &Condition::Clean), None);
        assert_eq!(thesis_table_accuracy(&spec("edtcn"), &random(35.0)), None);
    }

    #[test]
    fn settings_are_checked() {
        let toml = "architectures = [\"dtfcn\", \"bilstm\"]\nrandom = [40]\nmask_boundaries = [5]\n";
        let s: ExperimentSettings = toml::from_str(toml).unwrap();
        s.validate().unwrap();
        assert_eq!(s.conditions().iter().map(Condition::name).collect::<Vec<_>>(), ["clean", "random-40", "masked-11"]);
        assert!(toml::from_str::<ExperimentSettings>("epochs = 3\nwidth = 3\n").is_err());
        let none = ExperimentSettings { clean: false, ..s.clone() };
        assert!(ExperimentSettings { random: vec![], mask_boundaries: vec![], ..none }.validate().is_err());
        assert!(ExperimentSettings { random: vec![120.0], ..s.clone() }.validate().is_err());
        assert!(ExperimentSettings { architectures: vec!["lstm".into()], ..s }.validate().is_err());
    }
}
