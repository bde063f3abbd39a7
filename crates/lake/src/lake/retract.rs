//! Copy-on-write retraction: a table carried into a new snapshot without some keys' rows, and
//! with other keys' rows given new values (a take's new id, a moved file's new path).
//!
//! Part files that hold none of the changed keys are hard-linked, so a nightly run that
//! changes ten files out of a million rewrites only the parts those ten touched. Deciding reads
//! just the key column.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{new_null_array, Array, ArrayRef, BooleanArray, RecordBatch, StringArray};
use parquet::arrow::ProjectionMask;

use super::{file_batches, LakeError, PartWriter, Snapshot};

/// What carrying one table did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Carried {
    /// Part files linked unchanged.
    pub linked: usize,
    /// Part files rewritten without the retracted rows (or with changed values).
    pub rewritten: usize,
    /// Rows left out.
    pub rows_dropped: u64,
}

/// How the rows of one table change, by the value of their key column.
#[derive(Debug, Default)]
pub struct RowChanges<'a> {
    /// Rows whose key is here are left out.
    pub drop: Option<&'a HashSet<String>>,
    /// Utf8 columns to set in the rows whose key is here: (column, value). Setting the key
    /// column itself renames the row's key. A column the part file lacks (written before it
    /// existed) is filled from here, and null elsewhere.
    pub set: Option<&'a HashMap<String, Vec<(&'static str, String)>>>,
}

impl RowChanges<'_> {
    fn touches(&self, key: &str) -> bool {
        self.drop.is_some_and(|d| d.contains(key)) || self.set.is_some_and(|s| s.contains_key(key))
    }

    fn is_empty(&self) -> bool {
        self.drop.is_none_or(HashSet::is_empty) && self.set.is_none_or(HashMap::is_empty)
    }
}

fn parquet_err(path: &Path) -> impl Fn(parquet::errors::ParquetError) -> LakeError + '_ {
    move |source| LakeError::Parquet { path: path.to_path_buf(), source }
}

fn table_of(path: &Path) -> String {
    path.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
}

fn key_column<'a>(batch: &'a RecordBatch, key: &str, path: &Path) -> Result<&'a StringArray, LakeError> {
    batch
        .column_by_name(key)
        .and_then(|c| c.as_any().downcast_ref::<StringArray>())
        .ok_or_else(|| LakeError::Corrupt { table: table_of(path), message: format!("{}: no utf8 column '{key}'", path.display()) })
}

/// True when some row of the part file has a `key` value for which `hit` is true (reads only
/// that column).
fn file_has(path: &Path, key: &str, hit: &dyn Fn(&str) -> bool) -> Result<bool, LakeError> {
    let builder = super::open_parquet(path)?;
    let Some(index) = builder.schema().fields().iter().position(|f| f.name() == key) else {
        return Err(LakeError::Corrupt { table: String::new(), message: format!("{}: no column '{key}'", path.display()) });
    };
    let mask = ProjectionMask::roots(builder.parquet_schema(), [index]);
    for batch in builder.with_projection(mask).build().map_err(parquet_err(path))? {
        let batch = batch.map_err(|e| LakeError::Parquet { path: path.to_path_buf(), source: e.into() })?;
        let ids = key_column(&batch, key, path)?;
        if (0..ids.len()).any(|i| ids.is_valid(i) && hit(ids.value(i))) {
            return Ok(true);
        }
    }
    Ok(false)
}

/// Carries `files` of `table` into `snapshot` with `changes` made: part files none of whose
/// keys change are linked, the others are rewritten through `writer` in the writer's schema.
pub fn carry_changed(snapshot: &Snapshot, table: &str, files: &[PathBuf], key: &str, changes: &RowChanges, writer: &mut PartWriter) -> Result<Carried, LakeError> {
    let mut carried = Carried::default();
    let mut keep = Vec::new();
    for path in files {
        if changes.is_empty() || !file_has(path, key, &|k| changes.touches(k))? {
            keep.push(path.clone());
            continue;
        }
        carried.rewritten += 1;
        for batch in file_batches(path)? {
            let batch = batch?;
            let changed = changed_batch(&batch, key, changes, writer, path)?;
            carried.rows_dropped += (batch.num_rows() - changed.num_rows()) as u64;
            writer.write(&changed)?;
        }
    }
    carried.linked = keep.len();
    snapshot.carry_over(table, &keep)?;
    Ok(carried)
}

/// `batch` in the writer's schema, without the dropped rows and with the set values.
fn changed_batch(batch: &RecordBatch, key: &str, changes: &RowChanges, writer: &PartWriter, path: &Path) -> Result<RecordBatch, LakeError> {
    let corrupt = |message: String| LakeError::Corrupt { table: table_of(path), message: format!("{}: {message}", path.display()) };
    let ids = key_column(batch, key, path)?;
    let rows = batch.num_rows();
    let setting = |i: usize| changes.set.filter(|_| ids.is_valid(i)).and_then(|s| s.get(ids.value(i)));
    let schema = writer.schema().clone();
    let set_columns: HashSet<&str> = changes.set.iter().flat_map(|s| s.values()).flat_map(|v| v.iter().map(|(c, _)| *c)).collect();
    let mut columns: Vec<ArrayRef> = Vec::with_capacity(schema.fields().len());
    for field in schema.fields() {
        let name = field.name().as_str();
        let old = batch.column_by_name(name);
        let column: ArrayRef = if set_columns.contains(name) {
            let old = match old {
                Some(c) => Some(c.as_any().downcast_ref::<StringArray>().ok_or_else(|| corrupt(format!("column '{name}' is not utf8")))?),
                None => None,
            };
            let values: StringArray = (0..rows)
                .map(|i| match setting(i).and_then(|v| v.iter().find(|(c, _)| *c == name)) {
                    Some((_, value)) => Some(value.as_str()),
                    None => old.filter(|c| c.is_valid(i)).map(|c| c.value(i)),
                })
                .collect();
            Arc::new(values)
        } else {
            match old {
                Some(c) => c.clone(),
                None if field.is_nullable() => new_null_array(field.data_type(), rows),
                None => return Err(corrupt(format!("no column '{name}'"))),
            }
        };
        columns.push(column);
    }
    let rebuilt = RecordBatch::try_new(schema, columns).map_err(|e| corrupt(e.to_string()))?;
    let Some(drop) = changes.drop else { return Ok(rebuilt) };
    let mask: BooleanArray = (0..rows).map(|i| Some(!(ids.is_valid(i) && drop.contains(ids.value(i))))).collect();
    arrow_select::filter::filter_record_batch(&rebuilt, &mask).map_err(|e| corrupt(e.to_string()))
}
