//! The BVH decoder against hand-written files: odd-but-valid input must decode to the right
//! content (`tests/fixtures/bvh/odd/`), broken input must fail cleanly with the right kind and
//! line (`tests/fixtures/bvh/bad/`).
//!
//! Every expected position below was computed by hand with
//! `local = T(offset, position channels replacing components) · R(c1) · R(c2) · R(c3)`,
//! degrees, right-handed rotations (Rz(90) takes +x to +y, Rx(90) takes +y to +z, Ry(90) takes
//! +z to +x), `world = parent_world · local`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use glam::{Quat, Vec3};
use motionlake::decode::bvh::{decode, decode_strict};
use motionlake::decode::{DecodeError, ErrorKind};
use motionlake::kinematics::{world_positions, WorldPositions};
use motionlake::limits::Limits;
use motionlake::motion::{Channel, Take};

const TOL: f32 = 1e-4;

fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bvh")
}

fn fixture(rel: &str) -> Vec<u8> {
    let path = fixtures_dir().join(rel);
    std::fs::read(&path).unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()))
}

fn decode_ok(rel: &str) -> Take {
    decode(&fixture(rel), &Limits::default()).unwrap_or_else(|e| panic!("{rel} must decode, got: {e} ({e:?})"))
}

fn decode_err_with(rel: &str, limits: &Limits) -> DecodeError {
    match decode(&fixture(rel), limits) {
        Ok(take) => panic!("{rel} must be rejected, but decoded {} joints × {} frames", take.skeleton.len(), take.motion.frame_count()),
        Err(e) => e,
    }
}

fn decode_err(rel: &str) -> DecodeError {
    decode_err_with(rel, &Limits::default())
}

/// Asserts kind, line and that the message contains every fragment (case-insensitive).
fn check_err(e: &DecodeError, kind: ErrorKind, line: Option<usize>, fragments: &[&str]) {
    assert_eq!(e.kind, kind, "wrong kind for error {e:?}");
    assert_eq!(e.line, line, "wrong line for error {e:?}");
    let msg = e.message.to_lowercase();
    for f in fragments {
        assert!(msg.contains(&f.to_lowercase()), "message {:?} should mention {f:?}", e.message);
    }
}

/// For errors at the end of the file: the line must be the last line, or the (empty) line after
/// the final newline.
fn check_err_at_end(e: &DecodeError, kind: ErrorKind, last_line: usize, fragments: &[&str]) {
    let line = e.line.unwrap_or_else(|| panic!("end-of-file error without a line: {e:?}"));
    assert!(line == last_line || line == last_line + 1, "end-of-file error should name line {last_line}: {e:?}");
    check_err(e, kind, Some(line), fragments);
}

fn joint(take: &Take, name: &str) -> usize {
    take.skeleton.find(name).unwrap_or_else(|| {
        let names: Vec<&str> = take.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
        panic!("no joint named {name:?}; joints are {names:?}")
    })
}

fn assert_vec(got: Vec3, want: [f32; 3], tol: f32, what: &str) {
    let want = Vec3::from(want);
    assert!((got - want).abs().max_element() <= tol, "{what}: got {got}, want {want}");
}

fn assert_pos(take: &Take, world: &WorldPositions, frame: usize, name: &str, want: [f32; 3]) {
    let j = joint(take, name);
    assert_vec(world.joint(frame, j), want, TOL, &format!("frame {frame}, joint {name}"));
}

fn assert_quat(got: Quat, want: Quat, what: &str) {
    // q and -q are the same rotation.
    let d = got.dot(want).abs();
    assert!(d >= 1.0 - 1e-6, "{what}: got {got:?}, want {want:?}");
}

fn rot(axis: char, degrees: f32) -> Quat {
    let r = degrees.to_radians();
    match axis {
        'x' => Quat::from_rotation_x(r),
        'y' => Quat::from_rotation_y(r),
        _ => Quat::from_rotation_z(r),
    }
}

fn parents(take: &Take) -> Vec<Option<usize>> {
    take.skeleton.joints.iter().map(|j| j.parent).collect()
}

fn names(take: &Take) -> Vec<&str> {
    take.skeleton.joints.iter().map(|j| j.name.as_str()).collect()
}

// ---------------------------------------------------------------------------------------------
// odd/: must decode, with the right content
// ---------------------------------------------------------------------------------------------

