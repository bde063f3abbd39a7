//! Typed readers for the tables `index` writes, for later stages (features, labels, models).
//!
//! They read the published snapshot through [`Lake::read_table`], so they see exactly what
//! DuckDB or polars would see by glob.

use std::collections::{HashMap, HashSet};

use arrow_array::{Array, Float32Array, Float64Array, Int32Array, Int64Array, ListArray, RecordBatch, StringArray};

use super::{Lake, LakeError};
use crate::kinematics::WorldPositions;
use crate::motion::{Channel, Joint, Skeleton};

/// One `sequences` row, the columns later stages need.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequenceInfo {
    /// Stable take id.
    pub sequence_id: String,
    /// Path as crawled.
    pub source_path: String,
    /// The file's identity ([`crate::crawl::source_key`]).
    pub source_key: String,
    /// glTF animation name or empty.
    pub clip: String,
    /// 'bvh' or 'gltf'.
    pub format: String,
    /// True when status is 'ok'.
    pub ok: bool,
    /// Frames (0 for failed takes).
    pub frame_count: usize,
    /// Frames per second (0 for failed takes).
    pub fps: f64,
    /// Key into `skeletons` (empty for failed takes).
    pub skeleton_id: String,
    /// BLAKE3 of the source file (empty when it could not be read): later stages tell a changed
    /// take from one they already processed by it.
    pub content_hash: String,
    /// Mean thigh-to-ankle length in file units, when the take is mapped.
    pub leg_length: Option<f64>,
}

impl SequenceInfo {
    /// How people name the take: its path, then its clip where it has one (`path clip`). What
    /// `--sequence` patterns and `eval --group-by` match against, and what reports print.
    pub fn display_name(&self) -> String {
        if self.clip.is_empty() {
            self.source_path.clone()
        } else {
            format!("{} {}", self.source_path, self.clip)
        }
    }
}

fn bad(table: &str, what: &str) -> LakeError {
    LakeError::Corrupt { table: table.to_string(), message: what.to_string() }
}

/// Column `name` of `batch` as array type `T`; a missing or mistyped column is a corrupt table.
pub fn column<'a, T: 'static>(batch: &'a RecordBatch, table: &str, name: &str) -> Result<&'a T, LakeError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| bad(table, &format!("column '{name}' is missing or has the wrong type")))
}

/// Row `i` of a string column, with null read as the empty string.
pub fn text(a: &StringArray, i: usize) -> String {
    if a.is_valid(i) {
        a.value(i).to_string()
    } else {
        String::new()
    }
}

/// The ids in the `skeletons` table.
pub fn skeleton_ids(lake: &Lake) -> Result<HashSet<String>, LakeError> {
    let mut out = HashSet::new();
    for b in lake.read_table("skeletons")? {
        let ids = column::<StringArray>(&b, "skeletons", "skeleton_id")?;
        out.extend((0..b.num_rows()).map(|i| text(ids, i)));
    }
    Ok(out)
}

/// Every take in the lake by `sequence_id`.
pub fn sequences_by_id(lake: &Lake) -> Result<std::collections::BTreeMap<String, SequenceInfo>, LakeError> {
    Ok(sequences(lake)?.into_iter().map(|s| (s.sequence_id.clone(), s)).collect())
}

