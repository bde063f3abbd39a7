//! The readers every archive walk reads through: byte counting, the shared byte budget and
//! ratio checks (`Meter`), and the errors they carry inside `io::Error`.

use std::io::{self, Read, Seek, SeekFrom};

use super::*;


/// Errors raised by this module's own readers, carried inside `io::Error` through the zip, gzip
/// and tar layers and recognised on the way out.
#[derive(Debug, thiserror::Error)]
pub(super) enum StreamError {
    /// The outer file could not be read (an I/O failure, not a corrupt archive).
    #[error("reading the archive failed: {0}")]
    Source(String),
    /// A `.tar.gz` stream expands too much.
    #[error("compression ratio {ratio}:1 exceeds max_ratio = {max} (gzip bomb?) after {produced} bytes uncompressed; reading stopped")]
    Ratio {
        /// Uncompressed bytes per compressed byte so far.
        ratio: u64,
        /// The limit.
        max: u64,
        /// Uncompressed bytes so far.
        produced: u64,
    },
    /// GNU long names or pax records before one member are too long to hold in memory.
    #[error("tar extension headers (long names, pax records) before one member exceed {EXTENSION_ALLOWANCE} bytes; reading stopped")]
    Extensions,
}

/// This module's error inside `e`, looking through the zip crate's wrapping too.
pub(super) fn stream_error(e: &io::Error) -> Option<&StreamError> {
    let inner = e.get_ref()?;
    if let Some(found) = inner.downcast_ref::<StreamError>() {
        return Some(found);
    }
    match inner.downcast_ref::<ZipError>() {
        Some(ZipError::Io(wrapped)) => wrapped.get_ref()?.downcast_ref::<StreamError>(),
        _ => None,
    }
}

/// An I/O error of the outer file, if `e` is one.
pub(super) fn source_failure(e: &io::Error) -> Option<ArchiveError> {
    match stream_error(e) {
        Some(StreamError::Source(m)) => Some(ArchiveError::Io(format!("reading the archive failed: {m}"))),
        _ => None,
    }
}

/// Classifies an error that ends a tar stream: the file's I/O, one of our limits, or corruption
/// (described by `context`).
pub(super) fn stream_failure(e: io::Error, context: impl FnOnce() -> String) -> ArchiveError {
    match stream_error(&e) {
        Some(StreamError::Source(m)) => ArchiveError::Io(format!("reading the archive failed: {m}")),
        Some(limit) => ArchiveError::Limit(limit.to_string()),
        None => ArchiveError::Corrupt(format!("{}: {e}", context())),
    }
}

/// The outer file. Its errors are tagged so that, after passing through the zip, gzip and tar
/// layers, they become [`ArchiveError::Io`] rather than [`ArchiveError::Corrupt`].
pub(super) struct Source<R>(pub(super) R);

/// Tags an I/O error of the outer file (leaving `Interrupted` alone, which callers retry).
pub(super) fn tag_source(e: io::Error) -> io::Error {
    if e.kind() == io::ErrorKind::Interrupted {
        return e;
    }
    io::Error::new(e.kind(), StreamError::Source(e.to_string()))
}

impl<R: Read> Read for Source<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0.read(buf).map_err(tag_source)
    }
}

impl<R: Seek> Seek for Source<R> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.0.seek(pos).map_err(tag_source)
    }
}

/// Counts the compressed bytes a gzip decoder consumes.
pub(super) struct Counted<R> {
    /// The compressed stream.
    pub(super) inner: R,
    /// Bytes read from it so far.
    pub(super) count: Rc<Cell<u64>>,
}

impl<R: Read> Read for Counted<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.count.set(self.count.get().saturating_add(n as u64));
        Ok(n)
    }
}

/// What the tar layer has read, shared between [`Metered`] (under `tar::Archive`) and the walk.
pub(super) struct Meter {
    /// Bytes the tar layer may still read before it must have handed over the next member; the
    /// walk opens this wide while it reads a member itself.
    pub(super) allowance: Cell<u64>,
    /// Bytes handed to the tar layer so far (uncompressed, for `.tar.gz`).
    pub(super) produced: Cell<u64>,
    /// For `.tar.gz`: compressed bytes the decoder has consumed so far.
    pub(super) compressed: Option<Rc<Cell<u64>>>,
    /// The ratio limit for `compressed`.
    pub(super) max_ratio: u64,
}

impl Meter {
    /// A meter for one tar stream, with room for the first member's headers.
    pub(super) fn new(compressed: Option<Rc<Cell<u64>>>, max_ratio: u64) -> Rc<Meter> {
        Rc::new(Meter {
            allowance: Cell::new(EXTENSION_ALLOWANCE),
            produced: Cell::new(0),
            compressed,
            max_ratio,
        })
    }
}

/// The reader under `tar::Archive`: enforces the [`Meter`]'s allowance (so a multi-gigabyte GNU
/// long name cannot be buffered) and, for `.tar.gz`, the stream's compression ratio.
pub(super) struct Metered<R> {
    /// The tar stream (decompressed already for `.tar.gz`).
    pub(super) inner: R,
    /// Shared with the walk.
    pub(super) meter: Rc<Meter>,
}

impl<R: Read> Read for Metered<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        let meter = &self.meter;
        let allowance = meter.allowance.get();
        if allowance == 0 {
            return Err(io::Error::other(StreamError::Extensions));
        }
        let want = buf.len().min(usize::try_from(allowance).unwrap_or(usize::MAX));
        let n = self.inner.read(&mut buf[..want])?;
        meter.allowance.set(allowance.saturating_sub(n as u64));
        let produced = meter.produced.get().saturating_add(n as u64);
        meter.produced.set(produced);
        if let Some(compressed) = &meter.compressed {
            let compressed = compressed.get();
            if produced > RATIO_GRACE && produced > meter.max_ratio.saturating_mul(compressed) {
                let ratio = produced / compressed.max(1);
                return Err(io::Error::other(StreamError::Ratio {
                    ratio,
                    max: meter.max_ratio,
                    produced,
                }));
            }
        }
        Ok(n)
    }
}

impl<R: Seek> Seek for Metered<R> {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        // Skipped data is not buffered, so seeking needs no allowance.
        self.inner.seek(pos)
    }
}
