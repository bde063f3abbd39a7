//! The lake as Delta Lake tables, on a local path or in object storage (S3, GCS, Azure).
//!
//! The local lake (`motionlake_lake::lake`) stays where motionlake writes: part files, snapshots
//! and one atomic rename per publication. A *push* ([`push`]) copies one published snapshot
//! into a Delta lake: one Delta table per lake table, plus [`LAKE_VERSIONS`], which says which
//! version of each Delta table makes up each version of the lake. Spark, Databricks, Trino,
//! DuckDB (`delta_scan`), polars (`scan_delta`) and the `deltalake` wheel read those tables.
//!
//! The protocol (docs/delta.md):
//! - Every data table gets one commit per lake version that changes it: the part files it gained
//!   (`add`) and lost (`remove`), with the application transaction (`txn`) `motionlake` =
//!   the lake's publication number ([`motionlake_lake::lake::Lake::version`]). A part file is
//!   never rewritten, so a file name means the same bytes in every copy.
//! - [`LAKE_VERSIONS`] is committed last, with the same transaction version. Readers that want
//!   one consistent lake take its newest `lake_version` and read each table at its
//!   `table_version`; readers of one table read its newest version.
//! - A push that finds a table's transaction version at or past its own skips that table, so a
//!   retried push is a no-op and an older snapshot never overwrites a newer one. A commit that
//!   loses a race to another writer is planned again on the new version and retried.

pub mod as_of;
pub mod pull;
pub mod push;
pub mod schema;
pub mod target;
pub mod vacuum;
pub mod versions;

pub use as_of::AsOf;
pub use pull::{cached, pull, PullSummary};
pub use push::{push, PushSummary, TablePush};
pub use target::DeltaTarget;
pub use versions::{LakeVersion, LAKE_VERSIONS};

use std::path::PathBuf;

/// The application id of motionlake's transactions in every Delta table it writes.
pub const APP_ID: &str = "motionlake";

/// What can go wrong pushing to, or reading, a Delta lake.
#[derive(Debug, thiserror::Error)]
pub enum DeltaError {
    /// The target is not a path or a URL this build can write.
    #[error("{target}: {message}")]
    Target {
        /// The target as given.
        target: String,
        /// Why it cannot be used.
        message: String,
    },
    /// The local lake could not be read.
    #[error(transparent)]
    Lake(#[from] motionlake_lake::lake::LakeError),
    /// A table's schema file could not be read (a bug: they are compiled in).
    #[error(transparent)]
    Schema(#[from] motionlake_lake::lake::schema::SchemaError),
    /// delta-rs refused or failed an operation.
    #[error("Delta table {table}: {source}")]
    Delta {
        /// The table's URL.
        table: String,
        /// delta-rs' error.
        source: deltalake_core::DeltaTableError,
    },
    /// Reading from or writing to the object store failed.
    #[error("{path}: {source}")]
    Store {
        /// The object's path in the store.
        path: String,
        /// The store's error.
        source: object_store::Error,
    },
    /// A local file could not be read.
    #[error("reading {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The Delta table holds a file of the same name with other bytes: it is a copy of another lake.
    #[error("Delta table {table} has a file {file} of {theirs} bytes where this lake's is {ours}: it is not a copy of this lake; push to another location")]
    Foreign {
        /// The table's URL.
        table: String,
        /// The part file's name.
        file: String,
        /// Its size in the Delta table.
        theirs: i64,
        /// Its size in the local lake.
        ours: i64,
    },
    /// Other writers kept committing: every attempt lost its race.
    #[error("Delta table {table}: gave up after {attempts} attempts, each lost to a concurrent commit")]
    Contended {
        /// The table's URL.
        table: String,
        /// Attempts made.
        attempts: usize,
    },
    /// A file of the lake_versions table is not what this version of motionlake writes.
    #[error("{path}: {message}")]
    Corrupt {
        /// The object.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// Runs `future` to completion on a runtime of this call's own: the library's API is blocking,
/// like the rest of motionlake's stages.
pub(crate) fn block_on<F: std::future::Future>(target: &str, future: F) -> Result<F::Output, DeltaError> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(4)
        .enable_all()
        .build()
        .map_err(|e| DeltaError::Target { target: target.to_string(), message: format!("starting the I/O runtime: {e}") })?;
    Ok(runtime.block_on(future))
}
