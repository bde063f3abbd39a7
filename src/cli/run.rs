//! `motionlake run PIPELINE.toml`: the stages of a pipeline file, in order.
//!
//! Each stage is the subcommand of the same name, given the file's settings: the pipeline file
//! holds what the pipeline means, the flags of `run` only how this run behaves (threads, quiet).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::time::{Instant, SystemTime};

use anyhow::Context;
use clap::Args;
use motionlake::exports;
use motionlake::exports::report::{self, ReportInput, StageRow};
use motionlake::index;
use motionlake::labels::contact::{self, ContactParams};
use motionlake::lake::runs::{self, RunRow};
use motionlake::lake::{clock, Lake};
use motionlake::archive::ArchiveLimits;
use motionlake::limits::Limits;
use motionlake::segments::SegmentOptions;
use serde::Deserialize;

use super::index::{FrameArg, IndexArgs, ScalingArg};

/// Run a pipeline: index, auto-label, segment and export, as a TOML file says
///
/// The stages run in this order; each is the subcommand of the same name and prints its summary:
///
///   [index]     crawl the roots and (re)write the lake (`motionlake index`)
///   [labels]    foot-contact auto-labels, source auto:contact-v1 (`motionlake labels auto`)
///   [experiment] train and compare networks under label noise (`motionlake experiment`)
///   [segment]   segment every take with a trained model (`motionlake segment`)
///   [graph]     the motion graph and its exports (`motionlake graph`)
///
/// Only [index] is required; a stage whose table is absent is skipped. pipelines/README.md
/// documents every key, and pipelines/sample.toml (what `make run` runs) and
/// pipelines/nightly.toml are examples. Unknown keys are errors naming the key and its line.
/// Relative paths are relative to the working directory, as on the command line.
///
/// The run stops at the first stage that fails; the stages before it have published their
/// tables. Every run, failed ones included, appends a row to the lake's `runs` table: start and
/// end time, counts per stage, status, motionlake version and model id.
///
/// Exit status: 0 when every stage completed, 1 when files failed to index or takes could not
/// be exported and strict = true, 2 when the file is invalid or a stage failed.
///
/// Examples:
///
///   motionlake run pipelines/sample.toml
///
///   motionlake run pipelines/nightly.toml --check
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct RunArgs {
    /// The pipeline file (TOML).
    #[arg(value_name = "PIPELINE")]
    pub pipeline: PathBuf,

    /// Check the file (keys, values, that the files it names exist) and run nothing.
    #[arg(long)]
    pub check: bool,

    /// Worker threads for every stage (0 = one per core).
    #[arg(long, short = 'j', value_name = "N")]
    pub jobs: Option<usize>,

    /// The ONNX Runtime library for [segment] (else ORT_DYLIB_PATH, else the setup directory).
    #[arg(long, value_name = "PATH")]
    pub ort_lib: Option<PathBuf>,

    /// Read every source file again, even those the lake's manifest says are unchanged.
    #[arg(long)]
    pub force: bool,

    /// No progress bars.
    #[arg(long, short)]
    pub quiet: bool,
}

/// A pipeline file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// The lake every stage reads and writes.
    pub lake: PathBuf,
    /// Exit with status 1 when files failed to index, or takes could not be exported.
    #[serde(default)]
    pub strict: bool,
    /// `[index]`.
    pub index: IndexStage,
    /// `[labels]`.
    pub labels: Option<LabelsStage>,
    /// `[experiment]`.
    pub experiment: Option<motionlake::model::experiment::ExperimentSettings>,
    /// `[segment]`.
    pub segment: Option<SegmentStage>,
    /// `[graph]`.
    pub graph: Option<GraphStage>,
}

fn default_fps() -> f64 {
    30.0
}
fn default_height() -> usize {
    224
}
fn yes() -> bool {
    true
}

/// `[index]`: what `motionlake index` reads and how it makes motion images.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexStage {
    /// Directories (or files) to crawl.
    pub roots: Vec<PathBuf>,
    /// Frame rate glTF animations are sampled at.
    #[serde(default = "default_fps")]
    pub gltf_fps: f64,
    /// Make motion images (and canonical joint maps).
    #[serde(default = "yes")]
    pub images: bool,
    /// Motion image height H.
    #[serde(default = "default_height")]
    pub image_height: usize,
    /// `root`, `body` or `heading`.
    #[serde(default = "default_frame")]
    pub local_frame: FrameArg,
    /// `per-take` or `dataset` (needs `ranges`).
    #[serde(default = "default_scaling")]
    pub scaling: ScalingArg,
    /// Ranges file for dataset scaling (`motionlake ranges`).
    pub ranges: Option<PathBuf>,
    /// Joint-map overrides (TOML).
    pub joint_map: Option<PathBuf>,
    /// Size limits checked before allocating.
    #[serde(default)]
    pub limits: Limits,
    /// Limits for archives read in place.
    #[serde(default)]
    pub archives: ArchiveLimits,
}

