//! The lake: a directory of Parquet tables, published atomically.
//!
//! Layout (the contract other tools rely on):
//! ```text
//! DIR/<table>/*.parquet                      every table, readable by glob (DuckDB, pyarrow, polars)
//! DIR/<table>  ->  .lake/current/<table>     each table directory is a symlink into the current snapshot
//! DIR/.lake/current  ->  snapshots/<run>     the one pointer a publication swaps
//! DIR/.lake/CURRENT                          the run id of the last published snapshot (for people)
//! DIR/.lake/lock                             held (flock) by the one process writing a snapshot
//! DIR/.lake/readers                          shared flock of pinned readers (old snapshots stay)
//! DIR/.lake/staging/<run>/                   an index run's private staging (owner: <run>.owner)
//! DIR/.lake/snapshots/<run>/.version         the snapshot's publication number (1, 2, ...)
//! ```
//! A snapshot is a complete version of the lake: every table, new part files written by its run
//! and the untouched ones hard-linked from the previous snapshot. A run writes into a fresh
//! snapshot directory nobody reads yet, each file under a temporary name renamed when complete.
//! Publishing swaps `.lake/current` with one `rename`, which is atomic: a reader sees the whole old
//! lake or the whole new one, never half a run. A crash before the swap leaves the previous lake
//! untouched; the orphaned snapshot is removed by the next run.
//!
//! Concurrency (see ARCHITECTURE.md, "Two writers, one lake"):
//! - Writers take `.lake/lock` ([`Lake::lock`]) *before they read* what they will replace, and
//!   hold it to the publication, so no writer publishes over rows it never saw. The kernel drops
//!   the lock of a killed process. A writer that must wait says so once, naming the holder (the
//!   lock file records its pid, command and start), and gives up after [`set_lock_timeout`].
//! - `index` stages outside the lock, in a directory private to its run, and takes the lock only
//!   to commit.
//! - Readers that want one consistent version of several tables pin the published snapshot
//!   ([`Lake::pinned`]): they hold a shared lock on `.lake/readers`, and old snapshots are only
//!   removed while no pinned reader exists.
//!
//! Input: Arrow record batches matching the table's schema ([`schema`]). Output: Parquet files
//! (zstd; floats byte-stream-split in LZ4; image bytes raw) plus the published symlinks.

pub mod clock;
pub mod compact;
pub mod manifest;
pub mod read;
pub mod retract;
pub mod runs;
pub mod schema;
pub mod tables;

use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};

use arrow_array::RecordBatch;
use arrow_schema::SchemaRef;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::{EnabledStatistics, WriterProperties, WriterPropertiesBuilder};
use parquet::schema::types::ColumnPath;

pub use schema::TableSchema;

/// Hidden directory inside the lake that holds snapshots and bookkeeping.
pub const META_DIR: &str = ".lake";
/// Marker present in a snapshot directory while its run is still writing; holds the writer's pid.
const INCOMPLETE: &str = ".incomplete";

/// What can go wrong writing the lake. Any of these makes the run fail (exit status non-zero).
#[derive(Debug, thiserror::Error)]
pub enum LakeError {
    /// A filesystem operation failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The path it was done to.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// Encoding or decoding a Parquet file failed.
    #[error("{path}: {source}")]
    Parquet {
        /// The part file.
        path: PathBuf,
        /// The encoder's error.
        source: parquet::errors::ParquetError,
    },
    /// A table path exists but is not one of ours (a plain directory or file).
    #[error("{0} exists and is not a motionlake table link; move it away or choose another --lake")]
    NotOurs(PathBuf),
    /// A published table does not have the shape its schema promises.
    #[error("table '{table}' is corrupt: {message}")]
    Corrupt {
        /// The table.
        table: String,
        /// What is wrong.
        message: String,
    },
    /// This process already writes a snapshot of this lake (a bug: it would wait for itself).
    #[error("{0} is already being written by this process")]
    Nested(PathBuf),
    /// The write lock was not free within the lock timeout ([`set_lock_timeout`]).
    #[error("gave up waiting for the lake's lock after {waited_s:.1} s: {path} is held by {holder}; raise --lock-timeout or wait for that run")]
    LockTimeout {
        /// The lock file.
        path: PathBuf,
        /// Who holds it, as its lock file says.
        holder: String,
        /// Seconds waited.
        waited_s: f64,
    },
    /// A lock of one lake was offered to a snapshot of another (a bug in the caller).
    #[error("the write lock given for {given} does not belong to the lake at {lake}")]
    ForeignLock {
        /// The lake the lock was taken on.
        given: PathBuf,
        /// The lake the snapshot was for.
        lake: PathBuf,
    },
    /// A batch does not match the table's schema (a bug, reported instead of writing bad files).
    #[error("batch for table '{table}' does not match schemas/{table}.toml")]
    SchemaMismatch {
        /// The table.
        table: String,
    },
}

fn io_err<'a>(op: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> LakeError + 'a {
    move |source| LakeError::Io { op, path: path.to_path_buf(), source }
}

