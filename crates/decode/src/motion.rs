//! The one in-memory motion model every decoder produces and every later stage consumes.
//!
//! A take is a [`Skeleton`] (the joint hierarchy at rest) plus a [`Motion`] (one local transform
//! per joint per frame).
//!
//! Conventions, stated once for the whole crate:
//! - **Units** are the file's own: BVH files come in cm, m or inches; glTF is metres. Nothing here
//!   rescales.
//! - **Up axis** is the file's own too (Y for every exporter seen so far). Later stages estimate it.
//! - **Quaternions** are glam's `Quat`, stored x, y, z, w. Angles inside the crate are radians;
//!   BVH degrees are converted at decode time.
//! - **Joint order** is file order, and parents always come before their children, so forward
//!   kinematics is a single pass.
//! - **Frames** are 0-based; every range is half-open `[start, end)`.
//!
//! Glossary: a *take* (or sequence) is one continuous recording: a BVH file, or one glTF animation.
//! A *joint* has a transform; an *End Site* is not a joint, only an offset kept on its parent.

use glam::{Quat, Vec3};

/// One BVH channel: which component of a joint's local transform a motion value drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along X, replacing the OFFSET's x.
    Xposition,
    /// Translation along Y, replacing the OFFSET's y.
    Yposition,
    /// Translation along Z, replacing the OFFSET's z.
    Zposition,
    /// Rotation about X, in degrees in the file.
    Xrotation,
    /// Rotation about Y, in degrees in the file.
    Yrotation,
    /// Rotation about Z, in degrees in the file.
    Zrotation,
}

impl Channel {
    /// Parses a BVH channel name such as `Zrotation`; exact and case-sensitive, as exporters write it.
    pub fn from_name(name: &str) -> Option<Channel> {
        Some(match name {
            "Xposition" => Channel::Xposition,
            "Yposition" => Channel::Yposition,
            "Zposition" => Channel::Zposition,
            "Xrotation" => Channel::Xrotation,
            "Yrotation" => Channel::Yrotation,
            "Zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The BVH spelling of this channel.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// The axis index (0 = x, 1 = y, 2 = z) this channel acts on.
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }

    /// True for the three position channels.
    pub fn is_position(self) -> bool {
        matches!(self, Channel::Xposition | Channel::Yposition | Channel::Zposition)
    }
}

/// One joint of a skeleton at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// The name as the file spells it (`mixamorig:Hips` stays as is).
    pub name: String,
    /// Index of the parent joint; `None` for a root. Always smaller than this joint's own index.
    pub parent: Option<usize>,
    /// Rest translation relative to the parent, in file units.
    pub offset: [f64; 3],
    /// Offset of the End Site below this joint, when the file gives one.
    pub end_site: Option<[f64; 3]>,
    /// BVH channels in file order; empty for glTF joints.
    pub channels: Vec<Channel>,
}

/// A joint hierarchy. Invariant: every parent index is smaller than its child's index.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    /// Joints in file order, parents first.
    pub joints: Vec<Joint>,
}

impl Skeleton {
    /// Number of joints (End Sites excluded).
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// True when the skeleton has no joints.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Index of the joint with exactly this name.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Children of joint `index`, in file order.
    pub fn children(&self, index: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints
            .iter()
            .enumerate()
            .filter(move |(_, j)| j.parent == Some(index))
            .map(|(i, _)| i)
    }

    /// A stable identifier of the hierarchy: names, parents and offsets (rounded to 1e-6), hashed.
    ///
    /// Two files with the same rig get the same id, so `skeletons` stores each rig once.
    pub fn id(&self) -> String {
        let mut h = blake3::Hasher::new();
        for j in &self.joints {
            h.update(j.name.as_bytes());
            h.update(&[0]);
            h.update(&j.parent.map_or(u64::MAX, |p| p as u64).to_le_bytes());
            for v in j.offset.iter().chain(j.end_site.iter().flatten()) {
                h.update(&((v * 1e6).round() as i64).to_le_bytes());
            }
            h.update(&[j.end_site.is_some() as u8]);
        }
        short_hex(h.finalize().as_bytes())
    }
}

/// Local joint transforms over time: frame-major, `frame * joint_count + joint`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Motion {
    /// Frames per second (1 / frame time).
    pub fps: f64,
    /// Number of joints per frame; equals the skeleton's length.
    pub joint_count: usize,
    /// Local translation of each joint in each frame (the OFFSET unless a channel replaces it).
    pub translations: Vec<Vec3>,
    /// Local rotation of each joint in each frame.
    pub rotations: Vec<Quat>,
    /// Local scale per joint and frame; empty when every scale is 1 (always for BVH).
    pub scales: Vec<Vec3>,
}

impl Motion {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.translations.len().checked_div(self.joint_count).unwrap_or(0)
    }
}

/// One decoded take: a skeleton, its motion, and what the decoder noticed on the way.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Take {
    /// glTF animation name; empty for BVH.
    pub clip: String,
    /// The hierarchy.
    pub skeleton: Skeleton,
    /// The local transforms per frame.
    pub motion: Motion,
    /// Harmless deviations the decoder accepted (for example values after the last frame).
    pub warnings: Vec<String>,
}

/// The first 8 bytes of a digest as 16 lowercase hex digits.
pub fn short_hex(bytes: &[u8]) -> String {
    bytes.iter().take(8).map(|b| format!("{b:02x}")).collect()
}
