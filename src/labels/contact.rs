//! Kinematic auto-labels from foot contacts (`auto:contact-v1`), the baseline of thesis §2.2.2.
//!
//! Input: world joint positions of a take (the lake's `frames`), its skeleton mapped onto the
//! canonical joints ([`crate::features::map_skeleton`]) and its fps. Output: locomotion
//! segments (steps, begin/end steps, turns, standing) and the contact analysis behind them.
//!
//! # The definition (version `contact-v1`; later stages rely on it)
//!
//! All thresholds are relative to the take's *leg length* `L` (mean thigh→knee + knee→ankle) and
//! to seconds, never to file units or frames, so cm, m and inch rigs at 30 or 120 fps agree.
//!
//! 1. **Up axis and floor.** Up is the mean of root − (mean of the foot points) over the take,
//!    snapped to the nearest ±X/Y/Z axis when within 30° of it. Each foot point (the ankle and the
//!    toe joint of both feet) has a *rest height*: the [`floor_percentile`] of its height over the
//!    take, pooled over both feet. The take's floor is the lowest rest height.
//! 2. **Contact per foot.** A foot point is *planted* when it is within `height_on·L` of its rest
//!    height and slower than `speed_on·L/s` (speed = central difference over ±`speed_window_s`);
//!    a foot enters contact when any of its points is planted and stays in contact while any point
//!    is within the looser `height_off`/`speed_off` (hysteresis). Then swing gaps shorter than
//!    `min_swing_s` are filled and contact runs shorter than `min_contact_s` dropped (both at
//!    least 2 frames, so one-frame flicker never splits a step). Runs touching the take's ends are
//!    kept whatever their length: they are cut, not short.
//! 3. **Events.** *Landing* = first frame of a contact run; *lift-off* = first frame of a swing
//!    run (frame 0 is neither).
//! 4. **Standing** = both feet in contact and the root slower than `stand_root_speed·L/s`
//!    (over ±`root_window_s`) for at least `stand_min_s`. Standing is `none`.
//! 5. **Steps.** Between standing intervals, a step of foot X ends at X's landing and starts at
//!    the previous landing (normally the other foot's), so steps tile walking without gaps.
//!    *left step* = the left foot swings (Morphable Graphs' `leftStance` naming).
//!    - A step directly after standing is a *begin* step and starts at X's lift-off; the frames
//!      from the end of standing to the lift-off are `none` (weight shift).
//!    - A step directly followed by standing is an *end* step; the frames from its landing to the
//!      start of standing are `none`. A lone step from standing to standing is a *begin* step.
//!    - At the take's ends: frames before the first landing belong to the step that lands there
//!      (a plain step), and frames after the last landing to the step of a foot that lifts off
//!      later (a plain step) or, if none does, stay unlabelled.
//! 6. **Turns.** A step whose root heading (the ground-plane direction of left-thigh − right-thigh,
//!    turned 90° about up) changes by at least `turn_min_deg` while the root travels less than
//!    `turn_max_travel·L` is `turn`; adjacent turn steps form one `turn` segment.
//! 7. `reach` / `retrieve` are not auto-labelled.
//!
//! The numbers are [`ContactParams::default`]; changing them changes the labels, so a different
//! parameter set should be written under a different source name.
//!
//! [`floor_percentile`]: ContactParams::floor_percentile

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::table::{self, LabelRow};
use super::vocab::{BEGIN_LEFT_STEP, BEGIN_RIGHT_STEP, END_LEFT_STEP, END_RIGHT_STEP, LEFT_STEP, NONE, RIGHT_STEP, TURN};
use super::{LabelError, Segment};
use crate::features::{map_skeleton, CanonicalJoint, CanonicalMapping, Source};
use crate::kinematics::WorldPositions;
use crate::lake::{read, Lake};
use crate::motion::Skeleton;