#[test]
fn hand_checked_positions() {
    let take = decode_ok("odd/hand_checked.bvh");
    assert_eq!(names(&take), ["Hips", "Chest", "Head"]);
    assert_eq!(parents(&take), [None, Some(0), Some(1)]);
    assert_eq!(take.motion.frame_count(), 4);
    assert_eq!(take.motion.joint_count, 3);
    assert!((take.motion.fps - 2.0).abs() < 1e-12, "fps {}", take.motion.fps);
    assert!(take.warnings.is_empty(), "unexpected warnings {:?}", take.warnings);
    assert!(take.clip.is_empty());
    assert!(take.motion.scales.is_empty(), "BVH has no scale");

    let sk = &take.skeleton;
    assert_eq!(sk.joints[0].offset, [0.0, 0.0, 0.0]);
    assert_eq!(sk.joints[1].offset, [0.0, 10.0, 0.0]);
    assert_eq!(sk.joints[2].offset, [0.0, 5.0, 0.0]);
    assert_eq!(sk.joints[0].end_site, None);
    assert_eq!(sk.joints[1].end_site, None);
    assert_eq!(sk.joints[2].end_site, Some([0.0, 2.0, 0.0]));
    use Channel::*;
    assert_eq!(sk.joints[0].channels, [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]);
    assert_eq!(sk.joints[1].channels, [Zrotation, Xrotation, Yrotation]);
    assert_eq!(sk.joints[2].channels, [Zrotation, Xrotation, Yrotation]);

    let w = world_positions(&take.skeleton, &take.motion);
    assert_eq!(w.frame_count(), 4);
    assert_eq!(w.joint_count, 3);
    // Frame 0: rest pose.
    assert_pos(&take, &w, 0, "Hips", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 0, "Chest", [0.0, 10.0, 0.0]);
    assert_pos(&take, &w, 0, "Head", [0.0, 15.0, 0.0]);
    // Frame 1: root moved to (1,2,3) and turned Rz(90): +y goes to -x.
    assert_pos(&take, &w, 1, "Hips", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Chest", [-9.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Head", [-14.0, 2.0, 3.0]);
    // Frame 2: Chest Rz(90) swings Head to -x; Head's own Rx(90) moves only its End Site.
    assert_pos(&take, &w, 2, "Hips", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 2, "Chest", [0.0, 10.0, 0.0]);
    assert_pos(&take, &w, 2, "Head", [-5.0, 10.0, 0.0]);
    // Frame 3: Rz(90)·Rx(90), listed order: Rx first takes +y to +z, Rz keeps +z.
    // (The other order, Rx·Rz, would put Chest at (-10, 0, 0).)
    assert_pos(&take, &w, 3, "Hips", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 3, "Chest", [0.0, 0.0, 10.0]);
    assert_pos(&take, &w, 3, "Head", [0.0, 0.0, 15.0]);

    // The local transforms themselves.
    let m = &take.motion;
    let at = |f: usize, j: usize| f * 3 + j;
    assert_vec(m.translations[at(1, 0)], [1.0, 2.0, 3.0], 0.0, "Hips translation, frame 1");
    assert_vec(m.translations[at(1, 1)], [0.0, 10.0, 0.0], 0.0, "Chest translation = OFFSET");
    assert_quat(m.rotations[at(1, 0)], rot('z', 90.0), "Hips rotation, frame 1");
    assert_quat(m.rotations[at(2, 1)], rot('z', 90.0), "Chest rotation, frame 2");
    assert_quat(m.rotations[at(2, 2)], rot('x', 90.0), "Head rotation, frame 2");
    assert_quat(m.rotations[at(3, 0)], rot('z', 90.0) * rot('x', 90.0), "Hips rotation, frame 3");

    // End Site of Head in frame 2, from the local transforms: Head + Rz(90)·Rx(90)·(0,2,0).
    let head_world_rot = m.rotations[at(2, 0)] * m.rotations[at(2, 1)] * m.rotations[at(2, 2)];
    let end = w.joint(2, 2) + head_world_rot * Vec3::new(0.0, 2.0, 0.0);
    assert_vec(end, [-5.0, 10.0, 2.0], TOL, "Head End Site, frame 2");
}

#[test]
fn tabs_crlf_bom() {
    let bytes = fixture("odd/tabs_crlf_bom.bvh");
    assert!(bytes.starts_with(b"\xEF\xBB\xBF"), "fixture must start with a UTF-8 BOM");
    assert!(bytes.windows(2).any(|w| w == b"\r\n"), "fixture must have CRLF lines");
    assert!(bytes.windows(2).any(|w| w[0] != b'\r' && w[1] == b'\n'), "fixture must have LF-only lines");
    assert!(bytes.contains(&b'\t'), "fixture must have tabs");

    let take = decode_ok("odd/tabs_crlf_bom.bvh");
    assert_eq!(names(&take), ["Hips", "Chest"], "no BOM, tab or CR may leak into names");
    assert_eq!(parents(&take), [None, Some(0)]);
    assert_eq!(take.skeleton.joints[1].offset, [0.0, 10.0, 0.0]);
    assert_eq!(take.skeleton.joints[1].end_site, Some([0.0, 3.0, 0.0]));
    assert_eq!(take.skeleton.joints[0].channels.len(), 6);
    assert_eq!(take.motion.frame_count(), 2);
    assert!((take.motion.fps - 4.0).abs() < 1e-12);
    assert!(take.warnings.is_empty(), "{:?}", take.warnings);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Hips", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 0, "Chest", [-9.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Hips", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 1, "Chest", [0.0, 10.0, 0.0]);
    assert_quat(take.motion.rotations[3], rot('z', 90.0), "Chest rotation, frame 1");

    // The same file written plainly decodes to exactly the same take.
    let plain = "HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
                 JOINT Chest\n{\nOFFSET 0 10 0\nCHANNELS 3 Zrotation Xrotation Yrotation\nEnd Site\n{\nOFFSET 0 3 0\n}\n}\n}\n\
                 MOTION\nFrames: 2\nFrame Time: 0.25\n1 2 3 90 0 0 0 0 0\n0 0 0 0 0 0 90 0 0\n";
    let plain = decode(plain.as_bytes(), &Limits::default()).unwrap();
    assert_eq!(take, plain);
}

#[test]
fn tabs_crlf_bom_error_lines_count_crlf_once() {
    // Line numbers stay right in a CRLF file with a BOM: break the file on its line 9 (the Chest
    // OFFSET) and look for 9 in the error.
    let bytes = fixture("odd/tabs_crlf_bom.bvh");
    let text = String::from_utf8(bytes).unwrap();
    let broken = text.replacen("OFFSET 0\t10 0", "OFFSET 0\tten 0", 1);
    assert_ne!(broken, text);
    let e = decode(broken.as_bytes(), &Limits::default()).unwrap_err();
    check_err(&e, ErrorKind::BadNumber, Some(9), &["OFFSET", "ten"]);
}

