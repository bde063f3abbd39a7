//! DFKI Morphable Graphs packages: exactly what its loader
//! (`morphablegraphs/motion_model/motion_state_graph_loader.py` with `utilities/zip_io.py`) reads.
//!
//! Layout of a package (a directory, and the same entries at the root of `<dir>.zip`, the only
//! form the loader opens):
//!
//! ```text
//! graph_definition.json   formatVersion "5.0", startNode, transitions, actionDefinitions
//! skeleton.json           anim_utils' skeleton: frame_time, animated_joints, a root node tree
//! elementary_action_models/elementary_action_<action>/meta_information.json
//! elementary_action_models/elementary_action_<action>/<action>_<primitive>_quaternion_mm.json
//! ```
//!
//! Each `_mm.json` is a "static" primitive: a clamped cubic B-spline through every frame of one
//! representative clip (root translation, then one w x y z quaternion per animated joint;
//! [`spline::interpolate`]), evaluated by the loader with scipy's `splev` at frames
//! `0..n_canonical_frames`. Interpolating rather than smoothing keeps the clip's foot contacts
//! and its mocap detail; a least-squares fit with one control point per two frames was measured
//! 3.5° off on the toes of a CMU walk at 120 fps. A node exists only through
//! its model file, so [`validate`] checks every rule whose breach the loader would punish by
//! raising or, worse, by silently dropping nodes.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::path::Path;

use serde_json::{json, Value};

use super::graph::MotionGraph;
use super::node_map::{NodeName, NodeType};
use super::spline::{self, BSpline};
use super::{io_err, ExportError};
use crate::motion::{Channel, Skeleton, Take};

/// The format version written: skeleton as `skeleton.json` (4.0 and above). The loader's 2.0 form
/// with `skeleton.bvh` is broken in current anim_utils, and below 2.0 a graph loads empty.
pub const FORMAT_VERSION: &str = "5.0";
/// The folder of the action models inside a package.
pub const ACTIONS_DIR: &str = "elementary_action_models";
/// Suffix of a model file after `<action>_<primitive>`.
pub const MODEL_SUFFIX: &str = "_quaternion_mm.json";

/// Node types as the loader knows them (from the meta lists, or single for a lone node).
pub const LOADER_NODE_TYPES: [&str; 6] = ["start", "standard", "end", "idle", "single_primitive", "cycle_end"];

/// How well a model's spline gives back its clip, measured at the canonical frames.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct FitError {
    /// Largest root translation error, file units.
    pub root: f64,
    /// Largest joint rotation error after normalising the quaternion, degrees.
    pub rotation_deg: f64,
}

/// The static model of one node: its representative clip as a spline.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeModel {
    /// The node.
    pub node: NodeName,
    /// The clip it was fitted to (`graph_clips.clip_name`).
    pub clip_name: String,
    /// Frames of the clip (`n_canonical_frames`).
    pub frames: usize,
    /// The fitted spline.
    pub spline: BSpline,
    /// Reconstruction error of the fit.
    pub fit: FitError,
    /// Keyframe annotations in canonical frames: the middle of each foot's contact section, e.g.
    /// `LeftFootContact` → 12.
    pub annotations: Vec<(String, usize)>,
    /// Arc length of the root's path over the clip, file units.
    pub step_length: f64,
}