/// Version of the definition above.
pub const VERSION: &str = "contact-v1";
/// The label source `labels auto` writes.
pub const SOURCE: &str = "auto:contact-v1";
/// What the `annotator` column says for automatic labels.
pub const ANNOTATOR: &str = "motionlake";

/// The thresholds of the definition; see the module doc for their roles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Percentile (0..100) of a foot point's height over the take taken as its rest height.
    pub floor_percentile: f32,
    /// Entering contact: height above rest, in leg lengths.
    pub height_on: f32,
    /// Staying in contact: height above rest, in leg lengths.
    pub height_off: f32,
    /// Entering contact: point speed, in leg lengths per second.
    pub speed_on: f32,
    /// Staying in contact: point speed, in leg lengths per second.
    pub speed_off: f32,
    /// Half-width of the central difference for point speeds, in seconds.
    pub speed_window_s: f32,
    /// Shortest contact kept, in seconds.
    pub min_contact_s: f32,
    /// Shortest swing kept, in seconds (shorter gaps in a contact are filled).
    pub min_swing_s: f32,
    /// Standing: root speed limit, in leg lengths per second.
    pub stand_root_speed: f32,
    /// Half-width of the central difference for the root speed, in seconds.
    pub root_window_s: f32,
    /// Shortest standing, in seconds.
    pub stand_min_s: f32,
    /// Turn: least heading change over the step, in degrees.
    pub turn_min_deg: f32,
    /// Turn: most root travel over the step, in leg lengths.
    pub turn_max_travel: f32,
}

impl Default for ContactParams {
    fn default() -> Self {
        ContactParams {
            floor_percentile: 5.0,
            height_on: 0.06,
            height_off: 0.10,
            speed_on: 0.6,
            speed_off: 1.0,
            speed_window_s: 0.025,
            min_contact_s: 0.06,
            min_swing_s: 0.1,
            stand_root_speed: 0.15,
            root_window_s: 0.1,
            stand_min_s: 0.3,
            turn_min_deg: 45.0,
            turn_max_travel: 0.5,
        }
    }
}

/// Left (0) or right (1) foot.
pub const SIDES: [&str; 2] = ["left", "right"];

/// The trajectories contact detection reads, per frame, in file units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Locomotion {
    /// Frames per second.
    pub fps: f64,
    /// The root (canonical hips).
    pub root: Vec<Vec3>,
    /// Per side (left, right): the foot points (ankle, then toe when it is a separate joint),
    /// each a trajectory.
    pub feet: [Vec<Vec<Vec3>>; 2],
    /// Per side: the thigh (hip joint of the leg), for the heading.
    pub thighs: [Vec<Vec3>; 2],
    /// Per side: the shoulder, for the heading (pelvis and thorax counter-rotate in walking, so
    /// their mean direction swings less from step to step than either).
    pub shoulders: [Vec<Vec3>; 2],
    /// Mean thigh→knee + knee→ankle over frames and legs.
    pub leg_length: f32,
}

