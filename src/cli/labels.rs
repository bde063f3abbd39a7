//! `motionlake labels import|auto|corrupt|list|explain`

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{ArgGroup, Args, Subcommand};
use motionlake::labels::config::LabelsConfig;
use motionlake::labels::contact::{self, ContactParams, SIDES};
use motionlake::labels::noise::{self, Corruption};
use motionlake::labels::table::{self, SourceRef, LABELS_TABLE};
use motionlake::labels::vocab::{LabelMap, DEFAULT_MAP};
use motionlake::labels::{import, plot, LabelError};
use motionlake::lake::read::{self, SequenceInfo};
use motionlake::lake::Lake;

use super::EXIT_BAD_INPUT;

/// Import, derive and inspect label sources: annotations, contact-based auto-labels, noise
///
/// Every source lives side by side in DIR/labels/*.parquet, one row per segment (sequence_id,
/// source, primitive, start_frame, end_frame, ...; frames 0-based, end exclusive). A command
/// replaces only the rows of the source it writes, in one atomic step.
///
/// Sources are named 'import:<file name>' (labels import), 'auto:contact-v2' (labels auto), or
/// what you give to labels corrupt --to.
///
/// Examples:
///
///   motionlake labels import annotations/walks.csv --lake lake
///
///   motionlake labels auto --lake lake
///
///   motionlake labels corrupt --lake lake --from auto:contact-v2 --to noise:r20 --random 20 --seed 1
///
///   motionlake eval --lake lake --reference import:walks.csv --candidate auto:contact-v2
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct LabelsArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: LabelsCommand,
}

/// The `labels` subcommands. Their help (one line in lists, the full text for `--help`) is the
/// doc comment of each arguments struct: a doc comment here would replace the full text.
#[derive(Debug, Subcommand)]
pub enum LabelsCommand {
    #[allow(missing_docs)]
    Import(ImportArgs),
    #[allow(missing_docs)]
    Auto(AutoArgs),
    #[allow(missing_docs)]
    Corrupt(CorruptArgs),
    #[allow(missing_docs)]
    List(ListArgs),
    #[allow(missing_docs)]
    Explain(ExplainArgs),
}

