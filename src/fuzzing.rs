//! Entry points of the fuzz targets (`fuzz/`), shared with the test that replays each target's
//! corpus (`tests/fuzz_regressions.rs`), so both run the same code. Each one takes arbitrary bytes
//! and must return, whatever they are, without a panic.
//!
//! Targets: the decoders ([`bvh`], [`gltf`]) and the archive reader ([`archive`]); the annotation
//! importer ([`labels_csv`], [`labels_json`], [`labels_parquet`]); the motion-graph node map
//! ([`node_map`]); joint-map overrides ([`joint_map`]); dataset ranges ([`ranges`]).
//!
//! Limits are small so each input runs in microseconds; what is fuzzed is the handling of
//! arbitrary bytes, not capacity.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use crate::archive::{self, ArchiveItem, ArchiveKind, ArchiveLimits};
use crate::decode::{self, DecodeOptions, Format};
use crate::exports::node_map::{NodeMap, Side};
use crate::features::{self, DatasetRanges, FeatureOptions, MappingOverrides, Resampler};
use crate::kinematics;
use crate::lake::read::SequenceInfo;
use crate::labels::import;
use crate::labels::vocab::{self, LabelMap};
use crate::limits::Limits;
use crate::motion::Take;

fn small_limits() -> Limits {
    Limits {
        max_file_bytes: 1 << 20,
        max_frames: 20_000,
        max_joints: 256,
        max_channels: 1_536,
        max_values: 2_000_000,
        max_line_bytes: 1 << 20,
        max_buffer_bytes: 1 << 20,
        max_accessor_count: 100_000,
    }
}

fn options() -> DecodeOptions {
    DecodeOptions { gltf_fps: 30.0, limits: small_limits(), strict: false }
}

/// Decodes `data` as BVH and, when it decodes, runs forward kinematics over every frame.
pub fn bvh(data: &[u8]) {
    if let Ok(takes) = decode::decode_member(Format::Bvh, data, &options()) {
        for take in takes {
            let _ = kinematics::world_positions(&take.skeleton, &take.motion);
        }
    }
}

/// Decodes `data` as glTF or GLB (buffers in the file only; nothing is read from disk),
/// sampling every animation, then runs forward kinematics.
pub fn gltf(data: &[u8]) {
    if let Ok(takes) = decode::decode_member(Format::Gltf, data, &options()) {
        for take in takes {
            let _ = kinematics::world_positions(&take.skeleton, &take.motion);
        }
    }
}

/// Walks `data[1..]` as the archive kind `data[0]` picks (zip, tar, tar.gz), decoding every
/// motion member it yields.
pub fn archive(data: &[u8]) {
    let Some((&selector, bytes)) = data.split_first() else { return };
    let kind = match selector % 3 {
        0 => ArchiveKind::Zip,
        1 => ArchiveKind::Tar,
        _ => ArchiveKind::TarGz,
    };
    let limits = ArchiveLimits { max_members: 1_000, max_member_bytes: 1 << 20, max_total_bytes: 8 << 20, max_ratio: 200, max_depth: 1 };
    let _ = archive::for_each_member_in_bytes(bytes, kind, &limits, &mut |item| {
        if let ArchiveItem::Member { format, bytes, .. } = item {
            let _ = decode::decode_member(format, &bytes, &options());
        }
        true
    });
}

/// One scratch file per call, removed on drop (also when the code under test panics and unwinds,
/// as in the regression test; a fuzzer aborts instead and leaves it in the temp dir).
struct Scratch(PathBuf);

