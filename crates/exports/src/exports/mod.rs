//! Exports: segmented takes out to motion-synthesis tools (`motionlake graph`).
//!
//! Purpose: Motion-Graphs++ builders need semantically segmented primitives with their
//! transitions (thesis §1.1.1, §1.2.2). This stage turns one segment source (a model's
//! `segments`, or any `labels` source) into a motion graph and writes it for the tools that
//! consume one.
//!
//! Input: a lake with `sequences`, `joint_maps`, a segment source, and the source files the lake
//! was indexed from (clips keep the source hierarchy, so they are cut from the files).
//! Output, into OUT:
//! - `graph.json`, and the lake tables `graph_nodes`, `graph_edges`, `graph_clips`;
//! - `segments.csv`: a fairmotion-style segment list (`file,frame_start,frame_end,label,confidence`);
//! - `graph.svg`: the graph drawn;
//! - `mg/<action>_<primitive>/<clip>.bvh` with `<clip>_sections.json`: stage A of DFKI
//!   Morphable Graphs (the input of its statistical model builder);
//! - `motion_graph/` and `motion_graph.zip`: a Morphable Graphs package its loader opens;
//! - `problems.csv`: takes that could not be exported (path, stage, message).
//!
//! Everything is written into a staging folder inside OUT and renamed into place at the end, so
//! a crash leaves the previous export whole.
//!
//! - [`node_map`]: primitive → node (TOML). [`graph`]: nodes, edges, clips and their tables.
//! - [`takes`]: source files decoded again, foot contacts, sections.
//! - [`bvh_write`]: BVH text from a skeleton and a frame range. [`spline`]: clamped cubic
//!   B-splines. [`morphable`]: the package and its validator. [`picture`]: the SVG.
//!
//! # Example
//!
//! ```no_run
//! use motionlake_exports::exports::{self, ExportOptions};
//! # fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! let lake = motionlake_lake::lake::Lake::open(std::path::Path::new("lake"))?;
//! let options = ExportOptions::new(motionlake_labels::labels::table::SourceRef::labels("auto:contact-v2"))?;
//! let summary = exports::export(&lake, &options, std::path::Path::new("out/graph"), &indicatif::ProgressBar::hidden())?;
//! println!("{} nodes, {} clips", summary.nodes, summary.clips);
//! # Ok(()) }
//! ```

pub mod builder;
pub mod bvh_write;
pub mod clips;
pub mod config;
pub mod glb;
pub mod graph;
pub mod morphable;
pub mod node_map;
pub mod picture;
pub mod report;
pub mod spline;
pub mod takes;

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::Serialize;

use crate::labels::table::{self, LabelRow, SourceRef};
use crate::labels::LabelError;
use crate::lake::read::{self, SequenceInfo};
use crate::lake::{Lake, LakeError};
use graph::{GraphOptions, MotionGraph};
use morphable::{NodeModel, PackageSummary};
use node_map::{NodeMap, NodeName};
use takes::Problem;

/// Why an export failed as a whole (single takes fail as [`takes::Problem`] rows instead).
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// Bad arguments, a bad node map, or data that gives no graph.
    #[error("{0}")]
    Invalid(String),
    /// A file or folder could not be read or written.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// Where.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The lake could not be read or written.
    #[error(transparent)]
    Lake(#[from] LakeError),
    /// The segment source could not be read.
    #[error(transparent)]
    Label(#[from] LabelError),
}

pub(crate) fn io_err<'a>(op: &'static str, path: &'a Path) -> impl Fn(std::io::Error) -> ExportError + 'a {
    move |source| ExportError::Io { op, path: path.to_path_buf(), source }
}

/// What to export and how.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// The segment source.
    pub source: SourceRef,
    /// Segment filters.
    pub graph: GraphOptions,
    /// Primitive → node.
    pub node_map: NodeMap,
    /// Write the Morphable Graphs stage-A clips and package (needs the source files).
    pub morphable: bool,
    /// The skeleton (a `skeleton_id` or a unique prefix of one) whose clips go into the
    /// Morphable Graphs output; `None`: the one with the most clips.
    pub skeleton: Option<String>,
    /// The frame rate Stage-A clips are written at (so short steps have the frames DFKI's
    /// builder needs); `None` keeps each take's own rate.
    pub clip_fps: Option<f64>,
}

