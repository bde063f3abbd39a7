//! `index`: crawl → decode → kinematics → lake, on a rayon pool, written as it goes.
//!
//! Incremental: the `manifest` table says what every file was when last read. A run reads only
//! new and changed files (size or mtime differ, or the settings), retracts the rows of changed and
//! deleted ones from every table, and leaves the rest alone.
//!
//! A file is known by its identity, not its path: `source_key`, the ROOT's name and the path
//! below it ([`crawl::source_key`]). Take ids are made from it, so the same archive indexed from
//! another mount point, machine or working directory gives the same ids; and a file found at a
//! new path with its identity, size and mtime unchanged is not read again: its rows stay, and
//! the commit rewrites their paths ([`Relocation`]). Rows written before identities existed get
//! theirs, and their new ids, at the next commit, in every table.
//!
//! A run has two steps, so that N processes can share the work ([`Shard`]):
//! 1. **stage** ([`stage`]): plan against the current manifest, index this shard's files into
//!    `.lake/shards/<K>of<N>/`, and record the plan (`shard.json`, written last).
//! 2. **commit** ([`commit`]): under the lake's lock, build one snapshot from the current lake
//!    minus the retracted rows plus every shard's part files, and publish it atomically.
//!
//! A single-process run ([`run`]) is shard 1/1 staged and committed at once. A run killed at any
//! point leaves the published lake as it was; the next run starts its shard again.
//!
//! Each worker thread owns its own part-file writers, so Parquet encoding and compression run in
//! parallel and nothing is collected in memory beyond one take per thread. Files are handed out
//! largest first through a shared counter, which keeps both cores busy to the end of the run.
//! A bad file becomes a `sequences` row with status 'error'; only lake failures stop the run.

mod commit;
mod config;
mod staging;

pub use commit::commit;
pub use config::{IndexConfig, LocalFrameSetting, ScalingSetting};

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

use crate::archive::{self, ArchiveError, ArchiveItem, ArchiveKind, ArchiveLimits, ProblemKind};
use crate::crawl::{self, CrawlProblem, SourceFile, SourceKind};
use crate::decode::{self, DecodeError, DecodeOptions, ErrorKind, Format};
use crate::features::{self, FeatureOptions, MappingOverrides, Resampler, Scaling};
use crate::kinematics;
use crate::lake::manifest::{ManifestRow, ReadOptions};
use crate::lake::tables::{self, FeatureColumns, ImageColumns, SequenceRow};
use crate::lake::{manifest, Lake, LakeError, PartWriter, TableSchema};
use crate::motion::short_hex;

/// Tables `index` writes (and replaces on every run).
pub const TABLES: [&str; 5] = ["sequences", "skeletons", "frames", "motion_images", "joint_maps"];
/// Frames per Arrow batch, so very long takes never become one huge batch.
const FRAMES_PER_BATCH: usize = 16 << 10;
/// Sequence rows buffered per worker before a batch is written.
const SEQUENCES_PER_BATCH: usize = 1024;

/// How one `index` run behaves.
#[derive(Debug, Clone)]
pub struct IndexOptions {
    /// Worker threads; 0 means one per core.
    pub jobs: usize,
    /// Decoder settings and limits.
    pub decode: DecodeOptions,
    /// Canonical mapping and motion images; `None` skips the feature stage.
    pub features: Option<FeatureConfig>,
    /// Limits for reading archives in place.
    pub archive: ArchiveLimits,
    /// Read every file again, even those the manifest says are unchanged.
    pub force: bool,
}

impl Default for IndexOptions {
    fn default() -> Self {
        IndexOptions { jobs: 0, decode: DecodeOptions::default(), features: Some(FeatureConfig::default()), archive: ArchiveLimits::default(), force: false }
    }
}

impl IndexOptions {
    /// BLAKE3 of everything but `jobs` and `force`: rows made with other settings are made again.
    pub fn settings_hash(&self) -> String {
        let text = format!("{:?}|{:?}|{:?}", self.decode, self.features, self.archive);
        short_hex(blake3::hash(text.as_bytes()).as_bytes())
    }
}

/// Shard K of N: the files whose identity hash is K-1 modulo N. Every process of a sharded run
/// gets the same partition from the same crawl, on any machine and under any mount point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// K, from 1.
    pub index: u32,
    /// N.
    pub count: u32,
}

impl Shard {
    /// The whole crawl (1/1).
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Parses "K/N" (1 <= K <= N <= 4096).
    pub fn parse(text: &str) -> Result<Shard, String> {
        let (k, n) = text.split_once('/').ok_or_else(|| format!("'{text}' is not K/N (for example 2/3)"))?;
        let k: u32 = k.trim().parse().map_err(|_| format!("'{text}': K is not a number"))?;
        let n: u32 = n.trim().parse().map_err(|_| format!("'{text}': N is not a number"))?;
        if !(1..=4096).contains(&n) || !(1..=n).contains(&k) {
            return Err(format!("'{text}': need 1 <= K <= N <= 4096"));
        }
        Ok(Shard { index: k, count: n })
    }

    /// True when this shard indexes the file with identity `source_key`. Archive members go
    /// with their archive.
    pub fn owns(&self, source_key: &str) -> bool {
        if self.count == 1 {
            return true;
        }
        let h = blake3::hash(archive::outer_file(source_key).as_bytes());
        let mut first = [0u8; 8];
        first.copy_from_slice(&h.as_bytes()[..8]);
        u64::from_le_bytes(first) % u64::from(self.count) == u64::from(self.index - 1)
    }

