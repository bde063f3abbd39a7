//! The commit step: staged shards become one published snapshot.
//!
//! Under the lake's lock, each table is carried into a new snapshot without the rows of the
//! retracted source files (copy-on-write per part file), the shards' part files are linked in,
//! skeletons are deduplicated and pruned to those still used, and the manifest is rewritten.
//! One rename publishes it all; the shard directories are removed only after that, so a commit
//! killed half way can simply be run again.
//!
//! Commits of runs that staged at the same time do not need each other's plans: everything is
//! keyed by the file's identity (`source_key`). A commit retracts the rows of every file it read
//! or found deleted, whoever wrote them, so the last commit of a file wins and no file's rows are
//! ever doubled; files it did not read keep whatever the lake has when it commits.
//!
//! A commit also keeps every take's identity true: rows of a relocated file get its new path,
//! and a row whose id is not the one its identity gives (written before identities existed, or
//! relocated to another identity) gets the right id, in every table keyed by take. A row that
//! the manifest places elsewhere than the row says (one file indexed under two spellings of its
//! ROOT before identities existed) is a stale twin, and goes.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use arrow_array::{Array, BooleanArray, StringArray};

use super::{sequence_id, staging, IndexError, IndexSummary, Relocation, ShardPlan, TABLES};
use crate::lake::clock::new_run_id;
use crate::lake::manifest::{self, ManifestRow, MANIFEST};
use crate::lake::retract::{carry_changed, RowChanges};
use crate::lake::{file_batches, projected_batches, read, Lake, LakeError, TableSchema, WriteLock, META_DIR};

/// The plan file a stage writes last; a shard directory without it is incomplete.
pub(crate) const PLAN_FILE: &str = "shard.json";

/// A staged shard found on disk.
struct Staged {
    dir: PathBuf,
    plan: ShardPlan,
}

fn io<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(std::io::Error) -> IndexError + 'a {
    move |source| IndexError::Lake(LakeError::Io { op, path: path.to_path_buf(), source })
}

/// Every staged shard, checked to form one complete set.
fn staged_shards(lake: &Lake) -> Result<Vec<Staged>, IndexError> {
    let root = lake.root().join(META_DIR).join("shards");
    let mut found = Vec::new();
    let mut incomplete = Vec::new();
    if root.exists() {
        for entry in std::fs::read_dir(&root).map_err(io("listing", &root))?.flatten() {
            let dir = entry.path();
            let plan_path = dir.join(PLAN_FILE);
            match std::fs::read(&plan_path) {
                Ok(bytes) => {
                    let plan: ShardPlan = serde_json::from_slice(&bytes)
                        .map_err(|e| IndexError::Shards(format!("{}: not a shard plan ({e}); remove the directory and stage that shard again", plan_path.display())))?;
                    found.push(Staged { dir, plan });
                }
                Err(_) => incomplete.push(entry.file_name().to_string_lossy().into_owned()),
            }
        }
    }
    found.sort_by_key(|s| s.plan.index);
    let Some(first) = found.first() else {
        let hint = if incomplete.is_empty() { String::new() } else { format!(" ({} still staging or killed: {})", incomplete.len(), incomplete.join(", ")) };
        return Err(IndexError::Shards(format!("no staged shards in {}{hint}; run `motionlake index --shard K/N` first", root.display())));
    };
    let n = first.plan.count;
    if let Some(other) = found.iter().find(|s| s.plan.count != n) {
        return Err(IndexError::Shards(format!(
            "staged shards disagree on N ({} and {}); remove {} and stage one set",
            first.plan.shard,
            other.plan.shard,
            root.display()
        )));
    }
    let have: HashSet<u32> = found.iter().map(|s| s.plan.index).collect();
    let missing: Vec<String> = (1..=n).filter(|k| !have.contains(k)).map(|k| format!("{k}/{n}")).collect();
    if !missing.is_empty() {
        return Err(IndexError::Shards(format!("shards {} of {n} are not staged yet; commit when all are", missing.join(", "))));
    }
    if let Some(other) = found.iter().find(|s| s.plan.roots != first.plan.roots) {
        return Err(IndexError::Shards(format!("shards {} and {} crawled different roots", first.plan.shard, other.plan.shard)));
    }
    Ok(found)
}

/// Commits every staged shard into one published snapshot and returns the combined summary.
pub fn commit(lake_dir: &Path) -> Result<IndexSummary, IndexError> {
    let lake = Lake::open(lake_dir)?;
    let lock = lake.lock()?;
    let shards = staged_shards(&lake)?;
    commit_staged(&lake, lock, shards)
}