/// Frames of `take` in `range` as Morphable Graphs quaternion frames: the root translation
/// relative to its offset (anim_utils adds the offset back), then w x y z per joint in file
/// order, each quaternion on the same hemisphere as the frame before (so a spline through them
/// does not swing through the long way round).
pub fn quaternion_frames(take: &Take, range: std::ops::Range<usize>) -> Vec<Vec<f64>> {
    let m = &take.motion;
    let n = m.joint_count;
    let Some(root) = take.skeleton.joints.first() else { return Vec::new() };
    let mut previous: Vec<[f64; 4]> = Vec::new();
    let mut out = Vec::with_capacity(range.len());
    for f in range {
        let mut row = Vec::with_capacity(3 + 4 * n);
        let t = m.translations[f * n];
        row.extend([f64::from(t.x) - root.offset[0], f64::from(t.y) - root.offset[1], f64::from(t.z) - root.offset[2]]);
        for j in 0..n {
            let q = m.rotations[f * n + j];
            let mut wxyz = [f64::from(q.w), f64::from(q.x), f64::from(q.y), f64::from(q.z)];
            if let Some(p) = previous.get(j) {
                if p.iter().zip(&wxyz).map(|(a, b)| a * b).sum::<f64>() < 0.0 {
                    wxyz = wxyz.map(|v| -v);
                }
            }
            row.extend(wxyz);
            if previous.len() <= j {
                previous.push(wxyz);
            } else {
                previous[j] = wxyz;
            }
        }
        out.push(row);
    }
    out
}

/// Largest errors of `spline` against `frames` at t = 0, 1, ...
pub fn fit_error(spline: &BSpline, frames: &[Vec<f64>]) -> FitError {
    let mut err = FitError::default();
    for (t, want) in frames.iter().enumerate() {
        let got = spline.evaluate(t as f64);
        for k in 0..3.min(want.len()) {
            err.root = err.root.max((got[k] - want[k]).abs());
        }
        for (g, w) in got.get(3..).unwrap_or(&[]).chunks_exact(4).zip(want.get(3..).unwrap_or(&[]).chunks_exact(4)) {
            // Unit quaternions a chord d apart in 4-D differ by a rotation of 4·asin(d/2); unlike
            // acos of the dot product this stays exact for tiny angles.
            let (gn, wn) = (g.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12), w.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12));
            let chord = |sign: f64| g.iter().zip(w).map(|(a, b)| (a / gn - sign * b / wn).powi(2)).sum::<f64>().sqrt();
            let d = chord(1.0).min(chord(-1.0)).min(2.0);
            err.rotation_deg = err.rotation_deg.max(4.0 * (d / 2.0).asin().to_degrees());
        }
    }
    err
}

/// Fits the static model of `node` to frames `range` of `take`.
pub fn node_model(node: &NodeName, clip_name: &str, take: &Take, range: std::ops::Range<usize>, annotations: Vec<(String, usize)>) -> Result<NodeModel, ExportError> {
    if range.end > take.motion.frame_count() || range.is_empty() {
        return Err(ExportError::Invalid(format!("clip {clip_name}: frames {range:?} are outside the take's {} frames", take.motion.frame_count())));
    }
    let frames = quaternion_frames(take, range.clone());
    let spline = spline::interpolate(&frames).map_err(|e| ExportError::Invalid(format!("clip {clip_name}: spline fit: {e}")))?;
    let fit = fit_error(&spline, &frames);
    let step_length = frames.windows(2).map(|w| (0..3).map(|k| (w[1][k] - w[0][k]).powi(2)).sum::<f64>().sqrt()).sum();
    Ok(NodeModel { node: node.clone(), clip_name: clip_name.to_string(), frames: frames.len(), spline, fit, annotations, step_length })
}

/// anim_utils' skeleton description of `skeleton` (all joints animated, rest rotations
/// identity, End Sites as node type 2). `channels[j]` and `offsets[j]` are the BVH channels and
/// OFFSET of joint `j` as the clips are written (see [`super::bvh_write::channels_for`]).
pub fn skeleton_json(skeleton: &Skeleton, channels: &[Vec<Channel>], offsets: &[[f64; 3]], frame_time: f64) -> Value {
    fn node(skeleton: &Skeleton, channels: &[Vec<Channel>], offsets: &[[f64; 3]], j: usize) -> Value {
        let joint = &skeleton.joints[j];
        let mut children: Vec<Value> = skeleton.children(j).map(|c| node(skeleton, channels, offsets, c)).collect();
        if let Some(end) = joint.end_site {
            children.push(json!({
                "name": format!("{}_EndSite", joint.name), "channels": [], "index": -1, "offset": end,
                "rotation": [1.0, 0.0, 0.0, 0.0], "node_type": 2, "children": [],
            }));
        }
        json!({
            "name": joint.name,
            "channels": channels.get(j).map(|c| c.iter().map(|c| c.name()).collect::<Vec<_>>()).unwrap_or_default(),
            "index": j,
            "offset": offsets.get(j).copied().unwrap_or(joint.offset),
            "rotation": [1.0, 0.0, 0.0, 0.0],
            "node_type": if j == 0 { 0 } else { 1 },
            "children": children,
        })
    }
    json!({
        "name": "motionlake",
        "frame_time": frame_time,
        "animated_joints": skeleton.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>(),
        "root": if skeleton.is_empty() { Value::Null } else { node(skeleton, channels, offsets, 0) },
    })
}

