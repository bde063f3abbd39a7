//! The lake_versions table: which version of each Delta table makes up one version of the lake.
//!
//! Its rows are written by [`crate::push`] after every data table's commit, in one commit whose
//! application transaction is the lake version, so a row exists only for a lake version whose
//! tables are all committed. Its columns are in `schemas/delta/lake_versions.toml`.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::{Array, Int64Array, RecordBatch, StringArray};
use deltalake_core::kernel::{Action, Add};
use deltalake_core::protocol::SaveMode;
use motionlake_lake::lake::schema::TableSchema;
use object_store::ObjectStoreExt;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use serde::Serialize;

use crate::as_of::AsOf;
use crate::push::{commit, create, now_ms, txn_version};
use crate::target::DeltaTarget;
use crate::DeltaError;

/// The name of the table, beside the data tables.
pub const LAKE_VERSIONS: &str = "lake_versions";

/// Its schema file.
const SCHEMA_TOML: &str = include_str!("../../../schemas/delta/lake_versions.toml");

/// The lake_versions schema.
pub fn schema() -> Result<TableSchema, DeltaError> {
    Ok(TableSchema::parse(LAKE_VERSIONS, SCHEMA_TOML)?)
}

/// One table's place in a lake version.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TableAt {
    /// The lake table.
    pub table: String,
    /// Its Delta version.
    pub version: i64,
    /// Rows.
    pub rows: i64,
    /// Part files.
    pub files: i64,
}

/// One pushed version of the lake.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct LakeVersion {
    /// The local lake's publication number.
    pub lake_version: i64,
    /// The local snapshot (run id).
    pub snapshot: String,
    /// When its row was committed.
    pub pushed_at: String,
    /// Every table, by name.
    pub tables: Vec<TableAt>,
}

/// Every lake version pushed to `target`, oldest first (empty for a target never pushed to).
pub fn history(target: &DeltaTarget) -> Result<Vec<LakeVersion>, DeltaError> {
    crate::block_on(target.spelled(), read(target))?
}

/// The lake version `as_of` names, with its tables' Delta versions: what a consistent reader
/// opens. `None` when the target holds no such version.
pub fn resolve(target: &DeltaTarget, as_of: &AsOf) -> Result<Option<LakeVersion>, DeltaError> {
    Ok(as_of.pick(history(target)?))
}

/// The newest lake version recorded (0 when none).
pub(crate) async fn pushed_version(target: &DeltaTarget) -> Result<i64, DeltaError> {
    match target.load(LAKE_VERSIONS, None).await? {
        Some(t) => txn_version(&t).await,
        None => Ok(0),
    }
}

async fn read(target: &DeltaTarget) -> Result<Vec<LakeVersion>, DeltaError> {
    let Some(t) = target.load(LAKE_VERSIONS, None).await? else { return Ok(Vec::new()) };
    let url = target.table_url(LAKE_VERSIONS)?;
    let state = t.snapshot().map_err(|source| DeltaError::Delta { table: url.to_string(), source })?;
    let names: Vec<String> = state.log_data().iter().map(|f| f.path().into_owned()).collect();
    let mut by_version: BTreeMap<i64, LakeVersion> = BTreeMap::new();
    for name in names {
        let path = target.object_path(LAKE_VERSIONS, &name)?;
        let uri = path.to_string();
        let store_err = |source| DeltaError::Store { path: uri.clone(), source };
        let bytes = target.store().get(&path).await.map_err(store_err)?.bytes().await.map_err(store_err)?;
        let corrupt = |message: String| DeltaError::Corrupt { path: uri.clone(), message };
        let reader = ParquetRecordBatchReaderBuilder::try_new(bytes).and_then(|b| b.build()).map_err(|e| corrupt(e.to_string()))?;
        for batch in reader {
            let batch = batch.map_err(|e| corrupt(e.to_string()))?;
            let int = |name: &str| batch.column_by_name(name).and_then(|c| c.as_any().downcast_ref::<Int64Array>()).ok_or_else(|| corrupt(format!("no int64 column {name}")));
            let text = |name: &str| batch.column_by_name(name).and_then(|c| c.as_any().downcast_ref::<StringArray>()).ok_or_else(|| corrupt(format!("no utf8 column {name}")));
            let (lv, snapshot, table, version, rows, files, at) = (int("lake_version")?, text("snapshot")?, text("table_name")?, int("table_version")?, int("rows")?, int("files")?, text("pushed_at")?);
            for i in 0..batch.num_rows() {
                let entry = by_version.entry(lv.value(i)).or_insert_with(|| LakeVersion { lake_version: lv.value(i), snapshot: snapshot.value(i).to_string(), pushed_at: at.value(i).to_string(), tables: Vec::new() });
                entry.tables.push(TableAt { table: table.value(i).to_string(), version: version.value(i), rows: rows.value(i), files: files.value(i) });
            }
        }
    }
    let mut all: Vec<LakeVersion> = by_version.into_values().collect();
    for v in &mut all {
        v.tables.sort_by(|a, b| a.table.cmp(&b.table));
    }
    Ok(all)
}

