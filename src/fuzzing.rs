//! Entry points of the fuzz targets (`fuzz/`), shared with the regression test that replays every
//! input the fuzzers ever found (`tests/fuzz_regressions.rs`), so both run the same code.
//!
//! Limits are small so each input runs in microseconds; what is fuzzed is the decoders' and the
//! archive reader's handling of arbitrary bytes, not their capacity.

use crate::archive::{self, ArchiveItem, ArchiveKind, ArchiveLimits};
use crate::decode::{self, DecodeOptions, Format};
use crate::kinematics;
use crate::limits::Limits;

fn small_limits() -> Limits {
    Limits {
        max_file_bytes: 1 << 20,
        max_frames: 20_000,
        max_joints: 256,
        max_channels: 1_536,
        max_values: 2_000_000,
        max_line_bytes: 1 << 20,
        max_buffer_bytes: 1 << 20,
        max_accessor_count: 100_000,
    }
}

fn options() -> DecodeOptions {
    DecodeOptions { gltf_fps: 30.0, limits: small_limits(), strict: false }
}

/// Decodes `data` as BVH and, when it decodes, runs forward kinematics over every frame.
pub fn bvh(data: &[u8]) {
    if let Ok(takes) = decode::decode_member(Format::Bvh, data, &options()) {
        for take in takes {
            let _ = kinematics::world_positions(&take.skeleton, &take.motion);
        }
    }
}

/// Decodes `data` as glTF or GLB (buffers in the file only; nothing is read from disk),
/// sampling every animation, then runs forward kinematics.
pub fn gltf(data: &[u8]) {
    if let Ok(takes) = decode::decode_member(Format::Gltf, data, &options()) {
        for take in takes {
            let _ = kinematics::world_positions(&take.skeleton, &take.motion);
        }
    }
}

/// Walks `data[1..]` as the archive kind `data[0]` picks (zip, tar, tar.gz), decoding every
/// motion member it yields.
pub fn archive(data: &[u8]) {
    let Some((&selector, bytes)) = data.split_first() else { return };
    let kind = match selector % 3 {
        0 => ArchiveKind::Zip,
        1 => ArchiveKind::Tar,
        _ => ArchiveKind::TarGz,
    };
    let limits = ArchiveLimits { max_members: 1_000, max_member_bytes: 1 << 20, max_total_bytes: 8 << 20, max_ratio: 200, max_depth: 1 };
    let _ = archive::for_each_member_in_bytes(bytes, kind, &limits, &mut |item| {
        if let ArchiveItem::Member { format, bytes, .. } = item {
            let _ = decode::decode_member(format, &bytes, &options());
        }
        true
    });
}
