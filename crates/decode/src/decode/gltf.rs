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
// Buffers

/// Buffer bytes by buffer index; `None` for buffers no animation reads.
struct Buffers<'a> {
    data: Vec<Option<Cow<'a, [u8]>>>,
}

impl Buffers<'_> {
    /// The bytes of one buffer view, bounds-checked.
    fn view(&self, view: &gltf::buffer::View) -> Result<&[u8], DecodeError> {
        let b = view.buffer().index();
        let data = self
            .data
            .get(b)
            .and_then(|d| d.as_deref())
            .ok_or_else(|| internal("buffer read without being loaded"))?;
        let start = view.offset();
        let end = start.checked_add(view.length());
        end.and_then(|end| data.get(start..end)).ok_or_else(|| {
            DecodeError::new(
                ErrorKind::BadNumber,
                format!(
                    "buffer view {} (offset {start}, length {}) runs past the {} bytes of buffer {b}",
                    view.index(),
                    view.length(),
                    data.len()
                ),
            )
        })
    }
}

/// Loads the buffers that animation samplers read, and only those.
fn load_buffers<'a>(
    doc: &gltf::Document,
    path: Option<&Path>,
    blob: Option<&'a [u8]>,
    limits: &Limits,
) -> Result<Buffers<'a>, DecodeError> {
    let mut needed = vec![false; doc.buffers().len()];
    let mut need_view = |view: Option<gltf::buffer::View>| {
        if let Some(flag) = view.and_then(|v| needed.get_mut(v.buffer().index())) {
            *flag = true;
        }
    };
    for anim in doc.animations() {
        for channel in anim.channels() {
            let sampler = channel.sampler();
            let mut accessors = vec![sampler.input()];
            if channel.target().property() != Property::MorphTargetWeights {
                accessors.push(sampler.output());
            }
            for acc in accessors {
                need_view(acc.view());
                if let Some(sparse) = acc.sparse() {
                    need_view(Some(sparse.indices().view()));
                    need_view(Some(sparse.values().view()));
                }
            }
        }
    }

    let base = path.map(|p| p.parent().unwrap_or_else(|| Path::new("")));
    let mut data = Vec::with_capacity(needed.len());
    for (buffer, needed) in doc.buffers().zip(needed) {
        data.push(if needed { Some(load_buffer(&buffer, base, blob, limits)?) } else { None });
    }
    Ok(Buffers { data })
}

fn load_buffer<'a>(
    buffer: &gltf::Buffer,
    base: Option<&Path>,
    blob: Option<&'a [u8]>,
    limits: &Limits,
) -> Result<Cow<'a, [u8]>, DecodeError> {
    let i = buffer.index();
    let declared = buffer.length() as u64;
    if declared > limits.max_buffer_bytes.min(limits.max_file_bytes) {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("buffer {i} declares {declared} bytes; the limit is {} (max_buffer_bytes)", limits.max_buffer_bytes.min(limits.max_file_bytes)),
        ));
    }
    let data: Cow<'a, [u8]> = match buffer.source() {
        gltf::buffer::Source::Bin => match blob {
            Some(blob) if i == 0 => Cow::Borrowed(blob),
            _ => {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("buffer {i} has no uri and is not the GLB BIN chunk"),
                ))
            }
        },
        gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
            if !uri.contains(";base64,") {
                return Err(DecodeError::new(ErrorKind::Unsupported, format!("buffer {i}: data URI is not base64")));
            }
            // The decoded size is bounded by the URI's length, which is bounded by the file.
            let decoded = gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), None)
                .map_err(|e| DecodeError::new(ErrorKind::Syntax, format!("buffer {i}: bad base64 data URI: {e}")))?;
            Cow::Owned(decoded.0)
        }
        gltf::buffer::Source::Uri(uri) => match base {
            Some(base) => Cow::Owned(read_external(i, uri, base, limits)?),
            None => {
                return Err(DecodeError::new(
                    ErrorKind::Unsupported,
                    format!("buffer {i}: external file {uri:?} of a glTF inside an archive is not read; embed the buffers or pack the file as GLB"),
                ))
            }
        },
    };
    if (data.len() as u64) < declared {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("buffer {i} holds {} bytes but declares {declared}", data.len()),
        ));
    }
    Ok(data)
}

