//! The settings of the graph stage: `[graph]` of a pipeline file and the flags of
//! `motionlake graph`, one struct with one validation.

use std::path::PathBuf;

use serde::Deserialize;

use super::builder::DEFAULT_CLIP_FPS;
use super::graph::GraphOptions;
use super::node_map::NodeMap;
use super::ExportOptions;
use crate::config::ConfigError;
use crate::labels::table::SourceRef;

const STAGE: &str = "graph";

/// What the graph stage reads, how it filters segments and what it writes.
///
/// A pipeline file's `[graph]` table deserializes into it (unknown keys are errors), and
/// `motionlake graph` flattens it into its flags; [`GraphConfig::options`] checks every value and
/// loads the node map, for both.
#[derive(Debug, Clone, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// The output folder (created if missing).
    #[arg(long, short, value_name = "OUT")]
    pub output: PathBuf,

    /// Where the segments come from: `segments` (the segments table's only model),
    /// `segments:<model id or unique prefix>`, `labels` (the labels table's only source), or a
    /// labels source such as `auto:contact-v2` (`labels:<source>` for any name).
    #[arg(long, value_name = "SOURCE", default_value = "segments")]
    #[serde(default = "default_source")]
    pub source: SourceRef,

    /// Drop segments whose confidence is below X (0..1). Sources without confidences (hand or
    /// auto labels) keep every segment.
    #[arg(long, value_name = "X")]
    pub min_confidence: Option<f32>,

    /// Drop segments shorter than N frames.
    #[arg(long, value_name = "N", default_value_t = 1)]
    #[serde(default = "one")]
    pub min_frames: usize,

    /// The primitive -> node map (TOML); default: the built-in Morphable Graphs map.
    #[arg(long, value_name = "FILE")]
    pub node_map: Option<PathBuf>,

    /// Cut clips and write the Morphable Graphs package (`--no-clips`: only the graph).
    #[arg(long = "no-clips", action = clap::ArgAction::SetFalse,
        help = "Only the graph (tables, graph.json, graph.svg, segments.csv): no clips, no package, and the source files are not read except for turns.")]
    #[serde(default = "yes")]
    pub clips: bool,

    /// The skeleton whose clips go into the Morphable Graphs output (a skeleton_id or a unique
    /// prefix; one package holds one skeleton). Default: the one with the most clips; the
    /// summary lists the others.
    #[arg(long, value_name = "ID")]
    pub skeleton: Option<String>,

    /// The frame rate the Stage-A clips (mg/) are written at, so that short steps still have
    /// the 20 frames DFKI's model builder needs; `native` keeps each take's own rate.
    #[arg(long, value_name = "FPS", default_value = "120")]
    #[serde(default)]
    pub clip_fps: ClipFps,
}

fn default_source() -> SourceRef {
    SourceRef::parse("segments")
}
fn one() -> usize {
    1
}
fn yes() -> bool {
    true
}

impl GraphConfig {
    /// The settings that write into `output`, every other value at its default.
    pub fn new(output: PathBuf) -> GraphConfig {
        GraphConfig { output, source: default_source(), min_confidence: None, min_frames: 1, node_map: None, clips: true, skeleton: None, clip_fps: ClipFps::default() }
    }

    /// Checks every value and that the node map loads.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.options().map(|_| ())
    }

    /// The library options these settings mean; every problem is a [`ConfigError`] naming its key.
    pub fn options(&self) -> Result<ExportOptions, ConfigError> {
        let bad = |key: &'static str, message: String| ConfigError::new(STAGE, key, message);
        if let Some(x) = self.min_confidence.filter(|x| !(0.0..=1.0).contains(x)) {
            return Err(bad("min_confidence", format!("must be between 0 and 1, not {x}")));
        }
        self.clip_fps.check().map_err(|m| bad("clip_fps", m))?;
        let node_map = match &self.node_map {
            Some(path) if !path.exists() => return Err(bad("node_map", format!("names {}, which does not exist", path.display()))),
            Some(path) => NodeMap::load(path),
            None => NodeMap::builtin(),
        }
        .map_err(|e| bad("node_map", e.to_string()))?;
        Ok(ExportOptions {
            source: self.source.clone(),
            graph: GraphOptions { min_confidence: self.min_confidence, min_frames: self.min_frames },
            node_map,
            morphable: self.clips,
            skeleton: self.skeleton.clone(),
            clip_fps: self.clip_fps.fps(),
        })
    }
}

