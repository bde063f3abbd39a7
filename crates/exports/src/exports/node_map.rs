//! The node map: which motion-graph node each segment primitive becomes (TOML).
//!
//! The built-in map is `pipelines/graph/morphable-graphs.toml`; its comments document every key.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ExportError;

/// The built-in map, in the naming of DFKI Morphable Graphs.
pub const DEFAULT_MAP: &str = include_str!("../../../../pipelines/graph/morphable-graphs.toml");

/// What role a node plays in the graph (Morphable Graphs' node types).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeType {
    /// The first primitive of an action (a begin step, a reach).
    Start,
    /// A primitive in the middle of an action (a step).
    Standard,
    /// The last primitive of an action (an end step, a retrieve).
    End,
    /// Standing still between actions.
    Idle,
}

impl NodeType {
    /// The lowercase name, as in `graph_nodes.node_type`.
    pub fn as_str(self) -> &'static str {
        match self {
            NodeType::Start => "start",
            NodeType::Standard => "standard",
            NodeType::End => "end",
            NodeType::Idle => "idle",
        }
    }
}

impl fmt::Display for NodeType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A node name split into its two parts.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeName {
    /// The elementary action, e.g. `walk`.
    pub action: String,
    /// The primitive within it, e.g. `leftStance`.
    pub primitive: String,
}

impl NodeName {
    /// Parses `action:primitive`, enforcing the Morphable Graphs loader's naming rules.
    pub fn parse(node: &str) -> Result<NodeName, String> {
        let Some((action, primitive)) = node.split_once(':') else {
            return Err(format!("node '{node}' is not 'action:primitive'"));
        };
        if action.is_empty() || primitive.is_empty() {
            return Err(format!("node '{node}' has an empty action or primitive"));
        }
        if action.contains('_') {
            return Err(format!("action '{action}' of node '{node}' contains '_' (the Morphable Graphs loader splits names on '_')"));
        }
        if primitive.contains(':') {
            return Err(format!("primitive '{primitive}' of node '{node}' contains ':'"));
        }
        let safe = |s: &str| s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !safe(action) || !safe(primitive) {
            return Err(format!("node '{node}' may hold only ASCII letters, digits, '-' and '_' (it names files)"));
        }
        Ok(NodeName { action: action.to_string(), primitive: primitive.to_string() })
    }
}

impl fmt::Display for NodeName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.action, self.primitive)
    }
}

/// Where turns go, by the foot that swings.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TurnRule {
    /// The segment primitive this rule handles (`turn`).
    pub primitive: String,
    /// Node for a turn on which the left foot swings.
    pub left: String,
    /// Node for a turn on which the right foot swings.
    pub right: String,
    /// Node for a turn whose swinging foot is not known.
    pub unknown: String,
}

/// Which foot swings during a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Side {
    /// The left foot.
    Left,
    /// The right foot.
    Right,
}

/// The parsed node map.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeMap {
    /// Primitives that become no clip.
    #[serde(default)]
    pub skip: Vec<String>,
    /// The node synthesis starts in.
    #[serde(default)]
    pub start_node: Option<String>,
    /// Primitive → node.
    pub nodes: BTreeMap<String, String>,
    /// Turns by swinging foot.
    #[serde(default)]
    pub turn: Option<TurnRule>,
    /// Node → type; unlisted nodes are standard.
    #[serde(default)]
    pub node_types: BTreeMap<String, NodeType>,
    /// Fast clips of one action go to another (running steps apart from walking ones).
    #[serde(default)]
    pub speed_split: Option<SpeedSplit>,
}

/// Clips of `action`'s nodes whose pelvis moves at least `min_speed` leg lengths per second go to
/// the same primitive under `fast_action`, so that one node holds one kind of motion.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedSplit {
    /// The action whose clips are split (`walk`).
    pub action: String,
    /// The action fast clips go to (`run`).
    pub fast_action: String,
    /// Pelvis speed, start to end of the clip, in leg lengths per second.
    pub min_speed: f64,
}

impl NodeMap {
    /// The built-in map.
    pub fn builtin() -> Result<NodeMap, ExportError> {
        NodeMap::parse(DEFAULT_MAP, "built-in node map")
    }

    /// Reads a map file.
    pub fn load(path: &Path) -> Result<NodeMap, ExportError> {
        let text = crate::config::read_settings_file(path).map_err(|e| ExportError::Invalid(format!("cannot read node map {}: {e}", path.display())))?;
        NodeMap::parse(&text, &path.display().to_string())
    }

