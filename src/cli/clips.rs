//! `motionlake clips --lake DIR --query SQL -o OUT`

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use motionlake::exports::clips::{self, ClipsConfig, ClipsSummary};
use motionlake::labels::selection::DEFAULT_SELECTION_LIMIT;

/// Cut the segments a query selects out of their takes: one BVH or GLB file each
///
/// Runs --query (polars SQL over the lake, as `motionlake query` does) and cuts every row's
/// frames [start_frame, end_frame) out of its take, decoded again from the source file (the lake
/// keeps positions only). The result must have the columns sequence_id, start_frame and
/// end_frame, as any row of segments or labels has; primitive, confidence and model_id (or
/// source) go into the names and the index when it has them. Writes into OUT:
///
///   <take>_<primitive>_<start>-<end>.bvh   (or .glb) one file per row, e.g.
///                         16_27_left_step_120-168.bvh; names keep A-Za-z0-9_- and get
///                         _2, _3, ... where two rows would share one
///   clips.csv             the index: file, sequence_id, source_path, clip, primitive,
///                         start_frame, end_frame, frames, fps, confidence, source
///   problems.csv          source files that are gone, changed since `index` read them, or
///                         fail to decode (path, stage, message): their rows get no file
///
/// --format bvh keeps the source hierarchy and channel order (the writer of `graph`'s clips);
/// --format glb writes a glTF 2.0 binary that three.js' GLTFLoader and Blender open: a node per
/// joint in the rest pose, a skin, a thin bone mesh bound to it, and one animation from time 0
/// at the take's frame rate. Both keep the source file's units (CMU BVH: centimetres, glTF:
/// metres; Blender reads glTF as metres, so scale a centimetre clip by 0.01 on import).
///
/// The source files must still be where `motionlake index` read them (paths are relative to
/// where it ran). OUT appears whole at the end, replacing an earlier clips output; a folder
/// with other files in it is refused. A query that selects more than --max-clips rows is
/// refused before anything is written.
///
/// Exit status: 0 when every row was written; 1 with --strict when some source files could
/// not be read (problems.csv); 2 when the query or the lake is wrong.
///
/// Examples:
///
///   motionlake clips --lake out/lake -o out/clips \
///       --query "SELECT * FROM segments WHERE primitive = 'left_step' ORDER BY confidence DESC LIMIT 20"
///
///   motionlake clips --lake out/lake --format glb -o out/turns \
///       --query "SELECT * FROM labels WHERE source = 'auto:contact-v2' AND primitive LIKE 'turn%'"
///
///   motionlake clips --lake out/lake -o out/all-steps --max-clips 5000 \
///       --query "SELECT * FROM segments WHERE primitive LIKE '%step' AND end_frame - start_frame >= 20"
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ClipsArgs {
    /// The lake to read: a lake directory, or a Delta lake (see --as-of).
    #[arg(long, value_name = "DIR|URL")]
    pub lake: PathBuf,

    #[allow(missing_docs)]
    #[command(flatten)]
    pub as_of: super::AsOfArg,

    /// The segments to cut: SQL whose result has sequence_id, start_frame and end_frame.
    #[arg(long, value_name = "SQL")]
    pub query: String,

    /// The output folder: new, empty, or an earlier clips output (replaced whole).
    #[arg(long, short, value_name = "OUT")]
    pub output: PathBuf,

    /// How the clips are written.
    #[command(flatten)]
    pub config: ClipsConfig,

    /// Most rows --query may select; more is an error, so a forgotten WHERE does not cut the
    /// whole archive.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_SELECTION_LIMIT)]
    pub max_clips: usize,

    /// Exit with status 1 when some source files could not be read again.
    #[arg(long)]
    pub strict: bool,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Runs `motionlake clips`.
pub fn run(args: ClipsArgs) -> anyhow::Result<ExitCode> {
    let lake = super::open_for_reading(&args.lake, &args.as_of)?;
    let rows = super::query::select_segments(&lake, &args.query, args.max_clips, "--max-clips")?;
    let bar = super::progress_bar(args.quiet, rows.len() as u64, "clips [{bar:30}] {human_pos}/{human_len} segments {elapsed_precise} (eta {eta})");
    let summary = clips::write_clips(&lake, &rows, &args.output, &args.config, &bar)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(if args.strict && !summary.problems.is_empty() { ExitCode::from(super::EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}

/// Bytes for people: 1.2 MB, 840 kB, 512 B.
fn human(bytes: u64) -> String {
    match bytes {
        b if b >= 1_000_000 => format!("{:.1} MB", b as f64 / 1e6),
        b if b >= 1_000 => format!("{:.0} kB", b as f64 / 1e3),
        b => format!("{b} B"),
    }
}

/// The end-of-run summary.
fn print_summary(s: &ClipsSummary) {
    let format = s.format.extension().to_uppercase();
    println!("wrote {} {format} clips of {} selected segments to {} ({})", s.clips.len(), s.selected, s.out.display(), human(s.bytes));
    println!("index: {}", s.index.display());
    if let Some(p) = s.problems.first() {
        let rows = s.selected - s.clips.len();
        println!("{} problems, {rows} segments without a file (see {}), e.g. {}: {}", s.problems.len(), s.out.join(clips::PROBLEMS_FILE).display(), p.path, p.message);
    }
}