fn read_external(i: usize, uri: &str, base: &Path, limits: &Limits) -> Result<Vec<u8>, DecodeError> {
    let scheme_end = uri.find([':', '/', '?', '#']);
    if uri.starts_with('/') || uri.starts_with('\\') || scheme_end.is_some_and(|at| uri[at..].starts_with(':')) {
        return Err(DecodeError::new(
            ErrorKind::Unsupported,
            format!("buffer {i}: only data: URIs and relative paths are read, not {uri:?}"),
        ));
    }
    let relative = uri.split(['?', '#']).next().unwrap_or(uri);
    let relative = percent_decode(relative)
        .ok_or_else(|| DecodeError::new(ErrorKind::Syntax, format!("buffer {i}: malformed URI {uri:?}")))?;
    let file: PathBuf = base.join(relative);
    let io = |e: std::io::Error| DecodeError::new(ErrorKind::Io, format!("buffer {i}: {}: {e}", file.display()));
    let meta = std::fs::metadata(&file).map_err(io)?;
    if !meta.is_file() {
        return Err(DecodeError::new(ErrorKind::Io, format!("buffer {i}: {} is not a regular file", file.display())));
    }
    if meta.len() > limits.max_file_bytes {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("buffer {i}: {} has {} bytes; the limit is {}", file.display(), meta.len(), limits.max_file_bytes),
        ));
    }
    std::fs::read(&file).map_err(io)
}

fn percent_decode(s: &str) -> Option<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while let Some(&b) = bytes.get(i) {
        if b == b'%' {
            let hex = |k: usize| bytes.get(k).and_then(|c| (*c as char).to_digit(16));
            out.push((hex(i + 1)? * 16 + hex(i + 2)?) as u8);
            i += 3;
        } else {
            out.push(b);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

// ---------------------------------------------------------------------------------------------
// Accessors

/// Reads an accessor of `dims` components per element into a flat `f32` vector.
///
/// Integer components are normalized when the accessor says so, or always when `normalize` is
/// set (rotations); otherwise they are read as plain numbers (`KHR_mesh_quantization`).
fn read_accessor(
    acc: &gltf::Accessor,
    dims: usize,
    normalize: bool,
    buffers: &Buffers,
    limits: &Limits,
    what: &str,
) -> Result<Vec<f32>, DecodeError> {
    let index = acc.index();
    let have_dims = match acc.dimensions() {
        Dimensions::Scalar => 1,
        Dimensions::Vec2 => 2,
        Dimensions::Vec3 => 3,
        Dimensions::Vec4 => 4,
        _ => 0,
    };
    if have_dims != dims {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: accessor {index} is {:?}, expected {dims} components", acc.dimensions()),
        ));
    }
    let count = acc.count();
    if count as u64 > limits.max_accessor_count {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("{what}: accessor {index} declares {count} elements; the limit is {} (max_accessor_count)", limits.max_accessor_count),
        ));
    }
    let values = (count as u64).saturating_mul(dims as u64);
    if values > limits.max_values {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("{what}: accessor {index} declares {count} × {dims} values; the limit is {}", limits.max_values),
        ));
    }
    let dtype = acc.data_type();
    let comp = match dtype {
        DataType::I8 | DataType::U8 => 1,
        DataType::I16 | DataType::U16 => 2,
        DataType::F32 => 4,
        DataType::U32 => {
            return Err(DecodeError::new(
                ErrorKind::Syntax,
                format!("{what}: accessor {index} has 32-bit integer components, not allowed in animations"),
            ))
        }
    };
    let elem = comp * dims;
    let normalized = normalize || acc.normalized();
    let short = |needed: usize, have: usize, view: usize| {
        DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: accessor {index} needs {needed} bytes of buffer view {view}, which has {have}"),
        )
    };

    let mut out = match acc.view() {
        Some(view) => {
            let src = buffers.view(&view)?;
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("{what}: buffer view {} has stride {stride}, smaller than the {elem}-byte element", view.index()),
                ));
            }
            let start = acc.offset();
            let end = match count.checked_sub(1) {
                None => start,
                Some(last) => last
                    .checked_mul(stride)
                    .and_then(|n| n.checked_add(elem))
                    .and_then(|n| n.checked_add(start))
                    .ok_or_else(|| short(usize::MAX, src.len(), view.index()))?,
            };
            let bytes = src.get(start..end).ok_or_else(|| short(end, src.len(), view.index()))?;
            let mut out = Vec::with_capacity(count * dims);
            for k in 0..count {
                let at = k * stride;
                let item = bytes.get(at..at + elem).ok_or_else(|| short(end, src.len(), view.index()))?;
                out.extend(item.chunks_exact(comp).map(|c| component(c, dtype, normalized)));
            }
            out
        }
        // Allowed only with sparse values (validation checks): the base is all zeros.
        None => vec![0.0; count * dims],
    };

    if let Some(sparse) = acc.sparse() {
        let n = sparse.count();
        if n > count {
            return Err(DecodeError::new(
                ErrorKind::Syntax,
                format!("{what}: accessor {index} has {n} sparse values for {count} elements"),
            ));
        }
        let indices = sparse.indices();
        let index_size = indices.index_type().size();
        let iview = indices.view();
        let ibytes = buffers.view(&iview)?;
        let vview = sparse.values().view();
        let vbytes = buffers.view(&vview)?;
        let ispan = n.checked_mul(index_size).and_then(|s| s.checked_add(indices.offset()));
        let ibytes = ispan
            .and_then(|end| ibytes.get(indices.offset()..end))
            .ok_or_else(|| short(ispan.unwrap_or(usize::MAX), ibytes.len(), iview.index()))?;
        let voff = sparse.values().offset();
        let vspan = n.checked_mul(elem).and_then(|s| s.checked_add(voff));
        let vbytes = vspan
            .and_then(|end| vbytes.get(voff..end))
            .ok_or_else(|| short(vspan.unwrap_or(usize::MAX), vbytes.len(), vview.index()))?;
        for (ib, vb) in ibytes.chunks_exact(index_size).zip(vbytes.chunks_exact(elem)) {
            let target = match *ib {
                [a] => a as usize,
                [a, b] => u16::from_le_bytes([a, b]) as usize,
                [a, b, c, d] => u32::from_le_bytes([a, b, c, d]) as usize,
                _ => usize::MAX,
            };
            let slot = target
                .checked_mul(dims)
                .and_then(|at| out.get_mut(at..at + dims))
                .ok_or_else(|| {
                    DecodeError::new(
                        ErrorKind::Syntax,
                        format!("{what}: accessor {index} has sparse index {target} for {count} elements"),
                    )
                })?;
            for (dst, c) in slot.iter_mut().zip(vb.chunks_exact(comp)) {
                *dst = component(c, dtype, normalized);
            }
        }
    }

    if let Some(bad) = out.iter().position(|v| !v.is_finite()) {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: accessor {index} element {} is not a finite number", bad / dims),
        ));
    }
    Ok(out)
}

