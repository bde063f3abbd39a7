//! The generic motion graph: nodes, transitions and clips from one segment source.
//!
//! A *clip* is a segment that passed the filters, mapped to a node by the [`NodeMap`]. An *edge*
//! counts two clips that follow each other directly inside one take (the first ends where the
//! second starts); a segment dropped by a filter between them breaks the chain, so filtering
//! never invents a transition that was not observed.

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use arrow_array::{ArrayRef, Float32Array, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray};
use serde::Serialize;

use super::node_map::{NodeMap, NodeName, NodeType, Side};
use super::ExportError;
use crate::labels::table::LabelRow;
use crate::lake::tables::named_batch;
use crate::lake::TableSchema;

/// Filters applied to segments before they become clips.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GraphOptions {
    /// Segments whose confidence is below this are dropped (segments without a confidence,
    /// such as hand or auto labels, always pass).
    pub min_confidence: Option<f32>,
    /// Segments shorter than this many frames are dropped.
    pub min_frames: usize,
}

/// One clip: a segment mapped to a node.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Clip {
    /// The node, `action:primitive`.
    pub node: String,
    /// The take.
    pub sequence_id: String,
    /// First frame.
    pub start_frame: usize,
    /// One past the last frame.
    pub end_frame: usize,
    /// The segment's confidence, when the source has one.
    pub confidence: Option<f32>,
    /// The segment's primitive before mapping.
    pub primitive: String,
    /// File stem of the cut clip (unique within the graph).
    pub clip_name: String,
}

impl Clip {
    /// Length in frames.
    pub fn frames(&self) -> usize {
        self.end_frame - self.start_frame
    }
}

/// One node with statistics of its clips.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraphNode {
    /// `action:primitive`.
    pub node: String,
    /// The action.
    pub action: String,
    /// The primitive within the action.
    pub primitive: String,
    /// Its role.
    pub node_type: NodeType,
    /// Number of clips.
    pub clip_count: usize,
    /// Shortest clip, frames.
    pub min_frames: usize,
    /// Median clip length, frames.
    pub median_frames: f64,
    /// Mean clip length, frames.
    pub mean_frames: f64,
    /// Longest clip, frames.
    pub max_frames: usize,
    /// Mean clip confidence, when the source has confidences.
    pub mean_confidence: Option<f64>,
}

/// One transition.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraphEdge {
    /// From this node.
    pub from: String,
    /// To this node.
    pub to: String,
    /// Observed times.
    pub count: usize,
    /// `count` over the outgoing counts of `from`.
    pub probability: f64,
    /// Morphable Graphs' transition type (see [`transition_type`]).
    pub transition_type: String,
}

/// A motion graph built from one segment source.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotionGraph {
    /// The source, e.g. `segments:eb95f180758b9b60` or `auto:contact-v2`.
    pub source: String,
    /// The start node (the map's `start_node` when the graph has it, else the first idle,
    /// start or other node).
    pub start_node: Option<String>,
    /// Nodes, sorted by name.
    pub nodes: Vec<GraphNode>,
    /// Edges, sorted by (from, to).
    pub edges: Vec<GraphEdge>,
    /// Clips, sorted by (take, start frame).
    pub clips: Vec<Clip>,
    /// Segments read from the source.
    pub segments_read: usize,
    /// Segments dropped by `--min-confidence` or `--min-frames`.
    pub segments_filtered: usize,
    /// Segments of skipped primitives (the map's `skip`).
    pub segments_skipped: usize,
}

impl MotionGraph {
    /// The node named `node`.
    pub fn node(&self, node: &str) -> Option<&GraphNode> {
        self.nodes.iter().find(|n| n.node == node)
    }

    /// The edge `from → to`.
    pub fn edge(&self, from: &str, to: &str) -> Option<&GraphEdge> {
        self.edges.iter().find(|e| e.from == from && e.to == to)
    }
}

