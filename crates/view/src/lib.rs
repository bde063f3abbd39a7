//! motionlake's take player: one self-contained HTML page that plays takes as 3D stick figures
//! over their motion images and segment strips, lists a query's segments, and lets a person
//! correct segments and download the corrections as a `labels import` CSV.
//!
//! The page needs no network and no server: CSS, JavaScript (`player.js`, written here), pictures
//! and data are inline, and a Content-Security-Policy forbids every fetch. Positions travel packed
//! ([`pack_positions`]): thinned to at most [`ViewConfig::max_fps`], quantized to 16 bits over the
//! take's bounding box, delta-coded per joint axis and gzipped; the browser unpacks them with its
//! own `DecompressionStream`.
//!
//! Input: a lake written by `motionlake index` (`sequences`, `skeletons`, `frames`,
//! `motion_images`, `joint_maps`), with whatever `labels` and `segments` it has, and the takes or
//! query rows to show ([`ViewInput`]). Output: the page ([`write_view`]), or the player as a
//! fragment for another page ([`player_fragment`], which the run report embeds).
//!
//! What the page does is documented for users in `motionlake view --help`; the data it reads is
//! [`PlayerData`], and `player.js` exposes `window.motionlakePlayer` (state, camera, projection)
//! for tests and scripts.
#![deny(missing_docs)]

use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use arrow_array::{Array, Float32Array, Int32Array, StringArray};
use motionlake_features::features::{CanonicalJoint, MotionImage};
use motionlake_labels::labels::contact;
use motionlake_labels::labels::plot::{self, PICTURE_IMAGE_HEIGHT};
use motionlake_labels::labels::selection::SelectedSegment;
use motionlake_labels::labels::table::{self, SourceRef, LABELS_TABLE};
use motionlake_labels::labels::vocab::{LabelMap, Target, DEFAULT_MAP};
use motionlake_labels::labels::LabelError;
use motionlake_lake::lake::read::{self, column, SequenceInfo};
use motionlake_lake::lake::schema::SEGMENTS_TABLE;
use motionlake_lake::lake::{self, Lake, LakeError};
use motionlake_viz::{html, Canvas};
use serde::Serialize;

/// The player's script, written here (no framework, no CDN).
const PLAYER_JS: &str = include_str!("player.js");
/// The player's style, scoped to `.mlp`.
const PLAYER_CSS: &str = include_str!("player.css");

/// Default frame-rate cap of the packed positions.
pub const DEFAULT_MAX_FPS: f64 = 60.0;
/// Default most takes one page holds.
pub const DEFAULT_MAX_TAKES: usize = 64;
/// Most columns of a take's motion-image picture; longer takes show every n-th frame.
pub const MAX_IMAGE_COLUMNS: usize = 4096;
/// Quantization steps over a take's bounding box (16 bits, with headroom for rounding).
const QUANTUM_STEPS: f64 = 65_000.0;

/// What went wrong building a page.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    /// Reading the lake failed.
    #[error(transparent)]
    Lake(#[from] LakeError),
    /// Reading labels or the label map failed.
    #[error(transparent)]
    Labels(#[from] LabelError),
    /// The request cannot be shown (unknown take, too many takes, a bad setting).
    #[error("{0}")]
    Invalid(String),
    /// Writing the page failed.
    #[error("writing {path}: {message}")]
    Io {
        /// The page.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// How a page is made.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewConfig {
    /// Label sources drawn as strips, in order, in the grammar of [`SourceRef`]
    /// (`auto:contact-v2`, `segments:<model id>`, …). Empty: every source of `labels`, then
    /// every model of `segments`.
    pub labels: Vec<String>,
    /// The label map whose classes colour the strips and whose primitives a correction may use.
    pub label_map: String,
    /// Positions are thinned to at most this rate (every n-th frame); strips keep every frame.
    pub max_fps: f64,
    /// Most takes in one page.
    pub max_takes: usize,
    /// The page's title.
    pub title: String,
}

impl Default for ViewConfig {
    fn default() -> Self {
        ViewConfig { labels: Vec::new(), label_map: DEFAULT_MAP.to_string(), max_fps: DEFAULT_MAX_FPS, max_takes: DEFAULT_MAX_TAKES, title: "motionlake view".into() }
    }
}

impl ViewConfig {
    /// Checks the numbers and that the label map loads.
    pub fn validate(&self) -> Result<LabelMap, ViewError> {
        if !(self.max_fps.is_finite() && self.max_fps >= 1.0 && self.max_fps <= 1000.0) {
            return Err(ViewError::Invalid(format!("--max-fps must be 1 to 1000, not {}", self.max_fps)));
        }
        if self.max_takes == 0 {
            return Err(ViewError::Invalid("--max-takes must be at least 1".into()));
        }
        Ok(LabelMap::load(&self.label_map)?)
    }
}

/// What to show.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ViewInput {
    /// Takes by `sequence_id`, in the order the page lists them.
    pub takes: Vec<String>,
    /// Query rows, listed in the page; their takes are added after `takes`.
    pub selection: Vec<SelectedSegment>,
}

/// What a page holds, for the caller's summary and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ViewSummary {
    /// Takes in the page.
    pub takes: usize,
    /// Strips per take (label sources and models).
    pub strips: usize,
    /// Query rows listed.
    pub listed: usize,
    /// Position frames packed, over all takes.
    pub frames_packed: usize,
    /// Bytes of packed positions (gzip, before base64).
    pub position_bytes: usize,
    /// Bytes of the page (or fragment).
    pub bytes: usize,
    /// Takes the lake had that a page without a selection left out (see [`ViewConfig::max_takes`]).
    pub takes_left_out: usize,
}

