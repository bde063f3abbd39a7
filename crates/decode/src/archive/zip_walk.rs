//! Zip archives: members in central-directory order, sizes and ratios checked before reading.

use std::io::{self, Read, Seek};

use super::*;
use super::streams::*;


/// Walks a zip archive of `len` bytes, member by member in central-directory order.
pub(super) fn walk_zip<R: Read + Seek>(
    walk: &mut Walk<'_>,
    reader: R,
    len: u64,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    let mut archive = ZipArchive::new(reader).map_err(|e| {
        if let ZipError::Io(io) = &e {
            if let Some(failure) = source_failure(io) {
                return failure;
            }
        }
        ArchiveError::Corrupt(format!("not a readable zip archive: {e}"))
    })?;
    let members = archive.len() as u64;
    if members > walk.limits.max_members {
        return Err(ArchiveError::Limit(format!(
            "archive has {members} members, over the limit of {} (max_members)",
            walk.limits.max_members
        )));
    }
    for index in 0..archive.len() {
        if walk.stopped {
            break;
        }
        zip_member(walk, &mut archive, index, len, prefix, depth)?;
    }
    Ok(())
}

/// What the central directory says about one zip member.
pub(super) struct ZipMeta {
    /// Its name, lossy when it is neither UTF-8 nor CP437.
    name: String,
    /// A directory or symlink: nothing to read.
    not_file: bool,
    /// The encryption flag.
    encrypted: bool,
    /// How its data is compressed.
    method: CompressionMethod,
    /// Declared uncompressed size.
    size: u64,
    /// Declared compressed size.
    compressed: u64,
}

/// Handles zip member `index`: a Problem, a Member, a nested walk, or nothing for skipped names.
pub(super) fn zip_member<R: Read + Seek>(
    walk: &mut Walk<'_>,
    archive: &mut ZipArchive<R>,
    index: usize,
    len: u64,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    let Ok(entry) = archive.by_index_data(index) else {
        return Ok(()); // only out-of-range indexes fail, and ours are in range
    };
    let meta = ZipMeta {
        name: match entry.name() {
            Ok(name) => name.into_owned(),
            Err(_) => String::from_utf8_lossy(entry.name_raw()).into_owned(),
        },
        not_file: entry.is_dir() || entry.is_symlink(),
        encrypted: entry.encrypted(),
        method: entry.compression(),
        size: entry.size(),
        compressed: entry.compressed_size(),
    };
    if meta.not_file {
        return Ok(());
    }
    let (path, wanted) = match plan(&meta.name, prefix, depth, &walk.limits) {
        Plan::Skip => return Ok(()),
        Plan::Problem(path, kind, message) => {
            walk.problem(path, kind, message);
            return Ok(());
        }
        Plan::Read(path, wanted) => (path, wanted),
    };
    if meta.encrypted {
        walk.problem(
            path,
            ProblemKind::Unsupported,
            "member is encrypted; motionlake reads only unencrypted members".into(),
        );
        return Ok(());
    }
    if !matches!(meta.method, CompressionMethod::Stored | CompressionMethod::Deflated) {
        let message = format!(
            "compression method {} is not supported (only stored and deflate)",
            meta.method
        );
        walk.problem(path, ProblemKind::Unsupported, message);
        return Ok(());
    }
    // Everything below is judged on declared sizes, before a byte is decompressed.
    if let Some(message) = over_member_limit(meta.size, &walk.limits) {
        walk.problem(path, ProblemKind::Limit, message);
        return Ok(());
    }
    // Small members may compress very well (a BVH of identical frames); bombs are large. A
    // compressed size of 0 counts as 1, so a large member claiming data from nothing fails too.
    if meta.size > RATIO_GRACE && meta.size > walk.limits.max_ratio.saturating_mul(meta.compressed.max(1)) {
        let ratio = meta.size / meta.compressed.max(1);
        let message = format!(
            "compression ratio {ratio}:1 exceeds max_ratio = {} (zip bomb?): {} bytes declared from {} compressed",
            walk.limits.max_ratio, meta.size, meta.compressed
        );
        walk.problem(path, ProblemKind::Limit, message);
        return Ok(());
    }
    if meta.compressed > len {
        let message = format!(
            "member declares {} compressed bytes but the archive is only {len} bytes",
            meta.compressed
        );
        walk.problem(path, ProblemKind::Corrupt, message);
        return Ok(());
    }
    check_total(walk, meta.size, &path)?;

    let (bytes, result) = match archive.by_index(index) {
        Ok(mut file) => read_data(walk, &mut file, meta.size),
        Err(e) => {
            if let ZipError::Io(io) = &e {
                if let Some(failure) = source_failure(io) {
                    return Err(failure);
                }
            }
            let kind = match e {
                ZipError::UnsupportedArchive(_) | ZipError::CompressionMethodNotSupported(_) => {
                    ProblemKind::Unsupported
                }
                _ => ProblemKind::Corrupt,
            };
            walk.problem(path, kind, format!("member cannot be opened: {e}"));
            return Ok(());
        }
    };
    if let Err(e) = result {
        if let Some(failure) = source_failure(&e) {
            return Err(failure);
        }
        let kind = if e.kind() == io::ErrorKind::Unsupported {
            ProblemKind::Unsupported
        } else {
            ProblemKind::Corrupt
        };
        walk.problem(path, kind, format!("member data cannot be read: {e}"));
        return Ok(());
    }
    if let Some(message) = check_read(walk, bytes.len(), &path)? {
        walk.problem(path, ProblemKind::Limit, message);
        return Ok(());
    }
    if (bytes.len() as u64) < meta.size {
        let message = format!(
            "member ends after {} of the {} bytes its header declares",
            bytes.len(),
            meta.size
        );
        walk.problem(path, ProblemKind::Corrupt, message);
        return Ok(());
    }
    deliver(walk, path, wanted, bytes, depth)
}
