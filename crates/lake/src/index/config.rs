//! The settings of the index stage: `[index]` of a pipeline file and the flags of
//! `motionlake index`, one struct with one validation.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{FeatureConfig, IndexOptions};
use crate::archive::ArchiveLimits;
use crate::config::ConfigError;
use crate::decode::DecodeOptions;
use crate::features::{self, DatasetRanges, FeatureOptions, LocalFrame, MappingOverrides, Scaling};
use crate::limits::Limits;

const STAGE: &str = "index";

/// What the index stage reads and how it makes motion images.
///
/// A pipeline file's `[index]` table deserializes into it (unknown keys are errors), and
/// `motionlake index` flattens it into its flags; [`IndexConfig::options`] checks every value and
/// loads the files it names, for both.
#[derive(Debug, Clone, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct IndexConfig {
    /// Directories (or single files) to crawl. Symlinks are not followed. A file's identity, and
    /// so its take ids, is the ROOT's last path component and the path below it; `NAME=PATH`
    /// names the ROOT NAME instead (two archives whose directories share a name need that).
    #[arg(required = true, value_name = "ROOT")]
    pub roots: Vec<PathBuf>,

    /// Sampling rate for glTF animations, in frames per second.
    #[arg(long, value_name = "FPS", default_value_t = 30.0)]
    #[serde(default = "default_gltf_fps")]
    pub gltf_fps: f64,

    /// Make canonical joint maps and motion images (`--no-images` skips the feature stage: no
    /// motion_images or joint_maps rows).
    #[arg(long = "no-images", action = clap::ArgAction::SetFalse, help_heading = "Motion images",
        help = "Skip the feature stage: no canonical joint mapping, no motion_images or joint_maps rows.")]
    #[serde(default = "yes")]
    pub images: bool,

    /// Rows H of every motion image (the 19 canonical joints are resized to H by bicubic
    /// interpolation), 1 to 4096.
    #[arg(long, value_name = "H", default_value_t = features::DEFAULT_HEIGHT, help_heading = "Motion images")]
    #[serde(default = "default_height")]
    pub image_height: usize,

    /// Coordinate frame of the canonical positions: `root` zeroes the root transform (the
    /// thesis), `body` then rotates once per take into left/up/forward body axes so different rigs
    /// agree, `heading` removes only ground translation and yaw.
    #[arg(long, value_enum, value_name = "FRAME", default_value = "body", help_heading = "Motion images")]
    #[serde(default)]
    pub local_frame: LocalFrameSetting,

    /// How positions become 0..255: `per-take` stretches each axis over the take (the thesis);
    /// `dataset` uses the fixed ranges of `ranges`, so one motion gets one colour in every take.
    #[arg(long, value_enum, value_name = "MODE", default_value = "per-take", help_heading = "Motion images")]
    #[serde(default)]
    pub scaling: ScalingSetting,

    /// Dataset ranges (JSON, as written by `motionlake ranges`) for dataset scaling.
    #[arg(long, value_name = "FILE", help_heading = "Motion images")]
    pub ranges: Option<PathBuf>,

    /// TOML file that fixes individual canonical joints for rigs the built-in profiles and the
    /// structural heuristic get wrong, e.g. `[joints]` then `left_wrist = "L_Hand"`.
    #[arg(long, value_name = "FILE", help_heading = "Motion images")]
    pub joint_map: Option<PathBuf>,

    /// Size limits checked before anything is allocated (`[index.limits]`).
    #[command(flatten, next_help_heading = "Limits")]
    #[serde(default)]
    pub limits: Limits,

    /// Limits for archives read in place (`[index.archives]`).
    #[command(flatten, next_help_heading = "Archives")]
    #[serde(default)]
    pub archives: ArchiveLimits,
}

fn default_gltf_fps() -> f64 {
    30.0
}
fn default_height() -> usize {
    features::DEFAULT_HEIGHT
}
fn yes() -> bool {
    true
}

impl IndexConfig {
    /// The settings for `roots` with every other value at its default.
    pub fn new(roots: Vec<PathBuf>) -> IndexConfig {
        IndexConfig {
            roots,
            gltf_fps: default_gltf_fps(),
            images: true,
            image_height: default_height(),
            local_frame: LocalFrameSetting::default(),
            scaling: ScalingSetting::default(),
            ranges: None,
            joint_map: None,
            limits: Limits::default(),
            archives: ArchiveLimits::default(),
        }
    }

