//! Stage A clips that DFKI's own model builder accepts (morphablegraphs'
//! `examples/run_construction.py` with `MotionModelConstructor`), and a validator of its rules.
//!
//! What the builder does with a primitive folder, and so what every clip must satisfy:
//! - Every `*.bvh` is a clip, named by its stem. Only a frame's **first three channels** are root
//!   translation (x, y, z), and heading is aligned on the ROOT's rotation: the pelvis must be
//!   the ROOT, with `Xposition Yposition Zposition` first ([`root_at_moving_joint`]).
//! - `<clip>_sections.json` is `{"semantic_annotation": {label: [frame, ...]}}`; each label is
//!   one section from its lowest to its highest frame, sections are keyed (so deduplicated) by
//!   start frame and sorted, and the clip is cut `frames[start:end]`, end excluded. If any clip
//!   of a folder has a sections file, clips without one are dropped silently, and the section
//!   count is taken from the first clip listed, so every clip needs the same number of ordered,
//!   contiguous, non-empty sections that cover it ([`derived_sections`]).
//! - The spatial basis has `int(0.2 × frames)` functions of the reference clip (the one nearest
//!   the mean length) and needs at least 4, so that clip needs [`MIN_REFERENCE_FRAMES`]; a
//!   cubic spline through a clip needs at least [`MIN_CLIP_FRAMES`].
//!
//! motionlake's steps run from one landing to the next (docs/labels.md), so the one gait event
//! inside a step is a **lift-off** ([`lift_off`]): a step is sectioned `[0, lift-off)` and
//! `[lift-off, end)` ([`lift_off_sections`]).

use std::collections::BTreeMap;
use std::path::Path;

use glam::{Quat, Vec3, Vec4};

use crate::decode::{self, DecodeOptions, Format};
use crate::labels::contact::ContactAnalysis;
use crate::motion::{Channel, Motion, Skeleton};

/// Frames the builder's reference clip needs: `int(0.2 × n) ≥ 4` spatial basis functions.
pub const MIN_REFERENCE_FRAMES: usize = 20;
/// Frames any clip needs (a cubic B-spline fit, a time warp).
pub const MIN_CLIP_FRAMES: usize = 4;
/// Frames each section needs, so that its own time warp has a path to find.
pub const MIN_SECTION_FRAMES: usize = 2;
/// The rate Stage-A clips are written at by default: CMU's, where a 13-frame step of a 30 fps
/// take becomes 49 frames.
pub const DEFAULT_CLIP_FPS: f64 = 120.0;
/// Upper bound on a resampled clip's frames (bounds memory on absurd rates or lengths).
pub const MAX_CLIP_FRAMES: usize = 1 << 20;

/// Two unit quaternions closer than this (component-wise, either sign) are the same rotation
/// (about 4e-5 rad); `angle_between` is too coarse near 0 in f32.
const SAME_ROTATION: f32 = 2e-5;

fn same_rotation(a: Quat, b: Quat) -> bool {
    (Vec4::from(a) - Vec4::from(b)).length().min((Vec4::from(a) + Vec4::from(b)).length()) < SAME_ROTATION
}

