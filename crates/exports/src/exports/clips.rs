//! Clips: segments a query selected, cut out of their takes, one file each (`motionlake clips`).
//!
//! Input: a lake, the [`SelectedSegment`]s a query chose (the command line runs the SQL), and the
//! source files the lake was indexed from: the lake keeps positions only, so each source file is
//! decoded again ([`takes::load_file`], once per file, checked against the content hash `index`
//! recorded).
//!
//! Output, in OUT:
//! - one file per selected segment, `<take>_<primitive>_<start>-<end>.<bvh|glb>`: the take's file
//!   stem (and glTF animation), the primitive (`segment` when the query returned none) and the
//!   half-open frame range `[start, end)` of the take, each part reduced to `A-Za-z0-9_-`, with
//!   `_2`, `_3`, … where two rows would share a name ([`clip_names`]);
//!   - **BVH** ([`bvh_write::write_bvh`]): the source hierarchy and channel order, the take's
//!     frame rate, frames `start..end`;
//!   - **GLB** ([`glb::write_glb`]): a skinned animation of those frames (three.js, Blender);
//! - `clips.csv`, the index: `file, sequence_id, source_path, clip, primitive, start_frame,
//!   end_frame, frames, fps, confidence, source`, one row per file written, in the query's order;
//! - `problems.csv`: `path, stage, message` for every source file that is gone or changed
//!   (`read`), could not be decoded (`decode`), or whose clip could not be written (`clip`);
//!   their rows have no file and the others are written.
//!
//! Units are the source file's own (BVH: as written, e.g. centimetres for CMU; glTF: metres).
//!
//! OUT appears whole: everything is written into a hidden folder beside it, which then replaces
//! OUT by rename (with a flock on `.<OUT>.motionlake-lock` beside it, so two runs into one OUT
//! take turns). OUT must be new, empty, or an earlier clips output (it has `clips.csv`): the
//! folder is replaced whole, so other files in it would be lost, and are refused instead.
//!
//! # Example
//!
//! ```no_run
//! use motionlake_exports::exports::clips::{write_clips, ClipFormat, ClipsConfig};
//! use motionlake_labels::labels::selection::SelectedSegment;
//! # fn demo() -> Result<(), Box<dyn std::error::Error>> {
//! let lake = motionlake_lake::lake::Lake::open(std::path::Path::new("lake"))?;
//! let rows = vec![SelectedSegment { sequence_id: "16_27".into(), start_frame: 120, end_frame: 168,
//!     primitive: Some("left_step".into()), confidence: None, source: None }];
//! let config = ClipsConfig { format: ClipFormat::Glb };
//! let summary = write_clips(&lake, &rows, std::path::Path::new("out/clips"), &config, &indicatif::ProgressBar::hidden())?;
//! println!("{} clips, {} bytes", summary.clips.len(), summary.bytes);
//! # Ok(()) }
//! ```

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::graph::{clip_stem, csv_field, file_safe};
use super::takes::{self, Problem, SourceTake};
use super::{bvh_write, glb, io_err, ExportError};
use crate::labels::selection::{self, SelectedSegment};
use crate::lake::read::{self, SequenceInfo};
use crate::lake::Lake;

/// The index file every clips output has (and by which an earlier output is recognized).
pub const INDEX_FILE: &str = "clips.csv";
/// The problems file of a clips output.
pub const PROBLEMS_FILE: &str = "problems.csv";
/// The index's header.
pub const INDEX_HEADER: &str = "file,sequence_id,source_path,clip,primitive,start_frame,end_frame,frames,fps,confidence,source";

/// The format clips are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ClipFormat {
    /// BVH text with the source hierarchy and channel order.
    #[default]
    Bvh,
    /// glTF 2.0 binary: a skinned mesh on the skeleton and one animation.
    Glb,
}

impl ClipFormat {
    /// The file extension (without the dot).
    pub fn extension(self) -> &'static str {
        match self {
            ClipFormat::Bvh => "bvh",
            ClipFormat::Glb => "glb",
        }
    }
}

