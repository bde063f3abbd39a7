//! BVH writer: a skeleton and a frame range of its motion back to BVH text.
//!
//! Motion-graph export cuts clips (`[start, end)`) out of takes and writes each as a BVH file for
//! DFKI Morphable Graphs' model builder. The written text is the exact inverse of
//! [`crate::decode::bvh`]: decoding it gives back the same hierarchy and, frame by frame, the same
//! local transforms (up to the printed precision). A take with scales (glTF) comes back with the
//! scales baked into its translations and OFFSETs instead: the same world joint positions.
//!
//! What is written:
//! - **Hierarchy**: every joint with its name, OFFSET (`joint.offset`, scaled where the take has
//!   scales, see below; shortest round-trip digits) and channels. Several roots become several
//!   `ROOT` blocks, as the decoder reads them. Joints are written depth-first, children in skeleton order; a skeleton already in that order
//!   (every decoded BVH) keeps its order; others (a glTF skin in its own parents-first order) may
//!   come back reordered, with the same names and parents.
//! - **End Sites**: a joint with `end_site` writes it; a leaf without one gets `End Site { OFFSET 0
//!   0 0 }`, since most BVH readers require one.
//! - **Channels** ([`channels_for`]): a *BVH source* (any joint has channels) keeps every joint's
//!   channel list as it is, `CHANNELS 0` included. A *glTF source* (no joint has channels) gets a
//!   stated plan: roots `Xposition Yposition Zposition` then [`GLTF_ROTATION_ORDER`]; other joints
//!   [`GLTF_ROTATION_ORDER`], with the three position channels first when their (scaled)
//!   translation departs from their (scaled) OFFSET anywhere in the take (by more than 1e-5 of the
//!   skeleton's size). The plan looks at the whole take, not the clip, so every clip of a take has one hierarchy.
//! - **Values**: a position channel writes the local translation's component (scaled, see
//!   below), shortest round-trip digits of the f32 (exponent form below 1e-4), so the decoder
//!   reads back the same f32. Rotation channels write Euler angles in degrees (6 decimals,
//!   trailing zeros dropped) decomposed from the local rotation in the joint's own channel order. The decoder composes `R(c1) · R(c2) · R(c3)` (intrinsic
//!   rotations), which is glam's intrinsic [`EulerRot`] of the same letters: channels `Zrotation
//!   Xrotation Yrotation` are `EulerRot::ZXY`, and `to_euler` returns the angles in channel order.
//! - **Scales** (`Motion::scales`, glTF only): BVH has no scale channels, so scales are baked into
//!   the translations. A joint's own scale acts only on its descendants: the local translation of
//!   joint `j` in frame `f` is written times `S_j(f)`, the product of its ancestors' scales in that
//!   frame (parent, grandparent, … root), and its OFFSET (and an End Site's, which also takes the
//!   joint's own scale) times that product at the take's frame 0. For uniform scales this is
//!   exact: world positions of the decoded file are the take's (up to f32 rounding), and world
//!   rotations are unchanged, so rotations are written as they are. The effective (scaled)
//!   translations and OFFSETs are what the glTF plan compares, so a joint whose ancestors' scale
//!   changes over the take gets position channels even where its own translation is constant.
//!   A non-uniform scale cannot be held by BVH at all (it shears rotated children): the mean of
//!   its three components stands in for it, so positions below such a joint are approximate and
//!   nothing fails.
//! - **Frame Time** is `1 / fps` with shortest round-trip digits, `Frames:` the clip's length.
//!
//! Odd channel lists: rotation channels are taken in order, ignoring position channels between
//! them (as the decoder does). Adjacent repeats of one axis (`Zrotation Zrotation`) commute, so the
//! whole angle goes to the first and the rest write 0. The first three remaining axes are a full
//! Euler sequence (`ZXY` or `ZXZ`), exact for any rotation; later rotation channels write 0. With
//! only one or two axes left, only rotations of that form can be written exactly: others get the
//! closest angles of that form, and a joint with no rotation channel loses its rotation (its
//! channels are kept, nothing fails). Likewise a translation component without a position channel
//! is the OFFSET's in the written file.

use std::fmt::Write as _;
use std::ops::Range;

use glam::{DQuat, EulerRot, Quat, Vec3};

use crate::motion::{Channel, Motion, Skeleton};

/// Rotation channel order written for joints that have no BVH channels (glTF sources): Z, X, Y, the order of CMU files.
pub const GLTF_ROTATION_ORDER: [Channel; 3] = [Channel::Zrotation, Channel::Xrotation, Channel::Yrotation];

/// Position channels in axis order.
const POSITION_CHANNELS: [Channel; 3] = [Channel::Xposition, Channel::Yposition, Channel::Zposition];

/// A glTF joint's (scaled) translation "changes" when it departs from its written OFFSET by more
/// than this fraction of the skeleton's size (its longest root-to-joint chain of written offsets).
const MOVING_TOLERANCE: f64 = 1e-5;

/// Decimal places of written angles (degrees): 1e-6° is far below the f32 precision of the
/// decoded quaternions (about 1e-5° for large angles).
const ANGLE_DECIMALS: usize = 6;

/// Why a clip could not be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BvhWriteError {
    /// The skeleton has no joints: BVH needs at least one ROOT.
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
    /// The range holds no frame (`start >= end`).
    #[error("frame range {start}..{end} is empty")]
    EmptyRange {
        /// First frame asked for.
        start: usize,
        /// One past the last frame asked for.
        end: usize,
    },
    /// The range runs past the motion's last frame.
    #[error("frame range {start}..{end} runs past the motion's {frames} frames")]
    RangeOutOfBounds {
        /// First frame asked for.
        start: usize,
        /// One past the last frame asked for.
        end: usize,
        /// Frames in the motion.
        frames: usize,
    },
    /// The motion's frame rate is not a positive finite number (BVH needs a Frame Time).
    #[error("frame rate {fps} is not a positive finite number")]
    BadFrameRate {
        /// `Motion::fps`.
        fps: f64,
    },
    /// The motion holds fewer rotations than translations (its arrays disagree).
    #[error("the motion holds {rotations} rotations for {translations} translations")]
    MotionSizeMismatch {
        /// Length of `Motion::translations`.
        translations: usize,
        /// Length of `Motion::rotations`.
        rotations: usize,
    },
    /// The motion holds scales, but fewer than translations (its arrays disagree).
    #[error("the motion holds {scales} scales for {translations} translations")]
    ScaleSizeMismatch {
        /// Length of `Motion::translations`.
        translations: usize,
        /// Length of `Motion::scales` (not empty).
        scales: usize,
    },
    /// A joint's parent does not come before it, so the hierarchy is not a tree in file order.
    #[error("joint {joint} has parent {parent}, which does not come before it")]
    BadParent {
        /// Index of the joint.
        joint: usize,
        /// Its parent index.
        parent: usize,
    },
    /// A joint name BVH cannot hold: empty, with a line break, brace or NUL, or with whitespace
    /// at either end (the decoder would read a different name).
    #[error("joint {joint} has a name BVH cannot hold: {name:?}")]
    BadJointName {
        /// Index of the joint.
        joint: usize,
        /// The name.
        name: String,
    },
    /// An offset or motion value (a scale included) is NaN, infinite, or too large for the
    /// decoder's f32 (also once scaled by the ancestors' scales), or a rotation has zero length.
    #[error("joint {joint} has a value that is not finite{}", frame.map(|f| format!(" in frame {f}")).unwrap_or_default())]
    NonFinite {
        /// Index of the joint.
        joint: usize,
        /// The frame, or `None` for an OFFSET or End Site.
        frame: Option<usize>,
    },
}