/// A lake directory.
#[derive(Debug, Clone)]
pub struct Lake {
    root: PathBuf,
    /// Where table directories are read from: `root` (through the table links), or one
    /// snapshot's directory for a pinned reader.
    tables: PathBuf,
    /// A pinned reader's shared lock on `.lake/readers`, released when the last clone drops.
    _reader: Option<std::sync::Arc<File>>,
}

impl Lake {
    /// Opens (creating if needed) the lake at `root`.
    pub fn open(root: &Path) -> Result<Lake, LakeError> {
        let meta = root.join(META_DIR).join("snapshots");
        fs::create_dir_all(&meta).map_err(io_err("creating", &meta))?;
        Ok(Lake { root: root.to_path_buf(), tables: root.to_path_buf(), _reader: None })
    }

    /// The lake directory.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The directory of a table, as readers glob it (`<root>/<table>`), or inside the pinned
    /// snapshot for a [`Lake::pinned`] reader.
    pub fn table_dir(&self, table: &str) -> PathBuf {
        self.tables.join(table)
    }

    /// This lake as it is published now, for reading several tables from one version while
    /// writers publish new ones.
    ///
    /// The returned reader sees the snapshot that was current when it was made, until it (and
    /// every clone) is dropped; snapshots are not removed while such a reader exists. A lake
    /// with nothing published yet is returned as it is.
    pub fn pinned(&self) -> Result<Lake, LakeError> {
        let meta = self.root.join(META_DIR);
        let path = meta.join(READERS);
        let file = open_lock_file(&path).map_err(io_err("opening", &path))?;
        // Shared before resolving `current`: a collector holds the lock exclusively while it
        // removes snapshots, so the one resolved below cannot vanish under this reader.
        flock(&file, libc::LOCK_SH).map_err(io_err("locking", &path))?;
        let Some(run) = self.current_run() else { return Ok(self.clone()) };
        Ok(Lake { root: self.root.clone(), tables: meta.join("snapshots").join(run), _reader: Some(std::sync::Arc::new(file)) })
    }

    /// The same lake read through its live table links: the writers' view, right under the
    /// write lock (no publication can happen while it is held).
    pub fn live(&self) -> Lake {
        Lake { root: self.root.clone(), tables: self.root.clone(), _reader: None }
    }

    /// A run id no snapshot of this lake has used yet ([`clock::new_run_id`], with a suffix
    /// when one process starts two runs in one millisecond).
    pub fn fresh_run_id(&self) -> String {
        let base = clock::new_run_id();
        let snapshots = self.root.join(META_DIR).join("snapshots");
        (0..).map(|k| if k == 0 { base.clone() } else { format!("{base}.{k}") }).find(|id| !snapshots.join(id).exists()).unwrap_or(base)
    }

    /// Takes the lake's write lock, waiting for another writer to publish (see
    /// [`set_lock_timeout`]). Hold it from the first read of what a run will replace to
    /// [`Lake::begin_snapshot_locked`] and its publication.
    pub fn lock(&self) -> Result<WriteLock, LakeError> {
        WriteLock::acquire(&self.root)
    }

    /// Part files currently published for a table, sorted by name.
    pub fn table_files(&self, table: &str) -> Result<Vec<PathBuf>, LakeError> {
        let dir = self.table_dir(table);
        if !dir.exists() {
            return Ok(Vec::new());
        }
        let mut files: Vec<PathBuf> = fs::read_dir(&dir)
            .map_err(io_err("listing", &dir))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
            .collect();
        files.sort();
        Ok(files)
    }

    /// Reads every published part file of a table into record batches.
    pub fn read_table(&self, table: &str) -> Result<Vec<RecordBatch>, LakeError> {
        let mut batches = Vec::new();
        for path in self.table_files(table)? {
            for batch in file_batches(&path)? {
                batches.push(batch?);
            }
        }
        Ok(batches)
    }

    /// Reads only `columns` of a table, part files in parallel (on the current rayon pool); the
    /// batches come in part-file order. A column the table does not have is an error.
    pub fn read_columns(&self, table: &str, columns: &[&str]) -> Result<Vec<RecordBatch>, LakeError> {
        use rayon::prelude::*;
        let files = self.table_files(table)?;
        let per_file: Vec<Result<Vec<RecordBatch>, LakeError>> = files.par_iter().map(|path| projected_batches(path, table, columns)).collect();
        let mut batches = Vec::new();
        for file in per_file {
            batches.extend(file?);
        }
        Ok(batches)
    }

    /// Starts a snapshot for `run_id` that will replace `tables` when published.
    ///
    /// Waits for the lake's write lock. Every other published table is carried into the snapshot
    /// unchanged; `tables` start empty (callers carry over what they keep).
    pub fn begin_snapshot(&self, run_id: &str, tables: &[&str]) -> Result<Snapshot, LakeError> {
        self.check_links(tables)?;
        let lock = self.lock()?;
        self.begin_snapshot_locked(lock, run_id, tables)
    }

    fn check_links(&self, tables: &[&str]) -> Result<(), LakeError> {
        for table in tables {
            let link = self.root.join(table);
            if let Ok(meta) = fs::symlink_metadata(&link) {
                if !meta.file_type().is_symlink() {
                    return Err(LakeError::NotOurs(link));
                }
            }
        }
        Ok(())
    }