/// The transition type Morphable Graphs' loader derives from the two node types (its
/// `_get_transition_type`), so the tables say what the loaded graph will do.
pub fn transition_type(from: &NodeName, from_type: NodeType, to: &NodeName, to_type: NodeType) -> &'static str {
    if from.action != to.action {
        return "action_transition";
    }
    match (from_type, to_type) {
        (NodeType::Idle, NodeType::Start) => "start",
        (NodeType::Idle, NodeType::Idle) => "idle",
        (NodeType::Idle, NodeType::End) => "end",
        (NodeType::Idle, NodeType::Standard) => "action_transition",
        (_, NodeType::Standard) => "standard",
        (_, NodeType::Start) => "start",
        (_, NodeType::Idle) => "idle",
        (_, NodeType::End) => "end",
    }
}

/// A file-name-safe stem for clips of a take: the source file's stem (plus the glTF animation).
pub fn clip_stem(source_path: &str, clip: &str) -> String {
    let file = source_path.rsplit('/').next().unwrap_or(source_path);
    let stem = file.rsplit_once('.').map_or(file, |(s, _)| s);
    let raw = if clip.is_empty() { stem.to_string() } else { format!("{stem}-{clip}") };
    file_safe(&raw, "take")
}

/// `raw` with every character outside `A-Za-z0-9_-` turned into `-`; `fallback` when empty.
pub fn file_safe(raw: &str, fallback: &str) -> String {
    let safe: String = raw.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '-' }).collect();
    if safe.is_empty() {
        fallback.to_string()
    } else {
        safe
    }
}

/// Builds the graph from one source's rows per take (sorted by start frame).
///
/// `stems` gives each take's clip file stem ([`clip_stem`]); `sides` the swinging foot of turn
/// segments and `speeds` the pelvis speed of segments (leg lengths per second, for the map's
/// speed split), both keyed by (take, start frame). A primitive the map does not know is an error.
pub fn build(
    source: &str,
    takes: &BTreeMap<String, Vec<LabelRow>>,
    map: &NodeMap,
    stems: &HashMap<String, String>,
    sides: &HashMap<(String, usize), Side>,
    speeds: &HashMap<(String, usize), f64>,
    options: &GraphOptions,
) -> Result<MotionGraph, ExportError> {
    let segments_read: usize = takes.values().map(Vec::len).sum();
    if segments_read == 0 {
        return Err(ExportError::Invalid(format!("source '{source}' has no segments: nothing to build a graph from")));
    }
    let mut clips = Vec::new();
    let mut pairs: BTreeMap<(String, String), usize> = BTreeMap::new();
    let (mut filtered, mut skipped) = (0, 0);
    let mut used_names: HashMap<String, usize> = HashMap::new();
    for (sequence_id, rows) in takes {
        let mut previous: Option<(String, usize)> = None;
        for row in rows {
            let side = sides.get(&(sequence_id.clone(), row.start_frame)).copied();
            let Some(node) = map.node_for(&row.primitive, side)? else {
                skipped += 1;
                previous = None;
                continue;
            };
            let node = map.split_by_speed(node, speeds.get(&(sequence_id.clone(), row.start_frame)).copied());
            let node = node.as_str();
            let too_short = row.end_frame - row.start_frame < options.min_frames.max(1);
            let unsure = matches!((options.min_confidence, row.confidence), (Some(min), Some(c)) if c < min);
            if too_short || unsure {
                filtered += 1;
                previous = None;
                continue;
            }
            if let Some((from, end)) = &previous {
                if *end == row.start_frame {
                    *pairs.entry((from.clone(), node.to_string())).or_default() += 1;
                }
            }
            previous = Some((node.to_string(), row.end_frame));
            let stem = stems.get(sequence_id).cloned().unwrap_or_else(|| sequence_id.clone());
            let mut clip_name = format!("{stem}_{:06}_{:06}", row.start_frame, row.end_frame);
            let uses = used_names.entry(clip_name.clone()).or_default();
            *uses += 1;
            if *uses > 1 {
                clip_name = format!("{clip_name}_{}", sequence_id.chars().take(8).collect::<String>());
            }
            clips.push(Clip {
                node: node.to_string(),
                sequence_id: sequence_id.clone(),
                start_frame: row.start_frame,
                end_frame: row.end_frame,
                confidence: row.confidence,
                primitive: row.primitive.clone(),
                clip_name,
            });
        }
    }
    if clips.is_empty() {
        return Err(ExportError::Invalid(format!(
            "all {segments_read} segments of '{source}' were filtered out ({filtered} by --min-confidence/--min-frames, {skipped} skipped primitives)"
        )));
    }
    let mut by_node: BTreeMap<&str, Vec<&Clip>> = BTreeMap::new();
    for c in &clips {
        by_node.entry(&c.node).or_default().push(c);
    }
    let mut nodes = Vec::new();
    for (node, members) in &by_node {
        let name = NodeName::parse(node).map_err(ExportError::Invalid)?;
        let mut lengths: Vec<usize> = members.iter().map(|c| c.frames()).collect();
        lengths.sort_unstable();
        let n = lengths.len();
        let median = if n % 2 == 1 { lengths[n / 2] as f64 } else { (lengths[n / 2 - 1] + lengths[n / 2]) as f64 / 2.0 };
        let confidences: Vec<f64> = members.iter().filter_map(|c| c.confidence).map(f64::from).collect();
        nodes.push(GraphNode {
            node: node.to_string(),
            action: name.action,
            primitive: name.primitive,
            node_type: map.node_type(node),
            clip_count: n,
            min_frames: lengths[0],
            median_frames: median,
            mean_frames: lengths.iter().sum::<usize>() as f64 / n as f64,
            max_frames: lengths[n - 1],
            mean_confidence: (!confidences.is_empty()).then(|| confidences.iter().sum::<f64>() / confidences.len() as f64),
        });
    }
    let mut outgoing: HashMap<&str, usize> = HashMap::new();
    for ((from, _), count) in &pairs {
        *outgoing.entry(from).or_default() += count;
    }
    let type_of = |node: &str| nodes.iter().find(|n| n.node == node).map_or(NodeType::Standard, |n| n.node_type);
    let mut edges = Vec::new();
    for ((from, to), count) in &pairs {
        let (f, t) = (NodeName::parse(from).map_err(ExportError::Invalid)?, NodeName::parse(to).map_err(ExportError::Invalid)?);
        edges.push(GraphEdge {
            from: from.clone(),
            to: to.clone(),
            count: *count,
            probability: *count as f64 / outgoing.get(from.as_str()).copied().unwrap_or(1) as f64,
            transition_type: transition_type(&f, type_of(from), &t, type_of(to)).to_string(),
        });
    }
    let has = |n: &str| nodes.iter().any(|x| x.node == n);
    let start_node = map
        .start_node
        .clone()
        .filter(|s| has(s))
        .or_else(|| nodes.iter().find(|n| n.node_type == NodeType::Idle).map(|n| n.node.clone()))
        .or_else(|| nodes.iter().find(|n| n.node_type == NodeType::Start).map(|n| n.node.clone()))
        .or_else(|| nodes.first().map(|n| n.node.clone()));
    Ok(MotionGraph {
        source: source.to_string(),
        start_node,
        nodes,
        edges,
        clips,
        segments_read,
        segments_filtered: filtered,
        segments_skipped: skipped,
    })
}

