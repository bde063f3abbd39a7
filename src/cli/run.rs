//! `motionlake run PIPELINE.toml`: the stages of a pipeline file, in order.
//!
//! Each stage is the subcommand of the same name, given the file's settings: the pipeline file
//! holds what the pipeline means, the flags of `run` only how this run behaves (threads, quiet).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use indicatif::ProgressBar;
use motionlake::pipeline::{self, Observer, Pipeline, RunSettings, Stage, StageOutcome};

/// Run a pipeline: index, auto-label, segment and export, as a TOML file says
///
/// The stages run in this order; each is the subcommand of the same name and prints its summary:
///
///   [index]     crawl the roots and (re)write the lake (`motionlake index`)
///   [labels]    foot-contact auto-labels, source auto:contact-v2 (`motionlake labels auto`)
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

/// Shows a run: each stage's heading, progress bar and summary, as its subcommand prints them.
struct Printer {
    quiet: bool,
}

impl Observer for Printer {
    fn begin(&mut self, stage: Stage) {
        if !self.quiet {
            eprintln!("== {stage}");
        }
    }

    fn progress(&mut self, stage: Stage) -> ProgressBar {
        match stage {
            Stage::Index => super::index::progress(self.quiet),
            Stage::Experiment => super::experiment::progress(self.quiet),
            Stage::Segment => super::segment::progress(self.quiet),
            Stage::Graph => super::graph::progress(self.quiet),
            Stage::Labels => ProgressBar::hidden(),
        }
    }

    fn done(&mut self, outcome: &StageOutcome) {
        match outcome {
            StageOutcome::Index(s) => super::index::print_summary(s),
            StageOutcome::Labels(_) => println!("labels {}", outcome.counts()),
            StageOutcome::Experiment(results, settings) => {
                super::experiment::print_timings(results, settings, self.quiet);
                println!("experiment: {}{}", outcome.counts(), settings.output.as_ref().map_or(String::new(), |d| format!("; results in {}", d.join("comparison.md").display())));
            }
            StageOutcome::CrossDataset(_, settings) => {
                println!("experiment: {}{}", outcome.counts(), settings.output.as_ref().map_or(String::new(), |d| format!("; results in {}", d.join("cross-dataset.md").display())));
            }
            StageOutcome::Segment(s) => super::segment::print_summary(s),
            StageOutcome::Graph(s) => super::graph::print_summary(s),
        }
    }

    fn warn(&mut self, message: &str) {
        eprintln!("warning: {message}");
    }
}

/// Runs `motionlake run`.
pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let p = Pipeline::load(&args.pipeline)?;
    if args.check {
        let stages: Vec<&str> = p.stages().into_iter().map(Stage::as_str).collect();
        let push = p.delta.as_ref().map(|d| format!("; then delta push to {}", d.to)).unwrap_or_default();
        println!("{}: valid; stages {}; lake {}{push}", args.pipeline.display(), stages.join(" → "), p.lake.display());
        return Ok(ExitCode::SUCCESS);
    }
    if p.delta.is_some() && !cfg!(feature = "delta") {
        anyhow::bail!("{}: [delta] needs a motionlake built with the cargo feature `delta`", args.pipeline.display());
    }
    let settings = RunSettings {
        jobs: args.jobs.unwrap_or(0),
        force: args.force,
        ort_lib: args.ort_lib.clone(),
        name: args.pipeline.display().to_string(),
        command: super::experiment::shell_line(&std::env::args().collect::<Vec<_>>()),
    };
    let outcome = pipeline::run(&p, &settings, &mut Printer { quiet: args.quiet });
    if !args.quiet {
        if let Some(report) = &outcome.report {
            eprintln!("== report {}", report.display());
        }
        if p.lake.exists() {
            eprintln!("== run {} {} in {:.1} s (table runs)", outcome.row.run_id, outcome.row.status, outcome.row.seconds);
        }
    }
    #[cfg(feature = "delta")]
    if let (None, Some(delta)) = (&outcome.error, &p.delta) {
        super::delta::push_and_print(&p.lake, &delta.to, args.quiet, false).context("pushing the lake to its [delta] target")?;
    }
    match outcome.error {
        Some(e) => Err(e.into()),
        None if outcome.bad_input() => Ok(ExitCode::from(super::EXIT_BAD_INPUT)),
        None => Ok(ExitCode::SUCCESS),
    }
}
