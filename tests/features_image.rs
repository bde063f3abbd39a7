//! Canonical positions, scaling and the bicubic resize, against hand-computed values and an
//! independent resampler (and PIL, where Python with Pillow is installed).

mod features_common;

use std::time::Instant;

use features_common::*;
use glam::{Quat, Vec3};
use motionlake::features::*;
use motionlake::motion::{Joint, Motion, Skeleton};

// ---------------------------------------------------------------------------------------------
// A synthetic rig: one joint per canonical joint plus two thigh roots, Y up, facing +Z, left = +X.
//
//   0 hips (root)          1 lower spine (0,1,0)   2 upper spine (0,1,0)  3 neck (0,1,0)  4 head (0,1,0)
//   5/6 shoulders (±1,0,0) on 2, 7/8 elbows, 9/10 wrists, 11/12 hands: each (±1,0,0) further out
//   13/14 thighs (±0.5,0,0) on 0, 15/16 knees (0,-2,0), 17/18 ankles (0,-2,0), 19/20 toes (0,-0.5,1)
//
// Rest positions relative to the hips: head (0,4,0), left hand (4,2,0), right hand (-4,2,0),
// left knee (0.5,-2,0), left ankle (0.5,-4,0), left toe (0.5,-4.5,1). Leg length = 2 + 2 = 4.
// ---------------------------------------------------------------------------------------------

const CANON_TO_JOINT: [usize; 19] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 15, 16, 17, 18, 19, 20];

fn rig() -> Skeleton {
    let j = |name: &str, parent: Option<usize>, offset: [f64; 3]| Joint {
        name: name.into(),
        parent,
        offset,
        end_site: None,
        channels: vec![],
    };
    Skeleton {
        joints: vec![
            j("hips", None, [0.0, 0.0, 0.0]),
            j("spine", Some(0), [0.0, 1.0, 0.0]),
            j("chest", Some(1), [0.0, 1.0, 0.0]),
            j("neck", Some(2), [0.0, 1.0, 0.0]),
            j("head", Some(3), [0.0, 1.0, 0.0]),
            j("l_shoulder", Some(2), [1.0, 0.0, 0.0]),
            j("r_shoulder", Some(2), [-1.0, 0.0, 0.0]),
            j("l_elbow", Some(5), [1.0, 0.0, 0.0]),
            j("r_elbow", Some(6), [-1.0, 0.0, 0.0]),
            j("l_wrist", Some(7), [1.0, 0.0, 0.0]),
            j("r_wrist", Some(8), [-1.0, 0.0, 0.0]),
            j("l_hand", Some(9), [1.0, 0.0, 0.0]),
            j("r_hand", Some(10), [-1.0, 0.0, 0.0]),
            j("l_thigh", Some(0), [0.5, 0.0, 0.0]),
            j("r_thigh", Some(0), [-0.5, 0.0, 0.0]),
            j("l_knee", Some(13), [0.0, -2.0, 0.0]),
            j("r_knee", Some(14), [0.0, -2.0, 0.0]),
            j("l_ankle", Some(15), [0.0, -2.0, 0.0]),
            j("r_ankle", Some(16), [0.0, -2.0, 0.0]),
            j("l_toe", Some(17), [0.0, -0.5, 1.0]),
            j("r_toe", Some(18), [0.0, -0.5, 1.0]),
        ],
    }
}

fn mapping() -> CanonicalMapping {
    CanonicalMapping {
        sources: CANON_TO_JOINT.map(Source::Joint),
        method: "test".into(),
        base_method: "test".into(),
        confidence: 1.0,
        notes: vec![],
    }
}

/// Three frames: (0) root at (0,5,0); (1) root at (10,5,3) turned 180° about Y; (2) root at
/// (1,5.5,2), left shoulder raised 90° about Z (left arm straight up: hand at (1,5,0) locally).
fn motion(skeleton: &Skeleton) -> Motion {
    let n = skeleton.len();
    let mut translations = Vec::new();
    let mut rotations = Vec::new();
    for f in 0..3 {
        for (i, j) in skeleton.joints.iter().enumerate() {
            let mut t = Vec3::from_array(j.offset.map(|v| v as f32));
            let mut r = Quat::IDENTITY;
            if i == 0 {
                t = [Vec3::new(0.0, 5.0, 0.0), Vec3::new(10.0, 5.0, 3.0), Vec3::new(1.0, 5.5, 2.0)][f];
                if f == 1 {
                    r = Quat::from_xyzw(0.0, 1.0, 0.0, 0.0);
                }
            }
            if i == 5 && f == 2 {
                r = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
            }
            translations.push(t);
            rotations.push(r);
        }
    }
    Motion { fps: 30.0, joint_count: n, translations, rotations, scales: vec![] }
}

