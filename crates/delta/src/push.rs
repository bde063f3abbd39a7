//! Pushing the local lake's published snapshot to a Delta lake.
//!
//! Input: a [`Lake`] (its published snapshot is pinned for the whole push, so writers may publish
//! meanwhile) and a [`DeltaTarget`]. Output: one commit per changed table, then one
//! [`crate::LAKE_VERSIONS`] commit, and a [`PushSummary`].
//!
//! Part files are uploaded under their own names before any commit names them, so a push killed
//! at any point leaves every Delta table at a complete version; the files it uploaded but did
//! not commit are found by size on the rerun and not sent again (`motionlake delta vacuum`
//! removes any a rerun never needs).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use deltalake_core::kernel::transaction::{CommitBuilder, CommitProperties, TransactionError};
use deltalake_core::kernel::{Action, Add, MetadataExt, Remove, Transaction};
use deltalake_core::operations::create::CreateBuilder;
use deltalake_core::protocol::{DeltaOperation, SaveMode};
use deltalake_core::{DeltaTable, DeltaTableError};
use futures::{StreamExt, TryStreamExt};
use motionlake_lake::lake::schema::TableSchema;
use motionlake_lake::lake::{open_parquet, Lake};
use object_store::{ObjectStoreExt, WriteMultipart};
use serde::Serialize;

use crate::target::DeltaTarget;
use crate::versions::{self, TableAt};
use crate::{DeltaError, APP_ID};

/// Commit attempts per table before a push gives up on a contended table.
const MAX_ATTEMPTS: usize = 8;
/// Files at most this large are sent in one `put`; larger ones in parts of this size.
const PART_BYTES: usize = 16 << 20;
/// Uploads in flight at once.
const UPLOADS_IN_FLIGHT: usize = 8;

/// What a push did to one table.
#[derive(Debug, Clone, Serialize)]
pub struct TablePush {
    /// The lake table.
    pub table: String,
    /// `committed`, `unchanged` (the Delta table already held exactly these files), or
    /// `already-pushed` (its transaction version was this lake version already: a retried push).
    pub outcome: &'static str,
    /// The Delta version that holds this lake version's rows of the table.
    pub delta_version: u64,
    /// Part files added by the commit.
    pub files_added: usize,
    /// Part files removed by the commit.
    pub files_removed: usize,
    /// Bytes sent to the store for this table.
    pub bytes_uploaded: u64,
    /// Part files of the table in this lake version.
    pub files: usize,
    /// Rows of the table in this lake version.
    pub rows: i64,
    /// Commit attempts (more than one when another writer committed first).
    pub attempts: usize,
    /// Milliseconds from loading the table to its commit (uploads not included).
    pub commit_ms: f64,
}

/// What one push did.
#[derive(Debug, Clone, Serialize)]
pub struct PushSummary {
    /// The Delta lake's URL.
    pub target: String,
    /// The local lake's publication number that was pushed.
    pub lake_version: u64,
    /// The local snapshot (run id) that was pushed.
    pub snapshot: String,
    /// Per table, in name order.
    pub tables: Vec<TablePush>,
    /// The lake_versions table's Delta version after the push (none when superseded).
    pub lake_versions_version: Option<u64>,
    /// Set when the Delta lake holds a newer lake version: this push stopped before writing
    /// anything the newer one has (tables it committed before it saw that stay valid versions).
    pub superseded_by: Option<i64>,
    /// Bytes sent to the store.
    pub bytes_uploaded: u64,
    /// Delta commits made (data tables and lake_versions).
    pub commits: usize,
    /// Wall time of the push.
    pub seconds: f64,
}

/// Progress of a push, for a progress bar.
pub trait PushObserver: Sync {
    /// The files to upload are known: how many, and their bytes.
    fn planned(&self, _files: usize, _bytes: u64) {}
    /// One file is in the store.
    fn uploaded(&self, _bytes: u64) {}
    /// One table is done.
    fn table_done(&self, _table: &TablePush) {}
}

/// No progress reports.
impl PushObserver for () {}

/// One part file of the local snapshot.
#[derive(Debug, Clone)]
struct PartFile {
    name: String,
    path: PathBuf,
    size: i64,
    rows: i64,
    modified_ms: i64,
}

/// One table's files in the local snapshot.
struct LocalTable {
    schema: TableSchema,
    files: Vec<PartFile>,
}

