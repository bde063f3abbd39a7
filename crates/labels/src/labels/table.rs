//! The `labels` table: rows, batches, label sources, and replacing one source atomically.
//!
//! Publishing a lake table replaces it whole, so adding a source means: read every row, drop the
//! rows of that source, add the new ones, publish ([`replace_source`]). The read happens under
//! the lake's write lock, so two label writers running at once both land, one after the other.
//!
//! A [`SourceRef`] names a source in *any* table with the label columns (`sequence_id`, `source`,
//! `primitive`, `start_frame`, `end_frame`; int32 or int64 frames): `labels` today, a model's
//! `segments` table later.

use std::collections::BTreeMap;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float32Array, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray};

use super::{LabelError, Segment};
use crate::lake::read::SequenceInfo;
use crate::lake::schema::SEGMENTS_TABLE;
use crate::lake::tables::named_batch;
use crate::lake::{Lake, LakeError, TableSchema, WriteLock};

/// The table label commands write.
pub const LABELS_TABLE: &str = "labels";

/// One row of `labels` (see `schemas/labels.toml` for each column's meaning).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelRow {
    /// The take.
    pub sequence_id: String,
    /// The label source.
    pub source: String,
    /// The primitive.
    pub primitive: String,
    /// First frame.
    pub start_frame: usize,
    /// One past the last frame.
    pub end_frame: usize,
    /// start_frame / fps.
    pub start_time: f64,
    /// end_frame / fps.
    pub end_time: f64,
    /// Who labelled it.
    pub annotator: Option<String>,
    /// 0..=1 when known.
    pub confidence: Option<f32>,
    /// Data row of the imported file, 1-based.
    pub source_row: Option<i64>,
    /// The run that wrote it.
    pub run_id: String,
}

impl LabelRow {
    /// A row for `segment` of take `info`, with times from the take's fps.
    pub fn new(info: &SequenceInfo, source: &str, segment: &Segment, run_id: &str) -> LabelRow {
        let t = |f: usize| if info.fps > 0.0 { f as f64 / info.fps } else { 0.0 };
        LabelRow {
            sequence_id: info.sequence_id.clone(),
            source: source.to_string(),
            primitive: segment.primitive.clone(),
            start_frame: segment.start,
            end_frame: segment.end,
            start_time: t(segment.start),
            end_time: t(segment.end),
            annotator: None,
            confidence: None,
            source_row: None,
            run_id: run_id.to_string(),
        }
    }

    /// The row's range as a [`Segment`].
    pub fn segment(&self) -> Segment {
        Segment::new(self.primitive.clone(), self.start_frame, self.end_frame)
    }
}

/// A label source in a table: `labels` + `auto:contact-v2`, or `segments` + a model id.
///
/// Written as text (`graph --source`, `render --labels`, `labels explain --labels`,
/// `eval --reference/--candidate`, `[graph] source`) in one grammar, which [`SourceRef::parse`]
/// reads and `Display` writes:
///
/// | text | the source |
/// | --- | --- |
/// | `segments` | the segments table's only model (an error naming them if there are several) |
/// | `segments:<model id>` | that model's segments; a unique prefix of the id will do |
/// | `labels` | the labels table's only source |
/// | `labels:<source>` | that labels source, whatever its name |
/// | anything else, e.g. `auto:contact-v2` | that labels source (a unique prefix will do) |
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Deserialize)]
#[serde(from = "String")]
pub struct SourceRef {
    /// The table that holds it.
    pub table: String,
    /// The value of its `source` column; [`SourceRef::ONLY`] for the table's only source.
    pub source: String,
}

impl SourceRef {
    /// The `source` that means a table's only source.
    pub const ONLY: &'static str = "*";

    /// A source of the `labels` table.
    pub fn labels(source: impl Into<String>) -> SourceRef {
        SourceRef { table: LABELS_TABLE.to_string(), source: source.into() }
    }

    /// A source of another table with the same columns.
    pub fn in_table(table: impl Into<String>, source: impl Into<String>) -> SourceRef {
        SourceRef { table: table.into(), source: source.into() }
    }