/// What [`record`] did.
pub(crate) struct Recorded {
    /// lake_versions' Delta version afterwards.
    pub version: u64,
    /// Whether this call committed the rows.
    pub committed: bool,
    /// A newer lake version found recorded (this one's rows were not written).
    pub newer: Option<i64>,
}

/// Appends this lake version's rows, unless a push of this version (or a newer) already did.
pub(crate) async fn record(target: &DeltaTarget, lake_version: i64, snapshot: &str, tables: &[TableAt]) -> Result<Recorded, DeltaError> {
    let schema = schema()?;
    let url = target.table_url(LAKE_VERSIONS)?.to_string();
    let name = format!("part-{lake_version:020}-{snapshot}.parquet");
    let path = target.object_path(LAKE_VERSIONS, &name)?;
    let mut size = None;
    for attempt in 1..=8 {
        let t = match target.load(LAKE_VERSIONS, None).await? {
            Some(t) => t,
            None => create(target, LAKE_VERSIONS, &schema).await?,
        };
        let version = t.version().unwrap_or(0);
        let have = txn_version(&t).await?;
        if have >= lake_version {
            return Ok(Recorded { version, committed: false, newer: (have > lake_version).then_some(have) });
        }
        let size = match size {
            Some(size) => size,
            None => *size.insert(put_once(target, &path, encode(&schema, lake_version, snapshot, tables).map_err(|e| DeltaError::Corrupt { path: url.clone(), message: e.to_string() })?).await?),
        };
        let add = Action::Add(Add {
            path: name.clone(),
            partition_values: Default::default(),
            size,
            modification_time: now_ms(),
            data_change: true,
            stats: Some(serde_json::json!({ "numRecords": tables.len() }).to_string()),
            ..Default::default()
        });
        if let Some(version) = commit(&t, vec![add], SaveMode::Append, lake_version, snapshot, attempt).await? {
            return Ok(Recorded { version, committed: true, newer: None });
        }
    }
    Err(DeltaError::Contended { table: url, attempts: 8 })
}

/// Writes `bytes` at `path` unless an object is there already (from a concurrent or a killed push
/// of the same lake version), and returns the size of the object that is there. A file is never
/// overwritten: a commit may name it.
async fn put_once(target: &DeltaTarget, path: &object_store::path::Path, bytes: Vec<u8>) -> Result<i64, DeltaError> {
    let store_err = |source| DeltaError::Store { path: path.to_string(), source };
    let size = bytes.len() as i64;
    match target.store().put_opts(path, bytes.into(), object_store::PutMode::Create.into()).await {
        Ok(_) => Ok(size),
        Err(object_store::Error::AlreadyExists { .. }) => Ok(target.store().head(path).await.map_err(store_err)?.size as i64),
        Err(e) => Err(store_err(e)),
    }
}

fn encode(schema: &TableSchema, lake_version: i64, snapshot: &str, tables: &[TableAt]) -> Result<Vec<u8>, parquet::errors::ParquetError> {
    let n = tables.len();
    let at = motionlake_lake::lake::clock::utc_timestamp(std::time::SystemTime::now());
    let columns: Vec<Arc<dyn Array>> = vec![
        Arc::new(Int64Array::from(vec![lake_version; n])),
        Arc::new(StringArray::from(vec![snapshot; n])),
        Arc::new(StringArray::from_iter_values(tables.iter().map(|t| t.table.as_str()))),
        Arc::new(Int64Array::from_iter_values(tables.iter().map(|t| t.version))),
        Arc::new(Int64Array::from_iter_values(tables.iter().map(|t| t.rows))),
        Arc::new(Int64Array::from_iter_values(tables.iter().map(|t| t.files))),
        Arc::new(StringArray::from(vec![at.as_str(); n])),
    ];
    let batch = RecordBatch::try_new(schema.arrow(), columns)?;
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), None)?;
    writer.write(&batch)?;
    writer.close()?;
    Ok(out)
}
