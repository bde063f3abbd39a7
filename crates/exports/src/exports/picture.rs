//! A picture of the motion graph: SVG laid out by `layout-rs` (a Rust port of graphviz' dot
//! layout), nodes sized by clip count, edges drawn thicker the likelier they are.

use layout::backends::svg::SVGWriter;
use layout::core::base::Orientation;
use layout::core::color::Color;
use layout::core::geometry::Point;
use layout::core::style::StyleAttr;
use layout::std_shapes::shapes::{Arrow, Element, ShapeKind};
use layout::topo::layout::VisualGraph;

use super::graph::MotionGraph;
use super::node_map::NodeType;
use super::ExportError;

/// Fill colour per node type, as in the labels' strip plots where the roles overlap.
fn fill(t: NodeType) -> Color {
    Color::new(match t {
        NodeType::Start => 0xa6d96aff,
        NodeType::Standard => 0xabd9e9ff,
        NodeType::End => 0xfdae61ff,
        NodeType::Idle => 0xd9d9d9ff,
    })
}

/// The graph as SVG text.
///
/// Node area grows with the square root of the clip count (so area, not width, tracks the
/// count); an edge's width is 1–4 px by its probability, and its label is the probability and
/// count. The layout library is third-party code: a panic inside it becomes an error here.
pub fn graph_svg(graph: &MotionGraph) -> Result<String, ExportError> {
    let max_clips = graph.nodes.iter().map(|n| n.clip_count).max().unwrap_or(1).max(1) as f64;
    let graph = graph.clone();
    std::panic::catch_unwind(move || {
        let mut vg = VisualGraph::new(Orientation::TopToBottom);
        let mut handles = std::collections::HashMap::new();
        for n in &graph.nodes {
            let scale = (n.clip_count as f64 / max_clips).sqrt();
            let label = format!("{}\n{} clips, {:.0} frames", n.node, n.clip_count, n.median_frames);
            let width = (label.lines().map(str::len).max().unwrap_or(8) as f64 * 7.5).max(90.0 + 110.0 * scale);
            let size = Point::new(width, 40.0 + 50.0 * scale);
            let look = StyleAttr::new(Color::fast("black"), if Some(&n.node) == graph.start_node.as_ref() { 3 } else { 1 }, Some(fill(n.node_type)), 12, 12);
            let handle = vg.add_node(Element::create(ShapeKind::new_box(&label), look, Orientation::TopToBottom, size));
            handles.insert(n.node.clone(), handle);
        }
        for e in &graph.edges {
            let (Some(&from), Some(&to)) = (handles.get(&e.from), handles.get(&e.to)) else { continue };
            let mut arrow = Arrow::simple(&format!("{:.2} ({})", e.probability, e.count));
            arrow.look = StyleAttr::new(Color::fast("black"), 1 + (e.probability * 3.0).round() as usize, None, 0, 10);
            vg.add_edge(arrow, from, to);
        }
        let mut svg = SVGWriter::new();
        vg.do_it(false, false, false, &mut svg);
        svg.finalize()
    })
    .map_err(|_| ExportError::Invalid("the graph layout library failed on this graph; graph.json and the tables are still written".into()))
}
