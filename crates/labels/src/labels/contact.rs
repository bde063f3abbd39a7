//! Kinematic auto-labels from foot contacts (`auto:contact-v2`), the baseline of thesis §2.2.2.
//!
//! Input: world joint positions of a take (the lake's `frames`), its skeleton's canonical joints
//! (the lake's `joint_maps`, written by `index`; else [`crate::features::map_skeleton`]) and its
//! fps. Output: locomotion
//! segments (steps, begin/end steps, turns, standing) and the contact analysis behind them.
//!
//! # The definition (version `contact-v2`; later stages rely on it)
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
//!
//!    **Slow feet (new in v2).** Each foot's *swing speed* is the `adapt_percentile` of its speed
//!    over the frames it moves faster than `min_speed_on` (so standing does not count), and at
//!    least half the other foot's. Its `speed_on` is `adapt_speed` × that swing speed when this is
//!    lower than `speed_on`, but not below `min_speed_on`; `speed_off` keeps its ratio to
//!    `speed_on`. A foot whose thresholds were lowered must also move its ankle `min_excursion·L`
//!    from where it lifted off (or, cut by the take's start, from where it lands) for a swing to
//!    count; smaller swings are jitter or weight shifts and stay contact. Low steps, shuffles and
//!    slow walking, whose feet never leave contact-v1's thresholds, get their landings; ordinary
//!    walking and running swing faster than `speed_on / adapt_speed` (1.7 L/s), so their feet
//!    keep contact-v1's thresholds and labels exactly (every walk and run of the shared corpus).
//!    Heights do not adapt: the lowest foot point, the toe, rises only centimetres in ordinary
//!    walking, so a height threshold adapted to it moved ordinary landings.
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
//! 6. **Turns.** The root heading is the ground-plane direction of (left − right thigh) +
//!    (left − right shoulder), both unit length, turned 90° about up. Pelvis and thorax yaw to
//!    and fro with every stride, which adds the same bias to every step of one foot; half the
//!    difference of the two feet's median per-step heading changes is removed from each step
//!    (measured on landing-to-landing steps, when both feet have at least three). A step whose
//!    heading then changes by at least `turn_min_deg` while the root travels less than
//!    `turn_max_travel·L` (start to end, in the ground plane) is `turn`, whatever its kind;
//!    adjacent turn steps form one `turn` segment. Steps cut by the take's ends are never turns.
//! 7. `reach` / `retrieve` are not auto-labelled.
//!
//! The numbers are [`ContactParams::default`] ([`CONTACT_V2`]); changing them changes the labels,
//! so a different parameter set must be written under a different source name. `contact-v1` is
//! the same definition without step 2's slow feet ([`CONTACT_V1`]: `adapt_speed` and
//! `min_excursion` 0), kept so that labels and figures made with it can be made again
//! ([`DEFINITIONS`]).
//!
//! [`floor_percentile`]: ContactParams::floor_percentile

use std::collections::{HashMap, HashSet};

use glam::Vec3;
use serde::{Deserialize, Serialize};

use super::table::{self, LabelRow};
use super::vocab::{BEGIN_LEFT_STEP, BEGIN_RIGHT_STEP, END_LEFT_STEP, END_RIGHT_STEP, LEFT_STEP, NONE, RIGHT_STEP, TURN};
use super::{LabelError, Segment};
use crate::features::{map_skeleton, CanonicalJoint, CanonicalMapping, CANONICAL_COUNT};
use crate::kinematics::WorldPositions;
use crate::lake::{read, Lake};
use crate::motion::Skeleton;

/// Version of the definition above.
pub const VERSION: &str = "contact-v2";
/// The label source `labels auto` writes.
pub const SOURCE: &str = "auto:contact-v2";
/// The named definitions: the source each writes under and its thresholds. Each name belongs to
/// its thresholds (see [`crate::labels::config::LabelsConfig::validate`]).
pub const DEFINITIONS: [(&str, ContactParams); 2] = [("auto:contact-v1", CONTACT_V1), (SOURCE, CONTACT_V2)];

/// The thresholds a reserved source name stands for ([`DEFINITIONS`]).
pub fn definition(source: &str) -> Option<ContactParams> {
    DEFINITIONS.iter().find(|(n, _)| *n == source).map(|(_, p)| *p)
}
/// What the `annotator` column says for automatic labels.
pub const ANNOTATOR: &str = "motionlake";