/// The data the page's script reads (`<script id="ml-data" type="application/json">`).
#[derive(Debug, Clone, Serialize)]
pub struct PlayerData {
    /// Format of this object.
    pub version: u32,
    /// The page's title.
    pub title: String,
    /// The label map's classes as `(name, "#rrggbb")`, in class order.
    pub legend: Vec<(String, String)>,
    /// Class index of every primitive the map knows (−1: ignored by the map).
    pub class_of: BTreeMap<String, i64>,
    /// Primitives a correction may choose, as the map names them.
    pub primitives: Vec<String>,
    /// The takes.
    pub takes: Vec<TakeData>,
    /// Query rows.
    pub selection: Vec<SelectionRow>,
}

/// One take of [`PlayerData`].
#[derive(Debug, Clone, Serialize)]
pub struct TakeData {
    /// `sequence_id`.
    pub id: String,
    /// `source_path`.
    pub path: String,
    /// glTF animation name or empty.
    pub clip: String,
    /// Frames per second of the take.
    pub fps: f64,
    /// Frames of the take.
    pub frames: usize,
    /// Take frames per packed frame: packed frame `i` is take frame `i × step`.
    pub step: usize,
    /// Packed frames (`frames.div_ceil(step)`).
    pub packed: usize,
    /// Joint names, in `skeletons.joint_index` order.
    pub joints: Vec<String>,
    /// Parent index per joint, −1 for roots.
    pub parents: Vec<i64>,
    /// Side per joint from the canonical joint map: 1 left, 2 right, 0 neither or unmapped.
    pub sides: Vec<u8>,
    /// The joint indices of the left and right feet, when the take is mapped.
    pub feet: Option<[usize; 2]>,
    /// See [`PackedPositions`].
    pub origin: [f64; 3],
    /// See [`PackedPositions`].
    pub quantum: f64,
    /// Packed positions, base64 of gzip ([`PackedPositions::gzip`]).
    pub positions: String,
    /// The motion image as a PNG data URI (rows thinned to 76, columns to at most
    /// [`MAX_IMAGE_COLUMNS`]), when the take has one.
    pub image: Option<String>,
    /// Take frames per image column.
    pub image_step: usize,
    /// The strips.
    pub strips: Vec<StripData>,
}

/// One strip: a label source's or a model's segments of one take.
#[derive(Debug, Clone, Serialize)]
pub struct StripData {
    /// As the user names it: the labels source, or `segments:<model id>`.
    pub name: String,
    /// `labels` or `segments`.
    pub table: String,
    /// `[start, end, primitive, confidence, min_confidence]`, by start frame.
    pub segments: Vec<(usize, usize, String, Option<f32>, Option<f32>)>,
}

/// One listed query row.
#[derive(Debug, Clone, Serialize)]
pub struct SelectionRow {
    /// Index into [`PlayerData::takes`].
    pub take: usize,
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
    /// The row's primitive.
    pub primitive: Option<String>,
    /// The row's confidence.
    pub confidence: Option<f64>,
    /// The row's model or label source.
    pub source: Option<String>,
}