impl ExportOptions {
    /// Defaults: the built-in node map, no filters, the Morphable Graphs output on, Stage-A
    /// clips at [`builder::DEFAULT_CLIP_FPS`].
    pub fn new(source: SourceRef) -> Result<ExportOptions, ExportError> {
        Ok(ExportOptions {
            source,
            graph: GraphOptions::default(),
            node_map: NodeMap::builtin()?,
            morphable: true,
            skeleton: None,
            clip_fps: Some(builder::DEFAULT_CLIP_FPS),
        })
    }
}

/// The `stage` of problem rows for clips kept out of `mg/` on purpose (set aside in
/// `mg-unsectioned/`, or not written) so that DFKI's builder takes every folder: these are not
/// takes that failed, and `--strict` does not count them.
pub const STAGE_A: &str = "stage-a";

/// One Stage-A primitive folder as written (`OUT/mg/<action>_<primitive>/`).
#[derive(Debug, Clone, Serialize)]
pub struct StageAFolder {
    /// The folder name.
    pub folder: String,
    /// Clips in it.
    pub clips: usize,
    /// Fewest, median and most frames of its clips.
    pub frames: [usize; 3],
    /// Sections per clip (0: no sections files, the builder warps whole clips).
    pub sections: usize,
    /// Of the primitive's clips cut (`clips` and those set aside), how many have a lift-off inside.
    pub lift_offs: [usize; 2],
}

/// What an export did.
#[derive(Debug, Clone, Serialize)]
pub struct ExportSummary {
    /// The source used (full name).
    pub source: String,
    /// The output folder.
    pub out: PathBuf,
    /// Graph nodes.
    pub nodes: usize,
    /// Graph edges.
    pub edges: usize,
    /// Graph clips.
    pub clips: usize,
    /// Segments read, filtered and skipped.
    pub segments: [usize; 3],
    /// Stage-A clip files written.
    pub clips_written: usize,
    /// The skeleton of the Morphable Graphs output (one package holds one skeleton).
    pub skeleton: String,
    /// Clips left out of the Morphable Graphs output because their take has another skeleton.
    pub clips_other_skeleton: usize,
    /// The other skeletons with clips: (skeleton_id, clips, an example source file), for
    /// `--skeleton` to export them.
    pub other_skeletons: Vec<(String, usize, String)>,
    /// Nodes whose clips got no `_sections.json` (fewer than 3 in 4 of their clips have a
    /// lift-off inside): the builder warps their clips whole.
    pub sections_omitted: Vec<String>,
    /// Clips moved to `mg-unsectioned/` because their sections differ from the rest of their
    /// primitive's, or their primitive is too short for the builder.
    pub clips_unsectioned: usize,
    /// Clips not written to Stage A at all: fewer than [`builder::MIN_CLIP_FRAMES`] frames, or
    /// root motion below a static ROOT that cannot be folded (problem rows say which).
    pub clips_not_written: usize,
    /// The Stage-A folders left for DFKI's builder, each checked by [`builder::validate_folder`].
    pub stage_a: Vec<StageAFolder>,
    /// The package, when written.
    pub package: Option<PackageSummary>,
    /// Rule breaches the validator found in the written package (empty when it is valid).
    pub package_problems: Vec<String>,
    /// Takes that could not be exported, and Stage-A clips kept out of `mg/` (stage
    /// [`STAGE_A`]).
    pub problems: Vec<Problem>,
    /// Why the picture is missing, if it is.
    pub picture_error: Option<String>,
}

impl ExportSummary {
    /// Problem rows of takes or clips that failed (not the Stage-A clips kept out on purpose).
    pub fn failures(&self) -> usize {
        self.problems.iter().filter(|p| p.stage != STAGE_A).count()
    }
}

/// Groups takes by source file, so each file is decoded once.
fn by_file<'a>(ids: impl Iterator<Item = &'a String>, infos: &'a BTreeMap<String, SequenceInfo>) -> Vec<Vec<&'a SequenceInfo>> {
    let mut files: BTreeMap<&str, Vec<&SequenceInfo>> = BTreeMap::new();
    for id in ids {
        if let Some(info) = infos.get(id) {
            files.entry(info.source_path.as_str()).or_default().push(info);
        }
    }
    files.into_values().collect()
}

