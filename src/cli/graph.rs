//! `motionlake graph --lake DIR -o OUT`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::exports::config::GraphConfig;
use motionlake::exports::{self, ExportSummary};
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
///   motionlake graph --lake lake --source auto:contact-v2 --min-frames 8 -o out/graph
///
///   motionlake graph --lake lake --source segments:eb95 --min-confidence 0.6 -o out/graph
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct GraphArgs {
    /// The lake to read (and to publish the graph tables into).
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// What to export and how: the same settings as a pipeline's `[graph]`.
    #[command(flatten)]
    pub config: GraphConfig,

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

/// The export's progress bar (files read), hidden with `quiet`.
pub fn progress(quiet: bool) -> indicatif::ProgressBar {
    super::progress_bar(quiet, 0, "graph [{bar:30}] {human_pos}/{human_len} files {elapsed_precise} (eta {eta})")
}

/// Runs `motionlake graph`.
pub fn run(args: GraphArgs) -> anyhow::Result<ExitCode> {
    let lake = Lake::open(&args.lake).with_context(|| format!("opening lake {}", args.lake.display()))?;
    let options = args.config.options()?;
    let bar = progress(args.quiet);
    let summary = exports::export(&lake, &options, &args.config.output, &bar)?;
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