    /// [`Lake::begin_snapshot`] under a lock this run already holds (taken before it read the
    /// rows it replaces).
    pub fn begin_snapshot_locked(&self, lock: WriteLock, run_id: &str, tables: &[&str]) -> Result<Snapshot, LakeError> {
        if lock.key != canonical(&self.root) {
            return Err(LakeError::ForeignLock { given: lock.key.clone(), lake: self.root.clone() });
        }
        self.check_links(tables)?;
        // Carry-over reads the published lake, never a pinned reader's older version.
        let live = self.live();
        let dir = self.root.join(META_DIR).join("snapshots").join(run_id);
        fs::create_dir_all(&dir).map_err(io_err("creating", &dir))?;
        let marker = dir.join(INCOMPLETE);
        fs::write(&marker, std::process::id().to_string()).map_err(io_err("writing", &marker))?;
        let mut all: Vec<String> = tables.iter().map(|t| t.to_string()).collect();
        for table in tables {
            let t = dir.join(table);
            fs::create_dir_all(&t).map_err(io_err("creating", &t))?;
        }
        let snapshot = Snapshot { lake: live.clone(), run_id: run_id.to_string(), dir, tables: Vec::new(), _lock: lock };
        for table in live.published_tables()? {
            if tables.contains(&table.as_str()) {
                continue;
            }
            let t = snapshot.dir.join(&table);
            fs::create_dir_all(&t).map_err(io_err("creating", &t))?;
            snapshot.carry_over(&table, &live.table_files(&table)?)?;
            all.push(table);
        }
        Ok(Snapshot { tables: all, ..snapshot })
    }

    /// Names of the tables currently published (table links that resolve), sorted.
    pub fn published_tables(&self) -> Result<Vec<String>, LakeError> {
        let mut names = Vec::new();
        let pinned = self.tables != self.root;
        for entry in fs::read_dir(&self.tables).map_err(io_err("listing", &self.tables))?.flatten() {
            let path = entry.path();
            let is_link = pinned || fs::symlink_metadata(&path).is_ok_and(|m| m.file_type().is_symlink());
            let name = entry.file_name().to_string_lossy().into_owned();
            if is_link && !name.starts_with('.') && path.is_dir() {
                names.push(name);
            }
        }
        names.sort();
        Ok(names)
    }

    /// The publication number of the snapshot this reader sees: 1 for a lake's first
    /// publication, one more for each after it, 0 when nothing is published (or for a lake
    /// published before versions were counted, until its next publication).
    ///
    /// Every publication happens under the write lock, so the numbers of one lake are unique and
    /// in publication order: copies of the lake elsewhere (`motionlake delta push`) use it to
    /// tell a newer version from an older one.
    pub fn version(&self) -> u64 {
        let dir = if self.tables == self.root { self.root.join(META_DIR).join(CURRENT_LINK) } else { self.tables.clone() };
        fs::read_to_string(dir.join(VERSION_FILE)).ok().and_then(|s| s.trim().parse().ok()).unwrap_or(0)
    }

    /// Numbers the published snapshot if a motionlake from before version numbers published it
    /// (it becomes version 1), and returns the published version. Takes the write lock briefly;
    /// the snapshot's tables are not touched.
    pub fn ensure_version(&self) -> Result<u64, LakeError> {
        let live = self.live();
        if live.version() > 0 || live.current_run().is_none() {
            return Ok(live.version());
        }
        let _lock = self.lock()?;
        let version = live.version();
        if version > 0 {
            return Ok(version);
        }
        let dir = self.root.join(META_DIR).join(CURRENT_LINK);
        write_atomic(&dir.join(VERSION_FILE), b"1")?;
        sync_dir(&dir)?;
        Ok(1)
    }

    /// The run id of the snapshot this reader sees: the pinned one, or for a live lake the
    /// published one.
    pub fn snapshot_run(&self) -> Option<String> {
        if self.tables == self.root {
            return self.current_run();
        }
        self.tables.file_name().map(|n| n.to_string_lossy().into_owned())
    }

    /// The run id of the published snapshot, if any.
    pub fn current_run(&self) -> Option<String> {
        let target = fs::read_link(self.root.join(META_DIR).join(CURRENT_LINK)).ok()?;
        target.file_name().map(|n| n.to_string_lossy().into_owned())
    }

