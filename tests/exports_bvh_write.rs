//! Integration tests for the BVH writer: real corpus takes (skipped where the corpus is absent)
//! are cut, written, decoded again with the project's own decoder and compared joint by joint and
//! frame by frame in world space.

mod common;

use std::collections::HashMap;
use std::path::Path;

use motionlake::decode::{decode, DecodeOptions, Format};
use motionlake::exports::bvh_write::{channels_for, write_bvh, BvhWriteError, GLTF_ROTATION_ORDER};
use motionlake::kinematics::world_positions;
use motionlake::motion::{Channel, Motion, Skeleton, Take};

fn decode_file(path: &Path) -> Vec<Take> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let format = Format::from_path(path).unwrap();
    decode(format, &bytes, path, &DecodeOptions::default()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn decode_text(text: &str) -> Take {
    let mut takes = decode(Format::Bvh, text.as_bytes(), Path::new("written.bvh"), &DecodeOptions::default())
        .unwrap_or_else(|e| panic!("written BVH does not decode: {e}"));
    assert_eq!(takes.len(), 1);
    takes.remove(0)
}

/// Frames `range` of a motion, as a motion of their own.
fn slice(motion: &Motion, range: std::ops::Range<usize>) -> Motion {
    let n = motion.joint_count;
    Motion {
        fps: motion.fps,
        joint_count: n,
        translations: motion.translations[range.start * n..range.end * n].to_vec(),
        rotations: motion.rotations[range.start * n..range.end * n].to_vec(),
        scales: if motion.scales.is_empty() { Vec::new() } else { motion.scales[range.start * n..range.end * n].to_vec() },
    }
}

/// Writes frames 10..70 (or fewer where the take is short), decodes them and checks the
/// hierarchy and every joint's world position; returns (max world error, skeleton size, written
/// bytes, bytes of the source's lines for those frames).
fn round_trip_bvh(path: &Path) -> (f32, f32, usize, usize) {
    let take = decode_file(path).remove(0);
    let frames = take.motion.frame_count();
    let range = 10.min(frames / 4)..70.min(frames);
    let text = write_bvh(&take.skeleton, &take.motion, range.clone()).unwrap();
    let back = decode_text(&text);
    assert!(back.warnings.is_empty(), "{}: {:?}", path.display(), back.warnings);

    // BVH sources keep their hierarchy exactly: names, parents, offsets, End Sites, channels.
    assert_eq!(back.skeleton.len(), take.skeleton.len());
    for (got, want) in back.skeleton.joints.iter().zip(&take.skeleton.joints) {
        assert_eq!(got.name, want.name);
        assert_eq!(got.parent, want.parent, "{}", want.name);
        assert_eq!(got.offset, want.offset, "{}", want.name);
        assert_eq!(got.channels, want.channels, "{}", want.name);
        let leaf = !take.skeleton.joints.iter().any(|j| j.parent.is_some_and(|p| take.skeleton.joints[p].name == want.name));
        match want.end_site {
            Some(e) => assert_eq!(got.end_site, Some(e), "{}", want.name),
            None if leaf => assert_eq!(got.end_site, Some([0.0; 3]), "{}", want.name),
            None => assert_eq!(got.end_site, None, "{}", want.name),
        }
    }
    assert_eq!(back.motion.frame_count(), range.len());
    assert!((back.motion.fps - take.motion.fps).abs() <= take.motion.fps * 1e-12, "{} vs {}", back.motion.fps, take.motion.fps);

    let want = world_positions(&take.skeleton, &take.motion);
    let got = world_positions(&back.skeleton, &back.motion);
    let mut max_err = 0.0f32;
    let mut size = 0.0f32;
    for (f, source_frame) in range.clone().enumerate() {
        for j in 0..take.skeleton.len() {
            let w = want.joint(source_frame, j);
            max_err = max_err.max((got.joint(f, j) - w).abs().max_element());
            size = size.max((w - want.joint(source_frame, 0)).length());
        }
    }
    assert!(max_err <= 1e-3, "{}: max world error {max_err}", path.display());

    let source = std::fs::read_to_string(path).unwrap();
    let motion_lines: Vec<&str> = source.split_once("Frame Time:").unwrap().1.lines().skip(1).collect();
    let source_bytes: usize = motion_lines[range.clone()].iter().map(|l| l.len() + 1).sum();
    let written_bytes = text.split_once("Frame Time:").unwrap().1.len();
    eprintln!(
        "{}: frames {range:?}, max world error {max_err:.3e} (body reach {size:.1}), motion bytes written {written_bytes} vs source {source_bytes}, file {} bytes",
        path.file_name().unwrap().to_string_lossy(),
        text.len()
    );
    (max_err, size, written_bytes, source_bytes)
}

#[test]
fn cmu_takes_round_trip() {
    let Some(dir) = common::corpus("permissive/cmu") else { return };
    // 131_*: 3dsMax naming, ZXY and ZYX mixed; 16_*: Hahne naming, ZYX.
    for name in ["131_01.bvh", "131_03.bvh", "16_27.bvh", "16_34.bvh"] {
        round_trip_bvh(&dir.join(name));
    }
}

#[test]
fn games105_takes_round_trip() {
    let Some(dir) = common::corpus("permissive/games105") else { return };
    // XYZ order, metres; run_forward has only 45 frames.
    for name in ["walk_and_turn_left.bvh", "run_forward.bvh", "idle.bvh"] {
        round_trip_bvh(&dir.join(name));
    }
}

#[test]
fn bandai_takes_round_trip() {
    let Some(dir) = common::corpus("bandai1/data") else { return };
    // Six channels on every joint: child position channels equal to the OFFSETs.
    for name in ["dataset-1_bow_active_001.bvh", "dataset-1_walk_normal_001.bvh", "dataset-1_dance-short_normal_001.bvh"] {
        let path = dir.join(name);
        if path.exists() {
            round_trip_bvh(&path);
        } else {
            common::skip(&format!("{} is absent", path.display()));
        }
    }
}

/// The product of the uniform scales (mean of the three components) of `joint`'s ancestors in
/// `frame`, nearest first: what the writer bakes into the joint's translation.
fn ancestor_scale(skeleton: &Skeleton, motion: &Motion, joint: usize, frame: usize) -> f64 {
    let mut scale = 1.0;
    let mut j = joint;
    while let Some(p) = skeleton.joints[j].parent {
        let s = motion.scales[frame * motion.joint_count + p];
        scale *= (f64::from(s.x) + f64::from(s.y) + f64::from(s.z)) / 3.0;
        j = p;
    }
    scale
}

/// RobotExpressive: every animation over its 43-joint skin. Its root joint carries the Armature
/// node's uniform scale of 100 (folded in by the decoder) and every other joint a scale within
/// 2e-5 of 1, so no animation has unit scales throughout. The writer bakes the scales into the
/// translations and OFFSETs, so the re-decoded file's world positions are compared directly with
/// the original take's (with its scales), for the whole take and for a clip that does not start
/// at frame 0; the error is bounded relative to the figure's size (its largest distance of a joint
/// from the root).
#[test]
fn robot_expressive_round_trips() {
    let Some(dir) = common::corpus("permissive/gltf") else { return };
    let path = dir.join("RobotExpressive.glb");
    let takes = decode_file(&path);
    assert_eq!(takes.len(), 14);
    let mut worst = 0.0f32;
    let mut reach_all = 0.0f32;
    for take in &takes {
        let skeleton = &take.skeleton;
        let motion = &take.motion;
        let frames = motion.frame_count();
        assert_eq!(motion.scales.len(), motion.translations.len(), "{}: the take has scales", take.clip);
        // The channel plan: roots get positions, every joint Z X Y rotations.
        let positions = [Channel::Xposition, Channel::Yposition, Channel::Zposition];
        let mut moving = 0;
        for (j, joint) in skeleton.joints.iter().enumerate() {
            let channels = channels_for(skeleton, motion, j);
            assert!(channels.ends_with(&GLTF_ROTATION_ORDER), "{}", joint.name);
            match channels.len() {
                3 => {}
                6 => {
                    assert!(channels.starts_with(&positions), "{}", joint.name);
                    moving += joint.parent.is_some() as usize;
                }
                n => panic!("{}: {n} channels", joint.name),
            }
            if joint.parent.is_none() {
                assert_eq!(channels.len(), 6);
            }
        }
        let index: HashMap<&str, usize> = skeleton.joints.iter().enumerate().map(|(i, j)| (j.name.as_str(), i)).collect();
        assert_eq!(index.len(), skeleton.len(), "joint names are unique");
        let clips = [Some(0..frames), (frames >= 8).then(|| frames / 4..frames * 3 / 4)];
        for range in clips.into_iter().flatten() {
            let text = write_bvh(skeleton, motion, range.clone()).unwrap();
            let back = decode_text(&text);
            assert!(back.warnings.is_empty(), "{}: {:?}", take.clip, back.warnings);
            assert_eq!(back.skeleton.len(), skeleton.len());
            assert_eq!(back.motion.frame_count(), range.len());
            assert!(back.motion.scales.is_empty());
            // Same names and parents (matched by name: the written order is depth-first); OFFSETs
            // scaled by the ancestors' scales at the take's frame 0.
            let map: Vec<usize> = back.skeleton.joints.iter().map(|j| index[j.name.as_str()]).collect();
            for (got, &source) in back.skeleton.joints.iter().zip(&map) {
                let want = &skeleton.joints[source];
                assert_eq!(got.parent.map(|p| map[p]), want.parent, "{}", want.name);
                let scale = ancestor_scale(skeleton, motion, source, 0);
                for k in 0..3 {
                    let w = want.offset[k] * scale;
                    assert!((got.offset[k] - w).abs() <= 1e-12 * w.abs().max(1.0), "{}: offset {:?} vs {w}", want.name, got.offset);
                }
                assert_eq!(got.channels, channels_for(skeleton, motion, source), "{}", want.name);
                let leaf = !skeleton.joints.iter().any(|j| j.parent == Some(source));
                assert_eq!(got.end_site, leaf.then_some([0.0; 3]), "{}", want.name);
            }

            let want = world_positions(skeleton, &slice(motion, range.clone()));
            let got = world_positions(&back.skeleton, &back.motion);
            let (mut err, mut reach) = (0.0f32, 0.0f32);
            for f in 0..range.len() {
                for (written, &source) in map.iter().enumerate() {
                    let w = want.joint(f, source);
                    err = err.max((got.joint(f, written) - w).abs().max_element());
                    reach = reach.max((w - want.joint(f, 0)).length());
                }
            }
            let relative = err / reach;
            eprintln!(
                "RobotExpressive {:?}: frames {range:?} of {frames}, {moving} non-root joints with position channels, \
                 max world error {err:.3e} (reach {reach:.3}, relative {relative:.2e}), {} bytes",
                take.clip,
                text.len()
            );
            assert!(reach > 0.0);
            assert!(relative <= 1e-5, "{} {range:?}: max world error {err} for a reach of {reach}", take.clip);
            worst = worst.max(relative);
            reach_all = reach_all.max(reach);
        }
    }
    eprintln!("RobotExpressive worst: relative world error {worst:.2e} (reach up to {reach_all:.3})");
}

#[test]
fn errors() {
    // The project's own sample data: always present, so this test never skips.
    let take = decode_file(&common::sample_data().join("cmu/16_27.bvh")).remove(0);
    let frames = take.motion.frame_count();
    assert_eq!(write_bvh(&take.skeleton, &take.motion, 5..5), Err(BvhWriteError::EmptyRange { start: 5, end: 5 }));
    assert_eq!(
        write_bvh(&take.skeleton, &take.motion, frames - 10..frames + 1),
        Err(BvhWriteError::RangeOutOfBounds { start: frames - 10, end: frames + 1, frames })
    );
    assert!(write_bvh(&take.skeleton, &take.motion, frames - 10..frames).is_ok());
    let mut skeleton = take.skeleton.clone();
    skeleton.joints.pop();
    assert_eq!(
        write_bvh(&skeleton, &take.motion, 0..10),
        Err(BvhWriteError::JointCountMismatch { skeleton: take.skeleton.len() - 1, motion: take.skeleton.len() })
    );
}