fn positions(frame: LocalFrame) -> CanonicalPositions {
    let s = rig();
    canonical_positions(&s, &motion(&s), &mapping(), &FeatureOptions { frame, ..FeatureOptions::default() }).unwrap()
}

fn close(a: [f32; 3], b: [f32; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() < 1e-5)
}

#[test]
fn root_frame_positions_of_a_synthetic_take() {
    use CanonicalJoint::*;
    let p = positions(LocalFrame::Root);
    assert_eq!(p.frames, 3);
    assert_eq!(p.xyz.len(), 3 * 19 * 3);
    assert_eq!(p.leg_length, 4.0);
    for f in 0..2 {
        // The root's translation and rotation are gone: both frames are the rest pose.
        assert!(close(p.joint(f, Hips).unwrap(), [0.0, 0.0, 0.0]));
        assert!(close(p.joint(f, Head).unwrap(), [0.0, 4.0, 0.0]));
        assert!(close(p.joint(f, LeftHand).unwrap(), [4.0, 2.0, 0.0]), "{f}: {:?}", p.joint(f, LeftHand));
        assert!(close(p.joint(f, RightHand).unwrap(), [-4.0, 2.0, 0.0]));
        assert!(close(p.joint(f, LeftFoot).unwrap(), [0.5, -4.5, 1.0]));
    }
    assert!(close(p.joint(2, LeftElbow).unwrap(), [1.0, 3.0, 0.0]));
    assert!(close(p.joint(2, LeftHand).unwrap(), [1.0, 5.0, 0.0]));
    // This rig's hips axes already are left/up/forward, so the body frame is the root frame.
    let b = positions(LocalFrame::Body);
    for (x, y) in p.xyz.iter().zip(&b.xyz) {
        assert!((x - y).abs() < 1e-5);
    }
}

#[test]
fn heading_frame_removes_ground_translation_and_yaw_only() {
    use CanonicalJoint::*;
    let p = positions(LocalFrame::Heading);
    assert_eq!(p.frame, LocalFrame::Heading);
    // Height above the ground plane stays: the hips are 5 up (5.5 in frame 2).
    assert!(close(p.joint(0, Hips).unwrap(), [0.0, 5.0, 0.0]));
    assert!(close(p.joint(0, LeftHand).unwrap(), [4.0, 7.0, 0.0]));
    // Frame 1 faces -Z in the world; heading removes that, so it reads like frame 0.
    assert!(close(p.joint(1, Hips).unwrap(), [0.0, 5.0, 0.0]));
    assert!(close(p.joint(1, LeftHand).unwrap(), [4.0, 7.0, 0.0]), "{:?}", p.joint(1, LeftHand));
    assert!(close(p.joint(1, LeftFoot).unwrap(), [0.5, 0.5, 1.0]));
    assert!(close(p.joint(2, LeftHand).unwrap(), [1.0, 10.5, 0.0]));
    // World: nothing removed. Frame 1 is turned 180° about Y at (10, 5, 3).
    let w = positions(LocalFrame::World);
    assert!(close(w.joint(1, Hips).unwrap(), [10.0, 5.0, 3.0]));
    assert!(close(w.joint(1, LeftHand).unwrap(), [6.0, 7.0, 3.0]));
    assert!(close(w.joint(1, LeftFoot).unwrap(), [9.5, 0.5, 2.0]));
}