    /// Checks every value and that the files named exist and parse, without reading the roots.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.options(0, false, false).map(|_| ())
    }

    /// The library options these settings mean, for a run with `jobs` threads (0: one per core),
    /// `strict` decoding and `force` (read every file again). Loads the ranges and joint-map
    /// files; every problem is a [`ConfigError`] naming its key.
    pub fn options(&self, jobs: usize, strict: bool, force: bool) -> Result<IndexOptions, ConfigError> {
        let bad = |key: &'static str, message: String| ConfigError::new(STAGE, key, message);
        if self.roots.is_empty() {
            return Err(bad("roots", "is empty: name at least one directory or file".into()).without_flag());
        }
        match crate::crawl::check_roots(&self.roots) {
            Err(crate::crawl::RootError::Missing(root)) => {
                return Err(bad("roots", format!("names {}, which does not exist", root.display())).without_flag());
            }
            Err(clash) => return Err(bad("roots", clash.to_string()).without_flag()),
            Ok(()) => {}
        }
        if !(self.gltf_fps.is_finite() && self.gltf_fps > 0.0 && self.gltf_fps <= 10_000.0) {
            return Err(bad("gltf_fps", format!("must be a positive number up to 10000, not {}", self.gltf_fps)));
        }
        let features = if self.images { Some(self.feature_config()?) } else { None };
        Ok(IndexOptions {
            jobs,
            decode: DecodeOptions { gltf_fps: self.gltf_fps, limits: self.limits, strict },
            features,
            archive: self.archives,
            force,
        })
    }

    fn feature_config(&self) -> Result<FeatureConfig, ConfigError> {
        let bad = |key: &'static str, message: String| ConfigError::new(STAGE, key, message);
        if !(1..=4096).contains(&self.image_height) {
            return Err(bad("image_height", format!("must be 1 to 4096 rows, not {}", self.image_height)));
        }
        let frame = self.local_frame.frame();
        let scaling = match (self.scaling, &self.ranges) {
            (ScalingSetting::PerTake, None) => Scaling::PerTake,
            (ScalingSetting::PerTake, Some(_)) => return Err(bad("ranges", "needs dataset scaling (scaling = \"dataset\", --scaling dataset)".into())),
            (ScalingSetting::Dataset, None) => {
                return Err(bad("scaling", "dataset needs a ranges file (ranges = FILE, --ranges FILE; make one with `motionlake ranges`)".into()))
            }
            (ScalingSetting::Dataset, Some(path)) => {
                let ranges: DatasetRanges = serde_json::from_str(&read(path).map_err(|m| bad("ranges", m))?)
                    .map_err(|e| bad("ranges", format!("{} is not a ranges file: {e}", path.display())))?;
                if ranges.frame.is_some_and(|f| f != frame) {
                    let made = ranges.frame.map_or("", |f| f.as_str());
                    return Err(bad("ranges", format!("{} was computed in the '{made}' frame, not '{}'", path.display(), frame.as_str())));
                }
                ranges.scaling().ok_or_else(|| bad("ranges", format!("{} holds no ranges", path.display())))?
            }
        };
        let overrides = match &self.joint_map {
            None => None,
            Some(path) => {
                let text = read(path).map_err(|m| bad("joint_map", m))?;
                Some(MappingOverrides::from_toml(&text).map_err(|e| bad("joint_map", format!("{}: {e}", path.display())))?)
            }
        };
        Ok(FeatureConfig { height: self.image_height, options: FeatureOptions { frame, ..FeatureOptions::default() }, scaling, overrides })
    }
}

fn read(path: &Path) -> Result<String, String> {
    if !path.exists() {
        return Err(format!("names {}, which does not exist", path.display()));
    }
    crate::config::read_settings_file(path).map_err(|e| format!("{}: {e}", path.display()))
}

/// `local_frame`: the frames a motion image may be made in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LocalFrameSetting {
    /// Root transform zeroed, in the root joint's own axes.
    Root,
    /// Root zeroed, then rotated into the body's left/up/forward axes.
    #[default]
    Body,
    /// Only ground-plane translation and yaw removed; height kept.
    Heading,
}

impl LocalFrameSetting {
    /// The feature stage's frame.
    pub fn frame(self) -> LocalFrame {
        match self {
            LocalFrameSetting::Root => LocalFrame::Root,
            LocalFrameSetting::Body => LocalFrame::Body,
            LocalFrameSetting::Heading => LocalFrame::Heading,
        }
    }
}

/// `scaling`: how positions become bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ScalingSetting {
    /// Per take and axis, min..max → 0..255.
    #[default]
    PerTake,
    /// Fixed per-axis ranges from a ranges file, in leg lengths.
    Dataset,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> IndexConfig {
        IndexConfig::new(vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../sample_data")])
    }

    #[test]
    fn the_defaults_are_the_documented_ones_and_valid() {
        let c = sample();
        assert_eq!(c.validate(), Ok(()));
        let from_toml: IndexConfig = toml::from_str(&format!("roots = [{:?}]", c.roots[0])).unwrap();
        assert_eq!(from_toml, c, "a table of only roots means the defaults");
        let o = c.options(2, true, true).unwrap();
        assert_eq!((o.jobs, o.decode.strict, o.force, o.decode.gltf_fps), (2, true, true, 30.0));
        assert_eq!(o.features.map(|f| (f.height, f.options.frame)), Some((224, LocalFrame::Body)));
    }

    #[test]
    fn values_the_stage_cannot_use_are_refused_by_key() {
        let cases: [(fn(&mut IndexConfig), &str); 7] = [
            (|c| c.gltf_fps = 0.0, "[index] gltf_fps (--gltf-fps) must be a positive number"),
            (|c| c.gltf_fps = f64::NAN, "gltf_fps"),
            (|c| c.image_height = 0, "[index] image_height (--image-height) must be 1 to 4096"),
            (|c| c.scaling = ScalingSetting::Dataset, "[index] scaling (--scaling) dataset needs a ranges file"),
            (|c| c.ranges = Some("r.json".into()), "[index] ranges (--ranges) needs dataset scaling"),
            (|c| c.roots = vec![], "[index] roots is empty"),
            (|c| c.joint_map = Some("/nope/map.toml".into()), "joint_map (--joint-map) names /nope/map.toml, which does not exist"),
        ];
        for (change, expected) in cases {
            let mut c = sample();
            change(&mut c);
            let e = c.validate().expect_err(expected).to_string();
            assert!(e.contains(expected), "{e} lacks {expected}");
        }
        let mut off = sample();
        (off.images, off.image_height) = (false, 0);
        assert_eq!(off.validate(), Ok(()), "without images the image settings do not matter");
    }
}