/// Every take in the lake, sorted by `sequence_id`.
pub fn sequences(lake: &Lake) -> Result<Vec<SequenceInfo>, LakeError> {
    let mut out = Vec::new();
    for b in lake.read_table("sequences")? {
        let t = "sequences";
        let id = column::<StringArray>(&b, t, "sequence_id")?;
        let path = column::<StringArray>(&b, t, "source_path")?;
        let keys = SourceKeys::of(&b, t)?;
        let clip = column::<StringArray>(&b, t, "clip")?;
        let format = column::<StringArray>(&b, t, "format")?;
        let status = column::<StringArray>(&b, t, "status")?;
        let frames = column::<Int64Array>(&b, t, "frame_count")?;
        let fps = column::<Float64Array>(&b, t, "fps")?;
        let skel = column::<StringArray>(&b, t, "skeleton_id")?;
        let hash = column::<StringArray>(&b, t, "content_hash")?;
        let leg = column::<Float64Array>(&b, t, "leg_length")?;
        for i in 0..b.num_rows() {
            let ok = status.value(i) == "ok";
            out.push(SequenceInfo {
                sequence_id: text(id, i),
                source_path: text(path, i),
                source_key: keys.key(i).0,
                clip: text(clip, i),
                format: text(format, i),
                ok,
                frame_count: if frames.is_valid(i) { frames.value(i).max(0) as usize } else { 0 },
                fps: if fps.is_valid(i) { fps.value(i) } else { 0.0 },
                skeleton_id: text(skel, i),
                content_hash: text(hash, i),
                leg_length: leg.is_valid(i).then(|| leg.value(i)).filter(|v| v.is_finite() && *v > 0.0),
            });
        }
    }
    out.sort_by(|a, b| a.sequence_id.cmp(&b.sequence_id));
    Ok(out)
}

/// The `source_key` column of a `sequences` or `manifest` batch. Part files written before it
/// existed lack it; their keys follow from `root` and `source_path` as a crawl makes them today.
pub(crate) struct SourceKeys<'a> {
    recorded: Option<&'a StringArray>,
    root: &'a StringArray,
    path: &'a StringArray,
}

impl<'a> SourceKeys<'a> {
    pub(crate) fn of(batch: &'a RecordBatch, table: &str) -> Result<SourceKeys<'a>, LakeError> {
        Ok(SourceKeys {
            recorded: batch.column_by_name("source_key").and_then(|c| c.as_any().downcast_ref::<StringArray>()),
            root: column::<StringArray>(batch, table, "root")?,
            path: column::<StringArray>(batch, table, "source_path")?,
        })
    }

    /// Row `i`'s key, and whether it was recorded (false: derived from an old row).
    pub(crate) fn key(&self, i: usize) -> (String, bool) {
        match self.recorded.filter(|c| c.is_valid(i) && !c.value(i).is_empty()) {
            Some(c) => (c.value(i).to_string(), true),
            None => (crate::crawl::recorded_source_key(&text(self.root, i), &text(self.path, i)), false),
        }
    }
}

/// What identifies one `sequences` row, for the index commit: where it is, what it is, and
/// whether its identity was recorded or is derived from a row older than identities.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TakeIdentity {
    /// Its id.
    pub sequence_id: String,
    /// `source_path`.
    pub source_path: String,
    /// `root`.
    pub root: String,
    /// `source_key` (derived when not recorded).
    pub source_key: String,
    /// False for a row written before `source_key` existed.
    pub key_recorded: bool,
    /// `clip`.
    pub clip: String,
    /// `skeleton_id` (empty when none).
    pub skeleton_id: String,
}

/// The identity columns of every `sequences` row, in table order.
pub fn take_identities(lake: &Lake) -> Result<Vec<TakeIdentity>, LakeError> {
    let t = "sequences";
    let mut out = Vec::new();
    for b in lake.read_table(t)? {
        let id = column::<StringArray>(&b, t, "sequence_id")?;
        let keys = SourceKeys::of(&b, t)?;
        let clip = column::<StringArray>(&b, t, "clip")?;
        let skel = column::<StringArray>(&b, t, "skeleton_id")?;
        for i in 0..b.num_rows() {
            let (source_key, key_recorded) = keys.key(i);
            out.push(TakeIdentity {
                sequence_id: text(id, i),
                source_path: text(keys.path, i),
                root: text(keys.root, i),
                source_key,
                key_recorded,
                clip: text(clip, i),
                skeleton_id: text(skel, i),
            });
        }
    }
    Ok(out)
}

