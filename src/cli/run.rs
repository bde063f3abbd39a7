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
use motionlake::index;
use motionlake::labels::contact::{self, ContactParams};
use motionlake::lake::runs::{self, RunRow};
use motionlake::lake::Lake;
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
///   [segment]   segment every take with a DT-FCN model (`motionlake segment`)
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

fn stage(name: &'static str, quiet: bool, stages: &mut Vec<&'static str>) {
    stages.push(name);
    if !quiet {
        eprintln!("== {name}");
    }
}

/// Runs `motionlake run`.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let p = load(&args.pipeline)?;
    if args.check {
        let stages: Vec<&str> = [Some("index"), p.labels.as_ref().map(|_| "labels"), p.segment.as_ref().map(|_| "segment"), p.graph.as_ref().map(|_| "graph")]
            .into_iter()
            .flatten()
            .collect();
        println!("{}: valid; stages {}; lake {}", args.pipeline.display(), stages.join(" → "), p.lake.display());
        return Ok(ExitCode::SUCCESS);
    }
    let (started, clock) = (SystemTime::now(), Instant::now());
    let mut row = RunRow {
        run_id: index::new_run_id(),
        pipeline: args.pipeline.display().to_string(),
        started_at: index::utc_timestamp(started),
        motionlake_version: env!("CARGO_PKG_VERSION").to_string(),
        ..RunRow::default()
    };
    let mut stages = Vec::new();
    let result = run_stages(&args, &p, &mut row, &mut stages);
    row.stages = stages.join(",");
    row.seconds = clock.elapsed().as_secs_f64();
    row.ended_at = index::utc_timestamp(SystemTime::now());
    row.status = match &result {
        Ok(code) if *code == ExitCode::SUCCESS => "ok".into(),
        Ok(_) => "bad_input".into(),
        Err(e) => {
            row.error = Some(format!("{}: {e:#}", stages.last().copied().unwrap_or("start")));
            "failed".into()
        }
    };
    // A failed run is recorded too, when the lake exists to record it in.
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

fn run_stages(args: &RunArgs, p: &Pipeline, row: &mut RunRow, stages: &mut Vec<&'static str>) -> anyhow::Result<ExitCode> {
    let jobs = args.jobs;
    let runtime = super::segment::RuntimeArgs { ort_lib: args.ort_lib.clone(), jobs: jobs.unwrap_or(0), ort_threads: 1 };
    // Loaded before the crawl: an unusable model or ONNX Runtime fails the run before any work.
    let model = p.segment.as_ref().map(|s| super::segment::load_model(&s.model, &runtime)).transpose()?;
    let mut bad_input = false;
    let i = &p.index;
    stage("index", args.quiet, stages);
    let index_args = IndexArgs {
        roots: i.roots.clone(),
        lake: p.lake.clone(),
        jobs,
        gltf_fps: i.gltf_fps,
        strict: p.strict,
        quiet: args.quiet,
        json: false,
        max_file_bytes: i.limits.max_file_bytes,
        max_frames: i.limits.max_frames,
        max_joints: i.limits.max_joints,
        max_channels: i.limits.max_channels,
        max_values: i.limits.max_values,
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
    bad_input |= summary.files_failed > 0;
    let lake = Lake::open(&p.lake)?;
    if p.labels.as_ref().is_some_and(|l| l.auto) {
        stage("labels", args.quiet, stages);
        let s = contact::label_lake(&lake, &ContactParams::default(), None).context("auto-labelling")?;
        println!("labels {}: {} takes labelled, {} skipped", s.source, s.takes.len(), s.skipped.len());
        row.takes_labelled = Some(s.takes.len() as u64);
    }
    if let (Some(seg), Some(model)) = (&p.segment, &model) {
        stage("segment", args.quiet, stages);
        let options = SegmentOptions { force: seg.force, ..SegmentOptions::default() };
        let s = super::segment::segment(&lake, model, &runtime, &options, args.quiet)?;
        super::segment::print_summary(&s);
        (row.takes_segmented, row.segments, row.model_id) = (Some(s.takes as u64), Some(s.segments as u64), Some(s.model_id.clone()));
    }
    if let Some(g) = &p.graph {
        stage("graph", args.quiet, stages);
        let options = super::graph::export_options(&super::graph::GraphArgs {
            lake: p.lake.clone(),
            source: g.source.clone(),
            min_confidence: g.min_confidence,
            min_frames: g.min_frames,
            node_map: g.node_map.clone(),
            no_clips: !g.clips,
            skeleton: g.skeleton.clone(),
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
        (row.graph_nodes, row.graph_clips, row.export_problems) = (Some(s.nodes as u64), Some(s.clips as u64), Some(s.problems.len() as u64));
        bad_input |= !s.problems.is_empty();
    }
    Ok(if p.strict && bad_input { ExitCode::from(super::EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}
