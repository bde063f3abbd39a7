//! glTF 2.0 binary (GLB) writer: a frame range of a take as a skinned animation that three.js'
//! `GLTFLoader`, Blender and game engines open.
//!
//! What is written (one scene, one skin, one mesh, one animation):
//! - **Joints**: one node per skeleton joint, in skeleton order (node `j` is joint `j`, so the
//!   lake's `frames.positions` joint order holds), with the joint's name, the hierarchy as
//!   `children`, and the rest pose as its TRS: `translation` = the joint's OFFSET, no rotation,
//!   no scale. Roots are the scene's nodes.
//! - **Skin**: every joint, with `inverseBindMatrices` of that rest pose (a translation by minus
//!   each joint's rest world position); `skeleton` is the root when there is one.
//! - **Mesh**: a thin octahedron along every bone (parent joint to child joint, and a joint to its
//!   End Site), bound rigidly to the bone's parent joint (`JOINTS_0` / `WEIGHTS_0`), in the bind
//!   pose, so Blender imports an armature with a mesh and three.js draws a figure. A skeleton
//!   with no bone of any length gets one small octahedron at its first joint.
//! - **Animation**: named after the clip; times from 0 at the take's fps (`frame / fps`, f32),
//!   LINEAR samplers. Every joint gets a rotation channel (unit quaternions, each on the
//!   hemisphere of the previous frame's so players interpolate the short way); a translation
//!   channel where the local translation departs from the OFFSET in some frame of the range (a
//!   BVH joint with position channels, a moving root); a scale channel where the take has scales
//!   (glTF sources) that differ from 1 in the range.
//!
//! Units: the file's own, as everywhere in motionlake (the [`crate::motion`] conventions): a CMU
//! BVH clip is in centimetres, a glTF source's in metres. glTF says metres, so a centimetre clip
//! looks 100 times too large in Blender (scale it by 0.01 on import, or in the engine). The up
//! axis is the file's too (Y for every source seen so far, which is also glTF's). `asset.extras`
//! says so, and the scene's `extras` carry what the caller gives (source file, frame range).
//!
//! Rules of the glTF 2.0 specification that the writer keeps, and its unit tests check: a 12-byte
//! header, then a JSON chunk padded with spaces and a BIN chunk padded with zeros, each to 4
//! bytes, with every length stated; one buffer view per accessor, each starting on 4 bytes;
//! `min`/`max` on `POSITION` and on every animation input; strictly increasing times; normalized
//! rotations; vertex attribute views with `target` 34962, indices with 34963; `WEIGHTS_0`
//! summing to 1.
//!
//! ```
//! use motionlake_exports::exports::glb::{write_glb, GlbMeta};
//! # fn demo(take: &motionlake_decode::motion::Take) -> Result<(), Box<dyn std::error::Error>> {
//! let meta = GlbMeta { name: "16_27_left_step_120-168".into(), extras: serde_json::json!({}) };
//! let bytes = write_glb(&take.skeleton, &take.motion, 120..168, &meta)?;
//! std::fs::write("16_27_left_step_120-168.glb", bytes)?;
//! # Ok(()) }
//! ```

use std::ops::Range;

use glam::{DVec3, Quat, Vec3};
use serde_json::{json, Map, Value};

use crate::motion::{Motion, Skeleton};

/// The GLB header's magic, `glTF` in little-endian.
pub const GLB_MAGIC: u32 = 0x4654_6C67;
/// The JSON chunk's type, `JSON`.
pub const CHUNK_JSON: u32 = 0x4E4F_534A;
/// The BIN chunk's type, `BIN\0`.
pub const CHUNK_BIN: u32 = 0x004E_4942;

/// `bufferView.target` of vertex attributes.
const ARRAY_BUFFER: u32 = 34962;
/// `bufferView.target` of vertex indices.
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
/// Accessor component types.
const FLOAT: u32 = 5126;
const UNSIGNED_SHORT: u32 = 5123;
const UNSIGNED_INT: u32 = 5125;