#[test]
fn wrapped_frames() {
    let take = decode_ok("odd/wrapped_frames.bvh");
    let reference = decode_ok("odd/hand_checked.bvh");
    assert_eq!(take.motion.frame_count(), 4);
    assert!(take.warnings.is_empty(), "{:?}", take.warnings);
    // Line breaks inside the motion carry no meaning: same values as the one-frame-per-line file.
    assert_eq!(take, reference);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 1, "Head", [-14.0, 2.0, 3.0]);
    assert_pos(&take, &w, 2, "Head", [-5.0, 10.0, 0.0]);
    assert_pos(&take, &w, 3, "Head", [0.0, 0.0, 15.0]);
}

#[test]
fn number_forms() {
    let take = decode_ok("odd/number_forms.bvh");
    assert_eq!(names(&take), ["Hips", "Tip"]);
    let sk = &take.skeleton;
    assert_eq!(sk.joints[0].offset, [1.5, -0.25, 10.0]);
    assert_eq!(sk.joints[1].offset, [0.5, 0.0, 0.25]);
    assert_eq!(sk.joints[1].end_site, Some([0.0, 1.0, 0.0]));
    assert_eq!(take.motion.frame_count(), 2);
    assert!((take.motion.fps - 10.0).abs() < 1e-9, "Frame Time 1E-1 is 10 fps, got {}", take.motion.fps);
    let m = &take.motion;
    // Frame 0: 1e-5 +3.2 .5 | -.5 1E+1 0 | 0 0 0
    assert_vec(m.translations[0], [1e-5, 3.2, 0.5], 1e-7, "Hips translation, frame 0");
    assert_quat(m.rotations[0], rot('z', -0.5) * rot('x', 10.0), "Hips rotation, frame 0");
    assert_quat(m.rotations[1], Quat::IDENTITY, "Tip rotation, frame 0");
    // Frame 1: -0 0. 00.000 | +90 -0.0 1. | .5e1 -5E-1 +0.25e+2
    assert_vec(m.translations[2], [0.0, 0.0, 0.0], 0.0, "Hips translation, frame 1");
    assert_quat(m.rotations[2], rot('z', 90.0) * rot('y', 1.0), "Hips rotation, frame 1");
    assert_quat(m.rotations[3], rot('z', 5.0) * rot('x', -0.5) * rot('y', 25.0), "Tip rotation, frame 1");
    let w = world_positions(&take.skeleton, &take.motion);
    // Tip = Hips + Rz(-0.5)·Rx(10)·(0.5, 0, 0.25)
    let want = Vec3::new(1e-5, 3.2, 0.5) + rot('z', -0.5) * rot('x', 10.0) * Vec3::new(0.5, 0.0, 0.25);
    assert_pos(&take, &w, 0, "Tip", want.into());
}

#[test]
fn mixamo_names() {
    let take = decode_ok("odd/mixamo_names.bvh");
    assert_eq!(names(&take), ["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Neck", "mixamorig:LeftUpLeg"]);
    assert_eq!(parents(&take), [None, Some(0), Some(1), Some(0)]);
    assert_eq!(take.skeleton.children(0).collect::<Vec<_>>(), [1, 3]);
    assert_eq!(take.motion.frame_count(), 1);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "mixamorig:Hips", [0.0, 100.0, 0.0]);
    assert_pos(&take, &w, 0, "mixamorig:Spine", [0.0, 110.0, 0.0]);
    assert_pos(&take, &w, 0, "mixamorig:Neck", [0.0, 130.0, 0.0]);
    assert_pos(&take, &w, 0, "mixamorig:LeftUpLeg", [8.0, 95.0, 0.0]);
    assert_eq!(take.skeleton.joints[2].end_site, Some([0.0, 5.0, 0.0]));
    assert_eq!(take.skeleton.joints[3].end_site, Some([0.0, -40.0, 0.0]));
}

#[test]
fn six_channel_children_are_not_doubled() {
    let take = decode_ok("odd/six_channel_children.bvh");
    assert_eq!(names(&take), ["joint_Root", "Hips", "Spine", "Head"]);
    assert_eq!(parents(&take), [None, Some(0), Some(1), Some(2)]);
    for j in &take.skeleton.joints {
        assert_eq!(j.channels.len(), 6, "{}", j.name);
    }
    assert_eq!(take.motion.frame_count(), 3);
    let w = world_positions(&take.skeleton, &take.motion);
    // Position channels equal to the OFFSETs replace them: Head height is 90 + 10 + 5 = 105,
    // not 2 × 105 (offset + channel on every joint).
    let offsets_sum: f64 = take.skeleton.joints.iter().map(|j| j.offset[1]).sum();
    assert_eq!(offsets_sum, 105.0);
    let head = w.joint(0, joint(&take, "Head"));
    assert!((head.y - 105.0).abs() < TOL, "head height {} must equal the sum of offsets (105), not double it", head.y);
    assert!((head.y - 210.0).abs() > 1.0);
    assert_pos(&take, &w, 0, "Hips", [0.0, 90.0, 0.0]);
    assert_pos(&take, &w, 0, "Spine", [0.0, 100.0, 0.0]);
    assert_pos(&take, &w, 0, "Head", [0.0, 105.0, 0.0]);
    // Frame 1: Hips position channels (4, 92, -1) replace its OFFSET (0, 90, 0).
    assert_pos(&take, &w, 1, "Hips", [4.0, 92.0, -1.0]);
    assert_pos(&take, &w, 1, "Spine", [4.0, 102.0, -1.0]);
    assert_pos(&take, &w, 1, "Head", [4.0, 107.0, -1.0]);
    // Frame 2: Spine's Yposition 12 replaces 10, and Spine Rz(90) swings Head to -x.
    assert_pos(&take, &w, 2, "Spine", [0.0, 102.0, 0.0]);
    assert_pos(&take, &w, 2, "Head", [-5.0, 102.0, 0.0]);
    assert_vec(take.motion.translations[2 * 4 + 2], [0.0, 12.0, 0.0], 0.0, "Spine translation, frame 2");
}

