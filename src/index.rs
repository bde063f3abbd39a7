//! `index`: crawl → decode → kinematics → lake, on a rayon pool, written as it goes.
//!
//! Each worker thread owns its own part-file writers, so Parquet encoding and zstd run in parallel
//! and nothing is collected in memory beyond one take per thread. Files are handed out largest
//! first through a shared counter, which keeps both cores busy to the end of the run.
//! A bad file becomes a `sequences` row with status 'error'; only lake failures stop the run.

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::ProgressBar;
use serde::Serialize;

use crate::crawl::{self, Crawl, SourceFile};
use crate::decode::{self, DecodeError, DecodeOptions, ErrorKind, Format};
use crate::features::{self, FeatureOptions, MappingOverrides, Resampler, Scaling};
use crate::kinematics;
use crate::lake::tables::{self, FeatureColumns, ImageColumns, SequenceRow};
use crate::lake::{Lake, LakeError, PartWriter, Snapshot, TableSchema};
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
}

impl Default for IndexOptions {
    fn default() -> Self {
        IndexOptions { jobs: 0, decode: DecodeOptions::default(), features: Some(FeatureConfig::default()) }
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
#[derive(Debug, Clone, Serialize, PartialEq, Eq, PartialOrd, Ord)]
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
#[derive(Debug, Clone, Serialize)]
pub struct IndexSummary {
    /// Id of this run; every row it wrote carries it.
    pub run_id: String,
    /// The lake directory.
    pub lake: String,
    /// Files crawled (plus unreadable entries).
    pub files: u64,
    /// Files that produced at least one ok take.
    pub files_ok: u64,
    /// Files recorded as errors.
    pub files_failed: u64,
    /// Takes decoded (status ok).
    pub takes: u64,
    /// Frames written.
    pub frames: u64,
    /// Distinct skeletons written.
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
    /// A ROOT argument does not exist.
    #[error(transparent)]
    MissingRoot(#[from] crawl::MissingRoot),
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
}

#[derive(Default)]
struct Counts {
    files_ok: u64,
    takes: u64,
    frames: u64,
    skeletons: u64,
    mapped: u64,
    unmapped: u64,
    failures: Vec<FailedFile>,
}

/// A new run id: UTC time to the second plus the process id, sortable and unique per machine.
pub fn new_run_id() -> String {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    format!("{}-{}-{:03}", utc_compact(now.as_secs() as i64), std::process::id(), now.subsec_millis())
}

fn utc_parts(secs: i64) -> (i64, u32, u32, i64, i64, i64) {
    let (y, m, d) = civil_from_days(secs.div_euclid(86_400));
    let t = secs.rem_euclid(86_400);
    (y, m, d, t / 3600, t / 60 % 60, t % 60)
}

fn utc_compact(secs: i64) -> String {
    let (y, m, d, h, min, s) = utc_parts(secs);
    format!("{y:04}{m:02}{d:02}T{h:02}{min:02}{s:02}Z")
}

/// A time as RFC 3339 UTC to the millisecond, e.g. `2026-12-12T14:49:48.123Z`.
pub fn utc_timestamp(t: std::time::SystemTime) -> String {
    let since = t.duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    let (y, m, d, h, min, s) = utc_parts(since.as_secs() as i64);
    format!("{y:04}-{m:02}-{d:02}T{h:02}:{min:02}:{s:02}.{:03}Z", since.subsec_millis())
}

/// Days since 1970-01-01 to (year, month, day), proleptic Gregorian (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + (m <= 2) as i64, m, d)
}

/// The stable id of a take: BLAKE3 of source path and clip.
pub fn sequence_id(source_path: &str, clip: &str) -> String {
    let mut h = blake3::Hasher::new();
    h.update(source_path.as_bytes());
    h.update(&[0]);
    h.update(clip.as_bytes());
    short_hex(h.finalize().as_bytes())
}

/// Indexes `roots` into the lake at `lake_dir`, replacing the tables `index` owns atomically.
pub fn run(roots: &[PathBuf], lake_dir: &std::path::Path, options: &IndexOptions, progress: &ProgressBar) -> Result<IndexSummary, IndexError> {
    let started = Instant::now();
    let crawl = crawl::crawl(roots)?;
    let lake = Lake::open(lake_dir)?;
    let run_id = new_run_id();
    let snapshot = lake.begin_snapshot(&run_id, &TABLES)?;
    let jobs = if options.jobs == 0 { std::thread::available_parallelism().map_or(1, |n| n.get()) } else { options.jobs };
    progress.set_length(crawl.total_bytes());
    let counts = index_files(&crawl, &snapshot, options, jobs, progress)?;
    progress.finish_and_clear();
    snapshot.publish()?;
    let seconds = started.elapsed().as_secs_f64();
    let bytes = crawl.total_bytes();
    let mut errors_by_kind = BTreeMap::new();
    for f in &counts.failures {
        *errors_by_kind.entry(f.kind.clone()).or_insert(0) += 1;
    }
    let mut failures = counts.failures;
    failures.sort();
    Ok(IndexSummary {
        run_id,
        lake: crawl::display_path(lake_dir),
        files: (crawl.files.len() + crawl.problems.len()) as u64,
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
    })
}

fn index_files(crawl: &Crawl, snapshot: &Snapshot, options: &IndexOptions, jobs: usize, progress: &ProgressBar) -> Result<Counts, IndexError> {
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
    let mut order: Vec<&SourceFile> = crawl.files.iter().collect();
    order.sort_by(|a, b| b.size.cmp(&a.size).then_with(|| a.source_path.cmp(&b.source_path)));
    let shared = Shared {
        order,
        next: AtomicUsize::new(0),
        done_files: AtomicUsize::new(0),
        failed: AtomicBool::new(false),
        seen_skeletons: Mutex::new(HashSet::new()),
        options,
        snapshot,
        schemas: &schemas,
        progress,
        total_files: crawl.files.len(),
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
    for p in &crawl.problems {
        let format = Format::from_path(std::path::Path::new(&p.path)).map_or("unknown", |f| f.as_str());
        let row = SequenceRow {
            sequence_id: sequence_id(&p.path, ""),
            source_path: p.path.clone(),
            root: p.root.clone(),
            format: format.to_string(),
            error: Some(("crawl".into(), ErrorKind::Io.as_str().into(), p.message.clone())),
            run_id: snapshot.run_id().to_string(),
            ..SequenceRow::default()
        };
        problems.counts.failures.push(FailedFile { source_path: p.path.clone(), stage: "crawl".into(), kind: "io".into(), message: p.message.clone() });
        problems.push_sequence(row)?;
    }
    let mut all = results;
    all.push(problems.finish());
    for r in all {
        let c = r?;
        total.files_ok += c.files_ok;
        total.takes += c.takes;
        total.frames += c.frames;
        total.skeletons += c.skeletons;
        total.mapped += c.mapped;
        total.unmapped += c.unmapped;
        total.failures.extend(c.failures);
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
    order: Vec<&'a SourceFile>,
    next: AtomicUsize,
    done_files: AtomicUsize,
    failed: AtomicBool,
    seen_skeletons: Mutex<HashSet<String>>,
    options: &'a IndexOptions,
    snapshot: &'a Snapshot,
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
        let s = shared.snapshot;
        Worker {
            shared,
            sequences: s.writer(&shared.schemas.sequences, tag),
            skeletons: s.writer(&shared.schemas.skeletons, tag),
            frames: s.writer(&shared.schemas.frames, tag),
            motion_images: s.writer(&shared.schemas.motion_images, tag),
            joint_maps: s.writer(&shared.schemas.joint_maps, tag),
            pending: Vec::new(),
            counts: Counts::default(),
        }
    }

    fn push_sequence(&mut self, row: SequenceRow) -> Result<(), LakeError> {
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
        self.sequences.finish()?;
        self.skeletons.finish()?;
        self.frames.finish()?;
        self.motion_images.finish()?;
        self.joint_maps.finish()?;
        Ok(self.counts)
    }

    fn fail(&mut self, file: &SourceFile, stage: &str, error: DecodeError, hash: Option<String>) -> Result<(), LakeError> {
        let message = error.to_string();
        self.counts.failures.push(FailedFile {
            source_path: file.source_path.clone(),
            stage: stage.to_string(),
            kind: error.kind.as_str().to_string(),
            message: message.clone(),
        });
        let row = SequenceRow {
            sequence_id: sequence_id(&file.source_path, ""),
            source_path: file.source_path.clone(),
            root: file.root.clone(),
            format: file.format.as_str().to_string(),
            error: Some((stage.to_string(), error.kind.as_str().to_string(), message)),
            content_hash: hash,
            bytes: file.size as i64,
            run_id: self.shared.snapshot.run_id().to_string(),
            ..SequenceRow::default()
        };
        self.push_sequence(row)
    }

    fn index_file(&mut self, file: &SourceFile) -> Result<(), LakeError> {
        let limits = &self.shared.options.decode.limits;
        if file.size > limits.max_file_bytes {
            let e = DecodeError::new(ErrorKind::Limit, format!("file is {} bytes, over the limit of {} (max_file_bytes)", file.size, limits.max_file_bytes));
            return self.fail(file, "read", e, None);
        }
        let bytes = match std::fs::read(&file.path) {
            Ok(b) => b,
            Err(e) => return self.fail(file, "read", DecodeError::new(ErrorKind::Io, e.to_string()), None),
        };
        let hash = blake3::hash(&bytes).to_hex().to_string();
        let takes = match decode::decode(file.format, &bytes, &file.path, &self.shared.options.decode) {
            Ok(t) => t,
            Err(e) => return self.fail(file, "decode", e, Some(hash)),
        };
        drop(bytes);
        for take in takes {
            let sequence_id = sequence_id(&file.source_path, &take.clip);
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
                root: file.root.clone(),
                clip: take.clip,
                format: file.format.as_str().to_string(),
                error: None,
                warnings: take.warnings,
                frame_count: Some(frames as i64),
                fps: Some(take.motion.fps),
                joint_count: Some(take.skeleton.len() as i32),
                skeleton_id: Some(skeleton_id),
                content_hash: Some(hash.clone()),
                bytes: file.size as i64,
                features,
                run_id: self.shared.snapshot.run_id().to_string(),
            };
            self.push_sequence(row)?;
        }
        self.counts.files_ok += 1;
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
        let Some(file) = shared.order.get(i) else { break };
        if let Err(e) = w.index_file(file) {
            shared.failed.store(true, Ordering::Relaxed);
            return Err(e);
        }
        let done = shared.done_files.fetch_add(1, Ordering::Relaxed) + 1;
        shared.progress.inc(file.size);
        shared.progress.set_message(format!("{done}/{} files", shared.total_files));
    }
    w.finish()
}