    /// Removes snapshots no table links to, skipping those a live process is still writing.
    pub fn collect_garbage(&self) -> Result<usize, LakeError> {
        let snapshots = self.root.join(META_DIR).join("snapshots");
        let mut live = std::collections::HashSet::new();
        if let Some(run) = self.current_run() {
            live.insert(std::ffi::OsString::from(run));
        }
        // Table links of lakes written before `.lake/current` existed point into a snapshot directly.
        for entry in fs::read_dir(&self.root).map_err(io_err("listing", &self.root))?.flatten() {
            if let Ok(target) = fs::read_link(entry.path()) {
                if let Some(run) = target.parent().and_then(|p| p.file_name()) {
                    live.insert(run.to_os_string());
                }
            }
        }
        // Pinned readers may be reading a retired snapshot: while one holds `.lake/readers`,
        // only never-published (incomplete) snapshots go; the retired ones go at a later run.
        let readers_path = self.root.join(META_DIR).join(READERS);
        let readers = open_lock_file(&readers_path).map_err(io_err("opening", &readers_path))?;
        let no_readers = flock(&readers, libc::LOCK_EX | libc::LOCK_NB).is_ok();
        let mut removed = 0;
        for entry in fs::read_dir(&snapshots).map_err(io_err("listing", &snapshots))?.flatten() {
            if live.contains(&entry.file_name()) {
                continue;
            }
            let marker = entry.path().join(INCOMPLETE);
            match fs::read_to_string(&marker) {
                Ok(pid) if process_alive(pid.trim()) => continue,
                Ok(_) => {}
                Err(_) if !no_readers => continue,
                Err(_) => {}
            }
            fs::remove_dir_all(entry.path()).map_err(io_err("removing", &entry.path()))?;
            removed += 1;
        }
        Ok(removed)
    }
}

fn process_alive(pid: &str) -> bool {
    !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && Path::new("/proc").join(pid).exists()
}

/// Opens a Parquet file for reading: the one way every reader in the workspace opens one.
///
/// The footer is checked first: every column chunk must lie inside the file. `parquet` asserts
/// (panics) on a chunk with a negative offset or size when the first batch is read, so a corrupt
/// or hostile file would otherwise take the process down instead of becoming an error.
pub fn open_parquet(path: &Path) -> Result<ParquetRecordBatchReaderBuilder<File>, LakeError> {
    let file = File::open(path).map_err(io_err("opening", path))?;
    let len = file.metadata().map_err(io_err("reading", path))?.len();
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|source| LakeError::Parquet { path: path.to_path_buf(), source })?;
    column_chunks_inside(builder.metadata(), len)
        .map_err(|m| LakeError::Parquet { path: path.to_path_buf(), source: parquet::errors::ParquetError::General(m) })?;
    Ok(builder)
}

/// Every column chunk of `meta` within `file_len` bytes, offsets and sizes non-negative.
fn column_chunks_inside(meta: &parquet::file::metadata::ParquetMetaData, file_len: u64) -> Result<(), String> {
    for (g, group) in meta.row_groups().iter().enumerate() {
        for (c, column) in group.columns().iter().enumerate() {
            let data = column.data_page_offset();
            let start = column.dictionary_page_offset().unwrap_or(data);
            let size = column.compressed_size();
            // The casts follow the sign checks.
            let inside = data >= 0 && start >= 0 && size >= 0 && (start as u64).checked_add(size as u64).is_some_and(|end| end <= file_len);
            if !inside {
                return Err(format!(
                    "row group {g}, column {c}: the footer puts a column chunk at offset {start} ({size} bytes), outside the file's {file_len} bytes"
                ));
            }
        }
    }
    Ok(())
}

/// The record batches of one part file, read one at a time (errors name the file).
pub(crate) fn file_batches(path: &Path) -> Result<impl Iterator<Item = Result<RecordBatch, LakeError>> + '_, LakeError> {
    let reader = open_parquet(path)?.build().map_err(|source| LakeError::Parquet { path: path.to_path_buf(), source })?;
    Ok(reader.map(move |batch| batch.map_err(|e| LakeError::Parquet { path: path.to_path_buf(), source: e.into() })))
}

/// The batches of one part file with only `columns`, in the file's column order.
pub(crate) fn projected_batches(path: &Path, table: &str, columns: &[&str]) -> Result<Vec<RecordBatch>, LakeError> {
    let parquet_err = |source| LakeError::Parquet { path: path.to_path_buf(), source };
    let builder = open_parquet(path)?;
    let fields = builder.schema().fields();
    let mut roots = Vec::with_capacity(columns.len());
    for name in columns {
        match fields.iter().position(|f| f.name() == name) {
            Some(i) => roots.push(i),
            None => return Err(LakeError::Corrupt { table: table.to_string(), message: format!("{} has no column '{name}'", path.display()) }),
        }
    }
    let mask = parquet::arrow::ProjectionMask::roots(builder.parquet_schema(), roots);
    let reader = builder.with_projection(mask).build().map_err(parquet_err)?;
    reader.map(|batch| batch.map_err(|e| parquet_err(e.into()))).collect()
}

/// The link that names the published snapshot.
const CURRENT_LINK: &str = "current";

/// The file pinned readers hold a shared lock on.
const READERS: &str = "readers";
/// In a snapshot directory: its publication number ([`Lake::version`]).
const VERSION_FILE: &str = ".version";

/// How long a writer waits for the lake's lock; `u64::MAX` means forever.
static LOCK_TIMEOUT_MS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(u64::MAX);

/// Sets how long every writer of this process waits for a lake's write lock before it fails with
/// [`LakeError::LockTimeout`]; `None` (the default) waits as long as it takes.
pub fn set_lock_timeout(timeout: Option<std::time::Duration>) {
    let ms = timeout.map_or(u64::MAX, |t| u64::try_from(t.as_millis()).unwrap_or(u64::MAX - 1));
    LOCK_TIMEOUT_MS.store(ms, std::sync::atomic::Ordering::Relaxed);
}