impl Locomotion {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.root.len()
    }

    /// Picks the trajectories out of world positions using a canonical mapping.
    ///
    /// Derived canonical points (End Sites, bone extensions) are not in the lake's positions;
    /// the joint that carries them is used instead, and a toe that collapses onto the ankle is
    /// dropped.
    pub fn from_world(skeleton: &Skeleton, mapping: &CanonicalMapping, world: &WorldPositions, fps: f64) -> Result<Locomotion, String> {
        let n = world.joint_count;
        if n != skeleton.len() {
            return Err(format!("positions have {n} joints but the skeleton has {}", skeleton.len()));
        }
        let joint = |c: CanonicalJoint| -> Result<usize, String> {
            let j = match mapping.source(c) {
                Source::Joint(j) => j,
                Source::Derived { from, .. } => from,
            };
            if j < n {
                Ok(j)
            } else {
                Err(format!("canonical {c} maps to joint {j} of {n}"))
            }
        };
        let track = |j: usize| (0..world.frame_count()).map(|f| world.joint(f, j)).collect::<Vec<Vec3>>();
        let hips = joint(CanonicalJoint::Hips)?;
        let sides = [
            (CanonicalJoint::LeftKnee, CanonicalJoint::LeftAnkle, CanonicalJoint::LeftFoot),
            (CanonicalJoint::RightKnee, CanonicalJoint::RightAnkle, CanonicalJoint::RightFoot),
        ];
        let mut feet: [Vec<Vec<Vec3>>; 2] = Default::default();
        let mut thighs: [Vec<Vec3>; 2] = Default::default();
        let shoulders = [track(joint(CanonicalJoint::LeftShoulder)?), track(joint(CanonicalJoint::RightShoulder)?)];
        let mut legs = 0f64;
        let mut samples = 0usize;
        for (s, (knee, ankle, toe)) in sides.into_iter().enumerate() {
            let (k, a, t) = (joint(knee)?, joint(ankle)?, joint(toe)?);
            let thigh = skeleton.joints[k].parent.unwrap_or(k);
            let (kt, at, tt) = (track(k), track(a), track(thigh));
            for f in 0..kt.len() {
                legs += f64::from((kt[f] - tt[f]).length() + (at[f] - kt[f]).length());
                samples += 1;
            }
            feet[s].push(at);
            if t != a {
                feet[s].push(track(t));
            }
            thighs[s] = tt;
        }
        let leg_length = if samples > 0 { (legs / samples as f64) as f32 } else { 0.0 };
        Ok(Locomotion { fps, root: track(hips), feet, thighs, shoulders, leg_length })
    }
}

/// Contact detection of one take: the intermediate results, for tests, plots and reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContactAnalysis {
    /// Frames per second.
    pub fps: f64,
    /// Leg length `L`, file units.
    pub leg_length: f32,
    /// The estimated up axis (unit vector).
    pub up: [f32; 3],
    /// Height of the floor along `up` (the lowest foot-point rest height), file units.
    pub floor: f32,
    /// Per side (left, right), per frame: foot in contact.
    pub contact: [Vec<bool>; 2],
    /// Per frame: standing (both feet down, root still, long enough).
    pub standing: Vec<bool>,
    /// Per frame: root heading about `up`, radians, unwrapped (continuous).
    pub heading: Vec<f32>,
    /// Per frame: root position in the ground plane (2 coordinates), file units.
    pub ground: Vec<[f32; 2]>,
    /// Per side, per frame: the lowest foot point's height above its rest height, leg lengths.
    pub foot_height: [Vec<f32>; 2],
    /// Per side, per frame: the slowest foot point's speed, leg lengths per second.
    pub foot_speed: [Vec<f32>; 2],
    /// Per frame: root speed, leg lengths per second.
    pub root_speed: Vec<f32>,
}

/// A run of equal values: `[start, end)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Run {
    /// The value.
    pub on: bool,
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
}

/// Maximal runs of equal values.
pub fn runs(values: &[bool]) -> Vec<Run> {
    let mut out: Vec<Run> = Vec::new();
    for (i, &v) in values.iter().enumerate() {
        match out.last_mut() {
            Some(r) if r.on == v => r.end = i + 1,
            _ => out.push(Run { on: v, start: i, end: i + 1 }),
        }
    }
    out
}

impl ContactAnalysis {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.standing.len()
    }

    /// Landing frames of a foot (first frames of its contact runs, frame 0 excluded).
    pub fn landings(&self, side: usize) -> Vec<usize> {
        runs(&self.contact[side]).into_iter().filter(|r| r.on && r.start > 0).map(|r| r.start).collect()
    }

    /// Lift-off frames of a foot (first frames of its swing runs, frame 0 excluded).
    pub fn lift_offs(&self, side: usize) -> Vec<usize> {
        runs(&self.contact[side]).into_iter().filter(|r| !r.on && r.start > 0).map(|r| r.start).collect()
    }
}