    /// The inverse of `Display`, in the grammar of the type's docs.
    pub fn parse(spec: &str) -> SourceRef {
        for table in [SEGMENTS_TABLE, LABELS_TABLE] {
            if spec == table {
                return SourceRef::in_table(table, Self::ONLY);
            }
            if let Some(source) = spec.strip_prefix(table).and_then(|rest| rest.strip_prefix(':')) {
                return SourceRef::in_table(table, source);
            }
        }
        SourceRef::labels(spec)
    }
}

impl From<String> for SourceRef {
    fn from(spec: String) -> SourceRef {
        SourceRef::parse(&spec)
    }
}

impl std::str::FromStr for SourceRef {
    type Err = std::convert::Infallible;

    fn from_str(spec: &str) -> Result<SourceRef, Self::Err> {
        Ok(SourceRef::parse(spec))
    }
}

impl std::fmt::Display for SourceRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.source == Self::ONLY {
            return f.write_str(&self.table);
        }
        // A labels source whose bare name would read as another source keeps its table.
        let reads_as_table = [SEGMENTS_TABLE, LABELS_TABLE].iter().any(|t| self.source == *t || self.source.strip_prefix(t).is_some_and(|r| r.starts_with(':')));
        if self.table == LABELS_TABLE && !reads_as_table {
            f.write_str(&self.source)
        } else {
            write!(f, "{}:{}", self.table, self.source)
        }
    }
}

fn corrupt(table: &str, message: String) -> LabelError {
    LabelError::Lake(LakeError::Corrupt { table: table.to_string(), message })
}

fn strings<'a>(b: &'a RecordBatch, table: &str, name: &str) -> Result<&'a StringArray, LabelError> {
    b.column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<StringArray>())
        .ok_or_else(|| corrupt(table, format!("column '{name}' is missing or not utf8")))
}

/// Frame columns may be int32 (`labels`) or int64 (tables written by other tools).
fn frame_values(b: &RecordBatch, table: &str, name: &str) -> Result<Vec<Option<i64>>, LabelError> {
    let c = b.column_by_name(name).ok_or_else(|| corrupt(table, format!("column '{name}' is missing")))?;
    if let Some(a) = c.as_any().downcast_ref::<Int32Array>() {
        return Ok((0..a.len()).map(|i| a.is_valid(i).then(|| i64::from(a.value(i)))).collect());
    }
    if let Some(a) = c.as_any().downcast_ref::<Int64Array>() {
        return Ok((0..a.len()).map(|i| a.is_valid(i).then(|| a.value(i))).collect());
    }
    Err(corrupt(table, format!("column '{name}' is not int32 or int64")))
}

fn opt_text(a: Option<&StringArray>, i: usize) -> Option<String> {
    a.filter(|a| a.is_valid(i)).map(|a| a.value(i).to_string())
}

