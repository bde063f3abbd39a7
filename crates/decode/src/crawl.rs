//! Crawl stage: ROOT paths in, the list of motion files to index out.
//!
//! Walks every root with walkdir (symlinks are not followed, so a link loop cannot hang a run),
//! keeps `.bvh`, `.gltf` and `.glb` files and `.zip`, `.tar`, `.tar.gz` and `.tgz` archives (any
//! letter case; archives are read in place by the index), and records entries it could not read
//! instead of stopping. The list is sorted by path, so every run sees the same order.
//!
//! Each file also gets its **identity**, `source_key`: the ROOT's own name joined with the path
//! below ROOT (`corpus/cmu/16_27.bvh` for ROOT `/mnt/mocap/corpus` or `../corpus` alike). It is
//! what sequence ids are made from, so an archive indexed from another mount point, another
//! machine or another working directory keeps every id. A ROOT given as `NAME=PATH` is named
//! NAME instead ([`Root`]), which keeps apart two archives whose directories share a name.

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
    /// The file's identity: [`root_name`] of ROOT joined with the path below ROOT ([`source_key`]).
    pub source_key: String,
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
    /// Its identity, as for a [`SourceFile`].
    pub source_key: String,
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

/// A ROOT that cannot be crawled: a usage error, not a bad file.
#[derive(Debug, thiserror::Error)]
pub enum RootError {
    /// The ROOT does not exist (or cannot be read).
    #[error("ROOT {} does not exist or cannot be read", .0.display())]
    Missing(PathBuf),
    /// Two ROOTs of one run have the same name but are different directories, so the
    /// identities of their files would collide.
    #[error(
        "ROOTs {} and {} are both named '{name}', and a file's identity is its ROOT's name and its path below it, \
         so their files would be taken for one another; give each its own name as NAME=PATH (for example \
         studio-a={} studio-b={})",
        .first.display(),
        .second.display(),
        .first.display(),
        .second.display()
    )]
    SameName {
        /// The shared name.
        name: String,
        /// The first ROOT with it.
        first: PathBuf,
        /// The second.
        second: PathBuf,
    },
}

/// The lake-facing spelling of a path: '/' separators on every platform.
pub fn display_path(path: &Path) -> String {
    path.to_string_lossy().replace('\\', "/")
}

/// A ROOT's name: its last component as given (`corpus` for `../shared/corpus/` and for
/// `/mnt/mocap/corpus`). A ROOT given as `.` or ending in `..` is resolved first, so `.` names the
/// working directory; a link given as ROOT is not followed, so a link is a way to rename one.
/// The file system's root has the empty name.
pub fn root_name(root: &Path) -> String {
    let last_normal = |p: &Path| match p.components().next_back() {
        Some(std::path::Component::Normal(name)) => Some(name.to_string_lossy().into_owned()),
        _ => None,
    };
    last_normal(root)
        .or_else(|| std::fs::canonicalize(root).ok().as_deref().and_then(last_normal))
        .or_else(|| std::env::current_dir().ok().filter(|_| root.as_os_str().is_empty()).as_deref().and_then(last_normal))
        .unwrap_or_default()
}

/// A file's identity from its ROOT's name and its path below ROOT ('/'-separated; empty when the
/// ROOT is the file itself, and `!/member` for a member of a ROOT that is an archive).
pub fn source_key(root_name: &str, below: &str) -> String {
    let below = below.trim_start_matches('/');
    if below.is_empty() || below.starts_with("!/") || root_name.is_empty() {
        format!("{root_name}{below}")
    } else {
        format!("{root_name}/{below}")
    }
}

/// A ROOT argument: where to crawl, and the name its files' identities start with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Root {
    /// Where to crawl.
    pub path: PathBuf,
    /// The name its files' identities start with.
    pub name: String,
}

impl Root {
    /// Reads a ROOT argument: `NAME=PATH` names the ROOT NAME when nothing exists at the whole
    /// argument and NAME is a plain name (letters, digits, `.`, `_`, `-`, not only dots);
    /// anything else is a path, named by [`root_name`].
    pub fn parse(arg: &Path) -> Root {
        let text = arg.to_string_lossy();
        let named = text.split_once('=').filter(|(name, _)| {
            !name.is_empty()
                && name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
                && !name.chars().all(|c| c == '.')
                && std::fs::symlink_metadata(arg).is_err()
        });
        match named {
            Some((name, path)) => Root { path: PathBuf::from(path), name: name.to_string() },
            None => Root { path: arg.to_path_buf(), name: root_name(arg) },
        }
    }
}