/// One component from its little-endian bytes (`c.len()` is the component size).
fn component(c: &[u8], dtype: DataType, normalized: bool) -> f32 {
    match (dtype, c) {
        (DataType::F32, &[a, b, x, y]) => f32::from_le_bytes([a, b, x, y]),
        (DataType::I8, &[a]) => {
            let v = a as i8 as f32;
            if normalized { (v / 127.0).max(-1.0) } else { v }
        }
        (DataType::U8, &[a]) => {
            let v = a as f32;
            if normalized { v / 255.0 } else { v }
        }
        (DataType::I16, &[a, b]) => {
            let v = i16::from_le_bytes([a, b]) as f32;
            if normalized { (v / 32767.0).max(-1.0) } else { v }
        }
        (DataType::U16, &[a, b]) => {
            let v = u16::from_le_bytes([a, b]) as f32;
            if normalized { v / 65535.0 } else { v }
        }
        _ => f32::NAN,
    }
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

// ---------------------------------------------------------------------------------------------
// Sampling

/// One channel's keyframes, ready to sample.
struct Track {
    times: Vec<f32>,
    /// One value per key, or (in-tangent, value, out-tangent) per key for CUBICSPLINE.
    values: Vec<Vec4>,
    interpolation: Interpolation,
    rotation: bool,
}

impl Track {
    fn sample(&self, t: f64) -> Vec4 {
        let cubic = self.interpolation == Interpolation::CubicSpline;
        let key = |k: usize| self.values[if cubic { 3 * k + 1 } else { k }];
        let n = self.times.len();
        let first = self.times[0] as f64;
        let last = self.times[n - 1] as f64;
        if t < first {
            return key(0);
        }
        if t >= last {
            return key(n - 1);
        }
        // first <= t < last, so 1 <= partition_point <= n - 1 and times[k] < times[k + 1].
        let k = self.times.partition_point(|&x| (x as f64) <= t) - 1;
        let (t0, t1) = (self.times[k] as f64, self.times[k + 1] as f64);
        let dt = t1 - t0;
        let u = ((t - t0) / dt).clamp(0.0, 1.0) as f32;
        let v = match self.interpolation {
            Interpolation::Step => return key(k),
            Interpolation::Linear if self.rotation => slerp(key(k), key(k + 1), u),
            Interpolation::Linear => key(k).lerp(key(k + 1), u),
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let dt = dt as f32;
                let v0 = self.values[3 * k + 1];
                let out0 = self.values[3 * k + 2];
                let in1 = self.values[3 * k + 3];
                let v1 = self.values[3 * k + 4];
                v0 * (2.0 * u3 - 3.0 * u2 + 1.0)
                    + out0 * (dt * (u3 - 2.0 * u2 + u))
                    + v1 * (3.0 * u2 - 2.0 * u3)
                    + in1 * (dt * (u3 - u2))
            }
        };
        if self.rotation {
            Vec4::from(unit_quat(v))
        } else {
            v
        }
    }
}