/// How clips are written: the flags of `motionlake clips` past its selection.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct ClipsConfig {
    /// The clips' file format: bvh (the source hierarchy and channel order) or glb (a skinned
    /// glTF 2.0 animation for three.js, Blender and engines).
    #[arg(long, value_enum, default_value = "bvh")]
    #[serde(default)]
    pub format: ClipFormat,
}

/// One clip file written, as its `clips.csv` row says.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClipFile {
    /// The file name inside OUT.
    pub file: String,
    /// The take.
    pub sequence_id: String,
    /// The take's source file (`sequences.source_path`).
    pub source_path: String,
    /// The glTF animation name; empty for BVH.
    pub clip: String,
    /// The segment's primitive, when the query returned one.
    pub primitive: Option<String>,
    /// First frame of the take in the clip.
    pub start_frame: usize,
    /// One past the last.
    pub end_frame: usize,
    /// Frames in the clip.
    pub frames: usize,
    /// The take's (and the clip's) frame rate.
    pub fps: f64,
    /// The segment's confidence, when the query returned one.
    pub confidence: Option<f64>,
    /// The segment's model id or label source, when the query returned one.
    pub source: Option<String>,
    /// Size of the file in bytes.
    pub bytes: u64,
}

/// What a clips run did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClipsSummary {
    /// The output folder.
    pub out: PathBuf,
    /// The index file (`OUT/clips.csv`).
    pub index: PathBuf,
    /// The format written.
    pub format: ClipFormat,
    /// Segments selected.
    pub selected: usize,
    /// Files written, in the selection's order.
    pub clips: Vec<ClipFile>,
    /// Bytes of the clip files together.
    pub bytes: u64,
    /// Source files (or clips) that could not be written.
    pub problems: Vec<Problem>,
}

/// A name part reduced to `A-Za-z0-9_-` ([`file_safe`]) and 80 characters, `fallback` when empty.
fn safe(part: &str, fallback: &str) -> String {
    file_safe(&part.chars().take(80).collect::<String>(), fallback)
}

/// The file name of every row, in order: `<take>_<primitive>_<start>-<end>.<ext>`, unique
/// (ignoring case, for case-insensitive file systems) by `_2`, `_3`, … on later repeats.
/// `infos` gives each take's source path and animation (a row of an unknown take is named by
/// its sequence id).
pub fn clip_names(rows: &[SelectedSegment], infos: &BTreeMap<String, SequenceInfo>, format: ClipFormat) -> Vec<String> {
    let mut taken = HashSet::new();
    rows.iter()
        .map(|r| {
            let take = infos.get(&r.sequence_id).map_or_else(|| safe(&r.sequence_id, "take"), |i| clip_stem(&i.source_path, &i.clip));
            let primitive = safe(r.primitive.as_deref().unwrap_or(""), "segment");
            let base = format!("{take}_{primitive}_{}-{}", r.start_frame, r.end_frame);
            let mut name = format!("{base}.{}", format.extension());
            let mut k = 1;
            while !taken.insert(name.to_lowercase()) {
                k += 1;
                name = format!("{base}_{k}.{}", format.extension());
            }
            name
        })
        .collect()
}

/// The `clips.csv` text of `clips`.
pub fn index_csv(clips: &[ClipFile]) -> String {
    let mut out = format!("{INDEX_HEADER}\n");
    let opt = |v: &Option<String>| v.as_deref().map(csv_field).unwrap_or_default();
    for c in clips {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{}\n",
            csv_field(&c.file),
            csv_field(&c.sequence_id),
            csv_field(&c.source_path),
            csv_field(&c.clip),
            opt(&c.primitive),
            c.start_frame,
            c.end_frame,
            c.frames,
            c.fps,
            c.confidence.map(|v| v.to_string()).unwrap_or_default(),
            opt(&c.source)
        ));
    }
    out
}

/// What one source file gave: clips written (with their selection row) and problems.
type FileClips = (Vec<(usize, ClipFile)>, Vec<Problem>);