/// Positions as the page receives them: packed frame `i`, joint `j`, axis `a` is
/// `origin[a] + quantum × q`, where `q` (16 bits) is the running sum, modulo 2¹⁶, of channel
/// `3j + a`'s little-endian u16 deltas. Channels are stored one after another, each over all
/// packed frames, so slow joints compress to almost nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedPositions {
    /// Minimum of each axis over the packed frames.
    pub origin: [f64; 3],
    /// Units per quantization step.
    pub quantum: f64,
    /// Packed frames.
    pub frames: usize,
    /// The deltas, gzipped.
    pub gzip: Vec<u8>,
}

/// Packs `xyz` (`frames × joints × 3`, take order) keeping every `step`-th frame.
pub fn pack_positions(xyz: &[f32], joints: usize, frames: usize, step: usize) -> Result<PackedPositions, ViewError> {
    let step = step.max(1);
    let width = joints * 3;
    if xyz.len() != frames * width {
        return Err(ViewError::Invalid(format!("positions hold {} values, not {frames} frames × {joints} joints × 3", xyz.len())));
    }
    let packed = frames.div_ceil(step);
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for v in 0..packed {
        for (c, &x) in xyz[v * step * width..(v * step + 1) * width].iter().enumerate() {
            if x.is_finite() {
                lo[c % 3] = lo[c % 3].min(f64::from(x));
                hi[c % 3] = hi[c % 3].max(f64::from(x));
            }
        }
    }
    let origin = lo.map(|l| if l.is_finite() { l } else { 0.0 });
    let extent = (0..3).map(|a| hi[a] - origin[a]).filter(|e| e.is_finite()).fold(0.0, f64::max);
    let quantum = if extent > 0.0 { extent / QUANTUM_STEPS } else { 1e-6 };
    let mut raw = Vec::with_capacity(packed * width * 2);
    for c in 0..width {
        let mut previous = 0u16;
        for v in 0..packed {
            let x = f64::from(xyz[v * step * width + c]);
            // A non-finite value (a broken take) is drawn at the origin rather than failing the page.
            let q = if x.is_finite() { ((x - origin[c % 3]) / quantum).round().clamp(0.0, 65_535.0) as u16 } else { 0 };
            raw.extend_from_slice(&q.wrapping_sub(previous).to_le_bytes());
            previous = q;
        }
    }
    let mut encoder = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::new(6));
    encoder.write_all(&raw).and_then(|_| encoder.try_finish()).map_err(|e| ViewError::Invalid(format!("packing positions: {e}")))?;
    let gzip = encoder.finish().map_err(|e| ViewError::Invalid(format!("packing positions: {e}")))?;
    Ok(PackedPositions { origin, quantum, frames: packed, gzip })
}

/// Take frames per packed frame for a take at `fps` under a cap of `max_fps`.
pub fn position_step(fps: f64, max_fps: f64) -> usize {
    if !(fps.is_finite() && fps > 0.0 && max_fps > 0.0) {
        return 1;
    }
    // 120 fps under 60 is every 2nd frame; 100 fps under 60 is every 2nd too (50 fps). A frame
    // time printed as 0.008333 is 120.0005 fps, which must not fall to every 3rd.
    ((fps / max_fps) * (1.0 - 1e-4)).ceil().max(1.0) as usize
}

/// `rgb` as `#rrggbb`.
fn hex(rgb: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", rgb[0], rgb[1], rgb[2])
}

/// The take's motion image as a PNG data URI, every `step`-th column.
fn image_uri(image: MotionImage) -> Result<(String, usize), ViewError> {
    let image = plot::thin_rows(image, PICTURE_IMAGE_HEIGHT);
    let step = image.frames.div_ceil(MAX_IMAGE_COLUMNS).max(1);
    let columns = image.frames.div_ceil(step);
    let mut canvas = Canvas::new(columns.max(1), image.height.max(1));
    for x in 0..columns {
        let column = image.column(x * step);
        for (y, rgb) in column.chunks_exact(3).enumerate() {
            canvas.put(x, y, [rgb[0], rgb[1], rgb[2]]);
        }
    }
    let uri = canvas.png_data_uri().map_err(|e| ViewError::Invalid(format!("motion image picture: {e}")))?;
    Ok((uri, step))
}

