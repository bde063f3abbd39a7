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
//! use motionlake::exports::{self, ExportOptions};
//! # fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! let lake = motionlake::lake::Lake::open(std::path::Path::new("lake"))?;
//! let options = ExportOptions::new(motionlake::labels::table::SourceRef::labels("auto:contact-v1"))?;
//! let summary = exports::export(&lake, &options, std::path::Path::new("out/graph"), &indicatif::ProgressBar::hidden())?;
//! println!("{} nodes, {} clips", summary.nodes, summary.clips);
//! # Ok(()) }
//! ```

pub mod bvh_write;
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
}

impl ExportOptions {
    /// Defaults: the built-in node map, no filters, the Morphable Graphs output on.
    pub fn new(source: SourceRef) -> Result<ExportOptions, ExportError> {
        Ok(ExportOptions { source, graph: GraphOptions::default(), node_map: NodeMap::builtin()?, morphable: true, skeleton: None })
    }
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
    /// Nodes whose clips got no `_sections.json` (fewer than 3 in 4 of their clips share one
    /// set of sections).
    pub sections_omitted: Vec<String>,
    /// Clips moved to `mg-unsectioned/` because their sections differ from the rest of their
    /// primitive's.
    pub clips_unsectioned: usize,
    /// The package, when written.
    pub package: Option<PackageSummary>,
    /// Rule breaches the validator found in the written package (empty when it is valid).
    pub package_problems: Vec<String>,
    /// Takes that could not be exported.
    pub problems: Vec<Problem>,
    /// Why the picture is missing, if it is.
    pub picture_error: Option<String>,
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
pub fn export(lake: &Lake, options: &ExportOptions, out: &Path, progress: &ProgressBar) -> Result<ExportSummary, ExportError> {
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
    let joint_maps = crate::labels::contact::joint_maps(lake)?;
    let stems: HashMap<String, String> = infos.iter().map(|(id, i)| (id.clone(), graph::clip_stem(&i.source_path, &i.clip))).collect();

    // Turn segments need their swinging foot before nodes can be assigned.
    let turn_takes: HashSet<&String> =
        rows.iter().filter(|(_, r)| r.iter().any(|r| options.node_map.needs_side(&r.primitive))).map(|(id, _)| id).collect();
    let sides = Mutex::new(HashMap::new());
    let side_problems = Mutex::new(Vec::new());
    by_file(turn_takes.into_iter(), &infos).par_iter().for_each(|file| match takes::load_file(file, &joint_maps) {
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
    let graph = graph::build(&source.to_string(), &rows, &options.node_map, &stems, &sides, &options.graph)?;

    std::fs::create_dir_all(out).map_err(io_err("creating the output folder", out))?;
    // A killed run leaves its staging folder behind; nothing in it was ever published.
    for entry in std::fs::read_dir(out).map_err(io_err("listing", out))?.flatten() {
        if entry.file_name().to_string_lossy().starts_with(STAGING_PREFIX) {
            std::fs::remove_dir_all(entry.path()).map_err(io_err("removing", &entry.path()))?;
        }
    }
    let staging = out.join(format!("{STAGING_PREFIX}{}", crate::index::new_run_id()));
    std::fs::create_dir_all(&staging).map_err(io_err("creating", &staging))?;
    let result = write_staged(options, &graph, &rows, &infos, &joint_maps, &staging, progress);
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
    let mut csv = String::from("path,stage,message\n");
    for p in &problems {
        csv.push_str(&format!("{},{},{}\n", graph::csv_field(&p.path), p.stage, graph::csv_field(&p.message)));
    }
    std::fs::write(staging.join("problems.csv"), csv).map_err(io_err("writing", &staging.join("problems.csv")))?;
    summary.problems = problems;
    swap_into_place(&staging, out)?;
    publish_tables(lake, &graph)?;
    Ok(summary)
}

/// Name prefix of the folder an export writes into before it renames the results into place.
const STAGING_PREFIX: &str = ".motionlake-staging-";

/// Publishes the three graph tables as one snapshot.
fn publish_tables(lake: &Lake, graph: &MotionGraph) -> Result<(), ExportError> {
    let run_id = table::new_run_id(lake);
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

/// One section of a clip: its label and `[first, last]` frame.
type Section = (String, [usize; 2]);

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
    joint_maps: &HashMap<String, [usize; crate::features::CANONICAL_COUNT]>,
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
        sections: Vec<(String, String, Vec<Section>)>,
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
            let loaded = takes::load_file(file, joint_maps);
            progress.inc(1);
            let loaded = loaded?;
            let mut s = Streamed { sections: Vec::new(), models: Vec::new(), skeleton: None, written: 0, problems: Vec::new() };
            for (id, t) in &loaded {
                let problem = |stage: &str, message: String| Problem { path: infos[id].source_path.clone(), stage: stage.into(), message };
                if s.skeleton.is_none() {
                    let (skeleton, motion) = (&t.take.skeleton, &t.take.motion);
                    let channels: Vec<_> = (0..skeleton.len()).map(|j| bvh_write::channels_for(skeleton, motion, j)).collect();
                    let offsets: Vec<_> = (0..skeleton.len()).map(|j| bvh_write::offset_for(skeleton, motion, j).unwrap_or(skeleton.joints[j].offset)).collect();
                    let frame_time = if motion.fps > 0.0 { 1.0 / motion.fps } else { 0.0 };
                    s.skeleton = Some(morphable::skeleton_json(skeleton, &channels, &offsets, frame_time));
                }
                for c in clips_by_take.get(id.as_str()).into_iter().flatten() {
                    let Ok(n) = node_name(&c.node) else { continue };
                    let text = match bvh_write::write_bvh(&t.take.skeleton, &t.take.motion, c.start_frame..c.end_frame) {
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
                    let sections = takes::contact_sections(t.contact.as_ref(), c.start_frame, c.end_frame);
                    if let Some((rank, name)) = candidates.get(&(id.as_str(), c.start_frame)) {
                        let annotations = sections.iter().map(|(k, r)| (k.clone(), (r[0] + r[1]) / 2)).collect();
                        match morphable::node_model(name, &c.clip_name, &t.take, c.start_frame..c.end_frame, annotations) {
                            Ok(m) => s.models.push((*rank, m)),
                            Err(e) => s.problems.push(problem("model", e.to_string())),
                        }
                    }
                    s.sections.push((c.node.clone(), c.clip_name.clone(), sections));
                }
            }
            Ok(s)
        })
        .collect();
    progress.finish_and_clear();

    let mut skeleton = None;
    let mut best: BTreeMap<String, (usize, NodeModel)> = BTreeMap::new();
    let mut sections: BTreeMap<String, Vec<(String, Vec<Section>)>> = BTreeMap::new();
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
                for (node, clip, secs) in s.sections {
                    sections.entry(node).or_default().push((clip, secs));
                }
                summary.problems.extend(s.problems);
            }
            Err(p) => summary.problems.push(p),
        }
    }
    // Morphable Graphs' builder needs the same sections on every clip of a primitive. Where most
    // clips (SECTION_QUORUM) agree, the others move to mg-unsectioned/ rather than spoil the folder.
    for (node, clips) in &sections {
        let labels = |s: &Vec<Section>| s.iter().map(|(k, _)| k.clone()).collect::<Vec<_>>();
        let mut votes: BTreeMap<Vec<String>, usize> = BTreeMap::new();
        for (_, s) in clips {
            *votes.entry(labels(s)).or_default() += 1;
        }
        let (common, count) = votes.into_iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))).unwrap_or_default();
        if common.is_empty() || (count as f64) < SECTION_QUORUM * clips.len() as f64 {
            summary.sections_omitted.push(node.clone());
            continue;
        }
        let n = node_name(node)?;
        let folder = format!("{}_{}", n.action, n.primitive);
        for (clip, secs) in clips {
            if labels(secs) != common {
                let aside = staging.join("mg-unsectioned").join(&folder);
                std::fs::create_dir_all(&aside).map_err(io_err("creating", &aside))?;
                let from = mg.join(&folder).join(format!("{clip}.bvh"));
                std::fs::rename(&from, aside.join(format!("{clip}.bvh"))).map_err(io_err("moving", &from))?;
                summary.clips_unsectioned += 1;
                continue;
            }
            let body = serde_json::json!({ "semantic_annotation": secs.iter().map(|(k, r)| (k.clone(), serde_json::json!(r))).collect::<serde_json::Map<_, _>>() });
            let path = mg.join(&folder).join(format!("{clip}_sections.json"));
            std::fs::write(&path, body.to_string()).map_err(io_err("writing", &path))?;
        }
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