/// What [`write_package`] wrote.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct PackageSummary {
    /// Actions written.
    pub actions: usize,
    /// Nodes with a model file.
    pub nodes: usize,
    /// Transitions between them.
    pub transitions: usize,
    /// Graph nodes left out for want of a model (no usable clip), with the reason.
    pub missing: Vec<(String, String)>,
    /// Worst fit over all models.
    pub worst_fit: FitError,
}

fn write_json(root: &Path, name: &str, value: &Value) -> Result<(), ExportError> {
    let path = root.join(name);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io_err("creating", parent))?;
    }
    let text = serde_json::to_string(value).map_err(|e| ExportError::Invalid(format!("{name}: {e}")))?;
    std::fs::write(&path, text).map_err(io_err("writing", &path))
}

/// Writes the package for the nodes of `graph` that have a model into directory `dir` (which
/// must be empty or absent). Nodes without a model, and their transitions, are left out and
/// listed in the summary.
pub fn write_package(dir: &Path, graph: &MotionGraph, skeleton: &Value, models: &BTreeMap<String, NodeModel>) -> Result<PackageSummary, ExportError> {
    std::fs::create_dir_all(dir).map_err(io_err("creating", dir))?;
    let mut summary = PackageSummary::default();
    let mut actions: BTreeMap<&str, Vec<&super::graph::GraphNode>> = BTreeMap::new();
    for n in &graph.nodes {
        if models.contains_key(&n.node) {
            actions.entry(&n.action).or_default().push(n);
        } else {
            summary.missing.push((n.node.clone(), "none of its clips has the package's skeleton, or none could be read".into()));
        }
    }
    if actions.is_empty() {
        return Err(ExportError::Invalid("no node has a model: nothing to write into the Morphable Graphs package".into()));
    }
    let animated = skeleton.get("animated_joints").cloned().unwrap_or(Value::Null);
    let mut definitions = serde_json::Map::new();
    for (action, nodes) in &actions {
        let folder = format!("{ACTIONS_DIR}/elementary_action_{action}");
        let names = |t: NodeType| nodes.iter().filter(|n| n.node_type == t).map(|n| n.primitive.clone()).collect::<Vec<_>>();
        let mut annotations = serde_json::Map::new();
        let mut stats = serde_json::Map::new();
        for n in nodes {
            let model = &models[&n.node];
            let standard = graph
                .edges
                .iter()
                .filter(|e| e.from == n.node && models.contains_key(&e.to) && graph.node(&e.to).is_some_and(|t| t.node_type == NodeType::Standard))
                .count();
            stats.insert(n.primitive.clone(), json!({ "average_step_length": model.step_length, "n_standard_transitions": standard }));
            if !model.annotations.is_empty() {
                annotations.insert(n.primitive.clone(), Value::Object(model.annotations.iter().map(|(k, v)| (k.clone(), json!(v))).collect()));
            }
            let coeffs: Vec<&Vec<f64>> = model.spline.coeffs.iter().collect();
            write_json(
                dir,
                &format!("{folder}/{action}_{}{MODEL_SUFFIX}", n.primitive),
                &json!({
                    "name": format!("{action}_{}", n.primitive),
                    "spatial_coeffs": coeffs,
                    "knots": model.spline.knots,
                    "n_canonical_frames": model.frames,
                    "skeleton": { "animated_joints": animated },
                    "clip": model.clip_name,
                }),
            )?;
            summary.nodes += 1;
            summary.worst_fit.root = summary.worst_fit.root.max(model.fit.root);
            summary.worst_fit.rotation_deg = summary.worst_fit.rotation_deg.max(model.fit.rotation_deg);
        }
        let meta = json!({
            "start_states": names(NodeType::Start),
            "end_states": names(NodeType::End),
            "idle_states": names(NodeType::Idle),
            "cycle_states": [],
            "annotations": annotations,
            "stats": stats,
        });
        write_json(dir, &format!("{folder}/meta_information.json"), &meta)?;
        definitions.insert(
            action.to_string(),
            json!({
                "nodes": nodes.iter().map(|n| n.primitive.as_str()).collect::<Vec<_>>(),
                "start_states": meta["start_states"], "end_states": meta["end_states"], "idle_states": meta["idle_states"],
                "node_sequence": [], "constraint_slots": {},
            }),
        );
        summary.actions += 1;
    }
    let mut transitions = serde_json::Map::new();
    for n in &graph.nodes {
        let mut out: Vec<&super::graph::GraphEdge> = graph.edges.iter().filter(|e| e.from == n.node && models.contains_key(&e.to)).collect();
        if !models.contains_key(&n.node) || out.is_empty() {
            continue;
        }
        out.sort_by(|a, b| b.count.cmp(&a.count).then(a.to.cmp(&b.to)));
        summary.transitions += out.len();
        transitions.insert(n.node.clone(), json!(out.iter().map(|e| e.to.as_str()).collect::<Vec<_>>()));
    }
    let start = graph
        .start_node
        .as_ref()
        .filter(|s| models.contains_key(*s))
        .or_else(|| models.keys().next())
        .and_then(|s| NodeName::parse(s).ok())
        .ok_or_else(|| ExportError::Invalid("the package has no start node".into()))?;
    write_json(dir, "skeleton.json", skeleton)?;
    write_json(
        dir,
        "graph_definition.json",
        &json!({
            "formatVersion": FORMAT_VERSION,
            "startNode": [start.action, start.primitive],
            "transitions": transitions,
            "actionDefinitions": definitions,
        }),
    )?;
    Ok(summary)
}