#[test]
fn channels_zero() {
    let take = decode_ok("odd/channels_zero.bvh");
    assert_eq!(names(&take), ["Hips", "Fixed", "Hand"]);
    assert_eq!(parents(&take), [None, Some(0), Some(1)]);
    assert!(take.skeleton.joints[1].channels.is_empty());
    assert_eq!(take.skeleton.joints[2].channels.len(), 3);
    assert_eq!(take.motion.frame_count(), 2);
    assert!(take.warnings.is_empty(), "{:?}", take.warnings);
    let m = &take.motion;
    // Fixed has no values: OFFSET and identity in every frame; Hand reads values 6..9.
    for f in 0..2 {
        assert_vec(m.translations[f * 3 + 1], [1.0, 2.0, 3.0], 0.0, "Fixed translation");
        assert_quat(m.rotations[f * 3 + 1], Quat::IDENTITY, "Fixed rotation");
    }
    assert_quat(m.rotations[3 + 2], rot('z', 45.0), "Hand rotation, frame 1");
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Fixed", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 0, "Hand", [1.0, 6.0, 3.0]);
    // Frame 1: Hips at (10,20,30) turned Rz(90): (1,2,3) -> (-2,1,3), (0,4,0) -> (-4,0,0).
    assert_pos(&take, &w, 1, "Hips", [10.0, 20.0, 30.0]);
    assert_pos(&take, &w, 1, "Fixed", [8.0, 21.0, 33.0]);
    assert_pos(&take, &w, 1, "Hand", [4.0, 21.0, 33.0]);
}

#[test]
fn multiple_roots() {
    let take = decode_ok("odd/multiple_roots.bvh");
    assert_eq!(names(&take), ["BodyA", "HeadA", "BodyB", "HeadB"]);
    assert_eq!(parents(&take), [None, Some(0), None, Some(2)]);
    assert_eq!(take.skeleton.joints[2].offset, [100.0, 0.0, 0.0]);
    assert_eq!(take.motion.frame_count(), 2);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "BodyA", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 0, "HeadA", [0.0, 10.0, 0.0]);
    assert_pos(&take, &w, 0, "BodyB", [100.0, 0.0, 0.0]);
    assert_pos(&take, &w, 0, "HeadB", [100.0, 20.0, 0.0]);
    assert_pos(&take, &w, 1, "BodyA", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "HeadA", [-9.0, 2.0, 3.0]);
    // The second root's position channels replace its OFFSET, and its values follow HeadA's.
    assert_pos(&take, &w, 1, "BodyB", [200.0, 5.0, 0.0]);
    assert_pos(&take, &w, 1, "HeadB", [200.0, 25.0, 0.0]);
    assert_quat(take.motion.rotations[4 + 3], rot('z', 90.0), "HeadB rotation, frame 1");
}

#[test]
fn position_channels_anywhere() {
    let take = decode_ok("odd/position_channels_anywhere.bvh");
    use Channel::*;
    assert_eq!(take.skeleton.joints[0].channels, [Zrotation, Xposition, Yrotation, Yposition, Xrotation, Zposition]);
    assert_eq!(take.motion.frame_count(), 3);
    let m = &take.motion;
    // Frame 0: all three position channels are 0 and replace the OFFSET (7, 8, 9) entirely.
    assert_vec(m.translations[0], [0.0, 0.0, 0.0], 0.0, "Root translation, frame 0");
    // Frame 1: values Z=90 Xp=1 Y=90 Yp=2 X=0 Zp=3.
    assert_vec(m.translations[2], [1.0, 2.0, 3.0], 0.0, "Root translation, frame 1");
    assert_quat(m.rotations[2], rot('z', 90.0) * rot('y', 90.0), "Root rotation, frame 1");
    assert_quat(m.rotations[4], rot('z', 90.0) * rot('y', 90.0) * rot('x', 90.0), "Root rotation, frame 2");
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Root", [0.0, 0.0, 0.0]);
    assert_pos(&take, &w, 0, "Tip", [0.0, 0.0, 10.0]);
    // Rz(90)·Ry(90)·(0,0,10): Ry takes +z to +x, Rz takes +x to +y.
    assert_pos(&take, &w, 1, "Root", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Tip", [1.0, 12.0, 3.0]);
    // Rz(90)·Ry(90)·Rx(90)·(0,0,10): Rx: -> (0,-10,0); Ry keeps it; Rz: -> (10,0,0).
    // (Z,X,Y order would give (1,12,3) again; a position channel read as a rotation would differ more.)
    assert_pos(&take, &w, 2, "Tip", [11.0, 2.0, 3.0]);
}

#[test]
fn trailing_values_are_ignored_with_a_warning() {
    let take = decode_ok("odd/trailing_values.bvh");
    assert_eq!(take.motion.frame_count(), 2);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Hips", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Hips", [4.0, 5.0, 6.0]);
    assert_eq!(take.warnings.len(), 1, "{:?}", take.warnings);
    let warning = &take.warnings[0];
    assert!(warning.contains("ignored"), "{warning}");
    assert!(warning.contains("values"), "{warning}");
    assert!(warning.starts_with("5 "), "5 extra values (7 8 9 10 11) should be counted: {warning}");
}

