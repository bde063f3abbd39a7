//! glTF 2.0 decoder: `.gltf` (JSON) and `.glb` (binary), one [`Take`] per animation.
//!
//! The `gltf` crate parses and validates the JSON; everything that touches buffer bytes is done
//! here, with every offset, stride and count checked against [`Limits`] and the bytes present
//! before anything is allocated. (The crate's own accessor readers and its importer can panic or
//! read unbounded files on hostile input, so they are not used.)
//!
//! Choices, in the order a file meets them:
//!
//! - **Buffers**: the GLB `BIN` chunk, base64 `data:` URIs, and relative paths resolved against the
//!   file's directory (regular files only, size-checked first). Absolute paths and other URI
//!   schemes (`file:`, `http:`) are refused as [`ErrorKind::Unsupported`]. Only buffers that the
//!   animations read are loaded, so a missing mesh `.bin` does not stop the motion.
//! - **Extensions**: `extensionsRequired` is checked here rather than by the `gltf` crate (which
//!   refuses every extension it was not built with). Mesh, material, texture and light extensions
//!   are ignored silently, `KHR_mesh_quantization` is supported (integer translation and scale
//!   outputs), `EXT_meshopt_compression` when required is refused (the animation bytes would be
//!   compressed), and anything else gives a warning on every take.
//! - **Skin choice**: each animation is decoded over the skin holding the most of the nodes its
//!   channels target (ties: lowest skin index). Animations that target no skin joint are skipped,
//!   with a warning on the other takes.
//! - **Skeleton**: the skin's joints, reordered parents-first (a joint listed before its parent is
//!   moved just after it; otherwise skin order is kept). `parent` is the nearest ancestor node that
//!   is also a joint of the skin. `offset` is the joint node's rest translation; when non-joint
//!   nodes sit between a joint and its parent joint, their rest transforms are folded in first, so
//!   the offset is still relative to the parent joint.
//! - **Non-joint nodes**: transforms of non-joint ancestors (an `Armature` node with a rotation and
//!   a scale of 100, a Z-up matrix on the scene root) and of non-joint nodes between two joints are
//!   folded into the joint's local transform in every frame, sampled when the animation targets
//!   them. Folding is exact for uniform scale; a non-uniform scale above a rotated child makes a
//!   shear that a translation/rotation/scale triple cannot hold, and glam's decomposition keeps
//!   the closest TRS (translations stay exact). Root offsets are the joint's own rest translation,
//!   so the ancestors only show up in the motion.
//! - **Timeline**: sampled at [`DecodeOptions::gltf_fps`] from the earliest keyframe time of any
//!   channel of the animation (morph-target channels included, as players do) to the latest:
//!   `frames = floor(duration * fps + ε) + 1`, where ε is 1e-6 plus the f32 rounding of the two
//!   end times (so a 10/3 s clip, stored as 3.3333333 s, still gets its frame at 100/30 s; frame
//!   times past the last key clamp to it). Outside a channel's own keyframe range its first or
//!   last value holds. Keyframe times must be non-decreasing ([`ErrorKind::Syntax`] otherwise).
//! - **Interpolation**: LINEAR lerps translation and scale and slerps rotation along the shorter
//!   arc; STEP holds the previous key; CUBICSPLINE is the glTF Hermite spline with tangents scaled
//!   by the key interval. Rotations are normalized after every interpolation; integer rotation
//!   outputs are read as normalized values (the same mapping as `gltf`'s `Rotations::into_f32`).
//! - **Scale**: `Motion::scales` is filled when any folded scale differs from 1 by more than 1e-6,
//!   and left empty otherwise.
//! - **Ignored with a warning**: morph-target weight channels, channels on nodes outside the chosen
//!   skin, duplicate channels for one node and property, channels without keyframes.

use std::borrow::Cow;
use std::collections::{HashMap, HashSet};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use glam::{Mat4, Quat, Vec3, Vec4};
use gltf::accessor::{DataType, Dimensions};
use gltf::animation::{Interpolation, Property};
use gltf::scene::Transform;

use super::{DecodeError, DecodeOptions, ErrorKind};
use crate::limits::Limits;
use crate::motion::{Joint, Motion, Skeleton, Take};

mod accessors;
mod sampling;

use accessors::*;
use sampling::*;

