//! Integration tests for the glTF decoder: the permissive corpus files (skipped when absent) and
//! small synthetic files built here, with expected values worked out by hand or by an independent
//! matrix product over the node hierarchy.

mod common;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use glam::{Mat4, Quat, Vec3};
use motionlake::decode::gltf::decode;
use motionlake::decode::{DecodeError, DecodeOptions, ErrorKind};
use motionlake::kinematics::world_positions;
use motionlake::limits::Limits;
use motionlake::motion::Take;
use serde_json::{json, Value};

// ------------------------------------------------------------------------------------------------
// Helpers

fn corpus_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus/permissive/gltf");
    if dir.is_dir() {
        Some(dir)
    } else {
        common::skip(&format!("{} is absent", dir.display()));
        None
    }
}

fn opts(fps: f64) -> DecodeOptions {
    DecodeOptions { gltf_fps: fps, ..DecodeOptions::default() }
}

fn decode_json(doc: &Value, fps: f64) -> Result<Vec<Take>, DecodeError> {
    let text = serde_json::to_vec(doc).unwrap();
    decode(&text, Path::new("synthetic.gltf"), &opts(fps))
}

fn expect_err(result: Result<Vec<Take>, DecodeError>, kind: ErrorKind) -> DecodeError {
    match result {
        Ok(takes) => panic!("expected {kind:?}, got {} takes", takes.len()),
        Err(e) => {
            assert_eq!(e.kind, kind, "wrong kind for error: {e}");
            e
        }
    }
}

fn assert_vec3(got: Vec3, want: Vec3, tol: f32, what: &str) {
    assert!((got - want).abs().max_element() <= tol, "{what}: got {got:?}, want {want:?}");
}

fn assert_quat(got: Quat, want: Quat, tol: f32, what: &str) {
    // q and -q are the same rotation.
    let d = got.dot(want).abs();
    assert!(1.0 - d <= tol, "{what}: got {got:?}, want {want:?} (|dot| = {d})");
}

fn rot_z(deg: f32) -> Quat {
    Quat::from_rotation_z(deg.to_radians())
}

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Builds the binary side of a synthetic glTF: one buffer, one view per accessor.
#[derive(Default)]
struct Bin {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    fn raw(&mut self, data: &[u8], component_type: u32, count: usize, ty: &str, normalized: bool) -> usize {
        while self.bytes.len() % 4 != 0 {
            self.bytes.push(0);
        }
        self.views.push(json!({"buffer": 0, "byteOffset": self.bytes.len(), "byteLength": data.len()}));
        self.bytes.extend_from_slice(data);
        let mut acc = json!({"bufferView": self.views.len() - 1, "componentType": component_type, "count": count, "type": ty});
        if normalized {
            acc["normalized"] = json!(true);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn floats(&mut self, data: &[f32], ty: &str) -> usize {
        let width = match ty {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            _ => panic!("type {ty}"),
        };
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.raw(&bytes, 5126, data.len() / width, ty, false)
    }

    fn quats(&mut self, data: &[Quat]) -> usize {
        let flat: Vec<f32> = data.iter().flat_map(|q| q.to_array()).collect();
        self.floats(&flat, "VEC4")
    }

    fn vec3s(&mut self, data: &[Vec3]) -> usize {
        let flat: Vec<f32> = data.iter().flat_map(|v| v.to_array()).collect();
        self.floats(&flat, "VEC3")
    }

    /// The whole document, with the buffer inlined as a data: URI.
    fn document(&self, nodes: Value, skins: Value, animations: Value) -> Value {
        let mut doc = self.document_external(nodes, skins, animations, None);
        doc["buffers"] = json!([{
            "byteLength": self.bytes.len(),
            "uri": format!("data:application/octet-stream;base64,{}", base64(&self.bytes)),
        }]);
        doc
    }

    fn document_external(&self, nodes: Value, skins: Value, animations: Value, uri: Option<&str>) -> Value {
        let mut doc = json!({
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": nodes,
            "buffers": [{"byteLength": self.bytes.len(), "uri": uri.unwrap_or("buffer.bin")}],
            "bufferViews": self.views,
            "accessors": self.accessors,
        });
        if !skins.as_array().is_some_and(|a| a.is_empty()) {
            doc["skins"] = skins;
        }
        if !animations.as_array().is_some_and(|a| a.is_empty()) {
            doc["animations"] = animations;
        }
        doc
    }
}

fn channel(sampler: usize, node: usize, path: &str) -> Value {
    json!({"sampler": sampler, "target": {"node": node, "path": path}})
}

fn sampler(input: usize, output: usize, interpolation: &str) -> Value {
    json!({"input": input, "output": output, "interpolation": interpolation})
}

/// A two-joint chain (root at the origin, child one unit up), used by many tests.
fn two_joint_nodes() -> Value {
    json!([
        {"name": "root", "children": [1]},
        {"name": "child", "translation": [0.0, 1.0, 0.0]},
    ])
}

/// A minimal valid file: one rotation key on the root joint.
fn minimal_file() -> Value {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"name": "turn", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]),
    )
}

fn glb(json_doc: &Value, bin: &[u8]) -> Vec<u8> {
    let mut json_bytes = serde_json::to_vec(json_doc).unwrap();
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let mut bin = bin.to_vec();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json_bytes.len() + 8 + bin.len();
    let mut out = Vec::new();
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// The minimal file as GLB, its buffer in the BIN chunk.
fn minimal_glb() -> Vec<u8> {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let mut doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"name": "turn", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]),
    );
    doc["buffers"] = json!([{"byteLength": bin.bytes.len()}]);
    glb(&doc, &bin.bytes)
}

// ------------------------------------------------------------------------------------------------
// Independent scene-graph evaluation for the corpus files

fn node_parents(doc: &gltf::Document) -> Vec<Option<usize>> {
    let mut parent = vec![None; doc.nodes().len()];
    for node in doc.nodes() {
        for child in node.children() {
            parent[child.index()] = Some(node.index());
        }
    }
    parent
}

/// Node → root-to-node chain of node indices.
fn ancestry(parent: &[Option<usize>], node: usize) -> Vec<usize> {
    let mut chain = vec![node];
    let mut cur = parent[node];
    while let Some(p) = cur {
        chain.push(p);
        cur = parent[p];
    }
    chain.reverse();
    chain
}

/// World rest matrix of every node, from gltf's own `Transform::matrix`.
fn rest_world(doc: &gltf::Document) -> Vec<Mat4> {
    let parent = node_parents(doc);
    let local: Vec<Mat4> = doc.nodes().map(|n| Mat4::from_cols_array_2d(&n.transform().matrix())).collect();
    (0..local.len()).map(|n| ancestry(&parent, n).iter().fold(Mat4::IDENTITY, |m, &a| m * local[a])).collect()
}

fn skin_joint_nodes(doc: &gltf::Document, skin: usize) -> Vec<usize> {
    let mut seen = HashSet::new();
    doc.skins().nth(skin).unwrap().joints().map(|n| n.index()).filter(|i| seen.insert(*i)).collect()
}

/// Earliest and latest keyframe time over all channels, from the accessors' declared min/max.
fn declared_time_range(anim: &gltf::Animation) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for ch in anim.channels() {
        let input = ch.sampler().input();
        lo = lo.min(input.min().unwrap()[0].as_f64().unwrap());
        hi = hi.max(input.max().unwrap()[0].as_f64().unwrap());
    }
    (lo, hi)
}

