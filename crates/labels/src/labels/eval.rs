//! Comparing two label sources: frame accuracy, segmental edit score, F1@k, per-class precision
//! and recall, and the confusion matrix.
//!
//! Input: a *reference* and a *candidate* source ([`SourceRef`]: any table with the label
//! columns) and a [`LabelMap`]. Both are mapped to the map's classes frame by frame. Frames the
//! reference leaves unlabelled or maps to `ignore` are not scored at all (and are masked out of
//! the candidate too); a candidate frame that is unlabelled or `ignore` where the reference has a
//! class counts as wrong (the confusion matrix's `unlabelled` column). Takes are those both
//! sources label (optionally restricted to a given set).
//!
//! Definitions, as in MS-TCN's `eval.py` (Farha & Gall 2019), on these per-frame classes:
//!
//! - **Frame accuracy** = correct frames / scored frames, over all takes, in %.
//! - **Segments** of a take are maximal runs of one class (unscored frames split runs). For the
//!   "without none" variants the `none` class is the background: its runs are not segments, and
//!   frame accuracy counts only frames whose reference class is not `none`.
//! - **Edit score** per take = (1 − Levenshtein(candidate segment classes, reference segment
//!   classes) / max(#candidate, #reference segments)) × 100 (100 when both have none); the
//!   reported value is the mean over takes.
//! - **F1@τ** (τ = 0.10, 0.25, 0.50): each candidate segment, in order, is matched to the
//!   reference segment of the same class with the highest IoU = |∩| / (max end − min start); it is
//!   a true positive when IoU ≥ τ and that reference segment is not matched yet, else a false
//!   positive; unmatched reference segments are false negatives. TP/FP/FN are summed over all
//!   takes, then precision = TP/(TP+FP), recall = TP/(TP+FN), F1 = 2PR/(P+R) × 100.
//! - **Per-class precision / recall** (frames): precision_c = frames where both say c / frames
//!   the candidate says c; recall_c = frames where both say c / frames the reference says c.
//! - **Confusion matrix**: `counts[r][c]` = scored frames with reference class r and candidate
//!   class c; column `n` = candidate unlabelled.

use std::collections::{BTreeMap, HashMap, HashSet};

use serde::Serialize;

use super::table::{self, SourceRef};
use super::vocab::{LabelMap, Target, NONE};
use super::{primitive_per_frame, LabelError, Segment};
use crate::lake::{read, Lake};

/// IoU thresholds of the F1 scores.
pub const F1_THRESHOLDS: [f64; 3] = [0.10, 0.25, 0.50];

/// A class per frame for one take; `None` = not scored (reference) or unlabelled (candidate).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TakeFrames {
    /// The take.
    pub sequence_id: String,
    /// Reference class per frame.
    pub reference: Vec<Option<usize>>,
    /// Candidate class per frame (same length).
    pub candidate: Vec<Option<usize>>,
}

/// One class run: class and `[start, end)`.
pub type ClassSegment = (usize, usize, usize);

/// Maximal runs of equal classes, skipping `None` frames and the `background` class.
pub fn class_segments(frames: &[Option<usize>], background: Option<usize>) -> Vec<ClassSegment> {
    let mut out: Vec<ClassSegment> = Vec::new();
    let mut open: Option<(usize, usize)> = None;
    for (f, c) in frames.iter().enumerate() {
        let c = c.filter(|c| Some(*c) != background);
        match (open, c) {
            (Some((oc, _)), Some(c)) if oc == c => {}
            _ => {
                if let Some((oc, s)) = open.take() {
                    out.push((oc, s, f));
                }
                if let Some(c) = c {
                    open = Some((c, f));
                }
            }
        }
    }
    if let Some((oc, s)) = open {
        out.push((oc, s, frames.len()));
    }
    out
}