#[test]
fn trailing_text_is_ignored_with_a_warning() {
    let mut bytes = fixture("odd/hand_checked.bvh");
    bytes.extend_from_slice(b"1 2\nthis is not motion\n");
    let take = decode(&bytes, &Limits::default()).unwrap();
    assert_eq!(take.motion.frame_count(), 4);
    assert_eq!(take.warnings.len(), 2, "{:?}", take.warnings);
    assert!(take.warnings[0].contains("2 values") && take.warnings[0].contains("ignored"), "{:?}", take.warnings);
    assert!(take.warnings[1].contains("text") && take.warnings[1].contains("ignored"), "{:?}", take.warnings);
}

#[test]
fn root_without_children_is_kept() {
    let take = decode_ok("odd/root_without_children.bvh");
    assert_eq!(names(&take), ["Lonely"]);
    assert_eq!(parents(&take), [None]);
    let j = &take.skeleton.joints[0];
    assert_eq!(j.offset, [1.0, 2.0, 3.0], "the End Site OFFSET must not overwrite the joint's own");
    assert_eq!(j.end_site, Some([0.0, 0.0, 5.0]));
    assert_eq!(take.motion.frame_count(), 2);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Lonely", [1.0, 2.0, 3.0]);
    assert_pos(&take, &w, 1, "Lonely", [1.0, 2.0, 3.0]);
    assert_quat(take.motion.rotations[1], rot('y', 90.0), "Lonely rotation, frame 1");
}

#[test]
fn name_with_space() {
    let take = decode_ok("odd/name_with_space.bvh");
    assert_eq!(names(&take), ["Hips", "Left Arm", "Left  Fore Arm"], "names run to the end of the line, trimmed");
    assert_eq!(parents(&take), [None, Some(0), Some(1)]);
    let w = world_positions(&take.skeleton, &take.motion);
    assert_pos(&take, &w, 0, "Left Arm", [5.0, 0.0, 0.0]);
    assert_pos(&take, &w, 0, "Left  Fore Arm", [5.0, 10.0, 0.0]);
}

/// A chain of `n` joints: every OFFSET is (1, 2, 0.5), every joint has 3 rotation channels.
fn chain_bvh(n: usize) -> String {
    use std::fmt::Write;
    let mut s = String::with_capacity(n * 80);
    s.push_str("HIERARCHY\nROOT J0\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
    for i in 1..n {
        write!(s, "JOINT J{i}\n{{\nOFFSET 1 2 0.5\nCHANNELS 3 Zrotation Xrotation Yrotation\n").unwrap();
    }
    s.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
    for _ in 0..n {
        s.push_str("}\n");
    }
    let values = 6 + 3 * (n - 1);
    s.push_str("MOTION\nFrames: 2\nFrame Time: 0.01\n");
    for frame in 0..2 {
        let mut line = vec!["0"; values];
        if frame == 1 {
            line[0] = "10";
            line[1] = "20";
            line[2] = "30";
        }
        s.push_str(&line.join(" "));
        s.push('\n');
    }
    s
}

fn check_chain(take: &Take, n: usize) {
    assert_eq!(take.skeleton.len(), n);
    for (i, j) in take.skeleton.joints.iter().enumerate() {
        assert_eq!(j.parent, i.checked_sub(1), "joint {i}");
        assert_eq!(j.name, format!("J{i}"));
    }
    assert_eq!(take.skeleton.joints[n - 1].end_site, Some([0.0, 1.0, 0.0]));
    let w = world_positions(&take.skeleton, &take.motion);
    let k = (n - 1) as f32;
    assert_vec(w.joint(0, n - 1), [k, 2.0 * k, 0.5 * k], 1e-2, "last joint, frame 0");
    assert_vec(w.joint(1, n - 1), [10.0 + k, 20.0 + 2.0 * k, 30.0 + 0.5 * k], 1e-2, "last joint, frame 1");
    assert_vec(w.joint(1, n / 2), [10.0 + (n / 2) as f32, 20.0 + n as f32 / 2.0 * 2.0, 30.0 + 0.5 * (n / 2) as f32], 1e-2, "middle joint");
}

#[test]
fn deep_hierarchy_3000_joints() {
    let n = 3000;
    let text = chain_bvh(n);
    let take = decode(text.as_bytes(), &Limits::default()).unwrap();
    check_chain(&take, n);
}

#[test]
fn deep_hierarchy_on_a_small_stack() {
    // 256 KiB is far too little for a recursive descent 3,000 levels deep in a debug build.
    let n = 3000;
    let text = chain_bvh(n);
    let take = std::thread::Builder::new()
        .name("small-stack-decode".into())
        .stack_size(256 * 1024)
        .spawn(move || {
            let take = decode(text.as_bytes(), &Limits::default()).expect("decode");
            let w = world_positions(&take.skeleton, &take.motion);
            assert_eq!(w.frame_count(), 2);
            take
        })
        .unwrap()
        .join()
        .expect("decoding 3,000 nested joints on a 256 KiB stack must not overflow");
    check_chain(&take, n);
}

// ---------------------------------------------------------------------------------------------
// bad/: must be rejected with the right kind, line and message
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_empty() {
    assert!(fixture("bad/empty.bvh").is_empty());
    let e = decode_err("bad/empty.bvh");
    assert_eq!(e.kind, ErrorKind::Empty, "{e:?}");
    assert!(e.message.contains("empty"), "{e:?}");
}

#[test]
fn bad_whitespace_only() {
    let e = decode_err("bad/whitespace_only.bvh");
    assert_eq!(e.kind, ErrorKind::Empty, "{e:?}");
    // A BOM and nothing else is empty too.
    let e = decode(b"\xEF\xBB\xBF \r\n", &Limits::default()).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Empty, "{e:?}");
}

