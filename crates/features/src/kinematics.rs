//! Forward kinematics: local transforms in, world joint positions out.
//!
//! One pass per frame, parents before children (the [`Skeleton`] invariant), so the cost is
//! linear in joints × frames. Positions are in the file's own units.

use glam::{Affine3A, Quat, Vec3, Vec3A};

use crate::motion::{Motion, Skeleton};

/// World positions of every joint in every frame: `positions[(frame * joints + joint) * 3 + axis]`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WorldPositions {
    /// Number of joints per frame.
    pub joint_count: usize,
    /// Frame-major xyz triples.
    pub xyz: Vec<f32>,
}

impl WorldPositions {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        (self.xyz.len() / 3).checked_div(self.joint_count).unwrap_or(0)
    }

    /// The `joint_count * 3` values of one frame.
    pub fn frame(&self, frame: usize) -> &[f32] {
        let n = self.joint_count * 3;
        &self.xyz[frame * n..(frame + 1) * n]
    }

    /// One joint's position in one frame.
    pub fn joint(&self, frame: usize, joint: usize) -> Vec3 {
        let i = (frame * self.joint_count + joint) * 3;
        Vec3::new(self.xyz[i], self.xyz[i + 1], self.xyz[i + 2])
    }
}

/// Computes world positions for a whole take.
///
/// Rotation-and-translation-only motions (every BVH) take a quaternion fast path; motions with
/// scale use full affine transforms.
pub fn world_positions(skeleton: &Skeleton, motion: &Motion) -> WorldPositions {
    let joints = skeleton.len().min(motion.joint_count);
    let frames = motion.frame_count();
    let mut xyz = vec![0.0f32; frames * joints * 3];
    let parents: Vec<Option<usize>> = skeleton.joints.iter().take(joints).map(|j| j.parent).collect();
    if motion.scales.is_empty() {
        let mut world_rot = vec![Quat::IDENTITY; joints];
        let mut world_pos = vec![Vec3A::ZERO; joints];
        for f in 0..frames {
            let base = f * motion.joint_count;
            for j in 0..joints {
                let t = Vec3A::from(motion.translations[base + j]);
                let r = motion.rotations[base + j];
                let (rot, pos) = match parents[j] {
                    Some(p) => (world_rot[p] * r, world_pos[p] + world_rot[p] * t),
                    None => (r, t),
                };
                world_rot[j] = rot;
                world_pos[j] = pos;
                let o = (f * joints + j) * 3;
                xyz[o] = pos.x;
                xyz[o + 1] = pos.y;
                xyz[o + 2] = pos.z;
            }
        }
    } else {
        let mut world = vec![Affine3A::IDENTITY; joints];
        for f in 0..frames {
            let base = f * motion.joint_count;
            for j in 0..joints {
                let local = Affine3A::from_scale_rotation_translation(
                    motion.scales[base + j],
                    motion.rotations[base + j],
                    motion.translations[base + j],
                );
                let w = match parents[j] {
                    Some(p) => world[p] * local,
                    None => local,
                };
                world[j] = w;
                let o = (f * joints + j) * 3;
                xyz[o] = w.translation.x;
                xyz[o + 1] = w.translation.y;
                xyz[o + 2] = w.translation.z;
            }
        }
    }
    WorldPositions { joint_count: joints, xyz }
}