fn lock_timeout() -> Option<std::time::Duration> {
    match LOCK_TIMEOUT_MS.load(std::sync::atomic::Ordering::Relaxed) {
        u64::MAX => None,
        ms => Some(std::time::Duration::from_millis(ms)),
    }
}

/// Opens a file that serves only as an `flock` target (lake lock, readers, owners), creating it
/// if needed and keeping what it holds (a lock file names its holder).
pub fn open_lock_file(path: &Path) -> io::Result<File> {
    fs::OpenOptions::new().create(true).truncate(false).read(true).write(true).open(path)
}

/// `flock(2)`, retried when a signal interrupts it.
pub fn flock(file: &File, op: libc::c_int) -> io::Result<()> {
    use std::os::fd::AsRawFd;
    loop {
        // SAFETY: flock on a descriptor that `file` owns for the duration of the call.
        if unsafe { libc::flock(file.as_raw_fd(), op) } == 0 {
            return Ok(());
        }
        let err = io::Error::last_os_error();
        if err.kind() != io::ErrorKind::Interrupted {
            return Err(err);
        }
    }
}

fn canonical(root: &Path) -> PathBuf {
    fs::canonicalize(root).unwrap_or_else(|_| root.to_path_buf())
}

/// Lake roots this process holds the write lock of (flock would make a nested writer wait forever).
static LOCKED_HERE: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());

/// The lake's write lock: an exclusive `flock` on `.lake/lock`, released on drop or when the
/// process dies. The file names its holder, for those who wait.
#[derive(Debug)]
pub struct WriteLock {
    file: File,
    key: PathBuf,
}

impl WriteLock {
    fn acquire(root: &Path) -> Result<WriteLock, LakeError> {
        let path = root.join(META_DIR).join("lock");
        let key = canonical(root);
        {
            let mut held = LOCKED_HERE.lock().unwrap_or_else(|e| e.into_inner());
            if held.contains(&key) {
                return Err(LakeError::Nested(root.to_path_buf()));
            }
            held.push(key.clone());
        }
        match Self::wait_for(&path) {
            Ok(file) => Ok(WriteLock { file, key }),
            Err(e) => {
                LOCKED_HERE.lock().unwrap_or_else(|e| e.into_inner()).retain(|k| k != &key);
                Err(e)
            }
        }
    }

    fn wait_for(path: &Path) -> Result<File, LakeError> {
        use std::os::unix::fs::FileExt;
        let file = open_lock_file(path).map_err(io_err("opening", path))?;
        let started = std::time::Instant::now();
        let timeout = lock_timeout();
        let mut told = false;
        let mut pause = std::time::Duration::from_millis(5);
        loop {
            match flock(&file, libc::LOCK_EX | libc::LOCK_NB) {
                Ok(()) => break,
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => return Err(LakeError::Io { op: "locking", path: path.to_path_buf(), source: e }),
            }
            let waited = started.elapsed();
            if timeout.is_some_and(|t| waited >= t) {
                return Err(LakeError::LockTimeout { path: path.to_path_buf(), holder: holder(path), waited_s: waited.as_secs_f64() });
            }
            if !told {
                eprintln!("motionlake: waiting for the lake's lock, held by {}", holder(path));
                told = true;
            }
            let pause_now = timeout.map_or(pause, |t| pause.min(t.saturating_sub(waited)));
            std::thread::sleep(pause_now);
            pause = (pause * 2).min(std::time::Duration::from_millis(200));
        }
        // Who holds it now, for the next writer's message (best effort: the lock is what counts).
        let command: Vec<String> = std::env::args()
            .enumerate()
            .take(3)
            .map(|(i, a)| if i == 0 { Path::new(&a).file_name().map_or(a.clone(), |n| n.to_string_lossy().into_owned()) } else { a })
            .collect();
        let text = format!(
            "pid {} ({}) since {}\n",
            std::process::id(),
            crate::limits::clip(&command.join(" "), 80),
            clock::utc_timestamp(std::time::SystemTime::now())
        );
        let _ = file.set_len(0).and_then(|_| file.write_all_at(text.as_bytes(), 0));
        Ok(file)
    }
}

/// The holder a lock file names, or a plain word when it names none yet.
fn holder(path: &Path) -> String {
    match fs::read_to_string(path) {
        Ok(text) if !text.trim().is_empty() => crate::limits::clip(text.trim(), 200),
        _ => "another process".to_string(),
    }
}

impl Drop for WriteLock {
    fn drop(&mut self) {
        let _ = &self.file; // closing the descriptor releases the flock
        LOCKED_HERE.lock().unwrap_or_else(|e| e.into_inner()).retain(|k| k != &self.key);
    }
}

/// A version of the whole lake being written by one run, invisible until [`Snapshot::publish`].
#[derive(Debug)]
pub struct Snapshot {
    lake: Lake,
    run_id: String,
    dir: PathBuf,
    tables: Vec<String>,
    _lock: WriteLock,
}

