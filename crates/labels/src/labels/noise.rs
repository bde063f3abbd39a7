//! Noisy copies of a label source, for the robustness experiments of thesis §7.5.
//!
//! Input: one label source's segments and the takes' frame counts. Output: a new label source.
//! Three corruptions, each applied to labelled frames only (unlabelled frames stay unlabelled):
//!
//! - [`Corruption::Random`] `p`: round(p % × labelled frames) frames per take, chosen without
//!   replacement, get a label drawn uniformly from the label map's classes (possibly the true one,
//!   as in the thesis: 100 % noise over 10 classes leaves ~10 % correct).
//! - [`Corruption::BoundaryNoise`] `n`: every frame within a window of `w = 2n + 1` frames centred
//!   on a boundary gets a random label as above. A *boundary* is the first frame of a segment
//!   (other than frame 0), and the first unlabelled frame after a segment.
//! - [`Corruption::MaskBoundaries`] `n`: the same windows become the reserved primitive
//!   [`IGNORE`] (zero loss in training, not scored).
//!
//! A random class is written as its own name when the map knows it as a primitive, else as the
//! first primitive (alphabetically) the map sends to it.
//!
//! Reproducible: each take's generator is seeded with BLAKE3(seed, sequence id), so a take's noise
//! depends only on the seed and the take, not on which other takes are in the lake.


use serde::Serialize;

use super::table::{self, LabelRow, SourceRef};
use super::vocab::{LabelMap, Target, IGNORE};
use super::{primitive_per_frame, segments_from_frames, LabelError, Segment};
use crate::lake::{read, Lake};
use motionlake_random::{take_rng, SplitMix64};

/// One way of corrupting labels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Corruption {
    /// Random labels at this percentage (0..=100) of labelled frames.
    Random {
        /// Percent of labelled frames.
        percent: f64,
    },
    /// Random labels in windows of 2n + 1 frames around boundaries.
    BoundaryNoise {
        /// Half-width n of the window.
        n: usize,
    },
    /// `ignore` in windows of 2n + 1 frames around boundaries.
    MaskBoundaries {
        /// Half-width n of the window.
        n: usize,
    },
}

/// Boundary frames of a take's segments (see the module doc).
pub fn boundaries(segments: &[Segment], frames: usize) -> Vec<usize> {
    let per_frame = primitive_per_frame(segments, frames);
    let mut out: Vec<usize> = segments.iter().map(|s| s.start).filter(|&s| s > 0).collect();
    out.extend(segments.iter().map(|s| s.end).filter(|&e| e < frames && per_frame[e].is_none()));
    out.sort_unstable();
    out.dedup();
    out
}

/// The primitive written for each class of a map (see the module doc); `None` for a class no
/// primitive maps to.
pub fn class_primitives(map: &LabelMap) -> Vec<Option<String>> {
    map.classes
        .iter()
        .enumerate()
        .map(|(i, class)| {
            if map.map(class) == Some(Target::Class(i)) {
                Some(class.clone())
            } else {
                map.primitives().find(|p| map.map(p) == Some(Target::Class(i))).map(str::to_string)
            }
        })
        .collect()
}