/// Every file below `dir`, as '/'-separated relative names, sorted.
fn files_below(dir: &Path) -> Result<Vec<String>, ExportError> {
    let mut out = Vec::new();
    for entry in walkdir::WalkDir::new(dir).sort_by_file_name() {
        let entry = entry.map_err(|e| ExportError::Invalid(format!("listing {}: {e}", dir.display())))?;
        if entry.file_type().is_file() {
            if let Ok(rel) = entry.path().strip_prefix(dir) {
                out.push(crate::crawl::display_path(rel));
            }
        }
    }
    Ok(out)
}

/// Zips directory `dir` into `zip_path`, entries at the zip's root (deflated).
pub fn zip_dir(dir: &Path, zip_path: &Path) -> Result<(), ExportError> {
    let file = std::fs::File::create(zip_path).map_err(io_err("creating", zip_path))?;
    let mut zip = zip::ZipWriter::new(std::io::BufWriter::new(file));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    let zip_error = |e: zip::result::ZipError| ExportError::Invalid(format!("writing {}: {e}", zip_path.display()));
    for name in files_below(dir)? {
        let bytes = std::fs::read(dir.join(&name)).map_err(io_err("reading", &dir.join(&name)))?;
        zip.start_file(name.as_str(), options).map_err(zip_error)?;
        zip.write_all(&bytes).map_err(io_err("writing", zip_path))?;
    }
    zip.finish().map_err(zip_error)?.flush().map_err(io_err("writing", zip_path))
}

/// Largest package entry [`validate`] reads (packages hold JSON only).
const MAX_ENTRY_BYTES: u64 = 256 << 20;