fn default_frame() -> FrameArg {
    FrameArg::Body
}
fn default_scaling() -> ScalingArg {
    ScalingArg::PerTake
}

/// `[labels]`: label sources to (re)make.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabelsStage {
    /// Foot-contact auto-labels (source auto:contact-v1).
    #[serde(default = "yes")]
    pub auto: bool,
}

/// `[segment]`: the model that segments every take.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentStage {
    /// The ONNX model (`motionlake train` writes one).
    pub model: PathBuf,
    /// Segment again takes the model already segmented.
    #[serde(default)]
    pub force: bool,
}

/// `[graph]`: the motion graph and its exports.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphStage {
    /// The output folder.
    pub output: PathBuf,
    /// The segment source (`segments`, `labels`, `segments:<id>` or a labels source).
    #[serde(default = "default_source")]
    pub source: String,
    /// Drop segments less confident than this.
    pub min_confidence: Option<f32>,
    /// Drop segments shorter than this many frames.
    #[serde(default = "one")]
    pub min_frames: usize,
    /// Primitive → node map (TOML); default: the built-in Morphable Graphs map.
    pub node_map: Option<PathBuf>,
    /// The skeleton of the Morphable Graphs output.
    pub skeleton: Option<String>,
    /// Cut clips and write the Morphable Graphs package.
    #[serde(default = "yes")]
    pub clips: bool,
    /// The Stage-A clips' frame rate: a number, or "native".
    #[serde(default = "default_clip_fps")]
    pub clip_fps: String,
}

fn default_clip_fps() -> String {
    "120".into()
}

fn default_source() -> String {
    "segments".into()
}
fn one() -> usize {
    1
}

/// Reads and checks a pipeline file: TOML keys and types (with the line of a bad key), then
/// values and the files it names.
pub fn load(path: &Path) -> anyhow::Result<Pipeline> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading pipeline {}", path.display()))?;
    let pipeline: Pipeline = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let bad = |m: String| anyhow::anyhow!("{}: {m}", path.display());
    let i = &pipeline.index;
    if i.roots.is_empty() {
        return Err(bad("[index] roots is empty".into()));
    }
    let mut files: Vec<(&str, &Path)> = i.roots.iter().map(|r| ("[index] root", r.as_path())).collect();
    files.extend(i.ranges.iter().map(|p| ("[index] ranges", p.as_path())));
    files.extend(i.joint_map.iter().map(|p| ("[index] joint_map", p.as_path())));
    if let Some(s) = &pipeline.segment {
        files.push(("[segment] model", &s.model));
    }
    if let Some(e) = &pipeline.experiment {
        e.validate().map_err(|e| bad(format!("[experiment] {e}")))?;
    }
    if let Some(g) = &pipeline.graph {
        files.extend(g.node_map.iter().map(|p| ("[graph] node_map", p.as_path())));
        if let Some(map) = &g.node_map {
            motionlake::exports::node_map::NodeMap::load(map)?;
        }
        if g.min_confidence.is_some_and(|x| !(0.0..=1.0).contains(&x)) {
            return Err(bad("[graph] min_confidence must be between 0 and 1".into()));
        }
    }
    for (key, file) in files {
        if !file.exists() {
            return Err(bad(format!("{key} {} does not exist", file.display())));
        }
    }
    Ok(pipeline)
}

/// The stages a run went through, with their timings and counts for the report.
struct StageLog {
    names: Vec<&'static str>,
    rows: Vec<StageRow>,
    started: Instant,
    quiet: bool,
}

impl StageLog {
    fn begin(&mut self, name: &'static str) {
        self.names.push(name);
        self.started = Instant::now();
        if !self.quiet {
            eprintln!("== {name}");
        }
    }

    fn done(&mut self, counts: String) {
        let name = self.names.last().copied().unwrap_or("start").to_string();
        self.rows.push(StageRow { name, seconds: self.started.elapsed().as_secs_f64(), counts });
    }

    /// The rows, with the stage that failed (if one did) as the last.
    fn finish(mut self) -> Vec<StageRow> {
        if self.names.len() > self.rows.len() {
            self.done("failed".into());
        }
        self.rows
    }
}