/// What kind of step a [`Step`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StepKind {
    /// First step after standing.
    Begin,
    /// A step between steps, or cut by the take's start or end.
    Plain,
    /// Last step before standing.
    End,
}

/// One step found by [`label`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Step {
    /// 0 = the left foot swings, 1 = the right.
    pub side: usize,
    /// First frame.
    pub start: usize,
    /// One past the last frame (the landing, or the take's end for a cut step).
    pub end: usize,
    /// Begin, plain or end.
    pub kind: StepKind,
    /// Whether it ends at a landing (false: cut by the take's end).
    pub landed: bool,
    /// Root heading change over the step, degrees (signed: positive = counter-clockwise about up).
    pub heading_change_deg: f32,
    /// Root travel in the ground plane over the step, in leg lengths.
    pub travel: f32,
    /// Whether it counts as a turn.
    pub turn: bool,
}

impl Step {
    /// The primitive of the step.
    pub fn primitive(&self) -> &'static str {
        match (self.turn, self.kind, self.side) {
            (true, _, _) => TURN,
            (_, StepKind::Begin, 0) => BEGIN_LEFT_STEP,
            (_, StepKind::Begin, _) => BEGIN_RIGHT_STEP,
            (_, StepKind::End, 0) => END_LEFT_STEP,
            (_, StepKind::End, _) => END_RIGHT_STEP,
            (_, StepKind::Plain, 0) => LEFT_STEP,
            (_, StepKind::Plain, _) => RIGHT_STEP,
        }
    }
}

/// The auto-labels of one take.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AutoLabels {
    /// Contacts, standing, heading.
    pub analysis: ContactAnalysis,
    /// Every step, in time order.
    pub steps: Vec<Step>,
    /// The segments written to the lake (steps, turns, `none`), sorted, non-overlapping.
    pub segments: Vec<Segment>,
}

fn seconds_to_frames(s: f32, fps: f64, at_least: usize) -> usize {
    ((f64::from(s) * fps).round() as usize).max(at_least)
}

fn percentile(values: &mut [f32], p: f32) -> f32 {
    values.sort_by(|a, b| a.total_cmp(b));
    if values.is_empty() {
        return 0.0;
    }
    let i = ((p.clamp(0.0, 100.0) / 100.0) * (values.len() - 1) as f32).round() as usize;
    values[i.min(values.len() - 1)]
}

/// Speed per frame by central difference over ±`k` frames (one-sided at the ends).
fn speeds(track: &[Vec3], k: usize, fps: f64) -> Vec<f32> {
    let n = track.len();
    (0..n)
        .map(|t| {
            let (lo, hi) = (t.saturating_sub(k), (t + k).min(n.saturating_sub(1)));
            if hi <= lo {
                return 0.0;
            }
            (track[hi] - track[lo]).length() * fps as f32 / (hi - lo) as f32
        })
        .collect()
}

/// Up: mean root − feet direction, snapped to an axis when within 30° of one.
fn estimate_up(loco: &Locomotion) -> Option<Vec3> {
    let mut sum = Vec3::ZERO;
    for t in 0..loco.frames() {
        let mut feet = Vec3::ZERO;
        let mut count = 0.0;
        for side in &loco.feet {
            for p in side {
                feet += p[t];
                count += 1.0;
            }
        }
        if count > 0.0 {
            sum += loco.root[t] - feet / count;
        }
    }
    let v = sum.normalize_or_zero();
    if v == Vec3::ZERO || !v.is_finite() {
        return None;
    }
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
    let best = axes.into_iter().max_by(|a, b| a.dot(v).total_cmp(&b.dot(v))).unwrap_or(Vec3::Y);
    Some(if best.dot(v) >= 30f32.to_radians().cos() { best } else { v })
}