/// Levenshtein distance between two class sequences.
pub fn levenshtein(a: &[usize], b: &[usize]) -> usize {
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for (i, x) in a.iter().enumerate() {
        cur[0] = i + 1;
        for (j, y) in b.iter().enumerate() {
            cur[j + 1] = (prev[j + 1] + 1).min(cur[j] + 1).min(prev[j] + usize::from(x != y));
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// Edit score of one take, 0..=100.
pub fn edit_score(candidate: &[ClassSegment], reference: &[ClassSegment]) -> f64 {
    let c: Vec<usize> = candidate.iter().map(|s| s.0).collect();
    let r: Vec<usize> = reference.iter().map(|s| s.0).collect();
    let longest = c.len().max(r.len());
    if longest == 0 {
        return 100.0;
    }
    (1.0 - levenshtein(&c, &r) as f64 / longest as f64) * 100.0
}

/// (TP, FP, FN) of one take at IoU threshold `tau`.
pub fn f1_counts(candidate: &[ClassSegment], reference: &[ClassSegment], tau: f64) -> (u64, u64, u64) {
    let mut hit = vec![false; reference.len()];
    let (mut tp, mut fp) = (0, 0);
    for &(c, s, e) in candidate {
        let best = reference
            .iter()
            .enumerate()
            .filter(|(_, r)| r.0 == c)
            .map(|(i, &(_, rs, re))| {
                let inter = e.min(re) as f64 - s.max(rs) as f64;
                let union = e.max(re) as f64 - s.min(rs) as f64;
                (i, inter / union)
            })
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, iou)) if iou >= tau && !hit[i] => {
                tp += 1;
                hit[i] = true;
            }
            _ => fp += 1,
        }
    }
    let fn_ = hit.iter().filter(|h| !**h).count() as u64;
    (tp, fp, fn_)
}

/// F1 from summed counts, 0..=100.
pub fn f1_from_counts(tp: u64, fp: u64, fn_: u64) -> f64 {
    let p = if tp + fp > 0 { tp as f64 / (tp + fp) as f64 } else { 0.0 };
    let r = if tp + fn_ > 0 { tp as f64 / (tp + fn_) as f64 } else { 0.0 };
    if p + r > 0.0 {
        200.0 * p * r / (p + r)
    } else {
        0.0
    }
}

/// Frame and segment metrics with one choice of background.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentalMetrics {
    /// Frame accuracy, %.
    pub accuracy: f64,
    /// Frames scored.
    pub frames: u64,
    /// Mean edit score over takes.
    pub edit: f64,
    /// F1 at each IoU threshold of [`F1_THRESHOLDS`], %.
    pub f1: Vec<f64>,
    /// (TP, FP, FN) per threshold, summed over takes.
    pub f1_counts: Vec<(u64, u64, u64)>,
    /// Reference segments.
    pub reference_segments: u64,
    /// Candidate segments.
    pub candidate_segments: u64,
}

/// Frame precision and recall of one class.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassMetrics {
    /// Class name.
    pub class: String,
    /// %, `None` when the candidate never says this class.
    pub precision: Option<f64>,
    /// %, `None` when the reference never says this class.
    pub recall: Option<f64>,
    /// Harmonic mean of the two, %, when both exist.
    pub f1: Option<f64>,
    /// Frames the reference gives this class.
    pub reference_frames: u64,
    /// Scored frames the candidate gives this class.
    pub candidate_frames: u64,
}

/// Every metric for one comparison.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Class names (the map's).
    pub classes: Vec<String>,
    /// Takes compared.
    pub takes: usize,
    /// All classes are segments.
    pub all: SegmentalMetrics,
    /// `none` is background; `None` when the map has no `none` class.
    pub without_none: Option<SegmentalMetrics>,
    /// Per class.
    pub per_class: Vec<ClassMetrics>,
    /// `confusion[r][c]`, c = classes.len() is "candidate unlabelled".
    pub confusion: Vec<Vec<u64>>,
}