/// Commits the one run staged in `dir` (a whole run's private staging) by its `plan`.
pub(crate) fn commit_plan(lake: &Lake, dir: &Path, plan: ShardPlan) -> Result<IndexSummary, IndexError> {
    let lock = lake.lock()?;
    commit_staged(lake, lock, vec![Staged { dir: dir.to_path_buf(), plan }])
}

fn commit_staged(lake: &Lake, lock: WriteLock, shards: Vec<Staged>) -> Result<IndexSummary, IndexError> {
    let started = std::time::Instant::now();
    let lake = lake.live();
    let run_id = if shards.len() == 1 { shards[0].plan.summary.run_id.clone() } else { new_run_id() };
    // Every published table keyed by take loses the retracted takes' rows.
    let mut tables: Vec<String> = TABLES.iter().map(|t| t.to_string()).collect();
    tables.push(MANIFEST.to_string());
    for table in lake.published_tables()? {
        if tables.contains(&table) {
            continue;
        }
        if TableSchema::load(&table).is_ok_and(|s| s.columns.iter().any(|c| c.name == "sequence_id")) {
            tables.push(table);
        }
    }
    let names: Vec<&str> = tables.iter().map(String::as_str).collect();
    let snapshot = lake.begin_snapshot_locked(lock, &run_id, &names)?;
    // `retract` names every file read here, new ones included, not only those the plan knew:
    // another run that committed the same file since these shards were planned loses its copy
    // of the file's rows to this one, so each file's rows are there once. (Touched files, whose
    // rows stay, are not in it.)
    let retract_keys: HashSet<&str> = shards.iter().flat_map(|s| s.plan.retract.iter().map(String::as_str)).collect();
    let relocations = Relocations::of(&shards);
    let manifest_rows = final_manifest(&lake, &shards, &relocations)?;
    // The shards' new takes, and the skeletons they use: from the stage in memory, or in one
    // pass over the two columns of their sequences.
    let mut fresh_ids: HashSet<String> = HashSet::new();
    let mut fresh_skeletons: HashSet<String> = HashSet::new();
    for shard in &shards {
        if let Some(fresh) = &shard.plan.fresh {
            fresh_ids.extend(fresh.ids.iter().cloned());
            fresh_skeletons.extend(fresh.skeletons.iter().cloned());
            continue;
        }
        for path in parquet_files(&shard.dir.join("sequences"))? {
            for batch in projected_batches(&path, "sequences", &["sequence_id", "skeleton_id"])? {
                let ids = string_column(&batch, "sequences", "sequence_id")?;
                fresh_ids.extend((0..ids.len()).map(|i| ids.value(i).to_string()));
                let skeletons = string_column(&batch, "sequences", "skeleton_id")?;
                fresh_skeletons.extend((0..skeletons.len()).filter(|&i| skeletons.is_valid(i)).map(|i| skeletons.value(i).to_string()));
            }
        }
    }
    let old_sequences = read::take_identities(&lake)?;
    let changes = take_changes(&old_sequences, &retract_keys, &relocations, &manifest_rows, &fresh_ids);
    let renamed: HashMap<String, Vec<(&'static str, String)>> =
        changes.rows.iter().filter_map(|(old, row)| row.iter().find(|(c, _)| *c == "sequence_id").map(|id| (old.clone(), vec![id.clone()]))).collect();

    for table in &tables {
        if table == "skeletons" || table == MANIFEST {
            continue;
        }
        let schema = TableSchema::load(table)?;
        let mut writer = snapshot.writer(&schema, "kept");
        // `sequences` gets every changed column; the other tables only the new ids.
        let set = if table == "sequences" { &changes.rows } else { &renamed };
        let row_changes = RowChanges { drop: Some(&changes.drop), set: Some(set) };
        carry_changed(&snapshot, table, &lake.table_files(table)?, "sequence_id", &row_changes, &mut writer)?;
        writer.finish()?;
        if TABLES.contains(&table.as_str()) {
            for shard in &shards {
                snapshot.carry_over(table, &parquet_files(&shard.dir.join(table))?)?;
            }
        }
    }

    // Skeletons: the ones still used, each once (shards may have met the same rig).
    let mut used: HashSet<String> = old_sequences
        .iter()
        .filter(|s| !changes.drop.contains(&s.sequence_id) && !s.skeleton_id.is_empty())
        .map(|s| s.skeleton_id.clone())
        .collect();
    used.extend(fresh_skeletons);
    let skeletons = TableSchema::load("skeletons")?;
    let mut writer = snapshot.writer(&skeletons, "kept");
    let mut sources = lake.table_files("skeletons")?;
    for shard in &shards {
        sources.extend(parquet_files(&shard.dir.join("skeletons"))?);
    }
    // A file whose every row stays is linked as it is (a fresh lake's, a rerun's that changed
    // no rig); only the others are read whole and rewritten without the dropped rows.
    let mut owner: HashMap<String, usize> = HashMap::new();
    for (n, path) in sources.iter().enumerate() {
        let mut keep: Vec<bool> = Vec::new();
        for batch in projected_batches(path, "skeletons", &["skeleton_id"])? {
            let ids = string_column(&batch, "skeletons", "skeleton_id")?;
            keep.extend((0..ids.len()).map(|i| {
                let id = ids.value(i);
                used.contains(id) && *owner.entry(id.to_string()).or_insert(n) == n
            }));
        }
        if keep.is_empty() {
            continue;
        }
        if keep.iter().all(|&k| k) {
            snapshot.carry_over("skeletons", std::slice::from_ref(path))?;
            continue;
        }
        let mut at = 0;
        for batch in file_batches(path)? {
            let batch = batch?;
            let rows = batch.num_rows();
            let changed = || LakeError::Corrupt { table: "skeletons".into(), message: format!("{} changed while it was read", path.display()) };
            let mask: BooleanArray = keep.get(at..at + rows).ok_or_else(changed)?.iter().map(|&k| Some(k)).collect();
            at += rows;
            let kept = arrow_select::filter::filter_record_batch(&batch, &mask)
                .map_err(|e| LakeError::Corrupt { table: "skeletons".into(), message: e.to_string() })?;
            writer.write(&kept)?;
        }
    }
    writer.finish()?;
    // Every kept skeleton has its owner, and only those.
    let skeleton_count = owner.len() as u64;

    let schema = TableSchema::load(MANIFEST)?;
    let rows: Vec<ManifestRow> = manifest_rows.into_values().collect();
    let batch = manifest::batch(&schema.arrow(), &rows).map_err(|_| LakeError::SchemaMismatch { table: MANIFEST.into() })?;
    let mut writer = snapshot.writer(&schema, "0");
    writer.write(&batch)?;
    writer.finish()?;
    snapshot.publish()?;
    for shard in &shards {
        std::fs::remove_dir_all(&shard.dir).map_err(io("removing", &shard.dir))?;
        staging::remove_owner(&shard.dir)?;
    }

    let mut summary = shards[0].plan.summary.clone();
    for shard in &shards[1..] {
        summary.absorb(&shard.plan.summary);
    }
    summary.run_id = run_id;
    summary.shard = if shards.len() == 1 { shards[0].plan.shard.clone() } else { format!("{} shards", shards.len()) };
    summary.skeletons = skeleton_count;
    summary.ids_renamed = renamed.len() as u64;
    summary.seconds = shards.iter().map(|s| s.plan.summary.seconds).fold(0.0, f64::max) + started.elapsed().as_secs_f64();
    Ok(summary)
}

/// The manifest after the shards: old rows of untouched files (relocated where a shard found
/// them elsewhere), less the deleted ones, plus every row the shards made.
fn final_manifest(lake: &Lake, shards: &[Staged], relocations: &Relocations) -> Result<BTreeMap<String, ManifestRow>, IndexError> {
    let mut rows = BTreeMap::new();
    for (key, row) in manifest::read(lake)? {
        let moved = relocations.find(&key);
        match moved {
            Some((r, (to_key, to_path))) => {
                rows.insert(to_key.clone(), ManifestRow { source_key: to_key, source_path: to_path, root: r.to_root.clone(), ..row });
            }
            None => {
                rows.entry(key).or_insert(row);
            }
        }
    }
    for shard in shards {
        for key in &shard.plan.deleted {
            rows.remove(key);
        }
        for row in &shard.plan.manifest {
            rows.insert(row.source_key.clone(), row.clone());
        }
    }
    Ok(rows)
}

/// The shards' relocations by the identity they move, so a row finds its own in one lookup per
/// archive level (a nightly remount relocates every file).
struct Relocations<'a>(HashMap<&'a str, &'a Relocation>);

impl<'a> Relocations<'a> {
    fn of(shards: &'a [Staged]) -> Relocations<'a> {
        Relocations(shards.iter().flat_map(|s| s.plan.relocate.iter()).map(|r| (r.from_key.as_str(), r)).collect())
    }

    /// The relocation that moves the row with identity `key` (its own, or its archive's), and
    /// the row's new (key, path).
    fn find(&self, key: &str) -> Option<(&'a Relocation, (String, String))> {
        let mut outer = key;
        loop {
            if let Some(r) = self.0.get(outer) {
                return r.apply(key).map(|to| (*r, to));
            }
            outer = &outer[..outer.rfind("!/")?];
        }
    }
}

/// How the published takes change at a commit.
#[derive(Debug, Default)]
struct TakeChanges {
    /// Ids whose rows go, in every table.
    drop: HashSet<String>,
    /// By (old) id, the `sequences` columns that change.
    rows: HashMap<String, Vec<(&'static str, String)>>,
}

/// Decides, for every published take, whether it goes (its file was read again or deleted, or
/// it is a stale twin) or changes (relocated, a new id, or an identity to record), so that every
/// kept row's id is the one its identity gives, once.
fn take_changes(
    old: &[read::TakeIdentity],
    retract_keys: &HashSet<&str>,
    relocations: &Relocations,
    manifest: &BTreeMap<String, ManifestRow>,
    fresh_ids: &HashSet<String>,
) -> TakeChanges {
    let mut changes = TakeChanges::default();
    // Error rows of unreadable entries have no clip; their ids follow from the identity alone.
    changes.drop.extend(retract_keys.iter().map(|k| sequence_id(k, "")));
    let mut kept_ids: HashSet<String> = HashSet::new();
    for take in old {
        if retract_keys.contains(take.source_key.as_str()) {
            changes.drop.insert(take.sequence_id.clone());
            continue;
        }
        let moved = relocations.find(&take.source_key);
        let (key, path, root) = match &moved {
            Some((r, (key, path))) => (key.as_str(), path.as_str(), r.to_root.as_str()),
            None => (take.source_key.as_str(), take.source_path.as_str(), take.root.as_str()),
        };
        let id = sequence_id(key, &take.clip);
        let stale = manifest.get(key).is_some_and(|m| m.source_path != path);
        if stale || fresh_ids.contains(&id) || !kept_ids.insert(id.clone()) {
            changes.drop.insert(take.sequence_id.clone());
            continue;
        }
        if moved.is_some() || id != take.sequence_id || !take.key_recorded {
            let mut set = vec![("source_path", path.to_string()), ("source_key", key.to_string()), ("root", root.to_string())];
            if id != take.sequence_id {
                set.push(("sequence_id", id));
            }
            changes.rows.insert(take.sequence_id.clone(), set);
        }
    }
    changes
}

fn string_column<'a>(batch: &'a arrow_array::RecordBatch, table: &str, name: &str) -> Result<&'a StringArray, LakeError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<StringArray>())
        .ok_or_else(|| LakeError::Corrupt { table: table.into(), message: format!("no utf8 column '{name}'") })
}

fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>, IndexError> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io("listing", dir))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
        .collect();
    files.sort();
    Ok(files)
}

impl IndexSummary {
    /// True when a file under the roots is an error row: read this run, or unchanged since it failed.
    pub fn any_failed(&self) -> bool {
        self.files_failed > 0 || !self.known_failures.is_empty()
    }

    /// Adds another shard's counts to this summary.
    pub fn absorb(&mut self, other: &IndexSummary) {
        self.files += other.files;
        self.files_unchanged += other.files_unchanged;
        self.files_touched += other.files_touched;
        self.files_deleted += other.files_deleted;
        self.files_moved += other.files_moved;
        self.known_failures.extend(other.known_failures.iter().cloned());
        self.known_failures.sort();
        self.files_ok += other.files_ok;
        self.files_failed += other.files_failed;
        self.takes += other.takes;
        self.frames += other.frames;
        self.takes_mapped += other.takes_mapped;
        self.takes_unmapped += other.takes_unmapped;
        self.bytes += other.bytes;
        for (kind, n) in &other.errors_by_kind {
            *self.errors_by_kind.entry(kind.clone()).or_insert(0) += n;
        }
        self.failures.extend(other.failures.iter().cloned());
        self.failures.sort();
        self.jobs = self.jobs.max(other.jobs);
    }
}
