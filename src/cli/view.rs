//! `motionlake view --lake DIR [--sequence ID]... [--query SQL] -o view.html`

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use motionlake::labels::selection::DEFAULT_SELECTION_LIMIT;
use motionlake::labels::vocab::DEFAULT_MAP;
use motionlake::lake::{read, Lake};
use motionlake::view::{self, ViewConfig, ViewInput, DEFAULT_MAX_FPS, DEFAULT_MAX_TAKES};

/// Write a take player: one HTML file that plays takes as 3D stick figures over their segments
///
/// The page is self-contained (no network, no CDN, nothing to install): open it in any current
/// browser, mail it, or keep it beside the lake. For each take it shows:
///
///   - a 3D stick figure drawn from the `frames` table through the skeleton's parents, on a ground
///     grid (drag to orbit, wheel to zoom, "follow" keeps the root in view), with play/pause,
///     speed, frame steps, and the time in seconds and frames;
///   - the take's motion image and one strip per label source and model, in the colours and
///     legend of `motionlake render`, with a playhead. Click to jump, double-click a segment to
///     play just that segment (looping, unless "loop segment" is off), hover for primitive,
///     frames, seconds, confidence and min_confidence; wheel zooms the timeline;
///   - a "corrections" row, copied from a strip you choose: drag a boundary, split (S) or
///     merge (M) segments, relabel one from the label map's primitives. "Download corrections"
///     saves review-YYYY-MM-DD.csv, in exactly the format `motionlake labels import` reads, with
///     the touched takes whole, so importing it adds the source import:review-YYYY-MM-DD.csv.
///
/// Keys: space play/pause, ←/→ one frame (shift: 10), [ and ] previous/next segment, Enter play
/// the selected segment, Home/End.
///
/// Takes come from --sequence (a sequence_id, or a unique part of "source_path clip") and from
/// --query, whose segments are listed beside the player (click one to play it). With neither,
/// the page holds the first --max-takes takes by path. Positions are thinned to at most
/// --max-fps frames per second and quantized to 16 bits over each take's bounding box (well
/// under a millimetre for a body), then gzipped: a 10-minute take at 120 fps is a few MB.
///
/// Examples:
///
///   motionlake view --lake out/lake --sequence 16_27 -o walk.html
///
///   motionlake view --lake out/lake --labels auto:contact-v2 --labels segments -o all.html
///
///   motionlake view --lake out/lake -o doubtful-turns.html \
///       --query "SELECT * FROM segments WHERE primitive = 'turn' AND confidence < 0.6"
///
///   motionlake labels import review-2026-12-21.csv --lake out/lake   # after correcting
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ViewArgs {
    /// The lake to read: a lake directory, or a Delta lake (see --as-of).
    #[arg(long, value_name = "DIR|URL")]
    pub lake: PathBuf,

    #[allow(missing_docs)]
    #[command(flatten)]
    pub as_of: super::AsOfArg,

    /// Where to write the page.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,

    /// A take to show: its sequence_id, or a unique part of "source_path clip"; repeatable.
    #[arg(long, value_name = "ID")]
    pub sequence: Vec<String>,

    /// SQL whose rows are segments to list and play: it must return sequence_id, start_frame and
    /// end_frame (any `segments` or `labels` row does); primitive, confidence and model_id or
    /// source are shown when present.
    #[arg(long, value_name = "SQL")]
    pub query: Option<String>,

    /// Most rows --query may select; more is refused, so a missing WHERE does not write a page
    /// of every segment in the archive.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_SELECTION_LIMIT)]
    pub max_segments: usize,

    /// Most takes in the page.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_MAX_TAKES)]
    pub max_takes: usize,

    /// Label sources to draw as strips, in order (auto:contact-v2, import:gt.csv,
    /// segments:<model id>, segments for the only model); repeatable. Default: every label
    /// source, then every model.
    #[arg(long, value_name = "SOURCE")]
    pub labels: Vec<String>,

    /// Label map whose classes colour the strips and whose primitives corrections choose from:
    /// a built-in name (walk-3, walk-7, mixed-3, mixed-5, mixed-6, mixed-10) or a TOML file.
    /// Default: the ten primitives of thesis Table 4.1.
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Figure frames per second at most: faster takes show every n-th frame (strips and
    /// corrections keep every frame).
    #[arg(long, value_name = "FPS", default_value_t = DEFAULT_MAX_FPS)]
    pub max_fps: f64,
}

pub fn run(args: ViewArgs) -> anyhow::Result<ExitCode> {
    let lake = super::open_for_reading(&args.lake, &args.as_of)?;
    let sequences = read::sequences(&lake)?;
    let mut input = ViewInput::default();
    for pattern in &args.sequence {
        input.takes.push(super::labels::find_take(&sequences, pattern)?.sequence_id.clone());
    }
    if let Some(sql) = &args.query {
        input.selection = select(&lake, sql, args.max_segments)?;
        if input.selection.is_empty() {
            anyhow::bail!("--query selected no segments; nothing to show");
        }
    }
    let config = ViewConfig {
        labels: args.labels.clone(),
        label_map: args.label_map.clone(),
        max_fps: args.max_fps,
        max_takes: args.max_takes,
        title: format!("motionlake view · {}", args.lake.display()),
    };
    let summary = view::write_view(&lake, &input, &config, &args.output)?;
    let mb = |b: usize| b as f64 / 1e6;
    println!(
        "{}: {:.2} MB, {} take{}, {} strip{} each, {} segment{} listed ({:.2} MB of positions, {} frames)",
        args.output.display(),
        mb(summary.bytes),
        summary.takes,
        if summary.takes == 1 { "" } else { "s" },
        summary.strips,
        if summary.strips == 1 { "" } else { "s" },
        summary.listed,
        if summary.listed == 1 { "" } else { "s" },
        mb(summary.position_bytes),
        summary.frames_packed
    );
    if summary.takes_left_out > 0 {
        println!("{} more takes are in the lake; choose with --sequence or --query, or raise --max-takes", summary.takes_left_out);
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(feature = "sql")]
fn select(lake: &Lake, sql: &str, limit: usize) -> anyhow::Result<Vec<motionlake::labels::selection::SelectedSegment>> {
    super::query::select_segments(lake, sql, limit, "--max-segments")
}

#[cfg(not(feature = "sql"))]
fn select(_: &Lake, _: &str, _: usize) -> anyhow::Result<Vec<motionlake::labels::selection::SelectedSegment>> {
    anyhow::bail!("--query needs SQL, and this motionlake was built without the `sql` feature")
}