/// Scales within this distance of 1 count as 1 (f32 exporters write 0.99999988 for 1).
const UNIT_SCALE_TOLERANCE: f32 = 1e-6;

/// Decodes a glTF or GLB file into one take per animation.
///
/// `path` is used only to resolve relative buffer URIs; `bytes` is the whole file. See the module
/// documentation for how skins are chosen, how time is sampled and what is folded into the roots.
pub fn decode(bytes: &[u8], path: &Path, options: &DecodeOptions) -> Result<Vec<Take>, DecodeError> {
    decode_with_base(bytes, Some(path), options)
}

/// Decodes glTF or GLB bytes that are not a file of their own (an archive member): buffers must
/// be embedded (GLB `BIN` chunk or `data:` URIs); a relative buffer URI is an error, never a
/// read of whatever file happens to sit at that path on this machine.
pub fn decode_in_memory(bytes: &[u8], options: &DecodeOptions) -> Result<Vec<Take>, DecodeError> {
    decode_with_base(bytes, None, options)
}

fn decode_with_base(bytes: &[u8], path: Option<&Path>, options: &DecodeOptions) -> Result<Vec<Take>, DecodeError> {
    let limits = &options.limits;
    let fps = options.gltf_fps;
    if !(fps.is_finite() && fps > 0.0) {
        return Err(DecodeError::new(
            ErrorKind::Unsupported,
            format!("glTF sampling rate must be a positive number of frames per second, got {fps}"),
        ));
    }
    if bytes.is_empty() {
        return Err(DecodeError::new(ErrorKind::Empty, "empty file"));
    }
    if bytes.len() as u64 > limits.max_file_bytes {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("file has {} bytes; the limit is {}", bytes.len(), limits.max_file_bytes),
        ));
    }

    let (doc, blob, required) = parse(bytes)?;
    let json = doc.as_json();
    let (n_nodes, n_skins, n_anims) = (json.nodes.len(), json.skins.len(), json.animations.len());
    if n_anims == 0 {
        return Err(DecodeError::new(
            ErrorKind::NoAnimation,
            format!("no animations in file ({n_nodes} nodes, {n_skins} skins)"),
        ));
    }
    if n_skins == 0 {
        return Err(DecodeError::new(
            ErrorKind::NoSkeleton,
            format!("{n_anims} animations but no skins in file ({n_nodes} nodes)"),
        ));
    }

    let file_warnings = extension_warnings(&doc, &required)?;
    let graph = Graph::new(&doc)?;
    let buffers = load_buffers(&doc, path, blob.as_deref(), limits)?;

    // Distinct joints per skin, in skin order, for choosing a skin per animation.
    let skin_joints: Vec<Vec<usize>> = doc
        .skins()
        .map(|skin| {
            let mut seen = HashSet::new();
            skin.joints().map(|n| n.index()).filter(|i| seen.insert(*i)).collect()
        })
        .collect();

    let mut rigs: Vec<Option<Rig>> = (0..n_skins).map(|_| None).collect();
    let mut targeted = vec![false; n_nodes];
    let mut takes = Vec::new();
    let mut skipped = Vec::new();
    for anim in doc.animations() {
        let clip = match anim.name() {
            Some(name) if !name.is_empty() => name.to_string(),
            _ => format!("animation_{}", anim.index()),
        };
        let targets: Vec<usize> = anim
            .channels()
            .filter(|c| c.target().property() != Property::MorphTargetWeights)
            .map(|c| c.target().node().index())
            .collect();
        for &t in &targets {
            if let Some(slot) = targeted.get_mut(t) {
                *slot = true;
            }
        }
        let mut best: Option<(usize, usize)> = None;
        for (s, joints) in skin_joints.iter().enumerate() {
            let hits = joints.iter().filter(|&&j| targeted.get(j).copied().unwrap_or(false)).count();
            if hits > 0 && best.is_none_or(|(_, h)| hits > h) {
                best = Some((s, hits));
            }
        }
        for &t in &targets {
            if let Some(slot) = targeted.get_mut(t) {
                *slot = false;
            }
        }
        let Some((skin_index, _)) = best else {
            skipped.push(format!("animation '{clip}' drives no joint of any skin; skipped"));
            continue;
        };
        let rig = match rigs.get_mut(skin_index) {
            Some(Some(rig)) => &*rig,
            Some(slot) => {
                let skin = doc.skins().nth(skin_index).ok_or_else(|| internal("skin index out of range"))?;
                &*slot.insert(Rig::new(&skin, &graph, limits)?)
            }
            None => return Err(internal("skin index out of range")),
        };
        let mut warnings = file_warnings.clone();
        let motion = sample_animation(&anim, &clip, rig, &buffers, options, &mut warnings)?;
        takes.push(Take { clip, skeleton: rig.skeleton.clone(), motion, warnings });
    }

    if takes.is_empty() {
        return Err(DecodeError::new(
            ErrorKind::NoSkeleton,
            format!("none of the {n_anims} animations drives a joint of any of the {n_skins} skins"),
        ));
    }
    for take in &mut takes {
        take.warnings.extend(skipped.iter().cloned());
    }
    Ok(takes)
}