/// The clip's node as a [`NodeName`] (the graph only holds parsed names).
fn node_name(node: &str) -> Result<NodeName, ExportError> {
    NodeName::parse(node).map_err(ExportError::Invalid)
}

/// Runs the export into `out` (created if missing). See the module doc for what is written.
pub fn export(live: &Lake, options: &ExportOptions, out: &Path, progress: &ProgressBar) -> Result<ExportSummary, ExportError> {
    // Every table is read from one published version, whatever writers publish meanwhile.
    let pinned = live.pinned()?;
    let lake = &pinned;
    let (source, mut rows) = table::read_source_rows(lake, &options.source)?;
    let infos = read::sequences_by_id(lake)?;
    let mut problems = Vec::new();
    rows.retain(|id, _| {
        let known = infos.get(id).is_some_and(|i| i.ok);
        if !known {
            problems.push(Problem { path: id.clone(), stage: "graph".into(), message: "the take is not an indexed, decoded take of this lake".into() });
        }
        known
    });
    let sources = takes::SourceIndex::read(lake)?;
    let joint_maps = &sources.joint_maps;
    let stems: HashMap<String, String> = infos.iter().map(|(id, i)| (id.clone(), graph::clip_stem(&i.source_path, &i.clip))).collect();

    // Turn segments need their swinging foot before nodes can be assigned.
    let turn_takes: HashSet<&String> =
        rows.iter().filter(|(_, r)| r.iter().any(|r| options.node_map.needs_side(&r.primitive))).map(|(id, _)| id).collect();
    let sides = Mutex::new(HashMap::new());
    let side_problems = Mutex::new(Vec::new());
    by_file(turn_takes.into_iter(), &infos).par_iter().for_each(|file| match takes::load_file(file, &sources) {
        Ok(loaded) => {
            for (id, t) in loaded {
                for r in rows.get(&id).into_iter().flatten().filter(|r| options.node_map.needs_side(&r.primitive)) {
                    if let Some(side) = takes::swinging_foot(t.contact.as_ref(), r.start_frame, r.end_frame) {
                        if let Ok(mut s) = sides.lock() {
                            s.insert((id.clone(), r.start_frame), side);
                        }
                    }
                }
            }
        }
        Err(p) => {
            if let Ok(mut v) = side_problems.lock() {
                v.push(p);
            }
        }
    });
    let sides = sides.into_inner().unwrap_or_default();
    let speeds = if options.node_map.speed_split.is_some() { segment_speeds(lake, &rows, &infos, joint_maps)? } else { HashMap::new() };
    let graph = graph::build(&source.to_string(), &rows, &options.node_map, &stems, &sides, &speeds, &options.graph)?;

    std::fs::create_dir_all(out).map_err(io_err("creating the output folder", out))?;
    // Two exports into one folder take turns; the second replaces the first's files whole.
    let lock_path = out.join(OUT_LOCK);
    let out_lock = crate::lake::open_lock_file(&lock_path).map_err(io_err("opening", &lock_path))?;
    if crate::lake::flock(&out_lock, libc::LOCK_EX | libc::LOCK_NB).is_err() {
        eprintln!("motionlake: waiting for {}, written by another export", out.display());
        crate::lake::flock(&out_lock, libc::LOCK_EX).map_err(io_err("locking", &lock_path))?;
    }
    // A killed run leaves its staging folder behind; nothing in it was ever published.
    for entry in std::fs::read_dir(out).map_err(io_err("listing", out))?.flatten() {
        if entry.file_name().to_string_lossy().starts_with(STAGING_PREFIX) {
            std::fs::remove_dir_all(entry.path()).map_err(io_err("removing", &entry.path()))?;
        }
    }
    let staging = out.join(format!("{STAGING_PREFIX}{}", crate::lake::clock::new_run_id()));
    std::fs::create_dir_all(&staging).map_err(io_err("creating", &staging))?;
    let result = write_staged(options, &graph, &rows, &infos, &sources, &staging, progress);
    let mut summary = match result {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    summary.source = source.to_string();
    summary.out = out.to_path_buf();
    let mut side_problems = side_problems.into_inner().unwrap_or_default();
    problems.append(&mut side_problems);
    problems.append(&mut summary.problems);
    problems.sort();
    problems.dedup();
    std::fs::write(staging.join("problems.csv"), takes::problems_csv(&problems)).map_err(io_err("writing", &staging.join("problems.csv")))?;
    summary.problems = problems;
    swap_into_place(&staging, out)?;
    // Let go of the pinned version first, so this publication may collect it.
    drop(pinned);
    publish_tables(live, &graph)?;
    drop(out_lock);
    Ok(summary)
}

/// The pelvis speed of every segment, start to end, in leg lengths per second (the node map's
/// speed split), from the lake's world positions. Takes without a joint map or leg length have none.
fn segment_speeds(
    lake: &Lake,
    rows: &BTreeMap<String, Vec<LabelRow>>,
    infos: &BTreeMap<String, SequenceInfo>,
    joint_maps: &HashMap<String, [usize; crate::features::CANONICAL_COUNT]>,
) -> Result<HashMap<(String, usize), f64>, ExportError> {
    let wanted: HashSet<String> = rows.keys().filter(|id| joint_maps.contains_key(*id)).cloned().collect();
    let positions = read::positions(lake, Some(&wanted))?;
    let mut out = HashMap::new();
    for (id, segments) in rows {
        let (Some(p), Some(map), Some(info)) = (positions.get(id), joint_maps.get(id), infos.get(id)) else { continue };
        let (Some(leg), true) = (info.leg_length, info.fps > 0.0) else { continue };
        let hips = map[0] * 3;
        for r in segments {
            let last = r.end_frame.min(p.frame_count()).saturating_sub(1);
            if last <= r.start_frame || hips + 3 > p.frame(last).len() {
                continue;
            }
            let (a, b) = (&p.frame(r.start_frame)[hips..hips + 3], &p.frame(last)[hips..hips + 3]);
            let distance = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>().sqrt();
            out.insert((id.clone(), r.start_frame), distance / ((last - r.start_frame) as f64 / info.fps) / leg);
        }
    }
    Ok(out)
}

/// Name prefix of the folder an export writes into before it renames the results into place.
const STAGING_PREFIX: &str = ".motionlake-staging-";
/// The file an export holds an exclusive `flock` on while it writes its output folder.
const OUT_LOCK: &str = ".motionlake-lock";

/// Publishes the three graph tables as one snapshot.
fn publish_tables(lake: &Lake, graph: &MotionGraph) -> Result<(), ExportError> {
    let run_id = lake.fresh_run_id();
    let snapshot = lake.begin_snapshot(&run_id, &["graph_nodes", "graph_edges", "graph_clips"])?;
    for (schema, batch) in graph::batches(graph)? {
        let mut w = snapshot.writer(&schema, "0");
        w.write(&batch)?;
        w.finish()?;
    }
    snapshot.publish()?;
    Ok(())
}

/// Moves every entry of `staging` over the same name in `out`, then removes `staging`. Each
/// entry is replaced by two renames (old aside, new in), so a crash leaves either version whole.
fn swap_into_place(staging: &Path, out: &Path) -> Result<(), ExportError> {
    let entries: Vec<_> = std::fs::read_dir(staging).map_err(io_err("listing", staging))?.flatten().map(|e| e.file_name()).collect();
    for name in entries {
        let (new, dest) = (staging.join(&name), out.join(&name));
        let old = staging.join(format!(".old-{}", name.to_string_lossy()));
        let had_old = std::fs::symlink_metadata(&dest).is_ok();
        if had_old {
            std::fs::rename(&dest, &old).map_err(io_err("moving aside", &dest))?;
        }
        std::fs::rename(&new, &dest).map_err(io_err("publishing", &dest))?;
        if had_old {
            let removed = if old.is_dir() { std::fs::remove_dir_all(&old) } else { std::fs::remove_file(&old) };
            removed.map_err(io_err("removing", &old))?;
        }
    }
    std::fs::remove_dir_all(staging).map_err(io_err("removing", staging))
}

/// The clips of a node in the order they are tried as its representative: closest to the
/// node's median length first, then the most confident, then the earliest.
fn representative_order<'a>(clips: &[&'a graph::Clip]) -> Vec<&'a graph::Clip> {
    let mut lengths: Vec<usize> = clips.iter().map(|c| c.frames()).collect();
    lengths.sort_unstable();
    let median = lengths.get(lengths.len() / 2).copied().unwrap_or(0) as i64;
    let mut order: Vec<&graph::Clip> = clips.to_vec();
    order.sort_by(|a, b| {
        ((a.frames() as i64 - median).abs())
            .cmp(&(b.frames() as i64 - median).abs())
            .then(b.confidence.unwrap_or(0.0).total_cmp(&a.confidence.unwrap_or(0.0)))
            .then((&a.sequence_id, a.start_frame).cmp(&(&b.sequence_id, b.start_frame)))
    });
    order
}