/// The take re-rooted at the joint that carries the root motion, when the ROOT above it is
/// static (the same translation, rotation and uniform scale in every frame) with that one
/// child: Bandai Namco's all-zero `joint_Root` above `Hips`, or a glTF armature node with a
/// fixed rotation and scale. The new ROOT has OFFSET 0, its position channels (first, in x, y,
/// z order) hold the pelvis' position, and the old root's transform is folded into it, so world
/// positions are unchanged. `None` when the take already is rooted where it moves.
pub fn root_at_moving_joint(skeleton: &Skeleton, motion: &Motion) -> Option<(Skeleton, Motion)> {
    let n = skeleton.len();
    let frames = motion.frame_count();
    if n < 2 || motion.joint_count != n || frames == 0 {
        return None;
    }
    let roots = skeleton.joints.iter().filter(|j| j.parent.is_none()).count();
    let children: Vec<usize> = skeleton.children(0).collect();
    if roots != 1 || children.len() != 1 || children[0] != 1 {
        return None;
    }
    let scaled = !motion.scales.is_empty();
    let scale = |f: usize, j: usize| if scaled { motion.scales[f * n + j] } else { Vec3::ONE };
    let (t0, q0, s0) = (motion.translations[0], motion.rotations[0], scale(0, 0));
    let near = |a: Vec3, b: Vec3| a.distance(b) <= 1e-6 * (1.0 + b.length());
    let uniform = (s0.x - s0.y).abs() <= 1e-6 * s0.x.abs() && (s0.x - s0.z).abs() <= 1e-6 * s0.x.abs() && s0.x > 0.0;
    let fixed = (0..frames).all(|f| near(motion.translations[f * n], t0) && same_rotation(motion.rotations[f * n], q0) && near(scale(f, 0), s0));
    let child_moves = (1..frames).any(|f| !near(motion.translations[f * n + 1], motion.translations[1]));
    if !uniform || !fixed || !child_moves {
        return None;
    }
    let mut joints: Vec<_> = skeleton.joints[1..].to_vec();
    for j in &mut joints {
        j.parent = j.parent.and_then(|p| p.checked_sub(1));
    }
    let root = &mut joints[0];
    root.parent = None;
    root.offset = [0.0; 3];
    if !root.channels.is_empty() {
        // Positions first, in x, y, z order; rotations keep their order (it is their meaning).
        let rotations: Vec<Channel> = root.channels.iter().copied().filter(|c| !c.is_position()).collect();
        root.channels = [Channel::Xposition, Channel::Yposition, Channel::Zposition].into_iter().chain(rotations).collect();
    }
    let m = n - 1;
    let mut out = Motion { fps: motion.fps, joint_count: m, translations: Vec::with_capacity(frames * m), rotations: Vec::with_capacity(frames * m), scales: Vec::new() };
    for f in 0..frames {
        // T_r R_r s T_c R_c S_c = T(t_r + R_r s t_c) · (R_r R_c) · (s S_c) for a uniform s.
        out.translations.push(t0 + q0 * (s0.x * motion.translations[f * n + 1]));
        out.rotations.push(q0 * motion.rotations[f * n + 1]);
        out.translations.extend_from_slice(&motion.translations[f * n + 2..(f + 1) * n]);
        out.rotations.extend_from_slice(&motion.rotations[f * n + 2..(f + 1) * n]);
        if scaled {
            out.scales.push(s0.x * motion.scales[f * n + 1]);
            out.scales.extend_from_slice(&motion.scales[f * n + 2..(f + 1) * n]);
        }
    }
    Some((Skeleton { joints }, out))
}

/// The name of a child of the ROOT whose translation moves while the ROOT itself never moves
/// nor turns: a take DFKI's builder would read without root motion. `None` when the ROOT moves
/// (or nothing below it does).
pub fn motion_below_static_root(skeleton: &Skeleton, motion: &Motion) -> Option<String> {
    let n = motion.joint_count;
    let frames = motion.frame_count();
    if n != skeleton.len() || frames == 0 {
        return None;
    }
    let varies = |j: usize| (1..frames).any(|f| motion.translations[f * n + j].distance(motion.translations[j]) > 1e-5 * (1.0 + motion.translations[j].length()));
    let turns = |j: usize| (1..frames).any(|f| !same_rotation(motion.rotations[f * n + j], motion.rotations[j]));
    if varies(0) || turns(0) {
        return None;
    }
    skeleton.children(0).find(|&c| varies(c)).map(|c| skeleton.joints[c].name.clone())
}