/// Frames an animation should have at `fps`: every whole frame period that fits (with a little
/// tolerance for f32 key times), plus the frame at the start.
fn expected_frames(duration: f64, fps: f64) -> usize {
    (duration * fps + 1e-4).floor() as usize + 1
}

/// World position of `node` at an animation's first keyframe time, composed by hand: rest TRS of
/// each ancestor, replaced by the channel's first output (LINEAR/STEP keys only) where animated.
fn world_at_first_key(doc: &gltf::Document, buffers: &[gltf::buffer::Data], anim: &gltf::Animation, node: usize) -> Vec3 {
    let parent = node_parents(doc);
    let (t0, _) = declared_time_range(anim);
    let mut trs: HashMap<usize, (Vec3, Quat, Vec3)> = HashMap::new();
    for n in doc.nodes() {
        let (t, r, s) = n.transform().decomposed();
        trs.insert(n.index(), (Vec3::from(t), Quat::from_array(r), Vec3::from(s)));
    }
    let matrices: HashMap<usize, Mat4> =
        doc.nodes().map(|n| (n.index(), Mat4::from_cols_array_2d(&n.transform().matrix()))).collect();
    let mut animated = HashSet::new();
    for ch in anim.channels() {
        let reader = ch.reader(|b| Some(buffers[b.index()].0.as_slice()));
        let first_time = reader.read_inputs().unwrap().next().unwrap();
        assert!(first_time as f64 >= t0);
        assert_eq!(ch.sampler().interpolation(), gltf::animation::Interpolation::Linear);
        let target = ch.target().node().index();
        let entry = trs.get_mut(&target).unwrap();
        match reader.read_outputs().unwrap() {
            gltf::animation::util::ReadOutputs::Translations(mut it) => entry.0 = Vec3::from(it.next().unwrap()),
            gltf::animation::util::ReadOutputs::Rotations(r) => {
                entry.1 = Quat::from_array(r.into_f32().next().unwrap()).normalize()
            }
            gltf::animation::util::ReadOutputs::Scales(mut it) => entry.2 = Vec3::from(it.next().unwrap()),
            gltf::animation::util::ReadOutputs::MorphTargetWeights(_) => continue,
        }
        animated.insert(target);
    }
    let world = ancestry(&parent, node).iter().fold(Mat4::IDENTITY, |m, a| {
        let local = if animated.contains(a) {
            let (t, r, s) = trs[a];
            Mat4::from_scale_rotation_translation(s, r, t)
        } else {
            matrices[a]
        };
        m * local
    });
    world.w_axis.truncate()
}

// ------------------------------------------------------------------------------------------------
// Corpus files

#[test]
fn robot_expressive_all_clips() {
    let Some(dir) = corpus_dir() else { return };
    let path = dir.join("RobotExpressive.glb");
    let bytes = std::fs::read(&path).unwrap();
    let takes = decode(&bytes, &path, &DecodeOptions::default()).expect("RobotExpressive decodes");

    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let doc = &gltf.document;
    let names: Vec<String> = doc.animations().map(|a| a.name().unwrap().to_string()).collect();
    assert_eq!(names.len(), 14);
    assert_eq!(takes.len(), 14);
    assert_eq!(takes.iter().map(|t| t.clip.clone()).collect::<Vec<_>>(), names);

    // Four skins, all over the same joint set; the decoder should use (any) one of them.
    assert_eq!(doc.skins().len(), 4);
    let joints = skin_joint_nodes(doc, 0);
    for s in 1..4 {
        let other: HashSet<usize> = skin_joint_nodes(doc, s).into_iter().collect();
        assert_eq!(other, joints.iter().copied().collect::<HashSet<_>>());
    }
    assert_eq!(joints.len(), 43);
    let joint_names: HashSet<String> = joints.iter().map(|&n| doc.nodes().nth(n).unwrap().name().unwrap().to_string()).collect();

    let fps = 30.0;
    for (take, anim) in takes.iter().zip(doc.animations()) {
        assert_eq!(take.skeleton.len(), 43, "{}", take.clip);
        assert_eq!(take.skeleton.joints.iter().map(|j| j.name.clone()).collect::<HashSet<_>>(), joint_names);
        assert_eq!(take.motion.joint_count, 43);
        assert_eq!(take.motion.fps, fps);
        let (lo, hi) = declared_time_range(&anim);
        assert_eq!(take.motion.frame_count(), expected_frames(hi - lo, fps), "{}: {lo}..{hi} s", take.clip);
        // The armature node has scale 100, folded into the root joint.
        assert!(!take.motion.scales.is_empty(), "{}: armature scale must show", take.clip);
        assert!(take.warnings.iter().any(|w| w.contains("morph-target")), "{}: {:?}", take.clip, take.warnings);
        for (j, joint) in take.skeleton.joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                assert!(p < j);
            }
        }
    }
    // Every joint's world position at frame 0, against the scene graph evaluated here (rest
    // matrices, animated nodes at their first key), armature and scene-root nodes included.
    let buffers = gltf::import_buffers(doc, Some(&dir), gltf.blob.clone()).unwrap();
    let node_of: HashMap<String, usize> =
        joints.iter().map(|&n| (doc.nodes().nth(n).unwrap().name().unwrap().to_string(), n)).collect();
    for (take, anim) in takes.iter().zip(doc.animations()) {
        let world = world_positions(&take.skeleton, &take.motion);
        for (j, joint) in take.skeleton.joints.iter().enumerate() {
            let want = world_at_first_key(doc, &buffers, &anim, node_of[&joint.name]);
            assert_vec3(world.joint(0, j), want, 1e-4, &format!("{} {} at frame 0", take.clip, joint.name));
        }
    }
    // Spot-check: Dance lasts 10/3 s (stored as f32), so 101 frames at 30 fps.
    assert_eq!(takes[0].clip, "Dance");
    assert_eq!(takes[0].motion.frame_count(), 101);
}

/// Bone lengths over every frame equal the rest bone lengths (world space, computed here from the
/// node matrices), for joints whose length the animation cannot change: no translation channel on
/// the joint, no scale channel on it or any ancestor.
fn check_bone_lengths(path: &Path, skin: usize) -> usize {
    let bytes = std::fs::read(path).unwrap();
    let takes = decode(&bytes, path, &DecodeOptions::default()).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let doc = &gltf.document;
    let parents = node_parents(doc);
    let rest = rest_world(doc);
    let node_of: HashMap<String, usize> = skin_joint_nodes(doc, skin)
        .into_iter()
        .map(|n| (doc.nodes().nth(n).unwrap().name().map_or(format!("node_{n}"), str::to_string), n))
        .collect();
    let mut checked = 0;
    for (take, anim) in takes.iter().zip(doc.animations()) {
        let translated: HashSet<usize> = anim
            .channels()
            .filter(|c| c.target().property() == gltf::animation::Property::Translation)
            .map(|c| c.target().node().index())
            .collect();
        let scaled: HashSet<usize> = anim
            .channels()
            .filter(|c| c.target().property() == gltf::animation::Property::Scale)
            .map(|c| c.target().node().index())
            .collect();
        let world = world_positions(&take.skeleton, &take.motion);
        assert_eq!(world.frame_count(), take.motion.frame_count());
        for (j, joint) in take.skeleton.joints.iter().enumerate() {
            let Some(p) = joint.parent else { continue };
            let (nj, np) = (node_of[&joint.name], node_of[&take.skeleton.joints[p].name]);
            if translated.contains(&nj) || ancestry(&parents, nj).iter().any(|a| scaled.contains(a)) {
                continue;
            }
            let rest_len = (rest[nj].w_axis - rest[np].w_axis).truncate().length();
            for f in 0..world.frame_count() {
                let len = (world.joint(f, j) - world.joint(f, p)).length();
                let tol = 1e-4 * rest_len.max(1e-6);
                assert!(
                    (len - rest_len).abs() <= tol,
                    "{} frame {f}: bone {} → {} is {len}, rest {rest_len}",
                    take.clip,
                    take.skeleton.joints[p].name,
                    joint.name
                );
                checked += 1;
            }
        }
    }
    checked
}

