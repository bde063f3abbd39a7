//! `motionlake index ROOT... --lake DIR`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use motionlake::index::{self, IndexConfig, IndexSummary};

use super::EXIT_BAD_INPUT;

/// Crawl ROOTs and write (or refresh) the lake
///
/// Every `.bvh`, `.gltf` and `.glb` file under the ROOTs, and every such member of a `.zip`,
/// `.tar`, `.tar.gz` or `.tgz` archive (read in place, never extracted; its source_path is
/// `archive.zip!/inner/path.bvh`), is decoded on a thread pool, its joints' world positions are computed for every frame, its skeleton is mapped onto the 19 canonical
/// joints, and its motion image is made (the DT-FCN's input), into the lake's `sequences`,
/// `skeletons`, `frames`, `motion_images` and `joint_maps` tables.
///
/// Incremental and safe to repeat: the `manifest` table remembers each file's size, mtime and
/// hash. Unchanged files are not read again; a changed file's rows are replaced in every table
/// (labels, segments and predictions included), and the rows of a file gone from its ROOT are
/// retracted. The result is published in one atomic step: readers see the previous lake or the
/// new one, never half a run, and a killed run leaves the lake as it was.
///
/// Identity: a file is known by its ROOT's name and its path below ROOT (`sequences.source_key`,
/// e.g. `corpus/cmu/16_27.bvh` for ROOT `/mnt/mocap/corpus`), and take ids are made from that.
/// The same archive indexed as `../corpus`, `/mnt/mocap/corpus` or `/Volumes/mocap/corpus` gives
/// the same ids; after a move, unchanged files are not read again, only their paths rewritten.
/// Two different archives with the same directory name would be one archive to the lake: give
/// each a name of its own as NAME=PATH (`studio-a=/mnt/a/mocap`), and use it on every run.
///
/// Sharding: `--shard K/N` indexes only the files whose identity hash falls in shard K and stages
/// them without publishing; once all N shards are staged (in any order, on any machines that
/// share the lake directory), `motionlake commit --lake DIR` publishes them as one run.
///
/// A file that cannot be read or decoded does not stop the run: it becomes a `sequences` row with
/// status 'error' and a message naming the stage, the cause and, for BVH, the line.
///
/// Exit status: 0 when the run completed (even if some files were bad), 1 with --strict when any
/// file under the ROOTs is an error row (read this run, or unchanged since it failed), 2 when the
/// lake could not be written or the arguments are wrong.
///
/// Examples:
///
///   motionlake index ~/mocap --lake ~/lake
///
///   motionlake index archive/cmu archive/bandai --lake lake --jobs 2 --json
///
///   motionlake index studio-a=/mnt/a/mocap studio-b=/mnt/b/mocap --lake lake
///
///   for k in 1 2 3; do motionlake index ~/mocap --lake ~/lake --shard $k/3 & done; wait
///   motionlake commit --lake ~/lake
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct IndexArgs {
    /// The lake directory to write; created if missing.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Worker threads [default: one per core].
    #[arg(long, short = 'j', value_name = "N")]
    pub jobs: Option<usize>,

    /// Exit with status 1 if any file failed to decode, and refuse what is otherwise kept with a
    /// warning: a BVH file that ends inside its last declared frame becomes an error row instead
    /// of a take of its whole frames. Changing it re-reads every file once.
    #[arg(long)]
    pub strict: bool,

    /// Read every file again, even those the manifest says are unchanged.
    #[arg(long)]
    pub force: bool,

    /// Index only shard K of N (files partitioned by identity hash) and stage it; publish all N
    /// with `motionlake commit`.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<index::Shard>,

    /// Hide the progress bar.
    #[arg(long, short = 'q')]
    pub quiet: bool,

    /// Print the end-of-run summary as JSON on stdout instead of a table.
    #[arg(long)]
    pub json: bool,

    /// After indexing, segment every new take with this DT-FCN model (as `motionlake segment`).
    #[arg(long, value_name = "FILE", help_heading = "Segmentation")]
    pub model: Option<PathBuf>,

    /// The ONNX Runtime library, for --model.
    #[arg(long, value_name = "PATH", help_heading = "Segmentation")]
    pub ort_lib: Option<PathBuf>,

    // Last: its flattened Limits and Archives headings would otherwise cover the flags after it.
    /// What to read and how to make motion images: the same settings as a pipeline's `[index]`.
    #[command(flatten)]
    pub config: IndexConfig,
}

fn parse_shard(text: &str) -> Result<index::Shard, String> {
    index::Shard::parse(text)
}