/// The identity of a row written before identities were recorded, from the ROOT and source
/// path it recorded: the same key a crawl of that ROOT gives today. A relative ROOT such as `.`
/// is resolved against the current directory, which is the best that is known of it.
pub fn recorded_source_key(root: &str, source_path: &str) -> String {
    let below = source_path.strip_prefix(root).filter(|rest| rest.is_empty() || rest.starts_with('/') || rest.starts_with("!/"));
    match below {
        Some(rest) => source_key(&root_name(Path::new(root)), rest),
        // Not under its ROOT (cannot happen for rows the crawl made): the path is all there is.
        None => source_path.to_string(),
    }
}

/// The first problem with the ROOTs, before anything is walked: one that does not exist, or two
/// different ones with the same name. The index stage's settings check the same way, so
/// `run --check` refuses what a run would.
pub fn check_roots(roots: &[PathBuf]) -> Result<(), RootError> {
    let parsed: Vec<Root> = roots.iter().map(|r| Root::parse(r)).collect();
    if let Some(root) = parsed.iter().find(|root| std::fs::metadata(&root.path).is_err()) {
        return Err(RootError::Missing(root.path.clone()));
    }
    let mut seen: Vec<(&Root, Option<PathBuf>)> = Vec::new();
    for root in &parsed {
        let real = std::fs::canonicalize(&root.path).ok();
        if let Some((first, _)) = seen.iter().find(|(r, real_r)| r.name == root.name && (real_r.is_none() || *real_r != real)) {
            return Err(RootError::SameName { name: root.name.clone(), first: first.path.clone(), second: root.path.clone() });
        }
        seen.push((root, real));
    }
    Ok(())
}