/// Frames `range` of `motion` at `fps`: translations (and scales) linearly interpolated,
/// rotations by shortest-path slerp. Source frame `f` of the range lands on frame
/// `round(f × fps / motion.fps)`; the clip keeps its duration. The same rate returns the frames
/// as they are. `None` for an empty or out-of-range `range`, a rate that is not positive, or a
/// result over [`MAX_CLIP_FRAMES`].
pub fn resample(motion: &Motion, range: std::ops::Range<usize>, fps: f64) -> Option<Motion> {
    let n = motion.joint_count;
    if range.is_empty() || range.end > motion.frame_count() || !(fps > 0.0 && fps.is_finite()) || !(motion.fps > 0.0) {
        return None;
    }
    let len = range.len();
    let ratio = fps / motion.fps;
    let out_frames = ((len - 1) as f64 * ratio).round() as usize + 1;
    if out_frames > MAX_CLIP_FRAMES {
        return None;
    }
    let slice = |v: &Vec<Vec3>| if v.is_empty() { Vec::new() } else { v[range.start * n..range.end * n].to_vec() };
    if (ratio - 1.0).abs() < 1e-9 {
        return Some(Motion {
            fps: motion.fps,
            joint_count: n,
            translations: slice(&motion.translations),
            rotations: motion.rotations[range.start * n..range.end * n].to_vec(),
            scales: slice(&motion.scales),
        });
    }
    let mut out = Motion { fps, joint_count: n, translations: Vec::with_capacity(out_frames * n), rotations: Vec::with_capacity(out_frames * n), scales: Vec::new() };
    for k in 0..out_frames {
        let s = (k as f64 / ratio).min((len - 1) as f64);
        let i = s.floor() as usize;
        let a = (s - i as f64) as f32;
        let (f0, f1) = (range.start + i, range.start + (i + 1).min(len - 1));
        for j in 0..n {
            let (p, q) = (f0 * n + j, f1 * n + j);
            out.translations.push(motion.translations[p].lerp(motion.translations[q], a));
            let (r0, mut r1) = (motion.rotations[p], motion.rotations[q]);
            if r0.dot(r1) < 0.0 {
                r1 = -r1;
            }
            out.rotations.push(r0.slerp(r1, a).normalize());
            if !motion.scales.is_empty() {
                out.scales.push(motion.scales[p].lerp(motion.scales[q], a));
            }
        }
    }
    Some(out)
}

/// A clip frame of the source rate on the resampled clip (`ratio` = new fps / old fps).
pub fn resampled_frame(frame: usize, ratio: f64) -> usize {
    (frame as f64 * ratio).round() as usize
}

/// The frame (relative to `start`) of the first lift-off of either foot strictly inside
/// `[start, end)`: a frame off the ground after one on it. A step runs from one landing to the
/// next, so this is the one gait event inside it: the swing foot's toe-off in walking, the stance
/// foot's in running (where the swing foot is already in the air when the step starts). `None`
/// when contacts are unknown or no foot lifts off inside (a begin step starts in the air).
pub fn lift_off(contact: Option<&ContactAnalysis>, start: usize, end: usize) -> Option<usize> {
    let c = contact?;
    c.contact
        .iter()
        .filter_map(|foot| {
            let frames = foot.get(start..end.min(foot.len()))?;
            (1..frames.len()).find(|&f| frames[f - 1] && !frames[f])
        })
        .min()
}

/// The sections file body for a clip of `frames` frames split at `at`: `support` = `[0, at]`
/// and `swing` = `[at, frames]`, which the builder derives as `[0, at)` and `[at, frames)`.
pub fn lift_off_sections(at: usize, frames: usize) -> serde_json::Value {
    serde_json::json!({ "semantic_annotation": { "support": [0, at], "swing": [at, frames] } })
}

/// The sections the builder derives from a sections file: per label `(min, max)`, keyed by the
/// start (a later label with the same start replaces an earlier one, as in its dict), sorted.
/// Also returns how many labels collapsed into another's start.
pub fn derived_sections(body: &serde_json::Value) -> Result<(Vec<(i64, i64)>, usize), String> {
    let annotation = body.get("semantic_annotation").and_then(|a| a.as_object()).ok_or("no \"semantic_annotation\" object")?;
    let mut by_start: BTreeMap<i64, i64> = BTreeMap::new();
    let mut collapsed = 0;
    for (label, frames) in annotation {
        let frames = frames.as_array().ok_or_else(|| format!("label '{label}' is not a list of frames"))?;
        let values: Option<Vec<i64>> = frames.iter().map(|v| v.as_i64()).collect();
        let values = values.ok_or_else(|| format!("label '{label}' has a frame that is not an integer"))?;
        let (Some(&lo), Some(&hi)) = (values.iter().min(), values.iter().max()) else {
            return Err(format!("label '{label}' has no frames"));
        };
        if by_start.insert(lo, hi).is_some() {
            collapsed += 1;
        }
    }
    Ok((by_start.into_iter().collect(), collapsed))
}