/// A bone's octahedron: its widest ring sits this far along the bone, with this radius (both as
/// fractions of the bone's length).
const RING_AT: f32 = 0.2;
const RING_RADIUS: f32 = 0.08;

/// Why a clip could not be written as GLB.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GlbWriteError {
    /// The skeleton has no joints.
    #[error("the skeleton has no joints")]
    EmptySkeleton,
    /// The motion's joint count differs from the skeleton's length.
    #[error("the skeleton has {skeleton} joints but the motion has {motion} per frame")]
    JointCountMismatch {
        /// Joints in the skeleton.
        skeleton: usize,
        /// `Motion::joint_count`.
        motion: usize,
    },
    /// The range holds no frame, or runs past the motion's last frame.
    #[error("frame range {start}..{end} is empty or runs past the motion's {frames} frames")]
    BadRange {
        /// First frame asked for.
        start: usize,
        /// One past the last frame asked for.
        end: usize,
        /// Frames in the motion.
        frames: usize,
    },
    /// The frame rate is not a positive finite number, or too high for f32 times to increase.
    #[error("frame rate {fps} gives no strictly increasing f32 key times")]
    BadFrameRate {
        /// `Motion::fps`.
        fps: f64,
    },
    /// The motion's arrays are shorter than its frames × joints.
    #[error("the motion holds {translations} translations, {rotations} rotations and {scales} scales for {frames} frames of {joints} joints")]
    MotionSizeMismatch {
        /// Frames.
        frames: usize,
        /// Joints per frame.
        joints: usize,
        /// Length of `Motion::translations`.
        translations: usize,
        /// Length of `Motion::rotations`.
        rotations: usize,
        /// Length of `Motion::scales` (0: no scales).
        scales: usize,
    },
    /// A joint's parent does not come before it.
    #[error("joint {joint} has parent {parent}, which does not come before it")]
    BadParent {
        /// Index of the joint.
        joint: usize,
        /// Its parent index.
        parent: usize,
    },
    /// An offset or motion value is NaN or infinite, or a rotation has zero length.
    #[error("joint {joint} has a value that is not finite{}", frame.map(|f| format!(" in frame {f}")).unwrap_or_default())]
    NonFinite {
        /// Index of the joint.
        joint: usize,
        /// The frame, or `None` for an OFFSET or End Site.
        frame: Option<usize>,
    },
    /// The file would pass the 4 GiB that GLB lengths can state.
    #[error("the GLB would take {bytes} bytes, more than GLB's 4 GiB")]
    TooLarge {
        /// Bytes needed.
        bytes: u64,
    },
}

/// What names and describes the written file.
#[derive(Debug, Clone, PartialEq)]
pub struct GlbMeta {
    /// The animation's, mesh's and scene's name (the clip's file stem).
    pub name: String,
    /// Stored as the scene's `extras` (for example the source file and frame range); `null` or
    /// an empty object for none.
    pub extras: Value,
}

/// The BIN chunk being filled: bytes, one buffer view per accessor, and the accessors.
#[derive(Default)]
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    /// Appends `bytes` as a buffer view starting on 4 bytes; returns its index.
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.data.len() % 4 != 0 {
            self.data.push(0);
        }
        let mut v = json!({ "buffer": 0, "byteOffset": self.data.len(), "byteLength": bytes.len() });
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.data.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    /// An accessor over f32 values, `width` per element (`kind`: SCALAR, VEC3, VEC4, MAT4), with
    /// min/max when `bounds`; returns its index.
    fn floats(&mut self, values: &[f32], kind: &str, width: usize, target: Option<u32>, bounds: bool) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        let mut a = json!({ "bufferView": view, "componentType": FLOAT, "count": values.len() / width, "type": kind });
        if bounds {
            let mut min = vec![f32::INFINITY; width];
            let mut max = vec![f32::NEG_INFINITY; width];
            for element in values.chunks_exact(width) {
                for (k, v) in element.iter().enumerate() {
                    min[k] = min[k].min(*v);
                    max[k] = max[k].max(*v);
                }
            }
            a["min"] = json!(min);
            a["max"] = json!(max);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    /// An accessor over unsigned integers stored as u16 (`UNSIGNED_SHORT`) or u32.
    fn integers(&mut self, values: &[u32], kind: &str, width: usize, target: Option<u32>, wide: bool) -> usize {
        let bytes: Vec<u8> = if wide { values.iter().flat_map(|v| v.to_le_bytes()).collect() } else { values.iter().flat_map(|v| (*v as u16).to_le_bytes()).collect() };
        let view = self.view(&bytes, target);
        let component = if wide { UNSIGNED_INT } else { UNSIGNED_SHORT };
        self.accessors.push(json!({ "bufferView": view, "componentType": component, "count": values.len() / width, "type": kind }));
        self.accessors.len() - 1
    }
}

