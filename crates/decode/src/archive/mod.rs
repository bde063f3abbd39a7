//! Reading the motion files inside `.zip`, `.tar`, `.tar.gz` and `.tgz` archives in place.
//!
//! Nothing is extracted to disk: members stream through memory one at a time and are handed to
//! the caller in archive order. Every size an archive *declares* is checked against
//! [`ArchiveLimits`] before anything is allocated, and every read goes through a `take` bounded
//! by the same limits, so a zip bomb, a path-traversal name, an archive with millions of members
//! or a huge nested archive becomes an [`ArchiveItem::Problem`] or an [`ArchiveError`] instead of
//! filling memory. Archives inside archives are walked up to [`ArchiveLimits::max_depth`] and
//! share one byte budget with the archives around them.
//!
//! Any byte string is valid input: nothing here panics, and memory and time stay bounded by the
//! limits and the input's size (this module is fuzzed).

use std::cell::Cell;
use std::fs::File;
use std::io::{self, BufReader, Cursor, Read};
use std::path::Path;
use std::rc::Rc;

use flate2::read::MultiGzDecoder;
use zip::result::ZipError;
use zip::{CompressionMethod, ZipArchive};

use crate::decode::Format;

mod streams;
mod tar_walk;
mod zip_walk;

use streams::*;
use tar_walk::*;
use zip_walk::*;

/// The file part of a source path: `a.zip` for `a.zip!/dir/take.bvh`, the path itself otherwise.
pub fn outer_file(source_path: &str) -> &str {
    source_path.split_once("!/").map_or(source_path, |(file, _)| file)
}

/// The bytes of one archive member named by its source path (`a.zip!/dir/take.bvh`, or
/// `a.tgz!/inner.zip!/take.bvh` for a nested one), read in place with `limits`.
pub fn read_member(source_path: &str, limits: &ArchiveLimits) -> Result<Vec<u8>, String> {
    let (outer, inner) = source_path.split_once("!/").ok_or_else(|| format!("{source_path} is not an archive member path"))?;
    let kind = ArchiveKind::from_path(std::path::Path::new(outer)).ok_or_else(|| format!("{outer} is not a .zip, .tar, .tar.gz or .tgz archive"))?;
    // The member, or why it was not read (a limit, a corrupt entry): not "missing" when it is there.
    let mut found = None;
    for_each_member(std::path::Path::new(outer), kind, limits, &mut |item| match item {
        ArchiveItem::Member { path, bytes, .. } if path == inner => {
            found = Some(Ok(bytes));
            false
        }
        ArchiveItem::Problem { path, message, .. } if path == inner => {
            found = Some(Err(format!("{outer}: member {inner} was not read: {message}")));
            false
        }
        _ => true,
    })
    .map_err(|e| format!("{outer}: {e}"))?;
    found.unwrap_or_else(|| Err(format!("{outer} no longer has a member {inner}")))
}

/// Limits for reading one archive: `[index.archives]` in a pipeline file, and the same-named
/// flags of `motionlake index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::Args)]
#[serde(deny_unknown_fields, default)]
pub struct ArchiveLimits {
    /// Most entries of any kind in one archive (directories and skipped members included);
    /// more stops the archive.
    #[arg(long, value_name = "N", default_value_t = ArchiveLimits::default().max_members)]
    pub max_members: u64,
    /// Largest archive member read, in uncompressed bytes; larger members become error rows.
    #[arg(long, value_name = "BYTES", default_value_t = ArchiveLimits::default().max_member_bytes)]
    pub max_member_bytes: u64,
    /// Most uncompressed bytes read from one archive, nested archives and their members included.
    #[arg(long, value_name = "BYTES", default_value_t = ArchiveLimits::default().max_total_bytes)]
    pub max_total_bytes: u64,
    /// Highest uncompressed/compressed ratio of one zip member over 1 MiB, and of a whole
    /// `.tar.gz` stream (zip bombs).
    #[arg(long, value_name = "N", default_value_t = ArchiveLimits::default().max_ratio)]
    pub max_ratio: u64,
    /// How deep archives may nest: 1 means an archive's members may be archives whose members are
    /// not; 0 means nested archives are not read at all.
    #[arg(long, value_name = "N", default_value_t = ArchiveLimits::default().max_depth)]
    pub max_depth: u32,
}

impl Default for ArchiveLimits {
    fn default() -> Self {
        ArchiveLimits {
            max_members: 100_000,
            max_member_bytes: 1 << 30,
            max_total_bytes: 16 << 30,
            max_ratio: 200,
            max_depth: 1,
        }
    }
}

/// Which kind of archive a path names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArchiveKind {
    /// A zip archive (`.zip`).
    Zip,
    /// An uncompressed tar archive (`.tar`).
    Tar,
    /// A gzip-compressed tar archive (`.tar.gz`, `.tgz`).
    TarGz,
}

impl ArchiveKind {
    /// The archive kind a path's file name ends in (case-insensitive: `.zip`, `.tar`, `.tar.gz`,
    /// `.tgz`), if any.
    pub fn from_path(path: &Path) -> Option<ArchiveKind> {
        let name = path.file_name()?;
        ArchiveKind::from_name(&name.to_string_lossy())
    }

    /// The same as [`ArchiveKind::from_path`], on a member name inside an archive (`/` or `\`
    /// separated).
    pub fn from_name(name: &str) -> Option<ArchiveKind> {
        let file = name.rsplit(['/', '\\']).next().unwrap_or(name);
        let lower = file.to_ascii_lowercase();
        // Longest suffix first, so "x.tar.gz" is a gzipped tar; a bare ".zip" is a hidden file.
        [
            (".tar.gz", ArchiveKind::TarGz),
            (".tgz", ArchiveKind::TarGz),
            (".tar", ArchiveKind::Tar),
            (".zip", ArchiveKind::Zip),
        ]
        .into_iter()
        .find(|(suffix, _)| lower.len() > suffix.len() && lower.ends_with(suffix))
        .map(|(_, kind)| kind)
    }