fn segmental(takes: &[TakeFrames], background: Option<usize>) -> SegmentalMetrics {
    let mut correct = 0u64;
    let mut frames = 0u64;
    let mut edits = Vec::new();
    let mut counts = vec![(0u64, 0u64, 0u64); F1_THRESHOLDS.len()];
    let (mut rs, mut cs) = (0u64, 0u64);
    for t in takes {
        // Unscored reference frames are masked out of the candidate as well.
        let cand: Vec<Option<usize>> = t.reference.iter().zip(&t.candidate).map(|(r, c)| r.and(*c)).collect();
        for (r, c) in t.reference.iter().zip(&cand) {
            if let Some(r) = r {
                if Some(*r) != background {
                    frames += 1;
                    correct += u64::from(Some(*r) == *c);
                }
            }
        }
        let rseg = class_segments(&t.reference, background);
        let cseg = class_segments(&cand, background);
        rs += rseg.len() as u64;
        cs += cseg.len() as u64;
        edits.push(edit_score(&cseg, &rseg));
        for (k, tau) in F1_THRESHOLDS.iter().enumerate() {
            let (tp, fp, fn_) = f1_counts(&cseg, &rseg, *tau);
            counts[k].0 += tp;
            counts[k].1 += fp;
            counts[k].2 += fn_;
        }
    }
    SegmentalMetrics {
        accuracy: if frames > 0 { 100.0 * correct as f64 / frames as f64 } else { 0.0 },
        frames,
        edit: if edits.is_empty() { 0.0 } else { edits.iter().sum::<f64>() / edits.len() as f64 },
        f1: counts.iter().map(|&(tp, fp, fn_)| f1_from_counts(tp, fp, fn_)).collect(),
        f1_counts: counts,
        reference_segments: rs,
        candidate_segments: cs,
    }
}

/// Computes every metric over takes already mapped to classes (`classes` names them; a class
/// called `none` is the background of the "without none" variant).
pub fn evaluate(takes: &[TakeFrames], classes: &[String]) -> Metrics {
    let n = classes.len();
    let mut confusion = vec![vec![0u64; n + 1]; n];
    for t in takes {
        for (r, c) in t.reference.iter().zip(&t.candidate) {
            if let Some(r) = r.filter(|&r| r < n) {
                confusion[r][c.filter(|&c| c < n).unwrap_or(n)] += 1;
            }
        }
    }
    let per_class = (0..n)
        .map(|k| {
            let tp = confusion[k][k];
            let reference_frames: u64 = confusion[k].iter().sum();
            let candidate_frames: u64 = confusion.iter().map(|row| row[k]).sum();
            let precision = (candidate_frames > 0).then(|| 100.0 * tp as f64 / candidate_frames as f64);
            let recall = (reference_frames > 0).then(|| 100.0 * tp as f64 / reference_frames as f64);
            let f1 = match (precision, recall) {
                (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
                (Some(_), Some(_)) => Some(0.0),
                _ => None,
            };
            ClassMetrics { class: classes[k].clone(), precision, recall, f1, reference_frames, candidate_frames }
        })
        .collect();
    let none = classes.iter().position(|c| c == NONE);
    Metrics {
        classes: classes.to_vec(),
        takes: takes.len(),
        all: segmental(takes, None),
        without_none: none.map(|b| segmental(takes, Some(b))),
        per_class,
        confusion,
    }
}

/// Per-frame classes of segments under a map (`None`: unlabelled, ignored, or unknown).
pub fn classes_per_frame(segments: &[Segment], frames: usize, map: &LabelMap) -> Vec<Option<usize>> {
    primitive_per_frame(segments, frames)
        .into_iter()
        .map(|p| match p.and_then(|p| map.map(p)) {
            Some(Target::Class(c)) => Some(c),
            _ => None,
        })
        .collect()
}

/// How one take scores: where a lake's failures are (a kind of motion, a rig, a performer).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TakeScore {
    /// The take.
    pub sequence_id: String,
    /// Its file and clip (`source_path clip`), where the lake was read ([`Comparison::report`]).
    pub source: Option<String>,
    /// Frames scored.
    pub frames: u64,
    /// Frame accuracy, %.
    pub accuracy: f64,
    /// Segmental edit score.
    pub edit: f64,
    /// F1 at each of [`F1_THRESHOLDS`], all classes.
    pub f1: Vec<f64>,
}

/// Each take's scores, worst frame accuracy first (ties by id).
pub fn per_take(takes: &[TakeFrames]) -> Vec<TakeScore> {
    let mut scores: Vec<TakeScore> = takes
        .iter()
        .map(|t| {
            let m = segmental(std::slice::from_ref(t), None);
            TakeScore { sequence_id: t.sequence_id.clone(), source: None, frames: m.frames, accuracy: m.accuracy, edit: m.edit, f1: m.f1 }
        })
        .collect();
    scores.sort_by(|a, b| a.accuracy.total_cmp(&b.accuracy).then_with(|| a.sequence_id.cmp(&b.sequence_id)));
    scores
}

