//! Pipeline files: the stages of one TOML file, checked as a whole, then run in order.
//!
//! A pipeline file holds what a pipeline means; each of its tables is the settings struct of
//! one stage, the same struct the stage's subcommand flattens into its flags, so a key, its flag
//! and its check are one field ([`crate::index::IndexConfig`], [`crate::labels::config::LabelsConfig`],
//! [`crate::model::experiment::ExperimentSettings`], [`crate::segments::SegmentConfig`],
//! [`crate::exports::config::GraphConfig`]; `[report]` is [`crate::exports::report::ReportConfig`],
//! which has no subcommand).
//! [`Pipeline::load`] parses and prepares: every value is checked and every settings file it
//! names is read, once, into a [`PreparedPipeline`]. `motionlake run --check` stops there, and
//! [`run`] runs the prepared stages: index → labels → experiment → segment → graph, then the report.
//!
//! pipelines/README.md documents every key.

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use indicatif::ProgressBar;
use serde::Deserialize;

use crate::config::ConfigError;
use crate::exports::config::GraphConfig;
use crate::exports::report::{self, ReportConfig, ReportInput, StageRow};
use crate::exports::{self, ExportSummary};
use crate::index::{self, IndexConfig, IndexSummary};
use crate::labels::config::LabelsConfig;
use crate::labels::contact::{self, AutoSummary};
use crate::lake::runs::{self, RunRow};
use crate::lake::{clock, Lake};
use crate::model::crossdata::CrossResult;
use crate::model::experiment::{self, ArchResult, ExperimentSettings};
use crate::model::runtime::SegmentModel;
use crate::segments::{self, SegmentConfig, SegmentOptions, SegmentSummary};

/// A pipeline file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pipeline {
    /// The lake every stage reads and writes.
    pub lake: PathBuf,
    /// Decode strictly (see `index --strict`), and count files that failed to index and takes
    /// that could not be exported as a failed run ([`RunOutcome::bad_input`]).
    #[serde(default)]
    pub strict: bool,
    /// `[index]`: required.
    pub index: IndexConfig,
    /// `[labels]`.
    pub labels: Option<LabelsConfig>,
    /// `[experiment]`.
    pub experiment: Option<ExperimentSettings>,
    /// `[segment]`.
    pub segment: Option<SegmentConfig>,
    /// `[graph]`.
    pub graph: Option<GraphConfig>,
    /// `[report]`: what the run report shows (it is written whenever the lake exists).
    pub report: Option<ReportConfig>,
    /// `[delta]`: where `motionlake run` pushes the lake as Delta tables once a run completes.
    pub delta: Option<DeltaSettings>,
}

/// `[delta]`: push the lake to Delta Lake tables after a completed run (`motionlake delta push`).
///
/// Only the settings live here: the push itself is the binary's (cargo feature `delta`), so that
/// the library and its tests do not link delta-rs.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeltaSettings {
    /// The Delta lake: a local path, or an `s3://`, `gs://` or `az://` URL.
    pub to: String,
}

/// A pipeline whose values are checked and whose settings files are read ([`Pipeline::prepare`]):
/// what [`run`] runs.
#[derive(Debug, Clone)]
pub struct PreparedPipeline {
    pipeline: Pipeline,
    /// `[index]` as library options (one worker per core, no `--force`; a run sets both).
    index: index::IndexOptions,
    /// `[graph]` as library options, its node map loaded.
    graph: Option<exports::ExportOptions>,
}

impl PreparedPipeline {
    /// The pipeline file's settings.
    pub fn pipeline(&self) -> &Pipeline {
        &self.pipeline
    }
}

impl std::ops::Deref for PreparedPipeline {
    type Target = Pipeline;

    fn deref(&self) -> &Pipeline {
        &self.pipeline
    }
}

/// One stage of a pipeline, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Stage {
    /// `[index]`.
    Index,
    /// `[labels]`.
    Labels,
    /// `[experiment]`.
    Experiment,
    /// `[segment]`.
    Segment,
    /// `[graph]`.
    Graph,
}