    /// The lowercase name used in messages and reports: "zip", "tar" or "tar.gz".
    pub fn as_str(self) -> &'static str {
        match self {
            ArchiveKind::Zip => "zip",
            ArchiveKind::Tar => "tar",
            ArchiveKind::TarGz => "tar.gz",
        }
    }
}

/// What the walk hands the caller, in archive order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ArchiveItem {
    /// A motion file's bytes. `path` is the member path inside the outermost archive,
    /// '/'-separated and normalised (no leading "./" or "/"); for a member of a nested archive it
    /// is "inner.zip!/dir/take.bvh" (the nested archive's own member path, "!/", then the path
    /// inside it).
    Member {
        /// Where the member sits, as described above.
        path: String,
        /// The format its name says it is.
        format: Format,
        /// Its uncompressed bytes.
        bytes: Vec<u8>,
    },
    /// A member that was not read, and why. `path` as for [`ArchiveItem::Member`] (best effort,
    /// lossy UTF-8, for names that are corrupt or hostile).
    Problem {
        /// Where the member sits.
        path: String,
        /// The group the reason falls in.
        kind: ProblemKind,
        /// What happened and which limit, for users.
        message: String,
    },
}

/// Why a member was not read, grouped for summaries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProblemKind {
    /// Over one of the [`ArchiveLimits`] (size, ratio, nesting depth).
    Limit,
    /// Its name leaves the archive (absolute, `..`, drive prefix, NUL).
    Traversal,
    /// Its data or header is damaged (CRC, decompression, truncated), or it is a corrupt nested
    /// archive.
    Corrupt,
    /// Encrypted, or stored with a compression method or entry type motionlake does not read.
    Unsupported,
}

impl ProblemKind {
    /// The lowercase name used in reports: "limit", "traversal", "corrupt" or "unsupported".
    pub fn as_str(self) -> &'static str {
        match self {
            ProblemKind::Limit => "limit",
            ProblemKind::Traversal => "traversal",
            ProblemKind::Corrupt => "corrupt",
            ProblemKind::Unsupported => "unsupported",
        }
    }
}

/// Why a whole archive could not be read (members already handed over stay valid).
#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    /// Opening or reading the outer file failed.
    #[error("{0}")]
    Io(String),
    /// Not a valid archive of its kind: bad central directory, bad gzip header, truncated tar...
    #[error("{0}")]
    Corrupt(String),
    /// Member count, total bytes or stream compression ratio exceeded: reading stopped there.
    #[error("{0}")]
    Limit(String),
}

/// Walks the archive at `path`, calling `each` for every motion member and every problem, in
/// archive order. `each` returns false to stop early; then `Ok(())` is returned.
pub fn for_each_member(
    path: &Path,
    kind: ArchiveKind,
    limits: &ArchiveLimits,
    each: &mut dyn FnMut(ArchiveItem) -> bool,
) -> Result<(), ArchiveError> {
    let open_error = |e: io::Error| ArchiveError::Io(format!("cannot read {}: {e}", path.display()));
    let file = File::open(path).map_err(open_error)?;
    let len = file.metadata().map_err(open_error)?.len();
    let source = Source(BufReader::new(file));
    let mut walk = Walk::new(limits, each);
    match kind {
        ArchiveKind::Zip => walk_zip(&mut walk, source, len, "", 0),
        ArchiveKind::Tar => walk_tar(&mut walk, source, Some(len), "", 0),
        ArchiveKind::TarGz => walk_tar_gz(&mut walk, source, "", 0),
    }
}

/// The same as [`for_each_member`], over an archive's bytes in memory (nested archives, fuzzing).
pub fn for_each_member_in_bytes(
    bytes: &[u8],
    kind: ArchiveKind,
    limits: &ArchiveLimits,
    each: &mut dyn FnMut(ArchiveItem) -> bool,
) -> Result<(), ArchiveError> {
    let mut walk = Walk::new(limits, each);
    walk_bytes(&mut walk, bytes, kind, "", 0)
}

/// Uncompressed bytes a `.tar.gz` stream may produce before its ratio is judged: tiny archives
/// compress well without being bombs.
const RATIO_GRACE: u64 = 1 << 20;

/// Bytes the tar layer may read between two members beyond the previous member's data: headers
/// plus GNU long names and pax records, which the tar crate holds in memory.
const EXTENSION_ALLOWANCE: u64 = (1 << 20) + 4 * 512;

/// Most bytes reserved up front from a declared size (already within the limits); beyond this the
/// buffer grows as data actually arrives, so a lying header in a tiny archive reserves little.
const PREALLOC_MAX: u64 = 16 << 20;

/// State shared by one walk and every archive nested in it.
struct Walk<'a> {
    /// The limits of this walk.
    limits: ArchiveLimits,
    /// The caller's callback.
    each: &'a mut dyn FnMut(ArchiveItem) -> bool,
    /// Uncompressed member bytes read so far, all nesting levels together.
    total: u64,
    /// `each` returned false: every level unwinds with `Ok(())`.
    stopped: bool,
    /// `max_total_bytes` was passed: the error reaches the outermost archive, not a nested Problem.
    exhausted: bool,
}

impl<'a> Walk<'a> {
    /// A fresh walk with an empty byte budget.
    fn new(limits: &ArchiveLimits, each: &'a mut dyn FnMut(ArchiveItem) -> bool) -> Self {
        Walk {
            limits: *limits,
            each,
            total: 0,
            stopped: false,
            exhausted: false,
        }
    }

    /// Hands `item` to the caller unless it already asked to stop.
    fn emit(&mut self, item: ArchiveItem) {
        if !self.stopped && !(self.each)(item) {
            self.stopped = true;
        }
    }

    /// Hands a problem to the caller.
    fn problem(&mut self, path: String, kind: ProblemKind, message: String) {
        self.emit(ArchiveItem::Problem { path, kind, message });
    }
}

/// What a member's name asks for.
#[derive(Clone, Copy)]
enum Wanted {
    /// A motion file, handed to the caller.
    Motion(Format),
    /// An archive, walked one level deeper.
    Archive(ArchiveKind),
}