/// The thresholds of the definition; see the module doc for their roles. A pipeline's
/// `[labels.contact]` table and the flags of `labels auto` and `labels explain` (leg lengths `L`
/// and seconds, never frames or file units); [`ContactParams::validate`] checks them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Percentile (0..100) of a foot point's height over the take taken as its rest height.
    #[arg(long, value_name = "P", default_value_t = CONTACT_V2.floor_percentile)]
    pub floor_percentile: f32,
    /// Entering contact: height above rest, in leg lengths.
    #[arg(long, value_name = "L", default_value_t = CONTACT_V2.height_on)]
    pub height_on: f32,
    /// Staying in contact: height above rest, in leg lengths.
    #[arg(long, value_name = "L", default_value_t = CONTACT_V2.height_off)]
    pub height_off: f32,
    /// Entering contact: point speed, in leg lengths per second.
    #[arg(long, value_name = "L_PER_S", default_value_t = CONTACT_V2.speed_on)]
    pub speed_on: f32,
    /// Staying in contact: point speed, in leg lengths per second.
    #[arg(long, value_name = "L_PER_S", default_value_t = CONTACT_V2.speed_off)]
    pub speed_off: f32,
    /// Half-width of the central difference for point speeds, in seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = CONTACT_V2.speed_window_s)]
    pub speed_window_s: f32,
    /// Shortest contact kept, in seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = CONTACT_V2.min_contact_s)]
    pub min_contact_s: f32,
    /// Shortest swing kept, in seconds (shorter gaps in a contact are filled).
    #[arg(long, value_name = "SECONDS", default_value_t = CONTACT_V2.min_swing_s)]
    pub min_swing_s: f32,
    /// Standing: root speed limit, in leg lengths per second.
    #[arg(long, value_name = "L_PER_S", default_value_t = CONTACT_V2.stand_root_speed)]
    pub stand_root_speed: f32,
    /// Half-width of the central difference for the root speed, in seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = CONTACT_V2.root_window_s)]
    pub root_window_s: f32,
    /// Shortest standing, in seconds.
    #[arg(long, value_name = "SECONDS", default_value_t = CONTACT_V2.stand_min_s)]
    pub stand_min_s: f32,
    /// Turn: least heading change over the step, in degrees.
    #[arg(long, value_name = "DEGREES", default_value_t = CONTACT_V2.turn_min_deg)]
    pub turn_min_deg: f32,
    /// Turn: most root travel over the step, in leg lengths.
    #[arg(long, value_name = "L", default_value_t = CONTACT_V2.turn_max_travel)]
    pub turn_max_travel: f32,
    /// Adaptive speed: the fraction of the foot's swing speed at which it enters contact, when
    /// that is below speed_on (0 = fixed thresholds, as in contact-v1).
    #[arg(long, value_name = "FRACTION", default_value_t = CONTACT_V2.adapt_speed)]
    pub adapt_speed: f32,
    /// Percentile (0..100) of the foot's speed over its moving frames taken as its swing speed.
    #[arg(long, value_name = "P", default_value_t = CONTACT_V2.adapt_percentile)]
    pub adapt_percentile: f32,
    /// The lowest adapted speed_on, in leg lengths per second; a foot faster than this is moving.
    #[arg(long, value_name = "L_PER_S", default_value_t = CONTACT_V2.min_speed_on)]
    pub min_speed_on: f32,
    /// Shortest swing excursion of a foot judged by adapted thresholds: a swing whose ankle moves
    /// less than this (leg lengths, 3D, from where it lifted off) is still contact (0 = off).
    #[arg(long, value_name = "L", default_value_t = CONTACT_V2.min_excursion)]
    pub min_excursion: f32,
}


/// The thresholds of `contact-v1`: fixed, the same for every foot and take.
pub const CONTACT_V1: ContactParams = ContactParams {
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
    adapt_speed: 0.0,
    adapt_percentile: 90.0,
    min_speed_on: 0.1,
    min_excursion: 0.0,
};

/// The thresholds of `contact-v2`: contact-v1's, lowered per foot and take for feet that swing
/// slowly or low (shuffles, small steps in turns, slow walking), with the shortest excursion
/// guarding the lowered thresholds against jitter. Ordinary walking and running swing fast and
/// high enough that the adapted thresholds are contact-v1's.
pub const CONTACT_V2: ContactParams = ContactParams { adapt_speed: 0.35, min_excursion: 0.05, ..CONTACT_V1 };

impl Default for ContactParams {
    fn default() -> Self {
        CONTACT_V2
    }
}

impl ContactParams {
    /// Checks that every threshold can be used: finite, in range, and each hysteresis pair
    /// ordered (entering contact is at least as strict as staying in it).
    pub fn validate(&self) -> Result<(), crate::config::ConfigError> {
        let bad = |key: &'static str, message: String| crate::config::ConfigError::new("labels", key, message);
        let positive: [(&'static str, f32); 11] = [
            ("contact.height_on", self.height_on),
            ("contact.height_off", self.height_off),
            ("contact.speed_on", self.speed_on),
            ("contact.speed_off", self.speed_off),
            ("contact.speed_window_s", self.speed_window_s),
            ("contact.min_contact_s", self.min_contact_s),
            ("contact.min_swing_s", self.min_swing_s),
            ("contact.stand_root_speed", self.stand_root_speed),
            ("contact.root_window_s", self.root_window_s),
            ("contact.stand_min_s", self.stand_min_s),
            ("contact.turn_max_travel", self.turn_max_travel),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0 && v <= 1000.0) {
                return Err(bad(key, format!("must be above 0 and at most 1000, not {v}")));
            }
        }
        if !(self.floor_percentile.is_finite() && (0.0..=100.0).contains(&self.floor_percentile)) {
            return Err(bad("contact.floor_percentile", format!("must be a percentile, 0 to 100, not {}", self.floor_percentile)));
        }
        if !(self.turn_min_deg.is_finite() && self.turn_min_deg > 0.0 && self.turn_min_deg <= 360.0) {
            return Err(bad("contact.turn_min_deg", format!("must be above 0 and at most 360 degrees, not {}", self.turn_min_deg)));
        }
        for (key, v) in [("contact.adapt_speed", self.adapt_speed), ("contact.min_excursion", self.min_excursion)] {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err(bad(key, format!("must be 0 (off) to 10, not {v}")));
            }
        }
        if !(self.adapt_percentile.is_finite() && (0.0..=100.0).contains(&self.adapt_percentile)) {
            return Err(bad("contact.adapt_percentile", format!("must be a percentile, 0 to 100, not {}", self.adapt_percentile)));
        }
        if !(self.min_speed_on.is_finite() && self.min_speed_on > 0.0 && self.min_speed_on <= self.speed_on) {
            return Err(bad("contact.min_speed_on", format!("must be above 0 and at most speed_on ({}), not {}", self.speed_on, self.min_speed_on)));
        }
        if self.height_on > self.height_off {
            return Err(bad("contact.height_on", format!("({}) must not be above height_off ({}): entering contact is the stricter test", self.height_on, self.height_off)));
        }
        if self.speed_on > self.speed_off {
            return Err(bad("contact.speed_on", format!("({}) must not be above speed_off ({}): entering contact is the stricter test", self.speed_on, self.speed_off)));
        }
        Ok(())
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
    /// the joint that carries them is used instead (see [`Locomotion::from_joints`]).
    pub fn from_world(skeleton: &Skeleton, mapping: &CanonicalMapping, world: &WorldPositions, fps: f64) -> Result<Locomotion, String> {
        let joints = CanonicalJoint::ALL.map(|c| mapping.source(c).joint());
        Locomotion::from_joints(skeleton, &joints, world, fps)
    }