/// Fills `value` runs shorter than `min` that lie between runs of the other value.
fn drop_short(values: &mut [bool], value: bool, min: usize) {
    let n = values.len();
    for r in runs(values) {
        if r.on == value && r.end - r.start < min && r.start > 0 && r.end < n {
            values[r.start..r.end].iter_mut().for_each(|v| *v = !value);
        }
    }
}

/// Contact detection for one take (steps 1–4 of the module doc).
pub fn analyse(loco: &Locomotion, params: &ContactParams) -> Result<ContactAnalysis, String> {
    let n = loco.frames();
    let l = loco.leg_length;
    if n < 2 {
        return Err(format!("{n} frames: too short to find contacts"));
    }
    if !(loco.fps.is_finite() && loco.fps > 0.0) {
        return Err(format!("fps {} is not positive", loco.fps));
    }
    if !(l.is_finite() && l > 0.0) {
        return Err(format!("leg length {l} is not positive"));
    }
    if loco.feet.iter().any(|s| s.is_empty() || s.iter().any(|p| p.len() != n)) || loco.thighs.iter().chain(&loco.shoulders).any(|t| t.len() != n)
    {
        return Err("foot or thigh trajectories do not have one position per frame".into());
    }
    let up = estimate_up(loco).ok_or("cannot estimate the up axis: the root is not above the feet")?;
    let fps = loco.fps;
    let k = seconds_to_frames(params.speed_window_s, fps, 1);

    // Rest height per foot point, pooled over both feet where both have that point.
    let points = loco.feet[0].len().max(loco.feet[1].len());
    let mut rest = vec![0f32; points];
    for (p, r) in rest.iter_mut().enumerate() {
        let mut h: Vec<f32> = loco.feet.iter().filter_map(|s| s.get(p)).flat_map(|tr| tr.iter().map(|x| x.dot(up))).collect();
        *r = percentile(&mut h, params.floor_percentile);
    }
    let floor = rest.iter().copied().fold(f32::INFINITY, f32::min);

    let mut contact: [Vec<bool>; 2] = [vec![false; n], vec![false; n]];
    let mut foot_height: [Vec<f32>; 2] = Default::default();
    let mut foot_speed: [Vec<f32>; 2] = Default::default();
    for (s, foot) in loco.feet.iter().enumerate() {
        let rel: Vec<Vec<f32>> = foot.iter().enumerate().map(|(p, tr)| tr.iter().map(|x| (x.dot(up) - rest[p]) / l).collect()).collect();
        let spd: Vec<Vec<f32>> = foot.iter().map(|tr| speeds(tr, k, fps).into_iter().map(|v| v / l).collect()).collect();
        foot_height[s] = (0..n).map(|t| rel.iter().map(|r| r[t]).fold(f32::INFINITY, f32::min)).collect();
        foot_speed[s] = (0..n).map(|t| spd.iter().map(|v| v[t]).fold(f32::INFINITY, f32::min)).collect();
        let planted = |t: usize, h: f32, v: f32| (0..foot.len()).any(|p| rel[p][t] < h && spd[p][t] < v);
        let mut on = false;
        for t in 0..n {
            on = if on { planted(t, params.height_off, params.speed_off) } else { planted(t, params.height_on, params.speed_on) };
            contact[s][t] = on;
        }
        drop_short(&mut contact[s], false, seconds_to_frames(params.min_swing_s, fps, 2));
        drop_short(&mut contact[s], true, seconds_to_frames(params.min_contact_s, fps, 2));
    }

    let root_speed: Vec<f32> = speeds(&loco.root, seconds_to_frames(params.root_window_s, fps, 1), fps).into_iter().map(|v| v / l).collect();
    let still: Vec<bool> = (0..n).map(|t| contact[0][t] && contact[1][t] && root_speed[t] < params.stand_root_speed).collect();
    let mut standing = vec![false; n];
    let min_stand = seconds_to_frames(params.stand_min_s, fps, 1);
    for r in runs(&still) {
        if r.on && r.end - r.start >= min_stand {
            standing[r.start..r.end].iter_mut().for_each(|v| *v = true);
        }
    }

    // Ground-plane basis and heading (forward = left × up, since left = up × forward).
    let e1 = up.any_orthonormal_vector();
    let e2 = up.cross(e1);
    let mut heading = Vec::with_capacity(n);
    let mut prev: Option<f32> = None;
    for t in 0..n {
        let left = (loco.thighs[0][t] - loco.thighs[1][t]).normalize_or_zero()
            + (loco.shoulders[0][t] - loco.shoulders[1][t]).normalize_or_zero();
        let fwd = left.cross(up);
        let raw = fwd.dot(e2).atan2(fwd.dot(e1));
        let a = match prev {
            // Unwrap: keep the heading continuous across ±π.
            Some(p) => p + (raw - p + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI,
            None => raw,
        };
        heading.push(a);
        prev = Some(a);
    }
    let ground = loco.root.iter().map(|p| [p.dot(e1), p.dot(e2)]).collect();
    Ok(ContactAnalysis { fps, leg_length: l, up: up.to_array(), floor, contact, standing, heading, ground, foot_height, foot_speed, root_speed })
}

/// Steps, turns and `none` from a contact analysis (steps 5–6 of the module doc).
pub fn steps_and_segments(a: &ContactAnalysis, params: &ContactParams) -> (Vec<Step>, Vec<Segment>) {
    let n = a.frames();
    let mut landings: Vec<(usize, usize)> = (0..2).flat_map(|s| a.landings(s).into_iter().map(move |f| (f, s))).collect();
    landings.sort();
    let lifts: [Vec<usize>; 2] = [a.lift_offs(0), a.lift_offs(1)];
    let mut steps: Vec<Step> = Vec::new();
    // Frames labelled `none` besides standing: weight shifts before a begin step, settling after
    // an end step, and moving intervals without any step.
    let mut none = a.standing.clone();

    for m in runs(&a.standing).into_iter().filter(|r| !r.on) {
        let (start, end) = (m.start, m.end);
        let after_standing = start > 0;
        let before_standing = end < n;
        let inside: Vec<(usize, usize)> = landings.iter().copied().filter(|&(f, _)| f > start && f <= end).collect();
        let mut cursor = start;
        for (i, &(f, side)) in inside.iter().enumerate() {
            let mut s = cursor;
            let mut kind = StepKind::Plain;
            if i == 0 && after_standing {
                kind = StepKind::Begin;
                // The begin step starts at this foot's last lift-off before its landing.
                s = lifts[side].iter().copied().filter(|&l| l >= start && l < f).max().unwrap_or(start);
                none[start..s].iter_mut().for_each(|v| *v = true);
            } else if i + 1 == inside.len() && before_standing {
                kind = StepKind::End;
            }
            steps.push(make_step(a, side, s, f, kind, true, params));
            cursor = f;
        }
        if before_standing {
            // Settling between the last landing and standing.
            none[cursor..end].iter_mut().for_each(|v| *v = true);
        } else {
            // The take ends while moving: a foot that lifts off after the last landing (or swings
            // from the start of a step-less interval) makes a cut step; otherwise unlabelled.
            let swing = (0..2)
                .filter_map(|s| {
                    if !a.contact[s][n - 1] {
                        let lift = lifts[s].iter().copied().filter(|&l| l >= cursor).min();
                        Some((lift.unwrap_or(cursor), s))
                    } else {
                        None
                    }
                })
                .min();
            if let Some((lift, side)) = swing {
                let s = if inside.is_empty() && after_standing { lift } else { cursor };
                if inside.is_empty() && after_standing {
                    none[start..s].iter_mut().for_each(|v| *v = true);
                }
                steps.push(make_step(a, side, s, n, StepKind::Plain, false, params));
            } else if inside.is_empty() && after_standing {
                none[start..end].iter_mut().for_each(|v| *v = true);
            }
        }
        if inside.is_empty() && before_standing {
            none[start..end].iter_mut().for_each(|v| *v = true);
        }
    }

    // Segments: steps (adjacent turns merged), then `none` runs in the frames no step covers.
    let mut covered = vec![false; n];
    let mut segments: Vec<Segment> = Vec::new();
    for st in &steps {
        covered[st.start..st.end].iter_mut().for_each(|v| *v = true);
        let p = st.primitive();
        match segments.last_mut() {
            Some(last) if p == TURN && last.primitive == TURN && last.end == st.start => last.end = st.end,
            _ => segments.push(Segment::new(p, st.start, st.end)),
        }
    }
    for r in runs(&(0..n).map(|t| none[t] && !covered[t]).collect::<Vec<bool>>()) {
        if r.on {
            segments.push(Segment::new(NONE, r.start, r.end));
        }
    }
    segments.sort_by_key(|s| s.start);
    (steps, segments)
}

fn make_step(a: &ContactAnalysis, side: usize, start: usize, end: usize, kind: StepKind, landed: bool, params: &ContactParams) -> Step {
    let last = end.saturating_sub(1).max(start);
    let change = (a.heading[last] - a.heading[start]).to_degrees();
    let (g0, g1) = (a.ground[start], a.ground[last]);
    let travel = ((g1[0] - g0[0]).powi(2) + (g1[1] - g0[1]).powi(2)).sqrt() / a.leg_length;
    let turn = change.abs() >= params.turn_min_deg && travel < params.turn_max_travel;
    Step { side, start, end, kind, landed, heading_change_deg: change, travel, turn }
}

/// Contact analysis, steps and segments of one take.
pub fn label(loco: &Locomotion, params: &ContactParams) -> Result<AutoLabels, String> {
    let analysis = analyse(loco, params)?;
    let (steps, segments) = steps_and_segments(&analysis, params);
    Ok(AutoLabels { analysis, steps, segments })
}

/// Per-take outcome of [`label_lake`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TakeReport {
    /// The take.
    pub sequence_id: String,
    /// Its file.
    pub source_path: String,
    /// glTF clip or empty.
    pub clip: String,
    /// Frames.
    pub frames: usize,
    /// Steps by primitive (turns included), and `none` segments.
    pub counts: std::collections::BTreeMap<String, usize>,
    /// Segments written.
    pub segments: usize,
    /// Frames left unlabelled.
    pub unlabelled_frames: usize,
}