fn strings<'a>(values: impl Iterator<Item = &'a str>) -> ArrayRef {
    Arc::new(values.map(Some).collect::<StringArray>())
}

fn int32(values: impl Iterator<Item = usize>) -> Result<ArrayRef, ExportError> {
    let v: Result<Vec<i32>, _> = values.map(i32::try_from).collect();
    Ok(Arc::new(Int32Array::from(v.map_err(|_| ExportError::Invalid("a frame number does not fit int32".into()))?)))
}

fn int64(values: impl Iterator<Item = usize>) -> ArrayRef {
    Arc::new(Int64Array::from(values.map(|v| v as i64).collect::<Vec<_>>()))
}

fn arrow_err(table: &str) -> impl Fn(arrow_schema::ArrowError) -> ExportError + '_ {
    move |e| ExportError::Invalid(format!("building {table}: {e}"))
}

/// The three graph tables as batches, checked against `schemas/graph_*.toml`.
pub fn batches(graph: &MotionGraph) -> Result<Vec<(TableSchema, RecordBatch)>, ExportError> {
    let load = |t: &str| TableSchema::load(t).map_err(|e| ExportError::Invalid(e.to_string()));
    let (ns, es, cs) = (load("graph_nodes")?, load("graph_edges")?, load("graph_clips")?);
    let src = |n: usize| strings(std::iter::repeat_n(graph.source.as_str(), n));
    let n = &graph.nodes;
    let nodes = named_batch(
        &ns.arrow(),
        vec![
            ("node", strings(n.iter().map(|x| x.node.as_str()))),
            ("action", strings(n.iter().map(|x| x.action.as_str()))),
            ("primitive", strings(n.iter().map(|x| x.primitive.as_str()))),
            ("node_type", strings(n.iter().map(|x| x.node_type.as_str()))),
            ("clip_count", int64(n.iter().map(|x| x.clip_count))),
            ("min_frames", int32(n.iter().map(|x| x.min_frames))?),
            ("median_frames", Arc::new(Float64Array::from(n.iter().map(|x| x.median_frames).collect::<Vec<_>>()))),
            ("mean_frames", Arc::new(Float64Array::from(n.iter().map(|x| x.mean_frames).collect::<Vec<_>>()))),
            ("max_frames", int32(n.iter().map(|x| x.max_frames))?),
            ("mean_confidence", Arc::new(n.iter().map(|x| x.mean_confidence).collect::<Float64Array>())),
            ("source", src(n.len())),
        ],
    )
    .map_err(arrow_err("graph_nodes"))?;
    let e = &graph.edges;
    let edges = named_batch(
        &es.arrow(),
        vec![
            ("from", strings(e.iter().map(|x| x.from.as_str()))),
            ("to", strings(e.iter().map(|x| x.to.as_str()))),
            ("count", int64(e.iter().map(|x| x.count))),
            ("probability", Arc::new(Float64Array::from(e.iter().map(|x| x.probability).collect::<Vec<_>>()))),
            ("transition_type", strings(e.iter().map(|x| x.transition_type.as_str()))),
            ("source", src(e.len())),
        ],
    )
    .map_err(arrow_err("graph_edges"))?;
    let c = &graph.clips;
    let clips = named_batch(
        &cs.arrow(),
        vec![
            ("node", strings(c.iter().map(|x| x.node.as_str()))),
            ("sequence_id", strings(c.iter().map(|x| x.sequence_id.as_str()))),
            ("start_frame", int32(c.iter().map(|x| x.start_frame))?),
            ("end_frame", int32(c.iter().map(|x| x.end_frame))?),
            ("confidence", Arc::new(c.iter().map(|x| x.confidence).collect::<Float32Array>())),
            ("primitive", strings(c.iter().map(|x| x.primitive.as_str()))),
            ("clip_name", strings(c.iter().map(|x| x.clip_name.as_str()))),
            ("source", src(c.len())),
        ],
    )
    .map_err(arrow_err("graph_clips"))?;
    Ok(vec![(ns, nodes), (es, edges), (cs, clips)])
}