/// Corrupts one take's segments.
pub fn corrupt_take(segments: &[Segment], frames: usize, corruption: Corruption, palette: &[String], rng: &mut SplitMix64) -> Vec<Segment> {
    let mut per_frame: Vec<Option<String>> = primitive_per_frame(segments, frames).into_iter().map(|p| p.map(str::to_string)).collect();
    let random = |rng: &mut SplitMix64| -> Option<String> {
        if palette.is_empty() {
            return None;
        }
        palette.get(rng.below(palette.len() as u64) as usize).cloned()
    };
    match corruption {
        Corruption::Random { percent } => {
            let mut labelled: Vec<usize> = (0..frames).filter(|&f| per_frame[f].as_deref().is_some_and(|p| p != IGNORE)).collect();
            let k = ((percent.clamp(0.0, 100.0) / 100.0) * labelled.len() as f64).round() as usize;
            // Partial Fisher–Yates: the first k entries become a uniform sample without replacement.
            for i in 0..k.min(labelled.len()) {
                let j = i + rng.below((labelled.len() - i) as u64) as usize;
                labelled.swap(i, j);
                if let Some(p) = random(rng) {
                    per_frame[labelled[i]] = Some(p);
                }
            }
        }
        Corruption::BoundaryNoise { n } | Corruption::MaskBoundaries { n } => {
            let mut hit = vec![false; frames];
            for b in boundaries(segments, frames) {
                for h in hit.iter_mut().take((b + n + 1).min(frames)).skip(b.saturating_sub(n)) {
                    *h = true;
                }
            }
            for (f, slot) in per_frame.iter_mut().enumerate() {
                if !hit[f] || slot.is_none() {
                    continue;
                }
                *slot = match corruption {
                    Corruption::MaskBoundaries { .. } => Some(IGNORE.to_string()),
                    _ => random(rng).or(slot.take()),
                };
            }
        }
    }
    let refs: Vec<Option<&str>> = per_frame.iter().map(|p| p.as_deref()).collect();
    segments_from_frames(&refs)
}

/// What [`corrupt_source`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CorruptSummary {
    /// The source read.
    pub from: String,
    /// The source written.
    pub to: String,
    /// The corruption.
    pub corruption: Corruption,
    /// The seed.
    pub seed: u64,
    /// Takes.
    pub takes: usize,
    /// Labelled frames in the input.
    pub labelled_frames: usize,
    /// Frames whose primitive differs from the input's.
    pub changed_frames: usize,
    /// How the table changed; `None` for a dry run.
    pub written: Option<table::ReplaceSummary>,
}

/// Source names that `corrupt` may not write: the other commands' prefixes.
pub const RESERVED_PREFIXES: [&str; 2] = ["import:", "auto:"];