#[test]
fn body_frame_does_not_depend_on_the_rigs_local_axes() {
    // The same motion on a rig whose every joint frame is turned by q (bones along local axes, as
    // Bandai Namco and glTF rigs do): world positions are equal, root-frame positions are not,
    // body-frame positions are.
    let s = rig();
    let m = motion(&s);
    let q = Quat::from_euler(glam::EulerRot::ZYX, 0.7, -1.1, 0.4);
    let turned = Skeleton {
        joints: s
            .joints
            .iter()
            .map(|j| {
                let o = q.inverse() * Vec3::from_array(j.offset.map(|v| v as f32));
                Joint { offset: o.to_array().map(f64::from), ..j.clone() }
            })
            .collect(),
    };
    let n = s.len();
    let mut tm = m.clone();
    for f in 0..3 {
        for i in 0..n {
            let k = f * n + i;
            if i == 0 {
                tm.rotations[k] = m.rotations[k] * q;
            } else {
                tm.rotations[k] = q.inverse() * m.rotations[k] * q;
                tm.translations[k] = q.inverse() * m.translations[k];
            }
        }
    }
    let world_a = motionlake::kinematics::world_positions(&s, &m);
    let world_b = motionlake::kinematics::world_positions(&turned, &tm);
    for (a, b) in world_a.xyz.iter().zip(&world_b.xyz) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
    let opts = |frame| FeatureOptions { frame, ..FeatureOptions::default() };
    let body_a = canonical_positions(&s, &m, &mapping(), &opts(LocalFrame::Body)).unwrap();
    let body_b = canonical_positions(&turned, &tm, &mapping(), &opts(LocalFrame::Body)).unwrap();
    for (a, b) in body_a.xyz.iter().zip(&body_b.xyz) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
    let root_b = canonical_positions(&turned, &tm, &mapping(), &opts(LocalFrame::Root)).unwrap();
    assert!(root_b.xyz.iter().zip(&body_a.xyz).any(|(a, b)| (a - b).abs() > 0.5));
    let head_b = canonical_positions(&turned, &tm, &mapping(), &opts(LocalFrame::Heading)).unwrap();
    let head_a = canonical_positions(&s, &m, &mapping(), &opts(LocalFrame::Heading)).unwrap();
    for (a, b) in head_a.xyz.iter().zip(&head_b.xyz) {
        assert!((a - b).abs() < 1e-4, "{a} vs {b}");
    }
}

/// The identity resampler (19 → 19 rows: every weight is 0, 1, 0, 0) makes pixels the scaled
/// values themselves.
fn image19(p: &CanonicalPositions, scaling: &Scaling) -> (MotionImage, ImageScaling) {
    motion_image(p, scaling, &Resampler::new(19).unwrap()).unwrap()
}

#[test]
fn per_take_pixels_match_hand_computed_values() {
    use CanonicalJoint::*;
    let p = positions(LocalFrame::Root);
    let (img, sc) = image19(&p, &Scaling::PerTake);
    // x: right hand -4 .. left hand 4; y: left toe -4.5 .. raised left hand 5; z: 0 .. toes 1.
    assert_eq!(sc.mode, ScalingMode::PerTake);
    assert!(close(sc.min, [-4.0, -4.5, 0.0]), "{sc:?}");
    assert!(close(sc.max, [4.0, 5.0, 1.0]), "{sc:?}");
    assert_eq!(sc.divisor, 1.0);
    assert_eq!((img.height, img.frames, img.pixels.len()), (19, 3, 3 * 19 * 3));
    let px = |f: usize, j: CanonicalJoint| img.pixel(f, j.index()).unwrap();
    // hips (0,0,0): x (0+4)·255/8 = 127.5 → 128 (half away from zero), y 4.5·255/9.5 = 120.79 → 121.
    assert_eq!(px(0, Hips), [128, 121, 0]);
    // head (0,4,0): y 8.5·255/9.5 = 228.16 → 228.
    assert_eq!(px(0, Head), [128, 228, 0]);
    // left hand (4,2,0): y 6.5·255/9.5 = 174.47 → 174.
    assert_eq!(px(0, LeftHand), [255, 174, 0]);
    assert_eq!(px(1, LeftHand), [255, 174, 0]);
    // raised left hand (1,5,0): x 5·255/8 = 159.375 → 159.
    assert_eq!(px(2, LeftHand), [159, 255, 0]);
    // left toe (0.5,-4.5,1): x 4.5·255/8 = 143.44 → 143.
    assert_eq!(px(0, LeftFoot), [143, 0, 255]);
    assert_eq!(px(0, RightHand), [0, 174, 0]);
    // Layout: frame-major columns, rows in canonical order, RGB interleaved.
    assert_eq!(img.column(2).len(), 19 * 3);
    assert_eq!(&img.column(2)[LeftHand.index() * 3..LeftHand.index() * 3 + 3], &[159, 255, 0]);
    assert_eq!(img.pixels[(2 * 19 + LeftHand.index()) * 3], 159);
    assert!(img.column(3).is_empty());
    assert_eq!(img.pixel(0, 19), None);
}

