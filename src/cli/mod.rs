//! Subcommands, one file each.

#[cfg(feature = "sql")]
mod clips;
mod commit;
mod compact;
#[cfg(feature = "delta")]
mod delta;
mod eval;
mod experiment;
mod graph;
mod index;
mod labels;
#[cfg(feature = "sql")]
mod query;
mod ranges;
mod render;
mod run;
mod segment;
mod train;
mod view;

use std::process::ExitCode;

use std::path::Path;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use motionlake::lake::Lake;

/// Exit status when some input files failed and `--strict` was given.
pub const EXIT_BAD_INPUT: u8 = 1;
/// Exit status when the run could not complete (lake unwritable, bad arguments, missing ROOT).
pub const EXIT_FATAL: u8 = 2;

/// Turn motion-capture archives (BVH, glTF/GLB) into a queryable Parquet motion lake.
///
/// motionlake crawls directories of takes in parallel, decodes every BVH and glTF file, computes
/// world joint positions by forward kinematics and motion images, and writes tables (sequences,
/// skeletons, frames, motion_images) that DuckDB, polars and pyarrow read by glob:
/// DIR/<table>/*.parquet. It labels takes (imports, foot-contact auto-labels), trains the DT-FCN
/// segmentation network (or the networks the thesis compares it with), and segments every take
/// into motion primitives through ONNX Runtime (tables frame_predictions and segments).
///
/// A typical night: index → labels auto → train (once) → segment (or index --model) → graph;
/// `motionlake run pipelines/nightly.toml` runs the whole chain from one file.
#[derive(Debug, Parser)]
#[command(name = "motionlake", version, about, long_about, propagate_version = true, max_term_width = 100)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,

    /// Give up after waiting SECONDS for another command's hold on the lake.
    ///
    /// Commands that write a lake (index, run, labels, segment, graph, compact, commit) may
    /// run at the same time: each takes the lake's write lock to publish, and one that finds
    /// it held says so once, naming the holder, and waits. By default it waits as long as it
    /// takes; with this flag it exits with status 2 after SECONDS instead.
    #[arg(long, global = true, value_name = "SECONDS", value_parser = parse_seconds)]
    pub lock_timeout: Option<std::time::Duration>,
}

fn parse_seconds(text: &str) -> Result<std::time::Duration, String> {
    let s: f64 = text.trim().parse().map_err(|_| format!("'{text}' is not a number of seconds"))?;
    if !s.is_finite() || s < 0.0 || s > 1e9 {
        return Err(format!("'{text}': give 0 to 1e9 seconds"));
    }
    Ok(std::time::Duration::from_secs_f64(s))
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    // Help for each is its Args struct's doc comment (first line for the command list, all of
    // it for --help); a doc comment on the variant would replace the long text and its examples.
    #[allow(missing_docs)]
    Index(index::IndexArgs),
    #[allow(missing_docs)]
    Render(render::RenderArgs),
    #[allow(missing_docs)]
    Ranges(ranges::RangesArgs),
    #[allow(missing_docs)]
    Labels(labels::LabelsArgs),
    #[allow(missing_docs)]
    Eval(eval::EvalArgs),
    #[allow(missing_docs)]
    Train(train::TrainArgs),
    #[allow(missing_docs)]
    Segment(segment::SegmentArgs),
    #[allow(missing_docs)]
    Experiment(experiment::ExperimentArgs),
    #[allow(missing_docs)]
    Graph(graph::GraphArgs),
    #[allow(missing_docs)]
    Run(run::RunArgs),
    #[cfg(feature = "sql")]
    #[allow(missing_docs)]
    Query(query::QueryArgs),
    #[cfg(feature = "sql")]
    #[allow(missing_docs)]
    Clips(clips::ClipsArgs),
    #[allow(missing_docs)]
    View(view::ViewArgs),
    #[allow(missing_docs)]
    Commit(commit::CommitArgs),
    #[allow(missing_docs)]
    Compact(compact::CompactArgs),
    #[cfg(feature = "delta")]
    #[allow(missing_docs)]
    Delta(delta::DeltaArgs),
}

/// A progress bar with `template` (hidden with `quiet`), for the long stages.
pub fn progress_bar(quiet: bool, length: u64, template: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(length);
    bar.set_style(indicatif::ProgressStyle::with_template(template).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()).progress_chars("=> "));
    bar
}