/// Spherical interpolation of two unit quaternions along the shorter arc.
fn slerp(a: Vec4, b: Vec4, u: f32) -> Vec4 {
    let mut b = b;
    let mut d = a.dot(b);
    if d < 0.0 {
        b = -b;
        d = -d;
    }
    if d > 0.9995 {
        return a.lerp(b, u);
    }
    let theta = d.min(1.0).acos();
    let sin = theta.sin();
    a * (((1.0 - u) * theta).sin() / sin) + b * ((u * theta).sin() / sin)
}

fn read_times(sampler: &gltf::animation::Sampler, buffers: &Buffers, limits: &Limits, what: &str) -> Result<Vec<f32>, DecodeError> {
    let input = sampler.input();
    if input.data_type() != DataType::F32 {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: keyframe times (accessor {}) are {:?}, not FLOAT", input.index(), input.data_type()),
        ));
    }
    let times = read_accessor(&input, 1, false, buffers, limits, what)?;
    if let Some(k) = times.windows(2).position(|w| w[1] < w[0]) {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: keyframe times decrease at key {} ({} after {})", k + 1, times[k + 1], times[k]),
        ));
    }
    Ok(times)
}

fn read_track(
    times: Vec<f32>,
    sampler: &gltf::animation::Sampler,
    rotation: bool,
    buffers: &Buffers,
    limits: &Limits,
    what: &str,
    warnings: &mut Vec<String>,
) -> Result<Track, DecodeError> {
    let interpolation = sampler.interpolation();
    let dims = if rotation { 4 } else { 3 };
    let per_key = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
    let want = times.len().saturating_mul(per_key);
    let raw = read_accessor(&sampler.output(), dims, rotation, buffers, limits, what)?;
    let have = raw.len() / dims;
    if have < want {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: {have} output values for {} keyframes ({interpolation:?} needs {want})", times.len()),
        ));
    }
    if have > want {
        warnings.push(format!("{what}: {} output values beyond the {want} its keyframes use were ignored", have - want));
    }
    let mut values: Vec<Vec4> = raw
        .chunks_exact(dims)
        .take(want)
        .map(|c| match *c {
            [x, y, z, w] => Vec4::new(x, y, z, w),
            [x, y, z] => Vec4::new(x, y, z, 0.0),
            _ => Vec4::ZERO,
        })
        .collect();
    if rotation && per_key == 1 {
        // Slerp expects unit inputs; spline tangents must stay as written.
        for v in &mut values {
            *v = Vec4::from(unit_quat(*v));
        }
    }
    Ok(Track { times, values, interpolation, rotation })
}