/// A comparison of two sources in a lake.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The reference source.
    pub reference: String,
    /// The candidate source.
    pub candidate: String,
    /// The label map.
    pub label_map: String,
    /// Takes labelled only by the reference (not compared).
    pub only_in_reference: Vec<String>,
    /// Takes labelled only by the candidate (not compared).
    pub only_in_candidate: Vec<String>,
    /// Primitives found in either source that the map does not know (treated as unlabelled),
    /// with frame counts.
    pub unknown_primitives: BTreeMap<String, u64>,
    /// The metrics.
    pub metrics: Metrics,
    /// Each take's scores, worst first ([`per_take`]).
    pub per_take: Vec<TakeScore>,
}

/// Two sources of one lake and its takes, read once: what [`Comparison::report`] and
/// [`Comparison::groups`] score.
#[derive(Debug, Clone)]
pub struct Comparison {
    reference: (SourceRef, BTreeMap<String, Vec<Segment>>),
    candidate: (SourceRef, BTreeMap<String, Vec<Segment>>),
    sequences: Vec<read::SequenceInfo>,
}

impl Comparison {
    /// Reads both sources and the lake's takes.
    pub fn read(lake: &Lake, reference: &SourceRef, candidate: &SourceRef) -> Result<Comparison, LabelError> {
        Ok(Comparison { reference: table::read_source_named(lake, reference)?, candidate: table::read_source_named(lake, candidate)?, sequences: read::sequences(lake)? })
    }

    fn sides(&self) -> (Labelled<'_>, Labelled<'_>) {
        (Labelled { name: &self.reference.0, by_take: &self.reference.1 }, Labelled { name: &self.candidate.0, by_take: &self.candidate.1 })
    }

    fn frame_counts(&self) -> BTreeMap<String, usize> {
        self.sequences.iter().map(|s| (s.sequence_id.clone(), s.frame_count)).collect()
    }

    /// Compares the candidate with the reference over the takes both label (and in `only`, if
    /// given); each take's score names its file.
    pub fn report(&self, map: &LabelMap, only: Option<&HashSet<String>>) -> Result<Report, LabelError> {
        let (r, c) = self.sides();
        let mut report = evaluate_segments(r, c, &self.frame_counts(), map, only)?;
        let names: HashMap<&str, String> = self.sequences.iter().map(|s| (s.sequence_id.as_str(), s.display_name())).collect();
        for t in &mut report.per_take {
            t.source = names.get(t.sequence_id.as_str()).cloned();
        }
        Ok(report)
    }

    /// [`Comparison::report`] per group of takes: the first capture group of the regular
    /// expression `pattern` (else its whole match) on a take's name
    /// ([`read::SequenceInfo::display_name`]) names its group. Takes the pattern does not match
    /// are in no group; groups come sorted by name. Where a model fails by kind of motion, rig or
    /// performer shows here (`dataset-1_([a-z-]+)_` groups Bandai Namco's takes by content).
    pub fn groups(&self, map: &LabelMap, only: Option<&HashSet<String>>, pattern: &str) -> Result<Vec<GroupScore>, LabelError> {
        let pattern = regex::Regex::new(pattern).map_err(|e| LabelError::Invalid(format!("group pattern: {e}")))?;
        let mut groups: BTreeMap<String, HashSet<String>> = BTreeMap::new();
        for s in self.sequences.iter().filter(|s| only.is_none_or(|o| o.contains(&s.sequence_id))) {
            let name = s.display_name();
            let Some(caps) = pattern.captures(&name) else { continue };
            let Some(group) = caps.get(1).or_else(|| caps.get(0)) else { continue };
            groups.entry(group.as_str().to_string()).or_default().insert(s.sequence_id.clone());
        }
        let (r, c) = self.sides();
        let frame_counts = self.frame_counts();
        let mut scores = Vec::new();
        for (group, ids) in groups {
            // A group whose takes neither source labels has nothing to score.
            if !ids.iter().any(|id| r.by_take.contains_key(id) && c.by_take.contains_key(id)) {
                continue;
            }
            let report = evaluate_segments(r, c, &frame_counts, map, Some(&ids))?;
            scores.push(GroupScore { group, metrics: report.metrics });
        }
        if scores.is_empty() {
            return Err(LabelError::Invalid(format!("the pattern '{pattern}' puts no take that both sources label in a group")));
        }
        Ok(scores)
    }
}