/// The decision on a regular member, from its name alone.
enum Plan {
    /// Neither motion nor archive: not read, not reported.
    Skip,
    /// Reported and not read.
    Problem(String, ProblemKind, String),
    /// Read it (limits permitting): its full path and what it is.
    Read(String, Wanted),
}

/// Decides what to do with a regular member called `raw`, at nesting `depth`, under `prefix`.
fn plan(raw: &str, prefix: &str, depth: u32, limits: &ArchiveLimits) -> Plan {
    let name = normalize(raw);
    let wanted = match Format::from_path(Path::new(&name)) {
        Some(format) => Wanted::Motion(format),
        None => match ArchiveKind::from_name(&name) {
            Some(kind) => Wanted::Archive(kind),
            None => return Plan::Skip,
        },
    };
    if leaves_archive(raw) {
        let shown = printable(raw);
        return Plan::Problem(
            format!("{prefix}{shown}"),
            ProblemKind::Traversal,
            format!("member name '{shown}' leaves the archive (path traversal); it was not read"),
        );
    }
    let path = format!("{prefix}{name}");
    if matches!(wanted, Wanted::Archive(_)) && depth >= limits.max_depth {
        let message = format!(
            "nested archive deeper than max_depth = {}; it was not read",
            limits.max_depth
        );
        return Plan::Problem(path, ProblemKind::Limit, message);
    }
    Plan::Read(path, wanted)
}