/// Import segment annotations as label sources
///
/// Each FILE becomes the source 'import:<file name>' (replacing an earlier import of a file with
/// that name). One row per segment, with these columns (others are ignored):
///
///   sequence_id | source_path   the take: a lake sequence_id, or a path matched against
///                               sequences.source_path (exactly, or as a unique suffix, so
///                               'cmu/16_27.bvh' finds 'corpus/cmu/16_27.bvh'); glTF takes also
///                               need 'clip'
///   primitive                   e.g. left_step (see --label-map)
///   start_frame, end_frame      0-based, end exclusive; or
///   start_time, end_time        seconds (frame = round(time x fps))
///   annotator, confidence       optional
///
/// CSV has a header line; JSON is an array of objects (or {"segments": [...]}); Parquet columns
/// may be text or numbers. Gaps between segments are fine: those frames are unlabelled.
///
/// A file is rejected as a whole when a take is unknown, a range is empty or outside its take,
/// two segments of one take overlap, or a primitive is unknown; every problem is listed with
/// its file and row number (CSV: the file line where the record starts, the header being line 1;
/// JSON: the array index + 1; Parquet: the row + 1), and nothing is written.
///
/// Exit status: 0 when imported, 1 when a file was rejected, 2 on other errors.
///
/// Examples:
///
///   motionlake labels import walks.csv picks.json --lake lake
///
///   motionlake labels import my-moves.parquet --lake lake --label-map my-map.toml --dry-run
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ImportArgs {
    /// Annotation files (.csv, .json, .parquet).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,

    /// The lake to write (must have been indexed).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Label map whose primitives are accepted: a built-in name (walk-3, walk-7, mixed-3,
    /// mixed-5, mixed-6, mixed-10) or a TOML file. Default: the ten primitives of thesis Table 4.1.
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Check the files and report, but write nothing.
    #[arg(long)]
    pub dry_run: bool,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Label locomotion from foot contacts: the kinematic baseline (source 'auto:contact-v2')
///
/// Per take: the up axis and floor are estimated; a foot is in contact when its ankle or toe is
/// near the floor and nearly still (thresholds relative to leg length and seconds, with
/// hysteresis and minimum durations). A foot that swings slowly (shuffles, low or slow steps) is
/// judged by speed thresholds lowered to its own swing speed, and its swings must carry the ankle
/// a twentieth of a leg length; ordinary walking and running keep the fixed thresholds of
/// contact-v1. A step of foot X runs from the previous landing to X's
/// landing ('left_step' = the left foot swings); the first step after standing is a begin step
/// (from X's lift-off), the last before standing an end step; a step that turns the body 45° or
/// more while the root moves less than half a leg length is 'turn'; standing (both feet down, root
/// still, 0.3 s or more) is 'none'. reach/retrieve are not labelled. The full definition is in
/// the module doc of crates/labels/src/labels/contact.rs and in docs/labels.md.
///
/// Takes whose rig cannot be mapped onto the canonical joints are skipped and listed.
///
/// Examples:
///
///   motionlake labels auto --lake lake
///
///   motionlake labels auto --lake lake --sequence 2f6c0e54d1a3b7c9 --dry-run
///
///   # contact-v1 (fixed thresholds), to reproduce labels and figures made with it
///   motionlake labels auto --lake lake --adapt-speed 0 --min-excursion 0 --to auto:contact-v1
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct AutoArgs {
    /// The lake to read and write.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Only these takes (sequence_id or a unique part of "source_path clip"); repeatable. The
    /// source's rows for other takes are kept.
    #[arg(long, value_name = "ID")]
    pub sequence: Vec<String>,

    /// Label and report, but write nothing.
    #[arg(long)]
    pub dry_run: bool,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,

    /// The source name and the thresholds (a pipeline's `[labels]` and `[labels.contact]`).
    #[command(flatten)]
    pub settings: LabelsConfig,
}

/// Derive a noisy copy of a label source, for robustness experiments (thesis §7.5)
///
/// Exactly one of:
///
///   --random P            P % of each take's labelled frames get a random class of the label map
///                         (possibly the true one: 100 % over 10 classes leaves ~10 % correct)
///   --boundary-noise N    every frame within N frames of a boundary (a window of 2N+1 frames
///                         around the first frame of each segment) gets a random class
///   --mask-boundaries N   the same windows become 'ignore': zero loss in training, not scored
///
/// Unlabelled frames stay unlabelled. The noise of a take depends only on --seed and the take's
/// sequence_id, so reruns, and lakes with more takes, reproduce it exactly.
///
/// Examples:
///
///   motionlake labels corrupt --lake lake --from import:walks.csv --to noise:r30 --random 30 --seed 7
///
///   motionlake labels corrupt --lake lake --from import:walks.csv --to noise:m10 \
///       --mask-boundaries 10 --seed 7
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
#[command(group(ArgGroup::new("corruption").required(true).args(["random", "boundary_noise", "mask_boundaries"])))]
pub struct CorruptArgs {
    /// The lake to read and write.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// The label source to copy (e.g. import:walks.csv).
    #[arg(long, value_name = "SOURCE")]
    pub from: String,

    /// Name of the new source (e.g. noise:random-30); 'import:' and 'auto:' are reserved.
    #[arg(long, value_name = "NAME")]
    pub to: String,

    /// Random labels at this percentage (0-100) of labelled frames.
    #[arg(long, value_name = "P")]
    pub random: Option<f64>,

    /// Random labels within N frames of every boundary (windows of 2N+1 frames).
    #[arg(long, value_name = "N")]
    pub boundary_noise: Option<usize>,

    /// 'ignore' within N frames of every boundary (windows of 2N+1 frames).
    #[arg(long, value_name = "N")]
    pub mask_boundaries: Option<usize>,

    /// Seed of the random generator (SplitMix64, seeded per take).
    #[arg(long, value_name = "S")]
    pub seed: u64,

    /// Label map whose classes random labels are drawn from (built-in name or TOML file).
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Report, but write nothing.
    #[arg(long)]
    pub dry_run: bool,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// List the label sources in the lake
///
/// Example:
///
///   motionlake labels list --lake lake
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ListArgs {
    /// The lake to read.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// The table to list (a model's segments table has the same columns).
    #[arg(long, value_name = "TABLE", default_value = LABELS_TABLE)]
    pub table: String,

    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Draw one take's contact analysis as a PNG, to see why the auto-labels are what they are
///
/// Top to bottom: the motion image (thinned to 76 rows), a strip of freshly computed
/// auto-labels, one strip per --labels source, the contact strips of both feet (dark = down),
/// the legend, then curves over the frames: foot height and foot speed (left blue, right
/// orange), root speed and root heading, with the thresholds as dashed lines. The contact runs,
/// standing intervals and steps are printed too.
///
/// Examples:
///
///   motionlake labels explain --lake lake --sequence 16_34 -o 16_34.png
///
///   motionlake labels explain --lake lake --sequence walk_and_turn_left --labels import:walks.csv \
///       --label-map walk-7 -o turn.png
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct ExplainArgs {
    /// The lake to read.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// sequence_id, or a unique part of "source_path clip".
    #[arg(long, value_name = "ID")]
    pub sequence: String,

    /// Where to write the PNG.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,

    /// Label sources to draw as extra strips, in order (segments:<model id> for a model's).
    #[arg(long, value_name = "SOURCE")]
    pub labels: Vec<String>,

    /// Label map for the strips' classes and colours (built-in name or TOML file).
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Horizontal pixels per frame [default: about 1000 px wide in all].
    #[arg(long, value_name = "PX")]
    pub px_per_frame: Option<usize>,

    /// The thresholds to explain (`labels auto`'s, a pipeline's `[labels.contact]`).
    #[command(flatten, next_help_heading = "Contact definition (leg lengths L, seconds)")]
    pub contact: ContactParams,
}

/// Runs a `labels` subcommand.
pub fn run(args: LabelsArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        LabelsCommand::Import(a) => run_import(a),
        LabelsCommand::Auto(a) => run_auto(a),
        LabelsCommand::Corrupt(a) => run_corrupt(a),
        LabelsCommand::List(a) => run_list(a),
        LabelsCommand::Explain(a) => run_explain(a),
    }
}

/// The one take matching `pattern` (a sequence_id, or a unique part of "source_path clip").
pub fn find_take<'a>(sequences: &'a [SequenceInfo], pattern: &str) -> anyhow::Result<&'a SequenceInfo> {
    if let Some(exact) = sequences.iter().find(|s| s.sequence_id == pattern) {
        return Ok(exact);
    }
    let matches: Vec<&SequenceInfo> = sequences.iter().filter(|s| s.display_name().contains(pattern)).collect();
    match matches.as_slice() {
        [one] => Ok(one),
        [] => bail!("no take matches '{pattern}'"),
        many => {
            let names: Vec<String> = many.iter().take(8).map(|s| format!("  {} {}", s.sequence_id, s.display_name())).collect();
            bail!("'{pattern}' matches {} takes; be more specific:\n{}", many.len(), names.join("\n"))
        }
    }
}

