//! `motionlake graph --lake DIR -o OUT`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::exports::graph::GraphOptions;
use motionlake::exports::node_map::NodeMap;
use motionlake::exports::{self, ExportOptions, ExportSummary};
use motionlake::labels::table::{SourceRef, LABELS_TABLE};
use motionlake::lake::schema::SEGMENTS_TABLE;
use motionlake::lake::Lake;

/// Build a motion graph from segmented takes and export it for motion synthesis
///
/// Maps every segment of one source to a motion-graph node ("action:primitive", the naming of
/// DFKI Morphable Graphs), counts the transitions between consecutive segments inside each take,
/// and writes into OUT:
///
///   graph.json            nodes (type, clip count, length statistics), edges (count,
///                         probability, transition type) and clips, for tools without Parquet
///   graph.svg             the graph drawn: nodes sized by clip count, edges by probability
///   segments.csv          every segment: file,frame_start,frame_end,label,confidence
///   mg/<action>_<primitive>/<clip>.bvh and <clip>_sections.json
///                         the clips cut from the source files, rooted at the pelvis and
///                         written at --clip-fps, each step split at the swing foot's
///                         lift-off: the input of DFKI's model builder, checked against
///                         its rules before it is published
///   motion_graph/ and motion_graph.zip
///                         a Morphable Graphs package its loader opens (give it the path
///                         without .zip), validated against the loader's rules before
///                         it is published
///   problems.csv          takes that could not be exported (path, stage, message), and
///                         Stage-A clips kept out of mg/ and why (stage "stage-a")
///
/// and publishes the lake tables graph_nodes, graph_edges and graph_clips. Clips keep the
/// source files' hierarchy, so the files must still be where `motionlake index` read them
/// (paths are relative to where it ran) and unchanged. Everything appears in OUT at once
/// at the end; a failed run leaves the previous export whole.
///
/// The primitive -> node map is pipelines/graph/morphable-graphs.toml unless --node-map names
/// another; its comments document every key. Turns go to walk:turnLeftRightStance or
/// walk:turnRightLeftStance by the foot that swings, from the take's foot contacts.
///
/// Examples:
///
///   motionlake graph --lake lake -o out/graph
///
///   motionlake graph --lake lake --source auto:contact-v1 --min-frames 8 -o out/graph
///
///   motionlake graph --lake lake --source segments:eb95 --min-confidence 0.6 -o out/graph
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct GraphArgs {
    /// The lake to read (and to publish the graph tables into).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// Where the segments come from: `segments` (the segments table's only model), `labels`
    /// (the labels table's only source), `segments:<model id or unique prefix>`, or a labels
    /// source such as `auto:contact-v1`.
    #[arg(long, value_name = "SOURCE", default_value = "segments")]
    pub source: String,

    /// Drop segments whose confidence is below X (0..1). Sources without confidences (hand or
    /// auto labels) keep every segment.
    #[arg(long, value_name = "X")]
    pub min_confidence: Option<f32>,

    /// Drop segments shorter than N frames.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub min_frames: usize,

    /// The primitive -> node map (TOML); default: the built-in Morphable Graphs map.
    #[arg(long, value_name = "FILE")]
    pub node_map: Option<PathBuf>,

    /// Only the graph (tables, graph.json, graph.svg, segments.csv): no clips, no package, and
    /// the source files are not read except for turns.
    #[arg(long)]
    pub no_clips: bool,

    /// The skeleton whose clips go into the Morphable Graphs output (a skeleton_id or a unique
    /// prefix; one package holds one skeleton). Default: the one with the most clips; the
    /// summary lists the others.
    #[arg(long, value_name = "ID")]
    pub skeleton: Option<String>,

    /// The frame rate the Stage-A clips (mg/) are written at, so that short steps still have
    /// the 20 frames DFKI's model builder needs; `native` keeps each take's own rate.
    #[arg(long, value_name = "FPS", default_value = "120", value_parser = parse_clip_fps)]
    pub clip_fps: ClipFps,

    /// The output folder (created if missing).
    #[arg(long, short, value_name = "OUT")]
    pub output: PathBuf,

    /// Exit with status 1 when some takes could not be exported (clips kept out of mg/ for
    /// DFKI's builder do not count).
    #[arg(long)]
    pub strict: bool,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// A `--clip-fps` value: a rate, or `None` for each take's own.
pub type ClipFps = Option<f64>;

/// Parses `--clip-fps`: a positive rate up to 1,000, or `native`.
pub fn parse_clip_fps(text: &str) -> Result<ClipFps, String> {
    if text == "native" {
        return Ok(None);
    }
    let fps: f64 = text.parse().map_err(|_| format!("'{text}' is neither a frame rate nor 'native'"))?;
    if !(fps > 0.0 && fps <= 1000.0) {
        return Err(format!("'{text}': give a rate above 0 and up to 1000 fps, or 'native'"));
    }
    Ok(Some(fps))
}

/// The source a `--source` value names.
pub fn source_ref(spec: &str) -> SourceRef {
    match spec {
        "segments" => SourceRef::in_table(SEGMENTS_TABLE, "*"),
        "labels" => SourceRef::in_table(LABELS_TABLE, "*"),
        other => SourceRef::parse(other),
    }
}

/// The library options a `graph` command line (or a pipeline's `[graph]`) means.
pub fn export_options(args: &GraphArgs) -> anyhow::Result<ExportOptions> {
    if let Some(x) = args.min_confidence {
        anyhow::ensure!((0.0..=1.0).contains(&x), "--min-confidence must be between 0 and 1, not {x}");
    }
    let node_map = match &args.node_map {
        Some(path) => NodeMap::load(path)?,
        None => NodeMap::builtin()?,
    };
    Ok(ExportOptions {
        source: source_ref(&args.source),
        graph: GraphOptions { min_confidence: args.min_confidence, min_frames: args.min_frames },
        node_map,
        morphable: !args.no_clips,
        skeleton: args.skeleton.clone(),
        clip_fps: args.clip_fps,
    })
}

/// The export's progress bar (files read), hidden with `quiet`.
pub fn progress(quiet: bool) -> indicatif::ProgressBar {
    super::progress_bar(quiet, 0, "graph [{bar:30}] {human_pos}/{human_len} files {elapsed_precise} (eta {eta})")
}

/// Runs `motionlake graph`.
pub fn run(args: GraphArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake).with_context(|| format!("opening lake {}", args.lake.display()))?;
    let options = export_options(&args)?;
    let bar = progress(args.quiet);
    let summary = exports::export(&lake, &options, &args.output, &bar)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
    }
    if !summary.package_problems.is_empty() {
        anyhow::bail!("the Morphable Graphs package breaks {} loader rule(s): {}", summary.package_problems.len(), summary.package_problems.join("; "));
    }
    Ok(if args.strict && summary.failures() > 0 { ExitCode::from(super::EXIT_BAD_INPUT) } else { ExitCode::SUCCESS })
}