/// Compares `candidate` with `reference` over the takes both label (and in `only`, if given):
/// [`Comparison::read`], then [`Comparison::report`].
pub fn evaluate_sources(
    lake: &Lake,
    reference: &SourceRef,
    candidate: &SourceRef,
    map: &LabelMap,
    only: Option<&HashSet<String>>,
) -> Result<Report, LabelError> {
    Comparison::read(lake, reference, candidate)?.report(map, only)
}

/// One group of takes of [`Comparison::groups`] and how it scores.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroupScore {
    /// The group's name: what the pattern captured.
    pub group: String,
    /// Every metric over the group's takes.
    pub metrics: Metrics,
}

/// [`Comparison::read`], then [`Comparison::groups`].
pub fn evaluate_groups(
    lake: &Lake,
    reference: &SourceRef,
    candidate: &SourceRef,
    map: &LabelMap,
    only: Option<&HashSet<String>>,
    pattern: &str,
) -> Result<Vec<GroupScore>, LabelError> {
    Comparison::read(lake, reference, candidate)?.groups(map, only, pattern)
}

/// The groups of [`Comparison::groups`] as one markdown table, a row per group.
pub fn groups_markdown(groups: &[GroupScore]) -> String {
    let rows = groups.iter().map(|g| {
        let m = &g.metrics;
        (vec![g.group.clone(), m.takes.to_string(), m.all.frames.to_string()], m.all.accuracy, m.all.edit, m.all.f1.as_slice())
    });
    scores_table(&["group", "takes", "frames"], rows)
}

/// A markdown table of scores: the `first` columns, then frame accuracy, edit and each F1.
fn scores_table<'a>(first: &[&str], rows: impl Iterator<Item = (Vec<String>, f64, f64, &'a [f64])>) -> String {
    let f1: Vec<String> = F1_THRESHOLDS.iter().map(|t| format!("F1@{}", (t * 100.0).round())).collect();
    let mut s = format!("| {} | frame acc. | edit | {} |\n|---|{}\n", first.join(" | "), f1.join(" | "), "---:|".repeat(first.len() + 1 + f1.len()));
    for (cells, accuracy, edit, f1) in rows {
        let f1: Vec<String> = f1.iter().map(|f| format!("{f:.1}")).collect();
        s.push_str(&format!("| {} | {accuracy:.1} | {edit:.1} | {} |\n", cells.join(" | "), f1.join(" | ")));
    }
    s
}

/// One side of a comparison: a source's name and its segments by take.
#[derive(Debug, Clone, Copy)]
pub struct Labelled<'a> {
    /// The source, as [`Report`] names it.
    pub name: &'a SourceRef,
    /// Its segments by sequence id.
    pub by_take: &'a BTreeMap<String, Vec<Segment>>,
}