/// One clip as the validator reads it back.
struct ClipFile {
    stem: String,
    frames: usize,
    sections: Option<serde_json::Value>,
    root_first: Vec<Channel>,
    /// A child that moves below a ROOT that does not ([`motion_below_static_root`]).
    static_root_child: Option<String>,
}

fn read_clip(path: &Path) -> Result<ClipFile, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read: {e}"))?;
    let takes = decode::decode(Format::Bvh, &bytes, path, &DecodeOptions::default()).map_err(|e| format!("does not decode: {e}"))?;
    let take = takes.into_iter().next().ok_or("holds no take")?;
    let (s, m) = (&take.skeleton, &take.motion);
    let frames = m.frame_count();
    let root = s.joints.first().ok_or("has no joints")?;
    // Decoded from BVH, a joint's translation varies only through its position channels.
    let static_root_child = motion_below_static_root(s, m);
    let stem = path.file_stem().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let sections_path = path.with_file_name(format!("{stem}_sections.json"));
    let sections = match std::fs::read(&sections_path) {
        Ok(b) => Some(serde_json::from_slice(&b).map_err(|e| format!("{}: not JSON ({e})", sections_path.display()))?),
        Err(_) => None,
    };
    Ok(ClipFile { stem, frames, sections, root_first: root.channels.iter().take(3).copied().collect(), static_root_child })
}