#[test]
fn robot_expressive_bone_lengths() {
    let Some(dir) = corpus_dir() else { return };
    let checked = check_bone_lengths(&dir.join("RobotExpressive.glb"), 0);
    assert!(checked > 10_000, "only {checked} bone samples checked");
}

#[test]
fn rigged_figure_rest_offsets() {
    let Some(dir) = corpus_dir() else { return };
    // RiggedFigure animates translation and scale of every joint, so bone lengths may change
    // legitimately; check the rest offsets instead: each joint node's own rest translation.
    let path = dir.join("RiggedFigure.gltf");
    let bytes = std::fs::read(&path).unwrap();
    let takes = decode(&bytes, &path, &DecodeOptions::default()).unwrap();
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    for joint in &takes[0].skeleton.joints {
        let node = gltf.document.nodes().find(|n| n.name() == Some(joint.name.as_str())).unwrap();
        let (t, _, _) = node.transform().decomposed();
        for (have, want) in joint.offset.iter().zip(t) {
            assert!((have - want as f64).abs() < 1e-9, "{}", joint.name);
        }
    }
}

fn hand_check(file: &str, joints: usize, check_node: usize) {
    let Some(dir) = corpus_dir() else { return };
    let path = dir.join(file);
    let bytes = std::fs::read(&path).unwrap();
    let takes = decode(&bytes, &path, &DecodeOptions::default()).unwrap();
    assert_eq!(takes.len(), 1);
    let take = &takes[0];
    assert_eq!(take.clip, "animation_0");
    assert_eq!(take.skeleton.len(), joints);

    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let doc = &gltf.document;
    let buffers = gltf::import_buffers(doc, Some(&dir), gltf.blob.clone()).unwrap();
    let anim = doc.animations().next().unwrap();
    let (lo, hi) = declared_time_range(&anim);
    assert_eq!(take.motion.frame_count(), expected_frames(hi - lo, 30.0));

    // Parents as the node hierarchy says.
    let parent = node_parents(doc);
    let names: Vec<String> = doc.nodes().map(|n| n.name().map_or(format!("node_{}", n.index()), str::to_string)).collect();
    let joint_names: HashSet<&str> = take.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
    for joint in &take.skeleton.joints {
        let node = names.iter().position(|n| *n == joint.name).unwrap();
        // Nearest ancestor that is a joint.
        let mut want = None;
        let mut cur = parent[node];
        while let Some(p) = cur {
            if joint_names.contains(names[p].as_str()) {
                want = Some(names[p].clone());
                break;
            }
            cur = parent[p];
        }
        assert_eq!(joint.parent.map(|p| take.skeleton.joints[p].name.clone()), want, "{}", joint.name);
    }

    let world = world_positions(&take.skeleton, &take.motion);
    let j = take.skeleton.find(&names[check_node]).unwrap();
    let want = world_at_first_key(doc, &buffers, &anim, check_node);
    assert_vec3(world.joint(0, j), want, 1e-5, &format!("{file} {} at frame 0", names[check_node]));
}

#[test]
fn rigged_simple_joints_frames_and_hand_checked_position() {
    // Node 3 is the tip joint under a Z-up matrix node and an empty node.
    hand_check("RiggedSimple.gltf", 2, 3);
    let Some(dir) = corpus_dir() else { return };
    let path = dir.join("RiggedSimple.gltf");
    let takes = decode(&std::fs::read(&path).unwrap(), &path, &DecodeOptions::default()).unwrap();
    // Keys run from 1/24 s to 50/24 s: 49/24 s at 30 fps is 61.25 frame periods.
    assert_eq!(takes[0].motion.frame_count(), 62);
}

#[test]
fn rigged_figure_joints_frames_and_hand_checked_position() {
    // Node 18 (arm_joint_L_3) is a leaf six joints below the root.
    hand_check("RiggedFigure.gltf", 19, 18);
    let Some(dir) = corpus_dir() else { return };
    let path = dir.join("RiggedFigure.gltf");
    let takes = decode(&std::fs::read(&path).unwrap(), &path, &DecodeOptions::default()).unwrap();
    // Keys from 0 to 1.25 s: 38 frames at 30 fps.
    assert_eq!(takes[0].motion.frame_count(), 38);
    assert_eq!(takes[0].skeleton.joints[0].name, "torso_joint_1");
}

#[test]
fn robot_expressive_truncations_and_corruptions_fail_cleanly() {
    let Some(dir) = corpus_dir() else { return };
    let path = dir.join("RobotExpressive.glb");
    let bytes = std::fs::read(&path).unwrap();
    let mut cuts: Vec<usize> = (0..64).collect();
    cuts.extend((64..bytes.len()).step_by(4093));
    for cut in cuts {
        assert!(decode(&bytes[..cut], &path, &DecodeOptions::default()).is_err(), "cut at {cut}");
    }
    // Flip bytes through the file; any outcome but a panic is fine.
    let mut seed = 0x2545_f491_u64;
    for _ in 0..300 {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut copy = bytes.clone();
        let at = (seed >> 33) as usize % copy.len();
        copy[at] ^= (seed >> 13) as u8 | 1;
        let _ = decode(&copy, &path, &DecodeOptions::default());
    }
}

// ------------------------------------------------------------------------------------------------
// Synthetic files: interpolation

#[test]
fn linear_translation_and_slerp_rotation() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let tr = bin.vec3s(&[Vec3::ZERO, Vec3::new(2.0, 4.0, 6.0)]);
    let rot = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{
            "name": "linear",
            "samplers": [sampler(t, tr, "LINEAR"), sampler(t, rot, "LINEAR")],
            "channels": [channel(0, 0, "translation"), channel(1, 0, "rotation")],
        }]),
    );
    let takes = decode_json(&doc, 4.0).unwrap();
    assert_eq!(takes.len(), 1);
    let take = &takes[0];
    assert_eq!(take.clip, "linear");
    assert_eq!(take.skeleton.len(), 2);
    assert_eq!(take.skeleton.joints[1].parent, Some(0));
    assert_eq!(take.skeleton.joints[1].offset, [0.0, 1.0, 0.0]);
    assert!(take.skeleton.joints.iter().all(|j| j.end_site.is_none() && j.channels.is_empty()));
    let m = &take.motion;
    assert_eq!(m.frame_count(), 5);
    assert_eq!(m.fps, 4.0);
    assert!(m.scales.is_empty());
    assert_vec3(m.translations[2 * 2], Vec3::new(1.0, 2.0, 3.0), 1e-6, "t at 0.5 s");
    assert_quat(m.rotations[2 * 2], rot_z(45.0), 1e-6, "r at 0.5 s");
    // A quarter of the way: true slerp gives 22.5°, a normalized lerp would give about 21.6°.
    assert_quat(m.rotations[2], rot_z(22.5), 1e-6, "r at 0.25 s");
    assert_quat(m.rotations[4 * 2], rot_z(90.0), 1e-6, "r at 1 s");
    // The child is untouched: rest translation every frame.
    assert_vec3(m.translations[2 * 2 + 1], Vec3::Y, 0.0, "child t");

    let world = world_positions(&take.skeleton, m);
    let s = 45f32.to_radians().sin();
    assert_vec3(world.joint(2, 1), Vec3::new(1.0 - s, 2.0 + s, 3.0), 1e-5, "child world at 0.5 s");
}

