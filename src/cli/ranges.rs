//! `motionlake ranges --lake DIR -o ranges.json`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::features::DatasetRanges;
use motionlake::lake::{read, Lake};

/// Compute dataset-level motion-image ranges over a lake, for `index --scaling dataset`
///
/// Per-take scaling (the thesis) stretches each take's own x/y/z range over 0..255, so the same
/// motion gets different colours in different takes (thesis Fig. 7.27). Dataset scaling fixes one
/// per-axis range for a whole training corpus instead. Positions are first divided by each take's
/// leg length, so rigs in cm, m and inches, and tall and short performers, share one range.
///
/// Run it on the training lake, keep the file with the model, and index new data with
/// `--scaling dataset --ranges ranges.json` (in the same --local-frame).
///
/// Example:
///
///   motionlake ranges --lake train-lake -o ranges.json
///   motionlake index new-takes --lake lake --scaling dataset --ranges ranges.json
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct RangesArgs {
    /// The lake whose motion images define the ranges.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Where to write the ranges (JSON).
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,
}

pub fn run(args: RangesArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake)?.pinned()?;
    let takes = read::canonical_positions(&lake)?;
    let mut ids: Vec<&String> = takes.keys().collect();
    ids.sort();
    let mut ranges = DatasetRanges::new();
    for id in ids {
        ranges.accumulate(&takes[id]).map_err(|e| anyhow::anyhow!("take {id}: {e}"))?;
    }
    if ranges.is_empty() {
        anyhow::bail!("{} has no motion images to compute ranges from", args.lake.display());
    }
    let json = serde_json::to_string_pretty(&ranges)?;
    motionlake::lake::write_atomic(&args.output, json.as_bytes()).with_context(|| format!("writing {}", args.output.display()))?;
    println!(
        "{}: {} takes, {} frames; x {:.3}..{:.3}, y {:.3}..{:.3}, z {:.3}..{:.3} leg lengths",
        args.output.display(),
        ranges.takes,
        ranges.frames,
        ranges.min[0],
        ranges.max[0],
        ranges.min[1],
        ranges.max[1],
        ranges.min[2],
        ranges.max[2]
    );
    Ok(ExitCode::SUCCESS)
}