/// The entries of a package: a directory, or a `.zip` file.
fn package_entries(path: &Path) -> Result<BTreeMap<String, Vec<u8>>, ExportError> {
    let mut out = BTreeMap::new();
    if path.is_dir() {
        for name in files_below(path)? {
            let p = path.join(&name);
            out.insert(name, std::fs::read(&p).map_err(io_err("reading", &p))?);
        }
        return Ok(out);
    }
    let file = std::fs::File::open(path).map_err(io_err("opening", path))?;
    let bad = |e: zip::result::ZipError| ExportError::Invalid(format!("{}: not a readable zip: {e}", path.display()));
    let mut zip = zip::ZipArchive::new(file).map_err(bad)?;
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(bad)?;
        if entry.is_dir() {
            continue;
        }
        let name = entry.name().map_err(bad)?.to_string();
        if entry.size() > MAX_ENTRY_BYTES {
            return Err(ExportError::Invalid(format!("{}: entry {} is {} bytes, over {MAX_ENTRY_BYTES}", path.display(), name, entry.size())));
        }
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        entry.by_ref().take(MAX_ENTRY_BYTES + 1).read_to_end(&mut bytes).map_err(io_err("reading", path))?;
        out.insert(name, bytes);
    }
    Ok(out)
}

fn string_list(v: &Value) -> Option<Vec<String>> {
    v.as_array()?.iter().map(|s| s.as_str().map(str::to_string)).collect()
}

fn check_skeleton(node: &Value, path: &str, names: &mut BTreeSet<String>, problems: &mut Vec<String>) {
    for key in ["name", "channels", "index", "offset", "rotation", "node_type", "children"] {
        if node.get(key).is_none() {
            problems.push(format!("skeleton.json: node {path} has no '{key}'"));
        }
    }
    if node["rotation"].as_array().is_none_or(|r| r.len() != 4) {
        problems.push(format!("skeleton.json: node {path}: 'rotation' is not 4 numbers (w x y z)"));
    }
    if node["offset"].as_array().is_none_or(|r| r.len() != 3) {
        problems.push(format!("skeleton.json: node {path}: 'offset' is not 3 numbers"));
    }
    let name = node["name"].as_str().unwrap_or("?").to_string();
    if node["index"].as_i64().unwrap_or(-1) >= 0 {
        names.insert(name.clone());
    }
    for (i, c) in node["children"].as_array().into_iter().flatten().enumerate() {
        check_skeleton(c, &format!("{path}/{}", c["name"].as_str().unwrap_or(&i.to_string())), names, problems);
    }
}