/// Where one written value comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Value {
    /// Component `axis` of the local translation, scaled by the ancestors' scales.
    Position(usize),
    /// Angle `k` of the joint's decomposition, in degrees.
    Angle(usize),
    /// A constant 0 (a redundant rotation channel).
    Zero,
}

/// How a joint's local rotation becomes angles.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Decomposition {
    /// No rotation channel: the rotation is not written.
    None,
    /// One axis: the closest rotation about it.
    One(usize),
    /// Two different axes, in order: the closest `R(a) · R(b)`.
    Two(usize, usize),
    /// A full Euler sequence, intrinsic, angles in channel order.
    Three(EulerRot),
}

/// What the writer does for one joint, fixed once per clip.
#[derive(Debug, Clone, PartialEq)]
struct JointPlan {
    channels: Vec<Channel>,
    values: Vec<Value>,
    decomposition: Decomposition,
}

impl JointPlan {
    fn new(channels: Vec<Channel>) -> JointPlan {
        let mut values = Vec::with_capacity(channels.len());
        let mut kept: [usize; 3] = [0; 3];
        let mut n = 0usize;
        for c in &channels {
            if c.is_position() {
                values.push(Value::Position(c.axis()));
            } else if n == 3 || (n > 0 && kept[n - 1] == c.axis()) {
                values.push(Value::Zero);
            } else {
                kept[n] = c.axis();
                values.push(Value::Angle(n));
                n += 1;
            }
        }
        let decomposition = match n {
            0 => Decomposition::None,
            1 => Decomposition::One(kept[0]),
            2 => Decomposition::Two(kept[0], kept[1]),
            _ => Decomposition::Three(euler_rot(kept[0], kept[1], kept[2])),
        };
        JointPlan { channels, values, decomposition }
    }
}

/// glam's intrinsic Euler sequence for axes `a`, `b`, `c` (0 = x), with `a != b` and `b != c`.
fn euler_rot(a: usize, b: usize, c: usize) -> EulerRot {
    let repeated = a == c;
    match (a, b, repeated) {
        (0, 1, false) => EulerRot::XYZ,
        (0, 2, false) => EulerRot::XZY,
        (1, 0, false) => EulerRot::YXZ,
        (1, 2, false) => EulerRot::YZX,
        (2, 0, false) => EulerRot::ZXY,
        (2, 1, false) => EulerRot::ZYX,
        (0, 1, true) => EulerRot::XYX,
        (0, 2, true) => EulerRot::XZX,
        (1, 0, true) => EulerRot::YXY,
        (1, 2, true) => EulerRot::YZY,
        (2, 0, true) => EulerRot::ZXZ,
        _ => EulerRot::ZYZ,
    }
}

/// Component `axis` of a quaternion's vector part.
fn component(q: DQuat, axis: usize) -> f64 {
    match axis {
        0 => q.x,
        1 => q.y,
        _ => q.z,
    }
}

/// An angle in radians brought into (-π, π].
fn wrap(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > PI {
        a - TAU
    } else if a <= -PI {
        a + TAU
    } else {
        a
    }
}

/// `2 · atan2` of the sign-aligned sum of two parallel (or nearly parallel) 2-vectors.
fn half_angle_pair(u: (f64, f64), v: (f64, f64)) -> f64 {
    let (x, y) = if u.0 * v.0 + u.1 * v.1 >= 0.0 { (u.0 + v.0, u.1 + v.1) } else { (u.0 - v.0, u.1 - v.1) };
    wrap(2.0 * x.atan2(y))
}

/// Angles in radians, in channel order, of a unit quaternion.
fn decompose(q: DQuat, decomposition: Decomposition) -> [f64; 3] {
    match decomposition {
        Decomposition::None => [0.0; 3],
        Decomposition::One(a) => [wrap(2.0 * component(q, a).atan2(q.w)), 0.0, 0.0],
        Decomposition::Two(a, b) => {
            // R_a(α) R_b(β) = (ca + sa e_a)(cb + sb e_b): w = ca cb, q_a = sa cb, q_b = ca sb,
            // q_c = σ sa sb, with e_a e_b = σ e_c. Each half angle appears in two parallel pairs;
            // their sign-aligned sum stays defined when one of them vanishes.
            let c = 3 - a - b;
            let sigma = if b == (a + 1) % 3 { 1.0 } else { -1.0 };
            let (qa, qb, qc) = (component(q, a), component(q, b), sigma * component(q, c));
            let alpha = half_angle_pair((qa, q.w), (qc, qb));
            let beta = half_angle_pair((qb, q.w), (qc, qa));
            [alpha, beta, 0.0]
        }
        Decomposition::Three(order) => {
            let (x, y, z) = q.to_euler(order);
            [x, y, z]
        }
    }
}

/// Writes `v` with shortest round-trip digits (of its own type, so an f32 reads back as the
/// same f32), `-0` as `0`; tiny and huge magnitudes in exponent form (`5.1072e-6`), which is
/// never longer there and which the decoder reads.
fn write_number<T: Copy + Into<f64> + std::fmt::Display + std::fmt::LowerExp>(out: &mut String, v: T) {
    let a = v.into().abs();
    if a == 0.0 {
        out.push('0');
    } else if !(1e-4..1e16).contains(&a) {
        let _ = write!(out, "{v:e}");
    } else {
        let _ = write!(out, "{v}");
    }
}

/// Writes an angle in degrees with [`ANGLE_DECIMALS`] places, trailing zeros dropped.
fn write_angle(out: &mut String, degrees: f64) {
    let start = out.len();
    let _ = write!(out, "{degrees:.ANGLE_DECIMALS$}");
    if out[start..].contains('.') {
        let trimmed = out.trim_end_matches('0').trim_end_matches('.').len();
        out.truncate(trimmed);
    }
    if &out[start..] == "-0" {
        out.truncate(start);
        out.push('0');
    }
}

fn write_indent(out: &mut String, depth: usize) {
    for _ in 0..depth {
        out.push('\t');
    }
}

/// True when the decoder reads `v` back as a finite f32.
fn writable(v: f64) -> bool {
    v.is_finite() && (v as f32).is_finite()
}

/// True for the names the decoder reads back unchanged.
fn writable_name(name: &str) -> bool {
    let space = |c: char| matches!(c, ' ' | '\t' | '\n' | '\r' | '\u{0b}' | '\u{0c}');
    !name.is_empty() && !name.starts_with(space) && !name.ends_with(space) && !name.contains(['\n', '\r', '{', '}', '\0'])
}

/// True when no joint has channels: a glTF source, which gets the stated channel plan.
fn is_gltf_source(skeleton: &Skeleton) -> bool {
    skeleton.joints.iter().all(|j| j.channels.is_empty())
}

/// The uniform scale that joint `joint`'s own scale in `frame` passes on to its descendants: the
/// mean of its three components (exact for a uniform scale, a stand-in for a non-uniform one);
/// 1 without scales or where the motion has no such value.
fn uniform_scale(motion: &Motion, frame: usize, joint: usize) -> f64 {
    if joint >= motion.joint_count {
        return 1.0;
    }
    match frame.checked_mul(motion.joint_count).and_then(|i| i.checked_add(joint)).and_then(|i| motion.scales.get(i)) {
        Some(s) => (f64::from(s.x) + f64::from(s.y) + f64::from(s.z)) / 3.0,
        None => 1.0,
    }
}

