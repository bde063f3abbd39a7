//! Copy-on-write retraction: a table carried into a new snapshot without some keys' rows.
//!
//! Part files that hold none of the retracted keys are hard-linked, so a nightly run that
//! changes ten files out of a million rewrites only the parts those ten touched. Deciding reads
//! just the key column.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, RecordBatch, StringArray};
use parquet::arrow::ProjectionMask;

use super::{file_batches, LakeError, PartWriter, Snapshot};

/// What carrying one table did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Carried {
    /// Part files linked unchanged.
    pub linked: usize,
    /// Part files rewritten without the retracted rows.
    pub rewritten: usize,
    /// Rows left out.
    pub rows_dropped: u64,
}

fn parquet_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> LakeError + '_ {
    move |source| LakeError::Parquet { path: path.to_path_buf(), source }
}

fn key_column<'a>(batch: &'a RecordBatch, key: &str, path: &Path) -> Result<&'a StringArray, LakeError> {
    batch.column_by_name(key).and_then(|c| c.as_any().downcast_ref::<StringArray>()).ok_or_else(|| LakeError::Corrupt {
        table: path.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        message: format!("{}: no utf8 column '{key}'", path.display()),
    })
}

/// True when some row of the part file has a `key` value in `drop` (reads only that column).
pub fn file_has_any(path: &Path, key: &str, drop: &HashSet<String>) -> Result<bool, LakeError> {
    if drop.is_empty() {
        return Ok(false);
    }
    let builder = super::open_parquet(path)?;
    let Some(index) = builder.schema().fields().iter().position(|f| f.name() == key) else {
        return Err(LakeError::Corrupt { table: String::new(), message: format!("{}: no column '{key}'", path.display()) });
    };
    let mask = ProjectionMask::roots(builder.parquet_schema(), [index]);
    for batch in builder.with_projection(mask).build().map_err(parquet_err(path))? {
        let batch = batch.map_err(|e| LakeError::Parquet { path: path.to_path_buf(), source: e.into() })?;
        let ids = key_column(&batch, key, path)?;
        if (0..ids.len()).any(|i| ids.is_valid(i) && drop.contains(ids.value(i))) {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Carries `files` of `table` into `snapshot`, leaving out every row whose `key` is in `drop`.
/// Rewritten rows go through `writer` (the table's writer in this snapshot).
pub fn carry_without(snapshot: &Snapshot, table: &str, files: &[PathBuf], key: &str, drop: &HashSet<String>, writer: &mut PartWriter) -> Result<Carried, LakeError> {
    let mut carried = Carried::default();
    let mut keep = Vec::new();
    for path in files {
        if !file_has_any(path, key, drop)? {
            keep.push(path.clone());
            continue;
        }
        carried.rewritten += 1;
        for batch in file_batches(path)? {
            let batch = batch?;
            let ids = key_column(&batch, key, path)?;
            let mask: BooleanArray = (0..ids.len()).map(|i| Some(!(ids.is_valid(i) && drop.contains(ids.value(i))))).collect();
            let kept = arrow_select::filter::filter_record_batch(&batch, &mask)
                .map_err(|e| LakeError::Corrupt { table: table.to_string(), message: e.to_string() })?;
            carried.rows_dropped += (batch.num_rows() - kept.num_rows()) as u64;
            writer.write(&kept)?;
        }
    }
    carried.linked = keep.len();
    snapshot.carry_over(table, &keep)?;
    Ok(carried)
}