/// Checks a package (directory or zip) against the loader's rules. Returns every problem found;
/// an empty list means the loader will load every node and transition the package names.
pub fn validate(path: &Path) -> Result<Vec<String>, ExportError> {
    let entries = package_entries(path)?;
    let mut problems = Vec::new();
    let parse = |name: &str, problems: &mut Vec<String>| -> Option<Value> {
        let Some(bytes) = entries.get(name) else {
            problems.push(format!("{name} is missing"));
            return None;
        };
        serde_json::from_slice(bytes).map_err(|e| problems.push(format!("{name}: not JSON: {e}"))).ok()
    };
    let Some(graph) = parse("graph_definition.json", &mut problems) else { return Ok(problems) };
    let version = match &graph["formatVersion"] {
        Value::String(s) => s.parse::<f64>().ok(),
        v => v.as_f64(),
    };
    match version {
        None => problems.push("graph_definition.json: formatVersion is missing or not a number (the loader then assumes 1.0 and loads an empty graph)".into()),
        Some(v) if v < 4.0 => problems.push(format!("graph_definition.json: formatVersion {v} is below 4.0: the skeleton is not read from skeleton.json")),
        _ => {}
    }
    let mut joints = BTreeSet::new();
    if let Some(skeleton) = parse("skeleton.json", &mut problems) {
        if !skeleton["frame_time"].is_number() {
            problems.push("skeleton.json: 'frame_time' is missing".into());
        }
        match string_list(&skeleton["animated_joints"]) {
            Some(list) if !list.is_empty() => {}
            _ => problems.push("skeleton.json: 'animated_joints' is missing or empty (anim_utils then animates nothing)".into()),
        }
        if skeleton["root"].is_object() {
            check_skeleton(&skeleton["root"], "root", &mut joints, &mut problems);
        } else {
            problems.push("skeleton.json: 'root' is missing".into());
        }
    }
    // Nodes exist only through model files.
    let mut nodes: BTreeSet<(String, String)> = BTreeSet::new();
    let mut folders: BTreeSet<String> = BTreeSet::new();
    for name in entries.keys() {
        let parts: Vec<&str> = name.split('/').collect();
        if parts.len() != 3 || parts[0] != ACTIONS_DIR || !parts[2].ends_with("_mm.json") {
            continue;
        }
        let folder_parts: Vec<&str> = parts[1].split('_').collect();
        if folder_parts.len() != 3 || folder_parts[0] != "elementary" || folder_parts[1] != "action" {
            problems.push(format!("{name}: folder '{}' is not elementary_action_<action> with an action free of '_'", parts[1]));
            continue;
        }
        let action = folder_parts[2];
        folders.insert(action.to_string());
        let Some(primitive) = parts[2].strip_prefix(&format!("{action}_")).and_then(|r| r.strip_suffix(MODEL_SUFFIX)) else {
            problems.push(format!("{name}: a model file must be named {action}_<primitive>{MODEL_SUFFIX}"));
            continue;
        };
        nodes.insert((action.to_string(), primitive.to_string()));
        let Some(model) = parse(name, &mut problems) else { continue };
        let coeffs = model["spatial_coeffs"].as_array();
        let knots = model["knots"].as_array();
        let frames = model["n_canonical_frames"].as_u64();
        let (Some(coeffs), Some(knots), Some(frames)) = (coeffs, knots, frames) else {
            problems.push(format!("{name}: needs spatial_coeffs, knots and an integer n_canonical_frames"));
            continue;
        };
        let model_joints = string_list(&model["skeleton"]["animated_joints"]).unwrap_or_default();
        let width = 3 + 4 * model_joints.len();
        if model_joints.is_empty() {
            problems.push(format!("{name}: skeleton.animated_joints is missing"));
        }
        if let Some(j) = model_joints.iter().find(|j| !joints.is_empty() && !joints.contains(*j)) {
            problems.push(format!("{name}: animated joint '{j}' is not in skeleton.json"));
        }
        if coeffs.iter().any(|row| row.as_array().is_none_or(|r| r.len() != width || r.iter().any(|v| !v.is_number()))) {
            problems.push(format!("{name}: every spatial_coeffs row must be {width} numbers (3 + 4 per animated joint)"));
        }
        let k: Vec<f64> = knots.iter().filter_map(Value::as_f64).collect();
        if k.len() != knots.len() || k.len() != coeffs.len() + spline::DEGREE + 1 || k.windows(2).any(|w| w[1] < w[0]) {
            problems.push(format!("{name}: knots must be {} non-decreasing numbers (n_basis + 4)", coeffs.len() + spline::DEGREE + 1));
        } else if frames == 0 || k.last().is_some_and(|&end| (end - (frames - 1) as f64).abs() > 1e-9) {
            problems.push(format!("{name}: the knots must end at n_canonical_frames - 1 = {}", frames.saturating_sub(1)));
        }
    }
    let has = |a: &str, p: &str| nodes.contains(&(a.to_string(), p.to_string()));
    if nodes.is_empty() {
        problems.push("the package has no model files: the loaded graph would be empty".into());
    }
    for action in &folders {
        let name = format!("{ACTIONS_DIR}/elementary_action_{action}/meta_information.json");
        let Some(meta) = parse(&name, &mut problems) else { continue };
        let mut typed: BTreeMap<String, &str> = BTreeMap::new();
        for key in ["start_states", "end_states", "idle_states", "cycle_states"] {
            let list = match (&meta[key], key) {
                (Value::Null, "start_states" | "end_states") => {
                    problems.push(format!("{name}: '{key}' is missing (the loader asserts it)"));
                    continue;
                }
                (Value::Null, _) => continue,
                (v, _) => string_list(v),
            };
            let Some(list) = list else {
                problems.push(format!("{name}: '{key}' is not a list of names"));
                continue;
            };
            for p in list {
                if !has(action, &p) {
                    problems.push(format!("{name}: {key} names '{p}', which has no model file (the loader raises)"));
                }
                if let Some(other) = typed.insert(p.clone(), key) {
                    problems.push(format!("{name}: '{p}' is in both {other} and {key}"));
                }
            }
        }
        for key in ["annotations", "stats"] {
            for p in meta[key].as_object().into_iter().flat_map(|m| m.keys()) {
                if !has(action, p) {
                    problems.push(format!("{name}: {key} names '{p}', which has no model file"));
                }
            }
        }
    }
    let transitions = graph["transitions"].as_object();
    for (from, targets) in transitions.into_iter().flatten() {
        let mut check = |node: &str, role: &str| match node.split_once(':') {
            None => problems.push(format!("graph_definition.json: transition {role} '{node}' has no ':' (the first key picks the separator; a mix raises)")),
            Some((a, p)) if !has(a, p) => problems.push(format!("graph_definition.json: transition {role} '{node}' has no model file (silently dropped)")),
            _ => {}
        };
        check(from, "key");
        match string_list(targets) {
            Some(list) => list.iter().for_each(|t| check(t, "target")),
            None => problems.push(format!("graph_definition.json: transitions of '{from}' are not a list of names")),
        }
    }
    match string_list(&graph["startNode"]).as_deref() {
        Some([a, p]) if has(a, p) && !p.starts_with("walk") => {}
        Some([a, p]) if has(a, p) => problems.push(format!("graph_definition.json: startNode primitive '{p}' starts with 'walk', which the loader strips")),
        other => problems.push(format!("graph_definition.json: startNode {other:?} is not [action, primitive] of a node with a model file")),
    }
    for (action, def) in graph["actionDefinitions"].as_object().into_iter().flatten() {
        for p in string_list(&def["nodes"]).unwrap_or_default() {
            if !has(action, &p) {
                problems.push(format!("graph_definition.json: actionDefinitions.{action} names '{p}', which has no model file"));
            }
        }
    }
    Ok(problems)
}

