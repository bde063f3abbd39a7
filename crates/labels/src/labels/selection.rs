//! Segments chosen by a query: what `motionlake view --query` lists and `motionlake clips` cuts.
//!
//! The command line runs the SQL (the library has no SQL engine) and hands each result row over
//! as a [`SelectedSegment`]; [`check`] then holds every row against the lake's takes, so a typo
//! in a query is a clear error instead of an empty page or a clip of the wrong frames.

use std::collections::BTreeMap;

use super::LabelError;
use crate::lake::read::SequenceInfo;

/// Most rows a query may select unless its command's limit flag raises it.
pub const DEFAULT_SELECTION_LIMIT: usize = 200;

/// One row of a query's result: a take and a half-open frame range `[start_frame, end_frame)`,
/// with what the row says about it.
#[derive(Debug, Clone, PartialEq)]
pub struct SelectedSegment {
    /// The take (`sequences.sequence_id`).
    pub sequence_id: String,
    /// First frame.
    pub start_frame: usize,
    /// One past the last frame.
    pub end_frame: usize,
    /// The row's `primitive`, when the query returned one.
    pub primitive: Option<String>,
    /// The row's `confidence`, when the query returned one.
    pub confidence: Option<f64>,
    /// The row's `model_id` (a `segments` row) or `source` (a `labels` row), when returned.
    pub source: Option<String>,
}

impl SelectedSegment {
    /// Frames in the range.
    pub fn frames(&self) -> usize {
        self.end_frame.saturating_sub(self.start_frame)
    }
}

/// Checks every row against the lake's takes: the take exists, is ok, and holds the range.
/// Problems are listed by result row (1-based), at most 20.
pub fn check(rows: &[SelectedSegment], takes: &BTreeMap<String, SequenceInfo>) -> Result<(), LabelError> {
    let mut problems = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let problem = match takes.get(&r.sequence_id) {
            None => Some(format!("no take has sequence_id '{}'", crate::limits::clip(&r.sequence_id, 80))),
            Some(t) if !t.ok => Some(format!("take {} ({}) failed to index", r.sequence_id, t.source_path)),
            Some(_) if r.end_frame <= r.start_frame => Some(format!("frames {}..{} are empty", r.start_frame, r.end_frame)),
            Some(t) if r.end_frame > t.frame_count => Some(format!("frames {}..{} run past the take's {} frames", r.start_frame, r.end_frame, t.frame_count)),
            Some(_) => None,
        };
        if let Some(p) = problem {
            problems.push(format!("row {}: {p}", i + 1));
        }
    }
    if problems.is_empty() {
        return Ok(());
    }
    let more = problems.len().saturating_sub(20);
    problems.truncate(20);
    if more > 0 {
        problems.push(format!("… and {more} more"));
    }
    Err(LabelError::Invalid(format!("the query selected rows that are not segments of the lake's takes:\n  {}", problems.join("\n  "))))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn take(id: &str, frames: usize, ok: bool) -> (String, SequenceInfo) {
        let info = SequenceInfo {
            sequence_id: id.into(),
            source_path: format!("d/{id}.bvh"),
            source_key: format!("d/{id}.bvh"),
            clip: String::new(),
            format: "bvh".into(),
            ok,
            frame_count: frames,
            fps: 120.0,
            skeleton_id: "s".into(),
            content_hash: "h".into(),
            leg_length: None,
        };
        (id.to_string(), info)
    }

    fn row(id: &str, start: usize, end: usize) -> SelectedSegment {
        SelectedSegment { sequence_id: id.into(), start_frame: start, end_frame: end, primitive: None, confidence: None, source: None }
    }

    #[test]
    fn rows_outside_the_lake_are_named_by_row() {
        let takes: BTreeMap<_, _> = [take("a", 100, true), take("b", 50, false)].into_iter().collect();
        assert!(check(&[row("a", 0, 100), row("a", 10, 11)], &takes).is_ok());
        let e = check(&[row("a", 0, 10), row("zz", 0, 5), row("b", 0, 5), row("a", 90, 101), row("a", 7, 7)], &takes).unwrap_err().to_string();
        assert!(e.contains("row 2: no take has sequence_id 'zz'"), "{e}");
        assert!(e.contains("row 3: take b"), "{e}");
        assert!(e.contains("row 4: frames 90..101 run past the take's 100 frames"), "{e}");
        assert!(e.contains("row 5: frames 7..7 are empty"), "{e}");
        assert!(!e.contains("row 1:"), "{e}");
    }
}