    /// The staging directory's name, `<K>of<N>`.
    pub fn dir_name(&self) -> String {
        format!("{}of{}", self.index, self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// How the feature stage turns takes into motion images.
#[derive(Debug, Clone)]
pub struct FeatureConfig {
    /// Image height H (rows).
    pub height: usize,
    /// Local frame and up axis.
    pub options: FeatureOptions,
    /// Per-take or dataset scaling.
    pub scaling: Scaling,
    /// Per-rig corrections of the joint mapping.
    pub overrides: Option<MappingOverrides>,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        FeatureConfig { height: features::DEFAULT_HEIGHT, options: FeatureOptions::default(), scaling: Scaling::PerTake, overrides: None }
    }
}

/// A file that failed, for the summary.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq, PartialOrd, Ord)]
pub struct FailedFile {
    /// `sequences.source_path`.
    pub source_path: String,
    /// Stage that failed.
    pub stage: String,
    /// Error group.
    pub kind: String,
    /// The message.
    pub message: String,
}

/// What a run did, printed as a table or JSON at the end.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IndexSummary {
    /// Id of this run; every row it wrote carries it.
    pub run_id: String,
    /// The lake directory.
    pub lake: String,
    /// The shard this run indexed ("1/1" for a whole run; "N shards" after a commit of N).
    pub shard: String,
    /// Files read this run (new or changed, plus unreadable entries).
    pub files: u64,
    /// Files skipped because the manifest says they are unchanged (same size and mtime).
    pub files_unchanged: u64,
    /// Files read again because their mtime changed, found to have the same content: their rows stay.
    pub files_touched: u64,
    /// Files gone from their root since the last run: their rows were retracted (set by commit).
    pub files_deleted: u64,
    /// Unchanged files found at another path than before (a moved or remounted archive, or a
    /// ROOT named differently): their rows stay, with the new paths.
    #[serde(default)]
    pub files_moved: u64,
    /// Takes whose id changed at this commit (rows written before identities were recorded, or
    /// files now under a ROOT of another name), in every table (set by commit).
    #[serde(default)]
    pub ids_renamed: u64,
    /// Unchanged files that failed when last read (not read again; still error rows), by path.
    pub known_failures: Vec<String>,
    /// Files that produced at least one ok take.
    pub files_ok: u64,
    /// Files recorded as errors.
    pub files_failed: u64,
    /// Takes decoded (status ok).
    pub takes: u64,
    /// Frames written.
    pub frames: u64,
    /// Distinct skeletons in the lake after the run (after a stage alone: new ones it wrote).
    pub skeletons: u64,
    /// Takes mapped onto the canonical joints (they have motion images).
    pub takes_mapped: u64,
    /// Takes whose skeleton could not be mapped (see sequences.mapping_notes).
    pub takes_unmapped: u64,
    /// Bytes of input read.
    pub bytes: u64,
    /// Failed files per error kind.
    pub errors_by_kind: BTreeMap<String, u64>,
    /// Every failed file (path, stage, kind, message), sorted by path.
    pub failures: Vec<FailedFile>,
    /// Worker threads used.
    pub jobs: usize,
    /// Wall-clock seconds from crawl to publication.
    pub seconds: f64,
    /// Input megabytes (10^6 bytes) per second.
    pub mb_per_s: f64,
    /// Frames per second of wall-clock time.
    pub frames_per_s: f64,
}

/// Why a run could not complete. Bad input files never cause this.
#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    /// A ROOT argument does not exist, or two have the same name.
    #[error(transparent)]
    Root(#[from] crawl::RootError),
    /// The lake could not be written.
    #[error("lake: {0}")]
    Lake(#[from] LakeError),
    /// Building the worker pool failed.
    #[error("thread pool: {0}")]
    Pool(String),
    /// The motion-image height is unusable.
    #[error("image height {0} is not supported (use 1 to 4096 rows)")]
    ImageHeight(usize),
    /// A table schema failed to load (a build defect).
    #[error(transparent)]
    Schema(#[from] crate::lake::schema::SchemaError),
    /// The staged shards cannot be committed (missing, mixed or stale).
    #[error("{0}")]
    Shards(String),
}

#[derive(Default)]
struct Counts {
    files_ok: u64,
    touched: u64,
    manifest: Vec<ManifestRow>,
    retract: Vec<String>,
    deleted_members: Vec<String>,
    relocate: Vec<Relocation>,
    takes: u64,
    frames: u64,
    skeletons: u64,
    mapped: u64,
    unmapped: u64,
    failures: Vec<FailedFile>,
    fresh: FreshTakes,
}

/// The stable id of a take: BLAKE3 of its file's identity (`source_key`) and its clip.
pub fn sequence_id(source_key: &str, clip: &str) -> String {
    let mut h = blake3::Hasher::new();
    h.update(source_key.as_bytes());
    h.update(&[0]);
    h.update(clip.as_bytes());
    short_hex(h.finalize().as_bytes())
}

/// Indexes `roots` into the lake at `lake_dir`: reads new and changed files, retracts changed and
/// deleted ones, and publishes the result atomically (shard 1/1 staged, then committed).
///
/// The run stages into `.lake/staging/<run>/`, a directory no other run touches, so several
/// runs may index into one lake at once; each takes the lake's lock only to commit. Staging
/// left behind by a killed run is removed by the next run.
pub fn run(roots: &[PathBuf], lake_dir: &Path, options: &IndexOptions, progress: &ProgressBar) -> Result<IndexSummary, IndexError> {
    let started = Instant::now();
    let lake = Lake::open(lake_dir)?;
    staging::remove_orphans(&lake.root().join(crate::lake::META_DIR).join(staging::PRIVATE))?;
    let run_id = lake.fresh_run_id();
    let area = staging::Claim::take(lake.root().join(crate::lake::META_DIR).join(staging::PRIVATE).join(&run_id))?;
    // The staging area is this process' own, so the plan goes to the commit in memory: a run
    // killed before it publishes leaves an orphan that the next run removes, not a shard.
    let plan = stage_into(roots, &lake, options, Shard::WHOLE, area.dir(), &run_id, progress)?;
    let mut summary = commit::commit_plan(&lake, area.dir(), plan)?;
    area.release()?;
    summary.shard = Shard::WHOLE.to_string();
    summary.seconds = started.elapsed().as_secs_f64();
    summary.mb_per_s = summary.bytes as f64 / 1e6 / summary.seconds.max(1e-9);
    summary.frames_per_s = summary.frames as f64 / summary.seconds.max(1e-9);
    Ok(summary)
}

/// What a staged shard did and must change, written as `shard.json` when its part files are complete.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct ShardPlan {
    /// "K/N".
    shard: String,
    /// N, for the commit's completeness check.
    count: u32,
    /// K.
    index: u32,
    /// The manifest version it planned against ([`manifest::fingerprint`]).
    fingerprint: String,
    /// The names of the roots it crawled ([`crawl::Root`]).
    roots: Vec<String>,
    /// Identities whose rows every table must drop (read again, deleted, or unreadable).
    retract: Vec<String>,
    /// Identities gone from their root.
    deleted: Vec<String>,
    /// Manifest rows of the files it read.
    manifest: Vec<ManifestRow>,
    /// Files whose rows stay under a new path or identity.
    #[serde(default)]
    relocate: Vec<Relocation>,
    /// Its summary.
    summary: IndexSummary,
    /// The takes its part files hold, when the plan comes from the stage in memory; a plan read
    /// from `shard.json` has none, and the commit reads them from the staged `sequences`.
    #[serde(skip)]
    fresh: Option<FreshTakes>,
}

/// The ids of a stage's new takes and the skeletons they use, as its `sequences` part files
/// hold them.
#[derive(Debug, Clone, Default)]
pub(crate) struct FreshTakes {
    /// Every staged `sequence_id`, error rows' included.
    pub(crate) ids: HashSet<String>,
    /// Every staged take's `skeleton_id`.
    pub(crate) skeletons: HashSet<String>,
}

/// An unchanged file whose rows stay, found at another path than its rows say (the archive was
/// moved or mounted elsewhere), or at the same path under a ROOT of another name. The commit
/// gives its rows, and those of its archive members, the new path, ROOT and identity, and new
/// ids where the identity changed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct Relocation {
    /// The identity its rows have.
    pub(crate) from_key: String,
    /// The path its rows have.
    pub(crate) from_path: String,
    /// Its identity from now on.
    pub(crate) to_key: String,
    /// Its path from now on.
    pub(crate) to_path: String,
    /// The ROOT it is under now, as given.
    pub(crate) to_root: String,
}

impl Relocation {
    /// The relocation that `old`'s rows need for `file`, when it is elsewhere or another now.
    fn of(old: &ManifestRow, file: &SourceFile) -> Option<Relocation> {
        (old.source_key != file.source_key || old.source_path != file.source_path || old.root != file.root).then(|| Relocation {
            from_key: old.source_key.clone(),
            from_path: old.source_path.clone(),
            to_key: file.source_key.clone(),
            to_path: file.source_path.clone(),
            to_root: file.root.clone(),
        })
    }