#[test]
fn slerp_takes_the_shorter_arc() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    // -rot_z(170°) is the same rotation as rot_z(170°) but on the other side of the 4D sphere.
    let rot = bin.quats(&[Quat::IDENTITY, -rot_z(170.0)]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"samplers": [sampler(t, rot, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]),
    );
    let take = &decode_json(&doc, 2.0).unwrap()[0];
    assert_eq!(take.clip, "animation_0");
    assert_quat(take.motion.rotations[2], rot_z(85.0), 1e-6, "midpoint");
}

#[test]
fn step_holds_the_previous_key() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 0.5, 1.0], "SCALAR");
    let tr = bin.vec3s(&[Vec3::Y, Vec3::new(0.0, 2.0, 0.0), Vec3::new(0.0, 3.0, 0.0)]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"name": "step", "samplers": [sampler(t, tr, "STEP")], "channels": [channel(0, 1, "translation")]}]),
    );
    let take = &decode_json(&doc, 4.0).unwrap()[0];
    let ys: Vec<f32> = (0..5).map(|f| take.motion.translations[f * 2 + 1].y).collect();
    assert_eq!(ys, vec![1.0, 1.0, 2.0, 2.0, 3.0]);
}

#[test]
fn cubic_spline_uses_scaled_tangents() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 2.0], "SCALAR");
    // (in-tangent, value, out-tangent) per key.
    let tr = bin.vec3s(&[Vec3::ZERO, Vec3::ZERO, Vec3::new(2.0, 0.0, 0.0), Vec3::ZERO, Vec3::X, Vec3::ZERO]);
    let zero = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
    let rot = bin.quats(&[zero, Quat::IDENTITY, zero, zero, rot_z(90.0), zero]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{
            "name": "cubic",
            "samplers": [sampler(t, tr, "CUBICSPLINE"), sampler(t, rot, "CUBICSPLINE")],
            "channels": [channel(0, 0, "translation"), channel(1, 0, "rotation")],
        }]),
    );
    let m = &decode_json(&doc, 4.0).unwrap()[0].motion;
    assert_eq!(m.frame_count(), 9);
    // p(s) = (s³ - 2s² + s)·dt·b0 + (3s² - 2s³)·v1 with dt = 2, b0 = 2, v1 = 1.
    let p = |s: f32| (s * s * s - 2.0 * s * s + s) * 4.0 + (3.0 * s * s - 2.0 * s * s * s);
    assert!((p(0.5) - 1.0).abs() < 1e-6);
    for (frame, s) in [(1, 0.125f32), (2, 0.25), (4, 0.5), (6, 0.75)] {
        assert_vec3(m.translations[frame * 2], Vec3::new(p(s), 0.0, 0.0), 1e-5, &format!("frame {frame}"));
    }
    assert_vec3(m.translations[8 * 2], Vec3::X, 1e-6, "last key");
    // Zero tangents, symmetric weights at the midpoint: halfway rotation, normalized.
    assert_quat(m.rotations[4 * 2], rot_z(45.0), 1e-6, "midpoint rotation");
    assert!((m.rotations[4 * 2].length() - 1.0).abs() < 1e-6);
    assert!(m.rotations.iter().all(|q| (q.length() - 1.0).abs() < 1e-5));
}

#[test]
fn normalized_integer_rotations() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let s = (std::f32::consts::FRAC_1_SQRT_2 * 32767.0).round() as i16;
    let i16s: Vec<u8> = [0i16, 0, 0, 32767, 0, 0, s, s].iter().flat_map(|v| v.to_le_bytes()).collect();
    let r16 = bin.raw(&i16s, 5122, 2, "VEC4", true);
    let r8 = bin.raw(&[0, 0, 0, 255, 0, 0, 180, 180], 5121, 2, "VEC4", true);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([
            {"name": "i16", "samplers": [sampler(t, r16, "LINEAR")], "channels": [channel(0, 0, "rotation")]},
            {"name": "u8", "samplers": [sampler(t, r8, "LINEAR")], "channels": [channel(0, 0, "rotation")]},
        ]),
    );
    let takes = decode_json(&doc, 2.0).unwrap();
    assert_eq!(takes.len(), 2);
    for take in &takes {
        let m = &take.motion;
        assert_quat(m.rotations[0], Quat::IDENTITY, 1e-6, &take.clip);
        assert_quat(m.rotations[2], rot_z(45.0), 1e-6, &take.clip);
        assert_quat(m.rotations[4], rot_z(90.0), 1e-6, &take.clip);
        assert!((m.rotations[4].length() - 1.0).abs() < 1e-6);
    }
}

#[test]
fn clamps_outside_a_channels_keys_and_starts_at_the_earliest_key() {
    let mut bin = Bin::default();
    let early = bin.floats(&[1.0, 2.0], "SCALAR");
    let late = bin.floats(&[1.5, 3.0], "SCALAR");
    let tr = bin.vec3s(&[Vec3::ZERO, Vec3::X]);
    let tr2 = bin.vec3s(&[Vec3::Y, Vec3::new(0.0, 4.0, 0.0)]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{
            "samplers": [sampler(early, tr, "LINEAR"), sampler(late, tr2, "LINEAR")],
            "channels": [channel(0, 0, "translation"), channel(1, 1, "translation")],
        }]),
    );
    let m = &decode_json(&doc, 2.0).unwrap()[0].motion;
    // From 1 s to 3 s at 2 fps: t = 1, 1.5, 2, 2.5, 3.
    assert_eq!(m.frame_count(), 5);
    for (f, (x, y)) in [(0.0, 1.0), (0.5, 1.0), (1.0, 2.0), (1.0, 3.0), (1.0, 4.0)].into_iter().enumerate() {
        assert_vec3(m.translations[f * 2], Vec3::new(x, 0.0, 0.0), 1e-6, &format!("root frame {f}"));
        assert_vec3(m.translations[f * 2 + 1], Vec3::new(0.0, y, 0.0), 1e-6, &format!("child frame {f}"));
    }
}

// ------------------------------------------------------------------------------------------------
// Synthetic files: hierarchy

