//! Pulling one lake version out of a Delta lake into a local lake: time travel for every
//! motionlake command (`query`, `render`, `view`, `eval`, `graph`, ...), not only for Delta readers.
//!
//! Input: a [`DeltaTarget`] and an [`AsOf`]. Output: a local lake whose one published snapshot
//! holds exactly the part files each table had at that lake version, byte for byte, published
//! with the lake's own atomic rename.
//!
//! [`cached`] keeps such lakes under a cache directory, one per pushed version, for commands that
//! read a Delta lake directly (`query --lake s3://... --as-of ...`): a version already there is
//! read without a request, and a part file an earlier version already brought is linked, not
//! downloaded again (a part file's name always means the same bytes, see [`crate::push`]).

use std::fs;
use std::path::{Path, PathBuf};

use motionlake_lake::lake::{write_atomic, Lake};
use object_store::ObjectStoreExt;
use serde::Serialize;

use crate::as_of::AsOf;
use crate::target::DeltaTarget;
use crate::versions::{self, LakeVersion};
use crate::DeltaError;

/// What a pull wrote.
#[derive(Debug, Clone, Serialize)]
pub struct PullSummary {
    /// The lake version pulled.
    pub lake_version: i64,
    /// The snapshot it was pushed from.
    pub snapshot: String,
    /// When it was pushed.
    pub pushed_at: String,
    /// Tables written.
    pub tables: usize,
    /// Part files downloaded.
    pub files: usize,
    /// Bytes downloaded.
    pub bytes: u64,
    /// Part files linked from a version cached before instead of downloaded ([`cached`]).
    pub reused: usize,
    /// Whether the version was in the cache already, so nothing was read from the store.
    pub cached: bool,
    /// Rows, as lake_versions recorded them.
    pub rows: i64,
}

/// Writes the lake version `as_of` names into the lake at `dir`, which must not hold a published
/// snapshot yet (a pull never mixes two lakes).
pub fn pull(target: &DeltaTarget, as_of: &AsOf, dir: &Path) -> Result<PullSummary, DeltaError> {
    let version = resolve(target, as_of)?;
    if Lake::open(dir)?.current_run().is_some() {
        return Err(DeltaError::Target { target: dir.display().to_string(), message: "already holds a lake; pull into a new directory".into() });
    }
    pull_version(target, &version, dir, &[])
}

/// The lake version `as_of` names, as a local lake under `cache` (pulled there first unless an
/// earlier call did): returns its directory, which no later call changes.
///
/// Each Delta lake gets its own directory under `cache`, named after its URL, and each lake
/// version one inside it, named after the version and its snapshot. Two processes that pull the
/// same version at once both download it; the second publication replaces the first with the
/// same files.
pub fn cached(target: &DeltaTarget, as_of: &AsOf, cache: &Path) -> Result<(PathBuf, PullSummary), DeltaError> {
    let version = resolve(target, as_of)?;
    let home = cache.join(cache_name(target.url().as_str()));
    let dir = home.join(format!("v{:06}-{}", version.lake_version, safe_name(&version.snapshot)));
    if Lake::open(&dir)?.current_run().is_some() {
        return Ok((dir, PullSummary { cached: true, ..summary_of(&version) }));
    }
    let earlier: Vec<PathBuf> = fs::read_dir(&home)
        .map_err(|source| DeltaError::Io { path: home.clone(), source })?
        .flatten()
        .map(|e| e.path())
        .filter(|p| *p != dir && Lake::open(p).is_ok_and(|l| l.current_run().is_some()))
        .collect();
    let summary = pull_version(target, &version, &dir, &earlier)?;
    Ok((dir, summary))
}

fn resolve(target: &DeltaTarget, as_of: &AsOf) -> Result<LakeVersion, DeltaError> {
    versions::resolve(target, as_of)?.ok_or_else(|| DeltaError::Target {
        target: target.spelled().to_string(),
        message: match as_of {
            AsOf::Newest => "has no lake version yet: push one first".into(),
            AsOf::Version(v) => format!("has no lake version {v} (`motionlake delta log` lists them)"),
            AsOf::Time(t) => format!("has no lake version pushed at or before {t} (`motionlake delta log` lists them)"),
        },
    })
}

/// What pulling `version` gives, before any file is downloaded or linked.
fn summary_of(version: &LakeVersion) -> PullSummary {
    PullSummary {
        lake_version: version.lake_version,
        snapshot: version.snapshot.clone(),
        pushed_at: version.pushed_at.clone(),
        tables: version.tables.len(),
        files: 0,
        bytes: 0,
        reused: 0,
        rows: version.tables.iter().map(|t| t.rows).sum(),
        cached: false,
    }
}