/// The clip file of one row of a loaded take, as bytes.
fn clip_bytes(t: &SourceTake, row: &SelectedSegment, name: &str, info: &SequenceInfo, format: ClipFormat) -> Result<Vec<u8>, String> {
    let (skeleton, motion) = (&t.take.skeleton, &t.take.motion);
    let range = row.start_frame..row.end_frame;
    match format {
        ClipFormat::Bvh => bvh_write::write_bvh(skeleton, motion, range).map(String::into_bytes).map_err(|e| e.to_string()),
        ClipFormat::Glb => {
            let meta = glb::GlbMeta {
                name: name.rsplit_once('.').map_or(name, |(stem, _)| stem).to_string(),
                extras: serde_json::json!({
                    "sequence_id": info.sequence_id,
                    "source_path": info.source_path,
                    "clip": info.clip,
                    "primitive": row.primitive,
                    "start_frame": row.start_frame,
                    "end_frame": row.end_frame,
                    "fps": motion.fps,
                }),
            };
            glb::write_glb(skeleton, motion, range, &meta).map_err(|e| e.to_string())
        }
    }
}

/// Writes one file per row of `selection` into `out`, with `clips.csv` and `problems.csv` (see
/// the module doc). Rows must be segments of the lake's takes ([`selection::check`]); a source
/// file that cannot be read again is a problem row, not an error.
pub fn write_clips(live: &Lake, selection: &[SelectedSegment], out: &Path, config: &ClipsConfig, progress: &ProgressBar) -> Result<ClipsSummary, ExportError> {
    let pinned = live.pinned()?;
    let lake = &pinned;
    let infos = read::sequences_by_id(lake)?;
    selection::check(selection, &infos)?;
    let names = clip_names(selection, &infos, config.format);
    let sources = takes::SourceIndex::read(lake)?;
    drop(pinned);

    // Rows by take, takes by file: each file is decoded once.
    let mut rows_of: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
    for (i, r) in selection.iter().enumerate() {
        rows_of.entry(r.sequence_id.as_str()).or_default().push(i);
    }
    let ids: Vec<String> = rows_of.keys().map(|s| s.to_string()).collect();
    let files = super::by_file(ids.iter(), &infos);

    let staged = Staged::begin(out)?;
    let dir = staged.dir.clone();
    progress.set_length(selection.len() as u64);
    let results: Vec<FileClips> = files
        .par_iter()
        .map(|file| {
            let mut written = Vec::new();
            let mut problems = Vec::new();
            let loaded = match takes::load_file(file, &sources) {
                Ok(l) => l,
                Err(p) => {
                    let rows: usize = file.iter().map(|i| rows_of.get(i.sequence_id.as_str()).map_or(0, Vec::len)).sum();
                    progress.inc(rows as u64);
                    problems.push(p);
                    return (written, problems);
                }
            };
            for (id, t) in &loaded {
                let info = &infos[id];
                for &i in rows_of.get(id.as_str()).into_iter().flatten() {
                    let (row, name) = (&selection[i], &names[i]);
                    let problem = |message: String| Problem { path: info.source_path.clone(), stage: "clip".into(), message: format!("{name}: {message}") };
                    match clip_bytes(t, row, name, info, config.format) {
                        Ok(bytes) => match std::fs::write(dir.join(name), &bytes) {
                            Ok(()) => written.push((
                                i,
                                ClipFile {
                                    file: name.clone(),
                                    sequence_id: id.clone(),
                                    source_path: info.source_path.clone(),
                                    clip: info.clip.clone(),
                                    primitive: row.primitive.clone(),
                                    start_frame: row.start_frame,
                                    end_frame: row.end_frame,
                                    frames: row.frames(),
                                    fps: t.take.motion.fps,
                                    confidence: row.confidence,
                                    source: row.source.clone(),
                                    bytes: bytes.len() as u64,
                                },
                            )),
                            Err(e) => problems.push(problem(format!("writing: {e}"))),
                        },
                        Err(e) => problems.push(problem(e)),
                    }
                    progress.inc(1);
                }
            }
            (written, problems)
        })
        .collect();
    progress.finish_and_clear();

    let mut clips: Vec<(usize, ClipFile)> = Vec::new();
    let mut problems = Vec::new();
    for (w, p) in results {
        clips.extend(w);
        problems.extend(p);
    }
    clips.sort_by_key(|(i, _)| *i);
    let clips: Vec<ClipFile> = clips.into_iter().map(|(_, c)| c).collect();
    problems.sort();
    problems.dedup();
    let write = |name: &str, text: &str| std::fs::write(dir.join(name), text).map_err(io_err("writing", &dir.join(name)));
    write(INDEX_FILE, &index_csv(&clips))?;
    write(PROBLEMS_FILE, &takes::problems_csv(&problems))?;
    staged.publish()?;
    Ok(ClipsSummary {
        out: out.to_path_buf(),
        index: out.join(INDEX_FILE),
        format: config.format,
        selected: selection.len(),
        bytes: clips.iter().map(|c| c.bytes).sum(),
        clips,
        problems,
    })
}

