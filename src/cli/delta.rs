//! `motionlake delta push|log|vacuum|pull`: the lake as Delta Lake tables.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Subcommand};
use motionlake::lake::Lake;
use motionlake_delta::push::PushObserver;
use motionlake_delta::{DeltaTarget, TablePush};

/// Copy the lake to Delta Lake tables (local, S3, GCS, Azure) and read their history
///
/// A Delta copy of the lake is one Delta table per lake table (DEST/frames/, DEST/segments/,
/// ...), which Spark, Databricks, Trino, DuckDB's delta_scan, polars' scan_delta and the
/// deltalake wheel read, with time travel, plus DEST/lake_versions/, which says which version of
/// each table belongs to which version of the lake.
///
/// `push` copies the lake's published snapshot: the part files a table gained are uploaded,
/// then each changed table gets one commit (its new files added, its replaced files removed),
/// then lake_versions gets one row per table. Every commit carries the lake's version number as
/// its Delta application transaction, so pushing the same version again changes nothing, an
/// older snapshot never overwrites a newer one, and a commit that loses a race to another
/// writer is planned again and retried. A push killed at any point leaves every table at a
/// complete version; run it again to finish.
///
/// DEST is a local path or a URL: s3://bucket/path, gs://bucket/path, az://container/path.
/// Credentials, region and endpoint come from the cloud's usual environment variables
/// (AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ENDPOINT_URL, AWS_ALLOW_HTTP;
/// GOOGLE_APPLICATION_CREDENTIALS; AZURE_STORAGE_ACCOUNT_NAME, AZURE_STORAGE_ACCOUNT_KEY).
///
/// Examples:
///
///   motionlake delta push --lake lake --to s3://studio-mocap/lake
///   motionlake delta log --to s3://studio-mocap/lake
///   motionlake delta vacuum --to s3://studio-mocap/lake --retain 168
///   motionlake delta pull --from s3://studio-mocap/lake --as-of 41 --lake lake-v41
///
/// Reading commands (query, clips, render, view, eval) also take the Delta lake as --lake,
/// with --as-of VERSION|TIME:
///
///   motionlake query --lake s3://studio-mocap/lake --as-of 2026-12-24 "SELECT count(*) FROM segments"
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct DeltaArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: DeltaCommand,
}

/// The `delta` subcommands.
#[derive(Debug, Subcommand)]
pub enum DeltaCommand {
    /// Push the lake's published snapshot to a Delta lake (one commit per changed table)
    Push(PushArgs),
    /// List the lake versions a Delta lake holds, with each table's Delta version and rows
    Log(LogArgs),
    /// Delete files no Delta version within the retention needs, and checkpoint every table
    Vacuum(VacuumArgs),
    /// Write one lake version of a Delta lake into a new local lake, for every command to read as it was
    Pull(PullArgs),
}

/// `delta pull`.
#[derive(Debug, Args)]
pub struct PullArgs {
    /// The Delta lake: a local path, or s3://, gs://, az:// URL.
    #[arg(long, value_name = "DEST")]
    pub from: String,

    /// The lake version to pull (`motionlake delta log` lists them), or the newest pushed by a
    /// UTC time (2026-12-24, 2026-12-24T22:00:00Z); the newest by default.
    #[arg(long, value_name = "VERSION|TIME", value_parser = motionlake_delta::AsOf::parse)]
    pub as_of: Option<motionlake_delta::AsOf>,

    /// The new local lake (a directory without a lake in it).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `delta push`.
#[derive(Debug, Args)]
pub struct PushArgs {
    /// The local lake whose published snapshot is pushed.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// The Delta lake: a local path, or s3://, gs://, az:// URL.
    #[arg(long, value_name = "DEST")]
    pub to: String,

    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `delta log`.
#[derive(Debug, Args)]
pub struct LogArgs {
    /// The Delta lake: a local path, or s3://, gs://, az:// URL.
    #[arg(long, value_name = "DEST")]
    pub to: String,

    /// Print the versions as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `delta vacuum`.
#[derive(Debug, Args)]
pub struct VacuumArgs {
    /// The Delta lake: a local path, or s3://, gs://, az:// URL.
    #[arg(long, value_name = "DEST")]
    pub to: String,

    /// Keep every file a version of the last HOURS hours reads (time travel reaches that far).
    ///
    /// Files no table references any more, and files uploaded by a push that never committed,
    /// are deleted once they are older than this. 0 keeps only what the newest versions read.
    #[arg(long, value_name = "HOURS", default_value_t = 168.0)]
    pub retain: f64,