#[test]
fn dataset_scaling_is_in_leg_lengths_and_clamps() {
    use CanonicalJoint::*;
    let p = positions(LocalFrame::Root);
    // ±0.5 leg lengths = ±2 units: the hands (±4) clamp, the hips sit in the middle.
    let (img, sc) = image19(&p, &Scaling::Dataset { min: [-0.5; 3], max: [0.5; 3] });
    assert_eq!((sc.mode, sc.divisor), (ScalingMode::Dataset, 4.0));
    assert_eq!(img.pixel(0, Hips.index()).unwrap(), [128, 128, 128]);
    assert_eq!(img.pixel(0, LeftHand.index()).unwrap(), [255, 255, 128]);
    assert_eq!(img.pixel(0, RightHand.index()).unwrap(), [0, 255, 128]);
    // left knee (0.5,-2,0) = (0.125,-0.5,0) leg lengths: x 0.625·255 = 159.375 → 159.
    assert_eq!(img.pixel(0, LeftKnee.index()).unwrap(), [159, 0, 128]);
    // A degenerate axis (max == min) maps to 0.
    let (img, _) = image19(&p, &Scaling::Dataset { min: [0.0, -1.0, -1.0], max: [0.0, 1.5, 1.0] });
    assert!(img.pixels.chunks(3).all(|c| c[0] == 0));
}

#[test]
fn dataset_ranges_are_unit_free() {
    // The same take in centimetres and in metres: identical normalised ranges and images.
    let s = rig();
    let m = motion(&s);
    let cm = Skeleton { joints: s.joints.iter().map(|j| Joint { offset: j.offset.map(|v| v * 100.0), ..j.clone() }).collect() };
    let mut mcm = m.clone();
    for t in mcm.translations.iter_mut() {
        *t *= 100.0;
    }
    let opts = FeatureOptions::default();
    let a = canonical_positions(&s, &m, &mapping(), &opts).unwrap();
    let b = canonical_positions(&cm, &mcm, &mapping(), &opts).unwrap();
    assert!((b.leg_length - 400.0).abs() < 1e-3);
    let mut ra = DatasetRanges::new();
    ra.accumulate(&a).unwrap();
    let mut rb = DatasetRanges::new();
    rb.accumulate(&b).unwrap();
    for i in 0..3 {
        assert!((ra.min[i] - rb.min[i]).abs() < 1e-5 && (ra.max[i] - rb.max[i]).abs() < 1e-5);
    }
    assert!(close(ra.min, [-1.0, -4.5 / 4.0, 0.0]), "{ra:?}");
    assert!(close(ra.max, [1.0, 5.0 / 4.0, 0.25]), "{ra:?}");
    let mut merged = DatasetRanges::new();
    merged.merge(&ra).unwrap();
    merged.merge(&rb).unwrap();
    merged.merge(&DatasetRanges::new()).unwrap();
    assert_eq!((merged.takes, merged.frames), (2, 6));
    let scaling = merged.scaling().unwrap();
    let r = Resampler::default();
    let (ia, _) = motion_image(&a, &scaling, &r).unwrap();
    let (ib, _) = motion_image(&b, &scaling, &r).unwrap();
    assert_eq!(ia, ib);
    let (pa, _) = motion_image(&a, &Scaling::PerTake, &r).unwrap();
    let (pb, _) = motion_image(&b, &Scaling::PerTake, &r).unwrap();
    assert_eq!(pa, pb);
    assert!(DatasetRanges::new().scaling().is_none());
    // Mixing local frames in one range is refused.
    let h = canonical_positions(&s, &m, &mapping(), &FeatureOptions { frame: LocalFrame::Heading, ..opts }).unwrap();
    assert!(merged.accumulate(&h).is_err());
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let s = rig();
    let mut m = motion(&s);
    m.rotations.pop();
    assert!(canonical_positions(&s, &m, &mapping(), &FeatureOptions::default()).is_err());
    let m = motion(&s);
    let mut bad = mapping();
    bad.sources[3] = Source::Joint(99);
    assert!(canonical_positions(&s, &m, &bad, &FeatureOptions::default()).is_err());
    let zero_up = FeatureOptions { up: Vec3::ZERO, ..FeatureOptions::default() };
    assert!(canonical_positions(&s, &m, &mapping(), &zero_up).is_err());
    assert!(Resampler::new(0).is_none());
    let p = positions(LocalFrame::Root);
    assert!(motion_image(&p, &Scaling::PerTake, &Resampler::with_rows(20, 224).unwrap()).is_err());
    // No frames: an empty image.
    let empty = CanonicalPositions::default();
    let (img, sc) = motion_image(&empty, &Scaling::PerTake, &Resampler::default()).unwrap();
    assert_eq!((img.frames, img.pixels.len(), sc.min, sc.max), (0, 0, [0.0; 3], [0.0; 3]));
}