/// Walks every root.
pub fn crawl(roots: &[PathBuf]) -> Result<Crawl, RootError> {
    check_roots(roots)?;
    let mut crawl = Crawl::default();
    for Root { path: root, name } in roots.iter().map(|r| Root::parse(r)) {
        let root = root.as_path();
        let root_shown = display_path(root);
        let key = |path: &Path| source_key(&name, &display_path(path.strip_prefix(root).unwrap_or(path)));
        for entry in walkdir::WalkDir::new(root).follow_links(false).sort_by_file_name() {
            let entry = match entry {
                Ok(e) => e,
                Err(e) => {
                    crawl.problems.push(CrawlProblem {
                        root: root_shown.clone(),
                        path: e.path().map(display_path).unwrap_or_else(|| root_shown.clone()),
                        source_key: e.path().map(key).unwrap_or_else(|| name.clone()),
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
                    crawl.problems.push(CrawlProblem {
                        root: root_shown.clone(),
                        path: display_path(entry.path()),
                        source_key: key(entry.path()),
                        message: e.to_string(),
                    });
                    continue;
                }
            };
            crawl.files.push(SourceFile {
                root: root_shown.clone(),
                path: entry.path().to_path_buf(),
                source_path: display_path(entry.path()),
                source_key: key(entry.path()),
                kind,
                size,
                mtime,
            });
        }
    }
    // One file met twice (a ROOT given twice, or spelled two ways) is indexed once.
    crawl.files.sort_by(|a, b| a.source_key.cmp(&b.source_key).then_with(|| a.source_path.cmp(&b.source_path)));
    crawl.files.dedup_by(|a, b| a.source_key == b.source_key);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_root_is_named_by_its_last_component_however_it_is_spelled() {
        assert_eq!(root_name(Path::new("../shared/corpus")), "corpus");
        assert_eq!(root_name(Path::new("/mnt/mocap/corpus/")), "corpus");
        assert_eq!(root_name(Path::new("corpus/./")), "corpus");
        assert_eq!(root_name(Path::new("a/b.bvh")), "b.bvh");
        let here = std::env::current_dir().unwrap();
        let here_name = here.file_name().unwrap().to_string_lossy().into_owned();
        assert_eq!(root_name(Path::new(".")), here_name, "'.' is the working directory");
        assert_eq!(root_name(&here.join("src/..")), here_name);
        assert_eq!(root_name(Path::new("/")), "");
    }

    #[test]
    fn identities_join_the_root_name_and_the_path_below() {
        assert_eq!(source_key("corpus", "cmu/16_27.bvh"), "corpus/cmu/16_27.bvh");
        assert_eq!(source_key("corpus", "/cmu/16_27.bvh"), "corpus/cmu/16_27.bvh");
        assert_eq!(source_key("a.bvh", ""), "a.bvh", "a ROOT that is the file");
        assert_eq!(source_key("a.zip", "!/m.bvh"), "a.zip!/m.bvh", "a member of a ROOT that is an archive");
        assert_eq!(source_key("", "x/y.bvh"), "x/y.bvh", "under the file system's root");
        // Old rows: what the ROOT was, and the path under it.
        assert_eq!(recorded_source_key("../shared/corpus", "../shared/corpus/cmu/1.bvh"), "corpus/cmu/1.bvh");
        assert_eq!(recorded_source_key("/abs/corpus", "/abs/corpus/a.tar!/b/c.bvh"), "corpus/a.tar!/b/c.bvh");
        assert_eq!(recorded_source_key("x/a.zip", "x/a.zip!/m.bvh"), "a.zip!/m.bvh");
        assert_eq!(recorded_source_key("x/a.bvh", "x/a.bvh"), "a.bvh");
        assert_eq!(recorded_source_key("corp", "corpus/a.bvh"), "corpus/a.bvh", "not under the ROOT: a prefix of the name is not the ROOT");
    }

    #[test]
    fn a_crawl_gives_every_file_its_identity_and_refuses_two_roots_of_one_name() {
        let tmp = tempfile::tempdir().unwrap();
        for dir in ["a/mocap/sub", "b/mocap"] {
            std::fs::create_dir_all(tmp.path().join(dir)).unwrap();
        }
        std::fs::write(tmp.path().join("a/mocap/sub/x.bvh"), "HIERARCHY").unwrap();
        std::fs::write(tmp.path().join("b/mocap/y.bvh"), "HIERARCHY").unwrap();
        let found = crawl(&[tmp.path().join("a/mocap")]).unwrap();
        let keys: Vec<&str> = found.files.iter().map(|f| f.source_key.as_str()).collect();
        assert_eq!(keys, ["mocap/sub/x.bvh"]);
        let file = crawl(&[tmp.path().join("a/mocap/sub/x.bvh")]).unwrap();
        assert_eq!(file.files[0].source_key, "x.bvh");
        match crawl(&[tmp.path().join("a/mocap"), tmp.path().join("b/mocap")]) {
            Err(RootError::SameName { name, .. }) => assert_eq!(name, "mocap"),
            other => panic!("two ROOTs named mocap: {other:?}"),
        }
        let twice = crawl(&[tmp.path().join("a/mocap"), tmp.path().join("a/../a/mocap/")]).unwrap();
        assert_eq!(twice.files.len(), 1, "one directory spelled two ways is crawled once");
        // Named, the two archives called mocap are two archives.
        let arg = |name: &str, dir: &str| PathBuf::from(format!("{name}={}", tmp.path().join(dir).display()));
        let named = crawl(&[arg("studio-a", "a/mocap"), arg("studio-b", "b/mocap")]).unwrap();
        let keys: Vec<&str> = named.files.iter().map(|f| f.source_key.as_str()).collect();
        assert_eq!(keys, ["studio-a/sub/x.bvh", "studio-b/y.bvh"]);
        assert_eq!(named.files[0].root, crate::crawl::display_path(&tmp.path().join("a/mocap")), "root is where, the key says what");
    }

    #[test]
    fn name_equals_path_names_a_root_unless_the_whole_argument_is_a_path() {
        let tmp = tempfile::tempdir().unwrap();
        let odd = tmp.path().join("x=y");
        std::fs::create_dir_all(&odd).unwrap();
        assert_eq!(Root::parse(&odd), Root { path: odd.clone(), name: "x=y".into() }, "a directory called x=y is a path");
        let named = Root::parse(Path::new("cmu-2024=/mnt/mocap/cmu"));
        assert_eq!(named, Root { path: PathBuf::from("/mnt/mocap/cmu"), name: "cmu-2024".into() });
        assert_eq!(Root::parse(Path::new("a/b=c")).name, "b=c", "a name has no '/': the argument is a path");
        assert_eq!(Root::parse(Path::new("..=x")).name, "..=x", "dots alone are not a name");
        assert!(matches!(check_roots(&[PathBuf::from("n=/nope/at/all")]), Err(RootError::Missing(p)) if p == Path::new("/nope/at/all")));
    }
}
