//! Annotation import: segment files (CSV, JSON, Parquet) → checked `labels` rows.
//!
//! Input: one file per annotation set, one row per segment, with these columns (names exact,
//! other columns ignored):
//!
//! | column | required | meaning |
//! | --- | --- | --- |
//! | `sequence_id` or `source_path` | one of them | the take: a lake sequence id, or a file path matched against `sequences.source_path` (exactly, else as a unique path suffix at a `/`, so `cmu/16_27.bvh` finds `corpus/cmu/16_27.bvh`) |
//! | `clip` | for glTF by path | the animation name (empty for BVH) |
//! | `primitive` | yes | a primitive the label map knows (default: the ten of thesis Table 4.1) |
//! | `start_frame`, `end_frame` | or the times | 0-based, half-open `[start, end)` |
//! | `start_time`, `end_time` | or the frames | seconds; frame = round(time × fps) |
//! | `annotator` | no | who labelled it |
//! | `confidence` | no | 0..=1 |
//!
//! - **CSV**: a header line, comma-separated, RFC 4180 quoting (`"a, b"`, `""` for a quote;
//!   a quoted field may span lines), read with the `csv` crate. A UTF-8 BOM and blank lines are
//!   skipped; a record with more or fewer fields than the header, or a quote that is never
//!   closed, rejects the file.
//! - **JSON**: an array of objects, or `{"segments": [...]}`; numbers or numeric strings.
//! - **Parquet**: columns of utf8 or integer/float types.
//!
//! Output: [`LabelRow`]s with source `import:<file name>`. A file is rejected as a whole, with
//! every problem listed by row number, when a take is unknown, a range is empty or outside its
//! take, two segments of one take overlap, or a primitive is unknown to the label map. Gaps are
//! fine: they mean unlabelled.
//!
//! What a **row** number is (in problems, [`Record::row`] and the `source_row` column):
//! - CSV: the 1-based **file line where the record starts**, so the header is line 1 and the
//!   first record usually row 2. Blank lines and quoted fields that span lines are counted, so
//!   the number is the line an editor shows.
//! - JSON: the array index + 1.
//! - Parquet: the row + 1.

use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use arrow_array::{Array, Float32Array, Float64Array, Int16Array, Int32Array, Int64Array, Int8Array, LargeStringArray, StringArray, UInt16Array, UInt32Array, UInt64Array, UInt8Array};
use serde::Serialize;

use super::table::{self, LabelRow};
use super::vocab::LabelMap;
use super::{LabelError, Segment};
use crate::lake::read::{self, SequenceInfo};
use crate::lake::Lake;
use crate::limits::{clip, ECHO_CHARS};

/// Most problems listed per rejected file.
const MAX_PROBLEMS: usize = 50;

/// One cell of an annotation file.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Text (CSV cells are always text; numbers are parsed where numbers are expected).
    Text(String),
    /// A number.
    Number(f64),
    /// Empty or null.
    Null,
}

/// One data row of an annotation file: its row number and its cells by column name.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Where the row is in its file (see the module docs): CSV, the 1-based file line where the
    /// record starts; JSON, the array index + 1; Parquet, the row + 1.
    pub row: usize,
    /// Column name → value.
    pub fields: BTreeMap<String, Value>,
}

/// An input value as a message repeats it: cut short, so a 20 MB cell is not printed back.
fn echo(value: &str) -> String {
    clip(value, ECHO_CHARS)
}

fn io(path: &Path, e: impl std::fmt::Display) -> LabelError {
    LabelError::Io { path: path.to_path_buf(), message: e.to_string() }
}

fn bad_file(path: &Path, row: Option<usize>, message: impl Into<String>) -> LabelError {
    LabelError::Import { file: path.to_path_buf(), row, message: message.into() }
}

/// Reads an annotation file into records, choosing the format by extension
/// (`.csv`, `.json`, `.parquet`/`.pq`).
pub fn read_records(path: &Path) -> Result<Vec<Record>, LabelError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).unwrap_or_default();
    match ext.as_str() {
        "csv" => {
            let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
            parse_csv(&text).map_err(|(row, m)| bad_file(path, row, m))
        }
        "json" => {
            let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
            parse_json(&text).map_err(|(row, m)| bad_file(path, row, m))
        }
        "parquet" | "pq" => read_parquet(path),
        _ => Err(bad_file(path, None, "unknown format: the file name must end in .csv, .json or .parquet")),
    }
}

