//! Crawl stage: ROOT paths in, the list of motion files to index out.
//!
//! Walks every root with walkdir (symlinks are not followed, so a link loop cannot hang a run),
//! keeps `.bvh`, `.gltf` and `.glb` files and `.zip`, `.tar`, `.tar.gz` and `.tgz` archives (any
//! letter case; archives are read in place by the index), and records entries it could not read
//! instead of stopping. The list is sorted by path, so every run sees the same order.

use std::path::{Path, PathBuf};

use crate::archive::ArchiveKind;
use crate::decode::Format;

/// What a crawled file is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceKind {
    /// A motion file a decoder reads.
    Motion(Format),
    /// An archive whose motion members are read in place.
    Archive(ArchiveKind),
}

impl SourceKind {
    /// The kind a path's name says (case-insensitive), if motionlake reads it.
    pub fn from_path(path: &Path) -> Option<SourceKind> {
        Format::from_path(path).map(SourceKind::Motion).or_else(|| ArchiveKind::from_path(path).map(SourceKind::Archive))
    }

    /// As stored in `sequences.format`: 'bvh', 'gltf', or the archive kind ('zip', 'tar', 'tar.gz').
    pub fn as_str(self) -> &'static str {
        match self {
            SourceKind::Motion(f) => f.as_str(),
            SourceKind::Archive(a) => a.as_str(),
        }
    }
}

/// One file to index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceFile {
    /// The ROOT argument it was found under, as given.
    pub root: String,
    /// Where to read it.
    pub path: PathBuf,
    /// The path as stored in the lake: ROOT joined with the path below it, '/'-separated.
    pub source_path: String,
    /// Which decoder (or archive reader) reads it.
    pub kind: SourceKind,
    /// Size in bytes when crawled.
    pub size: u64,
    /// Modification time when crawled, nanoseconds since the Unix epoch (0 when unknown).
    pub mtime: i64,
}

/// A directory entry the walk could not read (permissions, vanished files).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CrawlProblem {
    /// The ROOT being walked.
    pub root: String,
    /// The entry, as far as it is known.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

/// The result of walking all roots.
#[derive(Debug, Clone, Default)]
pub struct Crawl {
    /// Files to index, sorted by `source_path`.
    pub files: Vec<SourceFile>,
    /// Entries that could not be read.
    pub problems: Vec<CrawlProblem>,
}

impl Crawl {
    /// Total size of all files.
    pub fn total_bytes(&self) -> u64 {
        self.files.iter().map(|f| f.size).sum()
    }
}

/// A root that does not exist is a usage error, not a bad file.
#[derive(Debug, thiserror::Error)]
#[error("ROOT {0} does not exist or cannot be read")]
pub struct MissingRoot(pub PathBuf);

/// The lake-facing spelling of a path: '/' separators on every platform.
pub fn display_path(path: &Path) -> String {
    path.to_string_lossy().replace('\\', "/")
}

/// The first root that does not exist (or cannot be read), before anything is walked; the
/// index stage's settings check the same way, so `run --check` refuses what a run would.
pub fn check_roots(roots: &[PathBuf]) -> Result<(), MissingRoot> {
    match roots.iter().find(|root| std::fs::metadata(root).is_err()) {
        Some(root) => Err(MissingRoot(root.clone())),
        None => Ok(()),
    }
}

/// Walks every root.
pub fn crawl(roots: &[PathBuf]) -> Result<Crawl, MissingRoot> {
    check_roots(roots)?;
    let mut crawl = Crawl::default();
    for root in roots {
        let root_name = display_path(root);
        for entry in walkdir::WalkDir::new(root).follow_links(false).sort_by_file_name() {
            let entry = match entry {
                Ok(e) => e,
                Err(e) => {
                    crawl.problems.push(CrawlProblem {
                        root: root_name.clone(),
                        path: e.path().map(display_path).unwrap_or_else(|| root_name.clone()),
                        message: e.to_string(),
                    });
                    continue;
                }
            };
            if !entry.file_type().is_file() {
                continue;
            }
            let Some(kind) = SourceKind::from_path(entry.path()) else { continue };
            let (size, mtime) = match entry.metadata() {
                Ok(m) => (m.len(), mtime_ns(&m)),
                Err(e) => {
                    crawl.problems.push(CrawlProblem { root: root_name.clone(), path: display_path(entry.path()), message: e.to_string() });
                    continue;
                }
            };
            crawl.files.push(SourceFile {
                root: root_name.clone(),
                path: entry.path().to_path_buf(),
                source_path: display_path(entry.path()),
                kind,
                size,
                mtime,
            });
        }
    }
    crawl.files.sort_by(|a, b| a.source_path.cmp(&b.source_path));
    crawl.files.dedup_by(|a, b| a.source_path == b.source_path);
    Ok(crawl)
}

/// A file's modification time in nanoseconds since the Unix epoch (0 when the platform has none).
pub fn mtime_ns(meta: &std::fs::Metadata) -> i64 {
    meta.modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}
