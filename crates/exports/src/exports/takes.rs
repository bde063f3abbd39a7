//! Source takes for export: the original files decoded again, checked against the lake, with
//! foot contacts.
//!
//! The lake stores positions, not rotations, and clips must keep the source hierarchy, so exports
//! read each source file once more. A file that is gone, or whose content hash differs from the
//! one `index` recorded, is a problem row: its clips are left out rather than cut from different
//! data than the segments describe.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use super::node_map::Side;
use crate::decode::{self, DecodeOptions, Format};
use crate::features::CANONICAL_COUNT;
use crate::kinematics::{self, WorldPositions};
use crate::labels::contact::{self, ContactAnalysis, ContactParams, Locomotion};
use crate::lake::manifest::{self, ManifestRow};
use crate::lake::read::SequenceInfo;
use crate::lake::Lake;
use crate::motion::Take;

/// A take decoded from its source file, with what exports need beside it.
#[derive(Debug, Clone)]
pub struct SourceTake {
    /// The decoded take.
    pub take: Take,
    /// World positions per frame.
    pub world: WorldPositions,
    /// Foot contacts, when the take has a complete canonical joint map.
    pub contact: Option<ContactAnalysis>,
}

/// A take that could not be exported.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct Problem {
    /// `sequences.source_path`.
    pub path: String,
    /// The stage that failed: read, decode, clip, model; or `stage-a` for a clip kept out of
    /// `mg/` on purpose ([`super::STAGE_A`]).
    pub stage: String,
    /// What went wrong.
    pub message: String,
}

/// `problems.csv`: a `path,stage,message` header and one row per problem, in the given order.
pub fn problems_csv(problems: &[Problem]) -> String {
    let mut csv = String::from("path,stage,message\n");
    for p in problems {
        csv.push_str(&format!("{},{},{}\n", super::graph::csv_field(&p.path), p.stage, super::graph::csv_field(&p.message)));
    }
    csv
}

/// What reading the source files again needs from the lake: each take's canonical joints (for
/// foot contacts) and each file's manifest row (what it was read with).
#[derive(Debug, Clone, Default)]
pub struct SourceIndex {
    /// Canonical joint indices by sequence id (`joint_maps`).
    pub joint_maps: HashMap<String, [usize; CANONICAL_COUNT]>,
    /// Manifest rows by file identity (`source_key`).
    pub manifest: BTreeMap<String, ManifestRow>,
}

impl SourceIndex {
    /// Reads both from `lake`.
    pub fn read(lake: &Lake) -> Result<SourceIndex, super::ExportError> {
        Ok(SourceIndex { joint_maps: contact::joint_maps(lake)?, manifest: manifest::read(lake)? })
    }
}

/// Decodes one source file and returns its takes named in `infos` (all from this file).
///
/// The file is read with the options `index` read it with (its manifest row), so a member
/// indexed under raised archive limits, or a take over the default frame limit, reads again.
/// glTF files are sampled at the rate the lake recorded for them, so frame numbers agree with
/// the segments.
pub fn load_file(infos: &[&SequenceInfo], sources: &SourceIndex) -> Result<Vec<(String, SourceTake)>, Problem> {
    let Some(first) = infos.first() else { return Ok(Vec::new()) };
    let path = first.source_path.as_str();
    let joint_maps = &sources.joint_maps;
    let read = sources.manifest.get(&first.source_key).map(ManifestRow::read_options).unwrap_or_default();
    let problem = |stage: &str, message: String| Problem { path: path.to_string(), stage: stage.to_string(), message };
    let format = Format::from_path(Path::new(path)).ok_or_else(|| problem("read", "not a .bvh, .gltf or .glb path".into()))?;
    let member = path.contains("!/");
    let bytes = if member {
        crate::archive::read_member(path, &read.archive).map_err(|e| problem("read", e))?
    } else {
        std::fs::read(path).map_err(|e| problem("read", format!("{e} (source paths are relative to where `motionlake index` ran)")))?
    };
    let hash = blake3::hash(&bytes).to_hex().to_string();
    if !first.content_hash.is_empty() && first.content_hash != hash {
        return Err(problem("read", "the file changed since it was indexed; run `motionlake index` again first".into()));
    }
    let options = DecodeOptions { gltf_fps: if first.fps > 0.0 { first.fps } else { read.decode.gltf_fps }, ..read.decode };
    // Options, so each take moves out once instead of being copied.
    let decoded = if member { decode::decode_member(format, &bytes, &options) } else { decode::decode(format, &bytes, Path::new(path), &options) };
    let mut takes: Vec<Option<Take>> = decoded.map_err(|e| problem("decode", e.to_string()))?.into_iter().map(Some).collect();
    let mut out = Vec::new();
    for info in infos {
        let Some(take) = takes.iter_mut().find(|t| t.as_ref().is_some_and(|t| t.clip == info.clip)).and_then(Option::take) else {
            return Err(problem("decode", format!("the file no longer has animation '{}'", info.clip)));
        };
        if take.motion.frame_count() != info.frame_count {
            return Err(problem("decode", format!("decoded {} frames, the lake says {}", take.motion.frame_count(), info.frame_count)));
        }
        let world = kinematics::world_positions(&take.skeleton, &take.motion);
        let contact = joint_maps.get(&info.sequence_id).and_then(|joints| {
            let loco = Locomotion::from_joints(&take.skeleton, joints, &world, info.fps).ok()?;
            contact::analyse(&loco, &ContactParams::default()).ok()
        });
        out.push((info.sequence_id.clone(), SourceTake { take, world, contact }));
    }
    Ok(out)
}