/// How many representative candidates per node are fitted while streaming (so a take that
/// fails to load still leaves the node a model).
const CANDIDATES: usize = 3;

/// Share of a primitive's clips that must agree on their sections for the folder to get them.
const SECTION_QUORUM: f64 = 0.75;

fn write_staged(
    options: &ExportOptions,
    graph: &MotionGraph,
    rows: &BTreeMap<String, Vec<LabelRow>>,
    infos: &BTreeMap<String, SequenceInfo>,
    sources: &takes::SourceIndex,
    staging: &Path,
    progress: &ProgressBar,
) -> Result<ExportSummary, ExportError> {
    let write = |name: &str, text: &str| std::fs::write(staging.join(name), text).map_err(io_err("writing", &staging.join(name)));
    write("graph.json", &graph::to_json(graph)?)?;
    let files: HashMap<String, String> = infos
        .iter()
        .map(|(id, i)| (id.clone(), if i.clip.is_empty() { i.source_path.clone() } else { format!("{}#{}", i.source_path, i.clip) }))
        .collect();
    write("segments.csv", &graph::segment_list(rows, &files))?;
    let picture_error = match picture::graph_svg(graph) {
        Ok(svg) => {
            write("graph.svg", &svg)?;
            None
        }
        Err(e) => Some(e.to_string()),
    };
    let mut summary = ExportSummary {
        source: String::new(),
        out: PathBuf::new(),
        nodes: graph.nodes.len(),
        edges: graph.edges.len(),
        clips: graph.clips.len(),
        segments: [graph.segments_read, graph.segments_filtered, graph.segments_skipped],
        clips_written: 0,
        skeleton: String::new(),
        clips_other_skeleton: 0,
        other_skeletons: Vec::new(),
        sections_omitted: Vec::new(),
        clips_unsectioned: 0,
        clips_not_written: 0,
        stage_a: Vec::new(),
        package: None,
        package_problems: Vec::new(),
        problems: Vec::new(),
        picture_error,
    };
    if !options.morphable {
        return Ok(summary);
    }

    // One package holds one skeleton: the one asked for, or the one with the most clips.
    let mut per_rig: BTreeMap<&str, (usize, &str)> = BTreeMap::new();
    for c in &graph.clips {
        let info = &infos[&c.sequence_id];
        per_rig.entry(info.skeleton_id.as_str()).or_insert((0, info.source_path.as_str())).0 += 1;
    }
    let rig = match &options.skeleton {
        Some(prefix) => {
            let matches: Vec<&&str> = per_rig.keys().filter(|k| k.starts_with(prefix.as_str())).collect();
            let [only] = matches.as_slice() else {
                return Err(ExportError::Invalid(format!(
                    "{} skeleton with clips matches '{prefix}' (skeletons: {})",
                    if matches.is_empty() { "no" } else { "more than one" },
                    per_rig.iter().map(|(k, (n, p))| format!("{k} ({n} clips, e.g. {p})")).collect::<Vec<_>>().join(", ")
                )));
            };
            only.to_string()
        }
        None => per_rig.iter().max_by(|a, b| a.1 .0.cmp(&b.1 .0).then(b.0.cmp(a.0))).map(|(r, _)| r.to_string()).unwrap_or_default(),
    };
    summary.other_skeletons = per_rig.iter().filter(|(k, _)| **k != rig).map(|(k, (n, p))| (k.to_string(), *n, p.to_string())).collect();
    summary.skeleton = rig.clone();
    let clips: Vec<&graph::Clip> = graph.clips.iter().filter(|c| infos[&c.sequence_id].skeleton_id == rig).collect();
    summary.clips_other_skeleton = graph.clips.len() - clips.len();
    let mut by_node: BTreeMap<&str, Vec<&graph::Clip>> = BTreeMap::new();
    for c in &clips {
        by_node.entry(c.node.as_str()).or_default().push(c);
    }
    let mut candidates: HashMap<(&str, usize), (usize, NodeName)> = HashMap::new();
    for (node, members) in &by_node {
        for (rank, c) in representative_order(members).into_iter().take(CANDIDATES).enumerate() {
            candidates.insert((c.sequence_id.as_str(), c.start_frame), (rank, node_name(node)?));
        }
    }
    let mut clips_by_take: HashMap<&str, Vec<&graph::Clip>> = HashMap::new();
    for c in &clips {
        clips_by_take.entry(c.sequence_id.as_str()).or_default().push(c);
    }
    let mg = staging.join("mg");
    for node in by_node.keys() {
        let n = node_name(node)?;
        let dir = mg.join(format!("{}_{}", n.action, n.primitive));
        std::fs::create_dir_all(&dir).map_err(io_err("creating", &dir))?;
    }

    struct Streamed {
        /// Node, clip, the swing foot's lift-off (in clip frames), clip frames.
        sections: Vec<(String, String, Option<usize>, usize)>,
        not_written: usize,
        models: Vec<(usize, NodeModel)>,
        skeleton: Option<serde_json::Value>,
        written: usize,
        problems: Vec<Problem>,
    }
    let ids: Vec<String> = clips_by_take.keys().map(|s| s.to_string()).collect();
    let files = by_file(ids.iter(), infos);
    progress.set_length(files.len() as u64);
    let results: Vec<Result<Streamed, Problem>> = files
        .par_iter()
        .map(|file| {
            let loaded = takes::load_file(file, sources);
            progress.inc(1);
            let loaded = loaded?;
            let mut s = Streamed { sections: Vec::new(), not_written: 0, models: Vec::new(), skeleton: None, written: 0, problems: Vec::new() };
            for (id, t) in &loaded {
                let problem = |stage: &str, message: String| Problem { path: infos[id].source_path.clone(), stage: stage.into(), message };
                if s.skeleton.is_none() {
                    let (skeleton, motion) = (&t.take.skeleton, &t.take.motion);
                    let channels: Vec<_> = (0..skeleton.len()).map(|j| bvh_write::channels_for(skeleton, motion, j)).collect();
                    let offsets: Vec<_> = (0..skeleton.len()).map(|j| bvh_write::offset_for(skeleton, motion, j).unwrap_or(skeleton.joints[j].offset)).collect();
                    let frame_time = if motion.fps > 0.0 { 1.0 / motion.fps } else { 0.0 };
                    s.skeleton = Some(morphable::skeleton_json(skeleton, &channels, &offsets, frame_time));
                }
                // Stage A roots each clip where the root motion is and writes it at the clip rate.
                let rooted = builder::root_at_moving_joint(&t.take.skeleton, &t.take.motion);
                let (skeleton, motion) = rooted.as_ref().map_or((&t.take.skeleton, &t.take.motion), |(s, m)| (s, m));
                let fps = options.clip_fps.unwrap_or(motion.fps);
                let static_root = builder::motion_below_static_root(skeleton, motion);
                for c in clips_by_take.get(id.as_str()).into_iter().flatten() {
                    let Ok(n) = node_name(&c.node) else { continue };
                    if let Some((rank, name)) = candidates.get(&(id.as_str(), c.start_frame)) {
                        let sections = takes::contact_sections(t.contact.as_ref(), c.start_frame, c.end_frame);
                        let annotations = sections.iter().map(|(k, r)| (k.clone(), (r[0] + r[1]) / 2)).collect();
                        match morphable::node_model(name, &c.clip_name, &t.take, c.start_frame..c.end_frame, annotations) {
                            Ok(m) => s.models.push((*rank, m)),
                            Err(e) => s.problems.push(problem("model", e.to_string())),
                        }
                    }
                    if let Some(child) = &static_root {
                        s.not_written += 1;
                        s.problems.push(problem(STAGE_A, format!("{}: the ROOT never moves while {child} does, and cannot be folded into it (several children or a non-uniform scale): not written to mg/", c.clip_name)));
                        continue;
                    }
                    if c.frames() < builder::MIN_CLIP_FRAMES {
                        s.not_written += 1;
                        s.problems.push(problem(STAGE_A, format!("{}: {} frames, fewer than the {} a clip needs; not written to mg/", c.clip_name, c.frames(), builder::MIN_CLIP_FRAMES)));
                        continue;
                    }
                    let Some(clip) = builder::resample(motion, c.start_frame..c.end_frame, fps) else {
                        s.problems.push(problem("clip", format!("{}: cannot resample {} frames at {} fps to {fps} fps", c.clip_name, c.frames(), motion.fps)));
                        continue;
                    };
                    let frames = clip.frame_count();
                    let text = match bvh_write::write_bvh(skeleton, &clip, 0..frames) {
                        Ok(text) => text,
                        Err(e) => {
                            s.problems.push(problem("clip", format!("{}: {e}", c.clip_name)));
                            continue;
                        }
                    };
                    let path = mg.join(format!("{}_{}", n.action, n.primitive)).join(format!("{}.bvh", c.clip_name));
                    if let Err(e) = std::fs::write(&path, text) {
                        s.problems.push(problem("clip", format!("writing {}: {e}", path.display())));
                        continue;
                    }
                    s.written += 1;
                    let ratio = fps / motion.fps;
                    let lift = builder::lift_off(t.contact.as_ref(), c.start_frame, c.end_frame)
                        .map(|f| builder::resampled_frame(f, ratio))
                        .filter(|&f| f >= builder::MIN_SECTION_FRAMES && frames >= f + builder::MIN_SECTION_FRAMES);
                    s.sections.push((c.node.clone(), c.clip_name.clone(), lift, frames));
                }
            }
            Ok(s)
        })
        .collect();
    progress.finish_and_clear();

    let mut skeleton = None;
    let mut best: BTreeMap<String, (usize, NodeModel)> = BTreeMap::new();
    let mut sections: BTreeMap<String, Vec<(String, Option<usize>, usize)>> = BTreeMap::new();
    for r in results {
        match r {
            Ok(s) => {
                summary.clips_written += s.written;
                skeleton = skeleton.or(s.skeleton);
                for (rank, m) in s.models {
                    let key = m.node.to_string();
                    if best.get(&key).is_none_or(|(r, _)| rank < *r) {
                        best.insert(key, (rank, m));
                    }
                }
                for (node, clip, lift, frames) in s.sections {
                    sections.entry(node).or_default().push((clip, lift, frames));
                }
                summary.clips_not_written += s.not_written;
                summary.problems.extend(s.problems);
            }
            Err(p) => summary.problems.push(p),
        }
    }
    // DFKI's builder needs the same sections on every clip of a primitive: where most clips
    // (SECTION_QUORUM) have a lift-off inside, they are cut there and the others
    // move to mg-unsectioned/; otherwise the folder has no sections (whole clips are warped).
    let mut stage_a = Vec::new();
    for (node, clips) in &sections {
        let n = node_name(node)?;
        let folder = format!("{}_{}", n.action, n.primitive);
        let aside = staging.join("mg-unsectioned").join(&folder);
        let move_aside = |clip: &str, why: String, summary: &mut ExportSummary| -> Result<(), ExportError> {
            std::fs::create_dir_all(&aside).map_err(io_err("creating", &aside))?;
            let from = mg.join(&folder).join(format!("{clip}.bvh"));
            std::fs::rename(&from, aside.join(format!("{clip}.bvh"))).map_err(io_err("moving", &from))?;
            summary.clips_unsectioned += 1;
            summary.problems.push(Problem { path: format!("mg/{folder}/{clip}.bvh"), stage: STAGE_A.into(), message: why });
            Ok(())
        };
        let with_lift = clips.iter().filter(|c| c.1.is_some()).count();
        let sectioned = with_lift > 0 && with_lift as f64 >= SECTION_QUORUM * clips.len() as f64;
        let mut kept: Vec<(&str, usize)> = Vec::new();
        for (clip, lift, frames) in clips {
            match (sectioned, lift) {
                (true, Some(at)) => {
                    let path = mg.join(&folder).join(format!("{clip}_sections.json"));
                    std::fs::write(&path, builder::lift_off_sections(*at, *frames).to_string()).map_err(io_err("writing", &path))?;
                    kept.push((clip.as_str(), *frames));
                }
                (true, None) => move_aside(clip, format!("the swing foot does not lift off inside the clip, where {with_lift} of {} clips of {node} are cut", clips.len()), &mut summary)?,
                (false, _) => kept.push((clip.as_str(), *frames)),
            }
        }
        if !sectioned {
            summary.sections_omitted.push(node.clone());
        }
        // The builder's reference clip (the one nearest the mean length, whichever it turns
        // out to be) needs MIN_REFERENCE_FRAMES: shorter clips go aside.
        let mut long = Vec::with_capacity(kept.len());
        for (clip, frames) in kept {
            if frames >= builder::MIN_REFERENCE_FRAMES {
                long.push((clip, frames));
                continue;
            }
            let why = format!(
                "{frames} frames at {}: DFKI's builder needs {} in whichever clip of {node} it takes as reference (raise --clip-fps)",
                options.clip_fps.map_or("the take's own rate".to_string(), |f| format!("{f} fps")),
                builder::MIN_REFERENCE_FRAMES
            );
            move_aside(clip, why, &mut summary)?;
            let sections_file = mg.join(&folder).join(format!("{clip}_sections.json"));
            if sections_file.exists() {
                std::fs::rename(&sections_file, aside.join(format!("{clip}_sections.json"))).map_err(io_err("moving", &sections_file))?;
            }
        }
        let kept = long;
        if kept.is_empty() {
            let dir = mg.join(&folder);
            std::fs::remove_dir_all(&dir).map_err(io_err("removing", &dir))?;
            continue;
        }
        let mut lengths: Vec<usize> = kept.iter().map(|k| k.1).collect();
        lengths.sort_unstable();
        stage_a.push(StageAFolder {
            folder: folder.clone(),
            clips: kept.len(),
            frames: [lengths[0], lengths[lengths.len() / 2], lengths[lengths.len() - 1]],
            sections: if sectioned { 2 } else { 0 },
            lift_offs: [with_lift, clips.len()],
        });
    }
    // Folders whose every clip failed to load or write hold nothing for the builder.
    for node in by_node.keys() {
        let n = node_name(node)?;
        let dir = mg.join(format!("{}_{}", n.action, n.primitive));
        if std::fs::read_dir(&dir).map(|mut d| d.next().is_none()).unwrap_or(false) {
            std::fs::remove_dir_all(&dir).map_err(io_err("removing", &dir))?;
        }
    }
    summary.stage_a = stage_a;
    // Nothing is published that DFKI's builder would refuse or misread.
    let breaches: Vec<String> = builder::validate_stage_a(&mg).map_err(io_err("checking", &mg))?.into_iter().flat_map(|(_, b)| b).collect();
    if !breaches.is_empty() {
        return Err(ExportError::Invalid(format!(
            "the Stage-A clips break DFKI's model builder's rules, so nothing was published ({} breaches):\n  {}",
            breaches.len(),
            breaches.join("\n  ")
        )));
    }
    let models: BTreeMap<String, NodeModel> = best.into_iter().map(|(k, (_, m))| (k, m)).collect();
    let Some(skeleton) = skeleton else {
        summary.problems.push(Problem { path: String::new(), stage: "model".into(), message: "no take could be read: no Morphable Graphs package".into() });
        return Ok(summary);
    };
    let package_dir = staging.join("motion_graph");
    let package = morphable::write_package(&package_dir, graph, &skeleton, &models)?;
    let zip = staging.join("motion_graph.zip");
    morphable::zip_dir(&package_dir, &zip)?;
    summary.package_problems = morphable::validate(&zip)?;
    summary.package = Some(package);
    Ok(summary)
}