/// The skinned mesh: positions (bind pose), joints, weights, triangle indices.
#[derive(Debug, Default)]
struct BoneMesh {
    positions: Vec<f32>,
    joints: Vec<u32>,
    indices: Vec<u32>,
}

impl BoneMesh {
    /// An octahedron from `base` to `tip`, bound to `joint`; nothing for a bone without length.
    fn bone(&mut self, joint: usize, base: Vec3, tip: Vec3) {
        let d = tip - base;
        let length = d.length();
        if !length.is_finite() || length <= 1e-6 * base.length().max(tip.length()) {
            return;
        }
        let axis = d / length;
        let helper = if axis.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
        let u = axis.cross(helper).normalize() * (RING_RADIUS * length);
        let v = axis.cross(u);
        let ring = base + d * RING_AT;
        self.octahedron(joint, [base, tip, ring + u, ring + v, ring - u, ring - v]);
    }

    /// Six vertices (two apexes, then the ring in order) as eight outward-facing triangles.
    fn octahedron(&mut self, joint: usize, v: [Vec3; 6]) {
        let first = (self.positions.len() / 3) as u32;
        let center = v.iter().copied().sum::<Vec3>() / 6.0;
        for p in v {
            self.positions.extend_from_slice(&p.to_array());
            self.joints.extend_from_slice(&[joint as u32, 0, 0, 0]);
        }
        for apex in [0usize, 1] {
            for i in 0..4 {
                let (a, b, c) = (apex, 2 + i, 2 + (i + 1) % 4);
                let normal = (v[b] - v[a]).cross(v[c] - v[a]);
                let outward = normal.dot((v[a] + v[b] + v[c]) / 3.0 - center) >= 0.0;
                let (b, c) = if outward { (b, c) } else { (c, b) };
                self.indices.extend_from_slice(&[first + a as u32, first + b as u32, first + c as u32]);
            }
        }
    }
}

/// Checks the skeleton, motion and range before anything is built.
fn validate(skeleton: &Skeleton, motion: &Motion, range: &Range<usize>) -> Result<(), GlbWriteError> {
    let joints = skeleton.len();
    if joints == 0 {
        return Err(GlbWriteError::EmptySkeleton);
    }
    if motion.joint_count != joints {
        return Err(GlbWriteError::JointCountMismatch { skeleton: joints, motion: motion.joint_count });
    }
    let frames = motion.frame_count();
    if range.start >= range.end || range.end > frames {
        return Err(GlbWriteError::BadRange { start: range.start, end: range.end, frames });
    }
    let cells = frames * joints;
    let scales = motion.scales.len();
    if motion.translations.len() < cells || motion.rotations.len() < cells || (scales != 0 && scales < cells) {
        return Err(GlbWriteError::MotionSizeMismatch { frames, joints, translations: motion.translations.len(), rotations: motion.rotations.len(), scales });
    }
    if !(motion.fps.is_finite() && motion.fps > 0.0) {
        return Err(GlbWriteError::BadFrameRate { fps: motion.fps });
    }
    for (j, joint) in skeleton.joints.iter().enumerate() {
        if let Some(p) = joint.parent.filter(|&p| p >= j) {
            return Err(GlbWriteError::BadParent { joint: j, parent: p });
        }
        let finite = |v: &[f64; 3]| v.iter().all(|x| x.is_finite() && x.abs() < f64::from(f32::MAX));
        if !finite(&joint.offset) || !joint.end_site.as_ref().is_none_or(finite) {
            return Err(GlbWriteError::NonFinite { joint: j, frame: None });
        }
    }
    for f in range.clone() {
        for j in 0..joints {
            let i = f * joints + j;
            let q = motion.rotations[i];
            let scale_ok = motion.scales.get(i).is_none_or(|s| s.is_finite());
            if !motion.translations[i].is_finite() || !q.is_finite() || q.length_squared() == 0.0 || !scale_ok {
                return Err(GlbWriteError::NonFinite { joint: j, frame: Some(f) });
            }
        }
    }
    Ok(())
}