/// [`evaluate_sources`] over segments already read: `frame_counts` gives each take's length.
pub fn evaluate_segments(
    reference: Labelled,
    candidate: Labelled,
    frame_counts: &BTreeMap<String, usize>,
    map: &LabelMap,
    only: Option<&HashSet<String>>,
) -> Result<Report, LabelError> {
    let (refs, cands, sequences) = (reference.by_take, candidate.by_take, frame_counts);
    let (reference, candidate) = (reference.name, candidate.name);
    let wanted = |id: &String| only.is_none_or(|o| o.contains(id));
    let only_in_reference = refs.keys().filter(|k| wanted(k) && !cands.contains_key(*k)).cloned().collect();
    let only_in_candidate = cands.keys().filter(|k| wanted(k) && !refs.contains_key(*k)).cloned().collect();
    let mut unknown: BTreeMap<String, u64> = BTreeMap::new();
    let mut takes = Vec::new();
    for (id, rsegs) in refs.iter().filter(|(k, _)| wanted(k)) {
        let Some(csegs) = cands.get(id) else { continue };
        let frames = sequences
            .get(id)
            .copied()
            .unwrap_or(0)
            .max(rsegs.iter().chain(csegs).map(|s| s.end).max().unwrap_or(0));
        for s in rsegs.iter().chain(csegs) {
            if !map.knows(&s.primitive) {
                *unknown.entry(s.primitive.clone()).or_default() += s.len() as u64;
            }
        }
        takes.push(TakeFrames {
            sequence_id: id.clone(),
            reference: classes_per_frame(rsegs, frames, map),
            candidate: classes_per_frame(csegs, frames, map),
        });
    }
    if takes.is_empty() {
        return Err(LabelError::Invalid(format!("'{reference}' and '{candidate}' label no take in common; nothing to compare")));
    }
    Ok(Report {
        reference: reference.to_string(),
        candidate: candidate.to_string(),
        label_map: map.name.clone(),
        only_in_reference,
        only_in_candidate,
        unknown_primitives: unknown,
        metrics: evaluate(&takes, &map.classes),
        per_take: per_take(&takes),
    })
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_string(), |v| format!("{v:.1}"))
}

impl Report {
    /// The report as markdown tables (summary, per class, confusion matrix).
    pub fn markdown(&self) -> String {
        let m = &self.metrics;
        let mut s = String::new();
        s.push_str(&format!(
            "## `{}` (candidate) vs `{}` (reference), label map `{}`\n\n",
            self.candidate, self.reference, self.label_map
        ));
        s.push_str(&format!("{} takes compared, {} frames scored", m.takes, m.all.frames));
        if !self.only_in_reference.is_empty() || !self.only_in_candidate.is_empty() {
            s.push_str(&format!(
                "; not compared: {} takes only in the reference, {} only in the candidate",
                self.only_in_reference.len(),
                self.only_in_candidate.len()
            ));
        }
        s.push_str(".\n");
        if !self.unknown_primitives.is_empty() {
            let list: Vec<String> = self.unknown_primitives.iter().map(|(p, n)| format!("{p} ({n} frames)")).collect();
            s.push_str(&format!("Primitives the map does not know, treated as unlabelled: {}.\n", list.join(", ")));
        }
        s.push('\n');
        let head: Vec<String> = F1_THRESHOLDS.iter().map(|t| format!("F1@{}", (t * 100.0).round())).collect();
        s.push_str(&format!("| | frame acc. | edit | {} | segments ref / cand |\n", head.join(" | ")));
        s.push_str(&format!("|---|---:|---:|{}---:|\n", "---:|".repeat(head.len())));
        let mut row = |name: &str, v: &SegmentalMetrics| {
            let f1: Vec<String> = v.f1.iter().map(|f| format!("{f:.1}")).collect();
            s.push_str(&format!(
                "| {name} | {:.1} | {:.1} | {} | {} / {} |\n",
                v.accuracy,
                v.edit,
                f1.join(" | "),
                v.reference_segments,
                v.candidate_segments
            ));
        };
        row("all classes", &m.all);
        if let Some(w) = &m.without_none {
            row("without none", w);
        }
        s.push_str("\n| class | precision | recall | F1 | reference frames | candidate frames |\n|---|---:|---:|---:|---:|---:|\n");
        for c in &m.per_class {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                c.class,
                pct(c.precision),
                pct(c.recall),
                pct(c.f1),
                c.reference_frames,
                c.candidate_frames
            ));
        }
        s.push_str("\nConfusion matrix (frames; rows = reference, columns = candidate):\n\n| reference \\ candidate |");
        for c in &m.classes {
            s.push_str(&format!(" {c} |"));
        }
        s.push_str(" unlabelled |\n|---|");
        s.push_str(&"---:|".repeat(m.classes.len() + 1));
        s.push('\n');
        for (r, counts) in m.confusion.iter().enumerate() {
            s.push_str(&format!("| {} |", m.classes[r]));
            for v in counts {
                s.push_str(&format!(" {v} |"));
            }
            s.push('\n');
        }
        s
    }
}