fn internal(what: &str) -> DecodeError {
    DecodeError::new(ErrorKind::Syntax, format!("inconsistent glTF document: {what}"))
}

// ---------------------------------------------------------------------------------------------
// Parsing

/// A validated document, the GLB BIN chunk, and the required extensions.
type Parsed = (gltf::Document, Option<Vec<u8>>, Vec<String>);

/// Parses and validates. The required extensions are taken out of the JSON first so the `gltf`
/// crate's validation does not refuse them; [`extension_warnings`] judges them instead.
fn parse(bytes: &[u8]) -> Result<Parsed, DecodeError> {
    let glb = bytes.starts_with(b"glTF");
    let bytes = if glb {
        check_glb_header(bytes)?
    } else {
        let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
        if text.iter().find(|b| !b.is_ascii_whitespace()) != Some(&b'{') {
            return Err(DecodeError::new(ErrorKind::NotThisFormat, "not glTF: neither GLB magic nor a JSON object"));
        }
        text
    };

    // The crate is third-party code fed hostile bytes; a panic inside it must not take the
    // whole ingest down, so it becomes a Syntax error like any other malformed file.
    let parsed = catch_unwind(|| gltf::Gltf::from_slice_without_validation(bytes))
        .map_err(|_| DecodeError::new(ErrorKind::Syntax, "malformed glTF (the parser gave up)"))?;
    let gltf::Gltf { document, blob } = match parsed {
        Ok(g) => g,
        Err(e) => return Err(classify_parse_error(bytes, glb, &e)),
    };

    let mut root = document.into_json();
    check_before_validation(&root)?;
    let required = std::mem::take(&mut root.extensions_required);
    let validated = catch_unwind(AssertUnwindSafe(move || gltf::Document::from_json(root)))
        .map_err(|_| DecodeError::new(ErrorKind::Syntax, "malformed glTF (validation gave up)"))?;
    match validated {
        Ok(doc) => Ok((doc, blob, required)),
        Err(gltf::Error::Validation(errors)) => {
            let shown: Vec<String> = errors.iter().take(3).map(|(p, e)| format!("{p}: {e}")).collect();
            let more = errors.len().saturating_sub(shown.len());
            let tail = if more > 0 { format!(" (and {more} more)") } else { String::new() };
            Err(DecodeError::new(ErrorKind::Syntax, format!("invalid glTF: {}{tail}", shown.join("; "))))
        }
        Err(e) => Err(DecodeError::new(ErrorKind::Syntax, format!("invalid glTF: {e}"))),
    }
}

/// Checks the 12-byte GLB header and returns the bytes it covers.
fn check_glb_header(bytes: &[u8]) -> Result<&[u8], DecodeError> {
    let word = |at: usize| bytes.get(at..at + 4).and_then(|w| w.try_into().ok()).map(u32::from_le_bytes);
    let (Some(version), Some(length)) = (word(4), word(8)) else {
        return Err(DecodeError::new(ErrorKind::Syntax, format!("truncated GLB: {} bytes, header needs 12", bytes.len())));
    };
    if version != 2 {
        return Err(DecodeError::new(ErrorKind::Unsupported, format!("GLB version {version}; only glTF 2.0 is read")));
    }
    let length = length as usize;
    if length < 20 {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("GLB header declares {length} bytes, too few for a JSON chunk"),
        ));
    }
    bytes.get(..length).ok_or_else(|| {
        DecodeError::new(
            ErrorKind::Syntax,
            format!("truncated GLB: header declares {length} bytes, file has {}", bytes.len()),
        )
    })
}