/// The product of the uniform scales of `joint`'s ancestors in `frame` (nearest first), which
/// scales its local translation into its root's frame; exactly 1 without scales. A parent index
/// that does not come before its child ends the chain, as in [`moving_tolerance`].
fn ancestor_scale(skeleton: &Skeleton, motion: &Motion, joint: usize, frame: usize) -> f64 {
    if motion.scales.is_empty() {
        return 1.0;
    }
    let mut scale = 1.0;
    let mut j = joint;
    while let Some(p) = skeleton.joints.get(j).and_then(|x| x.parent).filter(|&p| p < j) {
        scale *= uniform_scale(motion, frame, p);
        j = p;
    }
    scale
}

/// A local translation times an accumulated scale, in f64 (exact when the scale is 1).
fn scaled(t: Vec3, scale: f64) -> [f64; 3] {
    [scale * f64::from(t.x), scale * f64::from(t.y), scale * f64::from(t.z)]
}

/// The OFFSET written for every joint: its own, times its ancestors' scale at the take's frame 0.
fn written_offsets(skeleton: &Skeleton, motion: &Motion) -> Vec<[f64; 3]> {
    (0..skeleton.len()).filter_map(|j| offset_for(skeleton, motion, j)).collect()
}

/// The End Site OFFSET written below `joint`: its own, times the joint's and its ancestors' scale
/// at the take's frame 0.
fn written_end_site(skeleton: &Skeleton, motion: &Motion, joint: usize, end_site: [f64; 3]) -> [f64; 3] {
    if motion.scales.is_empty() {
        return end_site;
    }
    let scale = ancestor_scale(skeleton, motion, joint, 0) * uniform_scale(motion, 0, joint);
    end_site.map(|v| v * scale)
}