/// Runs `motionlake run`.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let p = load(&args.pipeline)?;
    if args.check {
        let stages: Vec<&str> = [
            Some("index"),
            p.labels.as_ref().map(|_| "labels"),
            p.experiment.as_ref().map(|_| "experiment"),
            p.segment.as_ref().map(|_| "segment"),
            p.graph.as_ref().map(|_| "graph"),
        ]
            .into_iter()
            .flatten()
            .collect();
        println!("{}: valid; stages {}; lake {}", args.pipeline.display(), stages.join(" → "), p.lake.display());
        return Ok(ExitCode::SUCCESS);
    }
    let (started, clock) = (SystemTime::now(), Instant::now());
    let mut row = RunRow {
        run_id: clock::new_run_id(),
        pipeline: args.pipeline.display().to_string(),
        started_at: clock::utc_timestamp(started),
        motionlake_version: env!("CARGO_PKG_VERSION").to_string(),
        ..RunRow::default()
    };
    let mut log = StageLog { names: Vec::new(), rows: Vec::new(), started: Instant::now(), quiet: args.quiet };
    let result = run_stages(&args, &p, &mut row, &mut log);
    let mut stages = log.names.clone();
    row.seconds = clock.elapsed().as_secs_f64();
    row.ended_at = clock::utc_timestamp(SystemTime::now());
    row.status = match &result {
        Ok(code) if *code == ExitCode::SUCCESS => "ok".into(),
        Ok(_) => "bad_input".into(),
        Err(e) => {
            row.error = Some(format!("{}: {e:#}", stages.last().copied().unwrap_or("start")));
            "failed".into()
        }
    };
    let timings = log.finish();
    // Every run, failed ones too, leaves its report and its runs row in the lake (if it exists).
    if p.lake.exists() {
        let report_path = p.lake.join("report.html");
        let input = ReportInput {
            pipeline: row.pipeline.clone(),
            run_id: row.run_id.clone(),
            status: row.status.clone(),
            error: row.error.clone(),
            started_at: row.started_at.clone(),
            seconds: row.seconds,
            stages: timings,
            graph_svg: p.graph.as_ref().map(|g| g.output.join("graph.svg")).filter(|_| stages.contains(&"graph")),
        };
        // Pinned: other writers may publish while the report reads its tables.
        match Lake::open(&p.lake).and_then(|l| l.pinned()).map_err(anyhow::Error::from).and_then(|lake| report::write_report(&lake, &input, &report_path).map_err(anyhow::Error::from)) {
            Ok(_) => {
                stages.push("report");
                if !args.quiet {
                    eprintln!("== report {}", report_path.display());
                }
            }
            Err(e) => eprintln!("warning: the run report could not be written: {e:#}"),
        }
    }
    row.stages = stages.join(",");
    if p.lake.exists() {
        match Lake::open(&p.lake).map_err(anyhow::Error::from).and_then(|lake| runs::append(&lake, &row).map_err(anyhow::Error::from)) {
            Ok(()) => {
                if !args.quiet {
                    eprintln!("== run {} {} in {:.1} s (table runs)", row.run_id, row.status, row.seconds);
                }
            }
            Err(e) => eprintln!("warning: the run could not be recorded in the runs table: {e:#}"),
        }
    }
    result
}