/// Checks one Stage-A primitive folder against the builder's rules; returns each breach as a
/// sentence naming the clip. An empty list means the builder takes every clip of it.
pub fn validate_folder(dir: &Path) -> Result<Vec<String>, std::io::Error> {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut paths: Vec<_> = std::fs::read_dir(dir)?.flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "bvh")).collect();
    paths.sort();
    let mut breaches = Vec::new();
    let mut clips = Vec::new();
    for p in &paths {
        match read_clip(p) {
            Ok(c) => clips.push(c),
            Err(e) => breaches.push(format!("{name}/{}: {e}", p.file_name().unwrap_or_default().to_string_lossy())),
        }
    }
    if clips.is_empty() {
        breaches.push(format!("{name}: no clip"));
        return Ok(breaches);
    }
    let xyz = [Channel::Xposition, Channel::Yposition, Channel::Zposition];
    for c in &clips {
        if c.root_first != xyz {
            breaches.push(format!("{name}/{}: the ROOT's first three channels are not Xposition Yposition Zposition (the builder reads them as the root translation)", c.stem));
        }
        if let Some(child) = &c.static_root_child {
            breaches.push(format!("{name}/{}: the ROOT never moves while its child {child} does: the builder would see no root motion", c.stem));
        }
        if c.frames < MIN_CLIP_FRAMES {
            breaches.push(format!("{name}/{}: {} frames, fewer than {MIN_CLIP_FRAMES}", c.stem, c.frames));
        }
    }
    // The reference clip is the one nearest the mean length (each of several equally near ones may be).
    let mean = clips.iter().map(|c| c.frames as f64).sum::<f64>() / clips.len() as f64;
    let nearest = clips.iter().map(|c| (c.frames as f64 - mean).abs()).fold(f64::INFINITY, f64::min);
    for c in clips.iter().filter(|c| (c.frames as f64 - mean).abs() <= nearest + 1e-9) {
        if c.frames < MIN_REFERENCE_FRAMES {
            breaches.push(format!("{name}/{}: the reference clip (nearest the mean length) has {} frames; the builder needs {MIN_REFERENCE_FRAMES} for int(0.2 × frames) ≥ 4 basis functions", c.stem, c.frames));
        }
    }
    let sectioned: Vec<&ClipFile> = clips.iter().filter(|c| c.sections.is_some()).collect();
    if !sectioned.is_empty() {
        for c in clips.iter().filter(|c| c.sections.is_none()) {
            breaches.push(format!("{name}/{}: no _sections.json while other clips have one: the builder drops it", c.stem));
        }
        let mut counts: BTreeMap<usize, Vec<&str>> = BTreeMap::new();
        for c in &sectioned {
            let Some(body) = &c.sections else { continue };
            match derived_sections(body) {
                Err(e) => breaches.push(format!("{name}/{}_sections.json: {e}", c.stem)),
                Ok((sections, collapsed)) => {
                    counts.entry(sections.len()).or_default().push(&c.stem);
                    if collapsed > 0 {
                        breaches.push(format!("{name}/{}_sections.json: {collapsed} label(s) start on the frame of another and collapse into it", c.stem));
                    }
                    let mut expected_start = 0;
                    for (k, &(start, end)) in sections.iter().enumerate() {
                        if start != expected_start {
                            let what = if start > expected_start { "a gap" } else { "an overlap" };
                            breaches.push(format!("{name}/{}_sections.json: section {k} starts at {start} where the previous ended at {expected_start} ({what})", c.stem));
                        }
                        if end - start < MIN_SECTION_FRAMES as i64 {
                            breaches.push(format!("{name}/{}_sections.json: section {k} [{start}, {end}) has fewer than {MIN_SECTION_FRAMES} frames", c.stem));
                        }
                        expected_start = end;
                    }
                    if expected_start != c.frames as i64 {
                        breaches.push(format!("{name}/{}_sections.json: the sections end at {expected_start}, the clip at {} (end excluded)", c.stem, c.frames));
                    }
                }
            }
        }
        if counts.len() > 1 {
            let list: Vec<String> = counts.iter().map(|(n, stems)| format!("{n} in {} clip(s), e.g. {}", stems.len(), stems[0])).collect();
            breaches.push(format!("{name}: clips have different section counts ({}); the builder takes the first clip's count for all", list.join("; ")));
        }
    }
    let keyframes = dir.join("keyframes.json");
    if let Ok(bytes) = std::fs::read(&keyframes) {
        match serde_json::from_slice::<BTreeMap<String, i64>>(&bytes) {
            Err(e) => breaches.push(format!("{name}/keyframes.json: not {{clip: frame}} ({e})")),
            Ok(map) => {
                for (clip, frame) in map {
                    match clips.iter().find(|c| c.stem == clip) {
                        None => breaches.push(format!("{name}/keyframes.json: clip '{clip}' is not in the folder")),
                        Some(c) if frame < MIN_SECTION_FRAMES as i64 || frame > (c.frames - MIN_SECTION_FRAMES.min(c.frames)) as i64 => {
                            breaches.push(format!("{name}/keyframes.json: frame {frame} of '{clip}' leaves a side shorter than {MIN_SECTION_FRAMES} frames"))
                        }
                        Some(_) => {}
                    }
                }
            }
        }
    }
    Ok(breaches)
}