impl Report {
    /// The per-take table as markdown, worst first: at most `limit` rows, each take named by its
    /// source where known, else by its id.
    pub fn per_take_markdown(&self, limit: usize) -> String {
        let rows = self.per_take.iter().take(limit).map(|t| {
            let name = t.source.clone().unwrap_or_else(|| t.sequence_id.clone());
            (vec![name, t.frames.to_string()], t.accuracy, t.edit, t.f1.as_slice())
        });
        let mut s = scores_table(&["take", "frames"], rows);
        if self.per_take.len() > limit {
            s.push_str(&format!("\n({} more, none worse, not shown)\n", self.per_take.len() - limit));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(spec: &[(usize, usize)]) -> Vec<Option<usize>> {
        spec.iter().flat_map(|&(c, n)| std::iter::repeat_n(Some(c), n)).collect()
    }

    #[test]
    fn levenshtein_known_cases() {
        assert_eq!(levenshtein(&[0, 1, 2], &[0, 1, 2]), 0);
        assert_eq!(levenshtein(&[0, 1, 2], &[0, 2]), 1);
        assert_eq!(levenshtein(&[], &[1, 1]), 2);
        assert_eq!(levenshtein(&[1, 2, 3, 4], &[2, 1, 4, 3]), 3);
    }

    #[test]
    fn perfect_prediction_scores_100_everywhere() {
        let r = frames(&[(0, 10), (1, 20), (2, 20), (0, 10)]);
        let m = evaluate(&[TakeFrames { sequence_id: "t".into(), reference: r.clone(), candidate: r }], &["none".into(), "a".into(), "b".into()]);
        assert_eq!(m.all.accuracy, 100.0);
        assert_eq!(m.all.edit, 100.0);
        assert_eq!(m.all.f1, vec![100.0, 100.0, 100.0]);
        let w = m.without_none.unwrap();
        assert_eq!((w.reference_segments, w.frames), (2, 40));
        assert_eq!(w.f1, vec![100.0, 100.0, 100.0]);
    }

    #[test]
    fn hand_computed_case() {
        // Reference: none×4 a×4 b×4 (segments none, a, b).
        // Candidate: none×2 a×6 b×2 a×2 (segments none, a, b, a).
        let reference = frames(&[(0, 4), (1, 4), (2, 4)]);
        let candidate = frames(&[(0, 2), (1, 6), (2, 2), (1, 2)]);
        let classes = vec!["none".to_string(), "a".to_string(), "b".to_string()];
        let m = evaluate(&[TakeFrames { sequence_id: "t".into(), reference, candidate }], &classes);
        // Correct frames: 2 (none) + 4 (a) + 2 (b) = 8 of 12.
        assert!((m.all.accuracy - 200.0 / 3.0).abs() < 1e-9);
        // Edit: [none,a,b,a] vs [none,a,b] → 1 insertion, max len 4 → 75.
        assert!((m.all.edit - 75.0).abs() < 1e-9);
        // IoUs: none [0,2) vs [0,4) = 0.5; a [2,8) vs [4,8) = 4/6; b [8,10) vs [8,12) = 0.5;
        // a [10,12) vs [4,8) = -2/8 → FP. At τ ≤ 0.5: TP 3, FP 1, FN 0 → P .75 R 1 → F1 = 85.714…
        for f in &m.all.f1 {
            assert!((f - 600.0 / 7.0).abs() < 1e-9, "{f}");
        }
        assert_eq!(m.all.f1_counts[2], (3, 1, 0));
        // Without none: reference [a, b], candidate [a, b, a]; frames 8, correct 4 + 2 = 6.
        let w = m.without_none.unwrap();
        assert_eq!(w.frames, 8);
        assert!((w.accuracy - 75.0).abs() < 1e-9);
        assert!((w.edit - 100.0 * (1.0 - 1.0 / 3.0)).abs() < 1e-9);
        assert_eq!(w.f1_counts[0], (2, 1, 0));
        // Per class: a: candidate 8 frames, 4 right → P 50; reference 4 → R 100.
        let a = &m.per_class[1];
        assert_eq!((a.precision, a.recall), (Some(50.0), Some(100.0)));
        assert_eq!(m.confusion[0], vec![2, 2, 0, 0]);
        assert_eq!(m.confusion[2], vec![0, 2, 2, 0]);
    }

    #[test]
    fn f1_thresholds_separate_and_hits_are_used_once() {
        // One reference segment [0,10); candidate [0,3) and [3,10): IoU 0.3 and 0.7.
        let r = vec![(1, 0, 10)];
        let c = vec![(1, 0, 3), (1, 3, 10)];
        assert_eq!(f1_counts(&c, &r, 0.10), (1, 1, 0)); // the first takes the hit, the second is FP
        assert_eq!(f1_counts(&c, &r, 0.50), (1, 1, 0)); // first fails (0.3), second hits (0.7)
        assert_eq!(f1_counts(&c, &r, 0.75), (0, 2, 1));
        assert!((f1_from_counts(1, 1, 0) - 200.0 / 3.0).abs() < 1e-9);
    }

    #[test]
    fn unscored_and_unlabelled_frames() {
        // Reference frames 4..6 are ignored (None): not scored, and they split segments.
        let mut reference = frames(&[(1, 10)]);
        reference[4] = None;
        reference[5] = None;
        // Candidate leaves frames 8..10 unlabelled: wrong, and in the unlabelled column.
        let mut candidate = frames(&[(1, 10)]);
        candidate[8] = None;
        candidate[9] = None;
        let m = evaluate(&[TakeFrames { sequence_id: "t".into(), reference, candidate }], &["none".into(), "a".into()]);
        assert_eq!(m.all.frames, 8);
        assert!((m.all.accuracy - 75.0).abs() < 1e-9);
        assert_eq!(m.confusion[1], vec![0, 6, 2]);
        assert_eq!(m.all.reference_segments, 2);
        assert_eq!(m.all.candidate_segments, 2);
        // Candidate [6,8) vs reference [6,10): IoU 0.5.
        assert_eq!(m.all.f1_counts[2], (2, 0, 0));
    }

    #[test]
    fn edit_is_averaged_per_take() {
        let a = TakeFrames { sequence_id: "a".into(), reference: frames(&[(1, 5)]), candidate: frames(&[(1, 5)]) };
        let b = TakeFrames { sequence_id: "b".into(), reference: frames(&[(1, 5)]), candidate: frames(&[(2, 5)]) };
        let m = evaluate(&[a, b], &["none".into(), "x".into(), "y".into()]);
        assert!((m.all.edit - 50.0).abs() < 1e-9);
    }

    #[test]
    fn per_take_scores_are_each_takes_own_worst_first() {
        let good = TakeFrames { sequence_id: "good".into(), reference: frames(&[(1, 6), (2, 4)]), candidate: frames(&[(1, 6), (2, 4)]) };
        let half = TakeFrames { sequence_id: "half".into(), reference: frames(&[(1, 4), (2, 4)]), candidate: frames(&[(1, 8)]) };
        let mut scores = per_take(&[good.clone(), half.clone()]);
        assert_eq!(scores.iter().map(|t| t.sequence_id.as_str()).collect::<Vec<_>>(), ["half", "good"]);
        assert_eq!((scores[0].frames, scores[0].accuracy, scores[0].edit), (8, 50.0, 50.0));
        assert_eq!((scores[1].frames, scores[1].accuracy, scores[1].edit), (10, 100.0, 100.0));
        assert_eq!(scores[1].f1, [100.0, 100.0, 100.0]);
        // `half`: the one candidate segment overlaps the first reference segment by IoU 0.5.
        assert!(scores[0].f1.iter().all(|f| (f - 200.0 / 3.0).abs() < 1e-9), "{:?}", scores[0].f1);
        let report = Report {
            reference: "r".into(),
            candidate: "c".into(),
            label_map: "m".into(),
            only_in_reference: vec![],
            only_in_candidate: vec![],
            unknown_primitives: BTreeMap::new(),
            metrics: evaluate(&[good, half], &["none".into(), "x".into(), "y".into()]),
            per_take: {
                scores[0].source = Some("walks/half.bvh".into());
                scores
            },
        };
        let md = report.per_take_markdown(1);
        assert!(md.contains("| walks/half.bvh | 8 | 50.0 | 50.0 | 66.7 | 66.7 | 66.7 |"), "{md}");
        assert!(!md.contains("good |") && md.contains("(1 more, none worse, not shown)"), "{md}");
    }
}