impl Stage {
    /// The table's name, which is also the subcommand's.
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::Index => "index",
            Stage::Labels => "labels",
            Stage::Experiment => "experiment",
            Stage::Segment => "segment",
            Stage::Graph => "graph",
        }
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Why a pipeline could not be loaded or a stage failed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The file could not be read.
    #[error("reading pipeline {path}: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        cause: String,
    },
    /// Not TOML, an unknown key, or a value of the wrong type (the message has the line).
    #[error("{origin}: {message}")]
    Parse {
        /// The file, or what the text came from.
        origin: String,
        /// The parser's message, with the line and a caret, cut short.
        message: String,
    },
    /// A value a stage cannot use, or a file it names that is missing.
    #[error("{origin}: {cause}")]
    Config {
        /// The file, or what the text came from.
        origin: String,
        /// The key and what is wrong with it.
        cause: ConfigError,
    },
    /// A stage failed; the stages before it have published their tables.
    #[error("{stage}: {cause}")]
    Stage {
        /// The stage.
        stage: Stage,
        /// Why, with its causes (the message says them all, so there is no `source()`).
        cause: Box<dyn std::error::Error + Send + Sync>,
    },
}

fn stage_error(stage: Stage) -> impl Fn(Box<dyn std::error::Error + Send + Sync>) -> PipelineError {
    move |cause| PipelineError::Stage { stage, cause }
}

impl Pipeline {
    /// Parses a pipeline file's text: keys and types, not values (see [`Pipeline::validate`]).
    /// `origin` names the text in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Pipeline, PipelineError> {
        toml::from_str(text).map_err(|e| PipelineError::Parse { origin: origin.to_string(), message: crate::limits::clip_lines(&e.to_string(), 160, 12) })
    }

    /// Reads, parses and prepares a pipeline file: what `motionlake run` runs, and all that
    /// `run --check` checks.
    pub fn load(path: &Path) -> Result<PreparedPipeline, PipelineError> {
        let text = crate::config::read_settings_file(path).map_err(|cause| PipelineError::Read { path: path.to_path_buf(), cause })?;
        let origin = path.display().to_string();
        let pipeline = Pipeline::from_toml(&text, &origin)?;
        pipeline.prepare().map_err(|cause| PipelineError::Config { origin, cause })
    }

    /// Checks every stage's values and reads the files they name (ranges, joint map, node map),
    /// with the checks each stage's subcommand makes of its flags; nothing is read from the
    /// roots or written. The result carries what was read, so a run reads each file once.
    pub fn prepare(self) -> Result<PreparedPipeline, ConfigError> {
        // In run order, so the first message is about the first stage that would fail.
        let index = self.index.options(0, self.strict, false)?;
        self.check_stages()?;
        let graph = self.graph.as_ref().map(GraphConfig::options).transpose()?;
        self.report_settings().validate()?;
        Ok(PreparedPipeline { pipeline: self, index, graph })
    }

    /// [`Pipeline::prepare`], keeping only the verdict.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.clone().prepare().map(|_| ())
    }

    /// The checks of `[labels]`, `[experiment]` and `[segment]`, which keep nothing they read.
    fn check_stages(&self) -> Result<(), ConfigError> {
        if let Some(l) = &self.labels {
            l.validate()?;
        }
        if let Some(e) = &self.experiment {
            e.validate().map_err(|e| ConfigError::new("experiment", "", e.to_string()))?;
        }
        match &self.segment {
            Some(s) => s.validate(),
            None => Ok(()),
        }
    }

    /// What the report shows: `[report]`, whose label source defaults to the one `[labels]`
    /// writes.
    pub fn report_settings(&self) -> ReportConfig {
        let mut settings = self.report.clone().unwrap_or_default();
        if settings.labels.is_none() {
            settings.labels = self.labels.as_ref().and_then(|l| l.source.clone());
        }
        settings
    }

    /// The stages the file has, in run order.
    pub fn stages(&self) -> Vec<Stage> {
        [
            Some(Stage::Index),
            self.labels.as_ref().filter(|l| l.auto).map(|_| Stage::Labels),
            self.experiment.as_ref().map(|_| Stage::Experiment),
            self.segment.as_ref().map(|_| Stage::Segment),
            self.graph.as_ref().map(|_| Stage::Graph),
        ]
        .into_iter()
        .flatten()
        .collect()
    }
}