/// An output folder being written beside OUT, under OUT's lock, until [`Staged::publish`] puts
/// it in OUT's place. Dropped unpublished, it removes what it wrote.
struct Staged {
    out: PathBuf,
    dir: PathBuf,
    aside: PathBuf,
    _lock: std::fs::File,
    published: bool,
}

impl Staged {
    /// Checks that OUT may be replaced, takes its lock, clears dead runs' folders and creates
    /// the staging folder.
    fn begin(out: &Path) -> Result<Staged, ExportError> {
        let name = out.file_name().map(|n| n.to_string_lossy().to_string()).filter(|n| n != "." && n != "..");
        let Some(name) = name else {
            return Err(ExportError::Invalid(format!("-o {}: give the clips folder a name of its own (it is replaced whole)", out.display())));
        };
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(io_err("creating", &parent))?;
        let lock_path = parent.join(format!(".{name}.motionlake-lock"));
        let lock = crate::lake::open_lock_file(&lock_path).map_err(io_err("opening", &lock_path))?;
        if crate::lake::flock(&lock, libc::LOCK_EX | libc::LOCK_NB).is_err() {
            eprintln!("motionlake: waiting for {}, written by another clips run", out.display());
            crate::lake::flock(&lock, libc::LOCK_EX).map_err(io_err("locking", &lock_path))?;
        }
        match std::fs::symlink_metadata(out) {
            Ok(m) if !m.is_dir() => return Err(ExportError::Invalid(format!("-o {} is a file, not a folder", out.display()))),
            Ok(_) => {
                let mut entries = std::fs::read_dir(out).map_err(io_err("listing", out))?.flatten().map(|e| e.file_name());
                let ours = out.join(INDEX_FILE).is_file();
                if let (Some(first), false) = (entries.next(), ours) {
                    return Err(ExportError::Invalid(format!(
                        "-o {} holds files that are not a clips output (e.g. {}); clips replaces its folder whole, so give a new or empty one",
                        out.display(),
                        first.to_string_lossy()
                    )));
                }
            }
            Err(_) => {}
        }
        // Under the lock, any staging or set-aside folder of this OUT is a dead run's.
        let (staging_prefix, aside_prefix) = (format!(".{name}.staging-"), format!(".{name}.old-"));
        for entry in std::fs::read_dir(&parent).map_err(io_err("listing", &parent))?.flatten() {
            let n = entry.file_name().to_string_lossy().to_string();
            if (n.starts_with(&staging_prefix) || n.starts_with(&aside_prefix)) && entry.path().is_dir() {
                std::fs::remove_dir_all(entry.path()).map_err(io_err("removing", &entry.path()))?;
            }
        }
        let run = crate::lake::clock::new_run_id();
        let dir = parent.join(format!("{staging_prefix}{run}"));
        std::fs::create_dir(&dir).map_err(io_err("creating", &dir))?;
        Ok(Staged { out: out.to_path_buf(), dir, aside: parent.join(format!("{aside_prefix}{run}")), _lock: lock, published: false })
    }