/// `graph.json`: the same graph for tools that do not read Parquet.
pub fn to_json(graph: &MotionGraph) -> Result<String, ExportError> {
    serde_json::to_string_pretty(graph).map_err(|e| ExportError::Invalid(format!("graph.json: {e}")))
}

/// Quotes a CSV field when it needs it (RFC 4180).
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `segments.csv`, a fairmotion-style segment list of every segment of the source:
/// `file, frame_start, frame_end, label, confidence`, with `frame_end` exclusive. `files` maps a
/// take to its file (`source_path`, plus `#animation` for glTF takes).
pub fn segment_list(takes: &BTreeMap<String, Vec<LabelRow>>, files: &HashMap<String, String>) -> String {
    let mut rows: Vec<(&str, &LabelRow)> = takes.iter().flat_map(|(id, rows)| rows.iter().map(move |r| (id.as_str(), r))).collect();
    rows.sort_by(|a, b| files.get(a.0).cmp(&files.get(b.0)).then(a.1.start_frame.cmp(&b.1.start_frame)));
    let mut out = String::from("file,frame_start,frame_end,label,confidence\n");
    for (id, r) in rows {
        let file = files.get(id).map_or(id, String::as_str);
        let conf = r.confidence.map(|c| format!("{c:.4}")).unwrap_or_default();
        out.push_str(&format!("{},{},{},{},{}\n", csv_field(file), r.start_frame, r.end_frame, csv_field(&r.primitive), conf));
    }
    out
}
