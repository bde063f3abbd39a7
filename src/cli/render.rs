//! `motionlake render --lake DIR --sequence ID -o out.png`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::features::RenderOptions;
use motionlake::labels::plot;
use motionlake::labels::table::{read_source_named, SourceRef};
use motionlake::labels::vocab::{LabelMap, DEFAULT_MAP};
use motionlake::lake::read;

/// Draw a take's motion image as a PNG, with one coloured strip per label source under it
///
/// Frames run left to right, the H image rows top to bottom (hips first, feet last), red/green/blue
/// = x/y/z of each canonical joint. Under the image, each --labels source becomes a strip coloured
/// by the class of each primitive under --label-map (the map's `[colours]`, else the primitive's own
/// colour, the same everywhere), grey where unlabelled or unknown to the map, with the map's classes
/// as the legend. A walking take shows its steps as a repeating pattern in the leg rows.
///
/// The take is named by its sequence_id, or by any unique part of its source path (and clip).
///
/// Examples:
///
///   motionlake render --lake out/lake --sequence 16_27 -o walk.png
///
///   motionlake render --lake out/lake --sequence 'RobotExpressive.glb Walking' --labels auto:contact-v2 -o robot.png
///
///   motionlake render --lake out/lake --sequence 16_27 --labels auto:contact-v2 \
///       --labels segments:3c3b23a72a76925c -o predicted.png
///
///   motionlake render --lake out/lake --sequence 16_27 --labels import:gt.csv --label-map my-map.toml -o mine.png
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct RenderArgs {
    /// The lake to read: a lake directory, or a Delta lake (see --as-of).
    #[arg(long, value_name = "DIR|URL")]
    pub lake: PathBuf,

    #[allow(missing_docs)]
    #[command(flatten)]
    pub as_of: super::AsOfArg,

    /// sequence_id, or a unique part of "source_path clip".
    #[arg(long, value_name = "ID")]
    pub sequence: String,

    /// Where to write the PNG.
    #[arg(short, long, value_name = "FILE")]
    pub output: PathBuf,

    /// Label sources to draw as strips, in order (e.g. auto:contact-v2, import:gt.csv, or a
    /// model's predictions as segments:<model id>); repeatable.
    #[arg(long, value_name = "SOURCE")]
    pub labels: Vec<String>,

    /// Label map whose classes colour the strips: a built-in name (walk-3, walk-7, mixed-3,
    /// mixed-5, mixed-6, mixed-10) or a TOML file (which may define primitives and colours of its
    /// own). Default: the ten primitives of thesis Table 4.1.
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Horizontal pixels per frame.
    #[arg(long, value_name = "PX", default_value_t = 1)]
    pub px_per_frame: usize,
}

pub fn run(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let lake = super::open_for_reading(&args.lake, &args.as_of)?;
    let sequences = read::sequences(&lake)?;
    let take = super::labels::find_take(&sequences, &args.sequence)?;
    let image = read::motion_image(&lake, &take.sequence_id)?
        .with_context(|| format!("{} has no motion image (see sequences.mapping_notes)", take.display_name()))?;
    let map = LabelMap::load(&args.label_map)?;
    let mut sources = Vec::new();
    for source in &args.labels {
        let (source_ref, mut segments) = read_source_named(&lake, &SourceRef::parse(source))?;
        sources.push((source_ref.to_string(), segments.remove(&take.sequence_id).unwrap_or_default()));
    }
    let options = RenderOptions { px_per_frame: args.px_per_frame.max(1), ..RenderOptions::default() };
    plot::label_picture(&image, &sources, &map, &options)?.write_png(&args.output).with_context(|| format!("writing {}", args.output.display()))?;
    println!("{} ({}, {} frames × {} rows)", args.output.display(), take.display_name(), image.frames, image.height);
    Ok(ExitCode::SUCCESS)
}