    /// Picks the trajectories out of world positions given, per canonical joint (in
    /// [`CanonicalJoint::ALL`] order), the skeleton joint that carries it (`joint_maps.joint_index`).
    /// A toe that is the ankle joint itself is not a second foot point.
    pub fn from_joints(skeleton: &Skeleton, joints: &[usize; CANONICAL_COUNT], world: &WorldPositions, fps: f64) -> Result<Locomotion, String> {
        let n = world.joint_count;
        if n != skeleton.len() {
            return Err(format!("positions have {n} joints but the skeleton has {}", skeleton.len()));
        }
        let joint = |c: CanonicalJoint| -> Result<usize, String> {
            let j = joints[c.index()];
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

    /// The same motion played backwards: frame `t` is frame `frames − 1 − t`. A landing becomes
    /// a lift-off, so the labels of a reversed take are found by labelling this, not by
    /// reversing the take's labels.
    pub fn reversed(&self) -> Locomotion {
        let back = |track: &Vec<Vec3>| track.iter().rev().copied().collect::<Vec<Vec3>>();
        Locomotion {
            fps: self.fps,
            root: back(&self.root),
            feet: self.feet.clone().map(|side| side.iter().map(back).collect()),
            thighs: self.thighs.clone().map(|t| back(&t)),
            shoulders: self.shoulders.clone().map(|t| back(&t)),
            leg_length: self.leg_length,
        }
    }
}

/// `joint_maps` of a lake: per take, the skeleton joint carrying each canonical joint. Takes
/// with an incomplete map are left out. Empty when the lake has no `joint_maps` table.
pub fn joint_maps(lake: &Lake) -> Result<HashMap<String, [usize; CANONICAL_COUNT]>, LabelError> {
    use arrow_array::{Array, Int32Array, StringArray};
    let t = "joint_maps";
    let mut partial: HashMap<String, [Option<usize>; CANONICAL_COUNT]> = HashMap::new();
    for b in lake.read_table(t)? {
        let col = |name: &str| b.column_by_name(name).ok_or_else(|| LabelError::Invalid(format!("table {t} has no column {name}")));
        let ids = col("sequence_id")?.as_any().downcast_ref::<StringArray>().cloned();
        let canon = col("canonical_index")?.as_any().downcast_ref::<Int32Array>().cloned();
        let joint = col("joint_index")?.as_any().downcast_ref::<Int32Array>().cloned();
        let (Some(ids), Some(canon), Some(joint)) = (ids, canon, joint) else {
            return Err(LabelError::Invalid(format!("table {t}: sequence_id, canonical_index or joint_index has the wrong type")));
        };
        for i in 0..b.num_rows() {
            let (c, j) = (canon.value(i), joint.value(i));
            if ids.is_valid(i) && (0..CANONICAL_COUNT as i32).contains(&c) && j >= 0 {
                partial.entry(ids.value(i).to_string()).or_insert([None; CANONICAL_COUNT])[c as usize] = Some(j as usize);
            }
        }
    }
    Ok(partial
        .into_iter()
        .filter_map(|(id, m)| {
            let mut out = [0usize; CANONICAL_COUNT];
            for (o, v) in out.iter_mut().zip(m) {
                *o = v?;
            }
            Some((id, out))
        })
        .collect())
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
    /// Per side: the thresholds the foot was judged by (contact-v1's, or lower where they adapt).
    pub thresholds: [FootThresholds; 2],
}

/// The contact thresholds one foot of one take was judged by, after adaptation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FootThresholds {
    /// The foot's swing speed: the adapt percentile of its speed over its moving frames, at least
    /// half the faster foot's (leg lengths per second; 0 when it never moves).
    pub swing_speed: f32,
    /// Whether the speed thresholds were lowered from the fixed ones for this foot.
    pub adapted: bool,
    /// Entering contact: height above rest, leg lengths.
    pub height_on: f32,
    /// Staying in contact: height above rest, leg lengths.
    pub height_off: f32,
    /// Entering contact: speed, leg lengths per second.
    pub speed_on: f32,
    /// Staying in contact: speed, leg lengths per second.
    pub speed_off: f32,
}

impl FootThresholds {
    /// The thresholds for a foot that swings at `swing_speed`: speed_on is the adapt fraction of
    /// it, kept between min_speed_on and the fixed speed_on, and speed_off keeps the fixed ratio
    /// to speed_on, so the hysteresis is the same at every speed. Heights stay fixed: the lowest
    /// foot point (the toe) rises only centimetres in ordinary walking, so a height adapted to it
    /// moved ordinary landings by frames (measured on the corpus).
    pub fn adapted(params: &ContactParams, swing_speed: f32) -> FootThresholds {
        let speed_on = if params.adapt_speed > 0.0 { (params.adapt_speed * swing_speed).clamp(params.min_speed_on, params.speed_on) } else { params.speed_on };
        FootThresholds {
            swing_speed,
            adapted: speed_on < params.speed_on,
            height_on: params.height_on,
            height_off: params.height_off,
            speed_on,
            speed_off: speed_on * params.speed_off / params.speed_on,
        }
    }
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
    /// Root heading change over the step, degrees, with the gait's side-to-side swing removed
    /// (see the module doc); signed, positive = counter-clockwise about up.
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

/// Turns swings between two contacts in which `track` never gets `min` away from where it lifted
/// off back into contact: with thresholds lowered for slow feet, jitter and weight shifts must
/// not become steps.
fn fill_small_swings(values: &mut [bool], track: &[Vec3], min: f32) {
    let rs = runs(values);
    if rs.len() < 2 {
        // Never in contact, or never off it: nothing to compare a swing with.
        return;
    }
    for r in rs {
        // A swing cut by the take's start is measured back from its landing.
        let from = if r.start > 0 { track[r.start - 1] } else { track[r.end] };
        if !r.on && track[r.start..r.end].iter().all(|p| (*p - from).length() < min) {
            values[r.start..r.end].iter_mut().for_each(|v| *v = true);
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
    let mut rel: [Vec<Vec<f32>>; 2] = Default::default();
    let mut spd: [Vec<Vec<f32>>; 2] = Default::default();
    for (s, foot) in loco.feet.iter().enumerate() {
        rel[s] = foot.iter().enumerate().map(|(p, tr)| tr.iter().map(|x| (x.dot(up) - rest[p]) / l).collect()).collect();
        spd[s] = foot.iter().map(|tr| speeds(tr, k, fps).into_iter().map(|v| v / l).collect()).collect();
        foot_height[s] = (0..n).map(|t| rel[s].iter().map(|r| r[t]).fold(f32::INFINITY, f32::min)).collect();
        foot_speed[s] = (0..n).map(|t| spd[s].iter().map(|v| v[t]).fold(f32::INFINITY, f32::min)).collect();
    }
    // Each foot's swing: the percentile over the frames it moves in, so that standing, however
    // long, does not pull it down; a foot is held to at least half the other's swing, so that a
    // foot that barely moves is not judged by thresholds made for jitter.
    let swing = |speed: &[f32]| {
        let mut moving: Vec<f32> = speed.iter().copied().filter(|&v| v > params.min_speed_on).collect();
        if moving.is_empty() { 0.0 } else { percentile(&mut moving, params.adapt_percentile) }
    };
    let swing_speed = [swing(&foot_speed[0]), swing(&foot_speed[1])];
    let thresholds = [0, 1].map(|s| FootThresholds::adapted(params, swing_speed[s].max(swing_speed[1 - s] / 2.0)));
    let min_excursion = params.min_excursion * l;
    for (s, foot) in loco.feet.iter().enumerate() {
        let th = thresholds[s];
        let (rel, spd) = (&rel[s], &spd[s]);
        let planted = |t: usize, h: f32, v: f32| (0..foot.len()).any(|p| rel[p][t] < h && spd[p][t] < v);
        let mut on = false;
        for (t, c) in contact[s].iter_mut().enumerate() {
            on = if on { planted(t, th.height_off, th.speed_off) } else { planted(t, th.height_on, th.speed_on) };
            *c = on;
        }
        drop_short(&mut contact[s], false, seconds_to_frames(params.min_swing_s, fps, 2));
        // A foot judged by contact-v1's thresholds is judged exactly as in contact-v1.
        if th.adapted && min_excursion > 0.0 {
            fill_small_swings(&mut contact[s], &foot[0], min_excursion);
        }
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
    Ok(ContactAnalysis { fps, leg_length: l, up: up.to_array(), floor, contact, standing, heading, ground, foot_height, foot_speed, root_speed, thresholds })
}

/// Steps, turns and `none` from a contact analysis (steps 5–6 of the module doc).
pub fn steps_and_segments(a: &ContactAnalysis, params: &ContactParams) -> (Vec<Step>, Vec<Segment>) {
    let n = a.frames();
    let mut landings: Vec<(usize, usize)> = (0..2).flat_map(|s| a.landings(s).into_iter().map(move |f| (f, s))).collect();
    landings.sort();
    let lifts: [Vec<usize>; 2] = [a.lift_offs(0), a.lift_offs(1)];
    let mut steps: Vec<Step> = Vec::new();
    // Frames labelled `none` besides standing: weight shifts before a begin step, settling after
    // an end step, and stretches where both feet stay down without the root being still.
    let mut none = a.standing.clone();
    let both_down = |from: usize, to: usize| (from..to).all(|t| a.contact[0][t] && a.contact[1][t]);

    for m in runs(&a.standing).into_iter().filter(|r| !r.on) {
        let (start, end) = (m.start, m.end);
        let after_standing = start > 0;
        let before_standing = end < n;
        let inside: Vec<(usize, usize)> = landings.iter().copied().filter(|&(f, _)| f > start && f <= end).collect();
        if inside.is_empty() {
            if both_down(start, end) {
                none[start..end].iter_mut().for_each(|v| *v = true);
            } else if after_standing {
                // Lifted off from standing and the take ended before the foot landed.
                if let Some((lift, side)) = (0..2).filter_map(|s| lifts[s].iter().copied().find(|&l| l >= start).map(|l| (l, s))).min() {
                    none[start..lift].iter_mut().for_each(|v| *v = true);
                    steps.push(make_step(a, side, lift, end, StepKind::Begin, false));
                }
            }
            // Otherwise (feet moving, no landing, no standing before): nothing is known.
            continue;
        }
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
            // Both feet landing on one frame (a jump) leaves the second "step" empty: skip it.
            if s < f {
                steps.push(make_step(a, side, s, f, kind, true));
            }
            cursor = f;
        }
        if before_standing {
            // Settling between the last landing and standing.
            none[cursor..end].iter_mut().for_each(|v| *v = true);
        } else {
            // The take ends mid-step: the step of a foot in the air at the end, preferring the
            // foot that did not land last (in a run, both are in the air; the other lands next).
            let last_foot = inside.last().map_or(0, |&(_, s)| s);
            let airborne: Vec<usize> = (0..2).filter(|&s| !a.contact[s][n - 1]).collect();
            if let Some(&side) = airborne.iter().find(|&&s| s != last_foot).or(airborne.first()) {
                if cursor < n {
                    steps.push(make_step(a, side, cursor, n, StepKind::Plain, false));
                }
            }
        }
    }
    flag_turns(&mut steps, params);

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

fn make_step(a: &ContactAnalysis, side: usize, start: usize, end: usize, kind: StepKind, landed: bool) -> Step {
    let last = end.saturating_sub(1).max(start);
    let change = (a.heading[last] - a.heading[start]).to_degrees();
    let (g0, g1) = (a.ground[start], a.ground[last]);
    let travel = ((g1[0] - g0[0]).powi(2) + (g1[1] - g0[1]).powi(2)).sqrt() / a.leg_length;
    Step { side, start, end, kind, landed, heading_change_deg: change, travel, turn: false }
}

/// Marks turns, after removing the gait's heading swing from each step's heading change.
///
/// The pelvis and thorax yaw to and fro with every stride, so from one landing to the next the
/// measured heading swings by up to ±40° (Bandai "angry" backward walks) without any turn. The
/// swing has the same sign for every step of one foot, so half the difference between the two
/// feet's median heading changes is subtracted from left steps and added to right steps; the
/// median keeps the few real turning steps of a take from biasing it. The swing is measured on,
/// and removed from, landing-to-landing steps only, and only when each foot has at least three
/// (begin steps start at a lift-off, another gait phase). Steps cut by the take's ends are never
/// turns: their heading change covers only part of a step.
fn flag_turns(steps: &mut [Step], params: &ContactParams) {
    let complete = |s: &Step| s.landed && s.start > 0;
    let landing_to_landing = |s: &Step| complete(s) && s.kind != StepKind::Begin;
    let median = |side: usize| -> Option<f32> {
        let mut v: Vec<f32> = steps.iter().filter(|s| s.side == side && landing_to_landing(s)).map(|s| s.heading_change_deg).collect();
        if v.len() < 3 {
            return None;
        }
        v.sort_by(|a, b| a.total_cmp(b));
        let m = v.len() / 2;
        Some(if v.len() % 2 == 0 { (v[m - 1] + v[m]) / 2.0 } else { v[m] })
    };
    let swing = match (median(0), median(1)) {
        (Some(l), Some(r)) => (l - r) / 2.0,
        _ => 0.0,
    };
    for s in steps.iter_mut() {
        if landing_to_landing(s) {
            s.heading_change_deg -= if s.side == 0 { swing } else { -swing };
        }
        s.turn = complete(s) && s.heading_change_deg.abs() >= params.turn_min_deg && s.travel < params.turn_max_travel;
    }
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

/// Labelled takes with their `sequences` row, and the takes that could not be labelled.
pub type LabelledTakes = (Vec<(read::SequenceInfo, AutoLabels)>, Vec<Skipped>);

/// Auto-labels takes of a lake, in memory; `only` restricts to these sequence ids.
///
/// Returns the labels per take (sorted by sequence id) and the takes that could not be labelled.
pub fn label_takes(
    lake: &Lake,
    params: &ContactParams,
    only: Option<&HashSet<String>>,
) -> Result<LabelledTakes, LabelError> {
    label_takes_in(lake, params, only, false)
}

/// [`label_takes`] with every take played backwards ([`Locomotion::reversed`]): its segments
/// are in the frames of the reversed take, whose frame `t` is the take's frame `frames − 1 − t`.
/// What training's time-reversal augmentation learns from.
pub fn label_takes_reversed(lake: &Lake, params: &ContactParams, only: Option<&HashSet<String>>) -> Result<LabelledTakes, LabelError> {
    label_takes_in(lake, params, only, true)
}

fn label_takes_in(lake: &Lake, params: &ContactParams, only: Option<&HashSet<String>>, reversed: bool) -> Result<LabelledTakes, LabelError> {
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
    let stored = joint_maps(lake)?;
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
        // The mapping `index` stored (checked against the motion's poses) when there is one,
        // else the rest-pose mapping of the skeleton.
        let joints = match stored.get(&info.sequence_id) {
            Some(j) => *j,
            None => {
                let mapping = mappings
                    .entry(info.skeleton_id.clone())
                    .or_insert_with(|| map_skeleton(skeleton, None).map_err(|e| format!("rig cannot be mapped to canonical joints: {e}")));
                match mapping {
                    Ok(m) => CanonicalJoint::ALL.map(|c| m.source(c).joint()),
                    Err(e) => {
                        skipped.push(skip(e.clone()));
                        continue;
                    }
                }
            }
        };
        let Some(world) = positions.get(&info.sequence_id) else {
            skipped.push(skip("no rows in the frames table".into()));
            continue;
        };
        let result = Locomotion::from_joints(skeleton, &joints, world, info.fps).and_then(|loco| label(&if reversed { loco.reversed() } else { loco }, params));
        match result {
            Ok(labels) => out.push((info, labels)),
            Err(e) => skipped.push(skip(e)),
        }
    }
    Ok((out, skipped))
}

/// Auto-labels the lake's takes (all, or `only`) and replaces the `auto:contact-v2` source.
///
/// With `only`, the source's rows for other takes are kept.
pub fn label_lake(lake: &Lake, params: &ContactParams, only: Option<&HashSet<String>>) -> Result<AutoSummary, LabelError> {
    label_lake_with(lake, params, SOURCE, only, false)
}

/// [`label_lake`] with the labels written under `source` (thresholds other than `contact-v2`'s
/// need a name of their own), or with `dry_run` only the reports.
pub fn label_lake_with(lake: &Lake, params: &ContactParams, source: &str, only: Option<&HashSet<String>>, dry_run: bool) -> Result<AutoSummary, LabelError> {
    // Held from the first read of a take to the publication (see `table::replace_source_locked`).
    let lock = if dry_run { None } else { Some(lake.lock()?) };
    let lake = &lake.live();
    let (labelled, skipped) = label_takes(lake, params, only)?;
    let run_id = lake.fresh_run_id();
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
            let mut row = LabelRow::new(info, source, s, &run_id);
            row.annotator = Some(ANNOTATOR.to_string());
            rows.push(row);
        }
    }
    let written = match lock {
        None => None,
        Some(lock) => {
        if let Some(o) = only {
            // Keep this source's rows for the takes not relabelled now.
            let keep = table::read_rows(lake, table::LABELS_TABLE)?
                .into_iter()
                .filter(|r| r.source == source && !o.contains(&r.sequence_id));
            rows.extend(keep);
        }
        Some(table::replace_source_locked(lake, lock, source, rows, &run_id)?)
        }
    };
    Ok(AutoSummary { source: source.to_string(), takes, skipped, written })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic take at 60 fps with leg length 1 (thigh at 1, knee at 0.5, ankle on the
    /// floor). `swings`: (side, lift frame, land frame, forward distance, turn in degrees); the
    /// root follows the mean of the feet and turns with the last swing's rotation.
    fn synthetic(frames: usize, swings: &[(usize, usize, usize, f32, f32)]) -> Locomotion {
        synthetic_lift(frames, swings, 0.15)
    }

    /// [`synthetic`] with the swinging foot lifted `lift` leg lengths at mid-swing.
    fn synthetic_lift(frames: usize, swings: &[(usize, usize, usize, f32, f32)], lift_height: f32) -> Locomotion {
        let fps = 60.0;
        let mut feet_x = [vec![0f32; frames], vec![0f32; frames]];
        let mut yaw = vec![0f32; frames];
        let mut lift = [vec![0f32; frames], vec![0f32; frames]];
        let (mut pos, mut angle) = ([0f32; 2], 0f32);
        let mut events: Vec<_> = swings.to_vec();
        events.sort_by_key(|e| e.1);
        for t in 0..frames {
            for &(side, a, b, dist, turn) in &events {
                if t >= a && t < b {
                    let u = (t - a) as f32 / (b - a) as f32;
                    feet_x[side][t] = pos[side] + dist * u;
                    lift[side][t] = lift_height * (std::f32::consts::PI * u).sin();
                    yaw[t] = angle + turn.to_radians() * u;
                } else if t == b {
                    pos[side] += dist;
                    angle += turn.to_radians();
                }
            }
            for s in 0..2 {
                if !events.iter().any(|&(side, a, b, _, _)| side == s && t >= a && t < b) {
                    feet_x[s][t] = pos[s];
                }
            }
            if !events.iter().any(|&(_, a, b, _, _)| t >= a && t < b) {
                yaw[t] = angle;
            }
        }
        let rot = |y: f32, v: Vec3| glam::Quat::from_rotation_y(y) * v;
        let mut loco = Locomotion { fps, leg_length: 1.0, ..Default::default() };
        for t in 0..frames {
            let cx = (feet_x[0][t] + feet_x[1][t]) / 2.0;
            // Forward is +Z; the body's left is +X (left = up × forward).
            let root = Vec3::new(0.0, 1.0, cx);
            loco.root.push(root);
            for s in 0..2 {
                let lateral = if s == 0 { 0.1 } else { -0.1 };
                if loco.feet[s].is_empty() {
                    loco.feet[s] = vec![Vec::new(), Vec::new()];
                }
                let ankle = Vec3::new(lateral, lift[s][t], feet_x[s][t]);
                loco.feet[s][0].push(ankle);
                loco.feet[s][1].push(ankle + Vec3::new(0.0, 0.0, 0.12));
                loco.thighs[s].push(root + rot(yaw[t], Vec3::new(lateral, 0.0, 0.0)));
                loco.shoulders[s].push(root + rot(yaw[t], Vec3::new(2.0 * lateral, 0.5, 0.0)));
            }
        }
        loco
    }

    fn labels(loco: &Locomotion) -> Vec<(String, usize, usize)> {
        labels_with(loco, &ContactParams::default())
    }

    fn labels_with(loco: &Locomotion, params: &ContactParams) -> Vec<(String, usize, usize)> {
        let l = label(loco, params).unwrap();
        l.segments.iter().map(|s| (s.primitive.clone(), s.start, s.end)).collect()
    }

    fn primitives(segs: &[(String, usize, usize)]) -> Vec<&str> {
        segs.iter().map(|s| s.0.as_str()).collect()
    }

    /// Adds a reproducible jitter of up to ±`amplitude` leg lengths to every foot point, as a
    /// marker-based capture shows on a planted foot.
    fn jitter(loco: &mut Locomotion, amplitude: f32) {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((state >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0 * amplitude
        };
        for side in &mut loco.feet {
            for track in side {
                for p in track {
                    *p += Vec3::new(next(), next(), next());
                }
            }
        }
    }

    fn near(a: usize, b: usize) -> bool {
        a.abs_diff(b) <= 2
    }

    #[test]
    fn start_walk_stop_has_begin_steps_end_and_none() {
        // Stand 1 s; left, right, left, then a closing right step; stand 1.5 s.
        let loco = synthetic(
            300,
            &[(0, 60, 90, 0.5, 0.0), (1, 95, 125, 1.0, 0.0), (0, 130, 160, 1.0, 0.0), (1, 165, 195, 0.5, 0.0)],
        );
        let segs = labels(&loco);
        let names: Vec<&str> = segs.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(names, ["none", "begin_left_step", "right_step", "left_step", "end_right_step", "none"], "{segs:?}");
        // The begin step starts at the lift-off, steps tile from landing to landing.
        assert!(near(segs[1].1, 60) && near(segs[1].2, 90), "{segs:?}");
        assert_eq!(segs[1].2, segs[2].1);
        assert!(near(segs[2].2, 125) && near(segs[3].2, 160) && near(segs[4].2, 195), "{segs:?}");
        assert_eq!(segs[0].2, segs[1].1, "none must run up to the lift-off");
        assert_eq!(segs[4].2, segs[5].1, "none must start at the last landing");
        assert_eq!(segs.last().unwrap().2, 300);
    }

    #[test]
    fn a_take_played_backwards_gets_its_own_landings() {
        let loco = synthetic(
            300,
            &[(0, 60, 90, 0.5, 0.0), (1, 95, 125, 1.0, 0.0), (0, 130, 160, 1.0, 0.0), (1, 165, 195, 0.5, 0.0)],
        );
        let back = loco.reversed();
        assert_eq!(back.frames(), 300);
        assert_eq!((back.root[0], back.feet[1][0][299]), (loco.root[299], loco.feet[1][0][0]));
        // Backwards the right foot lifts first (at 299 − 195 = 104) and every swing lands at what
        // was its lift-off: steps end at 135, 170, 205, 240. Reversing the forward labels would put
        // them at the forward landings (140, 175, 210), a double support (5 frames) late.
        let segs = labels(&back);
        assert_eq!(primitives(&segs), ["none", "begin_right_step", "left_step", "right_step", "end_left_step", "none"], "{segs:?}");
        assert!(near(segs[1].1, 105), "{segs:?}");
        for (seg, landing) in segs[1..5].iter().zip([135, 170, 205, 240]) {
            assert!(near(seg.2, landing), "{segs:?}");
        }
    }

    #[test]
    fn a_lone_step_between_standing_is_a_begin_step() {
        let segs = labels(&synthetic(200, &[(1, 60, 90, 0.4, 0.0)]));
        let names: Vec<&str> = segs.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(names, ["none", "begin_right_step", "none"], "{segs:?}");
    }

    #[test]
    fn turning_on_the_spot_is_turn_and_walking_straight_is_not() {
        // From standing, two steps that rotate the body by 75° and 40° without travelling. (A foot
        // lifted straight up leaves contact only above height_off, about 8 frames late here, so
        // the begin step sees ~55° of the first 75°.)
        let segs = labels(&synthetic(260, &[(0, 60, 95, 0.0, 75.0), (1, 100, 135, 0.0, 40.0)]));
        let names: Vec<&str> = segs.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(names, ["none", "turn", "end_right_step", "none"], "{segs:?}");
        // The same heading change while the root travels a leg length per step is walking.
        let segs = labels(&synthetic(260, &[(0, 60, 95, 2.0, 75.0), (1, 100, 135, 2.0, 40.0)]));
        assert!(segs.iter().all(|s| s.0 != TURN), "{segs:?}");
    }

    #[test]
    fn one_frame_flicker_does_not_split_a_contact() {
        let mut loco = synthetic(300, &[(0, 60, 90, 0.5, 0.0), (1, 95, 125, 0.5, 0.0)]);
        // A one-frame jump of the planted right foot in the middle of its contact.
        loco.feet[1][0][75].y += 0.3;
        loco.feet[1][1][75].y += 0.3;
        let a = analyse(&loco, &ContactParams::default()).unwrap();
        assert_eq!(a.landings(1).len(), 1, "{:?}", runs(&a.contact[1]));
    }

    /// Start, two steps and a closing step, with the feet lifted `lift` and each full swing
    /// taking `swing` frames for `stride` leg lengths (the first and the last are half strides at
    /// the same speed): the take and its landings.
    fn start_walk_stop(lift: f32, swing: usize, stride: f32) -> (Locomotion, Vec<usize>) {
        let mut events = Vec::new();
        let mut t = 60;
        for (i, side) in [0, 1, 0, 1].into_iter().enumerate() {
            let (dist, frames) = if i == 0 || i == 3 { (stride / 2.0, swing / 2) } else { (stride, swing) };
            events.push((side, t, t + frames, dist, 0.0));
            t += frames + 6;
        }
        let landings = events.iter().map(|e| e.2).collect();
        (synthetic_lift(t + 90, &events, lift), landings)
    }

    const WALK: [&str; 6] = ["none", "begin_left_step", "right_step", "left_step", "end_right_step", "none"];

    fn assert_steps_land_at(segs: &[(String, usize, usize)], landings: &[usize]) {
        assert_eq!(primitives(segs), WALK, "{segs:?}");
        for (seg, &land) in segs[1..5].iter().zip(landings) {
            assert!(near(seg.2, land), "a step ends {} frames from its landing at {land}: {segs:?}", seg.2.abs_diff(land));
        }
    }

    #[test]
    fn contact_v2_finds_low_steps_that_contact_v1_misses() {
        // The feet lift 0.03 leg lengths (about 3 cm) and glide 0.3 L in 0.6 s (0.5 L/s): never
        // above contact-v1's height_on, never faster than its speed_on.
        let (loco, landings) = start_walk_stop(0.03, 36, 0.3);
        assert_eq!(primitives(&labels_with(&loco, &CONTACT_V1)), ["none"], "contact-v1 sees one long standing");
        let segs = labels_with(&loco, &CONTACT_V2);
        assert_steps_land_at(&segs, &landings);
        let a = analyse(&loco, &CONTACT_V2).unwrap();
        for t in &a.thresholds {
            assert!(t.speed_on < CONTACT_V1.speed_on && t.speed_on >= CONTACT_V2.min_speed_on, "{t:?}");
            assert!((t.speed_off / t.speed_on - CONTACT_V1.speed_off / CONTACT_V1.speed_on).abs() < 1e-4, "{t:?}");
        }
    }

    #[test]
    fn contact_v2_finds_slow_steps_and_keeps_ordinary_walking_as_contact_v1() {
        // A slow walk: 0.4 L strides in 1 s, lifted 0.05 L.
        let (loco, landings) = start_walk_stop(0.05, 60, 0.4);
        assert_ne!(primitives(&labels_with(&loco, &CONTACT_V1)), WALK);
        assert_steps_land_at(&labels_with(&loco, &CONTACT_V2), &landings);
        // Ordinary walking (1 L strides in 0.5 s, lifted 0.15 L) adapts nothing: the same labels.
        for (lift, swing, stride) in [(0.15, 30, 1.0), (0.25, 20, 1.6)] {
            let (loco, landings) = start_walk_stop(lift, swing, stride);
            let v1 = labels_with(&loco, &CONTACT_V1);
            assert_steps_land_at(&v1, &landings);
            assert_eq!(labels_with(&loco, &CONTACT_V2), v1);
            let a = analyse(&loco, &CONTACT_V2).unwrap();
            let fixed = FootThresholds::adapted(&CONTACT_V1, 0.0);
            for t in &a.thresholds {
                assert_eq!((t.height_on, t.height_off, t.speed_on, t.speed_off), (fixed.height_on, fixed.height_off, fixed.speed_on, fixed.speed_off), "{t:?}");
            }
        }
    }

    #[test]
    fn contact_v2_finds_the_shuffles_of_a_turn_on_the_spot() {
        // Four small sliding steps (0.12 L, lifted 0.01 L, 0.4 s each) turning the body 50° each.
        let mut events = Vec::new();
        let mut t = 60;
        for side in [0, 1, 0, 1] {
            events.push((side, t, t + 24, 0.12, 50.0));
            t += 30;
        }
        let loco = synthetic_lift(t + 90, &events, 0.01);
        assert_eq!(primitives(&labels_with(&loco, &CONTACT_V1)), ["none"]);
        let segs = labels_with(&loco, &CONTACT_V2);
        let a = label(&loco, &CONTACT_V2).unwrap();
        let lands: Vec<(usize, usize)> = a.steps.iter().map(|s| (s.side, s.end)).collect();
        assert_eq!(lands.len(), 4, "{segs:?}");
        for (&(side, end), e) in lands.iter().zip(&events) {
            assert!(side == e.0 && near(end, e.2), "{lands:?} vs {events:?}");
        }
        // 200° without travelling: one turn between the weight shift and the settling.
        assert_eq!(primitives(&segs), ["none", "turn", "none"], "{segs:?}");
    }

    #[test]
    fn contact_v2_does_not_make_steps_of_jitter_or_a_weight_shift() {
        // Standing 5 s with ±0.004 L of jitter on every foot point, and one foot sliding 0.03 L
        // over half a second (a weight shift, not a step).
        let mut loco = synthetic_lift(300, &[(0, 120, 150, 0.03, 0.0)], 0.005);
        jitter(&mut loco, 0.004);
        assert_eq!(primitives(&labels_with(&loco, &CONTACT_V2)), ["none"]);
        // Without the shortest excursion the lowered thresholds would see a step there.
        let no_guard = ContactParams { min_excursion: 0.0, ..CONTACT_V2 };
        assert_ne!(primitives(&labels_with(&loco, &no_guard)), ["none"]);
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        let mut loco = synthetic(50, &[]);
        loco.leg_length = 0.0;
        assert!(analyse(&loco, &ContactParams::default()).is_err());
        let mut loco = synthetic(50, &[]);
        loco.feet[0][0].pop();
        assert!(analyse(&loco, &ContactParams::default()).is_err());
        assert!(analyse(&synthetic(1, &[]), &ContactParams::default()).is_err());
    }
}