/// The foot that swings during frames `[start, end)`: the one off the ground clearly longer
/// (1.5×, and at least 3 frames); `None` when neither does or contacts are unknown.
pub fn swinging_foot(contact: Option<&ContactAnalysis>, start: usize, end: usize) -> Option<Side> {
    let c = contact?;
    let swing = |side: usize| c.contact[side].get(start..end.min(c.frames())).map_or(0, |s| s.iter().filter(|on| !**on).count());
    let (left, right) = (swing(0), swing(1));
    if left >= 3 && left as f64 >= 1.5 * right as f64 {
        Some(Side::Left)
    } else if right >= 3 && right as f64 >= 1.5 * left as f64 {
        Some(Side::Right)
    } else {
        None
    }
}

/// Sections of a clip for Morphable Graphs' `<clip>_sections.json`: per foot, its first
/// ground contact inside `[start, end)` as `[first, last]` in clip frames
/// (`LeftFootContact`, `RightFootContact`). Empty when contacts are unknown.
pub fn contact_sections(contact: Option<&ContactAnalysis>, start: usize, end: usize) -> Vec<(String, [usize; 2])> {
    let Some(c) = contact else { return Vec::new() };
    let mut out = Vec::new();
    for (side, name) in [(0, "LeftFootContact"), (1, "RightFootContact")] {
        let Some(frames) = c.contact[side].get(start..end.min(c.frames())) else { continue };
        if let Some(run) = contact::runs(frames).into_iter().find(|r| r.on) {
            out.push((name.to_string(), [run.start, run.end - 1]));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::labels::contact::{FootThresholds, CONTACT_V1};

    fn analysis(left: &[bool], right: &[bool]) -> ContactAnalysis {
        ContactAnalysis {
            fps: 30.0,
            leg_length: 1.0,
            up: [0.0, 1.0, 0.0],
            floor: 0.0,
            contact: [left.to_vec(), right.to_vec()],
            standing: vec![false; left.len()],
            heading: vec![0.0; left.len()],
            ground: vec![[0.0; 2]; left.len()],
            foot_height: [vec![0.0; left.len()], vec![0.0; left.len()]],
            foot_speed: [vec![0.0; left.len()], vec![0.0; left.len()]],
            root_speed: vec![0.0; left.len()],
            thresholds: [FootThresholds::adapted(&CONTACT_V1, 0.0); 2],
        }
    }

    #[test]
    fn the_foot_off_the_ground_longer_swings() {
        let (t, f) = (true, false);
        let a = analysis(&[t, f, f, f, f, t, t, t], &[t, t, t, t, t, t, f, t]);
        assert_eq!(swinging_foot(Some(&a), 0, 8), Some(Side::Left));
        assert_eq!(swinging_foot(Some(&a), 5, 8), None);
        assert_eq!(swinging_foot(None, 0, 8), None);
        assert_eq!(contact_sections(Some(&a), 1, 8), vec![("LeftFootContact".to_string(), [4, 6]), ("RightFootContact".to_string(), [0, 4])]);
    }
}