fn run_stages(args: &RunArgs, p: &Pipeline, row: &mut RunRow, stages: &mut StageLog) -> anyhow::Result<ExitCode> {
    let jobs = args.jobs;
    let runtime = super::segment::RuntimeArgs { ort_lib: args.ort_lib.clone(), jobs: jobs.unwrap_or(0), ort_threads: 1 };
    // Loaded before the crawl: an unusable model or ONNX Runtime fails the run before any work.
    let model = p.segment.as_ref().map(|s| super::segment::load_model(&s.model, &runtime)).transpose()?;
    let mut bad_input = false;
    let i = &p.index;
    stages.begin("index");
    let index_args = IndexArgs {
        roots: i.roots.clone(),
        lake: p.lake.clone(),
        jobs,
        gltf_fps: i.gltf_fps,
        strict: p.strict,
        force: args.force,
        shard: None,
        quiet: args.quiet,
        json: false,
        max_file_bytes: i.limits.max_file_bytes,
        max_frames: i.limits.max_frames,
        max_joints: i.limits.max_joints,
        max_channels: i.limits.max_channels,
        max_values: i.limits.max_values,
        max_line_bytes: i.limits.max_line_bytes,
        max_buffer_bytes: i.limits.max_buffer_bytes,
        max_accessor_count: i.limits.max_accessor_count,
        max_members: i.archives.max_members,
        max_member_bytes: i.archives.max_member_bytes,
        max_total_bytes: i.archives.max_total_bytes,
        max_ratio: i.archives.max_ratio,
        max_depth: i.archives.max_depth,
        no_images: !i.images,
        image_height: i.image_height,
        local_frame: i.local_frame,
        scaling: i.scaling,
        ranges: i.ranges.clone(),
        joint_map: i.joint_map.clone(),
        model: None,
        ort_lib: None,
    };
    let options = super::index::index_options(&index_args)?;
    let summary = index::run(&i.roots, &p.lake, &options, &super::index::progress(args.quiet)).with_context(|| format!("indexing into {}", p.lake.display()))?;
    super::index::print_summary(&summary);
    (row.files, row.files_failed, row.takes, row.frames) = (Some(summary.files), Some(summary.files_failed), Some(summary.takes), Some(summary.frames));
    row.index_seconds = Some(summary.seconds);
    bad_input |= summary.any_failed();
    stages.done(format!(
        "{} files read ({} failed), {} unchanged, {} deleted; {} takes, {} frames",
        summary.files, summary.files_failed, summary.files_unchanged, summary.files_deleted, summary.takes, summary.frames
    ));
    let lake = Lake::open(&p.lake)?;
    if p.labels.as_ref().is_some_and(|l| l.auto) {
        stages.begin("labels");
        let s = contact::label_lake(&lake, &ContactParams::default(), None).context("auto-labelling")?;
        println!("labels {}: {} takes labelled, {} skipped", s.source, s.takes.len(), s.skipped.len());
        stages.done(format!("{}: {} takes labelled, {} skipped", s.source, s.takes.len(), s.skipped.len()));
        row.takes_labelled = Some(s.takes.len() as u64);
    }
    if let Some(settings) = &p.experiment {
        stages.begin("experiment");
        let command = super::experiment::shell_line(&std::env::args().collect::<Vec<_>>());
        let results = super::experiment::run_settings(&lake, settings, args.quiet, &command, None).context("the experiment")?;
        let cells: usize = results.iter().map(|r| r.conditions.len()).sum();
        let summary = format!("{} networks x {} conditions x {} folds ({} training runs)", results.len(), settings.conditions().len(), settings.folds, cells * settings.folds);
        println!("experiment: {summary}{}", settings.output.as_ref().map_or(String::new(), |d| format!("; results in {}", d.join("comparison.md").display())));
        stages.done(summary);
    }
    if let (Some(seg), Some(model)) = (&p.segment, &model) {
        stages.begin("segment");
        let options = SegmentOptions { force: seg.force, ..SegmentOptions::default() };
        let s = super::segment::segment(&lake, model, &runtime, &options, args.quiet)?;
        super::segment::print_summary(&s);
        (row.takes_segmented, row.segments, row.model_id) = (Some(s.takes as u64), Some(s.segments as u64), Some(s.model_id.clone()));
        stages.done(format!("model {}: {} takes segmented ({} already done), {} segments", s.model_id, s.takes, s.already_segmented, s.segments));
    }
    if let Some(g) = &p.graph {
        stages.begin("graph");
        let options = super::graph::export_options(&super::graph::GraphArgs {
            lake: p.lake.clone(),
            source: g.source.clone(),
            min_confidence: g.min_confidence,
            min_frames: g.min_frames,
            node_map: g.node_map.clone(),
            no_clips: !g.clips,
            skeleton: g.skeleton.clone(),
            clip_fps: super::graph::parse_clip_fps(&g.clip_fps).map_err(|e| anyhow::anyhow!("[graph] clip_fps: {e}"))?,
            output: g.output.clone(),
            strict: p.strict,
            json: false,
            quiet: args.quiet,
        })?;
        let s = exports::export(&lake, &options, &g.output, &super::graph::progress(args.quiet))?;
        super::graph::print_summary(&s);
        if !s.package_problems.is_empty() {
            anyhow::bail!("the Morphable Graphs package breaks {} loader rule(s): {}", s.package_problems.len(), s.package_problems.join("; "));
        }
        (row.graph_nodes, row.graph_clips, row.export_problems) = (Some(s.nodes as u64), Some(s.clips as u64), Some(s.failures() as u64));
        bad_input |= s.failures() > 0;
        stages.done(format!("{} nodes, {} clips, {} takes not exported", s.nodes, s.clips, s.problems.len()));
    }
    Ok(if p.strict && bad_input { ExitCode::from(super::EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}