/// `name` with control characters (NUL above all) escaped, for paths and messages of hostile names.
fn printable(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_default().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// A member name with `\` read as `/` (Windows-made archives) and empty and "." components
/// dropped: "./takes//a.bvh" becomes "takes/a.bvh".
fn normalize(name: &str) -> String {
    name.split(['/', '\\'])
        .filter(|part| !part.is_empty() && *part != ".")
        .collect::<Vec<_>>()
        .join("/")
}

/// Whether a member name points outside the archive: absolute, a drive prefix, a `..`
/// component (with `/` or `\`), or a NUL. We never write to disk, but such names mark a hostile
/// archive and would make misleading source paths.
fn leaves_archive(name: &str) -> bool {
    let drive = matches!(name.as_bytes(), [letter, b':', ..] if letter.is_ascii_alphabetic());
    name.contains('\0') || name.starts_with(['/', '\\']) || drive || name.split(['/', '\\']).any(|part| part == "..")
}

/// `Some(message)` when a member's size (declared or read) is over `max_member_bytes`.
fn over_member_limit(size: u64, limits: &ArchiveLimits) -> Option<String> {
    (size > limits.max_member_bytes).then(|| {
        format!(
            "member is {size} bytes uncompressed, over the limit of {} (max_member_bytes)",
            limits.max_member_bytes
        )
    })
}

/// Stops the walk when reading `declared` more bytes for `path` would pass `max_total_bytes`.
fn check_total(walk: &mut Walk<'_>, declared: u64, path: &str) -> Result<(), ArchiveError> {
    if walk.total.saturating_add(declared) <= walk.limits.max_total_bytes {
        return Ok(());
    }
    walk.exhausted = true;
    Err(ArchiveError::Limit(format!(
        "reading '{path}' ({declared} bytes) after {} bytes would pass the limit of {} bytes read from one archive (max_total_bytes); reading stopped",
        walk.total, walk.limits.max_total_bytes
    )))
}

/// Reads a member's data: at most the smaller of `max_member_bytes` and the rest of the total
/// budget, plus one byte so a header that understates the size is caught rather than followed.
/// The bytes count toward the total even when the read fails part-way.
fn read_data(walk: &mut Walk<'_>, reader: &mut dyn Read, declared: u64) -> (Vec<u8>, io::Result<()>) {
    let cap = walk
        .limits
        .max_member_bytes
        .min(walk.limits.max_total_bytes.saturating_sub(walk.total));
    let mut bytes = Vec::new();
    let reserve = usize::try_from(declared.min(cap).min(PREALLOC_MAX)).unwrap_or(0);
    // Failing to reserve only means growing as data arrives.
    if bytes.try_reserve_exact(reserve).is_err() {
        bytes = Vec::new();
    }
    let result = Read::take(reader, cap.saturating_add(1))
        .read_to_end(&mut bytes)
        .map(drop);
    walk.total = walk.total.saturating_add(bytes.len() as u64);
    (bytes, result)
}

/// After a read: stops the walk past `max_total_bytes`; `Some(message)` for a member that held
/// more than `max_member_bytes` (its header lied).
fn check_read(walk: &mut Walk<'_>, len: usize, path: &str) -> Result<Option<String>, ArchiveError> {
    if walk.total > walk.limits.max_total_bytes {
        walk.exhausted = true;
        return Err(ArchiveError::Limit(format!(
            "'{path}' holds more than its header declares and passes the limit of {} bytes read from one archive (max_total_bytes); reading stopped",
            walk.limits.max_total_bytes
        )));
    }
    Ok(over_member_limit(len as u64, &walk.limits).map(|m| format!("{m}; its header declared less")))
}

/// Hands a read member to the caller, or walks it one level deeper when it is an archive. A nested
/// archive that is corrupt or over a limit of its own becomes a Problem; only the shared total
/// budget ends the outer walk too.
fn deliver(walk: &mut Walk<'_>, path: String, wanted: Wanted, bytes: Vec<u8>, depth: u32) -> Result<(), ArchiveError> {
    let kind = match wanted {
        Wanted::Motion(format) => {
            walk.emit(ArchiveItem::Member { path, format, bytes });
            return Ok(());
        }
        Wanted::Archive(kind) => kind,
    };
    let prefix = format!("{path}!/");
    match walk_bytes(walk, &bytes, kind, &prefix, depth.saturating_add(1)) {
        Ok(()) => Ok(()),
        Err(e) if walk.exhausted => Err(e),
        Err(ArchiveError::Limit(m)) => {
            walk.problem(
                path,
                ProblemKind::Limit,
                format!("nested {} archive: {m}", kind.as_str()),
            );
            Ok(())
        }
        Err(ArchiveError::Corrupt(m) | ArchiveError::Io(m)) => {
            walk.problem(
                path,
                ProblemKind::Corrupt,
                format!("nested {} archive: {m}", kind.as_str()),
            );
            Ok(())
        }
    }
}

/// Walks an archive held in memory at nesting `depth`, paths under `prefix`.
fn walk_bytes(
    walk: &mut Walk<'_>,
    bytes: &[u8],
    kind: ArchiveKind,
    prefix: &str,
    depth: u32,
) -> Result<(), ArchiveError> {
    match kind {
        ArchiveKind::Zip => walk_zip(walk, Cursor::new(bytes), bytes.len() as u64, prefix, depth),
        ArchiveKind::Tar => walk_tar(walk, Cursor::new(bytes), Some(bytes.len() as u64), prefix, depth),
        ArchiveKind::TarGz => walk_tar_gz(walk, bytes, prefix, depth),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    use flate2::write::GzEncoder;
    use flate2::Compression;
    use zip::write::SimpleFileOptions;

    fn idle() -> Vec<u8> {
        std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/../../sample_data/games105/idle.bvh")).expect("sample BVH")
    }

    fn zip_bytes(members: &[(&str, &[u8], CompressionMethod)]) -> Vec<u8> {
        let mut writer = zip::ZipWriter::new(Cursor::new(Vec::new()));
        for (name, data, method) in members {
            writer
                .start_file(*name, SimpleFileOptions::default().compression_method(*method))
                .expect("start file");
            writer.write_all(data).expect("write");
        }
        writer.finish().expect("finish").into_inner()
    }

    /// A header with raw name bytes, so tests can write names tar::Builder refuses.
    fn tar_header(name: &[u8], size: u64, entry_type: tar::EntryType) -> tar::Header {
        let mut header = tar::Header::new_gnu();
        header.as_old_mut().name[..name.len()].copy_from_slice(name);
        header.set_size(size);
        header.set_mode(0o644);
        header.set_entry_type(entry_type);
        header.set_cksum();
        header
    }

    fn tar_bytes(members: &[(&str, &[u8])]) -> Vec<u8> {
        let mut builder = tar::Builder::new(Vec::new());
        for (name, data) in members {
            builder
                .append(
                    &tar_header(name.as_bytes(), data.len() as u64, tar::EntryType::Regular),
                    *data,
                )
                .expect("append");
        }
        builder.into_inner().expect("finish")
    }

    fn gz(bytes: &[u8]) -> Vec<u8> {
        let mut encoder = GzEncoder::new(Vec::new(), Compression::default());
        encoder.write_all(bytes).expect("gzip");
        encoder.finish().expect("gzip")
    }

    fn walk_with(
        bytes: &[u8],
        kind: ArchiveKind,
        limits: &ArchiveLimits,
    ) -> (Vec<ArchiveItem>, Result<(), ArchiveError>) {
        let mut items = Vec::new();
        let result = for_each_member_in_bytes(bytes, kind, limits, &mut |item| {
            items.push(item);
            true
        });
        (items, result)
    }

    fn walk(bytes: &[u8], kind: ArchiveKind) -> (Vec<ArchiveItem>, Result<(), ArchiveError>) {
        walk_with(bytes, kind, &ArchiveLimits::default())
    }

    fn members(items: &[ArchiveItem]) -> Vec<(&str, Format, &[u8])> {
        items
            .iter()
            .filter_map(|item| match item {
                ArchiveItem::Member { path, format, bytes } => Some((path.as_str(), *format, bytes.as_slice())),
                ArchiveItem::Problem { .. } => None,
            })
            .collect()
    }

    fn problems(items: &[ArchiveItem]) -> Vec<(&str, ProblemKind, &str)> {
        items
            .iter()
            .filter_map(|item| match item {
                ArchiveItem::Problem { path, kind, message } => Some((path.as_str(), *kind, message.as_str())),
                ArchiveItem::Member { .. } => None,
            })
            .collect()
    }

    /// Deterministic pseudo-random numbers (a 64-bit LCG), for garbage and mutations.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            self.0 >> 33
        }
    }

    #[test]
    fn zip_yields_members_exactly_and_skips_others() {
        let bvh = idle();
        let glb = b"glTF fake binary".to_vec();
        let bytes = zip_bytes(&[
            ("README.txt", b"hello", CompressionMethod::Deflated),
            ("takes/idle.bvh", &bvh, CompressionMethod::Deflated),
            ("./stored/IDLE.BVH", &bvh, CompressionMethod::Stored),
            ("scene.glb", &glb, CompressionMethod::Stored),
        ]);
        let (items, result) = walk(&bytes, ArchiveKind::Zip);
        result.expect("zip walks");
        assert_eq!(
            members(&items),
            vec![
                ("takes/idle.bvh", Format::Bvh, bvh.as_slice()),
                ("stored/IDLE.BVH", Format::Bvh, bvh.as_slice()),
                ("scene.glb", Format::Gltf, glb.as_slice()),
            ]
        );
        assert!(problems(&items).is_empty());
    }

    #[test]
    fn tar_and_tar_gz_yield_members_exactly_and_skip_others() {
        let bvh = idle();
        let mut builder = tar::Builder::new(Vec::new());
        builder
            .append(&tar_header(b"takes/", 0, tar::EntryType::Directory), io::empty())
            .expect("dir");
        builder
            .append(&tar_header(b"README.txt", 5, tar::EntryType::Regular), &b"hello"[..])
            .expect("readme");
        builder
            .append(
                &tar_header(b"./takes//idle.bvh", bvh.len() as u64, tar::EntryType::Regular),
                bvh.as_slice(),
            )
            .expect("bvh");
        builder
            .append(&tar_header(b"link.bvh", 0, tar::EntryType::Symlink), io::empty())
            .expect("symlink");
        builder
            .append(&tar_header(b"a.gltf", 4, tar::EntryType::Regular), &b"{}  "[..])
            .expect("gltf");
        let tar = builder.into_inner().expect("finish");
        for (bytes, kind) in [(tar.clone(), ArchiveKind::Tar), (gz(&tar), ArchiveKind::TarGz)] {
            let (items, result) = walk(&bytes, kind);
            result.expect("tar walks");
            assert_eq!(
                members(&items),
                vec![
                    ("takes/idle.bvh", Format::Bvh, bvh.as_slice()),
                    ("a.gltf", Format::Gltf, &b"{}  "[..])
                ],
                "{kind:?}"
            );
            assert!(problems(&items).is_empty(), "{kind:?}");
        }
    }

    #[test]
    fn tar_long_names_work() {
        let bvh = idle();
        let long = format!("{}/take.bvh", "deep_directory_name".repeat(8));
        let mut builder = tar::Builder::new(Vec::new());
        let mut header = tar::Header::new_gnu();
        header.set_size(bvh.len() as u64);
        header.set_mode(0o644);
        builder
            .append_data(&mut header, &long, bvh.as_slice())
            .expect("GNU long name");
        // A pax record naming the next member.
        let pax_path = format!("{}/pax.bvh", "pax_directory".repeat(10));
        let body = format!("path={pax_path}\n");
        let mut record_len = body.len() + 2;
        while format!("{record_len} {body}").len() != record_len {
            record_len += 1;
        }
        let record = format!("{record_len} {body}");
        builder
            .append(
                &tar_header(b"PaxHeader", record.len() as u64, tar::EntryType::XHeader),
                record.as_bytes(),
            )
            .expect("pax");
        builder
            .append(&tar_header(b"short.bvh", 3, tar::EntryType::Regular), &b"abc"[..])
            .expect("pax member");
        let tar = builder.into_inner().expect("finish");
        let (items, result) = walk(&tar, ArchiveKind::Tar);
        result.expect("walks");
        assert_eq!(
            members(&items),
            vec![
                (long.as_str(), Format::Bvh, bvh.as_slice()),
                (pax_path.as_str(), Format::Bvh, &b"abc"[..])
            ]
        );
    }

    #[test]
    fn nested_zip_inside_tar_gz() {
        let bvh = idle();
        let inner = zip_bytes(&[
            ("x.bvh", &bvh, CompressionMethod::Deflated),
            ("notes.md", b"n", CompressionMethod::Stored),
        ]);
        let outer = gz(&tar_bytes(&[
            ("inner.zip", &inner),
            ("dir/inner.zip", &inner),
            ("top.bvh", &bvh),
        ]));
        let (items, result) = walk(&outer, ArchiveKind::TarGz);
        result.expect("walks");
        assert_eq!(
            members(&items),
            vec![
                ("inner.zip!/x.bvh", Format::Bvh, bvh.as_slice()),
                ("dir/inner.zip!/x.bvh", Format::Bvh, bvh.as_slice()),
                ("top.bvh", Format::Bvh, bvh.as_slice()),
            ]
        );
    }

    #[test]
    fn nested_archive_at_depth_limit_is_a_problem() {
        let bvh = idle();
        let innermost = zip_bytes(&[("x.bvh", &bvh, CompressionMethod::Deflated)]);
        let middle = zip_bytes(&[
            ("b.zip", &innermost, CompressionMethod::Stored),
            ("y.bvh", &bvh, CompressionMethod::Deflated),
        ]);
        let outer = tar_bytes(&[("a.zip", &middle)]);
        let (items, result) = walk(&outer, ArchiveKind::Tar);
        result.expect("walks");
        assert_eq!(members(&items), vec![("a.zip!/y.bvh", Format::Bvh, bvh.as_slice())]);
        let found = problems(&items);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].0, "a.zip!/b.zip");
        assert_eq!(found[0].1, ProblemKind::Limit);
        assert!(found[0].2.contains("max_depth = 1"), "{}", found[0].2);

        let limits = ArchiveLimits {
            max_depth: 0,
            ..ArchiveLimits::default()
        };
        let (items, result) = walk_with(&outer, ArchiveKind::Tar, &limits);
        result.expect("walks");
        assert!(members(&items).is_empty());
        assert_eq!(problems(&items)[0].0, "a.zip");
        assert!(problems(&items)[0].2.contains("max_depth = 0"));
    }

    #[test]
    fn corrupt_nested_archive_is_a_problem_and_the_walk_goes_on() {
        let bvh = idle();
        let outer = tar_bytes(&[
            ("bad.zip", b"this is not a zip file at all"),
            ("bad.tgz", b"nor a gzip"),
            ("ok.bvh", &bvh),
        ]);
        let (items, result) = walk(&outer, ArchiveKind::Tar);
        result.expect("walks");
        assert_eq!(members(&items), vec![("ok.bvh", Format::Bvh, bvh.as_slice())]);
        let found = problems(&items);
        assert_eq!(
            found.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(),
            vec![("bad.zip", ProblemKind::Corrupt), ("bad.tgz", ProblemKind::Corrupt)]
        );
    }

    #[test]
    fn traversal_names_are_problems_and_others_still_come_through() {
        let bvh = idle();
        let zip = zip_bytes(&[
            ("../evil.bvh", b"x", CompressionMethod::Stored),
            ("/abs.bvh", b"x", CompressionMethod::Stored),
            ("C:\\win.bvh", b"x", CompressionMethod::Stored),
            ("dir\\..\\..\\up.glb", b"x", CompressionMethod::Stored),
            ("ok.bvh", &bvh, CompressionMethod::Deflated),
            ("../skipped.txt", b"x", CompressionMethod::Stored),
            ("nul\0.bvh", b"x", CompressionMethod::Stored),
        ]);
        let (items, result) = walk(&zip, ArchiveKind::Zip);
        result.expect("walks");
        assert_eq!(members(&items), vec![("ok.bvh", Format::Bvh, bvh.as_slice())]);
        let found = problems(&items);
        assert_eq!(found.len(), 5, "{found:?}");
        assert!(found.iter().all(|p| p.1 == ProblemKind::Traversal));
        assert_eq!(found[2].0, "C:\\win.bvh");
        assert_eq!(found[4].0, "nul\\u{0}.bvh");
        assert_eq!(found[0].0, "../evil.bvh");
        assert!(
            found[0].2.contains("'../evil.bvh' leaves the archive (path traversal)"),
            "{}",
            found[0].2
        );

        let tar = tar_bytes(&[("../evil.bvh", b"x"), ("/abs.bvh", b"x"), ("ok.bvh", &bvh)]);
        for (bytes, kind) in [(tar.clone(), ArchiveKind::Tar), (gz(&tar), ArchiveKind::TarGz)] {
            let (items, result) = walk(&bytes, kind);
            result.expect("walks");
            assert_eq!(members(&items), vec![("ok.bvh", Format::Bvh, bvh.as_slice())]);
            let found = problems(&items);
            assert_eq!(
                found.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(),
                vec![
                    ("../evil.bvh", ProblemKind::Traversal),
                    ("/abs.bvh", ProblemKind::Traversal)
                ]
            );
        }
    }

    #[test]
    fn zip_bomb_is_rejected_by_ratio() {
        let zeros = vec![0u8; 50 << 20];
        let bvh = idle();
        let bytes = zip_bytes(&[
            ("bomb.bvh", &zeros, CompressionMethod::Deflated),
            ("ok.bvh", &bvh, CompressionMethod::Deflated),
        ]);
        drop(zeros);
        let (items, result) = walk(&bytes, ArchiveKind::Zip);
        result.expect("walks");
        let found = problems(&items);
        assert_eq!(found.len(), 1);
        assert_eq!((found[0].0, found[0].1), ("bomb.bvh", ProblemKind::Limit));
        assert!(found[0].2.contains("exceeds max_ratio = 200"), "{}", found[0].2);
        assert_eq!(members(&items).len(), 1);
    }

    #[test]
    fn tar_gz_bomb_is_rejected_by_stream_ratio() {
        let zeros = vec![0u8; 8 << 20];
        let bytes = gz(&tar_bytes(&[("zeros.bin", &zeros), ("late.bvh", b"x")]));
        let (_, result) = walk(&bytes, ArchiveKind::TarGz);
        match result {
            Err(ArchiveError::Limit(m)) => {
                assert!(m.contains("compression ratio") && m.contains("max_ratio = 200"), "{m}")
            }
            other => panic!("expected a ratio limit, got {other:?}"),
        }
    }

    #[test]
    fn huge_gnu_long_name_is_a_limit() {
        let name = vec![b'a'; 2 << 20];
        let mut builder = tar::Builder::new(Vec::new());
        let mut header = tar_header(b"././@LongLink", name.len() as u64, tar::EntryType::GNULongName);
        header.set_cksum();
        builder.append(&header, name.as_slice()).expect("long name");
        builder
            .append(&tar_header(b"x.bvh", 1, tar::EntryType::Regular), &b"x"[..])
            .expect("member");
        let tar = builder.into_inner().expect("finish");
        match walk(&tar, ArchiveKind::Tar).1 {
            Err(ArchiveError::Limit(m)) => assert!(m.contains("extension headers"), "{m}"),
            other => panic!("expected an extension limit, got {other:?}"),
        }
    }

    #[test]
    fn member_size_limit() {
        let bvh = idle();
        let limits = ArchiveLimits {
            max_member_bytes: 1000,
            ..ArchiveLimits::default()
        };
        let zip = zip_bytes(&[
            ("a.bvh", &bvh, CompressionMethod::Deflated),
            ("small.bvh", b"tiny", CompressionMethod::Stored),
        ]);
        let tar = tar_bytes(&[("a.bvh", &bvh), ("small.bvh", b"tiny")]);
        for (bytes, kind) in [
            (zip, ArchiveKind::Zip),
            (tar.clone(), ArchiveKind::Tar),
            (gz(&tar), ArchiveKind::TarGz),
        ] {
            let (items, result) = walk_with(&bytes, kind, &limits);
            result.expect("walks");
            let found = problems(&items);
            assert_eq!(found.len(), 1, "{kind:?}");
            assert_eq!((found[0].0, found[0].1), ("a.bvh", ProblemKind::Limit));
            assert_eq!(
                found[0].2,
                format!(
                    "member is {} bytes uncompressed, over the limit of 1000 (max_member_bytes)",
                    bvh.len()
                )
            );
            assert_eq!(members(&items), vec![("small.bvh", Format::Bvh, &b"tiny"[..])]);
        }
    }

    #[test]
    fn member_count_limit() {
        let limits = ArchiveLimits {
            max_members: 2,
            ..ArchiveLimits::default()
        };
        let zip = zip_bytes(&[
            ("a.bvh", b"a", CompressionMethod::Stored),
            ("b.txt", b"b", CompressionMethod::Stored),
            ("c.bvh", b"c", CompressionMethod::Stored),
        ]);
        let tar = tar_bytes(&[("a.bvh", b"a"), ("b.txt", b"b"), ("c.bvh", b"c")]);
        for (bytes, kind) in [
            (zip, ArchiveKind::Zip),
            (tar.clone(), ArchiveKind::Tar),
            (gz(&tar), ArchiveKind::TarGz),
        ] {
            match walk_with(&bytes, kind, &limits).1 {
                Err(ArchiveError::Limit(m)) => assert!(m.contains("(max_members)"), "{m}"),
                other => panic!("{kind:?}: expected a member-count limit, got {other:?}"),
            }
        }
    }

    #[test]
    fn total_bytes_limit_stops_the_archive_including_nested() {
        let bvh = idle();
        let limits = ArchiveLimits {
            max_total_bytes: bvh.len() as u64 * 3 / 2,
            ..ArchiveLimits::default()
        };
        let zip = zip_bytes(&[
            ("a.bvh", &bvh, CompressionMethod::Deflated),
            ("b.bvh", &bvh, CompressionMethod::Deflated),
        ]);
        let tar = tar_bytes(&[("a.bvh", &bvh), ("b.bvh", &bvh)]);
        for (bytes, kind) in [
            (zip.clone(), ArchiveKind::Zip),
            (tar.clone(), ArchiveKind::Tar),
            (gz(&tar), ArchiveKind::TarGz),
        ] {
            let (items, result) = walk_with(&bytes, kind, &limits);
            assert_eq!(members(&items).len(), 1, "{kind:?}");
            match result {
                Err(ArchiveError::Limit(m)) => assert!(m.contains("(max_total_bytes)"), "{m}"),
                other => panic!("{kind:?}: expected a total-bytes limit, got {other:?}"),
            }
        }
        // The nested archive's bytes and its members share the outer budget: the error is the
        // outer archive's, not a Problem of the nested one.
        let limits = ArchiveLimits {
            max_total_bytes: zip.len() as u64 + bvh.len() as u64 + 10,
            ..ArchiveLimits::default()
        };
        let outer = tar_bytes(&[("inner.zip", &zip)]);
        let (items, result) = walk_with(&outer, ArchiveKind::Tar, &limits);
        assert_eq!(members(&items).len(), 1);
        assert!(matches!(result, Err(ArchiveError::Limit(_))), "{result:?}");
    }

    #[test]
    fn truncated_archives_are_corrupt_not_panics() {
        let bvh = idle();
        let zip = zip_bytes(&[
            ("a.bvh", &bvh, CompressionMethod::Deflated),
            ("b.bvh", &bvh, CompressionMethod::Stored),
        ]);
        let tar = tar_bytes(&[("a.bvh", &bvh), ("b.bvh", &bvh)]);
        let tgz = gz(&tar);
        for (bytes, kind) in [
            (zip, ArchiveKind::Zip),
            (tar, ArchiveKind::Tar),
            (tgz, ArchiveKind::TarGz),
        ] {
            // Cuts inside the data (a cut inside tar's trailing zero blocks leaves a readable archive).
            for cut in [bytes.len() / 2, bytes.len() - 1500, 700, 1] {
                let (items, result) = walk(&bytes[..cut], kind);
                let corrupt_problem = problems(&items).iter().any(|p| p.1 == ProblemKind::Corrupt);
                assert!(
                    matches!(result, Err(ArchiveError::Corrupt(_))) || corrupt_problem,
                    "{kind:?} cut at {cut}: {result:?}"
                );
            }
        }
    }

    #[test]
    fn corrupt_tar_header_part_way_keeps_earlier_members() {
        let bvh = idle();
        let mut tar = tar_bytes(&[("a.bvh", &bvh), ("b.bvh", &bvh)]);
        let second = 512 + bvh.len().div_ceil(512) * 512;
        tar[second + 10] ^= 0x55; // inside the name: the checksum no longer matches
        for (bytes, kind) in [(tar.clone(), ArchiveKind::Tar), (gz(&tar), ArchiveKind::TarGz)] {
            let (items, result) = walk(&bytes, kind);
            assert_eq!(
                members(&items),
                vec![("a.bvh", Format::Bvh, bvh.as_slice())],
                "{kind:?}"
            );
            match result {
                Err(ArchiveError::Corrupt(m)) => assert!(m.contains(&format!("byte offset {second}")), "{m}"),
                other => panic!("{kind:?}: expected corrupt, got {other:?}"),
            }
        }
    }

    #[test]
    fn garbage_is_corrupt() {
        let mut rng = Lcg(7);
        let garbage: Vec<u8> = (0..4096).map(|_| rng.next() as u8).collect();
        for kind in [ArchiveKind::Zip, ArchiveKind::Tar, ArchiveKind::TarGz] {
            let (items, result) = walk(&garbage, kind);
            assert!(items.is_empty());
            assert!(matches!(result, Err(ArchiveError::Corrupt(_))), "{kind:?}: {result:?}");
        }
    }

    #[test]
    fn zip_crc_failure_encryption_and_unknown_method_are_problems() {
        let bvh = idle();
        let bytes = zip_bytes(&[
            ("crc.bvh", b"0123456789abcdef", CompressionMethod::Stored),
            ("secret.bvh", b"0123456789abcdef", CompressionMethod::Stored),
            ("bzip.bvh", b"0123456789abcdef", CompressionMethod::Stored),
            ("ok.bvh", &bvh, CompressionMethod::Deflated),
        ]);
        let mut bytes = bytes;
        // Damage the first member's data, which is stored right after its local header.
        let data = bytes.windows(16).position(|w| w == b"0123456789abcdef").expect("data");
        bytes[data] ^= 0xff;
        // Flip flags and method in the central directory entries of the second and third member.
        let central: Vec<usize> = bytes
            .windows(4)
            .enumerate()
            .filter(|(_, w)| *w == [0x50, 0x4b, 0x01, 0x02])
            .map(|(i, _)| i)
            .collect();
        assert_eq!(central.len(), 4);
        bytes[central[1] + 8] |= 1; // general purpose flag bit 0: encrypted
        bytes[central[2] + 10] = 12; // method 12: bzip2
        let (items, result) = walk(&bytes, ArchiveKind::Zip);
        result.expect("walks");
        assert_eq!(members(&items), vec![("ok.bvh", Format::Bvh, bvh.as_slice())]);
        let found = problems(&items);
        assert_eq!(
            found.iter().map(|p| (p.0, p.1)).collect::<Vec<_>>(),
            vec![
                ("crc.bvh", ProblemKind::Corrupt),
                ("secret.bvh", ProblemKind::Unsupported),
                ("bzip.bvh", ProblemKind::Unsupported)
            ],
            "{found:?}"
        );
    }

    #[test]
    fn each_returning_false_stops_the_walk() {
        let bvh = idle();
        let zip = zip_bytes(&[
            ("a.bvh", &bvh, CompressionMethod::Deflated),
            ("b.bvh", &bvh, CompressionMethod::Deflated),
        ]);
        let inner_tar = tar_bytes(&[("x.bvh", b"x"), ("y.bvh", b"y")]);
        let nested = tar_bytes(&[("in.tar", &inner_tar), ("after.bvh", b"z")]);
        for (bytes, kind) in [(zip, ArchiveKind::Zip), (nested, ArchiveKind::Tar)] {
            let mut seen = 0;
            let result = for_each_member_in_bytes(&bytes, kind, &ArchiveLimits::default(), &mut |_| {
                seen += 1;
                false
            });
            assert!(result.is_ok(), "{kind:?}");
            assert_eq!(seen, 1, "{kind:?}");
        }
    }

    #[test]
    fn read_member_tells_a_refused_member_from_a_missing_one() {
        let bvh = idle();
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("t.zip");
        std::fs::write(&path, zip_bytes(&[("d/a.bvh", &bvh, CompressionMethod::Deflated)])).expect("write");
        let member = format!("{}!/d/a.bvh", path.display());
        assert_eq!(read_member(&member, &ArchiveLimits::default()).as_deref(), Ok(bvh.as_slice()));
        let small = ArchiveLimits { max_member_bytes: 100, ..ArchiveLimits::default() };
        let refused = read_member(&member, &small).expect_err("over max_member_bytes");
        assert!(refused.contains("d/a.bvh was not read") && refused.contains("max_member_bytes") && !refused.contains("no longer has"), "{refused}");
        let gone = read_member(&format!("{}!/d/b.bvh", path.display()), &ArchiveLimits::default()).expect_err("no such member");
        assert!(gone.contains("no longer has a member d/b.bvh"), "{gone}");
    }

    #[test]
    fn reads_archives_from_files() {
        let bvh = idle();
        let dir = tempfile::tempdir().expect("tempdir");
        let tar = tar_bytes(&[("a.bvh", &bvh)]);
        let zip = zip_bytes(&[("a.bvh", &bvh, CompressionMethod::Deflated)]);
        for (name, bytes) in [("t.tar", tar.clone()), ("t.TGZ", gz(&tar)), ("t.zip", zip)] {
            let path = dir.path().join(name);
            std::fs::write(&path, &bytes).expect("write");
            let kind = ArchiveKind::from_path(&path).expect("kind");
            let mut items = Vec::new();
            for_each_member(&path, kind, &ArchiveLimits::default(), &mut |item| {
                items.push(item);
                true
            })
            .expect("walks");
            assert_eq!(members(&items), vec![("a.bvh", Format::Bvh, bvh.as_slice())], "{name}");
        }
        let missing = for_each_member(
            &dir.path().join("none.zip"),
            ArchiveKind::Zip,
            &ArchiveLimits::default(),
            &mut |_| true,
        );
        assert!(matches!(missing, Err(ArchiveError::Io(_))), "{missing:?}");
    }

    #[test]
    fn kinds_from_paths_and_names() {
        assert_eq!(ArchiveKind::from_path(Path::new("A.TGZ")), Some(ArchiveKind::TarGz));
        assert_eq!(
            ArchiveKind::from_path(Path::new("dir/x.tar.gz")),
            Some(ArchiveKind::TarGz)
        );
        assert_eq!(ArchiveKind::from_path(Path::new("y.Zip")), Some(ArchiveKind::Zip));
        assert_eq!(ArchiveKind::from_path(Path::new("z.tar")), Some(ArchiveKind::Tar));
        assert_eq!(ArchiveKind::from_path(Path::new("x.gz")), None);
        assert_eq!(ArchiveKind::from_path(Path::new("x.bvh")), None);
        assert_eq!(ArchiveKind::from_path(Path::new(".zip")), None);
        assert_eq!(ArchiveKind::from_name("dir/inner.ZIP"), Some(ArchiveKind::Zip));
        assert_eq!(ArchiveKind::TarGz.as_str(), "tar.gz");
        assert_eq!(ProblemKind::Traversal.as_str(), "traversal");
        assert!(leaves_archive("a\0.bvh") && leaves_archive("c:/x.bvh") && leaves_archive("\\x.bvh"));
        assert!(!leaves_archive("a..b/c.bvh") && !leaves_archive("./a.bvh"));
        assert_eq!(normalize("./a//./b\\c.bvh"), "a/b/c.bvh");
    }

    #[test]
    fn limits_deserialize_with_defaults_and_reject_unknown_fields() {
        let limits: ArchiveLimits = serde_json::from_str(r#"{"max_depth": 2}"#).expect("parse");
        assert_eq!(
            limits,
            ArchiveLimits {
                max_depth: 2,
                ..ArchiveLimits::default()
            }
        );
        assert!(serde_json::from_str::<ArchiveLimits>(r#"{"max_dept": 2}"#).is_err());
    }

    #[test]
    fn mutated_archives_never_panic() {
        let bvh = idle();
        let inner = zip_bytes(&[("x.bvh", &bvh[..2000], CompressionMethod::Deflated)]);
        let zip = zip_bytes(&[
            ("a.bvh", &bvh[..3000], CompressionMethod::Deflated),
            ("dir/b.gltf", b"{\"asset\":{}}", CompressionMethod::Stored),
            ("inner.zip", &inner, CompressionMethod::Stored),
        ]);
        let tar = tar_bytes(&[("a.bvh", &bvh[..3000]), ("inner.zip", &inner), ("c.txt", b"c")]);
        let tgz = gz(&tar);
        let limits = ArchiveLimits {
            max_member_bytes: 1 << 20,
            max_total_bytes: 8 << 20,
            ..ArchiveLimits::default()
        };
        let mut rng = Lcg(0x5eed);
        for (original, kind) in [
            (zip, ArchiveKind::Zip),
            (tar, ArchiveKind::Tar),
            (tgz, ArchiveKind::TarGz),
        ] {
            for round in 0..300 {
                let mut bytes = original.clone();
                for _ in 0..1 + rng.next() % 8 {
                    let at = (rng.next() as usize) % bytes.len();
                    bytes[at] ^= 1 << (rng.next() % 8);
                }
                if round % 10 == 0 {
                    let keep = (rng.next() as usize) % bytes.len();
                    bytes.truncate(keep);
                }
                let _ = walk_with(&bytes, kind, &limits);
            }
        }
    }
}