/// A take that could not be labelled, and why.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Skipped {
    /// The take.
    pub sequence_id: String,
    /// Its file.
    pub source_path: String,
    /// Why.
    pub reason: String,
}

/// What [`label_lake`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AutoSummary {
    /// The source written.
    pub source: String,
    /// Labelled takes.
    pub takes: Vec<TakeReport>,
    /// Takes skipped (rig not mappable, too short, failed to decode).
    pub skipped: Vec<Skipped>,
    /// How the table changed; `None` for a dry run.
    pub written: Option<table::ReplaceSummary>,
}

/// Auto-labels takes of a lake, in memory; `only` restricts to these sequence ids.
///
/// Returns the labels per take (sorted by sequence id) and the takes that could not be labelled.
pub fn label_takes(
    lake: &Lake,
    params: &ContactParams,
    only: Option<&HashSet<String>>,
) -> Result<(Vec<(read::SequenceInfo, AutoLabels)>, Vec<Skipped>), LabelError> {
    let sequences = read::sequences(lake)?;
    let skeletons = read::skeletons(lake)?;
    let wanted: HashSet<String> =
        sequences.iter().filter(|s| s.ok && only.is_none_or(|o| o.contains(&s.sequence_id))).map(|s| s.sequence_id.clone()).collect();
    if let Some(o) = only {
        if let Some(missing) = o.iter().find(|id| !sequences.iter().any(|s| &s.sequence_id == *id)) {
            return Err(LabelError::Invalid(format!("no take '{missing}' in the lake's sequences table")));
        }
    }
    let positions = read::positions(lake, Some(&wanted))?;
    let mut mappings: HashMap<String, Result<CanonicalMapping, String>> = HashMap::new();
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    for info in sequences.into_iter().filter(|s| wanted.contains(&s.sequence_id) || (!s.ok && only.is_none_or(|o| o.contains(&s.sequence_id)))) {
        let skip = |reason: String| Skipped { sequence_id: info.sequence_id.clone(), source_path: info.source_path.clone(), reason };
        if !info.ok {
            skipped.push(skip("the take failed to decode (status 'error')".into()));
            continue;
        }
        let Some(skeleton) = skeletons.get(&info.skeleton_id) else {
            skipped.push(skip(format!("skeleton {} is missing from the skeletons table", info.skeleton_id)));
            continue;
        };
        let mapping = mappings
            .entry(info.skeleton_id.clone())
            .or_insert_with(|| map_skeleton(skeleton, None).map_err(|e| format!("rig cannot be mapped to canonical joints: {e}")));
        let mapping = match mapping {
            Ok(m) => m,
            Err(e) => {
                skipped.push(skip(e.clone()));
                continue;
            }
        };
        let Some(world) = positions.get(&info.sequence_id) else {
            skipped.push(skip("no rows in the frames table".into()));
            continue;
        };
        let result = Locomotion::from_world(skeleton, mapping, world, info.fps).and_then(|loco| label(&loco, params));
        match result {
            Ok(labels) => out.push((info, labels)),
            Err(e) => skipped.push(skip(e)),
        }
    }
    Ok((out, skipped))
}

