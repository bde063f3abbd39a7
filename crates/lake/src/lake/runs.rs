//! The `runs` table: one row per pipeline run, appended when the run ends.
//!
//! Appending publishes a new snapshot holding the earlier part files (hard links) plus one new
//! part, so earlier rows are never rewritten and a reader sees them all or the state before.

use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, Int64Array, StringArray};

use super::tables::named_batch;
use super::{Lake, LakeError, TableSchema};

/// The table's name.
pub const RUNS: &str = "runs";

/// One `runs` row (see `schemas/runs.toml` for each column).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct RunRow {
    /// The run.
    pub run_id: String,
    /// The pipeline file.
    pub pipeline: String,
    /// RFC 3339 UTC.
    pub started_at: String,
    /// RFC 3339 UTC.
    pub ended_at: String,
    /// Wall time.
    pub seconds: f64,
    /// ok, bad_input or failed.
    pub status: String,
    /// Why it failed.
    pub error: Option<String>,
    /// Stages that ran, comma-separated.
    pub stages: String,
    /// Files read.
    pub files: Option<u64>,
    /// Files that failed.
    pub files_failed: Option<u64>,
    /// Takes indexed.
    pub takes: Option<u64>,
    /// Frames indexed.
    pub frames: Option<u64>,
    /// Index wall time.
    pub index_seconds: Option<f64>,
    /// Takes auto-labelled.
    pub takes_labelled: Option<u64>,
    /// Takes segmented.
    pub takes_segmented: Option<u64>,
    /// Segments written.
    pub segments: Option<u64>,
    /// Graph nodes.
    pub graph_nodes: Option<u64>,
    /// Graph clips.
    pub graph_clips: Option<u64>,
    /// Takes not exported.
    pub export_problems: Option<u64>,
    /// motionlake's version.
    pub motionlake_version: String,
    /// The model's id.
    pub model_id: Option<String>,
}

/// Appends `row` to the lake's `runs` table, keeping every earlier row.
pub fn append(lake: &Lake, row: &RunRow) -> Result<(), LakeError> {
    let schema = TableSchema::load(RUNS).map_err(|e| LakeError::Corrupt { table: RUNS.into(), message: e.to_string() })?;
    // The run's own tables used its id; this snapshot only adds its row. The earlier rows are
    // listed under the snapshot's lock, so two runs ending together both keep their rows.
    let snapshot = lake.begin_snapshot(&format!("{}.runs", row.run_id), &[RUNS])?;
    let earlier = lake.live().table_files(RUNS)?;
    snapshot.carry_over(RUNS, &earlier)?;
    let text = |v: &str| -> ArrayRef { Arc::new(StringArray::from(vec![v.to_string()])) };
    let opt_text = |v: &Option<String>| -> ArrayRef { Arc::new(StringArray::from(vec![v.clone()])) };
    let count = |v: Option<u64>| -> ArrayRef { Arc::new(Int64Array::from(vec![v.map(|n| n as i64)])) };
    let batch = named_batch(
        &schema.arrow(),
        vec![
            ("run_id", text(&row.run_id)),
            ("pipeline", text(&row.pipeline)),
            ("started_at", text(&row.started_at)),
            ("ended_at", text(&row.ended_at)),
            ("seconds", Arc::new(Float64Array::from(vec![row.seconds]))),
            ("status", text(&row.status)),
            ("error", opt_text(&row.error)),
            ("stages", text(&row.stages)),
            ("files", count(row.files)),
            ("files_failed", count(row.files_failed)),
            ("takes", count(row.takes)),
            ("frames", count(row.frames)),
            ("index_seconds", Arc::new(Float64Array::from(vec![row.index_seconds]))),
            ("takes_labelled", count(row.takes_labelled)),
            ("takes_segmented", count(row.takes_segmented)),
            ("segments", count(row.segments)),
            ("graph_nodes", count(row.graph_nodes)),
            ("graph_clips", count(row.graph_clips)),
            ("export_problems", count(row.export_problems)),
            ("motionlake_version", text(&row.motionlake_version)),
            ("model_id", opt_text(&row.model_id)),
        ],
    )
    .map_err(|e| LakeError::Corrupt { table: RUNS.into(), message: e.to_string() })?;
    let mut writer = snapshot.writer(&schema, "0");
    writer.write(&batch)?;
    writer.finish()?;
    snapshot.publish()
}