/// `--as-of`, and Delta lakes as `--lake`, for the commands that read a lake.
#[derive(Debug, Clone, Args)]
pub struct AsOfArg {
    /// Read a Delta copy of the lake as it was at lake version VERSION, or at TIME (UTC).
    ///
    /// --lake may name a Delta lake that `motionlake delta push` writes, by path or by s3://,
    /// gs://, az:// URL; without --as-of its newest version is read. VERSION is a number
    /// `motionlake delta log` lists; TIME picks the newest version pushed by then, e.g.
    /// 2026-12-24 (midnight) or 2026-12-24T22:00:00Z. The version is pulled once into the cache
    /// (MOTIONLAKE_CACHE_DIR, else $XDG_CACHE_HOME/motionlake/delta, else
    /// ~/.cache/motionlake/delta) and read there; a later version downloads only the part
    /// files it adds. A local lake directory keeps only its current version.
    #[arg(long, value_name = "VERSION|TIME", verbatim_doc_comment)]
    pub as_of: Option<String>,
}

/// Opens the lake a reading command names, pinned to one version: a local lake directory, or a
/// Delta lake (a path holding `lake_versions/`, or a URL) at `--as-of`.
pub fn open_for_reading(lake: &Path, as_of: &AsOfArg) -> anyhow::Result<Lake> {
    let spelled = lake.to_string_lossy();
    let is_delta = spelled.contains("://") || lake.join("lake_versions").join("_delta_log").is_dir();
    if !is_delta {
        if as_of.as_of.is_some() {
            anyhow::bail!("--as-of reads a Delta copy of the lake (`motionlake delta push --to DEST`, then --lake DEST); {} is a local lake, which keeps only its current version", lake.display());
        }
        if !lake.join(motionlake::lake::META_DIR).is_dir() {
            anyhow::bail!("{} is not a motionlake lake (it has no {}/ directory); make one with `motionlake index`", lake.display(), motionlake::lake::META_DIR);
        }
        return Lake::open(lake).and_then(|l| l.pinned()).with_context(|| format!("opening lake {}", lake.display()));
    }
    open_delta(&spelled, as_of)
}

#[cfg(feature = "delta")]
fn open_delta(spelled: &str, as_of: &AsOfArg) -> anyhow::Result<Lake> {
    let choice = match &as_of.as_of {
        Some(text) => motionlake_delta::AsOf::parse(text).map_err(|e| anyhow::anyhow!("--as-of {e}"))?,
        None => motionlake_delta::AsOf::Newest,
    };
    let target = motionlake_delta::DeltaTarget::parse(spelled)?;
    let cache = delta_cache_dir()?;
    let (dir, pulled) = motionlake_delta::cached(&target, &choice, &cache)?;
    if !pulled.cached {
        eprintln!(
            "motionlake: lake version {} of {} (pushed {}): {} part files downloaded ({:.1} MB), {} from the cache, in {}",
            pulled.lake_version,
            target.url(),
            pulled.pushed_at,
            pulled.files,
            pulled.bytes as f64 / 1e6,
            pulled.reused,
            dir.display()
        );
    }
    Lake::open(&dir).and_then(|l| l.pinned()).with_context(|| format!("opening the cached lake {}", dir.display()))
}

#[cfg(not(feature = "delta"))]
fn open_delta(spelled: &str, _: &AsOfArg) -> anyhow::Result<Lake> {
    anyhow::bail!("{spelled} is a Delta lake, and this motionlake was built without the cargo feature `delta`")
}

/// Where Delta lake versions are cached for reading.
#[cfg(feature = "delta")]
fn delta_cache_dir() -> anyhow::Result<std::path::PathBuf> {
    let var = |name: &str| std::env::var_os(name).filter(|v| !v.is_empty()).map(std::path::PathBuf::from);
    if let Some(dir) = var("MOTIONLAKE_CACHE_DIR") {
        return Ok(dir);
    }
    let base = var("XDG_CACHE_HOME").or_else(|| var("HOME").map(|h| h.join(".cache"))).context("no cache directory: set MOTIONLAKE_CACHE_DIR")?;
    Ok(base.join("motionlake").join("delta"))
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    motionlake::lake::set_lock_timeout(cli.lock_timeout);
    match cli.command {
        Command::Index(args) => index::run(args),
        Command::Render(args) => render::run(args),
        Command::Ranges(args) => ranges::run(args),
        Command::Labels(args) => labels::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Train(args) => train::run(args),
        Command::Segment(args) => segment::run(args),
        Command::Experiment(args) => experiment::run(args),
        Command::Graph(args) => graph::run(args),
        Command::Run(args) => run::run(args),
        #[cfg(feature = "sql")]
        Command::Query(args) => query::run(args),
        #[cfg(feature = "sql")]
        Command::Clips(args) => clips::run(args),
        Command::View(args) => view::run(args),
        Command::Commit(args) => commit::run(args),
        Command::Compact(args) => compact::run(args),
        #[cfg(feature = "delta")]
        Command::Delta(args) => delta::run(args),
    }
}