fn open_lake(dir: &std::path::Path) -> anyhow::Result<Lake> {
    if !dir.join("sequences").exists() {
        bail!("{} is not an indexed lake (no sequences table); run motionlake index first", dir.display());
    }
    Ok(Lake::open(dir)?)
}

fn run_import(args: ImportArgs) -> anyhow::Result<ExitCode> {
    let lake = open_lake(&args.lake)?;
    let map = LabelMap::load(&args.label_map)?;
    let summary = match import::import_files(&lake, &args.files, &map, args.dry_run) {
        Ok(s) => s,
        Err(LabelError::Rejected(message)) => {
            eprintln!("motionlake: {}", motionlake::limits::clip_lines(&message, 240, 60));
            eprintln!("motionlake: nothing was written");
            return Ok(ExitCode::from(EXIT_BAD_INPUT));
        }
        Err(e) => return Err(e).context("importing labels"),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(ExitCode::SUCCESS);
    }
    for f in &summary.files {
        let plural = if f.takes == 1 { "" } else { "s" };
        println!("{}: {} segments over {} take{plural}, {} frames, as source '{}'", f.file, f.segments, f.takes, f.frames, f.source);
    }
    if args.dry_run {
        println!("dry run: nothing written");
    } else {
        for w in &summary.written {
            println!("  {}: replaced {} rows with {} (other sources: {} rows kept)", w.source, w.removed, w.written, w.kept);
        }
        println!("lake {} (run {})", args.lake.display(), summary.written.first().map_or("", |w| w.run_id.as_str()));
    }
    Ok(ExitCode::SUCCESS)
}