fn classify_parse_error(bytes: &[u8], glb: bool, e: &gltf::Error) -> DecodeError {
    if glb {
        return DecodeError::new(ErrorKind::Syntax, format!("malformed GLB: {e}"));
    }
    // Tell "JSON that is not glTF" and "glTF 1.0" apart from broken glTF 2.0.
    match serde_json::from_slice::<serde_json::Value>(bytes) {
        Err(_) => DecodeError::new(ErrorKind::Syntax, format!("malformed glTF JSON: {e}")),
        Ok(value) => match value.get("asset").and_then(|a| a.get("version")).and_then(|v| v.as_str()) {
            None => DecodeError::new(ErrorKind::NotThisFormat, "JSON but not glTF (no asset.version)"),
            Some(v) if !v.starts_with("2.") => {
                DecodeError::new(ErrorKind::Unsupported, format!("glTF version {v}; only glTF 2.0 is read"))
            }
            Some(_) => DecodeError::new(ErrorKind::Syntax, format!("invalid glTF: {e}")),
        },
    }
}

/// Checks what `gltf-json`'s validator gets wrong: it indexes mesh attribute accessors without a
/// bounds check (a panic), and it never looks at animation channel targets (the `gltf` crate then
/// panics on an out-of-range node or an unknown path). It also accepts any `asset.version`.
fn check_before_validation(root: &gltf::json::Root) -> Result<(), DecodeError> {
    let version = root.asset.version.as_str();
    if !version.starts_with('2') {
        return Err(DecodeError::new(ErrorKind::Unsupported, format!("glTF version {version}; only glTF 2.0 is read")));
    }
    let nodes = root.nodes.len();
    for (a, anim) in root.animations.iter().enumerate() {
        for (c, channel) in anim.channels.iter().enumerate() {
            let node = channel.target.node.value();
            if node >= nodes {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("animation {a} channel {c} targets node {node}, but the file has {nodes}"),
                ));
            }
            if !matches!(channel.target.path, gltf::json::validation::Checked::Valid(_)) {
                return Err(DecodeError::new(
                    ErrorKind::Unsupported,
                    format!("animation {a} channel {c} targets an unknown property (KHR_animation_pointer?)"),
                ));
            }
        }
    }
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            if let Some(index) = prim.attributes.values().map(|a| a.value()).find(|&a| a >= accessors) {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("mesh {m} primitive {p} uses accessor {index}, but the file has {accessors}"),
                ));
            }
        }
    }
    Ok(())
}

fn extension_warnings(doc: &gltf::Document, required: &[String]) -> Result<Vec<String>, DecodeError> {
    const IGNORED_PREFIXES: &[&str] = &["KHR_materials_", "KHR_texture_", "EXT_texture_", "MSFT_texture_"];
    const IGNORED: &[&str] = &[
        "KHR_lights_punctual",
        "KHR_draco_mesh_compression",
        "KHR_mesh_quantization",
        "KHR_xmp",
        "KHR_xmp_json_ld",
        "EXT_mesh_gpu_instancing",
        "EXT_lights_image_based",
        "MSFT_lod",
    ];
    const COMPRESSED: &[&str] = &["EXT_meshopt_compression", "KHR_meshopt_compression"];
    let harmless = |e: &str| IGNORED.contains(&e) || IGNORED_PREFIXES.iter().any(|p| e.starts_with(p));

    let mut warnings = Vec::new();
    for ext in required {
        if COMPRESSED.contains(&ext.as_str()) {
            return Err(DecodeError::new(
                ErrorKind::Unsupported,
                format!("file requires {ext}: compressed buffer views are not decoded"),
            ));
        }
        if !harmless(ext) {
            warnings.push(format!("required extension {ext} is not interpreted; motion may be incomplete"));
        }
    }
    for ext in doc.extensions_used() {
        if !harmless(ext) && !required.iter().any(|r| r == ext) {
            warnings.push(format!("extension {ext} is not interpreted"));
        }
    }
    Ok(warnings)
}

// ---------------------------------------------------------------------------------------------
// Transforms and the node graph

/// A local transform as glTF composes it: translation · rotation · scale.
#[derive(Debug, Clone, Copy)]
struct Trs {
    t: Vec3,
    r: Quat,
    s: Vec3,
}

