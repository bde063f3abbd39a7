//! Resource limits, checked before anything is allocated.
//!
//! Every decoder bounds what a file *declares* (frames, channels, joints, accessor counts) against
//! these numbers and against the bytes actually present, so a 200-byte file claiming
//! `Frames: 99999999999` is rejected in microseconds instead of allocating terabytes.

use serde::{Deserialize, Serialize};

/// Upper bounds for one input file. The defaults fit every real file seen so far with a wide margin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest input file read, in bytes.
    pub max_file_bytes: u64,
    /// Most frames in one take.
    pub max_frames: u64,
    /// Most joints in one skeleton.
    pub max_joints: u64,
    /// Most channels in one BVH file (sum over joints).
    pub max_channels: u64,
    /// Most values in one take: frames × channels, and frames × joints (each joint-frame is a
    /// transform in memory, 28 bytes).
    pub max_values: u64,
    /// Longest line of a text format (BVH), in bytes: a real frame line is a few hundred bytes
    /// per joint, so a far longer one is binary junk or a hostile file.
    pub max_line_bytes: u64,
    /// Largest glTF buffer, declared or loaded, in bytes.
    pub max_buffer_bytes: u64,
    /// Most elements in one glTF accessor (keyframe times, rotations, matrices).
    pub max_accessor_count: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_file_bytes: 1 << 30,
            max_frames: 10_000_000,
            max_joints: 4_096,
            max_channels: 6 * 4_096,
            max_values: 100_000_000,
            max_line_bytes: 16 << 20,
            max_buffer_bytes: 1 << 30,
            max_accessor_count: 50_000_000,
        }
    }
}