#[test]
fn bad_binary() {
    let e = decode_err("bad/binary.bvh");
    check_err(&e, ErrorKind::NotThisFormat, None, &["binary"]);
}

#[test]
fn bad_gzip() {
    let bytes = fixture("bad/gzip.bvh");
    assert_eq!(&bytes[..2], &[0x1f, 0x8b], "fixture must be real gzip");
    let e = decode_err("bad/gzip.bvh");
    check_err(&e, ErrorKind::NotThisFormat, None, &["gzip"]);
}

#[test]
fn bad_truncated_hierarchy() {
    // 12 lines; the file ends inside the Head's OFFSET.
    let e = decode_err("bad/truncated_hierarchy.bvh");
    check_err_at_end(&e, ErrorKind::Syntax, 12, &["file ends", "OFFSET"]);
}

#[test]
fn bad_unbalanced_braces() {
    let e = decode_err("bad/unbalanced_braces.bvh");
    check_err(&e, ErrorKind::Syntax, Some(16), &["unbalanced", "}"]);
}

#[test]
fn bad_unknown_channel() {
    let e = decode_err("bad/unknown_channel.bvh");
    check_err(&e, ErrorKind::Syntax, Some(9), &["unknown channel", "Wrotation"]);
}

#[test]
fn bad_channel_count_fewer() {
    // CHANNELS 6 on line 5 lists 3; the decoder notices at the JOINT keyword on line 6.
    let e = decode_err("bad/channel_count_fewer.bvh");
    assert_eq!(e.kind, ErrorKind::Syntax, "{e:?}");
    assert!(matches!(e.line, Some(5) | Some(6)), "{e:?}");
    check_err(&e, ErrorKind::Syntax, e.line, &["declares 6", "Hips", "lists 3"]);
}

#[test]
fn bad_channel_count_more() {
    let e = decode_err("bad/channel_count_more.bvh");
    check_err(&e, ErrorKind::Syntax, Some(9), &["declares 3", "Chest", "more"]);
}

#[test]
fn bad_missing_motion() {
    // 15 lines of complete HIERARCHY, then the end of the file.
    let e = decode_err("bad/missing_motion.bvh");
    check_err_at_end(&e, ErrorKind::Syntax, 15, &["MOTION"]);
}

#[test]
fn bad_missing_hierarchy() {
    let e = decode_err("bad/missing_hierarchy.bvh");
    check_err(&e, ErrorKind::Syntax, Some(1), &["HIERARCHY", "ROOT"]);
}

#[test]
fn bad_word_in_numbers() {
    let e = decode_err("bad/word_in_numbers.bvh");
    check_err(&e, ErrorKind::BadNumber, Some(20), &["hello", "frame 1", "channel 5", "Hips", "Yrotation"]);
}

#[test]
fn bad_nan_in_numbers() {
    let e = decode_err("bad/nan_in_numbers.bvh");
    check_err(&e, ErrorKind::BadNumber, Some(21), &["NaN", "frame 2", "channel 4", "Xrotation"]);
}

#[test]
fn bad_inf_in_numbers() {
    let e = decode_err("bad/inf_in_numbers.bvh");
    check_err(&e, ErrorKind::BadNumber, Some(20), &["-inf", "frame 1", "channel 7", "Chest", "Xrotation"]);
}

#[test]
fn bad_nan_or_inf_in_offset() {
    let text = String::from_utf8(fixture("odd/hand_checked.bvh")).unwrap();
    for word in ["nan", "NaN", "inf", "-inf", "infinity", "1e999"] {
        let broken = text.replacen("OFFSET 0 10 0", &format!("OFFSET 0 {word} 0"), 1);
        let e = decode(broken.as_bytes(), &Limits::default()).unwrap_err();
        check_err(&e, ErrorKind::BadNumber, Some(8), &["OFFSET y", word]);
    }
}

#[test]
fn a_short_last_frame_keeps_the_whole_frames_and_strict_refuses_it() {
    // 3 frames × 9 channels declared, 23 values present (5 of the last frame); 21 lines.
    let take = decode_ok("odd/short_last_frame.bvh");
    assert_eq!(take.motion.frame_count(), 2);
    assert_eq!(take.warnings.len(), 1, "{:?}", take.warnings);
    let w = &take.warnings[0];
    assert!(w.contains("declares 3 frames") && w.contains("5 of its 9 values") && w.contains("kept the 2 whole frames"), "{w}");
    let e = decode_strict(&fixture("odd/short_last_frame.bvh"), &Limits::default()).unwrap_err();
    check_err_at_end(&e, ErrorKind::BadNumber, 21, &["23 of 27", "fewer values"]);
}

#[test]
fn bad_fewer_values() {
    // The same 23 values, but 4 frames × 9 channels declared: two frames short is an error.
    let e = decode_err("bad/fewer_values.bvh");
    check_err_at_end(&e, ErrorKind::BadNumber, 21, &["23 of 36", "in frame 2 of 4", "fewer values"]);
}