#[test]
fn non_joint_ancestors_and_intermediates_are_folded() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let arm_t = bin.vec3s(&[Vec3::new(10.0, 0.0, 0.0), Vec3::new(20.0, 0.0, 0.0)]);
    let hip_r = bin.quats(&[Quat::IDENTITY, Quat::IDENTITY]);
    let arm_rot = Quat::from_rotation_y(90f32.to_radians());
    let nodes = json!([
        {"name": "Armature", "translation": [10.0, 0.0, 0.0], "rotation": arm_rot.to_array(), "scale": [2.0, 2.0, 2.0], "children": [1]},
        {"name": "hip", "translation": [0.0, 0.0, 1.0], "children": [2]},
        {"name": "mid", "translation": [0.0, 1.0, 0.0], "children": [3]},
        {"name": "knee", "translation": [0.0, 1.0, 0.0]},
    ]);
    let doc = bin.document(
        nodes,
        // Child listed first: the decoder must still put the parent first.
        json!([{"joints": [3, 1]}]),
        json!([{
            "name": "move",
            "samplers": [sampler(t, arm_t, "LINEAR"), sampler(t, hip_r, "LINEAR")],
            "channels": [channel(0, 0, "translation"), channel(1, 1, "rotation")],
        }]),
    );
    let take = &decode_json(&doc, 4.0).unwrap()[0];
    let names: Vec<&str> = take.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["hip", "knee"]);
    assert_eq!(take.skeleton.joints[0].parent, None);
    assert_eq!(take.skeleton.joints[1].parent, Some(0));
    assert_eq!(take.skeleton.joints[0].offset, [0.0, 0.0, 1.0]);
    assert_eq!(take.skeleton.joints[1].offset, [0.0, 2.0, 0.0], "mid folds into knee's offset");
    assert!(!take.motion.scales.is_empty(), "the armature's scale 2 must show");
    assert_vec3(take.motion.scales[0], Vec3::splat(2.0), 1e-6, "hip scale");

    // Independent: world = Armature(t) · hip · mid · knee as matrices.
    let world = world_positions(&take.skeleton, &take.motion);
    for f in 0..5 {
        let arm = Mat4::from_scale_rotation_translation(Vec3::splat(2.0), arm_rot, Vec3::new(10.0 + 2.5 * f as f32, 0.0, 0.0));
        let hip = arm * Mat4::from_translation(Vec3::Z);
        let knee = hip * Mat4::from_translation(Vec3::Y) * Mat4::from_translation(Vec3::Y);
        assert_vec3(world.joint(f, 0), hip.w_axis.truncate(), 1e-5, "hip");
        assert_vec3(world.joint(f, 1), knee.w_axis.truncate(), 1e-5, "knee");
    }
    // By hand at frame 0: hip = (10,0,0) + Ry(90°)·2·(0,0,1) = (12,0,0); knee 2·2 units above.
    assert_vec3(world.joint(0, 0), Vec3::new(12.0, 0.0, 0.0), 1e-5, "hip by hand");
    assert_vec3(world.joint(0, 1), Vec3::new(12.0, 4.0, 0.0), 1e-5, "knee by hand");
    assert_vec3(world.joint(4, 1), Vec3::new(22.0, 4.0, 0.0), 1e-5, "knee at 1 s");
}

#[test]
fn non_uniform_ancestor_scale_without_shear_is_exact() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let nodes = json!([
        {"name": "Stretch", "scale": [1.0, 2.0, 3.0], "children": [1]},
        {"name": "a", "translation": [1.0, 1.0, 1.0], "children": [2]},
        {"name": "b", "translation": [0.0, 1.0, 0.0]},
    ]);
    let doc = bin.document(
        nodes,
        json!([{"joints": [1, 2]}]),
        json!([{"samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 2, "rotation")]}]),
    );
    let take = &decode_json(&doc, 1.0).unwrap()[0];
    let world = world_positions(&take.skeleton, &take.motion);
    assert_vec3(world.joint(0, 0), Vec3::new(1.0, 2.0, 3.0), 1e-5, "a");
    assert_vec3(world.joint(1, 1), Vec3::new(1.0, 4.0, 3.0), 1e-5, "b");
}

#[test]
fn picks_the_skin_with_most_targets_ties_to_lowest() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let nodes = json!([
        {"name": "scene", "children": [1, 3]},
        {"name": "a0", "children": [2]},
        {"name": "a1"},
        {"name": "b0", "children": [4]},
        {"name": "b1"},
    ]);
    let doc = bin.document(
        nodes,
        json!([{"joints": [1, 2]}, {"joints": [3, 4]}, {"joints": [3, 4, 1]}]),
        json!([
            {"name": "b", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 3, "rotation"), channel(0, 4, "rotation")]},
            {"name": "a", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 1, "rotation"), channel(0, 2, "rotation")]},
        ]),
    );
    let takes = decode_json(&doc, 1.0).unwrap();
    assert_eq!(takes.len(), 2);
    let names = |t: &Take| t.skeleton.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>();
    // "b" hits skins 1 and 2 twice each: the tie goes to skin 1.
    assert_eq!(names(&takes[0]), ["b0", "b1"]);
    assert_eq!(names(&takes[1]), ["a0", "a1"]);
}

// ------------------------------------------------------------------------------------------------
// Synthetic files: refusals and warnings

#[test]
fn no_animations() {
    let doc = json!({
        "asset": {"version": "2.0"},
        "nodes": [{"name": "root", "children": [1]}, {"name": "child"}],
        "skins": [{"joints": [0, 1]}],
    });
    let e = expect_err(decode_json(&doc, 30.0), ErrorKind::NoAnimation);
    assert_eq!(e.message, "no animations in file (2 nodes, 1 skins)");
}

#[test]
fn no_skin() {
    let mut doc = minimal_file();
    doc.as_object_mut().unwrap().remove("skins");
    expect_err(decode_json(&doc, 30.0), ErrorKind::NoSkeleton);
}

#[test]
fn animation_of_non_joints_only() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let nodes = json!([{"name": "prop", "children": [1]}, {"name": "joint"}]);
    let only_prop = json!([{"name": "p", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]);
    let doc = bin.document(nodes.clone(), json!([{"joints": [1]}]), only_prop);
    expect_err(decode_json(&doc, 30.0), ErrorKind::NoSkeleton);

    // With one good animation beside it: one take, and a warning naming the skipped one.
    let both = json!([
        {"name": "p", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]},
        {"name": "j", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 1, "rotation"), channel(0, 0, "rotation")]},
    ]);
    let doc = bin.document(nodes, json!([{"joints": [1]}]), both);
    let takes = decode_json(&doc, 30.0).unwrap();
    assert_eq!(takes.len(), 1);
    assert_eq!(takes[0].clip, "j");
    assert!(takes[0].warnings.iter().any(|w| w.contains("'p'") && w.contains("skipped")), "{:?}", takes[0].warnings);
    // The prop is the joint's ancestor, so its rotation is folded in, not ignored.
    assert_quat(takes[0].motion.rotations.last().copied().unwrap(), rot_z(180.0), 1e-6, "folded prop + joint");
}