/// Reads every row of a table with the label columns; optional columns default (times from
/// frames are 0, annotator/confidence/source_row null, run_id empty).
pub fn read_rows(lake: &Lake, table: &str) -> Result<Vec<LabelRow>, LabelError> {
    let mut out = Vec::new();
    for b in lake.read_table(table)? {
        let id = strings(&b, table, "sequence_id")?;
        let source = strings(&b, table, "source")?;
        let primitive = strings(&b, table, "primitive")?;
        let start = frame_values(&b, table, "start_frame")?;
        let end = frame_values(&b, table, "end_frame")?;
        let f64_col = |n: &str| b.column_by_name(n).and_then(|c| c.as_any().downcast_ref::<Float64Array>().cloned());
        let (start_time, end_time) = (f64_col("start_time"), f64_col("end_time"));
        let annotator = b.column_by_name("annotator").and_then(|c| c.as_any().downcast_ref::<StringArray>());
        let confidence = b.column_by_name("confidence").and_then(|c| c.as_any().downcast_ref::<Float32Array>());
        let source_row = b.column_by_name("source_row").and_then(|c| c.as_any().downcast_ref::<Int64Array>());
        let run_id = b.column_by_name("run_id").and_then(|c| c.as_any().downcast_ref::<StringArray>());
        for i in 0..b.num_rows() {
            let (Some(s), Some(e)) = (start[i], end[i]) else {
                return Err(corrupt(table, format!("row {i}: start_frame or end_frame is null")));
            };
            if s < 0 || e < s {
                return Err(corrupt(table, format!("row {i}: bad frame range [{s}, {e})")));
            }
            let ft = |a: &Option<Float64Array>| a.as_ref().filter(|a| a.is_valid(i)).map_or(0.0, |a| a.value(i));
            out.push(LabelRow {
                sequence_id: id.value(i).to_string(),
                source: source.value(i).to_string(),
                primitive: primitive.value(i).to_string(),
                start_frame: s as usize,
                end_frame: e as usize,
                start_time: ft(&start_time),
                end_time: ft(&end_time),
                annotator: opt_text(annotator, i),
                confidence: confidence.filter(|a| a.is_valid(i)).map(|a| a.value(i)),
                source_row: source_row.filter(|a| a.is_valid(i)).map(|a| a.value(i)),
                run_id: opt_text(run_id, i).unwrap_or_default(),
            });
        }
    }
    Ok(out)
}

/// Sources present in a table: source → (takes, segments). Empty when the table does not exist.
pub fn list_sources(lake: &Lake, table: &str) -> Result<BTreeMap<String, (usize, usize)>, LabelError> {
    let mut takes: BTreeMap<String, std::collections::BTreeSet<String>> = BTreeMap::new();
    let mut segments: BTreeMap<String, usize> = BTreeMap::new();
    for r in read_rows(lake, table)? {
        takes.entry(r.source.clone()).or_default().insert(r.sequence_id);
        *segments.entry(r.source).or_default() += 1;
    }
    Ok(takes.into_iter().map(|(s, t)| (s.clone(), (t.len(), segments.get(&s).copied().unwrap_or(0)))).collect())
}

/// The rows of one source per take, each take's rows sorted by start frame, with the source's
/// full name.
///
/// The name may be a source, a unique prefix of one (model ids are long), or `*` for the table's
/// only source. Fails with the list of available sources when nothing or several match.
pub fn read_source_rows(lake: &Lake, source: &SourceRef) -> Result<(SourceRef, BTreeMap<String, Vec<LabelRow>>), LabelError> {
    let mut by_source: BTreeMap<String, BTreeMap<String, Vec<LabelRow>>> = BTreeMap::new();
    for r in read_rows(lake, &source.table)? {
        by_source.entry(r.source.clone()).or_default().entry(r.sequence_id.clone()).or_default().push(r);
    }
    let wanted = source.source.as_str();
    let matches: Vec<String> = if by_source.contains_key(wanted) {
        vec![wanted.to_string()]
    } else {
        by_source.keys().filter(|k| wanted == SourceRef::ONLY || (!wanted.is_empty() && k.starts_with(wanted))).cloned().collect()
    };
    let (Some(name), 1) = (matches.first(), matches.len()) else {
        return Err(LabelError::Invalid(format!(
            "table '{}' has {} label source matching '{}' (sources: {})",
            source.table,
            if matches.is_empty() { "no" } else { "more than one" },
            source.source,
            if by_source.is_empty() { "none".to_string() } else { by_source.keys().map(String::as_str).collect::<Vec<_>>().join(", ") }
        )));
    };
    let mut out = by_source.remove(name).unwrap_or_default();
    for rows in out.values_mut() {
        rows.sort_by_key(|r| (r.start_frame, r.end_frame));
    }
    Ok((SourceRef::in_table(source.table.clone(), name.clone()), out))
}

/// The segments of one source per take, each take's segments sorted by start frame, with the
/// source's full name (see [`read_source_rows`] for how the name is matched).
pub fn read_source_named(lake: &Lake, source: &SourceRef) -> Result<(SourceRef, BTreeMap<String, Vec<Segment>>), LabelError> {
    let (name, rows) = read_source_rows(lake, source)?;
    Ok((name, rows.into_iter().map(|(id, rows)| (id, rows.iter().map(LabelRow::segment).collect())).collect()))
}