impl Scratch {
    fn new(ext: &str, data: &[u8]) -> Option<Scratch> {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("motionlake-fuzz-{}-{n}.{ext}", std::process::id()));
        std::fs::write(&path, data).ok()?;
        Some(Scratch(path))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Takes the label fuzz targets check records against: the sample takes the label fixtures name
/// (`tests/fixtures/labels/`), one glTF clip, and one take that failed to decode.
fn label_takes() -> Vec<SequenceInfo> {
    let take = |id: &str, path: &str, clip: &str, ok: bool, frames: usize, fps: f64| SequenceInfo {
        sequence_id: id.into(),
        source_path: path.into(),
        source_key: path.into(),
        clip: clip.into(),
        format: if clip.is_empty() { "bvh" } else { "gltf" }.into(),
        ok,
        frame_count: frames,
        fps,
        skeleton_id: if ok { "s".into() } else { String::new() },
        content_hash: String::new(),
        leg_length: ok.then_some(1.0),
    };
    vec![
        take("cmu-16-34", "sample_data/cmu/16_34.bvh", "", true, 348, 120.0),
        take("cmu-16-27", "sample_data/cmu/16_27.bvh", "", true, 244, 120.0),
        take("cmu-131-02", "sample_data/cmu/131_02.bvh", "", true, 1247, 120.0),
        take("g105-walkf", "sample_data/games105/walkF.bvh", "", true, 182, 60.0),
        take("gltf-figure", "sample_data/gltf/RiggedFigure.gltf", "Walk", true, 30, 30.0),
        take("broken", "sample_data/cmu/99_99.bvh", "", false, 0, 0.0),
    ]
}

/// Reads `data` as an annotation file of the format `ext` names (`csv`, `json`, `parquet`) through
/// the importer's public entry point, [`import::read_records`], which reads a path (so the bytes go
/// through a scratch file), then checks the records against [`label_takes`] with the default and
/// the moonwalk label maps, as `motionlake labels import` does.
fn label_file(ext: &str, data: &[u8]) {
    let Some(file) = Scratch::new(ext, data) else { return };
    let Ok(records) = import::read_records(&file.0) else { return };
    drop(file);
    let takes = label_takes();
    let index = import::TakeIndex::new(&takes);
    for map in [LabelMap::builtin(vocab::DEFAULT_MAP), LabelMap::from_toml(MOONWALK_MAP, "moonwalk-map.toml")].into_iter().flatten() {
        let _ = import::check_records(&records, &index, &map, "import:fuzz", "fuzz");
    }
}

/// The user label map of the label fixtures: a primitive the default map does not know.
const MOONWALK_MAP: &str = include_str!("../tests/fixtures/labels/moonwalk-map.toml");

/// A label CSV file (`motionlake labels import x.csv`), then the per-row checks.
pub fn labels_csv(data: &[u8]) {
    label_file("csv", data);
}

/// A label JSON file (`motionlake labels import x.json`), then the per-row checks.
pub fn labels_json(data: &[u8]) {
    label_file("json", data);
}

/// A label Parquet file (`motionlake labels import x.parquet`), then the per-row checks.
pub fn labels_parquet(data: &[u8]) {
    label_file("parquet", data);
}

/// Parses `data` as a motion-graph node map (`motionlake graph --node-map`), then asks it for the
/// node and type of every primitive of the default vocabulary, both feet and no foot.
pub fn node_map(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(map) = NodeMap::parse(text, "fuzz") else { return };
    for p in vocab::PRIMITIVES.iter().copied().chain(["ignore", "moonwalk"]) {
        let _ = map.needs_side(p);
        for side in [None, Some(Side::Left), Some(Side::Right)] {
            if let Ok(Some(node)) = map.node_for(p, side) {
                let _ = map.node_type(node);
                for speed in [None, Some(0.0), Some(1.0e9)] {
                    let _ = map.node_type(&map.split_by_speed(node, speed));
                }
            }
        }
    }
}

/// A short real take (GAMES-105 `run_forward.bvh`, 45 frames) that the feature targets map and
/// scale; decoded once.
fn feature_take() -> Option<&'static Take> {
    static TAKE: OnceLock<Option<Take>> = OnceLock::new();
    TAKE.get_or_init(|| {
        let bytes = include_bytes!("../sample_data/games105/run_forward.bvh");
        decode::decode_member(Format::Bvh, bytes, &options()).ok().and_then(|t| t.into_iter().next())
    })
    .as_ref()
}

/// Parses `data` as joint-map overrides (`motionlake index --joint-map`) and maps the feature take
/// with them (rest pose and frames voting on the sides), then computes its canonical positions.
pub fn joint_map(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(overrides) = MappingOverrides::from_toml(text) else { return };
    let Some(take) = feature_take() else { return };
    if let Ok(mapping) = features::map_take(&take.skeleton, &take.motion, Some(&overrides)) {
        let _ = features::canonical_positions(&take.skeleton, &take.motion, &mapping, &FeatureOptions::default());
    }
}

/// Parses `data` as a ranges file (`motionlake index --scaling dataset --ranges`) as `index`
/// does, then renders the feature take's motion image with the scaling it defines.
pub fn ranges(data: &[u8]) {
    let Ok(ranges) = serde_json::from_slice::<DatasetRanges>(data) else { return };
    let Some(scaling) = ranges.scaling() else { return };
    let Some(take) = feature_take() else { return };
    let Ok(mapping) = features::map_take(&take.skeleton, &take.motion, None) else { return };
    let options = FeatureOptions { frame: ranges.frame.unwrap_or_default(), ..FeatureOptions::default() };
    let Ok(positions) = features::canonical_positions(&take.skeleton, &take.motion, &mapping, &options) else { return };
    let Some(resampler) = Resampler::new(32) else { return };
    let _ = features::motion_image(&positions, &scaling, &resampler);
}

/// Parses `data` as a pipeline file (`motionlake run`) and, when it parses, validates it as
/// `run --check` does: every stage's values, and the files it names (read only up to the
/// settings-file bound, so a path to a device or a huge file is an error, never a hang).
pub fn pipeline(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(p) = crate::pipeline::Pipeline::from_toml(text, "fuzz") {
        let _ = p.validate();
        let _ = p.stages();
    }
}