/// Pushes the lake's published snapshot to `target`, one Delta commit per changed table and one
/// lake_versions commit. See the crate documentation for the protocol.
pub fn push(lake: &Lake, target: &DeltaTarget, observer: &dyn PushObserver) -> Result<PushSummary, DeltaError> {
    let started = Instant::now();
    lake.ensure_version()?;
    let pinned = lake.pinned()?;
    let snapshot = pinned.snapshot_run().ok_or_else(|| DeltaError::Target {
        target: lake.root().display().to_string(),
        message: "nothing is published in this lake yet: index it first".into(),
    })?;
    let lake_version = pinned.version();
    let mut local = BTreeMap::new();
    for table in pinned.published_tables()? {
        let Ok(schema) = TableSchema::load(&table) else { continue };
        let files = pinned.table_files(&table)?.iter().map(|p| part_file(p)).collect::<Result<Vec<_>, _>>()?;
        local.insert(table, LocalTable { schema, files });
    }
    let mut summary = crate::block_on(target.spelled(), push_async(target, &local, lake_version as i64, &snapshot, observer))??;
    summary.seconds = started.elapsed().as_secs_f64();
    Ok(summary)
}

fn part_file(path: &Path) -> Result<PartFile, DeltaError> {
    let meta = std::fs::metadata(path).map_err(|source| DeltaError::Io { path: path.to_path_buf(), source })?;
    let rows = open_parquet(path)?.metadata().file_metadata().num_rows();
    let modified_ms = meta.modified().ok().and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok()).map_or(0, |d| d.as_millis() as i64);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(PartFile { name, path: path.to_path_buf(), size: meta.len() as i64, rows, modified_ms })
}

async fn push_async(target: &DeltaTarget, local: &BTreeMap<String, LocalTable>, lake_version: i64, snapshot: &str, observer: &dyn PushObserver) -> Result<PushSummary, DeltaError> {
    let mut summary = PushSummary {
        target: target.url().to_string(),
        lake_version: lake_version as u64,
        snapshot: snapshot.to_string(),
        tables: Vec::new(),
        lake_versions_version: None,
        superseded_by: None,
        bytes_uploaded: 0,
        commits: 0,
        seconds: 0.0,
    };
    // A newer lake version anywhere means this snapshot is stale: writing it would take rows
    // away that the newer one has.
    let mut loaded = BTreeMap::new();
    let mut newest = versions::pushed_version(target).await?;
    for table in local.keys() {
        let t = target.load(table, None).await?;
        if let Some(t) = &t {
            newest = newest.max(txn_version(t).await?);
        }
        loaded.insert(table.clone(), t);
    }
    if newest > lake_version {
        summary.superseded_by = Some(newest);
        return Ok(summary);
    }

    // Upload every file some table lacks, before any commit names one.
    let mut wanted: Vec<(String, &PartFile)> = Vec::new();
    for (table, lt) in local {
        let present = loaded.get(table).and_then(|t| t.as_ref()).map(current_files).transpose()?.unwrap_or_default();
        wanted.extend(lt.files.iter().filter(|f| !present.contains_key(&f.name)).map(|f| (table.clone(), f)));
    }
    observer.planned(wanted.len(), wanted.iter().map(|(_, f)| f.size as u64).sum());
    let sent: Vec<(String, u64)> = futures::stream::iter(wanted.iter().map(|(table, file)| async move {
        let bytes = upload(target, table, file).await?;
        observer.uploaded(file.size as u64);
        Ok::<_, DeltaError>((table.clone(), bytes))
    }))
    .buffer_unordered(UPLOADS_IN_FLIGHT)
    .try_collect()
    .await?;
    let mut sent_per_table: HashMap<String, u64> = HashMap::new();
    for (table, bytes) in sent {
        *sent_per_table.entry(table).or_default() += bytes;
        summary.bytes_uploaded += bytes;
    }

    for (table, lt) in local {
        let commit_started = Instant::now();
        let mut pushed = match commit_table(target, table, lt, loaded.remove(table).flatten(), lake_version, snapshot).await? {
            Ok(pushed) => pushed,
            Err(newer) => {
                summary.superseded_by = Some(newer);
                return Ok(summary);
            }
        };
        pushed.commit_ms = commit_started.elapsed().as_secs_f64() * 1e3;
        pushed.bytes_uploaded = sent_per_table.get(table).copied().unwrap_or(0);
        if pushed.outcome == "committed" {
            summary.commits += 1;
        }
        observer.table_done(&pushed);
        summary.tables.push(pushed);
    }

    let rows: Vec<TableAt> = summary.tables.iter().map(|t| TableAt { table: t.table.clone(), version: t.delta_version as i64, rows: t.rows, files: t.files as i64 }).collect();
    let recorded = versions::record(target, lake_version, snapshot, &rows).await?;
    summary.lake_versions_version = Some(recorded.version);
    summary.commits += usize::from(recorded.committed);
    summary.superseded_by = recorded.newer;
    Ok(summary)
}