impl Trs {
    /// `self * child`: the child's transform expressed in this node's parent space.
    fn then(&self, child: &Trs) -> Trs {
        let s = self.s;
        let span = s.abs().max_element();
        let uniform = (s.x - s.y).abs() <= span * 1e-6 && (s.x - s.z).abs() <= span * 1e-6;
        if uniform {
            // A uniform scale commutes with rotation, so the product is again a TRS.
            Trs { t: self.t + self.r * (s * child.t), r: unit_quat(Vec4::from(self.r * child.r)), s: s * child.s }
        } else {
            let m = Mat4::from_scale_rotation_translation(self.s, self.r, self.t)
                * Mat4::from_scale_rotation_translation(child.s, child.r, child.t);
            let (s, r, t) = m.to_scale_rotation_translation();
            let r = if r.is_finite() { unit_quat(Vec4::from(r)) } else { Quat::IDENTITY };
            let s = if s.is_finite() { s } else { Vec3::ZERO };
            Trs { t, r, s }
        }
    }

    fn is_finite(&self) -> bool {
        self.t.is_finite() && self.r.is_finite() && self.s.is_finite()
    }
}

/// Normalizes a quaternion; a zero or non-finite one becomes the identity.
fn unit_quat(v: Vec4) -> Quat {
    let len = v.length();
    if len.is_finite() && len > 1e-12 {
        Quat::from_vec4(v / len)
    } else {
        Quat::IDENTITY
    }
}

/// Node parents, rest transforms and names for the whole file.
struct Graph {
    parent: Vec<Option<usize>>,
    /// `None` when the node's transform is not finite.
    rest: Vec<Option<Trs>>,
    names: Vec<String>,
}

impl Graph {
    fn new(doc: &gltf::Document) -> Result<Graph, DecodeError> {
        let n = doc.as_json().nodes.len();
        let mut parent = vec![None; n];
        let mut rest = Vec::with_capacity(n);
        let mut names = Vec::with_capacity(n);
        for node in doc.nodes() {
            for child in node.children() {
                let c = child.index();
                let slot = parent.get_mut(c).ok_or_else(|| internal("child node out of range"))?;
                if let Some(other) = *slot {
                    return Err(DecodeError::new(
                        ErrorKind::Syntax,
                        format!("node {c} is a child of both node {other} and node {}", node.index()),
                    ));
                }
                *slot = Some(node.index());
            }
            rest.push(rest_transform(&node));
            names.push(match node.name() {
                Some(name) if !name.is_empty() => name.to_string(),
                _ => format!("node_{}", node.index()),
            });
        }
        // Every parent chain must end: 0 = unseen, 1 = on the current walk, 2 = known to end.
        let mut state = vec![0u8; n];
        let mut walk = Vec::new();
        for start in 0..n {
            let mut cur = Some(start);
            while let Some(i) = cur {
                match state.get(i).copied() {
                    Some(0) => {
                        state[i] = 1;
                        walk.push(i);
                        cur = parent.get(i).copied().flatten();
                    }
                    Some(1) => {
                        return Err(DecodeError::new(ErrorKind::Syntax, format!("node hierarchy has a cycle through node {i}")))
                    }
                    _ => break,
                }
            }
            for i in walk.drain(..) {
                state[i] = 2;
            }
        }
        Ok(Graph { parent, rest, names })
    }

    fn rest(&self, node: usize) -> Result<Trs, DecodeError> {
        self.rest.get(node).copied().flatten().ok_or_else(|| {
            let name = self.names.get(node).map_or("?", |s| s.as_str());
            DecodeError::new(ErrorKind::BadNumber, format!("node {node} ({name}) has a non-finite or degenerate transform"))
        })
    }
}

fn rest_transform(node: &gltf::Node) -> Option<Trs> {
    let trs = match node.transform() {
        Transform::Decomposed { translation, rotation, scale } => Trs {
            t: Vec3::from(translation),
            r: unit_quat(Vec4::from(rotation)),
            s: Vec3::from(scale),
        },
        Transform::Matrix { matrix } => {
            let m = Mat4::from_cols_array_2d(&matrix);
            if !m.is_finite() {
                return None;
            }
            let (s, r, t) = m.to_scale_rotation_translation();
            // A zero-scale matrix has no rotation to recover; any rotation draws the same.
            let r = if r.is_finite() { unit_quat(Vec4::from(r)) } else { Quat::IDENTITY };
            Trs { t, r, s }
        }
    };
    trs.is_finite().then_some(trs)
}