/// How one run behaves (not what the pipeline means, which is the file's).
#[derive(Debug, Clone, Default)]
pub struct RunSettings {
    /// Worker threads for every stage; 0 means one per core.
    pub jobs: usize,
    /// Read every source file again, even those the manifest says are unchanged.
    pub force: bool,
    /// The ONNX Runtime library for `[segment]` (else ORT_DYLIB_PATH, else the setup directory).
    pub ort_lib: Option<PathBuf>,
    /// What the `runs` table and the report call the pipeline (its file, as given).
    pub name: String,
    /// The command line that reproduces the run, for the experiment's report.
    pub command: String,
}

/// What a finished stage did, as its subcommand would report it.
#[derive(Debug)]
pub enum StageOutcome {
    /// `[index]`.
    Index(IndexSummary),
    /// `[labels]`.
    Labels(AutoSummary),
    /// `[experiment]`: the results, and the settings they ran with.
    Experiment(Vec<ArchResult>, ExperimentSettings),
    /// `[experiment]` with `splits`: the cross-dataset protocol's cells.
    CrossDataset(Vec<CrossResult>, ExperimentSettings),
    /// `[segment]`.
    Segment(SegmentSummary),
    /// `[graph]`.
    Graph(ExportSummary),
}

impl StageOutcome {
    /// One line for the report's stage table.
    pub fn counts(&self) -> String {
        match self {
            StageOutcome::Index(s) => format!(
                "{} files read ({} failed), {} unchanged, {} deleted; {} takes, {} frames",
                s.files, s.files_failed, s.files_unchanged, s.files_deleted, s.takes, s.frames
            ),
            StageOutcome::Labels(s) => format!("{}: {} takes labelled, {} skipped", s.source, s.takes.len(), s.skipped.len()),
            StageOutcome::Experiment(results, settings) => {
                let cells: usize = results.iter().map(|r| r.conditions.len()).sum();
                format!("{} networks x {} conditions x {} folds ({} training runs)", results.len(), settings.conditions().len(), settings.folds, cells * settings.folds)
            }
            StageOutcome::CrossDataset(results, settings) => {
                format!("{} splits x {} recipes ({} training runs)", settings.splits.len(), settings.recipes.len(), results.len())
            }
            StageOutcome::Segment(s) => format!("model {}: {} takes segmented ({} already done), {} segments", s.model_id, s.takes, s.already_segmented, s.segments),
            StageOutcome::Graph(s) => format!("{} nodes, {} clips, {} takes not exported", s.nodes, s.clips, s.problems.len()),
        }
    }
}

/// Watches a run: where its summaries and progress bars go. Every method has a silent default.
pub trait Observer {
    /// A stage starts.
    fn begin(&mut self, _stage: Stage) {}
    /// The progress bar of a stage that is starting (hidden by default).
    fn progress(&mut self, _stage: Stage) -> ProgressBar {
        ProgressBar::hidden()
    }
    /// A stage finished.
    fn done(&mut self, _outcome: &StageOutcome) {}
    /// Something went wrong that does not fail the run (the report or the `runs` row could
    /// not be written).
    fn warn(&mut self, _message: &str) {}
}

/// An [`Observer`] that shows nothing.
pub struct Silent;

impl Observer for Silent {}

/// What a run did.
#[derive(Debug)]
pub struct RunOutcome {
    /// The row appended to the lake's `runs` table (also when appending it failed).
    pub row: RunRow,
    /// The report written into the lake, if it was.
    pub report: Option<PathBuf>,
    /// Every stage's outcome, in order.
    pub stages: Vec<StageOutcome>,
    /// The first stage that failed, and why; the stages before it published their tables.
    pub error: Option<PipelineError>,
}