/// Appended to the CSV text so that an unclosed quote can be told from a closed one: csv reads
/// an unclosed quoted field to the end of its input without an error, so a record that starts in
/// the file and runs to the end of `text + SENTINEL` swallowed the sentinel's `"` (a closed file
/// ends with the sentinel's own one-field record instead, which is dropped).
const CSV_SENTINEL: &[u8] = b"\n\"";

/// Parses CSV with a header line (RFC 4180 quoting, via the `csv` crate).
///
/// Each [`Record::row`] is the 1-based file line where the record starts (the header is line 1),
/// counted from csv's [`csv::Position::line`], so it stays right after blank lines and after
/// records whose quoted fields span several lines. Errors carry that line too.
pub fn parse_csv(text: &str) -> Result<Vec<Record>, (Option<usize>, String)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let input_len = text.len() + CSV_SENTINEL.len();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        // Field counts are checked here, so a ragged row gets this module's message and line.
        .flexible(true)
        .from_reader(text.as_bytes().chain(CSV_SENTINEL));
    let mut header: Option<Vec<String>> = None;
    let mut out = Vec::new();
    let mut cells = csv::StringRecord::new();
    loop {
        let before = reader.position().clone();
        let more = reader.read_record(&mut cells).map_err(|e| (e.position().map(|p| record_start(text, p).1), format!("not valid CSV: {e}")))?;
        if !more {
            break;
        }
        // csv gives a record the reader's position before it, i.e. `before`.
        let (start, line) = record_start(text, cells.position().unwrap_or(&before));
        if start >= text.len() {
            // The sentinel's own record: every quote in the file was closed.
            break;
        }
        if reader.position().byte() >= input_len as u64 {
            return Err((Some(line), "a quoted field is not closed (the record runs to the end of the file)".into()));
        }
        if cells.len() == 1 && cells[0].trim().is_empty() {
            continue;
        }
        let Some(header) = &header else {
            let names: Vec<String> = cells.iter().map(|h| h.trim().to_string()).collect();
            if let Some(dup) = names.iter().enumerate().find(|(i, h)| names[..*i].contains(h)).map(|(_, h)| h) {
                return Err((None, format!("column '{}' appears twice in the header", echo(dup))));
            }
            header = Some(names);
            continue;
        };
        if cells.len() != header.len() {
            return Err((Some(line), format!("{} fields, but the header has {}", cells.len(), header.len())));
        }
        let fields = header
            .iter()
            .zip(cells.iter())
            .map(|(h, c)| (h.clone(), if c.trim().is_empty() { Value::Null } else { Value::Text(c.to_string()) }))
            .collect();
        out.push(Record { row: line, fields });
    }
    if header.is_none() {
        return Err((None, "the file is empty (no header line)".into()));
    }
    Ok(out)
}

/// Where a CSV record really starts: its byte offset in `text` and its 1-based file line.
///
/// csv positions a record where the previous one ended, before the blank lines (and the `\n` of
/// a `\r\n`) it skips, so those are stepped over here and their newlines added to the line.
fn record_start(text: &str, pos: &csv::Position) -> (usize, usize) {
    let from = usize::try_from(pos.byte()).unwrap_or(usize::MAX).min(text.len());
    let skipped = &text.as_bytes()[from..];
    let skipped = &skipped[..skipped.iter().take_while(|b| matches!(b, b'\r' | b'\n')).count()];
    let newlines = skipped.iter().filter(|&&b| b == b'\n').count();
    (from + skipped.len(), usize::try_from(pos.line()).unwrap_or(usize::MAX).saturating_add(newlines))
}

/// Parses a JSON array of objects, or an object with a `segments` array.
pub fn parse_json(text: &str) -> Result<Vec<Record>, (Option<usize>, String)> {
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| (None, format!("not valid JSON: {e}")))?;
    let items = match v {
        serde_json::Value::Array(a) => a,
        serde_json::Value::Object(mut o) => match o.remove("segments") {
            Some(serde_json::Value::Array(a)) => a,
            _ => return Err((None, "expected an array of segment objects, or an object with a \"segments\" array".into())),
        },
        _ => return Err((None, "expected an array of segment objects".into())),
    };
    let mut out = Vec::with_capacity(items.len());
    for (i, item) in items.into_iter().enumerate() {
        let row = i + 1;
        let serde_json::Value::Object(o) = item else { return Err((Some(row), "not an object".into())) };
        let mut fields = BTreeMap::new();
        for (k, v) in o {
            let value = match v {
                serde_json::Value::Null => Value::Null,
                serde_json::Value::String(s) => Value::Text(s),
                serde_json::Value::Number(n) => Value::Number(n.as_f64().unwrap_or(f64::NAN)),
                other => return Err((Some(row), format!("field '{}' is {}, expected a string or a number", echo(&k), echo(&other.to_string())))),
            };
            fields.insert(k, value);
        }
        out.push(Record { row, fields });
    }
    Ok(out)
}

