//! Subcommands, one file each.

mod eval;
mod index;
mod labels;
mod ranges;
mod render;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Exit status when some input files failed and `--strict` was given.
pub const EXIT_BAD_INPUT: u8 = 1;
/// Exit status when the run could not complete (lake unwritable, bad arguments, missing ROOT).
pub const EXIT_FATAL: u8 = 2;

/// Turn motion-capture archives (BVH, glTF/GLB) into a queryable Parquet motion lake.
///
/// motionlake crawls directories of takes in parallel, decodes every BVH and glTF file, computes
/// world joint positions by forward kinematics, and writes tables (sequences, skeletons, frames)
/// that DuckDB, polars and pyarrow read by glob: DIR/<table>/*.parquet.
#[derive(Debug, Parser)]
#[command(name = "motionlake", version, about, long_about, propagate_version = true, max_term_width = 100)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Crawl ROOTs and write (or refresh) the lake: takes, skeletons, frames, motion images.
    Index(index::IndexArgs),
    /// Draw a take's motion image as a PNG, with label strips under it.
    Render(render::RenderArgs),
    /// Compute dataset-level motion-image ranges over a lake (for --scaling dataset).
    Ranges(ranges::RangesArgs),
    // Help for these two is their Args struct's doc comment (one line here, all of it for
    // --help); a doc comment on the variant would replace the long text and its examples.
    #[allow(missing_docs)]
    Labels(labels::LabelsArgs),
    #[allow(missing_docs)]
    Eval(eval::EvalArgs),
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Index(args) => index::run(args),
        Command::Render(args) => render::run(args),
        Command::Ranges(args) => ranges::run(args),
        Command::Labels(args) => labels::run(args),
        Command::Eval(args) => eval::run(args),
    }
}