/// The absolute tolerance for "translation changes": [`MOVING_TOLERANCE`] of the longest
/// root-to-joint chain of (non-root, written) offsets.
fn moving_tolerance(skeleton: &Skeleton, offsets: &[[f64; 3]]) -> f64 {
    let mut chain = vec![0.0f64; skeleton.len()];
    let mut size = 0.0f64;
    for (i, (j, o)) in skeleton.joints.iter().zip(offsets).enumerate() {
        if let Some(p) = j.parent.filter(|&p| p < i) {
            chain[i] = chain[p] + (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
            size = size.max(chain[i]);
        }
    }
    if size.is_finite() && size > 0.0 {
        size * MOVING_TOLERANCE
    } else {
        MOVING_TOLERANCE
    }
}

fn departs(t: [f64; 3], offset: [f64; 3], tolerance: f64) -> bool {
    // NaN departs too, so a broken value gets channels (and then an error) instead of vanishing.
    (0..3).any(|k| matches!((t[k] - offset[k]).abs().partial_cmp(&tolerance), Some(std::cmp::Ordering::Greater) | None))
}

/// The glTF plan for one joint.
fn gltf_channels(root: bool, moving: bool) -> Vec<Channel> {
    let mut channels = Vec::with_capacity(6);
    if root || moving {
        channels.extend_from_slice(&POSITION_CHANNELS);
    }
    channels.extend_from_slice(&GLTF_ROTATION_ORDER);
    channels
}

/// The channels a joint gets in the written file (its own BVH channels, or the glTF plan).
///
/// A skeleton where any joint has channels is a BVH source: every joint keeps its list, empty
/// ones included. Otherwise (glTF) a root gets `Xposition Yposition Zposition` and
/// [`GLTF_ROTATION_ORDER`]; another joint gets [`GLTF_ROTATION_ORDER`], preceded by the position
/// channels when its effective translation (scaled by its ancestors' scales, see the module
/// documentation) departs from its written OFFSET ([`offset_for`]) in any frame of `motion` (by
/// more than 1e-5 of the skeleton's longest chain of written offsets). An index past the skeleton
/// gets no channels. This is exactly the list [`write_bvh`] writes for the joint.
pub fn channels_for(skeleton: &Skeleton, motion: &Motion, joint: usize) -> Vec<Channel> {
    let Some(j) = skeleton.joints.get(joint) else { return Vec::new() };
    if !is_gltf_source(skeleton) {
        return j.channels.clone();
    }
    if j.parent.is_none() {
        return gltf_channels(true, false);
    }
    let offsets = written_offsets(skeleton, motion);
    let tolerance = moving_tolerance(skeleton, &offsets);
    let n = motion.joint_count;
    let moving = joint < n
        && (0..motion.frame_count()).any(|f| {
            let t = scaled(motion.translations[f * n + joint], ancestor_scale(skeleton, motion, joint, f));
            departs(t, offsets[joint], tolerance)
        });
    gltf_channels(false, moving)
}

/// The OFFSET a joint gets in the written file: `joint.offset`, times the product of its
/// ancestors' scales at the take's frame 0 where the take has scales (see the module
/// documentation); `None` for an index past the skeleton. A description of the written skeleton
/// (with [`channels_for`]) takes its offsets from here.
pub fn offset_for(skeleton: &Skeleton, motion: &Motion, joint: usize) -> Option<[f64; 3]> {
    let j = skeleton.joints.get(joint)?;
    let scale = ancestor_scale(skeleton, motion, joint, 0);
    Some(j.offset.map(|v| v * scale))
}

/// Channel plans for every joint, scanning the take once (frame-major) for a glTF source.
fn plans(skeleton: &Skeleton, motion: &Motion, offsets: &[[f64; 3]]) -> Vec<JointPlan> {
    if !is_gltf_source(skeleton) {
        return skeleton.joints.iter().map(|j| JointPlan::new(j.channels.clone())).collect();
    }
    let n = skeleton.len();
    let tolerance = moving_tolerance(skeleton, offsets);
    let mut moving = vec![false; n];
    if motion.joint_count == n && n > 0 {
        for (f, frame) in motion.translations.chunks_exact(n).enumerate() {
            for (j, (t, offset)) in frame.iter().zip(offsets).enumerate() {
                if !moving[j] && skeleton.joints[j].parent.is_some() {
                    moving[j] = departs(scaled(*t, ancestor_scale(skeleton, motion, j, f)), *offset, tolerance);
                }
            }
        }
    }
    skeleton.joints.iter().zip(moving).map(|(j, m)| JointPlan::new(gltf_channels(j.parent.is_none(), m))).collect()
}

/// Checks everything that can make a clip unwritable before any text is built.
fn validate(skeleton: &Skeleton, motion: &Motion, range: &Range<usize>, offsets: &[[f64; 3]]) -> Result<(), BvhWriteError> {
    if skeleton.is_empty() {
        return Err(BvhWriteError::EmptySkeleton);
    }
    if motion.joint_count != skeleton.len() {
        return Err(BvhWriteError::JointCountMismatch { skeleton: skeleton.len(), motion: motion.joint_count });
    }
    if range.start >= range.end {
        return Err(BvhWriteError::EmptyRange { start: range.start, end: range.end });
    }
    let frames = motion.frame_count();
    if range.end > frames {
        return Err(BvhWriteError::RangeOutOfBounds { start: range.start, end: range.end, frames });
    }
    if !(motion.fps.is_finite() && motion.fps > 0.0 && writable(1.0 / motion.fps) && 1.0 / motion.fps > 0.0) {
        return Err(BvhWriteError::BadFrameRate { fps: motion.fps });
    }
    if motion.rotations.len() < frames * motion.joint_count {
        return Err(BvhWriteError::MotionSizeMismatch { translations: motion.translations.len(), rotations: motion.rotations.len() });
    }
    if !motion.scales.is_empty() {
        if motion.scales.len() < frames * motion.joint_count {
            return Err(BvhWriteError::ScaleSizeMismatch { translations: motion.translations.len(), scales: motion.scales.len() });
        }
        for frame in range.clone() {
            let n = motion.joint_count;
            if let Some(joint) = motion.scales[frame * n..(frame + 1) * n].iter().position(|s| !s.is_finite()) {
                return Err(BvhWriteError::NonFinite { joint, frame: Some(frame) });
            }
        }
    }
    for (i, j) in skeleton.joints.iter().enumerate() {
        if let Some(p) = j.parent.filter(|&p| p >= i) {
            return Err(BvhWriteError::BadParent { joint: i, parent: p });
        }
        if !writable_name(&j.name) {
            return Err(BvhWriteError::BadJointName { joint: i, name: j.name.clone() });
        }
        let offset = offsets.get(i).copied().unwrap_or(j.offset);
        let end_site = j.end_site.map(|e| written_end_site(skeleton, motion, i, e));
        if !offset.iter().chain(end_site.iter().flatten()).all(|&v| writable(v)) {
            return Err(BvhWriteError::NonFinite { joint: i, frame: None });
        }
    }
    Ok(())
}

/// Writes the HIERARCHY section depth-first and returns the joints in written order.
fn write_hierarchy(out: &mut String, skeleton: &Skeleton, motion: &Motion, plans: &[JointPlan], offsets: &[[f64; 3]]) -> Vec<usize> {
    let n = skeleton.len();
    // Children as linked lists, built backwards so that each list is in skeleton order.
    let mut first_child: Vec<Option<usize>> = vec![None; n];
    let mut next_sibling: Vec<Option<usize>> = vec![None; n];
    for (i, j) in skeleton.joints.iter().enumerate().rev() {
        if let Some(p) = j.parent {
            next_sibling[i] = first_child[p];
            first_child[p] = Some(i);
        }
    }
    let mut order = Vec::with_capacity(n);
    let mut stack: Vec<(usize, Option<usize>)> = Vec::new();
    out.push_str("HIERARCHY\n");
    for root in (0..n).filter(|&i| skeleton.joints[i].parent.is_none()) {
        open_joint(out, skeleton, plans, offsets, root, 0, &mut order);
        stack.push((root, first_child[root]));
        while let Some(top) = stack.last_mut() {
            let joint = top.0;
            match top.1 {
                Some(child) => {
                    top.1 = next_sibling[child];
                    open_joint(out, skeleton, plans, offsets, child, stack.len(), &mut order);
                    stack.push((child, first_child[child]));
                }
                None => {
                    stack.pop();
                    let depth = stack.len();
                    let end_site = match skeleton.joints[joint].end_site {
                        Some(e) => Some(written_end_site(skeleton, motion, joint, e)),
                        None if first_child[joint].is_none() => Some([0.0; 3]),
                        None => None,
                    };
                    if let Some(e) = end_site {
                        write_indent(out, depth + 1);
                        out.push_str("End Site\n");
                        write_indent(out, depth + 1);
                        out.push_str("{\n");
                        write_offset(out, e, depth + 2);
                        write_indent(out, depth + 1);
                        out.push_str("}\n");
                    }
                    write_indent(out, depth);
                    out.push_str("}\n");
                }
            }
        }
    }
    order
}

fn write_offset(out: &mut String, offset: [f64; 3], depth: usize) {
    write_indent(out, depth);
    out.push_str("OFFSET");
    for v in offset {
        out.push(' ');
        write_number(out, v);
    }
    out.push('\n');
}

fn open_joint(
    out: &mut String,
    skeleton: &Skeleton,
    plans: &[JointPlan],
    offsets: &[[f64; 3]],
    joint: usize,
    depth: usize,
    order: &mut Vec<usize>,
) {
    let j = &skeleton.joints[joint];
    order.push(joint);
    write_indent(out, depth);
    out.push_str(if j.parent.is_none() { "ROOT " } else { "JOINT " });
    out.push_str(&j.name);
    out.push('\n');
    write_indent(out, depth);
    out.push_str("{\n");
    write_offset(out, offsets[joint], depth + 1);
    let channels = &plans[joint].channels;
    write_indent(out, depth + 1);
    let _ = write!(out, "CHANNELS {}", channels.len());
    for c in channels {
        out.push(' ');
        out.push_str(c.name());
    }
    out.push('\n');
}

/// Writes frames `range` of `motion` as BVH text with `skeleton`'s hierarchy.
///
/// See the module documentation for the channels, the angle decomposition, the joint order and
/// what cannot be kept (non-uniform scales; rotations or translations that a joint's channels
/// cannot hold). Scales are baked into the translations and OFFSETs (exact for uniform scales, the
/// mean of the three components for non-uniform ones). Everything is checked before writing; no
/// input panics.
pub fn write_bvh(skeleton: &Skeleton, motion: &Motion, range: Range<usize>) -> Result<String, BvhWriteError> {
    let offsets = written_offsets(skeleton, motion);
    validate(skeleton, motion, &range, &offsets)?;
    let plans = plans(skeleton, motion, &offsets);
    let frames = range.end - range.start;
    let values_per_frame: usize = plans.iter().map(|p| p.channels.len()).sum();
    let mut out = String::with_capacity(skeleton.len() * 96 + frames * (values_per_frame * 11 + 1) + 64);
    let order = write_hierarchy(&mut out, skeleton, motion, &plans, &offsets);
    out.push_str("MOTION\n");
    let _ = writeln!(out, "Frames: {frames}");
    out.push_str("Frame Time: ");
    write_number(&mut out, 1.0 / motion.fps);
    out.push('\n');
    let n = motion.joint_count;
    for frame in range {
        let base = frame * n;
        let mut first = true;
        for &joint in &order {
            let plan = &plans[joint];
            if plan.values.is_empty() {
                continue;
            }
            let t = motion.translations[base + joint];
            let q: Quat = motion.rotations[base + joint];
            if !t.is_finite() {
                return Err(BvhWriteError::NonFinite { joint, frame: Some(frame) });
            }
            // The effective translation, only where a position channel writes it.
            let t = if plan.values.iter().any(|v| matches!(v, Value::Position(_))) {
                let e = scaled(t, ancestor_scale(skeleton, motion, joint, frame));
                if !e.iter().all(|&v| writable(v)) {
                    return Err(BvhWriteError::NonFinite { joint, frame: Some(frame) });
                }
                Vec3::new(e[0] as f32, e[1] as f32, e[2] as f32)
            } else {
                t
            };
            let angles = if plan.decomposition == Decomposition::None {
                [0.0; 3]
            } else {
                let q = DQuat::from_xyzw(q.x as f64, q.y as f64, q.z as f64, q.w as f64);
                let len = q.length();
                if !(len.is_finite() && len > 0.0) {
                    return Err(BvhWriteError::NonFinite { joint, frame: Some(frame) });
                }
                decompose(q / len, plan.decomposition)
            };
            for value in &plan.values {
                if !first {
                    out.push(' ');
                }
                first = false;
                match *value {
                    Value::Position(axis) => write_number(&mut out, t[axis]),
                    Value::Angle(k) => write_angle(&mut out, angles[k].to_degrees()),
                    Value::Zero => out.push('0'),
                }
            }
        }
        out.push('\n');
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decode::bvh;
    use crate::kinematics::world_positions;
    use crate::limits::Limits;
    use crate::motion::Joint;

    use Channel::*;

    /// The decoder's composition, in f64: `R(c1) · R(c2) · ...` over the rotation channels.
    fn compose(channels: &[Channel], degrees: &[f64]) -> DQuat {
        let mut q = DQuat::IDENTITY;
        for (c, d) in channels.iter().zip(degrees) {
            let r = d.to_radians();
            q *= match c {
                Xrotation => DQuat::from_rotation_x(r),
                Yrotation => DQuat::from_rotation_y(r),
                Zrotation => DQuat::from_rotation_z(r),
                _ => DQuat::IDENTITY,
            };
        }
        q
    }

    /// Angles (degrees) that the writer puts on each channel of `channels` for rotation `q`.
    fn written(channels: &[Channel], q: DQuat) -> Vec<f64> {
        let plan = JointPlan::new(channels.to_vec());
        let angles = decompose(q.normalize(), plan.decomposition);
        plan.values
            .iter()
            .map(|v| match v {
                Value::Angle(k) => angles[*k].to_degrees(),
                _ => 0.0,
            })
            .collect()
    }

    fn same_rotation(a: DQuat, b: DQuat) -> f64 {
        1.0 - a.dot(b).abs()
    }

    /// Deterministic pseudo-random numbers in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn angle(&mut self, half_range: f64) -> f64 {
            (self.next() * 2.0 - 1.0) * half_range
        }
    }

    const PERMUTATIONS: [[Channel; 3]; 6] = [
        [Xrotation, Yrotation, Zrotation],
        [Xrotation, Zrotation, Yrotation],
        [Yrotation, Xrotation, Zrotation],
        [Yrotation, Zrotation, Xrotation],
        [Zrotation, Xrotation, Yrotation],
        [Zrotation, Yrotation, Xrotation],
    ];

    #[test]
    fn euler_orders_map_to_intrinsic_glam_orders() {
        let expected = [EulerRot::XYZ, EulerRot::XZY, EulerRot::YXZ, EulerRot::YZX, EulerRot::ZXY, EulerRot::ZYX];
        for (channels, want) in PERMUTATIONS.iter().zip(expected) {
            assert_eq!(JointPlan::new(channels.to_vec()).decomposition, Decomposition::Three(want));
            // glam's from_euler with these orders is the decoder's composition, angles in channel order.
            let (a, b, c) = (0.3, -0.7, 1.1);
            let glam_q = DQuat::from_euler(want, a, b, c);
            let ours = compose(channels, &[a.to_degrees(), b.to_degrees(), c.to_degrees()]);
            assert!(same_rotation(glam_q, ours) < 1e-14, "{channels:?}");
        }
    }

    #[test]
    fn all_six_permutations_recover_their_angles() {
        let mut rng = Lcg(7);
        for channels in PERMUTATIONS {
            for _ in 0..2000 {
                // The middle angle within ±90°: the principal range, where angles are unique.
                let want = [rng.angle(179.0), rng.angle(89.0), rng.angle(179.0)];
                let q = compose(&channels, &want);
                let got = written(&channels, q);
                for k in 0..3 {
                    assert!((got[k] - want[k]).abs() < 1e-8, "{channels:?}: {got:?} != {want:?}");
                }
            }
            // Any rotation, gimbal lock included, comes back as the same rotation.
            for middle in [90.0, -90.0, 89.9999, 0.0, 180.0] {
                let q = compose(&channels, &[rng.angle(180.0), middle, rng.angle(180.0)]);
                let got = written(&channels, q);
                assert!(same_rotation(compose(&channels, &got), q) < 1e-12, "{channels:?} at {middle}");
            }
            for _ in 0..500 {
                let q = compose(&channels, &[rng.angle(360.0), rng.angle(360.0), rng.angle(360.0)]);
                let got = written(&channels, q);
                assert!(got.iter().all(|a| a.abs() <= 180.0));
                assert!(same_rotation(compose(&channels, &got), q) < 1e-12, "{channels:?}");
            }
        }
    }

    #[test]
    fn repeated_axis_sequences_round_trip() {
        let mut rng = Lcg(11);
        for channels in [
            [Zrotation, Xrotation, Zrotation],
            [Xrotation, Yrotation, Xrotation],
            [Yrotation, Zrotation, Yrotation],
            [Zrotation, Yrotation, Zrotation],
        ] {
            for _ in 0..500 {
                let q = compose(&channels, &[rng.angle(180.0), rng.angle(180.0), rng.angle(180.0)]);
                let got = written(&channels, q);
                assert!(same_rotation(compose(&channels, &got), q) < 1e-12, "{channels:?}");
            }
        }
    }

    #[test]
    fn odd_channel_lists_round_trip_what_they_can_hold() {
        let mut rng = Lcg(3);
        // Lists whose rotations the channels can hold exactly.
        let lists: Vec<Vec<Channel>> = vec![
            vec![Yrotation],
            vec![Xrotation, Yrotation],
            vec![Zrotation, Xrotation],
            vec![Yrotation, Xrotation],
            vec![Zrotation, Zrotation],
            vec![Zrotation, Zrotation, Xrotation],
            vec![Xrotation, Xposition, Yrotation, Yposition, Zrotation, Zposition],
            vec![Zrotation, Xrotation, Yrotation, Zrotation],
            vec![Xrotation, Xrotation, Yrotation, Yrotation, Zrotation, Zrotation],
        ];
        for channels in &lists {
            for _ in 0..500 {
                let degrees: Vec<f64> = channels.iter().map(|_| rng.angle(180.0)).collect();
                let q = compose(channels, &degrees);
                let got = written(channels, q);
                assert_eq!(got.len(), channels.len());
                assert!(same_rotation(compose(channels, &got), q) < 1e-12, "{channels:?}: {degrees:?} -> {got:?}");
            }
            // The two-axis closed form at its degenerate points.
            for special in [[0.0, 180.0], [180.0, 0.0], [180.0, 180.0], [90.0, 180.0], [-180.0, 90.0]] {
                let degrees: Vec<f64> = channels.iter().zip(special.iter().cycle()).map(|(_, d)| *d).collect();
                let q = compose(channels, &degrees);
                let got = written(channels, q);
                assert!(same_rotation(compose(channels, &got), q) < 1e-12, "{channels:?}: {degrees:?} -> {got:?}");
            }
        }
        // Redundant channels write 0.
        let q = compose(&[Zrotation, Zrotation], &[30.0, 15.0]);
        let got = written(&[Zrotation, Zrotation], q);
        assert!((got[0] - 45.0).abs() < 1e-9 && got[1] == 0.0, "{got:?}");
        // One axis cannot hold another axis's rotation: the closest (here none) is written.
        let got = written(&[Xrotation], DQuat::from_rotation_y(0.5));
        assert!(got[0].abs() < 1e-12, "{got:?}");
        // Without rotation channels nothing is decomposed.
        assert_eq!(JointPlan::new(vec![Xposition, Yposition]).decomposition, Decomposition::None);
    }

    #[test]
    fn angles_are_compact() {
        let mut s = String::new();
        for v in [12.5, -0.0000001, 0.0, -0.0, 90.0, -179.9999994, 1.23456789] {
            write_angle(&mut s, v);
            s.push(' ');
        }
        assert_eq!(s, "12.5 0 0 0 90 -179.999999 1.234568 ");
        let mut s = String::new();
        for v in [-0.0, 1.5, -5.1072e-6, 0.00012345, 1e20, 123.456] {
            write_number(&mut s, v);
            s.push(' ');
        }
        assert_eq!(s, "0 1.5 -5.1072e-6 0.00012345 1e20 123.456 ");
        let mut s = String::new();
        for v in [-0.0, -2.1649348186097164e-17, 0.0019504808587953448] {
            write_number(&mut s, v);
            s.push(' ');
        }
        assert_eq!(s, "0 -2.1649348186097164e-17 0.0019504808587953448 ");
        // The decoder reads every spelling back to the same f32.
        for v in [-5.1072e-6f32, 1e20, 3.4e38, 1e-38, 0.1, 7.0] {
            let mut s = String::new();
            write_number(&mut s, v);
            assert_eq!(s.parse::<f32>().ok(), Some(v), "{s}");
        }
    }

    fn joint(name: &str, parent: Option<usize>, offset: [f64; 3], channels: Vec<Channel>) -> Joint {
        Joint { name: name.to_string(), parent, offset, end_site: None, channels }
    }

    /// A glTF-like skeleton listed breadth-first, with a joint that moves and one that does not.
    fn gltf_like() -> (Skeleton, Motion) {
        let skeleton = Skeleton {
            joints: vec![
                joint("root", None, [0.0, 1.0, 0.0], vec![]),
                joint("left", Some(0), [0.5, 0.0, 0.0], vec![]),
                joint("right", Some(0), [-0.5, 0.0, 0.0], vec![]),
                joint("left hand", Some(1), [0.0, -0.5, 0.0], vec![]),
            ],
        };
        let mut motion = Motion { fps: 30.0, joint_count: 4, ..Motion::default() };
        for f in 0..5 {
            let a = f as f32 * 0.3;
            motion.translations.extend([
                Vec3::new(a, 1.0, 0.0),
                Vec3::new(0.5, 0.0, 0.0),
                Vec3::new(-0.5, 0.0, 0.1 * a),
                Vec3::new(0.0, -0.5, 0.0),
            ]);
            motion.rotations.extend([
                Quat::from_rotation_y(a),
                Quat::from_euler(EulerRot::XYZ, a, -a, 0.5 * a),
                Quat::from_rotation_x(-a),
                Quat::IDENTITY,
            ]);
        }
        (skeleton, motion)
    }

    #[test]
    fn gltf_plan_and_depth_first_order() {
        let (skeleton, motion) = gltf_like();
        assert_eq!(channels_for(&skeleton, &motion, 0), [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]);
        assert_eq!(channels_for(&skeleton, &motion, 1), GLTF_ROTATION_ORDER);
        assert_eq!(channels_for(&skeleton, &motion, 2), [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]);
        assert_eq!(channels_for(&skeleton, &motion, 3), GLTF_ROTATION_ORDER);
        assert!(channels_for(&skeleton, &motion, 9).is_empty());
        let all = plans(&skeleton, &motion, &written_offsets(&skeleton, &motion));
        for (j, plan) in all.iter().enumerate() {
            assert_eq!(plan.channels, channels_for(&skeleton, &motion, j));
        }

        let text = write_bvh(&skeleton, &motion, 1..4).unwrap();
        let take = bvh::decode(text.as_bytes(), &Limits::default()).unwrap();
        let names: Vec<&str> = take.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["root", "left", "left hand", "right"]);
        assert_eq!(take.motion.frame_count(), 3);
        assert!((take.motion.fps - 30.0).abs() < 1e-9);
        // Leaves get an End Site at 0.
        assert_eq!(take.skeleton.joints[2].end_site, Some([0.0; 3]));
        assert_eq!(take.skeleton.joints[1].end_site, None);
        let map = [0usize, 1, 3, 2];
        for f in 0..3 {
            for (written, &source) in map.iter().enumerate() {
                let got_t = take.motion.translations[f * 4 + written];
                let want_t = motion.translations[(f + 1) * 4 + source];
                assert!((got_t - want_t).abs().max_element() < 1e-6, "t {f} {source}");
                let got_q = take.motion.rotations[f * 4 + written];
                let want_q = motion.rotations[(f + 1) * 4 + source];
                assert!(1.0 - got_q.dot(want_q).abs() < 1e-6, "q {f} {source}");
            }
        }
    }

    #[test]
    fn bvh_source_keeps_odd_channels() {
        let skeleton = Skeleton {
            joints: vec![
                joint("Hips", None, [0.0, 0.0, 0.0], vec![Xposition, Yposition, Zposition, Yrotation]),
                joint("Static", Some(0), [0.0, 1.0, 0.0], vec![]),
                joint("Twist", Some(1), [0.0, 1.0, 0.0], vec![Zrotation, Xposition, Zrotation, Xrotation]),
            ],
        };
        let mut motion = Motion { fps: 120.0, joint_count: 3, ..Motion::default() };
        for f in 0..4 {
            let a = f as f32 * 0.2;
            motion.translations.extend([Vec3::new(a, 2.0, -a), Vec3::new(0.0, 1.0, 0.0), Vec3::new(a, 1.0, 0.0)]);
            motion.rotations.extend([Quat::from_rotation_y(a), Quat::IDENTITY, Quat::from_rotation_z(0.3 + a) * Quat::from_rotation_x(-a)]);
        }
        let text = write_bvh(&skeleton, &motion, 0..4).unwrap();
        let take = bvh::decode(text.as_bytes(), &Limits::default()).unwrap();
        let mut want = skeleton.clone();
        want.joints[2].end_site = Some([0.0; 3]);
        assert_eq!(take.skeleton, want);
        for i in 0..12 {
            assert!((take.motion.translations[i] - motion.translations[i]).abs().max_element() < 1e-6);
            assert!(1.0 - take.motion.rotations[i].dot(motion.rotations[i]).abs() < 1e-6, "{i}");
        }
        // A rotation the channels cannot hold is dropped, the channels stay.
        motion.rotations[4] = Quat::from_rotation_x(1.0);
        let take = bvh::decode(write_bvh(&skeleton, &motion, 0..4).unwrap().as_bytes(), &Limits::default()).unwrap();
        assert_eq!(take.skeleton.joints[1].channels, []);
        assert_eq!(take.motion.rotations[4], Quat::IDENTITY);
    }

    #[test]
    fn several_roots_and_end_sites() {
        let mut a = joint("A", None, [1.0, 2.0, 3.0], vec![Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation]);
        a.end_site = Some([0.0, 0.25, -1e-7]);
        let b = joint("B", None, [-1.0, 0.0, 0.0], vec![Yrotation, Xrotation, Zrotation]);
        let skeleton = Skeleton { joints: vec![a, b] };
        let motion = Motion {
            fps: 1.0 / 0.0083333,
            joint_count: 2,
            translations: vec![Vec3::new(0.1, 0.2, 0.3), Vec3::new(-1.0, 0.0, 0.0)],
            rotations: vec![Quat::from_rotation_x(0.2), Quat::from_rotation_z(-0.4)],
            scales: vec![],
        };
        let text = write_bvh(&skeleton, &motion, 0..1).unwrap();
        assert!(text.contains("Frame Time: 0.0083333\n"), "{text}");
        let take = bvh::decode(text.as_bytes(), &Limits::default()).unwrap();
        let mut want = skeleton.clone();
        want.joints[1].end_site = Some([0.0; 3]);
        assert_eq!(take.skeleton, want);
    }

    #[test]
    fn arbitrary_input_never_panics() {
        let mut rng = Lcg(99);
        let all = [Xposition, Yposition, Zposition, Xrotation, Yrotation, Zrotation];
        let odd = [0.0, -0.0, 1e-30, 1e30, f32::NAN, f32::INFINITY, 1.0, -3.5];
        let (mut written, mut scaled) = (0, 0);
        for _ in 0..4000 {
            let n = (rng.next() * 6.0) as usize;
            let bvh_source = rng.next() < 0.5;
            let joints = (0..n)
                .map(|i| {
                    let parent = if i == 0 || rng.next() < 0.2 { None } else { Some((rng.next() * (i as f64 + 1.5)) as usize) };
                    let channels = if bvh_source {
                        (0..(rng.next() * 8.0) as usize).map(|_| all[(rng.next() * 6.0) as usize]).collect()
                    } else {
                        vec![]
                    };
                    let mut j = joint(&format!("j{i}"), parent, [rng.angle(2.0), rng.angle(2.0), rng.angle(2.0)], channels);
                    j.end_site = (rng.next() < 0.3).then_some([0.0, 1.0, 0.0]);
                    j
                })
                .collect();
            let skeleton = Skeleton { joints };
            let joint_count = if rng.next() < 0.1 { n + 1 } else { n };
            let frames = (rng.next() * 4.0) as usize;
            let fps = if rng.next() < 0.1 { f64::NAN } else { 60.0 };
            let pick = |rng: &mut Lcg| if rng.next() < 0.05 { odd[(rng.next() * 8.0) as usize] } else { rng.angle(3.0) as f32 };
            let motion = Motion {
                fps,
                joint_count,
                translations: (0..frames * joint_count).map(|_| Vec3::new(pick(&mut rng), pick(&mut rng), pick(&mut rng))).collect(),
                rotations: (0..frames * joint_count)
                    .map(|_| Quat::from_xyzw(pick(&mut rng), pick(&mut rng), pick(&mut rng), pick(&mut rng)))
                    .collect(),
                scales: vec![],
            };
            let mut motion = motion;
            if !bvh_source && rng.next() < 0.5 {
                let cells = (frames * joint_count).saturating_sub((rng.next() < 0.1) as usize);
                motion.scales = (0..cells).map(|_| Vec3::new(pick(&mut rng), pick(&mut rng), pick(&mut rng))).collect();
            }
            let start = (rng.next() * 3.0) as usize;
            let end = (rng.next() * 5.0) as usize;
            for j in 0..n + 1 {
                let _ = channels_for(&skeleton, &motion, j);
            }
            if let Ok(text) = write_bvh(&skeleton, &motion, start..end) {
                let take = bvh::decode(text.as_bytes(), &Limits::default()).expect("written text decodes");
                assert_eq!(take.motion.frame_count(), end - start);
                assert_eq!(take.skeleton.len(), n);
                for j in &take.skeleton.joints {
                    let source = skeleton.find(&j.name).unwrap_or(n);
                    assert_eq!(j.channels, channels_for(&skeleton, &motion, source), "{}", j.name);
                    assert_eq!(Some(j.offset), offset_for(&skeleton, &motion, source), "{}", j.name);
                }
                written += 1;
                scaled += !motion.scales.is_empty() as usize;
            }
        }
        assert!(written > 100 && scaled > 20, "only {written} of the random inputs were writable, {scaled} with scales");
    }

    #[test]
    fn errors_instead_of_panics() {
        let (skeleton, motion) = gltf_like();
        assert_eq!(write_bvh(&Skeleton::default(), &Motion::default(), 0..1), Err(BvhWriteError::EmptySkeleton));
        #[allow(clippy::reversed_empty_ranges)]
        let reversed = 3..1;
        assert_eq!(write_bvh(&skeleton, &motion, reversed), Err(BvhWriteError::EmptyRange { start: 3, end: 1 }));
        let mut m = motion.clone();
        m.fps = 0.0;
        assert_eq!(write_bvh(&skeleton, &m, 0..1), Err(BvhWriteError::BadFrameRate { fps: 0.0 }));
        let mut m = motion.clone();
        m.rotations.pop();
        assert!(matches!(write_bvh(&skeleton, &m, 0..1), Err(BvhWriteError::MotionSizeMismatch { .. })));
        let mut m = motion.clone();
        m.rotations[6] = Quat::from_xyzw(0.0, 0.0, 0.0, 0.0);
        assert_eq!(write_bvh(&skeleton, &m, 0..2), Err(BvhWriteError::NonFinite { joint: 2, frame: Some(1) }));
        let mut m = motion.clone();
        m.translations[5].x = f32::NAN;
        assert_eq!(write_bvh(&skeleton, &m, 0..2), Err(BvhWriteError::NonFinite { joint: 1, frame: Some(1) }));
        assert!(write_bvh(&skeleton, &m, 0..1).is_ok());
        for bad in ["", " lead", "trail\t", "a{b", "two\nlines", "nul\0"] {
            let mut s = skeleton.clone();
            s.joints[3].name = bad.to_string();
            assert_eq!(write_bvh(&s, &motion, 0..1), Err(BvhWriteError::BadJointName { joint: 3, name: bad.to_string() }));
        }
        let mut s = skeleton.clone();
        s.joints[1].parent = Some(3);
        assert_eq!(write_bvh(&s, &motion, 0..1), Err(BvhWriteError::BadParent { joint: 1, parent: 3 }));
        let mut s = skeleton.clone();
        s.joints[2].offset[1] = 1e300;
        assert_eq!(write_bvh(&s, &motion, 0..1), Err(BvhWriteError::NonFinite { joint: 2, frame: None }));
    }

    /// A glTF-like skeleton, already depth-first, whose root has a uniform scale that changes
    /// every frame and whose "arm" has a constant scale of its own; every non-root translation is
    /// its offset in every frame.
    fn scaled_take() -> (Skeleton, Motion) {
        let skeleton = Skeleton {
            joints: vec![
                joint("hips", None, [0.0, 1.0, 0.0], vec![]),
                joint("spine", Some(0), [0.0, 0.5, 0.0], vec![]),
                joint("head", Some(1), [0.0, 0.3, 0.1], vec![]),
                joint("arm", Some(0), [0.4, 0.0, 0.0], vec![]),
                joint("hand", Some(3), [0.3, 0.0, -0.05], vec![]),
                joint("tip", Some(4), [0.0, 0.0, 0.0], vec![]),
            ],
        };
        let mut motion = Motion { fps: 24.0, joint_count: 6, ..Motion::default() };
        for f in 0..8 {
            let a = f as f32 * 0.2;
            motion.translations.push(Vec3::new(0.3 * a, 1.0 + 0.1 * a, -a));
            motion
                .translations
                .extend(skeleton.joints[1..].iter().map(|j| Vec3::new(j.offset[0] as f32, j.offset[1] as f32, j.offset[2] as f32)));
            motion.rotations.extend([
                Quat::from_euler(EulerRot::YXZ, a, 0.2 * a, -0.1),
                Quat::from_rotation_x(0.5 * a),
                Quat::from_rotation_z(-a),
                Quat::from_euler(EulerRot::XYZ, -a, 0.3, a),
                Quat::from_rotation_y(a),
                Quat::IDENTITY,
            ]);
            let root = 1.5 + 0.25 * f as f32;
            motion.scales.extend([Vec3::splat(root), Vec3::ONE, Vec3::ONE, Vec3::splat(2.0), Vec3::ONE, Vec3::splat(3.0)]);
        }
        (skeleton, motion)
    }

    /// Largest coordinate difference of two takes' world positions over all frames and joints.
    fn world_error(a: (&Skeleton, &Motion), b: (&Skeleton, &Motion)) -> f32 {
        let (wa, wb) = (world_positions(a.0, a.1), world_positions(b.0, b.1));
        assert_eq!(wa.xyz.len(), wb.xyz.len());
        wa.xyz.iter().zip(&wb.xyz).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
    }

    #[test]
    fn time_varying_uniform_scale_round_trips_world_positions() {
        let (skeleton, motion) = scaled_take();
        // Constant translations below a changing scale move: they get position channels. The
        // tip's zero offset stays zero however it is scaled, and the arm's own scale moves only
        // the hand (which moves anyway, being below the root).
        let six = [Xposition, Yposition, Zposition, Zrotation, Xrotation, Yrotation];
        for j in 0..5 {
            assert_eq!(channels_for(&skeleton, &motion, j), six, "{}", skeleton.joints[j].name);
        }
        assert_eq!(channels_for(&skeleton, &motion, 5), GLTF_ROTATION_ORDER);
        let offsets = written_offsets(&skeleton, &motion);
        for (j, plan) in plans(&skeleton, &motion, &offsets).iter().enumerate() {
            assert_eq!(plan.channels, channels_for(&skeleton, &motion, j));
        }

        for range in [0..8, 3..7] {
            let text = write_bvh(&skeleton, &motion, range.clone()).unwrap();
            let take = bvh::decode(text.as_bytes(), &Limits::default()).unwrap();
            let names: Vec<&str> = take.skeleton.joints.iter().map(|j| j.name.as_str()).collect();
            assert_eq!(names, ["hips", "spine", "head", "arm", "hand", "tip"]);
            for (j, (got, want)) in take.skeleton.joints.iter().zip(&skeleton.joints).enumerate() {
                assert_eq!(got.channels, channels_for(&skeleton, &motion, j), "{}", want.name);
                assert_eq!(Some(got.offset), offset_for(&skeleton, &motion, j), "{}", want.name);
            }
            // OFFSETs take the ancestors' scales at the take's frame 0 (root 1.5, arm 2).
            let want_offsets = [[0.0, 1.0, 0.0], [0.0, 0.75, 0.0], [0.0, 0.45, 0.15], [0.6, 0.0, 0.0], [0.9, 0.0, -0.15], [0.0; 3]];
            for (got, want) in take.skeleton.joints.iter().zip(want_offsets) {
                assert!((0..3).all(|k| (got.offset[k] - want[k]).abs() < 1e-12), "{}: {:?} != {want:?}", got.name, got.offset);
            }
            // Rotations are written as they are; the world positions are the source's.
            let n = motion.joint_count;
            for (f, source) in range.clone().enumerate() {
                for j in 0..n {
                    let (got, want) = (take.motion.rotations[f * n + j], motion.rotations[source * n + j]);
                    assert!(1.0 - got.dot(want).abs() < 1e-6, "q {source} {j}");
                }
            }
            let clip = Motion {
                translations: motion.translations[range.start * n..range.end * n].to_vec(),
                rotations: motion.rotations[range.start * n..range.end * n].to_vec(),
                scales: motion.scales[range.start * n..range.end * n].to_vec(),
                ..motion.clone()
            };
            let err = world_error((&skeleton, &clip), (&take.skeleton, &take.motion));
            assert!(err < 2e-6, "{range:?}: world error {err}");
            // Without the baking the positions would be far off.
            let unscaled = Motion { scales: Vec::new(), ..clip.clone() };
            assert!(world_error((&skeleton, &unscaled), (&take.skeleton, &take.motion)) > 0.1);
        }
    }

    #[test]
    fn constant_scale_scales_offsets_only() {
        // A root scale of 100 in every frame (RobotExpressive's Armature): the OFFSETs take it,
        // joints that keep their offset keep their rotation-only channels.
        let (skeleton, mut motion) = scaled_take();
        for (i, s) in motion.scales.iter_mut().enumerate() {
            *s = if i % 6 == 0 { Vec3::splat(100.0) } else { Vec3::ONE };
        }
        assert_eq!(channels_for(&skeleton, &motion, 0).len(), 6);
        for j in 1..6 {
            assert_eq!(channels_for(&skeleton, &motion, j), GLTF_ROTATION_ORDER, "{}", skeleton.joints[j].name);
        }
        assert_eq!(offset_for(&skeleton, &motion, 0), Some([0.0, 1.0, 0.0]));
        let hand = offset_for(&skeleton, &motion, 4).unwrap_or_default();
        assert!((0..3).all(|k| (hand[k] - [30.0, 0.0, -5.0][k]).abs() < 1e-12), "{hand:?}");
        assert_eq!(offset_for(&skeleton, &motion, 6), None);
        let text = write_bvh(&skeleton, &motion, 2..6).unwrap();
        assert!(text.contains("OFFSET 0 50 0\n"), "{text}");
        let take = bvh::decode(text.as_bytes(), &Limits::default()).unwrap();
        let clip = Motion {
            translations: motion.translations[12..36].to_vec(),
            rotations: motion.rotations[12..36].to_vec(),
            scales: motion.scales[12..36].to_vec(),
            ..motion.clone()
        };
        let err = world_error((&skeleton, &clip), (&take.skeleton, &take.motion));
        assert!(err < 1e-4, "world error {err} (figure of size ~100)");

        // An End Site below a scaled joint takes the joint's own scale too.
        let mut s = skeleton.clone();
        s.joints[5].end_site = Some([0.0, 0.1, 0.0]);
        motion.scales[5] = Vec3::splat(3.0);
        let take = bvh::decode(write_bvh(&s, &motion, 0..1).unwrap().as_bytes(), &Limits::default()).unwrap();
        let e = take.skeleton.joints[5].end_site.unwrap_or_default();
        assert!((e[1] - 0.1 * 100.0 * 3.0).abs() < 1e-9, "{e:?}");
    }

    #[test]
    fn non_uniform_scale_uses_the_mean() {
        let (skeleton, mut motion) = scaled_take();
        for (i, s) in motion.scales.iter_mut().enumerate() {
            *s = if i % 6 == 0 { Vec3::new(1.0, 2.0, 6.0) } else { Vec3::ONE };
        }
        let take = bvh::decode(write_bvh(&skeleton, &motion, 0..8).unwrap().as_bytes(), &Limits::default()).unwrap();
        // The spine's OFFSET (0, 0.5, 0) takes the mean 3, not the y component 2.
        assert_eq!(take.skeleton.joints[1].offset, [0.0, 1.5, 0.0]);
        assert_eq!(take.motion.frame_count(), 8);
    }

    #[test]
    fn bad_scales_are_errors() {
        let (skeleton, motion) = scaled_take();
        let mut m = motion.clone();
        m.scales.pop();
        assert_eq!(write_bvh(&skeleton, &m, 0..1), Err(BvhWriteError::ScaleSizeMismatch { translations: 48, scales: 47 }));
        let mut m = motion.clone();
        m.scales[6 * 3 + 3] = Vec3::new(1.0, f32::NAN, 1.0);
        assert_eq!(write_bvh(&skeleton, &m, 2..5), Err(BvhWriteError::NonFinite { joint: 3, frame: Some(3) }));
        assert!(write_bvh(&skeleton, &m, 4..8).is_ok());
        // A scale at frame 0 too large for the OFFSETs below it.
        let mut m = motion.clone();
        m.scales[0] = Vec3::splat(1e38);
        m.scales[3] = Vec3::splat(1e38);
        assert_eq!(write_bvh(&skeleton, &m, 1..2), Err(BvhWriteError::NonFinite { joint: 4, frame: None }));
        // BVH sources have no scales and write exactly their translations.
        assert_eq!(ancestor_scale(&skeleton, &Motion::default(), 4, 0), 1.0);
    }
}