fn read_parquet(path: &Path) -> Result<Vec<Record>, LabelError> {
    let reader = crate::lake::open_parquet(path)
        .map_err(|e| match e {
            crate::lake::LakeError::Io { source, .. } => io(path, source),
            other => bad_file(path, None, format!("not a readable Parquet file: {other}")),
        })?
        .build()
        .map_err(|e| bad_file(path, None, format!("not a readable Parquet file: {e}")))?;
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| bad_file(path, None, format!("reading Parquet: {e}")))?;
        let base = out.len();
        let mut rows: Vec<BTreeMap<String, Value>> = vec![BTreeMap::new(); batch.num_rows()];
        for (field, col) in batch.schema().fields().iter().zip(batch.columns()) {
            let name = field.name();
            let any = col.as_any();
            let values: Vec<Value> = if let Some(a) = any.downcast_ref::<StringArray>() {
                (0..a.len()).map(|i| if a.is_valid(i) { Value::Text(a.value(i).to_string()) } else { Value::Null }).collect()
            } else if let Some(a) = any.downcast_ref::<LargeStringArray>() {
                (0..a.len()).map(|i| if a.is_valid(i) { Value::Text(a.value(i).to_string()) } else { Value::Null }).collect()
            } else if let Some(v) = numbers(col.as_ref()) {
                v.into_iter().map(|x| x.map_or(Value::Null, Value::Number)).collect()
            } else {
                // Columns the importer does not read may have any type.
                continue;
            };
            for (r, v) in rows.iter_mut().zip(values) {
                r.insert(name.clone(), v);
            }
        }
        out.extend(rows.into_iter().enumerate().map(|(i, fields)| Record { row: base + i + 1, fields }));
    }
    Ok(out)
}

/// Any integer or float column as f64 values.
fn numbers(col: &dyn Array) -> Option<Vec<Option<f64>>> {
    macro_rules! try_as {
        ($($t:ty),*) => {$(
            if let Some(a) = col.as_any().downcast_ref::<$t>() {
                return Some((0..a.len()).map(|i| a.is_valid(i).then(|| a.value(i) as f64)).collect());
            }
        )*};
    }
    try_as!(Int8Array, Int16Array, Int32Array, Int64Array, UInt8Array, UInt16Array, UInt32Array, UInt64Array, Float32Array, Float64Array);
    None
}

/// A problem with one row (or the file, `row: None`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Problem {
    /// The row at fault, numbered as [`Record::row`] (CSV: its file line).
    pub row: Option<usize>,
    /// What is wrong.
    pub message: String,
}

/// Finds takes by id or path.
pub struct TakeIndex<'a> {
    by_id: HashMap<&'a str, &'a SequenceInfo>,
    by_path: HashMap<(&'a str, &'a str), &'a SequenceInfo>,
    all: &'a [SequenceInfo],
}

impl<'a> TakeIndex<'a> {
    /// Indexes the lake's takes.
    pub fn new(sequences: &'a [SequenceInfo]) -> TakeIndex<'a> {
        TakeIndex {
            by_id: sequences.iter().map(|s| (s.sequence_id.as_str(), s)).collect(),
            by_path: sequences.iter().map(|s| ((s.source_path.as_str(), s.clip.as_str()), s)).collect(),
            all: sequences,
        }
    }

    /// The take with this id.
    pub fn by_id(&self, id: &str) -> Option<&'a SequenceInfo> {
        self.by_id.get(id).copied()
    }

