//! Crawl stage: ROOT paths in, the list of motion files to index out.
//!
//! Walks every root with walkdir (symlinks are not followed, so a link loop cannot hang a run),
//! keeps `.bvh`, `.gltf` and `.glb` files (any letter case), and records entries it could not
//! read instead of stopping. The list is sorted by path, so every run sees the same order.

use std::path::{Path, PathBuf};

use crate::decode::Format;

/// One file to index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SourceFile {
    /// The ROOT argument it was found under, as given.
    pub root: String,
    /// Where to read it.
    pub path: PathBuf,
    /// The path as stored in the lake: ROOT joined with the path below it, '/'-separated.
    pub source_path: String,
    /// Which decoder reads it.
    pub format: Format,
    /// Size in bytes when crawled.
    pub size: u64,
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

/// Walks every root.
pub fn crawl(roots: &[PathBuf]) -> Result<Crawl, MissingRoot> {
    let mut crawl = Crawl::default();
    for root in roots {
        if std::fs::metadata(root).is_err() {
            return Err(MissingRoot(root.clone()));
        }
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
            let Some(format) = Format::from_path(entry.path()) else { continue };
            let size = match entry.metadata() {
                Ok(m) => m.len(),
                Err(e) => {
                    crawl.problems.push(CrawlProblem { root: root_name.clone(), path: display_path(entry.path()), message: e.to_string() });
                    continue;
                }
            };
            crawl.files.push(SourceFile {
                root: root_name.clone(),
                path: entry.path().to_path_buf(),
                source_path: display_path(entry.path()),
                format,
                size,
            });
        }
    }
    crawl.files.sort_by(|a, b| a.source_path.cmp(&b.source_path));
    crawl.files.dedup_by(|a, b| a.source_path == b.source_path);
    Ok(crawl)
}