/// A strip row before it is cut per take.
type StripRows = BTreeMap<String, BTreeMap<String, Vec<(usize, usize, String, Option<f32>, Option<f32>)>>>;

/// Every source of `table` (`labels` by `source`, `segments` by `model_id`) with its rows of the
/// takes in `wanted`, each take's rows by start frame.
fn strip_rows(lake: &Lake, table: &str, wanted: &HashSet<String>) -> Result<StripRows, ViewError> {
    let by = if table == SEGMENTS_TABLE { "model_id" } else { "source" };
    let mut out: StripRows = BTreeMap::new();
    for b in lake.read_table(table)? {
        let id = column::<StringArray>(&b, table, "sequence_id")?;
        let source = column::<StringArray>(&b, table, by)?;
        let primitive = column::<StringArray>(&b, table, "primitive")?;
        let start = column::<Int32Array>(&b, table, "start_frame")?;
        let end = column::<Int32Array>(&b, table, "end_frame")?;
        let confidence = b.column_by_name("confidence").and_then(|c| c.as_any().downcast_ref::<Float32Array>());
        let min_confidence = b.column_by_name("min_confidence").and_then(|c| c.as_any().downcast_ref::<Float32Array>());
        let value = |a: Option<&Float32Array>, i: usize| a.filter(|a| a.is_valid(i)).map(|a| a.value(i));
        for i in 0..b.num_rows() {
            if !wanted.contains(id.value(i)) {
                continue;
            }
            let (s, e) = (start.value(i).max(0) as usize, end.value(i).max(0) as usize);
            let row = (s, e, read::text(primitive, i), value(confidence, i), value(min_confidence, i));
            out.entry(read::text(source, i)).or_default().entry(read::text(id, i)).or_default().push(row);
        }
    }
    for takes in out.values_mut() {
        for rows in takes.values_mut() {
            rows.sort_by_key(|r| (r.0, r.1));
        }
    }
    Ok(out)
}

/// The strips to draw, as (display name, table, source value), in the configured order.
fn strip_sources(lake: &Lake, config: &ViewConfig, labels: &StripRows, models: &StripRows) -> Result<Vec<(String, String, String)>, ViewError> {
    let named = |table: &str, source: &str| {
        let shown = if table == SEGMENTS_TABLE { SourceRef::in_table(table, source).to_string() } else { source.to_string() };
        (shown, table.to_string(), source.to_string())
    };
    if config.labels.is_empty() {
        let mut all: Vec<_> = labels.keys().map(|s| named(LABELS_TABLE, s)).collect();
        all.extend(models.keys().map(|s| named(SEGMENTS_TABLE, s)));
        return Ok(all);
    }
    let mut out = Vec::new();
    for spec in &config.labels {
        // The one grammar and matching of label sources (prefixes, `*`), with its messages.
        let (resolved, _) = table::read_source_rows(lake, &SourceRef::parse(spec))?;
        let strip = named(&resolved.table, &resolved.source);
        if !out.contains(&strip) {
            out.push(strip);
        }
    }
    Ok(out)
}