    /// List what would be deleted, delete nothing.
    #[arg(long)]
    pub dry_run: bool,

    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `motionlake delta ...`.
pub fn run(args: DeltaArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        DeltaCommand::Push(a) => push(a),
        DeltaCommand::Log(a) => log(a),
        DeltaCommand::Vacuum(a) => vacuum(a),
        DeltaCommand::Pull(a) => pull(a),
    }
}

fn pull(args: PullArgs) -> anyhow::Result<ExitCode> {
    let target = DeltaTarget::parse(&args.from)?;
    let done = motionlake_delta::pull(&target, &args.as_of.unwrap_or(motionlake_delta::AsOf::Newest), &args.lake)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&done)?);
    } else {
        println!(
            "pulled lake version {} (snapshot {}, pushed {}) into {}: {} tables, {} part files, {:.1} MB, {} rows",
            done.lake_version,
            done.snapshot,
            done.pushed_at,
            args.lake.display(),
            done.tables,
            done.files,
            done.bytes as f64 / 1e6,
            done.rows
        );
    }
    Ok(ExitCode::SUCCESS)
}

struct Bar(indicatif::ProgressBar);

impl PushObserver for Bar {
    fn planned(&self, files: usize, bytes: u64) {
        self.0.set_length(bytes);
        self.0.set_message(format!("{files} part files"));
    }
    fn uploaded(&self, bytes: u64) {
        self.0.inc(bytes);
    }
    fn table_done(&self, t: &TablePush) {
        self.0.println(format!("{:<18} {:<14} v{:<4} +{} −{} files", t.table, t.outcome, t.delta_version, t.files_added, t.files_removed));
    }
}

fn push(args: PushArgs) -> anyhow::Result<ExitCode> {
    push_and_print(&args.lake, &args.to, args.quiet, args.json)?;
    Ok(ExitCode::SUCCESS)
}

/// Pushes `lake` to `to` and prints the summary (`delta push`, and `run` with `[delta]`).
pub fn push_and_print(lake: &Path, to: &str, quiet: bool, json: bool) -> anyhow::Result<()> {
    if !lake.join(motionlake::lake::META_DIR).is_dir() {
        anyhow::bail!("{} is not a motionlake lake (it has no {}/): give the --lake that index wrote", lake.display(), motionlake::lake::META_DIR);
    }
    let lake = Lake::open(lake).with_context(|| format!("opening lake {}", lake.display()))?;
    let target = DeltaTarget::parse(to)?;
    let bar = Bar(super::progress_bar(quiet || json, 0, "uploading {bytes:>10}/{total_bytes:<10} [{bar:30}] {msg} {elapsed}"));
    let summary = motionlake_delta::push(&lake, &target, &bar)?;
    bar.0.finish_and_clear();
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if let Some(newer) = summary.superseded_by {
        println!("{} holds lake version {newer}, newer than this snapshot's {}: stopped before writing over it", summary.target, summary.lake_version);
    } else {
        println!(
            "pushed lake version {} ({}) to {}: {} commits, {:.1} MB uploaded in {:.1} s; lake_versions at Delta version {}",
            summary.lake_version,
            summary.snapshot,
            summary.target,
            summary.commits,
            summary.bytes_uploaded as f64 / 1e6,
            summary.seconds,
            summary.lake_versions_version.unwrap_or(0)
        );
    }
    Ok(())
}

fn log(args: LogArgs) -> anyhow::Result<ExitCode> {
    let target = DeltaTarget::parse(&args.to)?;
    let history = motionlake_delta::versions::history(&target)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&history)?);
        return Ok(ExitCode::SUCCESS);
    }
    if history.is_empty() {
        println!("{}: no lake version pushed yet", target.url());
    }
    for v in &history {
        println!("lake version {}  snapshot {}  pushed {}", v.lake_version, v.snapshot, v.pushed_at);
        for t in &v.tables {
            println!("  {:<18} Delta v{:<4} {:>10} rows {:>5} files", t.table, t.version, t.rows, t.files);
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn vacuum(args: VacuumArgs) -> anyhow::Result<ExitCode> {
    if !args.retain.is_finite() || args.retain < 0.0 {
        anyhow::bail!("--retain {}: give a number of hours, 0 or more", args.retain);
    }
    let target = DeltaTarget::parse(&args.to)?;
    let done = motionlake_delta::vacuum::vacuum(&target, std::time::Duration::from_secs_f64(args.retain * 3600.0), args.dry_run)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&done)?);
    } else {
        for t in &done {
            println!("{:<18} {} {} files{}", t.table, if args.dry_run { "would delete" } else { "deleted" }, t.files_deleted.len(), if t.checkpointed { ", checkpoint written" } else { "" });
        }
    }
    Ok(ExitCode::SUCCESS)
}