// ---------------------------------------------------------------------------------------------
// Bicubic resize
// ---------------------------------------------------------------------------------------------

/// Keys (1981) cubic convolution, a = -0.5, written out independently of the library.
fn keys_reference(x: f64) -> f64 {
    let x = x.abs();
    if x < 1.0 {
        1.5 * x * x * x - 2.5 * x * x + 1.0
    } else if x < 2.0 {
        -0.5 * x * x * x + 2.5 * x * x - 4.0 * x + 2.0
    } else {
        0.0
    }
}

/// A direct resampler: every source row within reach, edge rows replicated, no precomputation.
fn reference_resize(src: &[f64], dst_rows: usize) -> Vec<f64> {
    let n = src.len();
    (0..dst_rows)
        .map(|d| {
            let s = (d as f64 + 0.5) * n as f64 / dst_rows as f64 - 0.5;
            let mut acc = 0.0;
            for i in -4..(n as i64 + 4) {
                let w = keys_reference(s - i as f64);
                if w != 0.0 {
                    acc += w * src[i.clamp(0, n as i64 - 1) as usize];
                }
            }
            acc
        })
        .collect()
}

#[test]
fn bicubic_kernel_by_hand() {
    // W(0.25), W(0.75), W(1.25), W(1.75) for a = -0.5, computed by hand.
    for (x, w) in [(0.0, 1.0), (0.25, 0.8671875), (0.75, 0.2265625), (1.0, 0.0), (1.25, -0.0703125), (1.75, -0.0234375), (2.0, 0.0)] {
        assert!((resize::keys_cubic(x) - w).abs() < 1e-12, "W({x})");
        assert!((resize::keys_cubic(-x) - w).abs() < 1e-12, "W(-{x})");
    }
    // 19 → 38 rows, column 100 + 10·i. Row 0 samples s = 0.5·0.5 − 0.5 = −0.25: taps −2, −1, 0
    // (clamped to row 0) and 1 with weights W(1.75), W(0.75), W(0.25), W(1.25):
    // 100·(1 + 0.0703125) + 110·(−0.0703125) = 99.296875 → 99.
    let r = Resampler::with_rows(19, 38).unwrap();
    let (idx, w) = r.taps(0).unwrap();
    assert_eq!(idx, [0, 0, 0, 1]);
    for (a, b) in w.iter().zip([-0.0234375f32, 0.2265625, 0.8671875, -0.0703125]) {
        assert!((a - b).abs() < 1e-7);
    }
    let src: Vec<f32> = (0..19).map(|i| 100.0 + 10.0 * i as f32).collect();
    let mut out = vec![0f32; 38];
    r.resample_f32(&src, 1, &mut out);
    assert!((out[0] - 99.296875).abs() < 1e-4, "{}", out[0]);
    // Inside, the cubic reproduces the line exactly: row 10 samples s = 4.75 → 147.5 → 148.
    assert!((out[10] - 147.5).abs() < 1e-4);
    let mut bytes = vec![0u8; 38];
    r.resample_u8(&src, 1, &mut bytes);
    assert_eq!((bytes[0], bytes[10]), (99, 148));
    // 19 → 19 is the identity.
    let id = Resampler::new(19).unwrap();
    for row in 0..19 {
        assert_eq!(id.taps(row).unwrap().1, [0.0, 1.0, 0.0, 0.0]);
    }
}

