//! `motionlake compact --lake DIR`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::lake::{compact, Lake};

/// Merge each table's small part files into few large ones
///
/// Runs with many workers, and commands that add to a table (labels, segment, run), leave many
/// small part files; every reader pays per file. compact rewrites each table that has more than
/// one part file into a new snapshot, one file at a time, and publishes them all in one step:
/// the same rows, fewer files. Readers see the old files or the new ones, never a mix, and a
/// crash leaves the lake as it was.
///
/// Examples:
///
///   motionlake compact --lake lake
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct CompactArgs {
    /// The lake to compact.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `motionlake compact`.
pub fn run(args: CompactArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake).with_context(|| format!("opening lake {}", args.lake.display()))?;
    let tables = compact::compact(&lake, &lake.fresh_run_id())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&tables)?);
    } else if tables.is_empty() {
        println!("nothing to compact: every table has at most one part file");
    } else {
        for t in &tables {
            println!("{:<18} {:>5} → {:<5} files  {} rows", t.table, t.files_before, t.files_after, t.rows);
        }
    }
    Ok(ExitCode::SUCCESS)
}