    /// The take with this path and clip: exact, else the unique take whose path ends with
    /// `/path` (or equals it after normalising `\` and `./`).
    pub fn by_path(&self, path: &str, clip: &str) -> Result<&'a SequenceInfo, String> {
        let norm = path.replace('\\', "/");
        let norm = norm.trim_start_matches("./");
        if let Some(s) = self.by_path.get(&(norm, clip)) {
            return Ok(s);
        }
        let suffix = format!("/{norm}");
        let hits: Vec<&SequenceInfo> = self.all.iter().filter(|s| s.clip == clip && (s.source_path.ends_with(&suffix) || norm.ends_with(&format!("/{}", s.source_path)))).collect();
        match hits.as_slice() {
            [one] => Ok(one),
            [] => {
                let clip_note = if clip.is_empty() { String::new() } else { format!(" and clip '{}'", echo(clip)) };
                Err(format!("no take in the lake has source_path '{}'{clip_note} (the lake has {} takes)", echo(path), self.all.len()))
            }
            many => {
                let names: Vec<&str> = many.iter().take(3).map(|s| s.source_path.as_str()).collect();
                Err(format!("source_path '{}' matches {} takes ({}…); give a longer path or sequence_id", echo(path), many.len(), names.join(", ")))
            }
        }
    }
}

fn text_field(r: &Record, name: &str) -> Result<Option<String>, String> {
    match r.fields.get(name) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Text(s)) => Ok(Some(s.trim().to_string())),
        Some(Value::Number(n)) => Ok(Some(n.to_string())),
    }
}

fn number_field(r: &Record, name: &str) -> Result<Option<f64>, String> {
    match r.fields.get(name) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Number(n)) if n.is_finite() => Ok(Some(*n)),
        Some(Value::Number(n)) => Err(format!("{name} is {n}, not a finite number")),
        Some(Value::Text(s)) => s.trim().parse::<f64>().ok().filter(|v| v.is_finite()).map(Some).ok_or_else(|| format!("{name} '{}' is not a number", echo(s))),
    }
}

fn frame_field(r: &Record, name: &str) -> Result<Option<usize>, String> {
    match number_field(r, name)? {
        None => Ok(None),
        Some(v) if v < 0.0 => Err(format!("{name} {v} is negative")),
        Some(v) if v.fract() != 0.0 => Err(format!("{name} {v} is not a whole frame number")),
        Some(v) if v > i32::MAX as f64 => Err(format!("{name} {v} is too large")),
        Some(v) => Ok(Some(v as usize)),
    }
}

/// One parsed row before the per-take checks.
struct Parsed<'a> {
    row: usize,
    take: &'a SequenceInfo,
    segment: Segment,
    annotator: Option<String>,
    confidence: Option<f32>,
}

fn parse_row<'a>(r: &Record, takes: &TakeIndex<'a>, map: &LabelMap) -> Result<Parsed<'a>, String> {
    let id = text_field(r, "sequence_id")?;
    let path = text_field(r, "source_path")?;
    let clip = text_field(r, "clip")?.unwrap_or_default();
    let take = match (id, path) {
        (Some(id), _) => takes.by_id(&id).ok_or_else(|| format!("no take in the lake has sequence_id '{}'", echo(&id)))?,
        (None, Some(p)) => takes.by_path(&p, &clip)?,
        (None, None) => return Err("neither sequence_id nor source_path is given".into()),
    };
    if !take.ok {
        return Err(format!("take '{}' failed to decode (status 'error'), so it has no frames to label", take.source_path));
    }
    let primitive = text_field(r, "primitive")?.ok_or("primitive is missing")?;
    if !map.knows(&primitive) {
        let known: Vec<&str> = map.primitives().collect();
        return Err(format!("unknown primitive '{}' (label map '{}' knows: {}, ignore)", echo(&primitive), map.name, known.join(", ")));
    }
    let (start, end) = match (frame_field(r, "start_frame")?, frame_field(r, "end_frame")?) {
        (Some(s), Some(e)) => (s, e),
        (None, None) => {
            let (Some(t0), Some(t1)) = (number_field(r, "start_time")?, number_field(r, "end_time")?) else {
                return Err("give start_frame and end_frame, or start_time and end_time (seconds)".into());
            };
            if t0 < 0.0 || t1 < 0.0 {
                return Err(format!("times [{t0}, {t1}) must not be negative"));
            }
            ((t0 * take.fps).round() as usize, (t1 * take.fps).round() as usize)
        }
        _ => return Err("give both start_frame and end_frame".into()),
    };
    let confidence = number_field(r, "confidence")?.map(|c| c as f32);
    if let Some(c) = confidence {
        if !(0.0..=1.0).contains(&c) {
            return Err(format!("confidence {c} is outside 0..=1"));
        }
    }
    Ok(Parsed { row: r.row, take, segment: Segment::new(primitive, start, end), annotator: text_field(r, "annotator")?, confidence })
}