#[test]
fn morph_weights_are_ignored_with_a_warning() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let wt = bin.floats(&[0.0, 2.0], "SCALAR");
    let w = bin.floats(&[0.0, 1.0, 0.0, 2.0], "SCALAR");
    let pos = bin.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    let mut doc = bin.document(
        json!([{"name": "root", "children": [1, 2]}, {"name": "child"}, {"name": "face", "mesh": 0}]),
        json!([{"joints": [0, 1]}]),
        json!([{
            "name": "talk",
            "samplers": [sampler(t, r, "LINEAR"), sampler(wt, w, "LINEAR")],
            "channels": [channel(0, 0, "rotation"), channel(1, 2, "weights")],
        }]),
    );
    doc["accessors"][pos]["min"] = json!([0.0, 0.0, 0.0]);
    doc["accessors"][pos]["max"] = json!([1.0, 1.0, 0.0]);
    doc["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": pos}, {"POSITION": pos}]}]}]);
    let take = &decode_json(&doc, 2.0).unwrap()[0];
    assert!(take.warnings.iter().any(|w| w.contains("morph-target")), "{:?}", take.warnings);
    // The weights channel runs to 2 s, and the timeline follows it: 0..2 s at 2 fps.
    assert_eq!(take.motion.frame_count(), 5);
    assert_quat(take.motion.rotations[4 * 2], rot_z(90.0), 1e-6, "held after the last key");
}

#[test]
fn extensions() {
    let mut doc = minimal_file();
    doc["extensionsUsed"] = json!(["KHR_draco_mesh_compression", "KHR_materials_unlit", "FOO_mystery"]);
    doc["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
    let take = &decode_json(&doc, 30.0).unwrap()[0];
    assert_eq!(take.warnings.len(), 1, "{:?}", take.warnings);
    assert!(take.warnings[0].contains("FOO_mystery"));

    doc["extensionsUsed"] = json!(["EXT_meshopt_compression"]);
    doc["extensionsRequired"] = json!(["EXT_meshopt_compression"]);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Unsupported);
}