    /// The new (key, path) of the row with identity `key`, when this relocation moves it: the file
    /// itself, or one of its members (`<file>!/…`).
    pub(crate) fn apply(&self, key: &str) -> Option<(String, String)> {
        let rest = key.strip_prefix(self.from_key.as_str())?;
        (rest.is_empty() || rest.starts_with("!/")).then(|| (format!("{}{rest}", self.to_key), format!("{}{rest}", self.to_path)))
    }
}

/// True when the file with identity `key` lies under a ROOT named `name`.
fn under_root(key: &str, name: &str) -> bool {
    match key.strip_prefix(name) {
        Some(rest) => name.is_empty() || rest.is_empty() || rest.starts_with('/') || rest.starts_with("!/"),
        None => false,
    }
}

/// Where shard K of N stages its part files.
pub(crate) fn shard_dir(lake: &Lake, shard: Shard) -> PathBuf {
    lake.root().join(crate::lake::META_DIR).join("shards").join(shard.dir_name())
}

/// Stages shard `shard` of a run over `roots`: plans against the current manifest, indexes the
/// shard's new and changed files into `.lake/shards/<K>of<N>/`, and writes its plan. Nothing is
/// published; [`commit`] does that once every shard is staged.
///
/// Two processes staging the same shard of one lake take turns (the second waits, then stages
/// it again); a killed stage is staged again by the next.
pub fn stage(roots: &[PathBuf], lake_dir: &Path, options: &IndexOptions, shard: Shard, progress: &ProgressBar) -> Result<IndexSummary, IndexError> {
    let lake = Lake::open(lake_dir)?;
    let area = staging::Claim::take(shard_dir(&lake, shard))?;
    let plan = stage_into(roots, &lake, options, shard, area.dir(), &lake.fresh_run_id(), progress)?;
    let json = serde_json::to_vec_pretty(&plan).map_err(|e| IndexError::Shards(format!("encoding the shard plan: {e}")))?;
    crate::lake::write_atomic(&area.dir().join(commit::PLAN_FILE), &json)?;
    // The shard stays staged for `commit`; the claim's lock goes with this process.
    drop(area);
    Ok(plan.summary)
}

/// Stages `shard` of `roots` into `dir` (claimed and empty) as run `run_id`, and returns its plan.
fn stage_into(roots: &[PathBuf], lake: &Lake, options: &IndexOptions, shard: Shard, dir: &Path, run_id: &str, progress: &ProgressBar) -> Result<ShardPlan, IndexError> {
    let started = Instant::now();
    let lake_dir = lake.root();
    let crawl = crawl::crawl(roots)?;
    let io = |op: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |source| IndexError::Lake(LakeError::Io { op, path, source })
    };
    for table in TABLES {
        std::fs::create_dir_all(dir.join(table)).map_err(io("creating", &dir))?;
    }
    // One published version for the plan, whatever other writers publish meanwhile.
    let lake = &lake.pinned()?;
    let fingerprint = manifest::fingerprint(lake)?;
    let known = manifest::read(lake)?;
    let settings = options.settings_hash();
    let read_options = ReadOptions { decode: options.decode, archive: options.archive }.to_json();
    let root_names: Vec<String> = roots.iter().map(|r| crawl::Root::parse(r).name).collect();
    let crawled: HashSet<&str> =
        crawl.files.iter().map(|f| f.source_key.as_str()).chain(crawl.problems.iter().map(|p| p.source_key.as_str())).collect();
    // A file not known by its identity may be known by its path: the same file under a ROOT
    // of another name (a subdirectory indexed before its parent). It takes its new identity.
    let by_path: HashMap<&str, &ManifestRow> =
        known.values().filter(|m| !crawled.contains(m.source_key.as_str())).map(|m| (m.source_path.as_str(), m)).collect();
    let mut claimed: HashSet<&str> = HashSet::new();
    let mut todo: Vec<(&SourceFile, Option<&ManifestRow>)> = Vec::new();
    let mut unchanged = 0u64;
    let mut known_failures = Vec::new();
    let mut relocate = Vec::new();
    for file in crawl.files.iter().filter(|f| shard.owns(&f.source_key)) {
        let old = known.get(&file.source_key).or_else(|| by_path.get(file.source_path.as_str()).copied());
        if let Some(m) = old.filter(|m| m.source_key != file.source_key) {
            claimed.insert(m.source_key.as_str());
        }
        match old {
            Some(m) if !options.force && m.size == file.size as i64 && m.mtime == file.mtime && m.settings == settings => {
                unchanged += 1;
                if m.status == "error" {
                    known_failures.push(file.source_path.clone());
                }
                relocate.extend(Relocation::of(m, file));
            }
            _ => todo.push((file, old)),
        }
    }
    let problems: Vec<&CrawlProblem> = crawl.problems.iter().filter(|p| shard.owns(&p.source_key)).collect();
    // A member row goes with its archive: deleted when the archive is gone.
    let deleted: Vec<String> = known
        .values()
        .filter(|m| {
            let key = m.source_key.as_str();
            root_names.iter().any(|name| under_root(key, name))
                && shard.owns(key)
                && !crawled.contains(archive::outer_file(key))
                && !claimed.contains(archive::outer_file(key))
        })
        .map(|m| m.source_key.clone())
        .collect();
    let jobs = if options.jobs == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { options.jobs };
    let bytes: u64 = todo.iter().map(|(f, _)| f.size).sum();
    progress.set_length(bytes);
    let work = Work { files: todo, problems, dir, run_id, settings: &settings, read_options: &read_options, lake, known: &known };
    let counts = index_files(&work, options, jobs, progress)?;
    progress.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let mut errors_by_kind = BTreeMap::new();
    for f in &counts.failures {
        *errors_by_kind.entry(f.kind.clone()).or_insert(0) += 1;
    }
    let mut failures = counts.failures;
    failures.sort();
    let mut deleted = deleted;
    let deleted_files = deleted.iter().filter(|p| !p.contains("!/")).count() as u64;
    relocate.extend(counts.relocate);
    relocate.sort_by(|a, b| a.from_key.cmp(&b.from_key));
    let files_moved = relocate.iter().filter(|r| !r.to_key.contains("!/") && r.to_path != r.from_path).count() as u64;
    deleted.extend(counts.deleted_members);
    deleted.sort();
    deleted.dedup();
    let mut retract = counts.retract;
    retract.extend(deleted.iter().cloned());
    retract.sort();
    retract.dedup();
    let summary = IndexSummary {
        run_id: run_id.to_string(),
        lake: crawl::display_path(lake_dir),
        shard: shard.to_string(),
        files: (work.files.len() + work.problems.len()) as u64,
        files_unchanged: unchanged,
        files_touched: counts.touched,
        files_deleted: deleted_files + (deleted.iter().filter(|p| p.contains("!/")).count() as u64),
        files_moved,
        ids_renamed: 0,
        known_failures,
        files_ok: counts.files_ok,
        files_failed: failures.len() as u64,
        takes: counts.takes,
        frames: counts.frames,
        skeletons: counts.skeletons,
        takes_mapped: counts.mapped,
        takes_unmapped: counts.unmapped,
        bytes,
        errors_by_kind,
        failures,
        jobs,
        seconds,
        mb_per_s: bytes as f64 / 1e6 / seconds.max(1e-9),
        frames_per_s: counts.frames as f64 / seconds.max(1e-9),
    };
    let mut manifest_rows = counts.manifest;
    manifest_rows.sort_by(|a, b| a.source_key.cmp(&b.source_key));
    let plan = ShardPlan {
        shard: shard.to_string(),
        count: shard.count,
        index: shard.index,
        fingerprint,
        roots: root_names,
        retract,
        deleted,
        manifest: manifest_rows,
        relocate,
        summary,
        fresh: Some(counts.fresh),
    };
    Ok(plan)
}