/// A directory name for a Delta lake's URL: readable, and unique by a hash of the whole URL.
fn cache_name(url: &str) -> String {
    // FNV-1a: stable across Rust releases, unlike the std hasher.
    let hash = url.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    let readable: String = safe_name(url.split_once("://").map_or(url, |(_, rest)| rest)).chars().take(60).collect();
    format!("{readable}-{hash:016x}")
}

/// `name` with every character outside `[A-Za-z0-9._-]` as `_`, never starting with a dot.
fn safe_name(name: &str) -> String {
    let s: String = name.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') { c } else { '_' }).collect();
    s.trim_start_matches('.').to_string()
}

/// Writes `version` into the (unpublished) lake at `dir`, linking part files found at the same
/// name and size in one of the lakes `earlier` instead of downloading them.
fn pull_version(target: &DeltaTarget, version: &LakeVersion, dir: &Path, earlier: &[PathBuf]) -> Result<PullSummary, DeltaError> {
    let fail = |message: String| DeltaError::Target { target: target.spelled().to_string(), message };
    let lake = Lake::open(dir)?;
    // Names from the store become local paths: only the lake's own tables and plain file names.
    for t in &version.tables {
        if motionlake_lake::lake::schema::TableSchema::load(&t.table).is_err() {
            return Err(fail(format!("lake version {} names a table '{}' this motionlake does not have", version.lake_version, t.table)));
        }
    }
    let names: Vec<&str> = version.tables.iter().map(|t| t.table.as_str()).collect();
    let snapshot = lake.begin_snapshot(&lake.fresh_run_id(), &names)?;
    let mut summary = summary_of(version);
    crate::block_on(target.spelled(), async {
        for t in &version.tables {
            let table = target.load(&t.table, Some(t.version as u64)).await?.ok_or_else(|| fail(format!("table {} is missing", t.table)))?;
            let url = table.table_url().to_string();
            let state = table.snapshot().map_err(|source| DeltaError::Delta { table: url.clone(), source })?;
            let files: Vec<(String, i64)> = state.log_data().iter().map(|f| (f.path().into_owned(), f.size())).collect();
            for (name, size) in files {
                if !plain_part_name(&name) {
                    return Err(DeltaError::Corrupt { path: url.clone(), message: format!("the log names '{name}', which is not a part file of this table's directory") });
                }
                let local = snapshot.table_dir(&t.table).join(&name);
                if let Some(have) = earlier.iter().map(|e| e.join(&t.table).join(&name)).find(|p| fs::metadata(p).is_ok_and(|m| m.len() as i64 == size)) {
                    // A copy (where links fail) goes through write_atomic: a cached version is
                    // trusted from its publication on, so its files must be whole and synced.
                    if fs::hard_link(&have, &local).is_ok() || fs::read(&have).ok().is_some_and(|b| write_atomic(&local, &b).is_ok()) {
                        summary.reused += 1;
                        continue;
                    }
                }
                let path = target.object_path(&t.table, &name)?;
                let store_err = |source| DeltaError::Store { path: path.to_string(), source };
                let bytes = target.store().get(&path).await.map_err(store_err)?.bytes().await.map_err(store_err)?;
                write_atomic(&local, &bytes)?;
                summary.files += 1;
                summary.bytes += bytes.len() as u64;
            }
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
    use super::{cache_name, plain_part_name, safe_name};

    #[test]
    fn only_plain_part_names_become_local_files() {
        assert!(plain_part_name("part-20261225T063429Z-1599-914-w0-00000.parquet"));
        for bad in ["../escape.parquet", "sub/dir.parquet", "..parquet", ".hidden.parquet", "part.json", "", "a\\b.parquet"] {
            assert!(!plain_part_name(bad), "{bad}");
        }
    }

    #[test]
    fn cache_names_are_plain_and_tell_urls_apart() {
        let a = cache_name("s3://studio/mocap/lake/");
        assert!(a.starts_with("studio_mocap_lake_-"), "{a}");
        assert_ne!(a, cache_name("s3://studio/mocap/lake2/"));
        assert_ne!(a, cache_name("gs://studio/mocap/lake/"));
        assert_eq!(a, cache_name("s3://studio/mocap/lake/"));
        assert_eq!(safe_name("../x/y"), "_x_y");
        assert!(!cache_name("file:///../../etc").contains('/'));
    }
}