#[test]
fn not_gltf_at_all() {
    let path = Path::new("x.gltf");
    let o = DecodeOptions::default();
    expect_err(decode(b"", path, &o), ErrorKind::Empty);
    expect_err(decode(b"hello world", path, &o), ErrorKind::NotThisFormat);
    expect_err(decode(b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR", path, &o), ErrorKind::NotThisFormat);
    expect_err(decode(b"{\"foo\": 1}", path, &o), ErrorKind::NotThisFormat);
    expect_err(decode(b"{\"asset\": {\"version\": \"1.0\"}}", path, &o), ErrorKind::Unsupported);
    expect_err(decode(b"{\"asset\": {\"version\": \"2.0\"}, \"nodes\": 7}", path, &o), ErrorKind::Syntax);
    expect_err(decode(b"{\"asset\": ", path, &o), ErrorKind::Syntax);
    let mut seed = 7u64;
    for len in [1usize, 3, 100, 4096] {
        let junk: Vec<u8> = (0..len)
            .map(|_| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                (seed >> 56) as u8
            })
            .collect();
        assert!(decode(&junk, path, &o).is_err());
    }
}

#[test]
fn glb_round_trip_and_truncations() {
    let bytes = minimal_glb();
    let path = Path::new("minimal.glb");
    let takes = decode(&bytes, path, &opts(2.0)).unwrap();
    assert_eq!(takes.len(), 1);
    assert_quat(takes[0].motion.rotations[2], rot_z(45.0), 1e-6, "glb midpoint");
    for cut in 0..bytes.len() {
        assert!(decode(&bytes[..cut], path, &opts(2.0)).is_err(), "cut at {cut}");
    }
    // Header lengths that lie.
    let mut short = bytes.clone();
    short[8..12].copy_from_slice(&5u32.to_le_bytes());
    expect_err(decode(&short, path, &opts(2.0)), ErrorKind::Syntax);
    let mut long = bytes.clone();
    long[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    expect_err(decode(&long, path, &opts(2.0)), ErrorKind::Syntax);
    let mut chunk = bytes.clone();
    chunk[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    expect_err(decode(&chunk, path, &opts(2.0)), ErrorKind::Syntax);
    let mut v1 = bytes.clone();
    v1[4..8].copy_from_slice(&1u32.to_le_bytes());
    expect_err(decode(&v1, path, &opts(2.0)), ErrorKind::Unsupported);
    // Every single-byte corruption: any result but a panic.
    for at in 0..bytes.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            let mut copy = bytes.clone();
            copy[at] ^= flip;
            let _ = decode(&copy, path, &opts(2.0));
        }
    }
}

/// A file touching most code paths: matrix and TRS nodes, a non-joint ancestor, two skins, all
/// three interpolations, integer rotations, a sparse accessor, a strided view and a mesh.
fn rich_file() -> Value {
    let mut bin = Bin::default();
    let t2 = bin.floats(&[0.0, 1.0], "SCALAR");
    let t3 = bin.floats(&[0.0, 0.5, 1.0], "SCALAR");
    let lin = bin.vec3s(&[Vec3::ZERO, Vec3::X]);
    let step = bin.vec3s(&[Vec3::ONE, Vec3::splat(2.0), Vec3::splat(3.0)]);
    let cubic = bin.quats(&[Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY, Quat::IDENTITY, rot_z(90.0), Quat::IDENTITY]);
    let i16s: Vec<u8> = [0i16, 0, 0, 32767, 0, 0, 23170, 23170].iter().flat_map(|v| v.to_le_bytes()).collect();
    let r16 = bin.raw(&i16s, 5122, 2, "VEC4", true);
    let sparse_idx = bin.raw(&[1u8], 5121, 1, "SCALAR", false);
    let sparse_val = bin.vec3s(&[Vec3::new(0.0, 5.0, 0.0)]);
    let pos = bin.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    // Interleaved: translation keys with a 16-byte stride.
    let strided: Vec<u8> = [0.0f32, 0.0, 0.0, 9.0, 0.0, 1.0, 0.0, 9.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    let st = bin.raw(&strided, 5126, 2, "VEC3", false);
    let mut doc = bin.document(
        json!([
            {"name": "Zup", "matrix": [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "children": [1, 5]},
            {"name": "Armature", "rotation": [0.0, 0.0, 0.38268343, 0.9238795], "scale": [2.0, 2.0, 2.0], "children": [2]},
            {"name": "hip", "translation": [0.0, 1.0, 0.0], "children": [3]},
            {"name": "spacer", "translation": [0.0, 0.5, 0.0], "children": [4]},
            {"name": "knee", "translation": [0.0, 1.0, 0.0]},
            {"name": "mesh", "mesh": 0, "skin": 0},
        ]),
        json!([{"joints": [2, 4]}, {"joints": [4], "skeleton": 4}]),
        json!([
            {"name": "all", "samplers": [
                sampler(t2, lin, "LINEAR"), sampler(t3, step, "STEP"), sampler(t2, cubic, "CUBICSPLINE"),
                sampler(t2, r16, "LINEAR"), sampler(t3, sparse_idx, "LINEAR"), sampler(t2, st, "LINEAR"),
            ], "channels": [
                channel(0, 2, "translation"), channel(1, 4, "scale"), channel(2, 4, "rotation"),
                channel(3, 2, "rotation"), channel(4, 1, "translation"), channel(5, 4, "translation"),
            ]},
            {"samplers": [sampler(t2, lin, "LINEAR")], "channels": [channel(0, 4, "translation")]},
        ]),
    );
    // Sampler 4's output: a sparse accessor with no buffer view.
    let views: Vec<u64> = [sparse_idx, sparse_val].iter().map(|&a| doc["accessors"][a]["bufferView"].as_u64().unwrap()).collect();
    doc["accessors"].as_array_mut().unwrap().push(json!({
        "componentType": 5126, "count": 3, "type": "VEC3",
        "sparse": {"count": 1, "indices": {"bufferView": views[0], "componentType": 5121}, "values": {"bufferView": views[1]}},
    }));
    let sparse_acc = doc["accessors"].as_array().unwrap().len() - 1;
    doc["animations"][0]["samplers"][4]["output"] = json!(sparse_acc);
    let st_view = doc["accessors"][st]["bufferView"].as_u64().unwrap() as usize;
    doc["bufferViews"][st_view]["byteStride"] = json!(16);
    doc["accessors"][pos]["min"] = json!([0.0, 0.0, 0.0]);
    doc["accessors"][pos]["max"] = json!([1.0, 1.0, 0.0]);
    doc["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}}]}]);
    doc
}

#[test]
fn rich_file_decodes() {
    let takes = decode_json(&rich_file(), 4.0).unwrap();
    assert_eq!(takes.len(), 2);
    assert_eq!(takes[1].clip, "animation_1");
    let take = &takes[0];
    assert_eq!(take.skeleton.joints.iter().map(|j| j.name.as_str()).collect::<Vec<_>>(), ["hip", "knee"]);
    assert_eq!(take.skeleton.joints[1].offset, [0.0, 1.5, 0.0]);
    let m = &take.motion;
    assert_eq!(m.frame_count(), 5);
    // Sparse output on the Armature: (0,0,0), (0,5,0), (0,0,0) at 0, 0.5, 1 s; Armature folds into hip.
    // Strided translation on knee: (0,0,0) → (0,1,0), plus the spacer's (0,0.5,0).
    assert_vec3(m.translations[2 * 2 + 1], Vec3::new(0.0, 1.0, 0.0), 1e-6, "knee at 0.5 s");
    assert_vec3(m.scales[2 * 2 + 1], Vec3::splat(2.0), 1e-6, "knee scale at 0.5 s (STEP)");
    let world = world_positions(&take.skeleton, m);
    // Independent matrix product at 0.5 s.
    let zup = Mat4::from_cols_array(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    let arm = Mat4::from_scale_rotation_translation(Vec3::splat(2.0), Quat::from_xyzw(0.0, 0.0, 0.38268343, 0.9238795), Vec3::new(0.0, 5.0, 0.0));
    let hip = zup * arm * Mat4::from_rotation_translation(rot_z(45.0), Vec3::new(0.5, 0.0, 0.0));
    // Spacer (0, 0.5, 0), then the knee's own key, halfway from (0,0,0) to (0,1,0).
    let knee = hip * Mat4::from_translation(Vec3::new(0.0, 0.5, 0.0)) * Mat4::from_translation(Vec3::new(0.0, 0.5, 0.0));
    assert_vec3(world.joint(2, 0), hip.w_axis.truncate(), 1e-4, "hip world");
    assert_vec3(world.joint(2, 1), knee.w_axis.truncate(), 1e-4, "knee world");
}

/// Mutates one token of the JSON at a time; any result but a panic is fine. Set
/// `MOTIONLAKE_FUZZ_ITERS` for a longer run.
#[test]
fn json_mutations_never_panic() {
    let iters: usize = std::env::var("MOTIONLAKE_FUZZ_ITERS").ok().and_then(|v| v.parse().ok()).unwrap_or(3000);
    let numbers_in = ["0", "1", "2", "3", "4", "5", "6", "-1", "16", "9999999999", "4294967295", "18446744073709551615", "1e39", "-0.0", "null", "[]", "{}", "\"x\"", "3.5", "[0]", "[1,2]"];
    let strings_in = ["\"LINEAR\"", "\"STEP\"", "\"CUBICSPLINE\"", "\"rotation\"", "\"translation\"", "\"scale\"", "\"weights\"", "\"pointer\"", "\"VEC3\"", "\"VEC4\"", "\"SCALAR\"", "\"MAT4\"", "\"\"", "7", "null", "\"%FF\"", "\"../x.bin\"", "\"data:,\""];
    let mut seed = 99u64;
    let mut next = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 33) as usize
    };
    for file in [serde_json::to_string(&minimal_file()).unwrap(), serde_json::to_string(&rich_file()).unwrap()] {
        let b = file.as_bytes();
        // Token spans: numbers outside strings, and whole strings.
        let mut numbers = Vec::new();
        let mut strings = Vec::new();
        let mut i = 0;
        while i < b.len() {
            if b[i] == b'"' {
                let start = i;
                i += 1;
                while i < b.len() && b[i] != b'"' {
                    i += 1;
                }
                i += 1;
                strings.push((start, i));
            } else if b[i].is_ascii_digit() || b[i] == b'-' {
                let start = i;
                while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E' | b'-' | b'+')) {
                    i += 1;
                }
                numbers.push((start, i));
            } else {
                i += 1;
            }
        }
        for _ in 0..iters {
            let mut text = file.clone();
            for _ in 0..1 + next() % 3 {
                let (spans, pool) = if next() % 3 == 0 { (&strings, &strings_in[..]) } else { (&numbers, &numbers_in[..]) };
                let (s, e) = spans[next() % spans.len()];
                if e > text.len() {
                    continue;
                }
                text = format!("{}{}{}", &text[..s], pool[next() % pool.len()], &text[e..]);
            }
            let _ = decode(text.as_bytes(), Path::new("m.gltf"), &opts(30.0));
        }
    }
}

#[test]
fn absurd_declared_sizes() {
    // A count beyond the value limit: refused before reading anything.
    let mut doc = minimal_file();
    doc["accessors"][0]["count"] = json!(4_000_000_000u64);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Limit);
    // A count within the limit but far beyond the bytes: refused before allocating.
    let mut doc = minimal_file();
    doc["accessors"][1]["count"] = json!(20_000_000u64);
    doc["accessors"][0]["count"] = json!(20_000_000u64);
    expect_err(decode_json(&doc, 30.0), ErrorKind::BadNumber);
    // A buffer view past the buffer's end.
    let mut doc = minimal_file();
    doc["bufferViews"][1]["byteOffset"] = json!(1u64 << 40);
    expect_err(decode_json(&doc, 30.0), ErrorKind::BadNumber);
    // A buffer declaring more bytes than its data holds.
    let mut doc = minimal_file();
    doc["buffers"][0]["byteLength"] = json!(1_000_000);
    expect_err(decode_json(&doc, 30.0), ErrorKind::BadNumber);
    // Configured limits.
    let text = serde_json::to_vec(&minimal_file()).unwrap();
    let path = Path::new("m.gltf");
    let tight = |limits: Limits| DecodeOptions { gltf_fps: 30.0, limits, strict: false };
    let d = Limits::default();
    expect_err(decode(&text, path, &tight(Limits { max_joints: 1, ..d })), ErrorKind::Limit);
    expect_err(decode(&text, path, &tight(Limits { max_values: 4, ..d })), ErrorKind::Limit);
    expect_err(decode(&text, path, &tight(Limits { max_frames: 30, ..d })), ErrorKind::Limit);
    expect_err(decode(&text, path, &tight(Limits { max_file_bytes: 10, ..d })), ErrorKind::Limit);
    assert!(decode(&text, path, &tight(Limits { max_frames: 31, ..d })).is_ok());
    expect_err(decode(&text, path, &tight(Limits { max_accessor_count: 1, ..d })), ErrorKind::Limit);
    expect_err(decode(&text, path, &tight(Limits { max_buffer_bytes: 8, ..d })), ErrorKind::Limit);
    assert!(decode(&text, path, &tight(Limits { max_accessor_count: 1_000, max_buffer_bytes: 1 << 20, ..d })).is_ok());
}

#[test]
fn absurd_duration() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1e12], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]),
    );
    expect_err(decode_json(&doc, 30.0), ErrorKind::Limit);
}