/// The type the loader gives each node of a valid package: single_primitive for a lone node
/// of its action, else from the meta lists (standard when in none).
pub fn loader_node_types(path: &Path) -> Result<BTreeMap<String, String>, ExportError> {
    let entries = package_entries(path)?;
    let mut by_action: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for name in entries.keys() {
        let parts: Vec<&str> = name.split('/').collect();
        if let (3, Some(action)) = (parts.len(), parts.get(1).and_then(|f| f.strip_prefix("elementary_action_"))) {
            if let Some(p) = parts[2].strip_prefix(&format!("{action}_")).and_then(|r| r.strip_suffix(MODEL_SUFFIX)) {
                by_action.entry(action.to_string()).or_default().push(p.to_string());
            }
        }
    }
    let mut out = BTreeMap::new();
    for (action, primitives) in by_action {
        let meta: Value = entries
            .get(&format!("{ACTIONS_DIR}/elementary_action_{action}/meta_information.json"))
            .and_then(|b| serde_json::from_slice(b).ok())
            .unwrap_or(Value::Null);
        for p in &primitives {
            let mut t = "standard";
            if primitives.len() == 1 {
                t = "single_primitive";
            } else {
                for (key, name) in [("start_states", "start"), ("end_states", "end"), ("cycle_states", "cycle_end"), ("idle_states", "idle")] {
                    if string_list(&meta[key]).unwrap_or_default().contains(p) {
                        t = name;
                    }
                }
            }
            out.insert(format!("{action}:{p}"), t.to_string());
        }
    }
    Ok(out)
}
