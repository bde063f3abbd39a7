//! `motionlake experiment --lake DIR ...`: the thesis' comparison of networks under label noise.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::labels::contact;
use motionlake::labels::table::SourceRef;
use motionlake::labels::vocab::{LabelMap, DEFAULT_MAP};
use motionlake::lake::{read, write_atomic, Lake};
use motionlake::model::experiment::{self, ArchResult, ArchSpec, ExperimentSettings};
use motionlake::model::train::TrainOptions;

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

    /// The clean label source.
    #[arg(long, value_name = "SOURCE", default_value = contact::SOURCE)]
    pub labels: String,

    /// Classes (built-in map or TOML file).
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Networks to compare, comma-separated.
    #[arg(long, value_name = "ARCH", value_delimiter = ',', default_value = "dtfcn")]
    pub arch: Vec<String>,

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

    /// Seed of weights, shuffling and folds.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,

    /// Seed of the label noise.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub noise_seed: u64,

    /// Write comparison.md, comparison.json and accuracy-vs-noise.png into this folder.
    #[arg(long, short, value_name = "DIR")]
    pub output: Option<PathBuf>,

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
    let settings = ExperimentSettings {
        labels: args.labels.clone(),
        label_map: args.label_map.clone(),
        architectures: args.arch.clone(),
        clean: !args.no_clean,
        random: args.random.clone(),
        boundary_noise: args.boundary_noise.clone(),
        mask_boundaries: args.mask_boundaries.clone(),
        folds: args.folds,
        epochs: args.epochs,
        batch: args.batch,
        seed: args.seed,
        noise_seed: args.noise_seed,
        output: args.output.clone(),
    };
    let command: Vec<String> = std::env::args().collect();
    let results = run_settings(&lake, &settings, args.quiet, &shell_line(&command), args.report.as_deref())?;
    print!("{}", experiment::comparison_markdown(&results, &preamble(&lake, &settings, &shell_line(&command))?));
    Ok(ExitCode::SUCCESS)
}

/// A command line as a person would type it, with `motionlake` as the program (whatever path
/// or name the binary was started by).
pub fn shell_line(argv: &[String]) -> String {
    let quote = |a: &String| if a.chars().all(|c| c.is_ascii_alphanumeric() || "-_./=,:".contains(c)) { a.clone() } else { format!("'{}'", a.replace('\'', "'\\''")) };
    std::iter::once("motionlake".to_string()).chain(argv.iter().skip(1).map(quote)).collect::<Vec<_>>().join(" ")
}

/// What ran, on which data, how: the report's first lines.
fn preamble(lake: &Lake, s: &ExperimentSettings, command: &str) -> anyhow::Result<String> {
    let infos = read::image_infos(lake)?;
    let conditions: Vec<String> = s.conditions().iter().map(|c| c.name()).collect();
    Ok(format!(
        "Networks {} trained on noisy copies of '{}' ({}), scored on the clean labels of held-out takes; \
         {}-fold by take, {} epochs, batch {}, seed {}, noise seed {}; conditions {}; {} takes with motion images.\n\n\
         Reproduce with:\n\n```\n{command}\n```",
        s.architectures.join(", "),
        s.labels,
        s.label_map,
        s.folds,
        s.epochs,
        s.batch,
        s.seed,
        s.noise_seed,
        conditions.join(", "),
        infos.len()
    ))
}

/// Runs an experiment from its settings (the subcommand and a pipeline's `[experiment]` stage):
/// progress bar, checkpoints after every cell into `report` and `output`, the output files.
pub fn run_settings(lake: &Lake, settings: &ExperimentSettings, quiet: bool, command: &str, report: Option<&Path>) -> anyhow::Result<Vec<ArchResult>> {
    settings.validate()?;
    let map = LabelMap::load(&settings.label_map)?;
    let clean = SourceRef::labels(settings.labels.clone());
    let height = read::image_infos(lake)?.values().next().map(|i| i.height).context("the lake has no motion images: index with images on")?;
    let specs: Vec<ArchSpec> = settings.architectures.iter().map(|a| ArchSpec::parse(a, height, map.classes.len())).collect::<Result<_, _>>()?;
    let conditions = settings.conditions();
    let options = TrainOptions { epochs: settings.epochs, batch: settings.batch, seed: settings.seed, eval_every: settings.epochs, ..TrainOptions::default() };
    let epochs = (conditions.len() * specs.len() * settings.folds * settings.epochs) as u64;
    let bar = super::progress_bar(quiet, epochs, "experiment [{bar:30}] {pos}/{len} epochs {elapsed_precise} (eta {eta}) {msg}");
    if let Some(dir) = &settings.output {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let head = preamble(lake, settings, command)?;
    let write = |results: &[ArchResult]| -> anyhow::Result<()> {
        let json = serde_json::to_string_pretty(&serde_json::json!({ "settings": settings, "command": command, "results": results }))?;
        if let Some(path) = report {
            write_atomic(path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
        }
        if let Some(dir) = &settings.output {
            write_atomic(&dir.join("comparison.json"), json.as_bytes())?;
            write_atomic(&dir.join("comparison.md"), experiment::comparison_markdown(results, &head).as_bytes())?;
            if let Some(plot) = experiment::noise_plot(results) {
                write_atomic(&dir.join("accuracy-vs-noise.png"), &plot.png_bytes().map_err(anyhow::Error::msg)?)?;
            }
        }
        Ok(())
    };
    let results = experiment::compare(
        lake,
        &clean,
        &conditions,
        &map,
        &specs,
        &options,
        settings.folds,
        settings.noise_seed,
        |arch, condition, fold, epoch| {
            bar.set_message(format!("{arch} {condition} fold {}/{} epoch {epoch}", fold + 1, settings.folds));
            bar.inc(1);
        },
        |partial| write(partial).map_err(|e| motionlake::model::ModelError::new(format!("{e:#}"))),
    )?;
    bar.finish_and_clear();
    if !quiet {
        for r in &results {
            eprintln!("{}: {:.2} s per epoch", r.spec.name, r.seconds_per_epoch());
        }
        if let Some(dir) = &settings.output {
            eprintln!("results: {}", dir.join("comparison.md").display());
        }
    }
    Ok(results)
}