fn xyz(list: &ListArray, i: usize) -> Option<[f64; 3]> {
    if !list.is_valid(i) {
        return None;
    }
    let v = list.value(i);
    let v = v.as_any().downcast_ref::<Float64Array>()?;
    (v.len() == 3).then(|| [v.value(0), v.value(1), v.value(2)])
}

/// Every skeleton in the lake, by `skeleton_id`, rebuilt as the decoder produced it.
pub fn skeletons(lake: &Lake) -> Result<HashMap<String, Skeleton>, LakeError> {
    let mut rows: HashMap<String, Vec<(i32, Joint)>> = HashMap::new();
    let t = "skeletons";
    for b in lake.read_table(t)? {
        let id = column::<StringArray>(&b, t, "skeleton_id")?;
        let index = column::<Int32Array>(&b, t, "joint_index")?;
        let name = column::<StringArray>(&b, t, "joint_name")?;
        let parent = column::<Int32Array>(&b, t, "parent_index")?;
        let offset = column::<ListArray>(&b, t, "offset")?;
        let end = column::<ListArray>(&b, t, "end_site_offset")?;
        let channels = column::<StringArray>(&b, t, "channels")?;
        for i in 0..b.num_rows() {
            let joint = Joint {
                name: text(name, i),
                parent: parent.is_valid(i).then(|| parent.value(i).max(0) as usize),
                offset: xyz(offset, i).ok_or_else(|| bad(t, "offset is not 3 values"))?,
                end_site: xyz(end, i),
                channels: text(channels, i).split_whitespace().filter_map(Channel::from_name).collect(),
            };
            rows.entry(text(id, i)).or_default().push((index.value(i), joint));
        }
    }
    let mut out = HashMap::new();
    for (id, mut joints) in rows {
        joints.sort_by_key(|(i, _)| *i);
        let ordered = joints.iter().enumerate().all(|(k, (i, j))| *i as usize == k && j.parent.is_none_or(|p| p < k));
        if !ordered {
            return Err(bad(t, &format!("skeleton {id}: joint indices are not 0..n with parents first")));
        }
        out.insert(id, Skeleton { joints: joints.into_iter().map(|(_, j)| j).collect() });
    }
    Ok(out)
}


/// The float lists of `column` in `table`, per take and sorted by frame, checked to be frames
/// 0..n of `width` values each (`None`: every frame as long as the first).
fn lists_per_take(
    lake: &Lake,
    table: &str,
    column_name: &str,
    width: Option<usize>,
    wanted: Option<&HashSet<String>>,
) -> Result<HashMap<String, (usize, Vec<f32>)>, LakeError> {
    let mut parts: HashMap<String, Vec<(i32, Vec<f32>)>> = HashMap::new();
    for b in lake.read_table(table)? {
        let id = column::<StringArray>(&b, table, "sequence_id")?;
        let frame = column::<Int32Array>(&b, table, "frame")?;
        let list = column::<ListArray>(&b, table, column_name)?;
        let values = list.values().as_any().downcast_ref::<Float32Array>().ok_or_else(|| bad(table, &format!("{column_name} is not float32")))?;
        let offsets = list.value_offsets();
        for i in 0..b.num_rows() {
            let sid = id.value(i);
            if wanted.is_some_and(|w| !w.contains(sid)) {
                continue;
            }
            let (s, e) = (offsets[i] as usize, offsets[i + 1] as usize);
            parts.entry(sid.to_string()).or_default().push((frame.value(i), values.values()[s..e].to_vec()));
        }
    }
    let mut out = HashMap::new();
    for (id, mut frames) in parts {
        frames.sort_by_key(|(f, _)| *f);
        let per_frame = width.unwrap_or_else(|| frames.first().map_or(0, |(_, v)| v.len()));
        if frames.iter().enumerate().any(|(k, (f, v))| *f as usize != k || v.len() != per_frame) {
            return Err(bad(table, &format!("take {id}: frames are not 0..n of {per_frame} values each")));
        }
        let n = frames.len();
        out.insert(id, (n, frames.into_iter().flat_map(|(_, v)| v).collect()));
    }
    Ok(out)
}