/// Builds the page's data.
pub fn player_data(lake: &Lake, input: &ViewInput, config: &ViewConfig) -> Result<(PlayerData, ViewSummary), ViewError> {
    let map = config.validate()?;
    let sequences = read::sequences_by_id(lake)?;
    let mut ids: Vec<String> = Vec::new();
    for id in input.takes.iter().chain(input.selection.iter().map(|s| &s.sequence_id)) {
        if !ids.contains(id) {
            ids.push(id.clone());
        }
    }
    let mut summary = ViewSummary::default();
    if ids.is_empty() {
        let mut ok: Vec<&SequenceInfo> = sequences.values().filter(|s| s.ok && s.frame_count > 0).collect();
        ok.sort_by(|a, b| (&a.source_path, &a.clip).cmp(&(&b.source_path, &b.clip)));
        summary.takes_left_out = ok.len().saturating_sub(config.max_takes);
        ids = ok.into_iter().take(config.max_takes).map(|s| s.sequence_id.clone()).collect();
    } else if ids.len() > config.max_takes {
        return Err(ViewError::Invalid(format!("{} takes asked for, more than the limit of {}; narrow the query or raise --max-takes", ids.len(), config.max_takes)));
    }
    let mut infos = Vec::with_capacity(ids.len());
    for id in &ids {
        match sequences.get(id) {
            Some(s) if s.ok && s.frame_count > 0 => infos.push(s),
            Some(s) => return Err(ViewError::Invalid(format!("take {id} ({}) has no frames to show: it failed to index", s.source_path))),
            None => return Err(ViewError::Invalid(format!("no take has sequence_id '{id}'"))),
        }
    }
    let wanted: HashSet<String> = ids.iter().cloned().collect();
    let mut positions = read::positions(lake, Some(&wanted))?;
    let skeletons = read::skeletons(lake)?;
    let mut images = read::motion_images(lake, Some(&wanted))?;
    let joint_maps = contact::joint_maps(lake)?;
    let labels = strip_rows(lake, LABELS_TABLE, &wanted)?;
    let models = strip_rows(lake, SEGMENTS_TABLE, &wanted)?;
    let sources = strip_sources(lake, config, &labels, &models)?;
    summary.strips = sources.len();

    let mut takes = Vec::with_capacity(infos.len());
    let mut index_of = HashMap::new();
    for info in infos {
        let id = &info.sequence_id;
        let skeleton = skeletons.get(&info.skeleton_id).ok_or_else(|| ViewError::Invalid(format!("take {id}: skeleton {} is not in the lake", info.skeleton_id)))?;
        let world = positions.remove(id).ok_or_else(|| ViewError::Invalid(format!("take {id} ({}) has no rows in frames", info.source_path)))?;
        if world.joint_count != skeleton.len() {
            return Err(ViewError::Invalid(format!("take {id}: frames hold {} joints, its skeleton {}", world.joint_count, skeleton.len())));
        }
        let frames = world.xyz.len() / (world.joint_count * 3).max(1);
        let step = position_step(info.fps, config.max_fps);
        let packed = pack_positions(&world.xyz, world.joint_count, frames, step)?;
        let mut sides = vec![0u8; skeleton.len()];
        let mut feet = None;
        if let Some(m) = joint_maps.get(id) {
            for (c, &j) in CanonicalJoint::ALL.iter().zip(m.iter()) {
                let side = if c.id().starts_with("left_") { 1 } else if c.id().starts_with("right_") { 2 } else { 0 };
                if let Some(s) = sides.get_mut(j) {
                    *s = side;
                }
            }
            let foot = |c: CanonicalJoint| CanonicalJoint::ALL.iter().position(|&x| x == c).map(|k| m[k]);
            if let (Some(l), Some(r)) = (foot(CanonicalJoint::LeftFoot), foot(CanonicalJoint::RightFoot)) {
                feet = Some([l, r]);
            }
        }
        let (image, image_step) = match images.remove(id) {
            Some(image) if image.frames > 0 => {
                let (uri, step) = image_uri(image)?;
                (Some(uri), step)
            }
            _ => (None, 1),
        };
        let strips = sources
            .iter()
            .map(|(name, table, source)| {
                let rows = if table == SEGMENTS_TABLE { &models } else { &labels };
                let segments = rows.get(source).and_then(|t| t.get(id)).cloned().unwrap_or_default();
                StripData { name: name.clone(), table: table.clone(), segments }
            })
            .collect();
        summary.frames_packed += packed.frames;
        summary.position_bytes += packed.gzip.len();
        index_of.insert(id.clone(), takes.len());
        takes.push(TakeData {
            id: id.clone(),
            path: info.source_path.clone(),
            clip: info.clip.clone(),
            fps: info.fps,
            frames,
            step,
            packed: packed.frames,
            joints: skeleton.joints.iter().map(|j| j.name.clone()).collect(),
            parents: skeleton.joints.iter().map(|j| j.parent.map_or(-1, |p| p as i64)).collect(),
            sides,
            feet,
            origin: packed.origin,
            quantum: packed.quantum,
            positions: html::base64(&packed.gzip),
            image,
            image_step,
            strips,
        });
    }
    let selection: Vec<SelectionRow> = input
        .selection
        .iter()
        .filter_map(|s| {
            Some(SelectionRow { take: *index_of.get(&s.sequence_id)?, start: s.start_frame, end: s.end_frame, primitive: s.primitive.clone(), confidence: s.confidence, source: s.source.clone() })
        })
        .collect();
    summary.takes = takes.len();
    summary.listed = selection.len();
    let legend = map.legend().into_iter().map(|(name, rgb)| (name.to_string(), hex(rgb))).collect();
    let class_of = map
        .primitives()
        .map(|p| {
            let class = match map.map(p) {
                Some(Target::Class(c)) => c as i64,
                _ => -1,
            };
            (p.to_string(), class)
        })
        .collect();
    let primitives = map.primitives().map(str::to_string).collect();
    Ok((PlayerData { version: 1, title: config.title.clone(), legend, class_of, primitives, takes, selection }, summary))
}