impl RunOutcome {
    /// Files failed to index, or takes could not be exported, and the pipeline is strict.
    pub fn bad_input(&self) -> bool {
        self.row.status == "bad_input"
    }
}

/// Runs every stage of a validated pipeline in order, stopping at the first that fails; then
/// writes the run report (`LAKE/report.html`) and appends the run's row to the `runs` table,
/// failed runs included, whenever the lake exists.
pub fn run(prepared: &PreparedPipeline, settings: &RunSettings, observer: &mut dyn Observer) -> RunOutcome {
    let p = prepared.pipeline();
    let (started, clock) = (SystemTime::now(), Instant::now());
    let mut row = RunRow {
        run_id: clock::new_run_id(),
        pipeline: settings.name.clone(),
        started_at: clock::utc_timestamp(started),
        motionlake_version: env!("CARGO_PKG_VERSION").to_string(),
        ..RunRow::default()
    };
    let mut log = StageLog { observer, rows: Vec::new(), names: Vec::new(), started: Instant::now(), outcomes: Vec::new() };
    let result = run_stages(prepared, settings, &mut row, &mut log);
    let StageLog { observer, rows, mut names, outcomes, started: failed_at } = log;
    let mut timings = rows;
    if names.len() > timings.len() {
        timings.push(StageRow { name: names.last().map_or("start", |s| s.as_str()).to_string(), seconds: failed_at.elapsed().as_secs_f64(), counts: "failed".into() });
    }
    row.seconds = clock.elapsed().as_secs_f64();
    row.ended_at = clock::utc_timestamp(SystemTime::now());
    let error = match result {
        Ok(bad_input) => {
            row.status = if bad_input && p.strict { "bad_input" } else { "ok" }.into();
            None
        }
        Err(e) => {
            row.status = "failed".into();
            row.error = Some(e.to_string());
            Some(e)
        }
    };
    let mut stage_names: Vec<String> = names.drain(..).map(|s| s.as_str().to_string()).collect();
    let mut report_path = None;
    if p.lake.exists() {
        let path = p.lake.join("report.html");
        let input = ReportInput {
            pipeline: row.pipeline.clone(),
            run_id: row.run_id.clone(),
            status: row.status.clone(),
            error: row.error.clone(),
            started_at: row.started_at.clone(),
            seconds: row.seconds,
            stages: timings,
            graph_svg: p.graph.as_ref().map(|g| g.output.join("graph.svg")).filter(|_| stage_names.iter().any(|s| s == "graph")),
        };
        // Pinned: other writers may publish while the report reads its tables.
        let written = Lake::open(&p.lake).and_then(|l| l.pinned()).map_err(|e| e.to_string()).and_then(|lake| report::write_report(&lake, &input, &p.report_settings(), &path).map_err(|e| e.to_string()));
        match written {
            Ok(_) => {
                stage_names.push("report".into());
                report_path = Some(path);
            }
            Err(e) => observer.warn(&format!("the run report could not be written: {e}")),
        }
        row.stages = stage_names.join(",");
        if let Err(e) = Lake::open(&p.lake).and_then(|lake| runs::append(&lake, &row)) {
            observer.warn(&format!("the run could not be recorded in the runs table: {e}"));
        }
    } else {
        row.stages = stage_names.join(",");
    }
    RunOutcome { row, report: report_path, stages: outcomes, error }
}

/// The stages a run went through, their timings for the report and their outcomes.
struct StageLog<'a> {
    observer: &'a mut dyn Observer,
    names: Vec<Stage>,
    rows: Vec<StageRow>,
    started: Instant,
    outcomes: Vec<StageOutcome>,
}