    /// Puts the staging folder in OUT's place: the old OUT aside, the new one in, the old removed.
    fn publish(mut self) -> Result<(), ExportError> {
        let had_old = std::fs::symlink_metadata(&self.out).is_ok();
        if had_old {
            std::fs::rename(&self.out, &self.aside).map_err(io_err("moving aside", &self.out))?;
        }
        if let Err(e) = std::fs::rename(&self.dir, &self.out) {
            if had_old {
                let _ = std::fs::rename(&self.aside, &self.out);
            }
            return Err(io_err("publishing", &self.out)(e));
        }
        self.published = true;
        if had_old {
            std::fs::remove_dir_all(&self.aside).map_err(io_err("removing", &self.aside))?;
        }
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.published {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(id: &str, path: &str, clip: &str) -> (String, SequenceInfo) {
        let i = SequenceInfo {
            sequence_id: id.into(),
            source_path: path.into(),
            source_key: path.into(),
            clip: clip.into(),
            format: "bvh".into(),
            ok: true,
            frame_count: 1000,
            fps: 120.0,
            skeleton_id: "s".into(),
            content_hash: String::new(),
            leg_length: None,
        };
        (id.to_string(), i)
    }

    fn row(id: &str, primitive: Option<&str>, start: usize, end: usize) -> SelectedSegment {
        SelectedSegment { sequence_id: id.into(), start_frame: start, end_frame: end, primitive: primitive.map(str::to_string), confidence: None, source: None }
    }

    #[test]
    fn names_are_take_primitive_range_sanitized_and_unique() {
        let infos: BTreeMap<_, _> = [info("a", "data/cmu/16_27.bvh", ""), info("b", "other/16_27.bvh", ""), info("r", "gltf/Robot Expressive.glb", "Walk/Jump")].into_iter().collect();
        let rows = [row("a", Some("left_step"), 120, 168), row("b", Some("left_step"), 120, 168), row("r", Some("turn left?"), 0, 10), row("a", None, 1, 2), row("a", Some("Left_Step"), 120, 168)];
        let names = clip_names(&rows, &infos, ClipFormat::Bvh);
        assert_eq!(names, ["16_27_left_step_120-168.bvh", "16_27_left_step_120-168_2.bvh", "Robot-Expressive-Walk-Jump_turn-left-_0-10.bvh", "16_27_segment_1-2.bvh", "16_27_Left_Step_120-168_3.bvh"]);
        assert_eq!(clip_names(&rows[..1], &infos, ClipFormat::Glb), ["16_27_left_step_120-168.glb"]);
    }

    #[test]
    fn the_index_quotes_what_needs_quoting() {
        let c = ClipFile {
            file: "a.bvh".into(),
            sequence_id: "a".into(),
            source_path: "x,y/a.bvh".into(),
            clip: String::new(),
            primitive: Some("walk".into()),
            start_frame: 1,
            end_frame: 5,
            frames: 4,
            fps: 120.0,
            confidence: Some(0.5),
            source: None,
            bytes: 10,
        };
        assert_eq!(index_csv(&[c]), format!("{INDEX_HEADER}\na.bvh,a,\"x,y/a.bvh\",,walk,1,5,4,120,0.5,\n"));
    }

    #[test]
    fn a_folder_with_other_files_is_refused_and_an_earlier_output_replaced() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("clips");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        let e = Staged::begin(&out).err().unwrap().to_string();
        assert!(e.contains("not a clips output"), "{e}");
        std::fs::remove_file(out.join("notes.txt")).unwrap();
        std::fs::write(out.join(INDEX_FILE), "old").unwrap();
        std::fs::write(out.join("old.bvh"), "old").unwrap();
        let staged = Staged::begin(&out).unwrap();
        std::fs::write(staged.dir.join(INDEX_FILE), "new").unwrap();
        staged.publish().unwrap();
        assert_eq!(std::fs::read_to_string(out.join(INDEX_FILE)).unwrap(), "new");
        assert!(!out.join("old.bvh").exists());
        let left: Vec<_> = std::fs::read_dir(tmp.path()).unwrap().flatten().map(|e| e.file_name().to_string_lossy().to_string()).filter(|n| n.contains("staging") || n.contains(".old-")).collect();
        assert!(left.is_empty(), "{left:?}");
        // Dropped unpublished, the staging folder goes.
        let staged = Staged::begin(&out).unwrap();
        let dir = staged.dir.clone();
        drop(staged);
        assert!(!dir.exists());
    }
}