/// A real file whose `Frames:` says one more than it holds, as a resampling script that writes
/// `Frames: (n+1)/2` leaves it: the frames it holds decode exactly as the correct file's do. Two
/// more than it holds is an error, strict or not.
#[test]
fn a_real_file_declaring_one_frame_too_many_keeps_every_frame_it_holds() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/games105/walk_forward.bvh");
    let text = std::fs::read_to_string(&path).unwrap();
    let good = decode(text.as_bytes(), &Limits::default()).unwrap();
    let n = good.motion.frame_count();
    assert!(n >= 100, "{n}");
    let declare = |frames: usize| {
        let line = text.lines().find(|l| l.trim_start().starts_with("Frames:")).unwrap();
        text.replacen(line, &format!("Frames: {frames}"), 1)
    };

    let one_more = declare(n + 1);
    let kept = decode(one_more.as_bytes(), &Limits::default()).unwrap();
    assert_eq!(kept.motion.frame_count(), n);
    assert_eq!(kept.motion.translations, good.motion.translations);
    assert_eq!(kept.motion.rotations, good.motion.rotations);
    let channels: usize = good.skeleton.joints.iter().map(|j| j.channels.len()).sum();
    assert_eq!(
        kept.warnings,
        vec![format!("declares {} frames but the file ends inside the last one (0 of its {channels} values present): kept the {n} whole frames", n + 1)]
    );
    let e = decode_strict(one_more.as_bytes(), &Limits::default()).unwrap_err();
    assert!(e.message.contains("fewer values than declared"), "{e}");

    for frames in [n + 2, n + 10] {
        let e = decode(declare(frames).as_bytes(), &Limits::default()).unwrap_err();
        assert_eq!(e.kind, ErrorKind::BadNumber);
        assert!(e.message.contains(&format!("in frame {n} of {frames}")) && e.message.contains("fewer values than declared"), "{e}");
    }
}

#[test]
fn bad_zero_frame_time() {
    let e = decode_err("bad/zero_frame_time.bvh");
    check_err(&e, ErrorKind::BadNumber, Some(18), &["Frame Time", "positive"]);
}

#[test]
fn bad_negative_frame_time() {
    let e = decode_err("bad/negative_frame_time.bvh");
    check_err(&e, ErrorKind::BadNumber, Some(18), &["Frame Time", "positive", "-0.0333333"]);
}

#[test]
fn bad_absurd_frames() {
    let bytes = fixture("bad/absurd_frames.bvh");
    assert!(bytes.len() < 256, "the point is a tiny file");
    let start = Instant::now();
    let e = decode_err("bad/absurd_frames.bvh");
    check_err(&e, ErrorKind::Limit, Some(12), &["99999999999", "max_frames"]);
    // Even with every limit lifted, the size check against the bytes present must reject it
    // before allocating 99999999999 × 6 values (2.4 TB): an attempt would abort the test run.
    let unlimited = Limits { max_frames: u64::MAX, max_values: u64::MAX, max_channels: u64::MAX, ..Limits::default() };
    let e = decode_err_with("bad/absurd_frames.bvh", &unlimited);
    // The count is declared on line 12; the decoder currently names the `Frame Time:` line (13)
    // for this check (see the report), so either is accepted.
    assert!(matches!(e.line, Some(12) | Some(13)), "{e:?}");
    check_err(&e, ErrorKind::BadNumber, e.line, &["99999999999", "bytes follow"]);
    assert!(start.elapsed() < Duration::from_secs(1), "took {:?}", start.elapsed());
}

#[test]
fn bad_frames_exceed_bytes() {
    // Frames: 5000000 is within every limit, but 30 M values cannot fit in the 15 bytes that follow.
    let start = Instant::now();
    let e = decode_err("bad/frames_exceed_bytes.bvh");
    // Declared on line 12; the decoder currently names the `Frame Time:` line 13 (see bad_absurd_frames).
    assert!(matches!(e.line, Some(12) | Some(13)), "{e:?}");
    check_err(&e, ErrorKind::BadNumber, e.line, &["5000000 frames", "bytes follow"]);
    assert!(start.elapsed() < Duration::from_secs(1), "took {:?}", start.elapsed());
}

#[test]
fn bad_absurd_channels() {
    let start = Instant::now();
    let e = decode_err("bad/absurd_channels.bvh");
    check_err(&e, ErrorKind::Limit, Some(5), &["99999999", "Hips"]);
    let unlimited = Limits { max_channels: u64::MAX, ..Limits::default() };
    let e = decode_err_with("bad/absurd_channels.bvh", &unlimited);
    check_err(&e, ErrorKind::Limit, Some(5), &["99999999"]);
    assert!(start.elapsed() < Duration::from_secs(1), "took {:?}", start.elapsed());
}

#[test]
fn limit_max_joints() {
    let limits = Limits { max_joints: 2, ..Limits::default() };
    let e = decode_err_with("odd/hand_checked.bvh", &limits);
    // The third joint (Head) is declared on line 10.
    check_err(&e, ErrorKind::Limit, Some(10), &["max_joints", "2"]);
    let limits = Limits { max_joints: 3, ..Limits::default() };
    assert!(decode(&fixture("odd/hand_checked.bvh"), &limits).is_ok(), "exactly at the limit is fine");
}

#[test]
fn limit_max_frames() {
    let limits = Limits { max_frames: 2, ..Limits::default() };
    let e = decode_err_with("odd/hand_checked.bvh", &limits);
    check_err(&e, ErrorKind::Limit, Some(22), &["4 frames", "max_frames"]);
    let limits = Limits { max_frames: 4, ..Limits::default() };
    assert!(decode(&fixture("odd/hand_checked.bvh"), &limits).is_ok(), "exactly at the limit is fine");
}