    /// Parses map text and checks every node name; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<NodeMap, ExportError> {
        let map: NodeMap =
            toml::from_str(text).map_err(|e| ExportError::Invalid(format!("{origin}: {}", crate::limits::clip_lines(&e.to_string(), 160, 12))))?;
        let bad = |m: String| ExportError::Invalid(format!("{origin}: {m}"));
        let mut targets: Vec<&String> = map.nodes.values().collect();
        if let Some(t) = &map.turn {
            if map.nodes.contains_key(&t.primitive) {
                return Err(bad(format!("primitive '{}' is both in [nodes] and [turn]", t.primitive)));
            }
            targets.extend([&t.left, &t.right, &t.unknown]);
        }
        for node in targets.iter().copied().chain(map.node_types.keys()).chain(map.start_node.iter()) {
            NodeName::parse(node).map_err(bad)?;
        }
        if let Some(split) = &map.speed_split {
            for action in [&split.action, &split.fast_action] {
                NodeName::parse(&format!("{action}:x")).map_err(|e| bad(format!("[speed_split]: {e}")))?;
            }
            if !(split.min_speed > 0.0 && split.min_speed.is_finite()) {
                return Err(bad(format!("[speed_split] min_speed must be a positive number of leg lengths per second, not {}", split.min_speed)));
            }
        }
        if let Some(start) = &map.start_node {
            if !targets.contains(&start) {
                return Err(bad(format!("start_node '{start}' is not the target of any primitive")));
            }
            // The loader strips a leading "walk" from the start node's primitive (a legacy naming fix).
            if NodeName::parse(start).map(|n| n.primitive.starts_with("walk")).unwrap_or(false) {
                return Err(bad(format!("start_node '{start}': a primitive starting with 'walk' is mangled by the Morphable Graphs loader")));
            }
        }
        Ok(map)
    }

    /// The node of a segment, `None` for a skipped primitive. `side` is the swinging foot, when
    /// known; only turns use it.
    pub fn node_for(&self, primitive: &str, side: Option<Side>) -> Result<Option<&str>, ExportError> {
        if self.skip.iter().any(|s| s == primitive) {
            return Ok(None);
        }
        if let Some(t) = self.turn.as_ref().filter(|t| t.primitive == primitive) {
            return Ok(Some(match side {
                Some(Side::Left) => &t.left,
                Some(Side::Right) => &t.right,
                None => &t.unknown,
            }));
        }
        match self.nodes.get(primitive) {
            Some(n) => Ok(Some(n)),
            None => Err(ExportError::Invalid(format!(
                "primitive '{primitive}' is not in the node map (mapped: {}); add it under [nodes] or to `skip`",
                self.nodes.keys().map(String::as_str).collect::<Vec<_>>().join(", ")
            ))),
        }
    }

    /// Whether segments of `primitive` need their swinging foot.
    pub fn needs_side(&self, primitive: &str) -> bool {
        self.turn.as_ref().is_some_and(|t| t.primitive == primitive)
    }

    /// The type of a node. A node of the speed split's fast action that is not listed has the
    /// type of its slow twin (`run:beginLeftStance` that of `walk:beginLeftStance`).
    pub fn node_type(&self, node: &str) -> NodeType {
        if let Some(t) = self.node_types.get(node) {
            return *t;
        }
        match (&self.speed_split, node.split_once(':')) {
            (Some(split), Some((action, primitive))) if action == split.fast_action => {
                self.node_types.get(&format!("{}:{primitive}", split.action)).copied().unwrap_or(NodeType::Standard)
            }
            _ => NodeType::Standard,
        }
    }

    /// The node a clip of `node` goes to at pelvis `speed` (leg lengths per second; `None` when
    /// unknown): its fast twin when the speed split says so, else `node` itself.
    pub fn split_by_speed(&self, node: &str, speed: Option<f64>) -> String {
        match (&self.speed_split, node.split_once(':'), speed) {
            (Some(split), Some((action, primitive)), Some(v)) if action == split.action && v >= split.min_speed => format!("{}:{primitive}", split.fast_action),
            _ => node.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_map_parses_and_maps_the_ten_primitives() {
        let map = NodeMap::builtin().unwrap();
        for p in crate::labels::vocab::PRIMITIVES {
            assert!(map.node_for(p, None).is_ok(), "{p} unmapped");
        }
        assert_eq!(map.node_for("left_step", None).unwrap(), Some("walk:leftStance"));
        assert_eq!(map.node_for("turn", Some(Side::Right)).unwrap(), Some("walk:turnRightLeftStance"));
        assert_eq!(map.node_for("ignore", None).unwrap(), None);
        assert_eq!(map.node_type("walk:idle"), NodeType::Idle);
        assert_eq!(map.node_type("walk:leftStance"), NodeType::Standard);
        // Running steps have nodes of their own, typed as their walking twins.
        let min = map.speed_split.as_ref().unwrap().min_speed;
        assert_eq!(map.split_by_speed("walk:leftStance", Some(min)), "run:leftStance");
        assert_eq!(map.split_by_speed("walk:leftStance", Some(min * 0.99)), "walk:leftStance");
        assert_eq!(map.split_by_speed("walk:leftStance", None), "walk:leftStance");
        assert_eq!(map.split_by_speed("pick:reach", Some(100.0)), "pick:reach");
        assert_eq!(map.node_type("run:endLeftStance"), NodeType::End);
        let e = NodeMap::parse("[nodes]\nnone = \"walk:idle\"\n[speed_split]\naction = \"walk\"\nfast_action = \"fast_run\"\nmin_speed = 2\n", "t").unwrap_err().to_string();
        assert!(e.contains("contains '_'"), "{e}");
        let e = NodeMap::parse("[nodes]\nnone = \"walk:idle\"\n[speed_split]\naction = \"walk\"\nfast_action = \"run\"\nmin_speed = -1\n", "t").unwrap_err().to_string();
        assert!(e.contains("min_speed"), "{e}");
    }

    #[test]
    fn bad_names_and_unknown_keys_are_errors() {
        let e = NodeMap::parse("[nodes]\nleft_step = \"pick_up:reach\"\n", "t").unwrap_err().to_string();
        assert!(e.contains("contains '_'"), "{e}");
        let e = NodeMap::parse("[nodes]\nleft_step = \"walkleft\"\n", "t").unwrap_err().to_string();
        assert!(e.contains("not 'action:primitive'"), "{e}");
        let e = NodeMap::parse("colour = 1\n[nodes]\n", "t").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
        let e = NodeMap::parse("start_node = \"walk:x\"\n[nodes]\nnone = \"walk:idle\"\n", "t").unwrap_err().to_string();
        assert!(e.contains("not the target"), "{e}");
        let map = NodeMap::parse("[nodes]\nnone = \"walk:idle\"\n", "t").unwrap();
        let e = map.node_for("moonwalk", None).unwrap_err().to_string();
        assert!(e.contains("'moonwalk' is not in the node map"), "{e}");
    }
}