/// A joint's OFFSET as the f32 vector the decoders store for it.
fn offset_f32(o: &[f64; 3]) -> Vec3 {
    Vec3::new(o[0] as f32, o[1] as f32, o[2] as f32)
}

/// Writes frames `range` of `motion` on `skeleton` as a GLB file (see the module doc).
pub fn write_glb(skeleton: &Skeleton, motion: &Motion, range: Range<usize>, meta: &GlbMeta) -> Result<Vec<u8>, GlbWriteError> {
    validate(skeleton, motion, &range)?;
    let joints = skeleton.len();
    let frames = range.end - range.start;

    // Rest pose: offsets only (no rotation), so each joint's bind matrix is a translation.
    let offsets: Vec<Vec3> = skeleton.joints.iter().map(|j| offset_f32(&j.offset)).collect();
    let mut rest = vec![DVec3::ZERO; joints];
    for (j, joint) in skeleton.joints.iter().enumerate() {
        let o = DVec3::from(joint.offset);
        rest[j] = joint.parent.map_or(o, |p| rest[p] + o);
    }
    let rest32: Vec<Vec3> = rest.iter().map(|p| p.as_vec3()).collect();

    let mut mesh = BoneMesh::default();
    for (j, joint) in skeleton.joints.iter().enumerate() {
        if let Some(p) = joint.parent {
            mesh.bone(p, rest32[p], rest32[j]);
        }
        if let Some(e) = &joint.end_site {
            mesh.bone(j, rest32[j], (rest[j] + DVec3::from(*e)).as_vec3());
        }
    }
    if mesh.indices.is_empty() {
        let r = 0.01 * rest.iter().map(|p| (*p - rest[0]).length()).fold(1.0, f64::max) as f32;
        let c = rest32[0];
        mesh.octahedron(0, [c + Vec3::Y * r, c - Vec3::Y * r, c + Vec3::X * r, c + Vec3::Z * r, c - Vec3::X * r, c - Vec3::Z * r]);
    }

    let mut bin = Bin::default();
    let vertices = mesh.positions.len() / 3;
    let position = bin.floats(&mesh.positions, "VEC3", 3, Some(ARRAY_BUFFER), true);
    let joints_0 = bin.integers(&mesh.joints, "VEC4", 4, Some(ARRAY_BUFFER), joints > usize::from(u16::MAX));
    let weights: Vec<f32> = (0..vertices).flat_map(|_| [1.0, 0.0, 0.0, 0.0]).collect();
    let weights_0 = bin.floats(&weights, "VEC4", 4, Some(ARRAY_BUFFER), false);
    let indices = bin.integers(&mesh.indices, "SCALAR", 1, Some(ELEMENT_ARRAY_BUFFER), vertices > usize::from(u16::MAX));
    let mut bind = Vec::with_capacity(joints * 16);
    for p in &rest32 {
        bind.extend_from_slice(&[1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -p.x, -p.y, -p.z, 1.0]);
    }
    let inverse_bind = bin.floats(&bind, "MAT4", 16, None, false);

    let times: Vec<f32> = (0..frames).map(|i| (i as f64 / motion.fps) as f32).collect();
    if !times.iter().all(|t| t.is_finite()) || times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(GlbWriteError::BadFrameRate { fps: motion.fps });
    }
    let input = bin.floats(&times, "SCALAR", 1, None, true);

    let cell = |f: usize, j: usize| f * joints + j;
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    let mut channel = |bin: &mut Bin, node: usize, path: &str, values: Vec<f32>, kind: &str, width: usize| {
        let output = bin.floats(&values, kind, width, None, false);
        samplers.push(json!({ "input": input, "output": output, "interpolation": "LINEAR" }));
        channels.push(json!({ "sampler": samplers.len() - 1, "target": { "node": node, "path": path } }));
    };
    for (j, offset) in offsets.iter().enumerate() {
        if range.clone().any(|f| motion.translations[cell(f, j)] != *offset) {
            let values = range.clone().flat_map(|f| motion.translations[cell(f, j)].to_array()).collect();
            channel(&mut bin, j, "translation", values, "VEC3", 3);
        }
        let mut previous = Quat::IDENTITY;
        let mut values = Vec::with_capacity(frames * 4);
        for (k, f) in range.clone().enumerate() {
            let q = motion.rotations[cell(f, j)].as_dquat().normalize().as_quat();
            let q = if k > 0 && q.dot(previous) < 0.0 { -q } else { q };
            previous = q;
            values.extend_from_slice(&q.to_array());
        }
        channel(&mut bin, j, "rotation", values, "VEC4", 4);
        if !motion.scales.is_empty() && range.clone().any(|f| motion.scales[cell(f, j)] != Vec3::ONE) {
            let values = range.clone().flat_map(|f| motion.scales[cell(f, j)].to_array()).collect();
            channel(&mut bin, j, "scale", values, "VEC3", 3);
        }
    }
    while bin.data.len() % 4 != 0 {
        bin.data.push(0);
    }

    let mut nodes: Vec<Value> = skeleton
        .joints
        .iter()
        .enumerate()
        .map(|(j, joint)| {
            let mut n = Map::new();
            n.insert("name".into(), json!(joint.name));
            n.insert("translation".into(), json!(offsets[j].to_array()));
            let children: Vec<usize> = skeleton.children(j).collect();
            if !children.is_empty() {
                n.insert("children".into(), json!(children));
            }
            Value::Object(n)
        })
        .collect();
    let mesh_node = nodes.len();
    nodes.push(json!({ "name": format!("{}-bones", meta.name), "mesh": 0, "skin": 0 }));
    let roots: Vec<usize> = (0..joints).filter(|&j| skeleton.joints[j].parent.is_none()).collect();
    let mut scene_nodes = roots.clone();
    scene_nodes.push(mesh_node);
    let mut skin = json!({ "name": meta.name, "inverseBindMatrices": inverse_bind, "joints": (0..joints).collect::<Vec<_>>() });
    if let [root] = roots.as_slice() {
        skin["skeleton"] = json!(root);
    }
    let mut scene = json!({ "name": meta.name, "nodes": scene_nodes });
    if !meta.extras.is_null() && meta.extras.as_object().is_none_or(|o| !o.is_empty()) {
        scene["extras"] = meta.extras.clone();
    }
    let document = json!({
        "asset": {
            "version": "2.0",
            "generator": concat!("motionlake ", env!("CARGO_PKG_VERSION")),
            "extras": { "units": "the source file's own (BVH: as written, e.g. centimetres for CMU; glTF: metres)", "up": "the source file's own (Y for every source seen so far)" },
        },
        "scene": 0,
        "scenes": [scene],
        "nodes": nodes,
        "meshes": [{ "name": format!("{}-bones", meta.name), "primitives": [{
            "attributes": { "POSITION": position, "JOINTS_0": joints_0, "WEIGHTS_0": weights_0 },
            "indices": indices, "material": 0, "mode": 4 }] }],
        "materials": [{ "name": "bones", "doubleSided": true,
            "pbrMetallicRoughness": { "baseColorFactor": [0.8, 0.78, 0.72, 1.0], "metallicFactor": 0.0, "roughnessFactor": 0.8 } }],
        "skins": [skin],
        "animations": [{ "name": meta.name, "channels": channels, "samplers": samplers }],
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [{ "byteLength": bin.data.len() }],
    });
    let mut text = document.to_string().into_bytes();
    while text.len() % 4 != 0 {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() as u64 + 8 + bin.data.len() as u64;
    let total32 = u32::try_from(total).map_err(|_| GlbWriteError::TooLarge { bytes: total })?;
    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(&GLB_MAGIC.to_le_bytes());
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total32.to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&(bin.data.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin.data);
    Ok(out)
}