// ---------------------------------------------------------------------------------------------
// Rigs: a skin's joints as a Skeleton, plus the nodes whose transforms feed them

struct Rig {
    skeleton: Skeleton,
    skin_name: String,
    /// Node → slot, for every node whose transform feeds a joint (joints and folded nodes).
    slot_of: HashMap<usize, usize>,
    slot_rest: Vec<Trs>,
    /// Per skeleton joint: its own slot and the folded non-joint slots above it, top-down.
    joint_slot: Vec<usize>,
    chain: Vec<Vec<usize>>,
}

impl Rig {
    fn new(skin: &gltf::Skin, graph: &Graph, limits: &Limits) -> Result<Rig, DecodeError> {
        let skin_name = match skin.name() {
            Some(name) if !name.is_empty() => name.to_string(),
            _ => format!("skin_{}", skin.index()),
        };
        let declared = skin.joints().len();
        if declared as u64 > limits.max_joints {
            return Err(DecodeError::new(
                ErrorKind::Limit,
                format!("skin {skin_name} has {declared} joints; the limit is {}", limits.max_joints),
            ));
        }
        let mut nodes = Vec::with_capacity(declared);
        let mut pos: HashMap<usize, usize> = HashMap::with_capacity(declared);
        for node in skin.joints() {
            if let std::collections::hash_map::Entry::Vacant(e) = pos.entry(node.index()) {
                e.insert(nodes.len());
                nodes.push(node.index());
            }
        }

        // Nearest joint ancestor and the non-joint nodes passed on the way (the graph is acyclic).
        let mut parent = Vec::with_capacity(nodes.len());
        let mut chains = Vec::with_capacity(nodes.len());
        for &node in &nodes {
            let mut chain = Vec::new();
            let mut found = None;
            let mut cur = graph.parent.get(node).copied().flatten();
            while let Some(p) = cur {
                if let Some(&k) = pos.get(&p) {
                    found = Some(k);
                    break;
                }
                chain.push(p);
                cur = graph.parent.get(p).copied().flatten();
            }
            chain.reverse();
            parent.push(found);
            chains.push(chain);
        }

        // Parents first: a joint listed before its parent is emitted right after that parent.
        let mut placed = vec![usize::MAX; nodes.len()];
        let mut order = Vec::with_capacity(nodes.len());
        let mut pending = Vec::new();
        for j in 0..nodes.len() {
            let mut cur = Some(j);
            while let Some(k) = cur {
                if placed[k] != usize::MAX {
                    break;
                }
                pending.push(k);
                cur = parent[k];
            }
            while let Some(k) = pending.pop() {
                placed[k] = order.len();
                order.push(k);
            }
        }

        let mut slot_of = HashMap::new();
        let mut slot_rest = Vec::new();
        let mut slot = |node: usize| -> Result<usize, DecodeError> {
            if let Some(&s) = slot_of.get(&node) {
                return Ok(s);
            }
            slot_rest.push(graph.rest(node)?);
            slot_of.insert(node, slot_rest.len() - 1);
            Ok(slot_rest.len() - 1)
        };
        let mut joints = Vec::with_capacity(order.len());
        let mut joint_slot = Vec::with_capacity(order.len());
        let mut chain_slots = Vec::with_capacity(order.len());
        for &k in &order {
            let node = nodes[k];
            let own = slot(node)?;
            let chain = chains[k].iter().map(|&c| slot(c)).collect::<Result<Vec<_>, _>>()?;
            let rest = graph.rest(node)?;
            let offset = match parent[k] {
                // Intermediate non-joint nodes are part of the bone, so they go into the offset.
                Some(_) if !chain.is_empty() => {
                    chains[k].iter().rev().try_fold(rest, |acc, &c| graph.rest(c).map(|r| r.then(&acc)))?.t
                }
                _ => rest.t,
            };
            joints.push(Joint {
                name: graph.names.get(node).cloned().unwrap_or_else(|| format!("node_{node}")),
                parent: parent[k].map(|p| placed[p]),
                offset: [offset.x as f64, offset.y as f64, offset.z as f64],
                end_site: None,
                channels: Vec::new(),
            });
            joint_slot.push(own);
            chain_slots.push(chain);
        }
        Ok(Rig { skeleton: Skeleton { joints }, skin_name, slot_of, slot_rest, joint_slot, chain: chain_slots })
    }
}