/// motionlake's transaction version in `table` (0 when it has none).
pub(crate) async fn txn_version(table: &DeltaTable) -> Result<i64, DeltaError> {
    let wrap = |source| DeltaError::Delta { table: table.table_url().to_string(), source };
    let state = table.snapshot().map_err(wrap)?;
    Ok(state.transaction_version(table.log_store().as_ref(), APP_ID).await.map_err(wrap)?.unwrap_or(0))
}

/// The files of a loaded table: name → size.
fn current_files(table: &DeltaTable) -> Result<HashMap<String, i64>, DeltaError> {
    let wrap = |source| DeltaError::Delta { table: table.table_url().to_string(), source };
    let state = table.snapshot().map_err(wrap)?;
    Ok(state.log_data().iter().map(|f| (f.path().into_owned(), f.size())).collect())
}

/// Sends one part file to `<table>/<name>` unless an object of its size is already there (a
/// rerun after a kill). Returns the bytes sent.
async fn upload(target: &DeltaTarget, table: &str, file: &PartFile) -> Result<u64, DeltaError> {
    let path = target.object_path(table, &file.name)?;
    let store = target.store();
    let store_err = |source| DeltaError::Store { path: path.to_string(), source };
    match store.head(&path).await {
        Ok(meta) if meta.size == file.size as u64 => return Ok(0),
        Ok(_) | Err(object_store::Error::NotFound { .. }) => {}
        Err(e) => return Err(store_err(e)),
    }
    let read_err = |source| DeltaError::Io { path: file.path.clone(), source };
    if file.size as usize <= PART_BYTES {
        let bytes = tokio::fs::read(&file.path).await.map_err(read_err)?;
        store.put(&path, bytes.into()).await.map_err(store_err)?;
    } else {
        use tokio::io::AsyncReadExt;
        let mut reader = tokio::fs::File::open(&file.path).await.map_err(read_err)?;
        let mut writer = WriteMultipart::new_with_chunk_size(store.put_multipart(&path).await.map_err(store_err)?, PART_BYTES);
        let mut buf = vec![0u8; 4 << 20];
        let streamed = async {
            loop {
                let n = reader.read(&mut buf).await.map_err(read_err)?;
                if n == 0 {
                    break;
                }
                writer.wait_for_capacity(4).await.map_err(store_err)?;
                writer.write(&buf[..n]);
            }
            writer.wait_for_capacity(0).await.map_err(store_err)
        }
        .await;
        // A failed upload is aborted, so the store keeps (and bills) no orphaned parts; `finish`
        // aborts by itself only when the completion fails.
        if let Err(e) = streamed {
            let _ = writer.abort().await;
            return Err(e);
        }
        writer.finish().await.map_err(store_err)?;
    }
    Ok(file.size as u64)
}

/// Commits one table's change, planning it again on the newest version after each lost race.
/// `Ok(Err(newer))` when the table already holds the newer lake version `newer`.
async fn commit_table(target: &DeltaTarget, table: &str, local: &LocalTable, mut loaded: Option<DeltaTable>, lake_version: i64, snapshot: &str) -> Result<Result<TablePush, i64>, DeltaError> {
    let url = target.table_url(table)?.to_string();
    let wrap = |source| DeltaError::Delta { table: url.clone(), source };
    let files: HashMap<&str, &PartFile> = local.files.iter().map(|f| (f.name.as_str(), f)).collect();
    let mut pushed = TablePush {
        table: table.to_string(),
        outcome: "committed",
        delta_version: 0,
        files_added: 0,
        files_removed: 0,
        bytes_uploaded: 0,
        files: local.files.len(),
        rows: local.files.iter().map(|f| f.rows).sum(),
        attempts: 0,
        commit_ms: 0.0,
    };
    let desired = crate::schema::delta_schema(&local.schema).map_err(wrap)?;
    while pushed.attempts < MAX_ATTEMPTS {
        pushed.attempts += 1;
        let t = match loaded.take() {
            Some(t) => t,
            None => match target.load(table, None).await? {
                Some(t) => t,
                None => create(target, table, &local.schema).await?,
            },
        };
        let version = t.version().unwrap_or(0);
        let have_txn = txn_version(&t).await?;
        if have_txn > lake_version {
            // A push of a newer lake version got here first: this one must stop, not undo it.
            return Ok(Err(have_txn));
        }
        if have_txn == lake_version {
            return Ok(Ok(TablePush { outcome: "already-pushed", delta_version: version, ..pushed }));
        }
        let current = current_files(&t)?;
        for (name, size) in &current {
            if let Some(f) = files.get(name.as_str()) {
                if f.size != *size {
                    return Err(DeltaError::Foreign { table: url.clone(), file: name.clone(), theirs: *size, ours: f.size });
                }
            }
        }
        let state = t.snapshot().map_err(wrap)?;
        let schema_changed = !crate::schema::same_columns(state.schema().as_ref(), &desired);
        let now = now_ms();
        let removes: Vec<Action> = current
            .iter()
            .filter(|(name, _)| !files.contains_key(name.as_str()))
            .map(|(name, size)| {
                Action::Remove(Remove {
                    path: name.clone(),
                    data_change: true,
                    deletion_timestamp: Some(now),
                    extended_file_metadata: Some(true),
                    partition_values: Some(HashMap::new()),
                    size: Some(*size),
                    ..Default::default()
                })
            })
            .collect();
        let adds: Vec<Action> = local
            .files
            .iter()
            .filter(|f| !current.contains_key(&f.name))
            .map(|f| {
                Action::Add(Add {
                    path: f.name.clone(),
                    partition_values: HashMap::new(),
                    size: f.size,
                    modification_time: f.modified_ms,
                    data_change: true,
                    stats: Some(serde_json::json!({ "numRecords": f.rows }).to_string()),
                    ..Default::default()
                })
            })
            .collect();
        if adds.is_empty() && removes.is_empty() && !schema_changed {
            return Ok(Ok(TablePush { outcome: "unchanged", delta_version: version, ..pushed }));
        }
        pushed.files_added = adds.len();
        pushed.files_removed = removes.len();
        let mut actions = Vec::with_capacity(adds.len() + removes.len() + 1);
        if schema_changed {
            let metadata = state.metadata().clone().with_schema(&desired).map_err(|e| DeltaError::Delta { table: url.clone(), source: e.into() })?;
            actions.push(Action::Metadata(metadata));
        }
        actions.extend(removes);
        actions.extend(adds);
        let mode = if pushed.files_removed > 0 { SaveMode::Overwrite } else { SaveMode::Append };
        if let Some(version) = commit(&t, actions, mode, lake_version, snapshot, pushed.attempts).await? {
            return Ok(Ok(TablePush { delta_version: version, ..pushed }));
        }
    }
    Err(DeltaError::Contended { table: url, attempts: pushed.attempts })
}