/// [`read_source_named`] without the name.
pub fn read_source(lake: &Lake, source: &SourceRef) -> Result<BTreeMap<String, Vec<Segment>>, LabelError> {
    Ok(read_source_named(lake, source)?.1)
}

/// Converts rows to a `labels` batch checked against the schema.
pub fn labels_batch(schema: &arrow_schema::SchemaRef, rows: &[LabelRow]) -> Result<RecordBatch, LabelError> {
    let text = |f: &dyn Fn(&LabelRow) -> Option<&str>| -> ArrayRef { Arc::new(rows.iter().map(f).collect::<StringArray>()) };
    let frame = |f: &dyn Fn(&LabelRow) -> usize| -> Result<ArrayRef, LabelError> {
        let v: Result<Vec<i32>, _> = rows.iter().map(|r| i32::try_from(f(r))).collect();
        let v = v.map_err(|_| LabelError::Invalid("a frame number does not fit in int32".into()))?;
        Ok(Arc::new(Int32Array::from(v)))
    };
    named_batch(
        schema,
        vec![
            ("sequence_id", text(&|r| Some(r.sequence_id.as_str()))),
            ("source", text(&|r| Some(r.source.as_str()))),
            ("primitive", text(&|r| Some(r.primitive.as_str()))),
            ("start_frame", frame(&|r| r.start_frame)?),
            ("end_frame", frame(&|r| r.end_frame)?),
            ("start_time", Arc::new(rows.iter().map(|r| r.start_time).collect::<Float64Array>())),
            ("end_time", Arc::new(rows.iter().map(|r| r.end_time).collect::<Float64Array>())),
            ("annotator", text(&|r| r.annotator.as_deref())),
            ("confidence", Arc::new(rows.iter().map(|r| r.confidence).collect::<Float32Array>())),
            ("source_row", Arc::new(rows.iter().map(|r| r.source_row).collect::<Int64Array>())),
            ("run_id", text(&|r| Some(r.run_id.as_str()))),
        ],
    )
    .map_err(|e| LabelError::Arrow { table: LABELS_TABLE.into(), message: e.to_string() })
}

/// What [`replace_source`] did.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct ReplaceSummary {
    /// The source written.
    pub source: String,
    /// Rows of that source removed (its previous version).
    pub removed: usize,
    /// Rows written for it.
    pub written: usize,
    /// Rows of other sources kept.
    pub kept: usize,
    /// The run that published the table.
    pub run_id: String,
}

/// Replaces every row of `source` in `labels` by `rows` (all of which must carry that source),
/// keeping the other sources, and publishes the table atomically.
pub fn replace_source(lake: &Lake, source: &str, rows: Vec<LabelRow>, run_id: &str) -> Result<ReplaceSummary, LabelError> {
    let lock = lake.lock()?;
    replace_source_locked(lake, lock, source, rows, run_id)
}

/// [`replace_source`] under a lock held since the rows were computed.
pub fn replace_source_locked(lake: &Lake, lock: WriteLock, source: &str, rows: Vec<LabelRow>, run_id: &str) -> Result<ReplaceSummary, LabelError> {
    let mut out = replace_sources_locked(lake, lock, vec![(source.to_string(), rows)], run_id)?;
    out.pop().ok_or_else(|| LabelError::Invalid("nothing was replaced".into()))
}

/// [`replace_source`] for several sources in one publication (one snapshot per run id: a run
/// must never write into a snapshot it already published).
pub fn replace_sources(lake: &Lake, sources: Vec<(String, Vec<LabelRow>)>, run_id: &str) -> Result<Vec<ReplaceSummary>, LabelError> {
    let lock = lake.lock()?;
    replace_sources_locked(lake, lock, sources, run_id)
}