/// World positions per take from `frames`, for the takes in `wanted` (all when `None`).
pub fn positions(lake: &Lake, wanted: Option<&HashSet<String>>) -> Result<HashMap<String, WorldPositions>, LakeError> {
    let lists = lists_per_take(lake, "frames", "positions", None, wanted)?;
    Ok(lists
        .into_iter()
        .map(|(id, (frames, xyz))| {
            let joint_count = (xyz.len() / 3).checked_div(frames).unwrap_or(0);
            (id, WorldPositions { joint_count, xyz })
        })
        .collect())
}

/// The motion image of one take from `motion_images`, or `None` when the take has none.
pub fn motion_image(lake: &Lake, sequence_id: &str) -> Result<Option<crate::features::MotionImage>, LakeError> {
    let wanted = HashSet::from([sequence_id.to_string()]);
    Ok(motion_images(lake, Some(&wanted))?.remove(sequence_id))
}

/// The motion images of the takes in `wanted` (all when `None`), by `sequence_id`, in one pass
/// over `motion_images`.
pub fn motion_images(lake: &Lake, wanted: Option<&HashSet<String>>) -> Result<HashMap<String, crate::features::MotionImage>, LakeError> {
    let t = "motion_images";
    let batches = lake.read_columns(t, &["sequence_id", "frame", "pixels"])?;
    // Per take: (frame, batch, row); the bytes are copied once, into the take's image.
    let mut rows: HashMap<&str, Vec<(i32, usize, usize)>> = HashMap::new();
    let mut columns = Vec::with_capacity(batches.len());
    for b in &batches {
        columns.push((column::<StringArray>(b, t, "sequence_id")?, column::<Int32Array>(b, t, "frame")?, column::<arrow_array::BinaryArray>(b, t, "pixels")?));
    }
    for (k, (id, frame, _)) in columns.iter().enumerate() {
        for i in 0..id.len() {
            let sid = id.value(i);
            if wanted.is_some_and(|w| !w.contains(sid)) {
                continue;
            }
            rows.entry(sid).or_default().push((frame.value(i), k, i));
        }
    }
    let mut out = HashMap::with_capacity(rows.len());
    for (id, mut take) in rows {
        take.sort_unstable_by_key(|&(f, _, _)| f);
        let pixels_of = |&(_, k, i): &(i32, usize, usize)| columns[k].2.value(i);
        let bytes = take.first().map_or(0, |r| pixels_of(r).len());
        if bytes == 0 || bytes % 3 != 0 || take.iter().enumerate().any(|(n, r)| r.0 as usize != n || pixels_of(r).len() != bytes) {
            return Err(bad(t, &format!("take {id}: frames are not 0..n of equal height")));
        }
        let mut pixels = Vec::with_capacity(take.len() * bytes);
        for r in &take {
            pixels.extend_from_slice(pixels_of(r));
        }
        out.insert(id.to_string(), crate::features::MotionImage { height: bytes / 3, frames: take.len(), pixels });
    }
    Ok(out)
}

/// How a take's motion image was made (the `sequences.image_*` columns).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageInfo {
    /// Rows (H).
    pub height: usize,
    /// Local frame name (`body`, `root`, `heading`).
    pub frame: String,
    /// Scaling mode name (`per_take`, `dataset`).
    pub scaling: String,
    /// Per-axis minimum and maximum of the scaling.
    pub min: [f32; 3],
    /// See `min`.
    pub max: [f32; 3],
}

