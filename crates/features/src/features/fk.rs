//! World transforms (not only positions) per joint, for derived points and local frames.
//!
//! [`crate::kinematics`] returns positions only; the feature stage also needs the world rotation of
//! the root and of joints that carry a derived point (an End Site, a bone extension).

use glam::{Affine3A, Quat, Vec3};

use crate::motion::{Motion, Skeleton};

/// Checks that `motion` holds a full local transform for every skeleton joint in every frame.
pub(crate) fn check_motion(skeleton: &Skeleton, motion: &Motion) -> Result<usize, String> {
    let n = motion.joint_count;
    if n < skeleton.len() {
        return Err(format!("motion has {n} joints per frame, skeleton has {}", skeleton.len()));
    }
    let frames = motion.frame_count();
    let want = frames * n;
    if motion.translations.len() != want || motion.rotations.len() != want {
        return Err(format!(
            "motion arrays do not match {frames} frames × {n} joints ({} translations, {} rotations)",
            motion.translations.len(),
            motion.rotations.len()
        ));
    }
    if !motion.scales.is_empty() && motion.scales.len() != want {
        return Err(format!("motion has {} scales for {want} joint-frames", motion.scales.len()));
    }
    for (i, j) in skeleton.joints.iter().enumerate() {
        if j.parent.is_some_and(|p| p >= i) {
            return Err(format!("joint {i} ({}) comes before its parent", j.name));
        }
    }
    Ok(frames)
}

/// World transforms at rest: every rotation identity, every translation the joint's OFFSET.
///
/// Callers have checked the parents-first invariant ([`super::structure::Topology::new`]).
pub(crate) fn rest_world(skeleton: &Skeleton) -> Vec<Affine3A> {
    let mut out: Vec<Affine3A> = Vec::with_capacity(skeleton.len());
    for j in &skeleton.joints {
        let t = Vec3::from_array(j.offset.map(|v| v as f32));
        let w = match j.parent.and_then(|p| out.get(p)) {
            Some(p) => Affine3A::from_translation(p.transform_point3(t)),
            None => Affine3A::from_translation(t),
        };
        out.push(w);
    }
    out
}

/// World transforms of the joints flagged in `needed` (all when `None`) for one frame, into `out`.
///
/// `needed` must be closed under parents (a needed joint's parent is needed). Callers have run
/// [`check_motion`], so every index below is in bounds.
pub(crate) fn frame_world(
    skeleton: &Skeleton,
    motion: &Motion,
    frame: usize,
    needed: Option<&[bool]>,
    out: &mut [Affine3A],
) {
    let base = frame * motion.joint_count;
    let scaled = !motion.scales.is_empty();
    for (j, joint) in skeleton.joints.iter().enumerate() {
        if needed.is_some_and(|n| !n[j]) {
            continue;
        }
        let t = motion.translations[base + j];
        let r = motion.rotations[base + j];
        let local = if scaled {
            Affine3A::from_scale_rotation_translation(motion.scales[base + j], r, t)
        } else {
            Affine3A::from_rotation_translation(normalised(r), t)
        };
        out[j] = match joint.parent {
            Some(p) => out[p] * local,
            None => local,
        };
    }
}

/// Quaternions from files drift from unit length; a non-unit quaternion would scale the bone.
fn normalised(q: Quat) -> Quat {
    let l = q.length_squared();
    if (l - 1.0).abs() < 1e-4 || l == 0.0 || !l.is_finite() {
        q
    } else {
        q / l.sqrt()
    }
}