impl Snapshot {
    /// The run this snapshot belongs to.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// A writer of part files for one table; `tag` keeps concurrent writers' file names apart.
    pub fn writer(&self, schema: &TableSchema, tag: &str) -> PartWriter {
        PartWriter::new(schema, self.dir.join(&schema.name), format!("{}-{tag}", self.run_id))
    }

    /// Puts already published part files of `table` into this snapshot unchanged (hard links,
    /// or copies across file systems), so a run that changes part of a table rewrites only
    /// that part.
    pub fn carry_over(&self, table: &str, files: &[PathBuf]) -> Result<(), LakeError> {
        let dir = self.dir.join(table);
        for file in files {
            let Some(name) = file.file_name() else { continue };
            let dest = dir.join(name);
            if fs::hard_link(file, &dest).is_err() {
                let tmp = dest.with_extension("carry.tmp");
                fs::copy(file, &tmp).map_err(io_err("copying", file))?;
                fs::rename(&tmp, &dest).map_err(io_err("renaming", &dest))?;
            }
        }
        Ok(())
    }

    /// The directory the snapshot writes `table` into.
    pub fn table_dir(&self, table: &str) -> PathBuf {
        self.dir.join(table)
    }

    /// Makes the whole snapshot visible with one atomic rename of `.lake/current`, then drops old snapshots.
    pub fn publish(self) -> Result<(), LakeError> {
        // Under the write lock: the published version cannot change between this read and the swap.
        let version = self.lake.live().version() + 1;
        write_atomic(&self.dir.join(VERSION_FILE), version.to_string().as_bytes())?;
        sync_dir(&self.dir)?;
        for table in &self.tables {
            sync_dir(&self.dir.join(table))?;
        }
        let marker = self.dir.join(INCOMPLETE);
        fs::remove_file(&marker).map_err(io_err("removing", &marker))?;
        let meta = self.lake.root.join(META_DIR);
        let tmp = meta.join(format!(".current.{}.link", self.run_id));
        let _ = fs::remove_file(&tmp);
        std::os::unix::fs::symlink(Path::new("snapshots").join(&self.run_id), &tmp).map_err(io_err("linking", &tmp))?;
        let current = meta.join(CURRENT_LINK);
        fs::rename(&tmp, &current).map_err(io_err("publishing", &current))?;
        // Table links are stable (they go through `current`); only new tables, and lakes from
        // before `current` existed, need theirs made.
        for table in &self.tables {
            let target = Path::new(META_DIR).join(CURRENT_LINK).join(table);
            let link = self.lake.table_dir(table);
            if fs::read_link(&link).is_ok_and(|t| t == target) {
                continue;
            }
            let tmp = self.lake.root.join(format!(".{table}.{}.link", self.run_id));
            let _ = fs::remove_file(&tmp);
            std::os::unix::fs::symlink(&target, &tmp).map_err(io_err("linking", &tmp))?;
            fs::rename(&tmp, &link).map_err(io_err("publishing", &link))?;
        }
        write_atomic(&meta.join("CURRENT"), self.run_id.as_bytes())?;
        sync_dir(&meta)?;
        sync_dir(&self.lake.root)?;
        self.lake.collect_garbage()?;
        Ok(())
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename. The temporary name is this
/// process' and this call's own, so two writers of one file never write into each other's.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LakeError> {
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()));
    fs::write(&tmp, bytes).map_err(io_err("writing", &tmp))?;
    File::open(&tmp).and_then(|f| f.sync_all()).map_err(io_err("syncing", &tmp))?;
    fs::rename(&tmp, path).map_err(io_err("renaming", path))
}

fn sync_dir(dir: &Path) -> Result<(), LakeError> {
    File::open(dir).and_then(|f| f.sync_all()).map_err(io_err("syncing", dir))
}

/// Rows per part file before a writer starts the next one.
const ROWS_PER_FILE: usize = 4 << 20;
/// Rows per Parquet row group.
const ROWS_PER_GROUP: usize = 64 << 10;
/// Encoded bytes a writer buffers before it ends the row group and hands it to the file.
///
/// Small enough that a part's data reaches the disk while the run goes on (see
/// [`start_writeback`]) instead of all at once in the final `fsync`, and that a worker's buffers
/// stay small; large enough for long column chunks (about 12k motion-image rows).
const ROW_GROUP_BYTES: usize = 8 << 20;

/// Writes one table's rows into numbered part files, each renamed into place when complete.
pub struct PartWriter {
    table: String,
    schema: SchemaRef,
    dir: PathBuf,
    prefix: String,
    next_part: u32,
    current: Option<OpenPart>,
    files: Vec<PathBuf>,
    rows: u64,
    props: WriterProperties,
}

struct OpenPart {
    writer: ArrowWriter<File>,
    file: File,
    tmp: PathBuf,
    dest: PathBuf,
    rows: usize,
}