/// The two chunks of a GLB file, checked against the container rules: the header's magic,
/// version 2 and total length; a JSON chunk then a BIN chunk, each length a multiple of 4 and
/// within the file. For tests and for callers that verify what they wrote.
pub fn split_glb(bytes: &[u8]) -> Result<(Value, &[u8]), String> {
    let word = |at: usize| -> Result<u32, String> {
        let b = bytes.get(at..at + 4).ok_or_else(|| format!("the file ends before byte {}", at + 4))?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if word(0)? != GLB_MAGIC || word(4)? != 2 {
        return Err("not a glTF 2 binary (magic, version)".into());
    }
    if word(8)? as usize != bytes.len() {
        return Err(format!("the header says {} bytes, the file has {}", word(8)?, bytes.len()));
    }
    let json_len = word(12)? as usize;
    if word(16)? != CHUNK_JSON || json_len % 4 != 0 {
        return Err("the first chunk is not JSON padded to 4 bytes".into());
    }
    let text = bytes.get(20..20 + json_len).ok_or("the JSON chunk runs past the file")?;
    let doc: Value = serde_json::from_slice(text).map_err(|e| format!("the JSON chunk: {e}"))?;
    let at = 20 + json_len;
    let bin_len = word(at)? as usize;
    if word(at + 4)? != CHUNK_BIN || bin_len % 4 != 0 {
        return Err("the second chunk is not BIN padded to 4 bytes".into());
    }
    let bin = bytes.get(at + 8..at + 8 + bin_len).ok_or("the BIN chunk runs past the file")?;
    if at + 8 + bin_len != bytes.len() {
        return Err("bytes after the BIN chunk".into());
    }
    Ok((doc, bin))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::{self, DecodeOptions, Format};
    use crate::kinematics::world_positions;

    fn sample(path: &str) -> crate::motion::Take {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data").join(path);
        let bytes = std::fs::read(&path).unwrap();
        let format = Format::from_path(&path).unwrap();
        decode::decode(format, &bytes, &path, &DecodeOptions::default()).unwrap().remove(0)
    }

    fn meta() -> GlbMeta {
        GlbMeta { name: "clip".into(), extras: json!({ "source_path": "x.bvh" }) }
    }

    fn usize_of(v: &Value) -> usize {
        v.as_u64().unwrap() as usize
    }

    /// Every container and document rule the module doc lists, on one written file.
    fn check_structure(bytes: &[u8], joints: usize, frames: usize) -> Value {
        let (doc, bin) = split_glb(bytes).unwrap();
        assert_eq!(usize_of(&doc["buffers"][0]["byteLength"]), bin.len());
        let views = doc["bufferViews"].as_array().unwrap();
        for v in views {
            let (offset, length) = (usize_of(&v["byteOffset"]), usize_of(&v["byteLength"]));
            assert_eq!(offset % 4, 0, "{v}");
            assert!(offset + length <= bin.len(), "{v}");
        }
        let accessors = doc["accessors"].as_array().unwrap();
        for a in accessors {
            let view = &views[usize_of(&a["bufferView"])];
            let size = match a["componentType"].as_u64().unwrap() {
                5126 | 5125 => 4,
                5123 => 2,
                c => panic!("component type {c}"),
            };
            let width = match a["type"].as_str().unwrap() {
                "SCALAR" => 1,
                "VEC3" => 3,
                "VEC4" => 4,
                "MAT4" => 16,
                t => panic!("type {t}"),
            };
            assert_eq!(usize_of(&a["count"]) * size * width, usize_of(&view["byteLength"]), "{a}");
        }
        let floats = |a: &Value| -> Vec<f32> {
            let v = &views[usize_of(&a["bufferView"])];
            let (o, n) = (usize_of(&v["byteOffset"]), usize_of(&v["byteLength"]));
            bin[o..o + n].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        };
        let primitive = &doc["meshes"][0]["primitives"][0];
        let position = &accessors[usize_of(&primitive["attributes"]["POSITION"])];
        let values = floats(position);
        for k in 0..3 {
            let column = values.iter().skip(k).step_by(3);
            assert_eq!(column.clone().copied().fold(f32::INFINITY, f32::min), position["min"][k].as_f64().unwrap() as f32);
            assert_eq!(column.copied().fold(f32::NEG_INFINITY, f32::max), position["max"][k].as_f64().unwrap() as f32);
        }
        let vertices = usize_of(&position["count"]);
        for name in ["JOINTS_0", "WEIGHTS_0"] {
            assert_eq!(usize_of(&accessors[usize_of(&primitive["attributes"][name])]["count"]), vertices);
        }
        let weights = floats(&accessors[usize_of(&primitive["attributes"]["WEIGHTS_0"])]);
        assert!(weights.chunks_exact(4).all(|w| (w.iter().sum::<f32>() - 1.0).abs() < 1e-6));
        let indices = &accessors[usize_of(&primitive["indices"])];
        assert_eq!(usize_of(&indices["count"]) % 3, 0);
        assert_eq!(views[usize_of(&indices["bufferView"])]["target"], json!(ELEMENT_ARRAY_BUFFER));
        let skin = &doc["skins"][0];
        assert_eq!(skin["joints"].as_array().unwrap().len(), joints);
        assert_eq!(usize_of(&accessors[usize_of(&skin["inverseBindMatrices"])]["count"]), joints);
        assert_eq!(doc["nodes"].as_array().unwrap().len(), joints + 1);
        let animation = &doc["animations"][0];
        for s in animation["samplers"].as_array().unwrap() {
            let input = &accessors[usize_of(&s["input"])];
            assert_eq!(usize_of(&input["count"]), frames);
            assert_eq!(usize_of(&accessors[usize_of(&s["output"])]["count"]), frames);
            let times = floats(input);
            assert_eq!(times[0], 0.0);
            assert!(times.windows(2).all(|w| w[1] > w[0]));
            assert_eq!(input["min"][0].as_f64().unwrap() as f32, times[0]);
            assert_eq!(input["max"][0].as_f64().unwrap() as f32, times[times.len() - 1]);
        }
        for c in animation["channels"].as_array().unwrap() {
            if c["target"]["path"] == "rotation" {
                let q = floats(&accessors[usize_of(&animation["samplers"][usize_of(&c["sampler"])]["output"])]);
                assert!(q.chunks_exact(4).all(|q| (q.iter().map(|v| v * v).sum::<f32>().sqrt() - 1.0).abs() < 1e-5));
            }
        }
        doc
    }

    #[test]
    fn a_bvh_clip_has_the_glb_structure_and_decodes_to_the_same_positions() {
        let take = sample("cmu/16_27.bvh");
        let (joints, range) = (take.skeleton.len(), 120..168);
        let bytes = write_glb(&take.skeleton, &take.motion, range.clone(), &meta()).unwrap();
        let doc = check_structure(&bytes, joints, range.len());
        assert_eq!(doc["scenes"][0]["extras"]["source_path"], "x.bvh");
        // CMU roots move; other joints have no position channels: one translation channel.
        let channels = doc["animations"][0]["channels"].as_array().unwrap();
        assert_eq!(channels.iter().filter(|c| c["target"]["path"] == "translation").count(), 1);
        assert_eq!(channels.iter().filter(|c| c["target"]["path"] == "rotation").count(), joints);
        // motionlake's own glTF decoder reads it back: same hierarchy, same world positions.
        let options = DecodeOptions { gltf_fps: take.motion.fps, ..DecodeOptions::default() };
        let back = decode::decode(Format::Gltf, &bytes, std::path::Path::new("clip.glb"), &options).unwrap().remove(0);
        assert_eq!(back.skeleton.len(), joints);
        assert_eq!(back.motion.frame_count(), range.len());
        for (a, b) in back.skeleton.joints.iter().zip(&take.skeleton.joints) {
            assert_eq!((&a.name, a.parent), (&b.name, b.parent));
        }
        let (got, want) = (world_positions(&back.skeleton, &back.motion), world_positions(&take.skeleton, &take.motion));
        let mut worst = 0.0f32;
        for f in 0..range.len() {
            for (g, w) in got.frame(f).iter().zip(want.frame(range.start + f)) {
                worst = worst.max((g - w).abs());
            }
        }
        assert!(worst < 1e-3, "worst {worst} cm");
    }

    #[test]
    fn a_gltf_take_with_scales_keeps_them_and_its_positions() {
        let take = sample("gltf/RobotExpressive.glb");
        let frames = take.motion.frame_count();
        assert!(!take.motion.scales.is_empty(), "the sample has scales (its armature's)");
        let bytes = write_glb(&take.skeleton, &take.motion, 0..frames, &meta()).unwrap();
        let doc = check_structure(&bytes, take.skeleton.len(), frames);
        assert!(doc["animations"][0]["channels"].as_array().unwrap().iter().any(|c| c["target"]["path"] == "scale"));
        let options = DecodeOptions { gltf_fps: take.motion.fps, ..DecodeOptions::default() };
        let back = decode::decode(Format::Gltf, &bytes, std::path::Path::new("clip.glb"), &options).unwrap().remove(0);
        assert_eq!(back.motion.frame_count(), frames);
        let (got, want) = (world_positions(&back.skeleton, &back.motion), world_positions(&take.skeleton, &take.motion));
        let size = want.xyz.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let worst = got.xyz.iter().zip(&want.xyz).fold(0.0f32, |m, (g, w)| m.max((g - w).abs()));
        assert!(worst <= 1e-4 * size.max(1.0), "worst {worst}, size {size}");
    }

    #[test]
    fn buffer_views_start_on_4_bytes_whatever_came_before() {
        let mut bin = Bin::default();
        bin.integers(&[1, 2, 3], "SCALAR", 1, Some(ELEMENT_ARRAY_BUFFER), false);
        let a = bin.floats(&[1.0, -2.0, 0.5, 3.0, 4.0, -5.0], "VEC3", 3, Some(ARRAY_BUFFER), true);
        assert_eq!(bin.views[1]["byteOffset"], 8);
        assert_eq!(bin.data.len(), 8 + 24);
        assert_eq!((&bin.accessors[a]["min"], &bin.accessors[a]["max"]), (&json!([1.0, -2.0, -5.0]), &json!([3.0, 4.0, 0.5])));
        assert_eq!(bin.accessors[0]["componentType"], UNSIGNED_SHORT);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let take = sample("cmu/16_27.bvh");
        let frames = take.motion.frame_count();
        assert!(matches!(write_glb(&take.skeleton, &take.motion, 5..5, &meta()), Err(GlbWriteError::BadRange { .. })));
        assert!(matches!(write_glb(&take.skeleton, &take.motion, 0..frames + 1, &meta()), Err(GlbWriteError::BadRange { .. })));
        let mut motion = take.motion.clone();
        motion.fps = 0.0;
        assert!(matches!(write_glb(&take.skeleton, &motion, 0..2, &meta()), Err(GlbWriteError::BadFrameRate { .. })));
        let mut motion = take.motion.clone();
        motion.rotations[3] = Quat::from_xyzw(f32::NAN, 0.0, 0.0, 1.0);
        assert_eq!(write_glb(&take.skeleton, &motion, 0..2, &meta()), Err(GlbWriteError::NonFinite { joint: 3, frame: Some(0) }));
        assert_eq!(write_glb(&Skeleton::default(), &Motion::default(), 0..1, &meta()), Err(GlbWriteError::EmptySkeleton));
        // One frame is a valid animation.
        let one = write_glb(&take.skeleton, &take.motion, 7..8, &meta()).unwrap();
        check_structure(&one, take.skeleton.len(), 1);
        assert!(split_glb(&one[..one.len() - 4]).is_err());
    }
}