/// The label source name of an annotation file: `import:<file name>`.
pub fn source_name(path: &Path) -> String {
    format!("import:{}", path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned()))
}

/// Checks the records of one file against the lake's takes and a map; every problem is listed.
pub fn check_records(
    records: &[Record],
    takes: &TakeIndex,
    map: &LabelMap,
    source: &str,
    run_id: &str,
) -> Result<Vec<LabelRow>, Vec<Problem>> {
    let mut problems = Vec::new();
    let mut by_take: BTreeMap<&str, Vec<Parsed>> = BTreeMap::new();
    for r in records {
        match parse_row(r, takes, map) {
            Ok(p) => by_take.entry(p.take.sequence_id.as_str()).or_default().push(p),
            Err(message) => problems.push(Problem { row: Some(r.row), message }),
        }
    }
    if records.is_empty() {
        problems.push(Problem { row: None, message: "the file has no segments".into() });
    }
    let mut rows = Vec::new();
    for parsed in by_take.values_mut() {
        parsed.sort_by_key(|p| (p.segment.start, p.segment.end, p.row));
        let frames = parsed[0].take.frame_count;
        let name = &parsed[0].take.source_path;
        for (i, p) in parsed.iter().enumerate() {
            let s = &p.segment;
            if s.end <= s.start {
                problems.push(Problem { row: Some(p.row), message: format!("empty range [{}, {}): end must be after start", s.start, s.end) });
            } else if s.end > frames {
                problems.push(Problem {
                    row: Some(p.row),
                    message: format!("range [{}, {}) is outside take '{name}', which has {frames} frames (0..{frames})", s.start, s.end),
                });
            }
            // An empty range is reported once, not again as an overlap.
            if let Some(prev) = i.checked_sub(1).map(|k| &parsed[k]).filter(|_| s.end > s.start) {
                if s.start < prev.segment.end {
                    problems.push(Problem {
                        row: Some(p.row),
                        message: format!(
                            "'{}' [{}, {}) overlaps row {} '{}' [{}, {}) in take '{name}'",
                            s.primitive, s.start, s.end, prev.row, prev.segment.primitive, prev.segment.start, prev.segment.end
                        ),
                    });
                }
            }
            let mut row = LabelRow::new(p.take, source, s, run_id);
            row.annotator = p.annotator.clone();
            row.confidence = p.confidence;
            row.source_row = Some(p.row as i64);
            rows.push(row);
        }
    }
    if problems.is_empty() {
        Ok(rows)
    } else {
        problems.sort_by_key(|p| p.row);
        problems.truncate(MAX_PROBLEMS);
        Err(problems)
    }
}

/// What one imported file gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileSummary {
    /// The file.
    pub file: String,
    /// Its label source.
    pub source: String,
    /// Segments.
    pub segments: usize,
    /// Distinct takes.
    pub takes: usize,
    /// Labelled frames.
    pub frames: usize,
}

/// What [`import_files`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImportSummary {
    /// One entry per file.
    pub files: Vec<FileSummary>,
    /// How the table changed (one per source); empty for a dry run.
    pub written: Vec<table::ReplaceSummary>,
}