/// One stage's work list.
struct Work<'a> {
    files: Vec<(&'a SourceFile, Option<&'a ManifestRow>)>,
    problems: Vec<&'a CrawlProblem>,
    dir: &'a Path,
    run_id: &'a str,
    settings: &'a str,
    /// [`ReadOptions`] as the manifest stores them.
    read_options: &'a str,
    lake: &'a Lake,
    known: &'a BTreeMap<String, ManifestRow>,
}

fn index_files(work: &Work, options: &IndexOptions, jobs: usize, progress: &ProgressBar) -> Result<Counts, IndexError> {
    let schemas = Schemas {
        sequences: TableSchema::load("sequences")?,
        skeletons: TableSchema::load("skeletons")?,
        frames: TableSchema::load("frames")?,
        motion_images: TableSchema::load("motion_images")?,
        joint_maps: TableSchema::load("joint_maps")?,
    };
    let resampler = match &options.features {
        Some(f) => Some(Resampler::new(f.height).filter(|_| (1..=4096).contains(&f.height)).ok_or(IndexError::ImageHeight(f.height))?),
        None => None,
    };
    let mut order = work.files.clone();
    order.sort_by(|(a, _), (b, _)| b.size.cmp(&a.size).then_with(|| a.source_path.cmp(&b.source_path)));
    // Skeletons already in the lake are not written again (commit keeps the ones still used).
    let known_skeletons: HashSet<String> = crate::lake::read::skeleton_ids(work.lake)?;
    let shared = Shared {
        order,
        next: AtomicUsize::new(0),
        done_files: AtomicUsize::new(0),
        failed: AtomicBool::new(false),
        seen_skeletons: Mutex::new(known_skeletons),
        options,
        work,
        schemas: &schemas,
        progress,
        total_files: work.files.len(),
        resampler: resampler.as_ref(),
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .thread_name(|i| format!("motionlake-index-{i}"))
        .build()
        .map_err(|e| IndexError::Pool(e.to_string()))?;
    let results: Vec<Result<Counts, LakeError>> = pool.broadcast(|ctx| worker(&shared, ctx.index()));
    let mut total = Counts::default();
    // Unreadable directory entries are error rows too; worker 0's writer is closed, so use a fresh one.
    let mut problems = Worker::new(&shared, "crawl");
    for p in &work.problems {
        let format = Format::from_path(std::path::Path::new(&p.path)).map_or("unknown", |f| f.as_str());
        let row = SequenceRow {
            sequence_id: sequence_id(&p.source_key, ""),
            source_path: p.path.clone(),
            source_key: p.source_key.clone(),
            root: p.root.clone(),
            format: format.to_string(),
            error: Some(("crawl".into(), ErrorKind::Io.as_str().into(), p.message.clone())),
            run_id: work.run_id.to_string(),
            ..SequenceRow::default()
        };
        problems.counts.failures.push(FailedFile { source_path: p.path.clone(), stage: "crawl".into(), kind: "io".into(), message: p.message.clone() });
        problems.counts.retract.push(p.source_key.clone());
        problems.counts.manifest.push(ManifestRow {
            source_path: p.path.clone(),
            source_key: p.source_key.clone(),
            root: p.root.clone(),
            size: 0,
            mtime: 0,
            content_hash: None,
            status: "error".into(),
            takes: 1,
            settings: work.settings.to_string(),
            read_options: Some(work.read_options.to_string()),
            last_run: work.run_id.to_string(),
        });
        problems.push_sequence(row)?;
    }
    let mut all = results;
    all.push(problems.finish());
    for r in all {
        let c = r?;
        total.files_ok += c.files_ok;
        total.touched += c.touched;
        total.takes += c.takes;
        total.frames += c.frames;
        total.skeletons += c.skeletons;
        total.mapped += c.mapped;
        total.unmapped += c.unmapped;
        total.failures.extend(c.failures);
        total.manifest.extend(c.manifest);
        total.retract.extend(c.retract);
        total.deleted_members.extend(c.deleted_members);
        total.relocate.extend(c.relocate);
        total.fresh.ids.extend(c.fresh.ids);
        total.fresh.skeletons.extend(c.fresh.skeletons);
    }
    Ok(total)
}

struct Schemas {
    sequences: TableSchema,
    skeletons: TableSchema,
    frames: TableSchema,
    motion_images: TableSchema,
    joint_maps: TableSchema,
}

struct Shared<'a> {
    order: Vec<(&'a SourceFile, Option<&'a ManifestRow>)>,
    next: AtomicUsize,
    done_files: AtomicUsize,
    failed: AtomicBool,
    seen_skeletons: Mutex<HashSet<String>>,
    options: &'a IndexOptions,
    work: &'a Work<'a>,
    schemas: &'a Schemas,
    progress: &'a ProgressBar,
    total_files: usize,
    resampler: Option<&'a Resampler>,
}