/// The takes `--sequence` patterns name (`None` when there are none: every take).
pub fn selected(lake: &Lake, patterns: &[String]) -> anyhow::Result<Option<HashSet<String>>> {
    if patterns.is_empty() {
        return Ok(None);
    }
    let sequences = read::sequences(lake)?;
    let mut ids = HashSet::new();
    for p in patterns {
        ids.insert(find_take(&sequences, p)?.sequence_id.clone());
    }
    Ok(Some(ids))
}

fn run_auto(args: AutoArgs) -> anyhow::Result<ExitCode> {
    let lake = open_lake(&args.lake)?;
    let only = selected(&lake, &args.sequence)?;
    args.settings.validate()?;
    let summary = contact::label_lake_with(&lake, &args.settings.contact, args.settings.source(), only.as_ref(), args.dry_run).context("auto-labelling")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(ExitCode::SUCCESS);
    }
    let count = |t: &contact::TakeReport, names: &[&str]| names.iter().map(|n| t.counts.get(*n).copied().unwrap_or(0)).sum::<usize>();
    println!("| take | frames | left | right | begin | end | turn | none | unlabelled frames |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    let mut total: BTreeMap<String, usize> = BTreeMap::new();
    let mut takes: Vec<&contact::TakeReport> = summary.takes.iter().collect();
    takes.sort_by(|a, b| (&a.source_path, &a.clip).cmp(&(&b.source_path, &b.clip)));
    for t in takes {
        for (k, v) in &t.counts {
            *total.entry(k.clone()).or_default() += v;
        }
        let name = if t.clip.is_empty() { t.source_path.clone() } else { format!("{} {}", t.source_path, t.clip) };
        println!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} |",
            t.frames,
            count(t, &["left_step", "begin_left_step", "end_left_step"]),
            count(t, &["right_step", "begin_right_step", "end_right_step"]),
            count(t, &["begin_left_step", "begin_right_step"]),
            count(t, &["end_left_step", "end_right_step"]),
            count(t, &["turn"]),
            count(t, &["none"]),
            t.unlabelled_frames
        );
    }
    let totals: Vec<String> = total.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("\n{} takes labelled: {}", summary.takes.len(), totals.join(", "));
    for s in &summary.skipped {
        println!("  skipped {}: {}", s.source_path, s.reason);
    }
    match &summary.written {
        Some(w) => println!("source '{}': replaced {} rows with {} (other sources: {} rows kept), run {}", w.source, w.removed, w.written, w.kept, w.run_id),
        None => println!("dry run: nothing written"),
    }
    Ok(ExitCode::SUCCESS)
}

fn run_corrupt(args: CorruptArgs) -> anyhow::Result<ExitCode> {
    let lake = open_lake(&args.lake)?;
    let map = LabelMap::load(&args.label_map)?;
    let corruption = match (args.random, args.boundary_noise, args.mask_boundaries) {
        (Some(percent), None, None) => Corruption::Random { percent },
        (None, Some(n), None) => Corruption::BoundaryNoise { n },
        (None, None, Some(n)) => Corruption::MaskBoundaries { n },
        _ => bail!("give exactly one of --random, --boundary-noise and --mask-boundaries"),
    };
    let s = noise::corrupt_source(&lake, &SourceRef::labels(args.from.clone()), &args.to, corruption, args.seed, &map, args.dry_run)
        .context("corrupting labels")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "'{}' → '{}': {} takes, {} labelled frames, {} changed ({:.1} %), seed {}",
        s.from,
        s.to,
        s.takes,
        s.labelled_frames,
        s.changed_frames,
        100.0 * s.changed_frames as f64 / s.labelled_frames.max(1) as f64,
        s.seed
    );
    match &s.written {
        Some(w) => println!("source '{}': replaced {} rows with {}, run {}", w.source, w.removed, w.written, w.run_id),
        None => println!("dry run: nothing written"),
    }
    Ok(ExitCode::SUCCESS)
}