impl StageLog<'_> {
    fn begin(&mut self, stage: Stage) -> ProgressBar {
        self.names.push(stage);
        self.started = Instant::now();
        self.observer.begin(stage);
        self.observer.progress(stage)
    }

    fn done(&mut self, outcome: StageOutcome) {
        let name = self.names.last().map_or("start", |s| s.as_str()).to_string();
        self.rows.push(StageRow { name, seconds: self.started.elapsed().as_secs_f64(), counts: outcome.counts() });
        self.observer.done(&outcome);
        self.outcomes.push(outcome);
    }
}

/// The stages; `Ok(true)` when some input was bad (files failed, takes not exported).
fn run_stages(prepared: &PreparedPipeline, settings: &RunSettings, row: &mut RunRow, log: &mut StageLog) -> Result<bool, PipelineError> {
    let p = prepared.pipeline();
    let boxed = |e: &dyn std::fmt::Display| -> Box<dyn std::error::Error + Send + Sync> { e.to_string().into() };
    // Loaded before the crawl: an unusable model or ONNX Runtime fails the run before any work.
    let model = match &p.segment {
        Some(s) => Some(SegmentModel::load(&s.model, settings.ort_lib.as_deref(), 1).map_err(|e| PipelineError::Stage { stage: Stage::Segment, cause: format!("loading {}: {e}", s.model.display()).into() })?),
        None => None,
    };
    let mut bad_input = false;

    let bar = log.begin(Stage::Index);
    let options = index::IndexOptions { jobs: settings.jobs, force: settings.force, ..prepared.index.clone() };
    let summary = index::run(&p.index.roots, &p.lake, &options, &bar).map_err(|e| stage_error(Stage::Index)(format!("indexing into {}: {e}", p.lake.display()).into()))?;
    bar.finish_and_clear();
    (row.files, row.files_failed, row.takes, row.frames) = (Some(summary.files), Some(summary.files_failed), Some(summary.takes), Some(summary.frames));
    row.index_seconds = Some(summary.seconds);
    bad_input |= summary.any_failed();
    log.done(StageOutcome::Index(summary));

    let lake = Lake::open(&p.lake).map_err(|e| stage_error(Stage::Index)(Box::new(e)))?;
    if let Some(labels) = p.labels.as_ref().filter(|l| l.auto) {
        log.begin(Stage::Labels);
        let s = contact::label_lake_with(&lake, &labels.contact, labels.source(), None, false)
            .map_err(|e| stage_error(Stage::Labels)(format!("auto-labelling: {e}").into()))?;
        row.takes_labelled = Some(s.takes.len() as u64);
        log.done(StageOutcome::Labels(s));
    }
    if let Some(experiment_settings) = &p.experiment {
        let bar = log.begin(Stage::Experiment);
        if experiment_settings.is_cross_dataset() {
            let results = experiment::run_cross_settings(&lake, experiment_settings, &settings.command, None, &bar).map_err(|e| stage_error(Stage::Experiment)(boxed(&e)))?;
            log.done(StageOutcome::CrossDataset(results, experiment_settings.clone()));
        } else {
            let results = experiment::run_settings(&lake, experiment_settings, &settings.command, None, &bar).map_err(|e| stage_error(Stage::Experiment)(boxed(&e)))?;
            log.done(StageOutcome::Experiment(results, experiment_settings.clone()));
        }
    }
    if let (Some(seg), Some(model)) = (&p.segment, &model) {
        let bar = log.begin(Stage::Segment);
        let options = seg.options();
        let s = segment_on_pool(&lake, model, &options, settings.jobs, &bar).map_err(stage_error(Stage::Segment))?;
        bar.finish_and_clear();
        (row.takes_segmented, row.segments, row.model_id) = (Some(s.takes as u64), Some(s.segments as u64), Some(s.model_id.clone()));
        log.done(StageOutcome::Segment(s));
    }
    if let (Some(g), Some(options)) = (&p.graph, &prepared.graph) {
        let bar = log.begin(Stage::Graph);
        let s = exports::export(&lake, options, &g.output, &bar).map_err(|e| stage_error(Stage::Graph)(Box::new(e)))?;
        bar.finish_and_clear();
        if !s.package_problems.is_empty() {
            let message = format!("the Morphable Graphs package breaks {} loader rule(s): {}", s.package_problems.len(), s.package_problems.join("; "));
            return Err(stage_error(Stage::Graph)(message.into()));
        }
        (row.graph_nodes, row.graph_clips, row.export_problems) = (Some(s.nodes as u64), Some(s.clips as u64), Some(s.failures() as u64));
        bad_input |= s.failures() > 0;
        log.done(StageOutcome::Graph(s));
    }
    Ok(bad_input)
}

