//! Vacuum and checkpoints of a Delta lake motionlake pushed to.

use deltalake_core::operations::vacuum::VacuumMode;
use serde::Serialize;

use crate::target::DeltaTarget;
use crate::versions::{self, LAKE_VERSIONS};
use crate::DeltaError;

/// What vacuum did to one table.
#[derive(Debug, Clone, Serialize)]
pub struct TableVacuum {
    /// The table.
    pub table: String,
    /// Files deleted (or, in a dry run, that would be).
    pub files_deleted: Vec<String>,
    /// Whether a checkpoint of the newest version was written.
    pub checkpointed: bool,
}

/// For every table the newest lake version names, and lake_versions itself: deletes the files
/// that no version younger than `retain` reads (removed ones, and uploads a killed push never
/// committed), then writes a checkpoint so that readers replay a short log.
pub fn vacuum(target: &DeltaTarget, retain: std::time::Duration, dry_run: bool) -> Result<Vec<TableVacuum>, DeltaError> {
    let mut tables: Vec<String> = versions::resolve(target, &crate::AsOf::Newest)?.map(|v| v.tables.into_iter().map(|t| t.table).collect()).unwrap_or_default();
    tables.push(LAKE_VERSIONS.to_string());
    crate::block_on(target.spelled(), async {
        let mut done = Vec::new();
        for table in tables {
            let Some(t) = target.load(&table, None).await? else { continue };
            let url = t.table_url().to_string();
            let wrap = |source| DeltaError::Delta { table: url.clone(), source };
            let retention = chrono::Duration::from_std(retain).unwrap_or(chrono::Duration::MAX);
            // Full mode lists the directory, so uploads no log entry names are found as well.
            let (t, metrics) = t.vacuum().with_retention_period(retention).with_enforce_retention_duration(false).with_mode(VacuumMode::Full).with_dry_run(dry_run).await.map_err(wrap)?;
            let checkpointed = !dry_run;
            if checkpointed {
                deltalake_core::checkpoints::create_checkpoint(&t, None).await.map_err(wrap)?;
            }
            done.push(TableVacuum { table, files_deleted: metrics.files_deleted, checkpointed });
        }
        Ok(done)
    })?
}