/// Derives `to` from `from` by `corruption` (random classes from `map`), and writes it.
pub fn corrupt_source(
    lake: &Lake,
    from: &SourceRef,
    to: &str,
    corruption: Corruption,
    seed: u64,
    map: &LabelMap,
    dry_run: bool,
) -> Result<CorruptSummary, LabelError> {
    if to.trim().is_empty() {
        return Err(LabelError::Invalid("--to must name the new label source".into()));
    }
    if let Some(p) = RESERVED_PREFIXES.iter().find(|p| to.starts_with(**p)) {
        return Err(LabelError::Invalid(format!("'{to}': sources starting with '{p}' are written by other commands; choose another name, e.g. 'noise:{}'", &to[p.len()..])));
    }
    if from.table == table::LABELS_TABLE && from.source == to {
        return Err(LabelError::Invalid(format!("--to '{to}' is the source being read; choose another name")));
    }
    if let Corruption::Random { percent } = corruption {
        if !(percent.is_finite() && (0.0..=100.0).contains(&percent)) {
            return Err(LabelError::Invalid(format!("--random {percent}: give a percentage from 0 to 100")));
        }
    }
    let palette: Vec<String> = class_primitives(map).into_iter().flatten().collect();
    if palette.is_empty() {
        return Err(LabelError::Invalid(format!("label map '{}' sends no primitive to any class", map.name)));
    }
    let lock = if dry_run { None } else { Some(lake.lock()?) };
    let lake = &lake.live();
    let segments = table::read_source(lake, from)?;
    let sequences = read::sequences_by_id(lake)?;
    let run_id = lake.fresh_run_id();
    let mut rows = Vec::new();
    let (mut labelled, mut changed) = (0, 0);
    for (id, segs) in &segments {
        let Some(info) = sequences.get(id) else {
            return Err(LabelError::Invalid(format!("source '{from}' labels take '{id}', which is not in the sequences table")));
        };
        let frames = info.frame_count.max(segs.iter().map(|s| s.end).max().unwrap_or(0));
        let mut rng = take_rng(seed, id);
        let noisy = corrupt_take(segs, frames, corruption, &palette, &mut rng);
        let before = primitive_per_frame(segs, frames);
        let after = primitive_per_frame(&noisy, frames);
        labelled += before.iter().filter(|p| p.is_some()).count();
        changed += before.iter().zip(&after).filter(|(a, b)| a != b).count();
        for s in &noisy {
            let mut row = LabelRow::new(info, to, s, &run_id);
            row.annotator = Some(super::contact::ANNOTATOR.to_string());
            rows.push(row);
        }
    }
    let written = match lock {
        None => None,
        Some(lock) => Some(table::replace_source_locked(lake, lock, to, rows, &run_id)?),
    };
    Ok(CorruptSummary {
        from: from.to_string(),
        to: to.to_string(),
        corruption,
        seed,
        takes: segments.len(),
        labelled_frames: labelled,
        changed_frames: changed,
        written,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn palette() -> Vec<String> {
        ["none", "left_step", "right_step"].map(String::from).to_vec()
    }

    #[test]
    fn random_noise_touches_the_asked_share_and_keeps_gaps() {
        let segs = vec![Segment::new("none", 0, 500), Segment::new("left_step", 600, 1100)];
        let mut rng = SplitMix64::new(1);
        let out = corrupt_take(&segs, 1200, Corruption::Random { percent: 30.0 }, &palette(), &mut rng);
        let before = primitive_per_frame(&segs, 1200);
        let after = primitive_per_frame(&out, 1200);
        assert!(after[500..600].iter().all(|p| p.is_none()), "gap was filled");
        let changed = before.iter().zip(&after).filter(|(a, b)| a != b).count();
        // 300 frames drawn; each keeps its label with probability 1/3 → about 200 change.
        assert!((150..250).contains(&changed), "{changed}");
        let zero = corrupt_take(&segs, 1200, Corruption::Random { percent: 0.0 }, &palette(), &mut SplitMix64::new(1));
        assert_eq!(zero, segs);
    }

    #[test]
    fn boundary_windows_are_2n_plus_1_wide_and_masking_uses_ignore() {
        let segs = vec![Segment::new("none", 0, 50), Segment::new("left_step", 50, 100), Segment::new("right_step", 100, 130)];
        assert_eq!(boundaries(&segs, 200), vec![50, 100, 130]);
        let out = corrupt_take(&segs, 200, Corruption::MaskBoundaries { n: 5 }, &palette(), &mut SplitMix64::new(3));
        let f = primitive_per_frame(&out, 200);
        assert_eq!(f[44], Some("none"));
        assert!(f[45..=55].iter().all(|p| *p == Some(IGNORE)));
        assert_eq!(f[56], Some("left_step"));
        assert!(f[95..=105].iter().all(|p| *p == Some(IGNORE)));
        // Around 130 only the labelled side (125..130) is masked; the gap stays unlabelled.
        assert!(f[125..130].iter().all(|p| *p == Some(IGNORE)));
        assert!(f[130..].iter().all(|p| p.is_none()));
        assert_eq!(f.iter().filter(|p| **p == Some(IGNORE)).count(), 11 + 11 + 5);
    }

    #[test]
    fn the_same_seed_and_take_give_the_same_noise() {
        let segs = vec![Segment::new("none", 0, 300)];
        let a = corrupt_take(&segs, 300, Corruption::BoundaryNoise { n: 10 }, &palette(), &mut take_rng(9, "t1"));
        let b = corrupt_take(&segs, 300, Corruption::BoundaryNoise { n: 10 }, &palette(), &mut take_rng(9, "t1"));
        assert_eq!(a, b);
        let r1 = corrupt_take(&segs, 300, Corruption::Random { percent: 50.0 }, &palette(), &mut take_rng(9, "t1"));
        let r2 = corrupt_take(&segs, 300, Corruption::Random { percent: 50.0 }, &palette(), &mut take_rng(10, "t1"));
        assert_ne!(r1, r2);
    }
}