/// The player as a fragment of another page: its style, its element, its data and its script.
pub fn player_fragment(lake: &Lake, input: &ViewInput, config: &ViewConfig) -> Result<(String, ViewSummary), ViewError> {
    let (data, mut summary) = player_data(lake, input, config)?;
    let json = serde_json::to_string(&data).map_err(|e| ViewError::Invalid(format!("player data: {e}")))?;
    let fragment = format!(
        "<style>{PLAYER_CSS}</style>\n<div id=\"ml-player\" class=\"mlp\"></div>\n<script type=\"application/json\" id=\"ml-data\">{}</script>\n<script>{PLAYER_JS}</script>\n",
        html::script_json(&json)
    );
    summary.bytes = fragment.len();
    Ok((fragment, summary))
}

/// The whole page: [`player_fragment`] in a document whose Content-Security-Policy allows no
/// request at all (inline script and style, `data:` pictures only).
pub fn page_html(lake: &Lake, input: &ViewInput, config: &ViewConfig) -> Result<(String, ViewSummary), ViewError> {
    let (fragment, mut summary) = player_fragment(lake, input, config)?;
    let page = format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data: blob:\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>{}</title></head>\n<body>\n{fragment}</body></html>\n",
        html::escape(&config.title)
    );
    summary.bytes = page.len();
    Ok((page, summary))
}

/// Writes [`page_html`] to `path`, atomically (a reader never sees half a page).
pub fn write_view(lake: &Lake, input: &ViewInput, config: &ViewConfig, path: &Path) -> Result<ViewSummary, ViewError> {
    let (page, summary) = page_html(lake, input, config)?;
    lake::write_atomic(path, page.as_bytes()).map_err(|e| ViewError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read as _;

    /// The inverse of [`pack_positions`], as `player.js` does it.
    fn unpack(p: &PackedPositions, joints: usize) -> Vec<f64> {
        let mut raw = Vec::new();
        flate2::read::GzDecoder::new(&p.gzip[..]).read_to_end(&mut raw).unwrap();
        let deltas: Vec<u16> = raw.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        let width = joints * 3;
        let mut out = vec![0.0; p.frames * width];
        for c in 0..width {
            let mut q = 0u16;
            for v in 0..p.frames {
                q = q.wrapping_add(deltas[c * p.frames + v]);
                out[v * width + c] = p.origin[c % 3] + p.quantum * f64::from(q);
            }
        }
        out
    }

    #[test]
    fn packed_positions_come_back_within_half_a_step() {
        let (joints, frames) = (3, 7);
        let xyz: Vec<f32> = (0..frames * joints * 3).map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.173).collect();
        for step in [1, 2, 3] {
            let p = pack_positions(&xyz, joints, frames, step).unwrap();
            assert_eq!(p.frames, frames.div_ceil(step));
            let back = unpack(&p, joints);
            for v in 0..p.frames {
                for c in 0..joints * 3 {
                    let want = f64::from(xyz[v * step * joints * 3 + c]);
                    assert!((back[v * joints * 3 + c] - want).abs() <= p.quantum / 2.0 + 1e-9, "step {step}, frame {v}, channel {c}");
                }
            }
        }
        assert!(pack_positions(&xyz[1..], joints, frames, 1).is_err(), "a short buffer is refused");
    }

    #[test]
    fn steps_cap_the_rate() {
        assert_eq!(position_step(120.0, 60.0), 2);
        assert_eq!(position_step(60.0, 60.0), 1);
        assert_eq!(position_step(1.0 / 0.008333, 60.0), 2);
        assert_eq!(position_step(100.0, 60.0), 2);
        assert_eq!(position_step(30.0, 60.0), 1);
        assert_eq!(position_step(240.0, 60.0), 4);
        assert_eq!(position_step(f64::NAN, 60.0), 1);
    }
}
