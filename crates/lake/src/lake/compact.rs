//! Compaction: every table's part files merged into as few as the part size allows.
//!
//! Runs with several workers, and the tables that carry old parts over (labels, segments, runs),
//! leave many small files; readers pay per file. Compaction rewrites each table with more than
//! one part into a new snapshot, streaming one file at a time, and publishes all of them at once:
//! the same rows, fewer files.

use super::schema::SCHEMA_FILES;
use super::{file_batches, Lake, LakeError, TableSchema};

/// What compaction did to one table.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct CompactedTable {
    /// The table.
    pub table: String,
    /// Part files before.
    pub files_before: usize,
    /// Part files after.
    pub files_after: usize,
    /// Rows (unchanged).
    pub rows: u64,
}

/// Compacts every published table with more than one part file, in one snapshot for `run_id`.
/// Tables with one file or none are left alone and not listed.
pub fn compact(lake: &Lake, run_id: &str) -> Result<Vec<CompactedTable>, LakeError> {
    // Listed under the lock: a table published after the listing would otherwise lose its rows.
    let lock = lake.lock()?;
    let lake = &lake.live();
    let mut todo = Vec::new();
    for (table, _) in SCHEMA_FILES {
        let files = lake.table_files(table)?;
        if files.len() > 1 {
            todo.push((*table, files));
        }
    }
    if todo.is_empty() {
        return Ok(Vec::new());
    }
    let names: Vec<&str> = todo.iter().map(|(t, _)| *t).collect();
    let snapshot = lake.begin_snapshot_locked(lock, run_id, &names)?;
    let mut out = Vec::new();
    for (table, files) in &todo {
        let schema = TableSchema::load(table).map_err(|e| LakeError::Corrupt { table: table.to_string(), message: e.to_string() })?;
        let mut writer = snapshot.writer(&schema, "compact");
        for path in files {
            for batch in file_batches(path)? {
                writer.write(&batch?)?;
            }
        }
        let (written, rows) = writer.finish()?;
        out.push(CompactedTable { table: table.to_string(), files_before: files.len(), files_after: written.len(), rows });
    }
    snapshot.publish()?;
    Ok(out)
}