/// Writer settings for every table: zstd, dictionaries only where values repeat, floats split
/// into byte streams and compressed with LZ4, and the motion-image bytes stored as they are.
///
/// Measured on the shared corpus (docs/benchmarks.md, issue 17): compressing `pixels` (zstd, then
/// LZ4) was the largest single cost of indexing with images, and stored raw the column is 35 %
/// larger; zstd on the split float streams took twice LZ4's time for 6 % fewer bytes. DuckDB and
/// pyarrow read every combination.
fn writer_properties(schema: &TableSchema) -> WriterProperties {
    let mut props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_max_row_group_row_count(Some(ROWS_PER_GROUP))
        .set_created_by(format!("motionlake {}", env!("CARGO_PKG_VERSION")))
        .set_dictionary_enabled(false);
    for column in &schema.columns {
        let path = ColumnPath::from(column.name.as_str());
        let leaf = ColumnPath::new(vec![column.name.clone(), "list".into(), "item".into()]);
        match column.type_name.as_str() {
            "utf8" => props = props.set_column_dictionary_enabled(path, true),
            "binary" => {
                // Nobody filters on an image column's min/max; comparing 672-byte values costs.
                props = props.set_column_statistics_enabled(path.clone(), EnabledStatistics::None).set_column_compression(path, Compression::UNCOMPRESSED);
            }
            "float32" | "float64" => props = split_floats(props, path),
            "list<float32>" | "list<float64>" => {
                // Min/max of a list of joint positions answers no query; skip the cost.
                props = split_floats(props.set_column_statistics_enabled(leaf.clone(), EnabledStatistics::None), leaf);
            }
            t if t.starts_with("list<") => props = props.set_column_statistics_enabled(leaf, EnabledStatistics::None),
            _ => {}
        }
    }
    props.build()
}

/// Float values at `path` (a column, or a list's leaf): byte-stream-split, then LZ4.
fn split_floats(props: WriterPropertiesBuilder, path: ColumnPath) -> WriterPropertiesBuilder {
    props.set_column_encoding(path.clone(), Encoding::BYTE_STREAM_SPLIT).set_column_compression(path, Compression::LZ4_RAW)
}

impl PartWriter {
    fn new(schema: &TableSchema, dir: PathBuf, prefix: String) -> PartWriter {
        PartWriter {
            table: schema.name.clone(),
            schema: schema.arrow(),
            dir,
            prefix,
            next_part: 0,
            current: None,
            files: Vec::new(),
            rows: 0,
            props: writer_properties(schema),
        }
    }

    /// A writer of part files `part-<prefix>-NNNNN.parquet` into `dir`, which must exist: for
    /// staging areas outside a snapshot (a shard's), whose files a commit links in later.
    pub fn create(schema: &TableSchema, dir: PathBuf, prefix: &str) -> PartWriter {
        PartWriter::new(schema, dir, prefix.to_string())
    }

    /// The Arrow schema batches must have.
    pub fn schema(&self) -> &SchemaRef {
        &self.schema
    }

    /// Appends a batch, starting a new part file when the current one is full.
    pub fn write(&mut self, batch: &RecordBatch) -> Result<(), LakeError> {
        if batch.num_rows() == 0 {
            return Ok(());
        }
        if batch.schema() != self.schema {
            return Err(LakeError::SchemaMismatch { table: self.table.clone() });
        }
        if self.current.is_none() {
            self.current = Some(self.open_part()?);
        }
        let full = match self.current.as_mut() {
            Some(part) => {
                let parquet_err = |source| LakeError::Parquet { path: part.tmp.clone(), source };
                part.writer.write(batch).map_err(parquet_err)?;
                // Whole batches (takes) per row group: the group ends after the batch that fills it.
                if part.writer.in_progress_size() >= ROW_GROUP_BYTES {
                    part.writer.flush().map_err(parquet_err)?;
                    start_writeback(&part.file);
                }
                part.rows += batch.num_rows();
                part.rows >= ROWS_PER_FILE
            }
            None => false,
        };
        self.rows += batch.num_rows() as u64;
        if full {
            self.close_part()?;
        }
        Ok(())
    }

    fn open_part(&mut self) -> Result<OpenPart, LakeError> {
        let name = format!("part-{}-{:05}.parquet", self.prefix, self.next_part);
        self.next_part += 1;
        let dest = self.dir.join(&name);
        let tmp = self.dir.join(format!(".{name}.tmp"));
        let file = File::create(&tmp).map_err(io_err("creating", &tmp))?;
        let clone = file.try_clone().map_err(io_err("opening", &tmp))?;
        let writer = ArrowWriter::try_new(clone, self.schema.clone(), Some(self.props.clone()))
            .map_err(|source| LakeError::Parquet { path: tmp.clone(), source })?;
        Ok(OpenPart { writer, file, tmp, dest, rows: 0 })
    }

    fn close_part(&mut self) -> Result<(), LakeError> {
        let closed = self.end_part()?;
        self.sync_part(closed)
    }

    /// Writes the current part's footer and starts its writeback; [`sync_part`](Self::sync_part)
    /// makes it durable and visible.
    fn end_part(&mut self) -> Result<Option<(File, PathBuf, PathBuf)>, LakeError> {
        let Some(part) = self.current.take() else { return Ok(None) };
        part.writer.close().map_err(|source| LakeError::Parquet { path: part.tmp.clone(), source })?;
        start_writeback(&part.file);
        Ok(Some((part.file, part.tmp, part.dest)))
    }