/// The Stage-A clips' frame rate: a rate above 0 and up to 1000, or each take's own
/// (`native`). Written as in the flag: `120` or `native` (a pipeline file may give a number).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClipFps {
    /// Every clip at this rate.
    Rate(f64),
    /// Each clip at its take's own rate.
    Native,
}

impl Default for ClipFps {
    fn default() -> Self {
        ClipFps::Rate(DEFAULT_CLIP_FPS)
    }
}

impl ClipFps {
    /// The rate, or `None` for native.
    pub fn fps(self) -> Option<f64> {
        match self {
            ClipFps::Rate(fps) => Some(fps),
            ClipFps::Native => None,
        }
    }

    fn check(self) -> Result<(), String> {
        match self {
            ClipFps::Rate(fps) if !(fps > 0.0 && fps <= 1000.0) => Err(format!("must be a rate above 0 and up to 1000 fps, or 'native', not {fps}")),
            _ => Ok(()),
        }
    }
}

impl ClipFps {
    /// `native` or a number, the range not checked yet (see [`ClipFps::check`]).
    fn parse_unchecked(text: &str) -> Result<ClipFps, String> {
        if text == "native" {
            return Ok(ClipFps::Native);
        }
        text.parse().map(ClipFps::Rate).map_err(|_| format!("'{}' is neither a frame rate nor 'native'", crate::limits::clip(text, crate::limits::ECHO_CHARS)))
    }
}

impl std::str::FromStr for ClipFps {
    type Err = String;

    fn from_str(text: &str) -> Result<ClipFps, String> {
        let rate = ClipFps::parse_unchecked(text)?;
        rate.check()?;
        Ok(rate)
    }
}

impl std::fmt::Display for ClipFps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClipFps::Rate(fps) => write!(f, "{fps}"),
            ClipFps::Native => f.write_str("native"),
        }
    }
}

impl<'de> Deserialize<'de> for ClipFps {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<ClipFps, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Written {
            Number(f64),
            Text(String),
        }
        // The value is checked by `GraphConfig::options`, so a bad rate names its key there.
        match Written::deserialize(d)? {
            Written::Number(fps) => Ok(ClipFps::Rate(fps)),
            Written::Text(text) => ClipFps::parse_unchecked(&text).map_err(|m| serde::de::Error::custom(format!("clip_fps: {m}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_of_only_the_output_means_the_defaults() {
        let c: GraphConfig = toml::from_str("output = \"out\"").unwrap();
        assert_eq!(c, GraphConfig::new("out".into()));
        let o = c.options().unwrap();
        assert_eq!((o.source.to_string(), o.morphable, o.clip_fps), ("segments".to_string(), true, Some(DEFAULT_CLIP_FPS)));
    }

    #[test]
    fn clip_fps_is_written_as_on_the_command_line_and_checked_by_key() {
        for (toml_value, expected) in [("120", Some(120.0)), ("\"120\"", Some(120.0)), ("\"native\"", None), ("29.97", Some(29.97))] {
            let c: GraphConfig = toml::from_str(&format!("output = \"o\"\nclip_fps = {toml_value}")).unwrap();
            assert_eq!(c.options().unwrap().clip_fps, expected, "{toml_value}");
        }
        assert!(toml::from_str::<GraphConfig>("output = \"o\"\nclip_fps = \"fast\"").unwrap_err().to_string().contains("neither a frame rate nor 'native'"));
        let zero: GraphConfig = toml::from_str("output = \"o\"\nclip_fps = 0").unwrap();
        assert_eq!(zero.validate().unwrap_err().to_string(), "[graph] clip_fps (--clip-fps) must be a rate above 0 and up to 1000 fps, or 'native', not 0");
        assert_eq!("native".parse::<ClipFps>(), Ok(ClipFps::Native));
        assert!("1001".parse::<ClipFps>().is_err());
        for c in [ClipFps::Native, ClipFps::Rate(120.0), ClipFps::Rate(29.97)] {
            assert_eq!(c.to_string().parse::<ClipFps>(), Ok(c), "Display and FromStr are inverses");
        }
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        let mut c = GraphConfig::new("o".into());
        c.min_confidence = Some(1.5);
        assert_eq!(c.validate().unwrap_err().to_string(), "[graph] min_confidence (--min-confidence) must be between 0 and 1, not 1.5");
        let mut c = GraphConfig::new("o".into());
        c.node_map = Some("/nope/nodes.toml".into());
        assert!(c.validate().unwrap_err().to_string().starts_with("[graph] node_map (--node-map) names /nope/nodes.toml, which does not exist"));
    }
}