/// [`replace_sources`] under the lake's write lock, held since the rows were computed from the
/// lake (so no take changed under them).
pub fn replace_sources_locked(lake: &Lake, lock: WriteLock, sources: Vec<(String, Vec<LabelRow>)>, run_id: &str) -> Result<Vec<ReplaceSummary>, LabelError> {
    let lake = &lake.live();
    for (source, rows) in &sources {
        if source.is_empty() {
            return Err(LabelError::Invalid("a label source name must not be empty".into()));
        }
        if let Some(r) = rows.iter().find(|r| &r.source != source) {
            return Err(LabelError::Invalid(format!("row of source '{}' given while replacing '{source}'", r.source)));
        }
    }
    let existing = read_rows(lake, LABELS_TABLE)?;
    let replaced: std::collections::HashSet<&str> = sources.iter().map(|(s, _)| s.as_str()).collect();
    let mut removed: BTreeMap<&str, usize> = BTreeMap::new();
    let mut all: Vec<LabelRow> = Vec::with_capacity(existing.len());
    for r in &existing {
        if let Some(s) = replaced.get(r.source.as_str()) {
            *removed.entry(s).or_default() += 1;
        } else {
            all.push(r.clone());
        }
    }
    let kept = all.len();
    let mut summaries = Vec::new();
    for (source, rows) in &sources {
        summaries.push(ReplaceSummary {
            source: source.clone(),
            removed: removed.get(source.as_str()).copied().unwrap_or(0),
            written: rows.len(),
            kept,
            run_id: run_id.to_string(),
        });
    }
    all.extend(sources.into_iter().flat_map(|(_, rows)| rows));
    all.sort_by(|a, b| (&a.source, &a.sequence_id, a.start_frame).cmp(&(&b.source, &b.sequence_id, b.start_frame)));
    let schema = TableSchema::load(LABELS_TABLE)?;
    if lake.root().join(crate::lake::META_DIR).join("snapshots").join(run_id).exists() {
        return Err(LabelError::Invalid(format!("run id '{run_id}' was already used in this lake; take one from Lake::fresh_run_id")));
    }
    let snapshot = lake.begin_snapshot_locked(lock, run_id, &[LABELS_TABLE])?;
    let mut writer = snapshot.writer(&schema, "labels");
    for chunk in all.chunks(64 << 10) {
        writer.write(&labels_batch(writer.schema(), chunk)?)?;
    }
    writer.finish()?;
    snapshot.publish()?;
    Ok(summaries)
}

#[cfg(test)]
mod source_grammar {
    use super::*;

    #[test]
    fn parse_reads_every_form_of_the_grammar() {
        let cases = [
            ("segments", SEGMENTS_TABLE, SourceRef::ONLY),
            ("segments:eb95", SEGMENTS_TABLE, "eb95"),
            ("labels", LABELS_TABLE, SourceRef::ONLY),
            ("labels:segments", LABELS_TABLE, "segments"),
            ("auto:contact-v2", LABELS_TABLE, "auto:contact-v2"),
            ("import:walks.csv", LABELS_TABLE, "import:walks.csv"),
            ("segmentsfoo", LABELS_TABLE, "segmentsfoo"),
        ];
        for (text, table, source) in cases {
            assert_eq!(SourceRef::parse(text), SourceRef::in_table(table, source), "{text}");
        }
    }

    #[test]
    fn display_is_the_inverse_of_parse_for_every_name() {
        let names = ["*", "segments", "labels", "segments:x", "labels:y", "auto:contact-v2", "segmentsfoo", "", ":"];
        for table in [LABELS_TABLE, SEGMENTS_TABLE] {
            for name in names {
                let source = SourceRef::in_table(table, name);
                assert_eq!(SourceRef::parse(&source.to_string()), source, "{table} {name:?} written as {source}");
            }
        }
        assert_eq!(SourceRef::labels("auto:contact-v2").to_string(), "auto:contact-v2");
        assert_eq!(SourceRef::labels("segments").to_string(), "labels:segments");
        assert_eq!(SourceRef::in_table(SEGMENTS_TABLE, "*").to_string(), "segments");
    }
}