/// Reads and checks every file, then (unless `dry_run`) replaces each file's source in `labels`.
///
/// Nothing is written unless every file is clean; [`LabelError::Rejected`] lists the problems of
/// every bad file. A file that cannot be read or parsed at all is an [`LabelError::Import`] or
/// [`LabelError::Io`] error.
pub fn import_files(lake: &Lake, files: &[PathBuf], map: &LabelMap, dry_run: bool) -> Result<ImportSummary, LabelError> {
    // Held from reading the takes the rows are checked against to the publication.
    let lock = if dry_run { None } else { Some(lake.lock()?) };
    let lake = &lake.live();
    let sequences = read::sequences(lake)?;
    if sequences.is_empty() {
        return Err(LabelError::Invalid(format!("the lake at {} has no takes; run motionlake index first", lake.root().display())));
    }
    let takes = TakeIndex::new(&sequences);
    let run_id = lake.fresh_run_id();
    let mut sources: Vec<(String, Vec<LabelRow>)> = Vec::new();
    let mut summaries = Vec::new();
    let mut failures = Vec::new();
    for path in files {
        let source = source_name(path);
        if sources.iter().any(|(s, _)| *s == source) {
            return Err(bad_file(path, None, format!("two files give the same label source '{source}'; rename one")));
        }
        let records = read_records(path)?;
        match check_records(&records, &takes, map, &source, &run_id) {
            Ok(rows) => {
                let takes_n = rows.iter().map(|r| r.sequence_id.as_str()).collect::<std::collections::BTreeSet<_>>().len();
                summaries.push(FileSummary {
                    file: path.display().to_string(),
                    source: source.clone(),
                    segments: rows.len(),
                    takes: takes_n,
                    frames: rows.iter().map(|r| r.end_frame - r.start_frame).sum(),
                });
                sources.push((source, rows));
            }
            Err(problems) => failures.push((path.clone(), problems)),
        }
    }
    if !failures.is_empty() {
        let files: Vec<String> = failures.iter().map(|(p, problems)| rejected_message(p, problems)).collect();
        return Err(LabelError::Rejected(files.join("\n")));
    }
    let written = match lock {
        None => Vec::new(),
        Some(lock) => table::replace_sources_locked(lake, lock, sources, &run_id)?,
    };
    Ok(ImportSummary { files: summaries, written })
}