struct Worker<'a> {
    shared: &'a Shared<'a>,
    sequences: PartWriter,
    skeletons: PartWriter,
    frames: PartWriter,
    motion_images: PartWriter,
    joint_maps: PartWriter,
    pending: Vec<SequenceRow>,
    counts: Counts,
}

impl<'a> Worker<'a> {
    fn new(shared: &'a Shared<'a>, tag: &str) -> Worker<'a> {
        let w = |schema: &TableSchema| PartWriter::create(schema, shared.work.dir.join(&schema.name), &format!("{}-{tag}", shared.work.run_id));
        Worker {
            shared,
            sequences: w(&shared.schemas.sequences),
            skeletons: w(&shared.schemas.skeletons),
            frames: w(&shared.schemas.frames),
            motion_images: w(&shared.schemas.motion_images),
            joint_maps: w(&shared.schemas.joint_maps),
            pending: Vec::new(),
            counts: Counts::default(),
        }
    }

    fn push_sequence(&mut self, row: SequenceRow) -> Result<(), LakeError> {
        self.counts.fresh.ids.insert(row.sequence_id.clone());
        if let Some(skeleton) = &row.skeleton_id {
            self.counts.fresh.skeletons.insert(skeleton.clone());
        }
        self.pending.push(row);
        if self.pending.len() >= SEQUENCES_PER_BATCH {
            self.flush_sequences()?;
        }
        Ok(())
    }

    fn flush_sequences(&mut self) -> Result<(), LakeError> {
        if self.pending.is_empty() {
            return Ok(());
        }
        let batch = tables::sequences_batch(self.sequences.schema(), &self.pending).map_err(arrow_bug("sequences"))?;
        self.sequences.write(&batch)?;
        self.pending.clear();
        Ok(())
    }

    fn finish(mut self) -> Result<Counts, LakeError> {
        self.flush_sequences()?;
        PartWriter::finish_all([self.sequences, self.skeletons, self.frames, self.motion_images, self.joint_maps])?;
        Ok(self.counts)
    }

    /// Records that `file` was read: its manifest row, and its old rows to retract (`old`'s too,
    /// when the file was known under another identity).
    fn read_done(&mut self, file: &SourceFile, old: Option<&ManifestRow>, hash: Option<String>, status: &str, takes: usize) {
        self.counts.retract.push(file.source_key.clone());
        if let Some(old) = old.filter(|o| o.source_key != file.source_key) {
            self.counts.retract.push(old.source_key.clone());
        }
        self.counts.manifest.push(ManifestRow {
            source_path: file.source_path.clone(),
            source_key: file.source_key.clone(),
            root: file.root.clone(),
            size: file.size as i64,
            mtime: file.mtime,
            content_hash: hash,
            status: status.to_string(),
            takes: takes.min(i32::MAX as usize) as i32,
            settings: self.shared.work.settings.to_string(),
            read_options: Some(self.shared.work.read_options.to_string()),
            last_run: self.shared.work.run_id.to_string(),
        });
    }

    fn fail(&mut self, file: &SourceFile, old: Option<&ManifestRow>, stage: &str, error: DecodeError, hash: Option<String>) -> Result<(), LakeError> {
        self.read_done(file, old, hash.clone(), "error", 1);
        // Decoder messages quote the input (a glTF's JSON error, a token): bounded, row and print alike.
        let message = crate::limits::clip_lines(&error.to_string(), 240, 8);
        self.counts.failures.push(FailedFile {
            source_path: file.source_path.clone(),
            stage: stage.to_string(),
            kind: error.kind.as_str().to_string(),
            message: message.clone(),
        });
        let row = SequenceRow {
            sequence_id: sequence_id(&file.source_key, ""),
            source_path: file.source_path.clone(),
            source_key: file.source_key.clone(),
            root: file.root.clone(),
            format: file.kind.as_str().to_string(),
            error: Some((stage.to_string(), error.kind.as_str().to_string(), message)),
            content_hash: hash,
            bytes: file.size as i64,
            run_id: self.shared.work.run_id.to_string(),
            ..SequenceRow::default()
        };
        self.push_sequence(row)
    }

    fn index_file(&mut self, file: &SourceFile, old: Option<&ManifestRow>) -> Result<(), LakeError> {
        let format = match file.kind {
            SourceKind::Motion(format) => format,
            SourceKind::Archive(kind) => return self.index_archive(file, kind, old),
        };
        let limits = &self.shared.options.decode.limits;
        if file.size > limits.max_file_bytes {
            let e = DecodeError::new(ErrorKind::Limit, format!("file is {} bytes, over the limit of {} (max_file_bytes)", file.size, limits.max_file_bytes));
            return self.fail(file, old, "read", e, None);
        }
        let bytes = match std::fs::read(&file.path) {
            Ok(b) => b,
            Err(e) => return self.fail(file, old, "read", DecodeError::new(ErrorKind::Io, e.to_string()), None),
        };
        self.index_bytes(file, format, bytes, old, false)
    }

    /// True (and the manifest row updated) when `old` already holds these bytes under these settings.
    fn unchanged_content(&mut self, file: &SourceFile, hash: &str, old: Option<&ManifestRow>) -> bool {
        let same = |o: &&ManifestRow| !self.shared.options.force && o.content_hash.as_deref() == Some(hash) && o.settings == self.shared.work.settings;
        match old.filter(same) {
            Some(old) => {
                // Touched, not changed: the rows stay; only the manifest learns the new mtime
                // (and the new path, when the file was found elsewhere).
                self.counts.touched += 1;
                self.counts.relocate.extend(Relocation::of(old, file));
                self.counts.manifest.push(ManifestRow {
                    source_path: file.source_path.clone(),
                    source_key: file.source_key.clone(),
                    root: file.root.clone(),
                    mtime: file.mtime,
                    size: file.size as i64,
                    read_options: Some(self.shared.work.read_options.to_string()),
                    last_run: self.shared.work.run_id.to_string(),
                    ..old.clone()
                });
                true
            }
            None => false,
        }
    }

    /// Reads an archive in place: each motion member is indexed as `archive!/member`; a changed
    /// archive re-decodes only members whose bytes changed, and retracts members it no longer has.
    fn index_archive(&mut self, file: &SourceFile, kind: ArchiveKind, old: Option<&ManifestRow>) -> Result<(), LakeError> {
        let hash = match hash_file(&file.path) {
            Ok(h) => h,
            Err(e) => return self.fail(file, old, "read", DecodeError::new(ErrorKind::Io, e.to_string()), None),
        };
        if self.unchanged_content(file, &hash, old) {
            return Ok(());
        }
        let prefix = format!("{}!/", file.source_path);
        // The members' rows are known under the identity the archive had.
        let old_prefix = format!("{}!/", old.map_or(file.source_key.as_str(), |o| o.source_key.as_str()));
        let known = self.shared.work.known;
        let mut seen = HashSet::new();
        let mut members = 0usize;
        let mut failure: Option<LakeError> = None;
        let limits = self.shared.options.archive;
        let walked = archive::for_each_member(&file.path, kind, &limits, &mut |item| {
            let (path, result) = match item {
                ArchiveItem::Member { path, format, bytes } => {
                    let member = self.member(file, &prefix, &path, format, bytes.len() as u64);
                    let old = known.get(&format!("{old_prefix}{path}"));
                    let r = self.index_bytes(&member, format, bytes, old, true);
                    (format!("{old_prefix}{path}"), r)
                }
                ArchiveItem::Problem { path, kind, message } => {
                    let format = Format::from_path(Path::new(&path)).unwrap_or(Format::Bvh);
                    let member = self.member(file, &prefix, &path, format, 0);
                    let old = known.get(&format!("{old_prefix}{path}"));
                    let kind = match kind {
                        ProblemKind::Limit => ErrorKind::Limit,
                        ProblemKind::Traversal => ErrorKind::UnsafePath,
                        ProblemKind::Corrupt => ErrorKind::CorruptArchive,
                        ProblemKind::Unsupported => ErrorKind::Unsupported,
                    };
                    let r = self.fail(&member, old, "archive", DecodeError::new(kind, message), None);
                    (format!("{old_prefix}{path}"), r)
                }
            };
            members += 1;
            seen.insert(path);
            match result {
                Ok(()) => true,
                Err(e) => {
                    failure = Some(e);
                    false
                }
            }
        });
        if let Some(e) = failure {
            return Err(e);
        }
        // Members the archive no longer has (or that a broken archive no longer yields) go.
        for gone in known.range(old_prefix.clone()..).map(|(k, _)| k).take_while(|k| k.starts_with(&old_prefix)).filter(|k| !seen.contains(*k)) {
            self.counts.retract.push(gone.clone());
            self.counts.deleted_members.push(gone.clone());
        }
        match walked {
            Ok(()) => {
                self.read_done(file, old, Some(hash), "ok", members);
                self.counts.files_ok += 1;
                Ok(())
            }
            Err(e) => {
                let kind = match e {
                    ArchiveError::Io(_) => ErrorKind::Io,
                    ArchiveError::Corrupt(_) => ErrorKind::CorruptArchive,
                    ArchiveError::Limit(_) => ErrorKind::Limit,
                };
                self.fail(file, old, "archive", DecodeError::new(kind, format!("{e} ({members} members read before)")), Some(hash))
            }
        }
    }

    /// The pseudo-file of an archive member: its own source path and identity, the archive's
    /// root and mtime.
    fn member(&self, archive: &SourceFile, prefix: &str, inner: &str, format: Format, size: u64) -> SourceFile {
        SourceFile {
            root: archive.root.clone(),
            path: archive.path.clone(),
            source_path: format!("{prefix}{inner}"),
            source_key: format!("{}!/{inner}", archive.source_key),
            kind: SourceKind::Motion(format),
            size,
            mtime: archive.mtime,
        }
    }

    /// Decodes one file's (or member's) bytes and writes its takes.
    fn index_bytes(&mut self, file: &SourceFile, format: Format, bytes: Vec<u8>, old: Option<&ManifestRow>, member: bool) -> Result<(), LakeError> {
        let hash = blake3::hash(&bytes).to_hex().to_string();
        if self.unchanged_content(file, &hash, old) {
            return Ok(());
        }
        let decoded = if member {
            decode::decode_member(format, &bytes, &self.shared.options.decode)
        } else {
            decode::decode(format, &bytes, &file.path, &self.shared.options.decode)
        };
        let takes = match decoded {
            Ok(t) => t,
            Err(e) => return self.fail(file, old, "decode", e, Some(hash)),
        };
        drop(bytes);
        if !member {
            self.counts.files_ok += 1;
        }
        self.read_done(file, old, Some(hash.clone()), "ok", takes.len());
        for take in takes {
            let sequence_id = sequence_id(&file.source_key, &take.clip);
            let skeleton_id = take.skeleton.id();
            let first_sighting = self.shared.seen_skeletons.lock().map(|mut s| s.insert(skeleton_id.clone())).unwrap_or(false);
            if first_sighting {
                let batch = tables::skeleton_batch(self.skeletons.schema(), &skeleton_id, &take.skeleton).map_err(arrow_bug("skeletons"))?;
                self.skeletons.write(&batch)?;
                self.counts.skeletons += 1;
            }
            let positions = kinematics::world_positions(&take.skeleton, &take.motion);
            let frames = positions.frame_count();
            let mut start = 0;
            while start < frames {
                let end = (start + FRAMES_PER_BATCH).min(frames);
                let batch = tables::frames_batch(self.frames.schema(), &sequence_id, take.motion.fps, &positions, start, end)
                    .map_err(arrow_bug("frames"))?;
                self.frames.write(&batch)?;
                start = end;
            }
            let features = match (&self.shared.options.features, self.shared.resampler) {
                (Some(config), Some(resampler)) => Some(self.features(&sequence_id, &take, config, resampler)?),
                _ => None,
            };
            self.counts.takes += 1;
            self.counts.frames += frames as u64;
            let row = SequenceRow {
                sequence_id,
                source_path: file.source_path.clone(),
                source_key: file.source_key.clone(),
                root: file.root.clone(),
                clip: take.clip,
                format: file.kind.as_str().to_string(),
                error: None,
                warnings: take.warnings,
                frame_count: Some(frames as i64),
                fps: Some(take.motion.fps),
                joint_count: Some(take.skeleton.len() as i32),
                skeleton_id: Some(skeleton_id),
                content_hash: Some(hash.clone()),
                bytes: file.size as i64,
                features,
                run_id: self.shared.work.run_id.to_string(),
            };
            self.push_sequence(row)?;
        }
        Ok(())
    }
}