    fn sync_part(&mut self, closed: Option<(File, PathBuf, PathBuf)>) -> Result<(), LakeError> {
        if let Some((file, tmp, dest)) = closed {
            file.sync_all().map_err(io_err("syncing", &tmp))?;
            fs::rename(&tmp, &dest).map_err(io_err("renaming", &dest))?;
            self.files.push(dest);
        }
        Ok(())
    }

    /// Closes the last part file; returns the files written and the row count.
    pub fn finish(mut self) -> Result<(Vec<PathBuf>, u64), LakeError> {
        self.close_part()?;
        Ok((std::mem::take(&mut self.files), self.rows))
    }

    /// [`finish`](Self::finish) for several writers at once: every last part is written and its
    /// writeback started before the first `fsync`, so that the disk writes them together while
    /// the footers are encoded, instead of one table after the other at the end of a run.
    pub fn finish_all<const N: usize>(writers: [PartWriter; N]) -> Result<(), LakeError> {
        let mut ended = Vec::with_capacity(N);
        for mut w in writers {
            let closed = w.end_part()?;
            ended.push((w, closed));
        }
        for (mut w, closed) in ended {
            w.sync_part(closed)?;
        }
        Ok(())
    }
}

/// Asks the kernel to start writing `file`'s dirty pages to disk, without waiting for it.
///
/// The `fsync` before a part is renamed into place then waits only for what was written since:
/// on the corpus, the final `fsync`s were a tenth of an index run's time (measured with fsync
/// made a no-op), spent idle after all the work was done. Linux only; elsewhere the `fsync`
/// does it all, as before. Durability does not depend on this call: it is a hint, and its
/// failure is ignored (the `fsync` reports any write error).
fn start_writeback(file: &File) {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        // SAFETY: a plain syscall on a descriptor this File owns; offset 0, length 0 = the whole file.
        let _ = unsafe { libc::sync_file_range(file.as_raw_fd(), 0, 0, libc::SYNC_FILE_RANGE_WRITE) };
    }
    #[cfg(not(target_os = "linux"))]
    let _ = file;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_footer_that_puts_column_chunks_outside_the_file_is_an_error_not_a_panic() {
        // Found by fuzzing `labels import`: parquet asserts on its negative offset or size.
        let crash = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/fuzz/labels_parquet/crash-7729a36c441cea0c04fb033503af8329893a34c3");
        let read = std::panic::catch_unwind(|| open_parquet(&crash).and_then(|b| b.build().map_err(|source| LakeError::Parquet { path: crash.clone(), source })).map(|r| r.count()));
        let e = read.expect("no panic").expect_err("a corrupt footer").to_string();
        assert!(e.contains("outside the file"), "{e}");

        // A good file still opens, and every chunk of it passes.
        let good = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/fuzz/labels_parquet");
        let mut opened = 0;
        for entry in fs::read_dir(&good).unwrap().flatten() {
            if let Ok(b) = open_parquet(&entry.path()) {
                assert!(b.metadata().row_groups().iter().flat_map(|g| g.columns()).all(|c| c.byte_range().1 <= fs::metadata(entry.path()).unwrap().len()));
                opened += 1;
            }
        }
        assert!(opened > 0, "the seeds hold readable Parquet files");
    }

    fn publish_empty(lake: &Lake) {
        lake.begin_snapshot(&lake.fresh_run_id(), &["runs"]).unwrap().publish().unwrap();
    }

    #[test]
    fn every_publication_numbers_the_lake_one_higher_and_a_pinned_reader_keeps_its_number() {
        let dir = tempfile::tempdir().unwrap();
        let lake = Lake::open(dir.path()).unwrap();
        assert_eq!(lake.version(), 0);
        publish_empty(&lake);
        assert_eq!(lake.version(), 1);
        let pinned = lake.pinned().unwrap();
        publish_empty(&lake);
        publish_empty(&lake);
        assert_eq!(lake.version(), 3);
        assert_eq!(pinned.version(), 1, "a pinned reader sees its snapshot's number");
        assert!(pinned.snapshot_run().is_some());
        assert_ne!(pinned.snapshot_run(), lake.snapshot_run(), "the pinned reader names its own snapshot");
    }

    #[test]
    fn a_lake_published_before_numbers_is_numbered_once_without_touching_its_tables() {
        let dir = tempfile::tempdir().unwrap();
        let lake = Lake::open(dir.path()).unwrap();
        publish_empty(&lake);
        let run = lake.current_run().unwrap();
        let file = dir.path().join(META_DIR).join("snapshots").join(&run).join(VERSION_FILE);
        fs::remove_file(&file).unwrap();
        assert_eq!(lake.version(), 0);
        assert_eq!(lake.ensure_version().unwrap(), 1);
        assert_eq!(lake.ensure_version().unwrap(), 1, "numbered once");
        assert_eq!(lake.current_run().unwrap(), run, "no new snapshot");
        publish_empty(&lake);
        assert_eq!(lake.version(), 2);
    }
}