/// Every primitive folder under `mg` checked ([`validate_folder`]): `(folder, breaches)`.
pub fn validate_stage_a(mg: &Path) -> Result<Vec<(String, Vec<String>)>, std::io::Error> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(mg) else { return Ok(out) };
    let mut dirs: Vec<_> = entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
    dirs.sort();
    for d in dirs {
        let name = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        out.push((name, validate_folder(&d)?));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::Joint;

    /// An identity ROOT over a pelvis that walks along x, with one leg.
    fn bandai_like(frames: usize) -> (Skeleton, Motion) {
        let joint = |name: &str, parent: Option<usize>, offset: [f64; 3]| Joint {
            name: name.into(),
            parent,
            offset,
            end_site: None,
            channels: vec![Channel::Xposition, Channel::Yposition, Channel::Zposition, Channel::Zrotation, Channel::Xrotation, Channel::Yrotation],
        };
        let skeleton = Skeleton { joints: vec![joint("joint_Root", None, [0.0; 3]), joint("Hips", Some(0), [1.0, 90.0, -4.0]), joint("Knee", Some(1), [0.0, -45.0, 0.0])] };
        let mut m = Motion { fps: 30.0, joint_count: 3, ..Motion::default() };
        for f in 0..frames {
            m.translations.extend([Vec3::ZERO, Vec3::new(f as f32 * 2.0, 90.0, -4.0), Vec3::new(0.0, -45.0, 0.0)]);
            m.rotations.extend([Quat::IDENTITY, Quat::from_rotation_y(0.01 * f as f32), Quat::from_rotation_x(0.1 * (f as f32).sin())]);
        }
        (skeleton, m)
    }

    #[test]
    fn an_identity_root_is_dropped_and_world_positions_stay() {
        let (s, m) = bandai_like(12);
        let (s2, m2) = root_at_moving_joint(&s, &m).unwrap();
        assert_eq!(s2.joints[0].name, "Hips");
        assert_eq!(s2.joints[0].parent, None);
        assert_eq!(s2.joints[0].offset, [0.0; 3]);
        assert_eq!(&s2.joints[0].channels[..3], &[Channel::Xposition, Channel::Yposition, Channel::Zposition]);
        let (w, w2) = (crate::kinematics::world_positions(&s, &m), crate::kinematics::world_positions(&s2, &m2));
        for f in 0..12 {
            for j in 0..2 {
                for a in 0..3 {
                    let (x, y) = (w.xyz[(f * 3 + j + 1) * 3 + a], w2.xyz[(f * 2 + j) * 3 + a]);
                    assert!((x - y).abs() < 1e-4, "frame {f} joint {j}: {x} vs {y}");
                }
            }
        }
        // Already rooted where it moves: nothing to do.
        assert!(root_at_moving_joint(&s2, &m2).is_none());

        // A glTF-like armature: a fixed rotation and a uniform scale of 100 above the pelvis.
        let mut m3 = m.clone();
        m3.scales = vec![Vec3::ONE; m3.translations.len()];
        for f in 0..12 {
            m3.rotations[f * 3] = Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2);
            m3.scales[f * 3] = Vec3::splat(100.0);
            m3.translations[f * 3] = Vec3::new(5.0, 0.0, 1.0);
        }
        let (s4, m4) = root_at_moving_joint(&s, &m3).unwrap();
        let (w3, w4) = (crate::kinematics::world_positions(&s, &m3), crate::kinematics::world_positions(&s4, &m4));
        for f in 0..12 {
            for j in 0..2 {
                for a in 0..3 {
                    let (x, y) = (w3.xyz[(f * 3 + j + 1) * 3 + a], w4.xyz[(f * 2 + j) * 3 + a]);
                    assert!((x - y).abs() < 1e-2 * (1.0 + x.abs()) * 1e-2, "scaled: frame {f} joint {j}: {x} vs {y}");
                }
            }
        }
        // A root that turns is where the motion is: left alone.
        let mut m5 = m.clone();
        m5.rotations[3 * 3] = Quat::from_rotation_y(0.5);
        assert!(root_at_moving_joint(&s, &m5).is_none());
    }

    #[test]
    fn resampling_keeps_the_end_frames_and_the_duration() {
        let (_, m) = bandai_like(13);
        let r = resample(&m, 0..13, 120.0).unwrap();
        assert_eq!(r.frame_count(), 49);
        assert_eq!(r.translations[0], m.translations[0]);
        assert_eq!(r.translations[48 * 3 + 1], m.translations[12 * 3 + 1]);
        // Halfway between source frames 3 and 4: frame 14 of 120 fps.
        assert!((r.translations[14 * 3 + 1].x - 7.0).abs() < 1e-5);
        assert_eq!(resampled_frame(3, 4.0), 12);
        assert_eq!(resample(&m, 2..5, 30.0).unwrap().frame_count(), 3);
        assert!(resample(&m, 5..5, 120.0).is_none() && resample(&m, 0..14, 120.0).is_none());
    }

    #[test]
    fn derived_sections_follow_the_builders_reading() {
        let body = lift_off_sections(7, 20);
        assert_eq!(derived_sections(&body).unwrap(), (vec![(0, 7), (7, 20)], 0));
        let same_start = serde_json::json!({"semantic_annotation": {"a": [0, 3], "b": [0, 9]}});
        assert_eq!(derived_sections(&same_start).unwrap().1, 1);
        assert!(derived_sections(&serde_json::json!({"x": 1})).is_err());
    }
}