fn sample_animation(
    anim: &gltf::Animation,
    clip: &str,
    rig: &Rig,
    buffers: &Buffers,
    options: &DecodeOptions,
    warnings: &mut Vec<String>,
) -> Result<Motion, DecodeError> {
    let limits = &options.limits;
    let fps = options.gltf_fps;
    // Per slot: translation, rotation, scale tracks.
    let mut tracks: Vec<[Option<Track>; 3]> = (0..rig.slot_rest.len()).map(|_| [None, None, None]).collect();
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut weights, mut outside, mut duplicate, mut empty) = (0usize, 0usize, 0usize, 0usize);
    for channel in anim.channels() {
        let what = format!("animation '{clip}' channel {}", channel.index());
        let sampler = channel.sampler();
        let times = read_times(&sampler, buffers, limits, &what)?;
        let (Some(&first), Some(&last)) = (times.first(), times.last()) else {
            empty += 1;
            continue;
        };
        t_min = t_min.min(first as f64);
        t_max = t_max.max(last as f64);
        let property = channel.target().property();
        let component = match property {
            Property::Translation => 0,
            Property::Rotation => 1,
            Property::Scale => 2,
            Property::MorphTargetWeights => {
                weights += 1;
                continue;
            }
        };
        let Some(&slot) = rig.slot_of.get(&channel.target().node().index()) else {
            outside += 1;
            continue;
        };
        let Some(entry) = tracks.get_mut(slot).and_then(|t| t.get_mut(component)) else {
            return Err(internal("track slot out of range"));
        };
        if entry.is_some() {
            duplicate += 1;
            continue;
        }
        *entry = Some(read_track(times, &sampler, component == 1, buffers, limits, &what, warnings)?);
    }
    if weights > 0 {
        warnings.push(format!("{weights} morph-target weight channel(s) ignored"));
    }
    if outside > 0 {
        warnings.push(format!("{outside} channel(s) on nodes outside skin {} ignored", rig.skin_name));
    }
    if duplicate > 0 {
        warnings.push(format!("{duplicate} channel(s) repeating a node's property ignored (first one kept)"));
    }
    if empty > 0 {
        warnings.push(format!("{empty} channel(s) without keyframes ignored"));
    }
    if t_min > t_max {
        warnings.push("no channel has keyframes; the take is the rest pose".to_string());
        t_min = 0.0;
        t_max = 0.0;
    }

    // Keyframe times are f32: a clip authored as 10/3 s is stored as 3.3333333 s, a few
    // millionths of a frame short of 100 frames at 30 fps. The slack covers that rounding.
    let slack = 1e-6 + fps * (t_min.abs() + t_max.abs()) * f32::EPSILON as f64;
    let span = ((t_max - t_min) * fps + slack).floor();
    // Written so that a NaN span is refused too.
    if span.is_nan() || span >= limits.max_frames as f64 {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!(
                "animation '{clip}' spans {:.3} s from {t_min} s: more than {} frames at {fps} fps",
                t_max - t_min,
                limits.max_frames
            ),
        ));
    }
    let frames = span as usize + 1;
    let joint_count = rig.skeleton.len();
    let cells = (frames as u64).saturating_mul(joint_count as u64);
    if cells > limits.max_values {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("animation '{clip}': {frames} frames × {joint_count} joints exceeds the limit of {} values", limits.max_values),
        ));
    }

    let mut translations = Vec::with_capacity(cells as usize);
    let mut rotations = Vec::with_capacity(cells as usize);
    let mut scales = Vec::with_capacity(cells as usize);
    let mut any_scale = false;
    let mut pose = rig.slot_rest.clone();
    for f in 0..frames {
        let t = t_min + f as f64 / fps;
        for ((slot, rest), [tt, tr, ts]) in pose.iter_mut().zip(&rig.slot_rest).zip(&tracks) {
            *slot = *rest;
            if let Some(track) = tt {
                slot.t = track.sample(t).truncate();
            }
            if let Some(track) = tr {
                slot.r = Quat::from_vec4(track.sample(t));
            }
            if let Some(track) = ts {
                slot.s = track.sample(t).truncate();
            }
        }
        for (&own, chain) in rig.joint_slot.iter().zip(&rig.chain) {
            let mut local = pose[own];
            for &c in chain.iter().rev() {
                local = pose[c].then(&local);
            }
            any_scale |= (local.s - Vec3::ONE).abs().max_element() > UNIT_SCALE_TOLERANCE;
            translations.push(local.t);
            rotations.push(local.r);
            scales.push(local.s);
        }
    }
    if !any_scale {
        scales = Vec::new();
    }
    Ok(Motion { fps, joint_count, translations, rotations, scales })
}
