//! Labels: motion-primitive segments per take, where they come from, and how good they are.
//!
//! Purpose: the DT-FCN segmenter trains on per-frame primitive labels (thesis ch. 4.2) and is
//! judged against them. This stage keeps every label *source* side by side in one lake table,
//! `labels` (`schemas/labels.toml`): imported annotations, kinematic auto-labels, and noisy copies
//! for the robustness experiments of thesis §7.5.
//!
//! - [`vocab`]: the ten primitives of thesis Table 4.1 ([`vocab::PRIMITIVES`]) and label maps
//!   (granularities such as *Walk 3* or *Mixed 10*, TOML under `pipelines/labels/`).
//! - [`import`]: annotation files (CSV, JSON, Parquet) → checked segments.
//! - [`contact`]: foot contacts → locomotion labels (`auto:contact-v2`), the kinematic baseline of
//!   thesis §2.2.2.
//! - [`noise`]: random label noise, boundary noise and boundary masking, seeded.
//! - [`eval`]: frame accuracy, segmental edit score, F1@k, per-class precision/recall and the
//!   confusion matrix between any two sources.
//! - [`table`]: reading and (re)writing label sources in the lake; [`table::SourceRef`] names a
//!   source in any table with the `labels` columns, so a model's `segments` table plugs in.
//! - [`plot`]: PNGs for people: label strips over motion images, confusion matrices.
//! - [`selection`]: segments a query chose (`view --query`, `clips`), checked against the takes.
//!
//! Input: a lake written by `motionlake index` (`sequences`, `skeletons`, `frames`), plus
//! annotation files. Output: rows of the `labels` table, one per segment, and metric reports.
//!
//! Conventions: frames are 0-based and ranges half-open `[start, end)`; a frame covered by no
//! segment is *unlabelled* (not `none`), and the reserved primitive `ignore` marks frames that
//! carry no label information.
//!
//! # Example
//!
//! ```no_run
//! use motionlake_labels::labels::{self, contact, table::SourceRef, vocab::LabelMap};
//! # fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! let lake = motionlake_lake::lake::Lake::open(std::path::Path::new("lake"))?;
//! let summary = contact::label_lake(&lake, &contact::ContactParams::default(), None)?;
//! println!("{} takes labelled", summary.takes.len());
//! let map = LabelMap::builtin("walk-3")?;
//! let report = labels::eval::evaluate_sources(&lake, &SourceRef::labels("import:walks.csv"), &SourceRef::labels(contact::SOURCE), &map, None)?;
//! println!("{}", report.markdown());
//! # Ok(()) }
//! ```

pub mod config;
pub mod contact;
pub mod eval;
pub mod import;
pub mod noise;
pub mod plot;
pub mod selection;
pub mod table;
pub mod vocab;

use std::path::PathBuf;

use crate::lake::schema::SchemaError;
use crate::lake::LakeError;

/// One labelled range of one take: a primitive over frames `[start, end)`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Segment {
    /// Primitive id (see [`vocab`]).
    pub primitive: String,
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
}

impl Segment {
    /// A segment; no checks (see [`check_segments`]).
    pub fn new(primitive: impl Into<String>, start: usize, end: usize) -> Segment {
        Segment { primitive: primitive.into(), start, end }
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.end.saturating_sub(self.start)
    }

    /// True for an empty range.
    pub fn is_empty(&self) -> bool {
        self.end <= self.start
    }
}

/// What can go wrong in the labels stage. Messages name the file, row, take or source.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// A label map does not parse or is inconsistent.
    #[error("label map {origin}: {message}")]
    Map {
        /// The map's file or built-in name.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// An annotation file is malformed or disagrees with the lake.
    #[error("{}{}: {message}", file.display(), row.map(|r| format!(" row {r}")).unwrap_or_default())]
    Import {
        /// The annotation file.
        file: PathBuf,
        /// The row at fault, when one is: for CSV the file line where the record starts (the
        /// header is line 1), for JSON the array index + 1, for Parquet the row + 1.
        row: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// Reading or writing the lake failed.
    #[error("lake: {0}")]
    Lake(#[from] LakeError),
    /// A schema failed to load (a build defect).
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A batch could not be built (a bug: the code disagrees with `schemas/labels.toml`).
    #[error("building a '{table}' batch: {message}")]
    Arrow {
        /// The table.
        table: String,
        /// Arrow's message.
        message: String,
    },
    /// Annotation files were rejected; the message lists every problem by file and row.
    #[error("{0}")]
    Rejected(String),
    /// A label source or take that was asked for does not exist, or arguments do not fit.
    #[error("{0}")]
    Invalid(String),
}

/// Checks segments of one take, sorted by start: non-empty, inside `0..frame_count`, and not
/// overlapping. Returns the index of the offending segment with the message.
pub fn check_segments(segments: &[Segment], frame_count: usize) -> Result<(), (usize, String)> {
    for (i, s) in segments.iter().enumerate() {
        if s.end <= s.start {
            return Err((i, format!("empty range [{}, {}): end_frame must be greater than start_frame", s.start, s.end)));
        }
        if s.end > frame_count {
            return Err((i, format!("range [{}, {}) is outside the take, which has {frame_count} frames", s.start, s.end)));
        }
        if let Some(prev) = i.checked_sub(1).map(|p| &segments[p]) {
            if s.start < prev.end {
                return Err((
                    i,
                    format!("'{}' [{}, {}) overlaps '{}' [{}, {})", s.primitive, s.start, s.end, prev.primitive, prev.start, prev.end),
                ));
            }
        }
    }
    Ok(())
}

/// Per-frame primitive of a take (`None` = unlabelled), from non-overlapping segments.
pub fn primitive_per_frame(segments: &[Segment], frame_count: usize) -> Vec<Option<&str>> {
    let mut out = vec![None; frame_count];
    for s in segments {
        for slot in out.iter_mut().take(s.end.min(frame_count)).skip(s.start) {
            *slot = Some(s.primitive.as_str());
        }
    }
    out
}

/// Run-length encodes per-frame primitives back into segments (unlabelled frames are gaps).
pub fn segments_from_frames(per_frame: &[Option<&str>]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (f, p) in per_frame.iter().enumerate() {
        let Some(p) = p else { continue };
        match out.last_mut() {
            Some(last) if last.end == f && last.primitive == *p => last.end = f + 1,
            _ => out.push(Segment::new(*p, f, f + 1)),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_round_trip_through_frames_and_keep_gaps() {
        let segs = vec![Segment::new("none", 0, 3), Segment::new("left_step", 5, 9), Segment::new("right_step", 9, 10)];
        assert!(check_segments(&segs, 10).is_ok());
        let frames = primitive_per_frame(&segs, 12);
        assert_eq!(frames[3], None);
        assert_eq!(frames[9], Some("right_step"));
        assert_eq!(segments_from_frames(&frames), segs);
    }

    #[test]
    fn overlaps_and_ranges_are_reported_with_the_segment() {
        let segs = vec![Segment::new("none", 0, 5), Segment::new("left_step", 4, 8)];
        let (i, m) = check_segments(&segs, 10).unwrap_err();
        assert_eq!(i, 1);
        assert!(m.contains("overlaps"), "{m}");
        let (i, m) = check_segments(&[Segment::new("none", 2, 11)], 10).unwrap_err();
        assert_eq!(i, 0);
        assert!(m.contains("10 frames"), "{m}");
        assert!(check_segments(&[Segment::new("none", 2, 2)], 10).is_err());
    }
}
