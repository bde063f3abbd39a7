//! `motionlake experiment --lake DIR ...`: the thesis' comparison of networks under label noise.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use motionlake::lake::Lake;
use motionlake::model::experiment::{self, ArchResult, ExperimentSettings};

/// Compare networks under label noise, as thesis §7.5 does (Tables 7.2-7.6)
///
/// Trains every --arch on the same k-fold split by take, with the same seeds, on copies of a
/// clean label source corrupted in the thesis' ways, and scores each model against the clean
/// labels of takes it never saw. The folds are the same for every condition and network.
/// Conditions:
///
///   clean                     the clean labels (the baseline)
///   --random P,...            P % of each take's labelled frames get a random class
///   --boundary-noise N,...    random classes in windows of 2N + 1 frames around boundaries
///   --mask-boundaries N,...   those windows carry no loss
///
/// Networks (--arch, comma-separated): dtfcn (w = 3), dtfcn-w1 (the convolutionized FFN of
/// ch. 6), dtfcn-w5, ffn, ffn-balanced (class-balanced frames, §5.2.2), edtcn, dilatedtcn,
/// bilstm. `motionlake train --help` describes each.
///
/// Each noisy copy is written to the lake as label source 'noise:exp-<condition>' (seeded by
/// --noise-seed: a rerun sees the same noise). The report is markdown in the shape of the
/// thesis' tables: held-out accuracy (the thesis' figure beside it), Edit, F1@{10,25,50},
/// parameters, receptive field and training time per network. --output DIR also writes
/// comparison.md, comparison.json and accuracy-vs-noise.png (thesis Fig. 7.16) there.
///
/// With --split, it runs the cross-dataset protocol instead: for every split, --recipe, label
/// map (--label-maps) and --arch, one model is trained on the clean labels of the takes whose
/// path contains a part of TRAIN and scored on every take of TEST, which it never saw, in the
/// takes' own frames. pipelines/experiments/cross-dataset.toml runs both directions between the
/// permissive corpus and Bandai Namco's:
///
///   motionlake experiment --lake lake --split 'permissive/>bandai1/' \
///       --split 'bandai1/>permissive/cmu/,permissive/games105/' \
///       --recipe native,30fps,30fps+mirror,30fps+mirror+speed --label-maps walk-3,mixed-10
///
/// This is conditions x networks x folds training runs. pipelines/experiments/thesis-comparison.toml
/// runs the whole comparison, corpus indexing and auto-labels included, from one file:
///
///   motionlake run pipelines/experiments/thesis-comparison.toml
///
/// Examples:
///
///   motionlake experiment --lake lake --arch dtfcn,edtcn,bilstm --random 30,60,90 \
///       --mask-boundaries 5,10,15 --folds 3 --epochs 30 --output results/
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ExperimentArgs {
    /// The lake (motion images and the clean label source).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// What to run: the same settings as a pipeline's `[experiment]` table.
    #[command(flatten)]
    pub settings: ExperimentSettings,

    /// Also write the results as JSON here.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `experiment`.
pub fn run(args: ExperimentArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake)?;
    let settings = args.settings;
    let command = shell_line(&std::env::args().collect::<Vec<_>>());
    if settings.is_cross_dataset() {
        let results = experiment::run_cross_settings(&lake, &settings, &command, args.report.as_deref(), &progress(args.quiet))?;
        if !args.quiet {
            if let Some(dir) = &settings.output {
                eprintln!("results: {}", dir.join("cross-dataset.md").display());
            }
        }
        print!("{}", motionlake::model::crossdata::markdown(&results, &experiment::cross_preamble(&settings, &command)));
        return Ok(ExitCode::SUCCESS);
    }
    let results = experiment::run_settings(&lake, &settings, &command, args.report.as_deref(), &progress(args.quiet))?;
    print_timings(&results, &settings, args.quiet);
    print!("{}", experiment::comparison_markdown(&results, &experiment::preamble(&lake, &settings, &command)?));
    Ok(ExitCode::SUCCESS)
}

/// A command line as a person would type it, with `motionlake` as the program (whatever path
/// or name the binary was started by).
pub fn shell_line(argv: &[String]) -> String {
    let quote = |a: &String| if a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=,:".contains(c)) { a.clone() } else { format!("'{}'", a.replace('\'', "'\\''")) };
    std::iter::once("motionlake".to_string()).chain(argv.iter().skip(1).map(quote)).collect::<Vec<_>>().join(" ")
}

/// The experiment's progress bar (epochs), hidden with `quiet`.
pub fn progress(quiet: bool) -> indicatif::ProgressBar {
    super::progress_bar(quiet, 0, "experiment [{bar:30}] {pos}/{len} epochs {elapsed_precise} (eta {eta}) {msg}")
}

/// Seconds per epoch of every network, and where the results are.
pub fn print_timings(results: &[ArchResult], settings: &ExperimentSettings, quiet: bool) {
    if quiet {
        return;
    }
    for r in results {
        eprintln!("{}: {:.2} s per epoch", r.spec.name, r.seconds_per_epoch());
    }
    if let Some(dir) = &settings.output {
        eprintln!("results: {}", dir.join("comparison.md").display());
    }
}
