//! Tar and tar.gz archives: members in stream order, seeking over those not read.

use std::io::{Read, Seek};

use super::*;
use super::streams::*;


/// Walks an uncompressed tar archive, seeking over members it does not read. `len` (when known)
/// catches a truncated archive, which seeking would otherwise pass silently.
pub(super) fn walk_tar<R: Read + Seek>(
    walk: &mut Walk<'_>,
    reader: R,
    len: Option<u64>,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    let meter = Meter::new(None, walk.limits.max_ratio);
    let mut archive = tar::Archive::new(Metered {
        inner: reader,
        meter: Rc::clone(&meter),
    });
    let entries = archive
        .entries_with_seek()
        .map_err(|e| stream_failure(e, || "not a readable tar archive".into()))?;
    walk_tar_entries(walk, entries, &meter, len, prefix, depth)
}

/// Walks a gzip-compressed tar stream (several concatenated gzip members allowed), checking the
/// stream's compression ratio as it goes.
pub(super) fn walk_tar_gz<R: Read>(walk: &mut Walk<'_>, reader: R, prefix: &str, depth: u32) -> Result<(), ArchiveError> {
    let compressed = Rc::new(Cell::new(0));
    let decoder = MultiGzDecoder::new(Counted {
        inner: reader,
        count: Rc::clone(&compressed),
    });
    let meter = Meter::new(Some(compressed), walk.limits.max_ratio);
    let mut archive = tar::Archive::new(Metered {
        inner: decoder,
        meter: Rc::clone(&meter),
    });
    let entries = archive
        .entries()
        .map_err(|e| stream_failure(e, || "not a readable tar.gz archive".into()))?;
    walk_tar_entries(walk, entries, &meter, None, prefix, depth)
}

/// `n` rounded up to whole 512-byte tar blocks.
pub(super) fn blocks(n: u64) -> u64 {
    n.saturating_add(511) & !511
}

/// The loop shared by `.tar` and `.tar.gz`, in stream order. A header that fails part-way ends
/// the walk with [`ArchiveError::Corrupt`] after the members before it were handed over.
pub(super) fn walk_tar_entries<R: Read>(
    walk: &mut Walk<'_>,
    mut entries: tar::Entries<'_, R>,
    meter: &Meter,
    len: Option<u64>,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    let mut members: u64 = 0;
    let mut next_header: u64 = 0;
    while !walk.stopped {
        let mut entry = match entries.next() {
            None => break,
            Some(Ok(entry)) => entry,
            Some(Err(e)) => {
                return Err(stream_failure(e, || {
                    format!("corrupt tar header at byte offset {next_header} of the tar stream")
                }))
            }
        };
        members += 1;
        if members > walk.limits.max_members {
            return Err(ArchiveError::Limit(format!(
                "archive has more than {} members (max_members); reading stopped",
                walk.limits.max_members
            )));
        }
        let entry_type = entry.header().entry_type();
        let sparse = entry_type.is_gnu_sparse();
        // The bytes this entry occupies in the stream: for GNU sparse files `size()` is the
        // expanded size, the header's size field what is stored.
        let stored = if sparse {
            entry.header().entry_size().unwrap_or(0)
        } else {
            entry.size()
        };
        let file_pos = entry.raw_file_position();
        next_header = file_pos.saturating_add(blocks(stored));
        let name = String::from_utf8_lossy(&entry.path_bytes()).into_owned();
        if let Some(len) = len {
            if !sparse && file_pos.saturating_add(stored) > len {
                return Err(ArchiveError::Corrupt(format!(
                    "archive is truncated: member '{}' declares {stored} bytes from byte offset {file_pos}, but the archive ends at byte {len}",
                    printable(&name)
                )));
            }
        }
        let before = meter.produced.get();
        meter.allowance.set(u64::MAX);
        let result = tar_member(walk, &mut entry, &name, sparse, prefix, depth);
        // Until the next member: the rest of this one's data, then headers and extensions.
        let consumed = meter.produced.get().saturating_sub(before);
        meter.allowance.set(
            blocks(stored)
                .saturating_sub(consumed)
                .saturating_add(EXTENSION_ALLOWANCE),
        );
        result?;
    }
    Ok(())
}

/// Handles one tar entry: a Problem, a Member, a nested walk, or nothing for directories, links,
/// devices and skipped names.
pub(super) fn tar_member<R: Read>(
    walk: &mut Walk<'_>,
    entry: &mut tar::Entry<'_, R>,
    name: &str,
    sparse: bool,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    let entry_type = entry.header().entry_type();
    let regular = entry_type.is_file() || entry_type.is_contiguous();
    if !(regular || sparse) || name.ends_with('/') {
        return Ok(());
    }
    let (path, wanted) = match plan(name, prefix, depth, &walk.limits) {
        Plan::Skip => return Ok(()),
        Plan::Problem(path, kind, message) => {
            walk.problem(path, kind, message);
            return Ok(());
        }
        Plan::Read(path, wanted) => (path, wanted),
    };
    if sparse {
        walk.problem(path, ProblemKind::Unsupported, "GNU sparse members are not read".into());
        return Ok(());
    }
    let size = entry.size();
    if let Some(message) = over_member_limit(size, &walk.limits) {
        walk.problem(path, ProblemKind::Limit, message);
        return Ok(());
    }
    check_total(walk, size, &path)?;
    let (bytes, result) = read_data(walk, entry, size);
    if let Err(e) = result {
        return Err(stream_failure(e, || format!("reading member '{path}' failed")));
    }
    if let Some(message) = check_read(walk, bytes.len(), &path)? {
        walk.problem(path, ProblemKind::Limit, message);
        return Ok(());
    }
    if (bytes.len() as u64) < size {
        return Err(ArchiveError::Corrupt(format!(
            "archive is truncated: member '{path}' declares {size} bytes but only {} are present",
            bytes.len()
        )));
    }
    deliver(walk, path, wanted, bytes, depth)
}