/// Segments the lake with `model` on a pool of `jobs` threads (0: one per core); shared by the
/// pipeline, `motionlake segment` and `index --model`.
pub fn segment_on_pool(lake: &Lake, model: &SegmentModel, options: &SegmentOptions, jobs: usize, bar: &ProgressBar) -> Result<SegmentSummary, Box<dyn std::error::Error + Send + Sync>> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().map_err(|e| format!("starting worker threads: {e}"))?;
    Ok(pool.install(|| segments::segment_lake(lake, model, options, bar))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(extra: &str) -> String {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/cmu");
        format!("lake = \"/tmp/never-written\"\n[index]\nroots = [{:?}]\n{extra}", root.display().to_string())
    }

    #[test]
    fn values_are_checked_as_the_subcommands_check_their_flags() {
        let cases = [
            ("gltf_fps = 0", "[index] gltf_fps (--gltf-fps) must be a positive number"),
            ("scaling = \"dataset\"", "[index] scaling (--scaling) dataset needs a ranges file"),
            ("image_height = 0", "[index] image_height (--image-height) must be 1 to 4096"),
            ("[graph]\noutput = \"o\"\nmin_confidence = 2.0", "[graph] min_confidence (--min-confidence) must be between 0 and 1"),
            ("[graph]\noutput = \"o\"\nclip_fps = -5", "[graph] clip_fps (--clip-fps)"),
            ("[segment]\nmodel = \"/nope.onnx\"", "[segment] model (--model) names /nope.onnx"),
            ("[labels.contact]\nspeed_on = 2.0", "[labels] contact.speed_on (--speed-on) (2) must not be above speed_off (1)"),
            ("[labels.contact]\nheight_on = 0.05", "[labels] source (--to) must be given when a [labels.contact] threshold differs"),
            ("[report]\ntakes = 65", "[report] takes must be 0 to 64, not 65"),
            ("[report]\nlabel_map = \"nope\"", "[report] label_map "),
        ];
        for (extra, expected) in cases {
            let p = Pipeline::from_toml(&sample(extra), "t.toml").unwrap();
            let e = p.validate().expect_err(extra).to_string();
            assert!(e.contains(expected), "{extra}: {e}");
        }
        let tight = Pipeline::from_toml(&sample("[labels]\nsource = \"auto:tight\"\n[labels.contact]\nheight_on = 0.05"), "t.toml").unwrap();
        assert_eq!(tight.validate(), Ok(()));
        assert_eq!(tight.labels.as_ref().map(|l| (l.source(), l.contact.height_on)), Some(("auto:tight", 0.05)));
        assert_eq!(tight.report_settings().labels(), "auto:tight", "the report shows the labels the pipeline makes");
        let good = Pipeline::from_toml(&sample("[labels]\n[graph]\noutput = \"o\"\nclip_fps = \"native\""), "t.toml").unwrap();
        assert_eq!(good.validate(), Ok(()));
        assert_eq!(good.stages(), [Stage::Index, Stage::Labels, Stage::Graph]);
    }

    #[test]
    fn keys_are_checked_with_their_line() {
        let e = Pipeline::from_toml(&sample("rootz = 1"), "t.toml").unwrap_err().to_string();
        assert!(e.starts_with("t.toml: ") && e.contains("line 4") && e.contains("rootz"), "{e}");
    }
}