/// Commits `actions` to the loaded table `t` as lake version `lake_version` and returns the new
/// Delta version, or `None` after a short wait (longer with each `attempt`) when another writer
/// committed first and the change must be planned again on its version.
pub(crate) async fn commit(t: &DeltaTable, actions: Vec<Action>, mode: SaveMode, lake_version: i64, snapshot: &str, attempt: usize) -> Result<Option<u64>, DeltaError> {
    let wrap = |source| DeltaError::Delta { table: t.table_url().to_string(), source };
    let state = t.snapshot().map_err(wrap)?;
    let operation = DeltaOperation::Write { mode, partition_by: None, predicate: None };
    match CommitBuilder::from(commit_properties(lake_version, snapshot)).with_actions(actions).build(Some(state), t.log_store(), operation).await {
        Ok(done) => Ok(Some(done.version())),
        Err(e) if lost_race(&e) => {
            tokio::time::sleep(std::time::Duration::from_millis(50 << attempt.min(6))).await;
            Ok(None)
        }
        Err(e) => Err(wrap(e)),
    }
}

/// The commit's application transaction (this lake version) and the snapshot it came from.
pub(crate) fn commit_properties(lake_version: i64, snapshot: &str) -> CommitProperties {
    CommitProperties::default()
        .with_application_transaction(Transaction::new(APP_ID, lake_version))
        .with_metadata([("motionlake.snapshot".to_string(), serde_json::json!(snapshot)), ("motionlake.lakeVersion".to_string(), serde_json::json!(lake_version))])
}

/// Creates an empty Delta table with the table's schema (or loads the one a concurrent push just
/// created).
pub(crate) async fn create(target: &DeltaTarget, table: &str, schema: &TableSchema) -> Result<DeltaTable, DeltaError> {
    let url = target.table_url(table)?;
    let wrap = |source| DeltaError::Delta { table: url.to_string(), source };
    let made = CreateBuilder::new()
        .with_log_store(target.log_store(table)?)
        .with_location(url.as_str())
        .with_table_name(table)
        .with_comment(schema.description.clone())
        .with_columns(crate::schema::delta_fields(schema))
        .with_save_mode(SaveMode::Ignore)
        .await;
    match made {
        Ok(t) => Ok(t),
        Err(e) if lost_race(&e) => target.load(table, None).await?.ok_or_else(|| wrap(e)),
        Err(e) => Err(wrap(e)),
    }
}

/// Whether a commit failed only because another writer committed first.
pub(crate) fn lost_race(e: &DeltaTableError) -> bool {
    matches!(
        e,
        DeltaTableError::VersionAlreadyExists(_)
            | DeltaTableError::Transaction { source: TransactionError::CommitConflict(_) | TransactionError::VersionAlreadyExists(_) | TransactionError::MaxCommitAttempts(_) }
    )
}

pub(crate) fn now_ms() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as i64)
}