/// Auto-labels the lake's takes (all, or `only`) and replaces the `auto:contact-v1` source.
///
/// With `only`, the source's rows for other takes are kept.
pub fn label_lake(lake: &Lake, params: &ContactParams, only: Option<&HashSet<String>>) -> Result<AutoSummary, LabelError> {
    label_lake_with(lake, params, only, false)
}

/// [`label_lake`], or with `dry_run` only the reports.
pub fn label_lake_with(lake: &Lake, params: &ContactParams, only: Option<&HashSet<String>>, dry_run: bool) -> Result<AutoSummary, LabelError> {
    let (labelled, skipped) = label_takes(lake, params, only)?;
    let run_id = crate::index::new_run_id();
    let mut rows = Vec::new();
    let mut takes = Vec::new();
    for (info, labels) in &labelled {
        let mut counts = std::collections::BTreeMap::new();
        for s in &labels.segments {
            *counts.entry(s.primitive.clone()).or_insert(0) += 1;
        }
        let covered: usize = labels.segments.iter().map(|s| s.len()).sum();
        takes.push(TakeReport {
            sequence_id: info.sequence_id.clone(),
            source_path: info.source_path.clone(),
            clip: info.clip.clone(),
            frames: labels.analysis.frames(),
            counts,
            segments: labels.segments.len(),
            unlabelled_frames: labels.analysis.frames().saturating_sub(covered),
        });
        for s in &labels.segments {
            let mut row = LabelRow::new(info, SOURCE, s, &run_id);
            row.annotator = Some(ANNOTATOR.to_string());
            rows.push(row);
        }
    }
    let written = if dry_run {
        None
    } else {
        if let Some(o) = only {
            // Keep this source's rows for the takes not relabelled now.
            let keep = table::read_rows(lake, table::LABELS_TABLE)?
                .into_iter()
                .filter(|r| r.source == SOURCE && !o.contains(&r.sequence_id));
            rows.extend(keep);
        }
        Some(table::replace_source(lake, SOURCE, rows, &run_id)?)
    };
    Ok(AutoSummary { source: SOURCE.to_string(), takes, skipped, written })
}