/// The image settings of every mapped take, by `sequence_id`.
pub fn image_infos(lake: &Lake) -> Result<HashMap<String, ImageInfo>, LakeError> {
    let t = "sequences";
    let mut out = HashMap::new();
    for b in lake.read_table(t)? {
        let id = column::<StringArray>(&b, t, "sequence_id")?;
        let height = column::<Int32Array>(&b, t, "image_height")?;
        let frame = column::<StringArray>(&b, t, "image_frame")?;
        let scaling = column::<StringArray>(&b, t, "image_scaling")?;
        let min = column::<ListArray>(&b, t, "image_min")?;
        let max = column::<ListArray>(&b, t, "image_max")?;
        let triple = |l: &ListArray, i: usize| -> Option<[f32; 3]> {
            let v = l.value(i);
            let v = v.as_any().downcast_ref::<Float64Array>()?;
            (v.len() == 3).then(|| [v.value(0) as f32, v.value(1) as f32, v.value(2) as f32])
        };
        for i in 0..b.num_rows() {
            if !height.is_valid(i) || !frame.is_valid(i) || !scaling.is_valid(i) || !min.is_valid(i) || !max.is_valid(i) {
                continue;
            }
            let (Some(lo), Some(hi)) = (triple(min, i), triple(max, i)) else {
                return Err(bad(t, &format!("take {}: image_min/image_max are not 3 float64 values", id.value(i))));
            };
            out.insert(
                id.value(i).to_string(),
                ImageInfo { height: height.value(i).max(0) as usize, frame: frame.value(i).to_string(), scaling: scaling.value(i).to_string(), min: lo, max: hi },
            );
        }
    }
    Ok(out)
}

/// The canonical positions of every mapped take (from `motion_images.local_positions`, with the
/// leg length and local frame recorded in `sequences`), by `sequence_id`.
pub fn canonical_positions(lake: &Lake) -> Result<HashMap<String, crate::features::CanonicalPositions>, LakeError> {
    canonical_positions_of(lake, None)
}

/// [`canonical_positions`] of the `wanted` takes only (all when `None`).
pub fn canonical_positions_of(lake: &Lake, wanted: Option<&HashSet<String>>) -> Result<HashMap<String, crate::features::CanonicalPositions>, LakeError> {
    use crate::features::{CanonicalPositions, LocalFrame};
    let mut info: HashMap<String, (f32, LocalFrame)> = HashMap::new();
    for b in lake.read_table("sequences")? {
        let t = "sequences";
        let id = column::<StringArray>(&b, t, "sequence_id")?;
        let leg = column::<Float64Array>(&b, t, "leg_length")?;
        let frame = column::<StringArray>(&b, t, "image_frame")?;
        for i in 0..b.num_rows() {
            let f = match frame.is_valid(i).then(|| frame.value(i)) {
                Some("root") => LocalFrame::Root,
                Some("body") => LocalFrame::Body,
                Some("heading") => LocalFrame::Heading,
                _ => continue,
            };
            info.insert(id.value(i).to_string(), (if leg.is_valid(i) { leg.value(i) as f32 } else { 0.0 }, f));
        }
    }
    let t = "motion_images";
    let lists = lists_per_take(lake, t, "local_positions", Some(crate::features::CANONICAL_COUNT * 3), wanted)?;
    let mut out = HashMap::new();
    for (id, (frames, xyz)) in lists {
        let Some(&(leg_length, frame)) = info.get(&id) else {
            return Err(bad(t, &format!("take {id} has images but no image_frame in sequences")));
        };
        out.insert(id, CanonicalPositions { frames, xyz, frame, leg_length });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_take_is_named_by_its_path_and_clip() {
        let bvh = SequenceInfo { sequence_id: "a".into(), source_path: "cmu/01_01.bvh".into(), ..SequenceInfo::default() };
        assert_eq!(bvh.display_name(), "cmu/01_01.bvh", "no trailing space without a clip");
        let gltf = SequenceInfo { clip: "Walk".into(), source_path: "rig.glb".into(), ..bvh };
        assert_eq!(gltf.display_name(), "rig.glb Walk");
    }
}
