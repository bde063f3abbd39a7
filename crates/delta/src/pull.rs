//! Pulling one lake version out of a Delta lake into a local lake: time travel for every
//! motionlake command (`query`, `render`, `view`, `eval`, `graph`, ...), not only for Delta readers.
//!
//! Input: a [`DeltaTarget`] and a lake version (the newest when none). Output: a local lake whose
//! one published snapshot holds exactly the part files each table had at that version, byte for
//! byte, published with the lake's own atomic rename.

use std::path::Path;

use motionlake_lake::lake::{write_atomic, Lake};
use object_store::ObjectStoreExt;
use serde::Serialize;

use crate::target::DeltaTarget;
use crate::versions;
use crate::DeltaError;

/// What a pull wrote.
#[derive(Debug, Clone, Serialize)]
pub struct PullSummary {
    /// The lake version pulled.
    pub lake_version: i64,
    /// The snapshot it was pushed from.
    pub snapshot: String,
    /// Tables written.
    pub tables: usize,
    /// Part files downloaded.
    pub files: usize,
    /// Bytes downloaded.
    pub bytes: u64,
    /// Rows, as lake_versions recorded them.
    pub rows: i64,
}

/// Writes lake version `lake_version` (the newest when `None`) of `target` into the lake at
/// `dir`, which must not hold a published snapshot yet (a pull never mixes two lakes).
pub fn pull(target: &DeltaTarget, lake_version: Option<i64>, dir: &Path) -> Result<PullSummary, DeltaError> {
    let fail = |message: String| DeltaError::Target { target: target.spelled().to_string(), message };
    let Some(version) = versions::resolve(target, lake_version)? else {
        return Err(fail(match lake_version {
            Some(v) => format!("has no lake version {v} (`motionlake delta log` lists them)"),
            None => "has no lake version yet: push one first".into(),
        }));
    };
    let lake = Lake::open(dir)?;
    if lake.current_run().is_some() {
        return Err(DeltaError::Target { target: dir.display().to_string(), message: "already holds a lake; pull into a new directory".into() });
    }
    // Names from the store become local paths: only the lake's own tables and plain file names.
    for t in &version.tables {
        if motionlake_lake::lake::schema::TableSchema::load(&t.table).is_err() {
            return Err(fail(format!("lake version {} names a table '{}' this motionlake does not have", version.lake_version, t.table)));
        }
    }
    let names: Vec<&str> = version.tables.iter().map(|t| t.table.as_str()).collect();
    let snapshot = lake.begin_snapshot(&lake.fresh_run_id(), &names)?;
    let mut summary = PullSummary { lake_version: version.lake_version, snapshot: version.snapshot.clone(), tables: 0, files: 0, bytes: 0, rows: 0 };
    crate::block_on(target.spelled(), async {
        for t in &version.tables {
            let table = target.load(&t.table, Some(t.version as u64)).await?.ok_or_else(|| fail(format!("table {} is missing", t.table)))?;
            let url = table.table_url().to_string();
            let state = table.snapshot().map_err(|source| DeltaError::Delta { table: url.clone(), source })?;
            let files: Vec<String> = state.log_data().iter().map(|f| f.path().into_owned()).collect();
            for name in files {
                if !plain_part_name(&name) {
                    return Err(DeltaError::Corrupt { path: url.clone(), message: format!("the log names '{name}', which is not a part file of this table's directory") });
                }
                let path = target.object_path(&t.table, &name)?;
                let store_err = |source| DeltaError::Store { path: path.to_string(), source };
                let bytes = target.store().get(&path).await.map_err(store_err)?.bytes().await.map_err(store_err)?;
                write_atomic(&snapshot.table_dir(&t.table).join(&name), &bytes)?;
                summary.files += 1;
                summary.bytes += bytes.len() as u64;
            }
            summary.tables += 1;
            summary.rows += t.rows;
        }
        Ok::<_, DeltaError>(())
    })??;
    snapshot.publish()?;
    Ok(summary)
}

/// A file directly in the table's directory: no separators, no `..`, a `.parquet` name.
fn plain_part_name(name: &str) -> bool {
    !name.is_empty() && !name.contains(['/', '\\']) && !name.starts_with('.') && name.ends_with(".parquet")
}

#[cfg(test)]
mod tests {
    use super::plain_part_name;

    #[test]
    fn only_plain_part_names_become_local_files() {
        assert!(plain_part_name("part-20261225T063429Z-1599-914-w0-00000.parquet"));
        for bad in ["../escape.parquet", "sub/dir.parquet", "..parquet", ".hidden.parquet", "part.json", "", "a\\b.parquet"] {
            assert!(!plain_part_name(bad), "{bad}");
        }
    }
}