/// The indexing progress bar (files, MB/s), hidden with `quiet`.
pub fn progress(quiet: bool) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
    bar.set_style(
        ProgressStyle::with_template("{spinner} indexing [{elapsed_precise}] {wide_bar} {binary_bytes}/{binary_total_bytes} {binary_bytes_per_sec} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

pub fn run(args: IndexArgs) -> anyhow::Result<ExitCode> {
    let options = args.config.options(args.jobs.unwrap_or(0), args.strict, args.force)?;
    let roots = &args.config.roots;
    let progress = progress(args.quiet);
    let runtime = super::segment::RuntimeArgs { ort_lib: args.ort_lib.clone(), jobs: args.jobs.unwrap_or(0), ort_threads: 1 };
    // Loaded before the crawl, not after it: an unusable model or ONNX Runtime fails fast.
    let model = args.model.as_deref().map(|m| super::segment::load_model(m, &runtime)).transpose()?;
    if let Some(shard) = args.shard.filter(|s| s.count > 1) {
        if model.is_some() {
            anyhow::bail!("--model segments published takes; with --shard, run `motionlake segment` after `motionlake commit`");
        }
        let summary = index::stage(roots, &args.lake, &options, shard, &progress).with_context(|| format!("staging shard {shard} of {}", args.lake.display()))?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&summary)?);
        } else {
            print_summary(&summary);
            println!("staged shard {shard}; publish all {} shards with: motionlake commit --lake {}", shard.count, args.lake.display());
        }
        return Ok(if args.strict && summary.any_failed() { ExitCode::from(EXIT_BAD_INPUT) } else { ExitCode::SUCCESS });
    }
    let summary = index::run(roots, &args.lake, &options, &progress).with_context(|| format!("indexing into {}", args.lake.display()))?;
    let segmented = match &model {
        Some(model) => {
            let lake = motionlake::lake::Lake::open(&args.lake)?;
            Some(super::segment::segment(&lake, model, &runtime, &Default::default(), args.quiet || args.json)?)
        }
        None => None,
    };
    if args.json {
        match &segmented {
            Some(seg) => println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "index": summary, "segment": seg }))?),
            None => println!("{}", serde_json::to_string_pretty(&summary)?),
        }
    } else {
        print_summary(&summary);
        if let Some(seg) = &segmented {
            super::segment::print_summary(seg);
        }
    }
    Ok(if args.strict && summary.any_failed() { ExitCode::from(EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}

fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(c);
    }
    out
}

/// The end-of-run table.
pub fn print_summary(s: &IndexSummary) {
    println!(
        "indexed {} files ({} ok, {} failed) in {:.2} s: {:.1} MB/s, {} frames/s on {} threads",
        thousands(s.files - s.files_touched),
        thousands(s.files_ok),
        thousands(s.files_failed),
        s.seconds,
        s.mb_per_s,
        thousands(s.frames_per_s as u64),
        s.jobs
    );
    let mut unchanged = format!("{} unchanged", thousands(s.files_unchanged));
    if s.files_touched > 0 {
        unchanged += &format!(", {} touched (same content)", thousands(s.files_touched));
    }
    if s.files_moved > 0 {
        unchanged += &format!(", {} moved (rows kept, paths rewritten)", thousands(s.files_moved));
    }
    if s.files_deleted > 0 {
        unchanged += &format!(", {} deleted (rows retracted)", thousands(s.files_deleted));
    }
    println!("  files      {unchanged}");
    println!("  takes      {}", thousands(s.takes));
    if s.ids_renamed > 0 {
        println!("  ids        {} takes given the id of their identity (in every table)", thousands(s.ids_renamed));
    }
    println!("  frames     {}", thousands(s.frames));
    println!("  skeletons  {}", thousands(s.skeletons));
    if s.takes_mapped + s.takes_unmapped > 0 {
        println!("  images     {} takes mapped, {} unmapped", thousands(s.takes_mapped), thousands(s.takes_unmapped));
    }
    println!("  input      {:.1} MB", s.bytes as f64 / 1e6);
    if !s.errors_by_kind.is_empty() {
        let kinds: Vec<String> = s.errors_by_kind.iter().map(|(k, n)| format!("{k} {n}")).collect();
        println!("  errors     {}", kinds.join(", "));
        const SHOWN: usize = 10;
        for f in s.failures.iter().take(SHOWN) {
            println!("    {}: {}: {}", f.source_path, f.stage, f.message);
        }
        if s.failures.len() > SHOWN {
            println!("    … and {} more (see --json, or the sequences table where status = 'error')", s.failures.len() - SHOWN);
        }
    }
    if !s.known_failures.is_empty() {
        println!("  unchanged  {} files that failed before, not read again:", thousands(s.known_failures.len() as u64));
        const SHOWN: usize = 10;
        for path in s.known_failures.iter().take(SHOWN) {
            println!("    {path}");
        }
        if s.known_failures.len() > SHOWN {
            println!("    … and {} more (see the sequences table where status = 'error')", s.known_failures.len() - SHOWN);
        }
    }
    println!("lake {} (run {})", s.lake, s.run_id);
    for table in index::TABLES {
        println!("  {table:<14} {}/{table}/*.parquet", s.lake);
    }
}