/// `file: rejected (N problems):` and one indented line per problem.
pub fn rejected_message(path: &Path, problems: &[Problem]) -> String {
    let mut s = format!("{}: rejected, {} problem{}:", path.display(), problems.len(), if problems.len() == 1 { "" } else { "s" });
    for p in problems {
        match p.row {
            Some(r) => s.push_str(&format!("\n  {} row {r}: {}", path.display(), p.message)),
            None => s.push_str(&format!("\n  {}: {}", path.display(), p.message)),
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One good take, `a.bvh`, of 100 frames.
    fn one_take() -> Vec<SequenceInfo> {
        vec![SequenceInfo {
            sequence_id: "id-a".into(),
            source_path: "corpus/a.bvh".into(),
            source_key: "corpus/a.bvh".into(),
            clip: String::new(),
            format: "bvh".into(),
            ok: true,
            frame_count: 100,
            fps: 30.0,
            skeleton_id: "sk".into(),
            content_hash: String::new(),
            leg_length: None,
        }]
    }

    fn write_csv(dir: &tempfile::TempDir, text: &str) -> PathBuf {
        let path = dir.path().join("segments.csv");
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn csv_quotes_commas_crlf_and_blank_lines() {
        let text = "source_path,primitive,start_frame,end_frame,annotator\r\n\"a, b.bvh\",left_step,0,10,\"say \"\"hi\"\"\"\r\n\r\nc.bvh,none,10,20,\n";
        let r = parse_csv(text).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].fields["source_path"], Value::Text("a, b.bvh".into()));
        assert_eq!(r[0].fields["annotator"], Value::Text("say \"hi\"".into()));
        assert_eq!(r[1].fields["annotator"], Value::Null);
        // Rows are file lines: the header is line 1, line 3 is blank.
        assert_eq!((r[0].row, r[1].row), (2, 4));
        let e = parse_csv("a,b\n1,2,3\n").unwrap_err();
        assert_eq!(e.0, Some(2));
        assert!(parse_csv("a,b\n\"open,2\n").is_err());
    }

    #[test]
    fn csv_quoted_commas_doubled_quotes_bom_and_newlines_parse_to_their_values() {
        let text = "\u{feff}sequence_id,primitive,notes,annotator\n\"x, y\",\"left_step\",\"a \"\"b\"\", c\",\"\"\"\"\nz,none,\"two\r\nlines\",\"\"\n";
        let r = parse_csv(text).unwrap();
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].fields["sequence_id"], Value::Text("x, y".into()), "the BOM is not part of the first column's name");
        assert_eq!(r[0].fields["primitive"], Value::Text("left_step".into()));
        assert_eq!(r[0].fields["notes"], Value::Text("a \"b\", c".into()));
        assert_eq!(r[0].fields["annotator"], Value::Text("\"".into()));
        assert_eq!(r[1].fields["notes"], Value::Text("two\r\nlines".into()));
        assert_eq!(r[1].fields["annotator"], Value::Null);
        assert_eq!((r[0].row, r[1].row), (2, 3));
        // A closed quote as the very last byte (no final newline) is fine.
        let r = parse_csv("a,b\n1,\"x\"").unwrap();
        assert_eq!((r.len(), r[0].row, &r[0].fields["b"]), (1, 2, &Value::Text("x".into())));
        // No header at all, and a header alone.
        assert_eq!(parse_csv("\n \n").unwrap_err().0, None);
        assert!(parse_csv("a,b\n").unwrap().is_empty());
    }

    #[test]
    fn csv_problem_names_the_file_line_after_a_record_with_a_quoted_newline() {
        // Record 1 is line 2, record 2 spans lines 3–4, record 3 starts on line 5; after a blank
        // line 6, record 4 is line 7.
        let text = "source_path,primitive,start_frame,end_frame,annotator\n\
                    a.bvh,left_step,0,10,jd\n\
                    a.bvh,right_step,10,20,\"two\n\
                    lines\"\n\
                    a.bvh,moonwalk,20,30,jd\n\
                    \n\
                    a.bvh,left_step,30,40,jd\n";
        let dir = tempfile::tempdir().unwrap();
        let path = write_csv(&dir, text);
        let records = read_records(&path).unwrap();
        assert_eq!(records.iter().map(|r| r.row).collect::<Vec<_>>(), [2, 3, 5, 7]);
        let sequences = one_take();
        let map = LabelMap::builtin("mixed-10").unwrap();
        let problems = check_records(&records, &TakeIndex::new(&sequences), &map, "import:segments.csv", "run").unwrap_err();
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert_eq!(problems[0].row, Some(5));
        assert!(problems[0].message.starts_with("unknown primitive 'moonwalk'"), "{}", problems[0].message);
        let msg = rejected_message(&path, &problems);
        assert!(msg.contains("segments.csv row 5: unknown primitive 'moonwalk'"), "{msg}");
        // A clean file's rows keep their lines as source_row.
        let clean = text.replace("moonwalk", "right_step");
        let rows = check_records(&parse_csv(&clean).unwrap(), &TakeIndex::new(&sequences), &map, "s", "run").unwrap();
        assert_eq!(rows.iter().map(|r| r.source_row).collect::<Vec<_>>(), [Some(2), Some(3), Some(5), Some(7)]);
    }

    #[test]
    fn csv_unclosed_quote_is_an_error_naming_the_line_where_its_record_starts() {
        let e = parse_csv("a,b\n1,2\n\n3,\"open\n4,5\n").unwrap_err();
        assert_eq!(e.0, Some(4), "{e:?}");
        assert!(e.1.contains("quoted field is not closed"), "{e:?}");
        // After a record with a quoted newline, and with the file ending on a doubled quote.
        let e = parse_csv("a,b\n1,\"x\ny\"\n2,\"z\"\"").unwrap_err();
        assert_eq!(e, (Some(4), "a quoted field is not closed (the record runs to the end of the file)".to_string()));
        let dir = tempfile::tempdir().unwrap();
        let err = read_records(&write_csv(&dir, "a,b\n1,\"open\n")).unwrap_err();
        assert!(err.to_string().ends_with("segments.csv row 2: a quoted field is not closed (the record runs to the end of the file)"), "{err}");
    }

    #[test]
    fn csv_ragged_row_is_an_error_naming_its_line() {
        let e = parse_csv("a,b\n1,\"x\ny\"\n\n1,2,3\n").unwrap_err();
        assert_eq!(e, (Some(5), "3 fields, but the header has 2".to_string()));
        let e = parse_csv("a,b,c\n1,2,3\r\n4,5\r\n").unwrap_err();
        assert_eq!(e, (Some(3), "2 fields, but the header has 3".to_string()));
        let dir = tempfile::tempdir().unwrap();
        let err = read_records(&write_csv(&dir, "a,b\n1\n")).unwrap_err();
        assert!(err.to_string().ends_with("segments.csv row 2: 1 fields, but the header has 2"), "{err}");
    }

    #[test]
    fn json_array_or_segments_object() {
        let a = parse_json(r#"[{"sequence_id": "x", "start_frame": 3, "primitive": "none"}]"#).unwrap();
        assert_eq!(a[0].fields["start_frame"], Value::Number(3.0));
        let b = parse_json(r#"{"segments": [{"sequence_id": "x"}, {"sequence_id": "y"}]}"#).unwrap();
        assert_eq!(b[1].row, 2);
        let e = parse_json(r#"[{"a": [1]}]"#).unwrap_err();
        assert_eq!(e.0, Some(1));
    }
}
