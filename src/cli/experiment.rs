//! `motionlake experiment --lake DIR ...`: the thesis' label-noise robustness protocol.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::labels::contact;
use motionlake::labels::noise::Corruption;
use motionlake::labels::table::SourceRef;
use motionlake::labels::vocab::{LabelMap, DEFAULT_MAP};
use motionlake::lake::{write_atomic, Lake};
use motionlake::model::dtfcn::Architecture;
use motionlake::model::experiment::{self, Condition};
use motionlake::model::train::TrainOptions;

/// Run the label-noise robustness protocol of the thesis (§7.5, Tables 7.3-7.6)
///
/// Trains DT-FCN on corrupted copies of a clean label source and scores every model against
/// the clean labels of takes it never saw (k-fold by take; the folds are the same for every
/// condition). Conditions:
///
///   clean                     the clean labels (the baseline)
///   --random P,...            P % of each take's labelled frames get a random class
///   --boundary-noise N,...    random classes in windows of 2N + 1 frames around boundaries
///   --mask-boundaries N,...   those windows carry no loss
///
/// Each noisy copy is written to the lake as label source 'noise:exp-<condition>' (seeded by
/// --noise-seed: a rerun sees the same noise). The report is a markdown table with, per
/// condition, how many training labels are right, the held-out frame accuracy per fold and
/// pooled, edit and F1@{10,25,50}, next to the thesis' own accuracy where it has one.
///
/// This is 1 + conditions x folds training runs: with the defaults (3 folds, 30 epochs) on
/// bandai1 + the permissive corpus, about 12 minutes per condition on 2 cores.
///
/// Examples:
///
///   motionlake experiment --lake lake --random 0,30,60,90 --boundary-noise 5,10,15 \
///       --mask-boundaries 5,10,15 --folds 3 --epochs 30 --report robustness.json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ExperimentArgs {
    /// The lake (motion images and the clean label source).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// The clean label source.
    #[arg(long, value_name = "SOURCE", default_value = contact::SOURCE)]
    pub labels: String,

    /// Classes (built-in map or TOML file).
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Random-noise levels in percent, comma-separated.
    #[arg(long, value_name = "P", value_delimiter = ',')]
    pub random: Vec<f64>,

    /// Boundary-noise half-widths n (windows of 2n + 1 frames), comma-separated.
    #[arg(long, value_name = "N", value_delimiter = ',')]
    pub boundary_noise: Vec<usize>,

    /// Masked-boundary half-widths n, comma-separated.
    #[arg(long, value_name = "N", value_delimiter = ',')]
    pub mask_boundaries: Vec<usize>,

    /// Leave out the clean baseline.
    #[arg(long)]
    pub no_clean: bool,

    /// Folds (k-fold by take).
    #[arg(long, value_name = "K", default_value_t = 3)]
    pub folds: usize,

    /// Epochs per training run.
    #[arg(long, value_name = "N", default_value_t = 30)]
    pub epochs: usize,

    /// Takes per optimizer step.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub batch: usize,

    /// Kernel width w.
    #[arg(long, value_name = "W", default_value_t = 3)]
    pub width: usize,

    /// Seed of weights, shuffling and folds.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,

    /// Seed of the label noise.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub noise_seed: u64,

    /// Write the results as JSON here.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `experiment`.
pub fn run(args: ExperimentArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake)?;
    let map = LabelMap::load(&args.label_map)?;
    let clean = SourceRef::labels(args.labels.clone());
    let mut conditions = Vec::new();
    if !args.no_clean {
        conditions.push(Condition::Clean);
    }
    conditions.extend(args.random.iter().map(|&percent| Condition::Corrupted(Corruption::Random { percent })));
    conditions.extend(args.boundary_noise.iter().map(|&n| Condition::Corrupted(Corruption::BoundaryNoise { n })));
    conditions.extend(args.mask_boundaries.iter().map(|&n| Condition::Corrupted(Corruption::MaskBoundaries { n })));
    anyhow::ensure!(!conditions.is_empty(), "no condition to run: drop --no-clean or give --random / --boundary-noise / --mask-boundaries");
    let architecture = Architecture { width: args.width, ..Architecture::thesis(3, map.classes.len()) };
    let options = TrainOptions { epochs: args.epochs, batch: args.batch, seed: args.seed, ..TrainOptions::default() };
    let epochs = (conditions.len() * args.folds * args.epochs) as u64;
    let bar = super::progress_bar(args.quiet, epochs, "experiment [{bar:30}] {pos}/{len} epochs {elapsed_precise} (eta {eta}) {msg}");
    let mut results = Vec::new();
    for condition in &conditions {
        let name = condition.name();
        let r = experiment::run_condition(&lake, &clean, *condition, &map, &architecture, &options, args.folds, args.noise_seed, |fold, epoch| {
            bar.set_message(format!("{name} fold {}/{} epoch {epoch}", fold + 1, args.folds));
            bar.inc(1);
        })
        .with_context(|| format!("condition {name}"))?;
        bar.println(format!("{name}: held-out accuracy {:.1}% ({:.0} s)", r.pooled.all.accuracy, r.seconds));
        results.push(r);
        if let Some(path) = &args.report {
            // After every condition, so a long run that is stopped keeps what it finished.
            write_atomic(path, serde_json::to_string_pretty(&results)?.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    bar.finish_and_clear();
    println!(
        "DT-FCN w={} trained on noisy copies of '{clean}' ({}), scored on the clean labels of held-out takes; {}-fold by take, {} epochs, batch {}\n",
        args.width, map.name, args.folds, args.epochs, args.batch
    );
    print!("{}", experiment::markdown(&results));
    Ok(ExitCode::SUCCESS)
}