/// A small deterministic generator (no dependency): xorshift64*.
fn noise(seed: u64, n: usize) -> Vec<f64> {
    let mut x = seed.max(1);
    (0..n)
        .map(|_| {
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            ((x.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64) * 255.0
        })
        .collect()
}

#[test]
fn bicubic_matches_an_independent_resampler() {
    for (seed, h) in [(1u64, 224usize), (2, 100), (3, 38), (4, 19), (5, 7), (6, 1), (7, 500)] {
        let r = Resampler::new(h).unwrap();
        let src = noise(seed, 19 * 3);
        let src32: Vec<f32> = src.iter().map(|v| *v as f32).collect();
        let mut got = vec![0f32; h * 3];
        r.resample_f32(&src32, 3, &mut got);
        let mut got8 = vec![0u8; h * 3];
        r.resample_u8(&src32, 3, &mut got8);
        for c in 0..3 {
            let column: Vec<f64> = (0..19).map(|i| src[i * 3 + c]).collect();
            let want = reference_resize(&column, h);
            for d in 0..h {
                let g = got[d * 3 + c] as f64;
                assert!((g - want[d]).abs() < 1e-3, "H={h} row {d} ch {c}: {g} vs {}", want[d]);
                let w8 = want[d].round().clamp(0.0, 255.0) as u8;
                // Rounding can differ only where the float is within f32 error of a .5.
                assert!(got8[d * 3 + c] == w8 || (want[d].fract() - 0.5).abs() < 1e-3, "H={h} row {d}");
            }
        }
    }
}

#[test]
fn bicubic_matches_pillow_inside_the_edges() {
    // Pillow renormalises the taps at the borders instead of replicating rows, so only rows whose
    // four taps are all inside the source are compared (all but the first and last 7 of 224).
    let Some(python) = common::python_with(&["PIL.Image"]) else { return };
    let (w, h) = (5usize, 224usize);
    let src: Vec<u8> = noise(42, 19 * w * 3).iter().map(|v| v.round() as u8).collect(); // row-major 19 × w
    let dir = tempfile::tempdir().unwrap();
    let (inp, out) = (dir.path().join("in.raw"), dir.path().join("out.raw"));
    std::fs::write(&inp, &src).unwrap();
    let script = format!(
        "from PIL import Image\nim = Image.frombytes('RGB', ({w}, 19), open(r'{}', 'rb').read())\n\
         open(r'{}', 'wb').write(im.resize(({w}, {h}), Image.BICUBIC).tobytes())\n",
        inp.display(),
        out.display()
    );
    let status = std::process::Command::new(&python).args(["-c", &script]).status().unwrap();
    assert!(status.success());
    let pil = std::fs::read(&out).unwrap();
    assert_eq!(pil.len(), w * h * 3);
    let r = Resampler::new(h).unwrap();
    let (mut compared, mut exact) = (0, 0);
    for x in 0..w {
        // One column of the row-major image, as our column-major resize takes it.
        let column: Vec<f32> = (0..19).flat_map(|row| (0..3).map(move |c| (row, c))).map(|(row, c)| src[(row * w + x) * 3 + c] as f32).collect();
        let mut ours = vec![0u8; h * 3];
        r.resample_u8(&column, 3, &mut ours);
        for d in 0..h {
            let s = (d as f64 + 0.5) * 19.0 / h as f64 - 0.5;
            if !(s.floor() >= 1.0 && s.floor() + 2.0 <= 18.0) {
                continue;
            }
            for c in 0..3 {
                let a = ours[d * 3 + c] as i32;
                let b = pil[(d * w + x) * 3 + c] as i32;
                assert!((a - b).abs() <= 1, "column {x} row {d} ch {c}: ours {a}, PIL {b}");
                compared += 1;
                exact += (a == b) as usize;
            }
        }
    }
    // 188 of 224 rows have all four taps inside 19 rows.
    assert_eq!(compared, w * 3 * 188);
    eprintln!("Pillow: {exact} of {compared} interior values identical, the rest within 1");
    assert!(exact * 10 > compared * 9, "{exact} of {compared}");
}

// ---------------------------------------------------------------------------------------------
// Real takes
// ---------------------------------------------------------------------------------------------

/// Mean position of a canonical joint over a take, in leg lengths.
fn mean(p: &CanonicalPositions, j: CanonicalJoint) -> [f32; 3] {
    let mut s = [0f32; 3];
    for f in 0..p.frames {
        let v = p.joint(f, j).unwrap();
        for a in 0..3 {
            s[a] += v[a] / p.leg_length / p.frames as f32;
        }
    }
    s
}

#[test]
fn body_frame_reads_the_same_on_every_corpus_rig() {
    use CanonicalJoint::*;
    let mut takes = Vec::new();
    for d in ["permissive/cmu", "permissive/games105"] {
        if let Some(p) = corpus(d) {
            takes.extend(bvh_files(&p).into_iter().map(|f| (f.display().to_string(), load_bvh(&f))));
        }
    }
    if let Some(p) = corpus("bandai1/data/dataset-1_walk_normal_001.bvh") {
        takes.push(("bandai walk".into(), load_bvh(&p)));
    }
    for g in ["permissive/gltf/RobotExpressive.glb", "permissive/gltf/RiggedFigure.gltf"] {
        if let Some(p) = corpus(g) {
            // Clips where the robot stands on its feet; it lies down in Death, sits in Sitting.
            let upright = |c: &str| !g.contains("Robot") || ["Idle", "Walking", "Running", "Standing", "Wave", "Yes", "No"].contains(&c);
            takes.extend(load_gltf(&p).into_iter().filter(|t| upright(&t.clip)).map(|t| (format!("{g} {}", t.clip), t)));
        }
    }
    for (name, t) in &takes {
        let m = map_take(&t.skeleton, &t.motion, None).unwrap();
        let p = canonical_positions(&t.skeleton, &t.motion, &m, &FeatureOptions::default()).unwrap();
        assert!(p.leg_length > 0.0, "{name}");
        // x = left, y = up, z = forward, whatever the rig's units and local axes.
        let (head, lsh, rsh, lkn, rkn) = (mean(&p, Head), mean(&p, LeftShoulder), mean(&p, RightShoulder), mean(&p, LeftKnee), mean(&p, RightKnee));
        assert!(head[1] > 0.3, "{name}: head {head:?}");
        assert!(lsh[0] > 0.05 && rsh[0] < -0.05, "{name}: shoulders {lsh:?} {rsh:?}");
        assert!(lkn[0] > rkn[0], "{name}: knees {lkn:?} {rkn:?}");
        let ankles = [mean(&p, LeftAnkle), mean(&p, RightAnkle)];
        // (The robot runs with its knees high, and its torso leans on its pelvis, which tilts
        // the body frame: its ankles average only -0.4 leg lengths below the hips.)
        assert!(ankles[0][1] < -0.3 && ankles[1][1] < -0.3, "{name}: ankles {ankles:?}");
        let toes = mean(&p, LeftFoot)[2] - mean(&p, LeftAnkle)[2] + mean(&p, RightFoot)[2] - mean(&p, RightAnkle)[2];
        assert!(toes > 0.05, "{name}: toes point back ({toes})");
        // Heading keeps height: the head is well above the ground.
        let hp = canonical_positions(&t.skeleton, &t.motion, &m, &FeatureOptions { frame: LocalFrame::Heading, ..Default::default() }).unwrap();
        assert!(mean(&hp, Head)[1] > 1.2, "{name}: {:?}", mean(&hp, Head));
    }
}

#[test]
fn real_take_image_and_speed() {
    let Some(f) = corpus("permissive/cmu/131_02.bvh") else { return };
    let take = load_bvh(&f);
    let m = map_take(&take.skeleton, &take.motion, None).unwrap();
    let r = Resampler::default();
    let t0 = Instant::now();
    let p = canonical_positions(&take.skeleton, &take.motion, &m, &FeatureOptions::default()).unwrap();
    let t1 = Instant::now();
    let (img, sc) = motion_image(&p, &Scaling::PerTake, &r).unwrap();
    let t2 = Instant::now();
    let frames = take.motion.frame_count();
    eprintln!(
        "131_02: {frames} frames × {} joints: positions {:?} ({:.2} µs/frame), image 224 rows {:?} ({:.2} µs/frame)",
        take.skeleton.len(),
        t1 - t0,
        (t1 - t0).as_secs_f64() * 1e6 / frames as f64,
        t2 - t1,
        (t2 - t1).as_secs_f64() * 1e6 / frames as f64
    );
    assert_eq!((img.frames, img.height, img.pixels.len()), (frames, 224, frames * 224 * 3));
    for a in 0..3 {
        assert!(sc.max[a] > sc.min[a]);
    }
    // Every channel uses the whole range somewhere (per-take scaling maps min to 0, max to 255).
    for c in 0..3 {
        let (lo, hi) = img.pixels.iter().skip(c).step_by(3).fold((255u8, 0u8), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(lo <= 2 && hi >= 253, "channel {c}: {lo}..{hi}");
    }
}