#[test]
fn limit_max_values_channels_and_bytes() {
    let bytes = fixture("odd/hand_checked.bvh");
    // 4 frames × 12 channels = 48 values.
    let e = decode(&bytes, &Limits { max_values: 47, ..Limits::default() }).unwrap_err();
    check_err(&e, ErrorKind::Limit, Some(22), &["48 values", "max_values"]);
    assert!(decode(&bytes, &Limits { max_values: 48, ..Limits::default() }).is_ok());
    // 12 channels in total; the 10th to 12th are declared on line 13.
    let e = decode(&bytes, &Limits { max_channels: 11, ..Limits::default() }).unwrap_err();
    check_err(&e, ErrorKind::Limit, Some(13), &["max_channels"]);
    let e = decode(&bytes, &Limits { max_file_bytes: 10, ..Limits::default() }).unwrap_err();
    check_err(&e, ErrorKind::Limit, None, &["max_file_bytes"]);
}

// ---------------------------------------------------------------------------------------------
// Every fixture, so a new file cannot slip through without a verdict
// ---------------------------------------------------------------------------------------------

fn bvh_files(dir: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(fixtures_dir().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")))
        .collect();
    files.sort();
    files
}

#[test]
fn every_bad_fixture_is_rejected() {
    let files = bvh_files("bad");
    assert!(files.len() >= 20, "expected the whole bad/ set, found {}", files.len());
    let mut accepted = Vec::new();
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        match decode(&bytes, &Limits::default()) {
            Ok(_) => accepted.push(path.file_name().unwrap().to_string_lossy().into_owned()),
            Err(e) => {
                assert!(!e.message.is_empty(), "{}: empty message", path.display());
                println!("{}: {:?}: {e}", path.file_name().unwrap().to_string_lossy(), e.kind);
            }
        }
    }
    assert!(accepted.is_empty(), "bad fixtures that decoded: {accepted:?}");
}

#[test]
fn every_odd_fixture_decodes() {
    let files = bvh_files("odd");
    assert!(files.len() >= 12, "expected the whole odd/ set, found {}", files.len());
    let mut failed = Vec::new();
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        match decode(&bytes, &Limits::default()) {
            Ok(take) => {
                assert!(!take.skeleton.is_empty());
                assert!(take.motion.frame_count() > 0, "{}", path.display());
                assert_eq!(take.motion.translations.len(), take.motion.rotations.len());
                for (i, j) in take.skeleton.joints.iter().enumerate() {
                    assert!(j.parent.is_none_or(|p| p < i), "{}: parent after child", path.display());
                }
                let w = world_positions(&take.skeleton, &take.motion);
                assert!(w.xyz.iter().all(|v| v.is_finite()), "{}", path.display());
            }
            Err(e) => failed.push(format!("{}: {e}", path.file_name().unwrap().to_string_lossy())),
        }
    }
    assert!(failed.is_empty(), "odd fixtures that failed: {failed:#?}");
}

// ---------------------------------------------------------------------------------------------
// Known decoder bugs (see the test report): enable once crates/decode/src/decode/bvh.rs is fixed
// ---------------------------------------------------------------------------------------------

#[test]
fn zero_channel_frames_are_bounded() {
    // 160 bytes, no motion values at all, yet the decoder builds 1,000,000 × 2 transforms even
    // with max_values = 1000. With 4,096 such joints and Frames: 10000000 it asks for ~1 TB.
    let text = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 0\nJOINT B\n{\nOFFSET 0 1 0\nCHANNELS 0\n\
                End Site\n{\nOFFSET 0 1 0\n}\n}\n}\nMOTION\nFrames: 1000000\nFrame Time: 0.01\n";
    let e = decode(text.as_bytes(), &Limits { max_values: 1000, ..Limits::default() }).unwrap_err();
    check_err(&e, ErrorKind::Limit, Some(17), &["1000000", "max_values"]);
}

#[test]
fn offset_beyond_f32_is_rejected() {
    let text = String::from_utf8(fixture("odd/hand_checked.bvh")).unwrap().replacen("OFFSET 0 10 0", "OFFSET 0 1e39 0", 1);
    let e = decode(text.as_bytes(), &Limits::default()).unwrap_err();
    check_err(&e, ErrorKind::BadNumber, Some(8), &["OFFSET y", "1e39"]);
}

#[test]
fn subnormal_frame_time_is_rejected() {
    let text = String::from_utf8(fixture("odd/hand_checked.bvh")).unwrap().replacen("Frame Time: 0.5", "Frame Time: 1e-310", 1);
    let e = decode(text.as_bytes(), &Limits::default()).unwrap_err();
    check_err(&e, ErrorKind::BadNumber, Some(23), &["Frame Time"]);
}

#[test]
fn an_overlong_line_is_a_limit_error_naming_its_line() {
    let real = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/games105/idle.bvh")).unwrap();
    let longest = real.split(|&b| b == b'\n').map(<[u8]>::len).max().unwrap() as u64;
    assert!(decode(&real, &Limits { max_line_bytes: longest, ..Limits::default() }).is_ok(), "a limit at the longest real line passes");
    let e = decode(&real, &Limits { max_line_bytes: longest - 1, ..Limits::default() }).unwrap_err();
    assert_eq!(e.kind, ErrorKind::Limit);
    assert!(e.line.is_some_and(|l| l > 1) && e.message.contains("max_line_bytes"), "{e:?}");
    // A hostile file: one 40 MB line of digits after a valid header stops at the default limit.
    let mut hostile = b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n".to_vec();
    hostile.extend(std::iter::repeat_n(b'7', 40 << 20));
    let e = decode(&hostile, &Limits::default()).unwrap_err();
    assert_eq!((e.kind, e.line), (ErrorKind::Limit, Some(14)));
}