fn run_list(args: ListArgs) -> anyhow::Result<ExitCode> {
    let lake = open_lake(&args.lake)?;
    let sources = table::list_sources(&lake, &args.table)?;
    if args.json {
        let rows: Vec<serde_json::Value> =
            sources.iter().map(|(s, (t, n))| serde_json::json!({"source": s, "takes": t, "segments": n})).collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(ExitCode::SUCCESS);
    }
    if sources.is_empty() {
        println!("{} has no label sources in table '{}'", args.lake.display(), args.table);
    }
    for (s, (takes, segments)) in &sources {
        println!("{s:<32} {takes:>6} takes {segments:>8} segments");
    }
    Ok(ExitCode::SUCCESS)
}

fn run_explain(args: ExplainArgs) -> anyhow::Result<ExitCode> {
    let lake = open_lake(&args.lake)?;
    let map = LabelMap::load(&args.label_map)?;
    let sequences = read::sequences(&lake)?;
    let info = find_take(&sequences, &args.sequence)?;
    let only: HashSet<String> = [info.sequence_id.clone()].into();
    args.contact.validate()?;
    let params = args.contact;
    let (labelled, skipped) = contact::label_takes(&lake, &params, Some(&only))?;
    let Some((_, auto)) = labelled.into_iter().next() else {
        let why = skipped.first().map_or("unknown reason".to_string(), |s| s.reason.clone());
        bail!("{}: cannot be auto-labelled: {why}", info.display_name());
    };
    let mut sources = vec![(contact::VERSION.to_string(), auto.segments.clone())];
    for name in &args.labels {
        let (source, segs) = table::read_source_named(&lake, &SourceRef::parse(name))?;
        sources.push((source.to_string(), segs.get(&info.sequence_id).cloned().unwrap_or_default()));
    }
    let image = plot::lake_motion_image(&lake, info, plot::PICTURE_IMAGE_HEIGHT)?;
    let frames = auto.analysis.frames();
    let px = args.px_per_frame.unwrap_or_else(|| (1000 / frames.max(1)).clamp(1, 8));
    let canvas = plot::take_picture(&image, &sources, &map, Some((&auto.analysis, &params)), px)?;
    canvas.write_png(&args.output).with_context(|| format!("writing {}", args.output.display()))?;

    let a = &auto.analysis;
    println!("{} ({} frames at {:.1} fps)", info.display_name(), frames, a.fps);
    println!("  leg length {:.3}, up {:?}, floor {:.3} (file units)", a.leg_length, a.up, a.floor);
    for (s, side) in SIDES.iter().enumerate() {
        let runs: Vec<String> = contact::runs(&a.contact[s]).iter().map(|r| format!("{}{}..{}", if r.on { "down " } else { "up " }, r.start, r.end)).collect();
        println!("  {side:<5} {}", runs.join(", "));
        let t = &a.thresholds[s];
        println!(
            "        swing {:.2} L/s: contact below {:.3}/{:.3} L and {:.2}/{:.2} L/s (on/off{})",
            t.swing_speed,
            t.height_on,
            t.height_off,
            t.speed_on,
            t.speed_off,
            if t.adapted { ", speeds lowered for a slow foot" } else { "" }
        );
    }
    let standing: Vec<String> = contact::runs(&a.standing).iter().filter(|r| r.on).map(|r| format!("{}..{}", r.start, r.end)).collect();
    println!("  standing {}", if standing.is_empty() { "never".to_string() } else { standing.join(", ") });
    for st in &auto.steps {
        println!(
            "  {:<17} {:>5}..{:<5} heading {:+6.1}°, travel {:.2} leg lengths{}",
            st.primitive(),
            st.start,
            st.end,
            st.heading_change_deg,
            st.travel,
            if st.landed { "" } else { " (cut by the take's end)" }
        );
    }
    println!("{}", args.output.display());
    Ok(ExitCode::SUCCESS)
}