/// The end-of-export summary.
pub fn print_summary(s: &ExportSummary) {
    let [read, filtered, skipped] = s.segments;
    println!("graph of {}: {} nodes, {} edges, {} clips ({read} segments read, {filtered} filtered out, {skipped} skipped)", s.source, s.nodes, s.edges, s.clips);
    if let Some(p) = &s.package {
        println!(
            "Morphable Graphs: {} clips cut, package with {} actions, {} nodes, {} transitions; worst spline fit {:.2e} (root, file units), {:.3}° (rotation)",
            s.clips_written, p.actions, p.nodes, p.transitions, p.worst_fit.root, p.worst_fit.rotation_deg
        );
        for (node, why) in &p.missing {
            println!("  left out of the package: {node} ({why})");
        }
        println!("  skeleton {} (one package, one skeleton)", s.skeleton);
        let mut others: Vec<&(String, usize, String)> = s.other_skeletons.iter().collect();
        others.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        for (id, clips, example) in others.iter().take(3) {
            let short: String = id.chars().take(8).collect();
            println!("  not in it: {clips} clip{} of skeleton {short} (e.g. {example}); --skeleton {short} exports those", if *clips == 1 { "" } else { "s" });
        }
        if others.len() > 3 {
            let rest: usize = others[3..].iter().map(|o| o.1).sum();
            println!("  not in it: {rest} clips of {} more skeletons (--json lists them)", others.len() - 3);
        }
        for f in &s.stage_a {
            let sections = if f.sections == 0 { "no sections".to_string() } else { format!("{} sections", f.sections) };
            let sections = format!("{sections} (lift-off inside {} of {} clips)", f.lift_offs[0], f.lift_offs[1]);
            println!("  mg/{}: {} clips, {}..{} frames (median {}), {sections}", f.folder, f.clips, f.frames[0], f.frames[2], f.frames[1]);
        }
        println!("  every mg/ folder passes DFKI's model builder's rules (checked before publishing)");
        if s.clips_unsectioned > 0 {
            println!("  {} clips that do not fit their primitive's sections, or whose primitive is too short, are in mg-unsectioned/ (problems.csv says why)", s.clips_unsectioned);
        }
        if s.clips_not_written > 0 {
            println!("  {} clips were not written to mg/ (fewer than 4 frames, or root motion DFKI's builder cannot see; problems.csv says which)", s.clips_not_written);
        }
        if !s.sections_omitted.is_empty() {
            println!("  no sections for {} (fewer than 3 in 4 of their clips have a lift-off inside)", s.sections_omitted.join(", "));
        }
    }
    if let Some(e) = &s.picture_error {
        println!("no graph.svg: {e}");
    }
    if let Some(p) = s.problems.iter().find(|p| p.stage != exports::STAGE_A) {
        println!("{} takes could not be exported (see problems.csv), e.g. {}: {}", s.failures(), p.path, p.message);
    }
    println!("wrote {}", s.out.display());
}
