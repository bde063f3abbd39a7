//! `motionlake commit --lake DIR`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::index;

use super::{EXIT_BAD_INPUT, EXIT_FATAL};

/// Publish the shards staged by `motionlake index --shard K/N` as one run
///
/// Each `index --shard K/N` process indexes its part of the file list into
/// `DIR/.lake/shards/<K>of<N>/` and publishes nothing. Once all N are staged, commit checks that
/// the set is complete and was planned against the lake's current manifest, then builds one
/// snapshot: the old lake without the retracted rows (changed and deleted files), plus every
/// shard's part files, with skeletons deduplicated and the manifest merged. One rename publishes
/// it; the result equals a single-process `index` over the same roots.
///
/// A commit that is killed leaves the lake as it was and the shards in place: run it again.
/// A shard that was killed while staging is missing from the set: run that shard again.
///
/// Exit status: 0 when published, 1 with --strict when any file failed, 2 when the shards are
/// incomplete, mixed or stale (the message says which), or the lake could not be written.
///
/// Examples:
///
///   motionlake commit --lake ~/lake
///
///   # Slurm: an array job stages, a dependent job commits
///   sbatch --array=1-8 --wrap 'motionlake index /data/mocap --lake /shared/lake --shard $SLURM_ARRAY_TASK_ID/8'
///   sbatch --dependency=afterok:<array job id> --wrap 'motionlake commit --lake /shared/lake'
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct CommitArgs {
    /// The lake the shards were staged into.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Exit with status 1 if any file failed to decode.
    #[arg(long)]
    pub strict: bool,

    /// Print the combined summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `motionlake commit`.
pub fn run(args: CommitArgs) -> anyhow::Result<ExitCode> {
    let summary = match index::commit(&args.lake) {
        Ok(s) => s,
        Err(e @ index::IndexError::Shards(_)) => {
            eprintln!("motionlake: error: {e}");
            return Ok(ExitCode::from(EXIT_FATAL));
        }
        Err(e) => return Err(e).with_context(|| format!("committing shards into {}", args.lake.display())),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        super::index::print_summary(&summary);
    }
    Ok(if args.strict && summary.any_failed() { ExitCode::from(EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}