#[test]
fn malformed_keyframes() {
    let build = |times: &[f32], rots: &[Quat], interpolation: &str| {
        let mut bin = Bin::default();
        let t = bin.floats(times, "SCALAR");
        let r = bin.quats(rots);
        bin.document(
            two_joint_nodes(),
            json!([{"joints": [0, 1]}]),
            json!([{"samplers": [sampler(t, r, interpolation)], "channels": [channel(0, 0, "rotation")]}]),
        )
    };
    let q = [Quat::IDENTITY, rot_z(10.0), rot_z(20.0)];
    expect_err(decode_json(&build(&[0.0, 2.0, 1.0], &q, "LINEAR"), 30.0), ErrorKind::Syntax);
    expect_err(decode_json(&build(&[0.0, f32::NAN, 1.0], &q, "LINEAR"), 30.0), ErrorKind::BadNumber);
    expect_err(decode_json(&build(&[0.0, 1.0, 2.0], &q[..2], "LINEAR"), 30.0), ErrorKind::BadNumber);
    // CUBICSPLINE needs three outputs per key.
    expect_err(decode_json(&build(&[0.0, 1.0, 2.0], &q, "CUBICSPLINE"), 30.0), ErrorKind::BadNumber);
    // Repeated times are allowed (non-decreasing).
    assert!(decode_json(&build(&[0.0, 1.0, 1.0], &q, "LINEAR"), 30.0).is_ok());
    // Translation output typed as VEC4.
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, Quat::IDENTITY]);
    let doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "translation")]}]),
    );
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
}

#[test]
fn malformed_hierarchies() {
    let mut doc = minimal_file();
    doc["nodes"][1]["children"] = json!([0]);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
    let mut doc = minimal_file();
    doc["nodes"][0]["children"] = json!([0, 1]);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
    let mut doc = minimal_file();
    doc["nodes"].as_array_mut().unwrap().push(json!({"children": [1]}));
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
    // Index out of range anywhere (here: a mesh attribute, which the validator itself indexes).
    let mut doc = minimal_file();
    doc["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": 99}}]}]);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
    let mut doc = minimal_file();
    doc["skins"][0]["joints"] = json!([0, 7]);
    expect_err(decode_json(&doc, 30.0), ErrorKind::Syntax);
    // A degenerate matrix on a joint.
    let mut doc = minimal_file();
    doc["nodes"][1]["matrix"] = json!(vec![0.0; 16]);
    assert!(decode_json(&doc, 30.0).is_ok(), "a zero matrix is odd but finite");
}

#[test]
fn buffers_from_files() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0], "SCALAR");
    let r = bin.quats(&[Quat::IDENTITY, rot_z(90.0)]);
    let anims = json!([{"name": "turn", "samplers": [sampler(t, r, "LINEAR")], "channels": [channel(0, 0, "rotation")]}]);
    let skins = json!([{"joints": [0, 1]}]);
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("sub dir")).unwrap();
    std::fs::write(dir.path().join("sub dir").join("motion.bin"), &bin.bytes).unwrap();
    let decode_with = |uri: &str| {
        let doc = bin.document_external(two_joint_nodes(), skins.clone(), anims.clone(), Some(uri));
        let path = dir.path().join("scene.gltf");
        let text = serde_json::to_vec(&doc).unwrap();
        std::fs::write(&path, &text).unwrap();
        decode(&text, &path, &opts(2.0))
    };
    let takes = decode_with("sub%20dir/motion.bin").unwrap();
    let inline = decode_json(&bin.document(two_joint_nodes(), skins.clone(), anims.clone()), 2.0).unwrap();
    assert_eq!(takes[0].motion, inline[0].motion);

    expect_err(decode_with("missing.bin"), ErrorKind::Io);
    expect_err(decode_with("sub%20dir"), ErrorKind::Io);
    expect_err(decode_with("%FF%FE.bin"), ErrorKind::Syntax);
    expect_err(decode_with("%zz"), ErrorKind::Syntax);
    expect_err(decode_with("file:///etc/passwd"), ErrorKind::Unsupported);
    expect_err(decode_with("/etc/passwd"), ErrorKind::Unsupported);
    expect_err(decode_with("https://example.com/motion.bin"), ErrorKind::Unsupported);
    expect_err(decode_with("data:application/octet-stream,abc"), ErrorKind::Unsupported);
    expect_err(decode_with("data:application/octet-stream;base64,@@@@"), ErrorKind::Syntax);

    // Buffers no animation reads are not loaded: a missing mesh buffer does not matter.
    let mut doc = bin.document(two_joint_nodes(), skins, anims);
    doc["buffers"].as_array_mut().unwrap().push(json!({"byteLength": 12, "uri": "gone.bin"}));
    assert!(decode_json(&doc, 2.0).is_ok());
}

#[test]
fn sparse_accessor_output() {
    let mut bin = Bin::default();
    let t = bin.floats(&[0.0, 1.0, 2.0], "SCALAR");
    let base = bin.vec3s(&[Vec3::ZERO, Vec3::ZERO, Vec3::ZERO]);
    let idx = bin.raw(&[2u8], 5121, 1, "SCALAR", false);
    let vals = bin.vec3s(&[Vec3::new(0.0, 0.0, 8.0)]);
    let mut doc = bin.document(
        two_joint_nodes(),
        json!([{"joints": [0, 1]}]),
        json!([{"samplers": [sampler(t, base, "LINEAR")], "channels": [channel(0, 0, "translation")]}]),
    );
    let views: Vec<usize> = [idx, vals].iter().map(|&a| doc["accessors"][a]["bufferView"].as_u64().unwrap() as usize).collect();
    doc["accessors"][base]["sparse"] = json!({
        "count": 1,
        "indices": {"bufferView": views[0], "componentType": 5121},
        "values": {"bufferView": views[1]},
    });
    let m = &decode_json(&doc, 2.0).unwrap()[0].motion;
    let zs: Vec<f32> = (0..5).map(|f| m.translations[f * 2].z).collect();
    assert_eq!(zs, vec![0.0, 0.0, 0.0, 4.0, 8.0]);
    // An index past the end is refused.
    let mut bad = doc.clone();
    let mut bytes = bin.bytes.clone();
    let at = bin.views[views[0]]["byteOffset"].as_u64().unwrap() as usize;
    bytes[at] = 9;
    bad["buffers"][0]["uri"] = json!(format!("data:application/octet-stream;base64,{}", base64(&bytes)));
    expect_err(decode_json(&bad, 2.0), ErrorKind::Syntax);
}

#[test]
fn bad_fps_option() {
    let text = serde_json::to_vec(&minimal_file()).unwrap();
    for fps in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        expect_err(decode(&text, Path::new("m.gltf"), &opts(fps)), ErrorKind::Unsupported);
    }
}
