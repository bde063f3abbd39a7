//! Decode stage: file bytes in, [`Take`]s out.
//!
//! - [`bvh`]: the project's own BVH reader (one take per file).
//! - [`gltf`]: glTF 2.0 and GLB through the `gltf` crate (one take per animation).
//!
//! Decoders never panic on input and never allocate from a declared size before bounding it by
//! [`Limits`]; every failure is a [`DecodeError`] carrying a kind (for grouping in reports) and,
//! for text formats, a 1-based line number.

pub mod bvh;
pub mod gltf;

use std::fmt;
use std::path::Path;

use crate::limits::Limits;
use crate::motion::Take;

/// The input formats motionlake reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Biovision Hierarchy text files (`.bvh`).
    Bvh,
    /// glTF 2.0, JSON (`.gltf`) or binary (`.glb`).
    Gltf,
}

impl Format {
    /// The format a path's extension names (case-insensitive), if motionlake reads it.
    pub fn from_path(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "bvh" => Some(Format::Bvh),
            "gltf" | "glb" => Some(Format::Gltf),
            _ => None,
        }
    }

    /// The lowercase name stored in `sequences.format`.
    pub fn as_str(self) -> &'static str {
        match self {
            Format::Bvh => "bvh",
            Format::Gltf => "gltf",
        }
    }
}

/// Why a file could not be decoded, grouped for summaries and reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// The file could not be read.
    Io,
    /// The file has no content.
    Empty,
    /// The bytes are not text of the expected format (binary, gzip, wrong magic).
    NotThisFormat,
    /// The structure is malformed: unbalanced braces, unexpected keywords, bad channel lists.
    Syntax,
    /// A value is not a finite number, or there are fewer values than declared.
    BadNumber,
    /// A declared or actual size exceeds a configured limit.
    Limit,
    /// Valid but outside what motionlake supports (for example a sampler it cannot read).
    Unsupported,
    /// The file holds no animation to make a take from.
    NoAnimation,
    /// The file holds no skin (skeleton) the animation drives.
    NoSkeleton,
    /// An archive member's name leaves the archive (`../`, absolute): not read.
    UnsafePath,
    /// An archive (or one of its members) is damaged.
    CorruptArchive,
}

impl ErrorKind {
    /// The snake_case name stored in `sequences.error_kind`.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorKind::Io => "io",
            ErrorKind::Empty => "empty",
            ErrorKind::NotThisFormat => "not_this_format",
            ErrorKind::Syntax => "syntax",
            ErrorKind::BadNumber => "bad_number",
            ErrorKind::Limit => "limit",
            ErrorKind::Unsupported => "unsupported",
            ErrorKind::NoAnimation => "no_animation",
            ErrorKind::NoSkeleton => "no_skeleton",
            ErrorKind::UnsafePath => "unsafe_path",
            ErrorKind::CorruptArchive => "corrupt_archive",
        }
    }
}

/// A decoding failure: what kind, where (line, for text formats), and a message for people.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodeError {
    /// The group this failure belongs to.
    pub kind: ErrorKind,
    /// 1-based line number in a text format, when known.
    pub line: Option<usize>,
    /// What went wrong, naming the joint or value where possible.
    pub message: String,
}

impl DecodeError {
    /// An error without a line number.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        DecodeError { kind, line: None, message: message.into() }
    }

    /// An error at a 1-based line.
    pub fn at_line(kind: ErrorKind, line: usize, message: impl Into<String>) -> Self {
        DecodeError { kind, line: Some(line), message: message.into() }
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

impl std::error::Error for DecodeError {}

/// Options that change how files are decoded (not what is read).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DecodeOptions {
    /// Frame rate at which glTF animations are sampled.
    pub gltf_fps: f64,
    /// Size bounds applied before allocating.
    pub limits: Limits,
    /// Refuse what is otherwise kept with a warning: a BVH file that ends inside its last
    /// declared frame ([`bvh::decode_strict`]).
    pub strict: bool,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        DecodeOptions { gltf_fps: 30.0, limits: Limits::default(), strict: false }
    }
}

/// Decodes one file's bytes. `path` locates external glTF buffers (relative URIs).
pub fn decode(format: Format, bytes: &[u8], path: &Path, options: &DecodeOptions) -> Result<Vec<Take>, DecodeError> {
    match format {
        Format::Bvh => bvh_take(bytes, options).map(|t| vec![t]),
        Format::Gltf => gltf::decode(bytes, path, options),
    }
}

fn bvh_take(bytes: &[u8], options: &DecodeOptions) -> Result<Take, DecodeError> {
    if options.strict {
        bvh::decode_strict(bytes, &options.limits)
    } else {
        bvh::decode(bytes, &options.limits)
    }
}

/// Decodes bytes that are not a file of their own (an archive member): as [`decode`], but a glTF
/// must carry its buffers.
pub fn decode_member(format: Format, bytes: &[u8], options: &DecodeOptions) -> Result<Vec<Take>, DecodeError> {
    match format {
        Format::Bvh => bvh_take(bytes, options).map(|t| vec![t]),
        Format::Gltf => gltf::decode_in_memory(bytes, options),
    }
}