impl Worker<'_> {
    /// Maps the take onto the canonical joints and writes its motion image; an unmappable
    /// skeleton is recorded, not an error.
    fn features(
        &mut self,
        sequence_id: &str,
        take: &crate::motion::Take,
        config: &FeatureConfig,
        resampler: &Resampler,
    ) -> Result<FeatureColumns, LakeError> {
        let unmapped = |counts: &mut Counts, reason: String| {
            counts.unmapped += 1;
            FeatureColumns { status: "unmapped".into(), notes: vec![reason], ..FeatureColumns::default() }
        };
        let mapping = match features::map_take(&take.skeleton, &take.motion, config.overrides.as_ref()) {
            Ok(m) => m,
            Err(u) => return Ok(unmapped(&mut self.counts, u.to_string())),
        };
        let positions = match features::canonical_positions(&take.skeleton, &take.motion, &mapping, &config.options) {
            Ok(p) => p,
            Err(e) => return Ok(unmapped(&mut self.counts, e.message)),
        };
        let (image, scaling) = match features::motion_image(&positions, &config.scaling, resampler) {
            Ok(r) => r,
            Err(e) => return Ok(unmapped(&mut self.counts, e.message)),
        };
        let mut start = 0;
        while start < image.frames {
            let end = (start + FRAMES_PER_BATCH).min(image.frames);
            let batch = tables::motion_images_batch(self.motion_images.schema(), sequence_id, &image, &positions, start, end)
                .map_err(arrow_bug("motion_images"))?;
            self.motion_images.write(&batch)?;
            start = end;
        }
        let batch = tables::joint_maps_batch(self.joint_maps.schema(), sequence_id, &mapping, &take.skeleton).map_err(arrow_bug("joint_maps"))?;
        self.joint_maps.write(&batch)?;
        self.counts.mapped += 1;
        Ok(FeatureColumns {
            status: "mapped".into(),
            method: Some(mapping.method.clone()),
            confidence: Some(mapping.confidence),
            notes: mapping.notes.clone(),
            image: Some(ImageColumns {
                height: image.height as i32,
                frame: positions.frame.as_str().to_string(),
                scaling,
                leg_length: positions.leg_length as f64,
            }),
        })
    }
}

/// BLAKE3 of a file, streamed (archives can be larger than memory should hold).
fn hash_file(path: &Path) -> std::io::Result<String> {
    let mut hasher = blake3::Hasher::new();
    hasher.update_reader(std::fs::File::open(path)?)?;
    Ok(hasher.finalize().to_hex().to_string())
}

fn arrow_bug(table: &'static str) -> impl Fn(arrow_schema::ArrowError) -> LakeError {
    move |_| LakeError::SchemaMismatch { table: table.to_string() }
}

fn worker(shared: &Shared, index: usize) -> Result<Counts, LakeError> {
    let mut w = Worker::new(shared, &format!("w{index}"));
    loop {
        if shared.failed.load(Ordering::Relaxed) {
            break;
        }
        let i = shared.next.fetch_add(1, Ordering::Relaxed);
        let Some(&(file, old)) = shared.order.get(i) else { break };
        if let Err(e) = w.index_file(file, old) {
            shared.failed.store(true, Ordering::Relaxed);
            return Err(e);
        }
        let done = shared.done_files.fetch_add(1, Ordering::Relaxed) + 1;
        shared.progress.inc(file.size);
        shared.progress.set_message(format!("{done}/{} files", shared.total_files));
    }
    w.finish()
}
