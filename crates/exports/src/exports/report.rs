//! The run report: one self-contained `report.html` that a person opens after a night's run.
//!
//! Everything is inline (CSS, PNGs as data URIs, the graph's SVG), so the file can be mailed or
//! archived alone. Sections carry stable ids (`stages`, `errors`, `primitives`, `takes`,
//! `confusion`, `graph`) that the browser test looks for. Where a section has nothing to show,
//! it says why instead of disappearing.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use arrow_array::StringArray;

use crate::labels::eval;
use crate::labels::plot;
use crate::labels::table::{self, SourceRef, LABELS_TABLE};
use crate::labels::vocab::{LabelMap, DEFAULT_MAP};
use crate::labels::{LabelError, Segment};
use crate::lake::read::{self, column, SequenceInfo};
use crate::lake::schema::SEGMENTS_TABLE;
use crate::lake::{Lake, LakeError};
use motionlake_viz::Canvas;

/// The source the auto-labeller writes.
const AUTO: &str = "auto:contact-v1";
/// Takes pictured.
const PICTURED: usize = 4;

/// What went wrong writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading the lake failed.
    #[error(transparent)]
    Lake(#[from] LakeError),
    /// Reading labels or drawing failed.
    #[error(transparent)]
    Labels(#[from] LabelError),
    /// Writing the file failed.
    #[error("writing {path}: {message}")]
    Io {
        /// The report.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// One stage of the run, for the timings table.
#[derive(Debug, Clone, PartialEq)]
pub struct StageRow {
    /// Stage name.
    pub name: String,
    /// Wall seconds.
    pub seconds: f64,
    /// What it did, in words ("61 files read, 0 failed").
    pub counts: String,
}

/// What the pipeline knows about its run that the lake does not.
#[derive(Debug, Clone, Default)]
pub struct ReportInput {
    /// The pipeline file.
    pub pipeline: String,
    /// The run id.
    pub run_id: String,
    /// ok, bad_input or failed.
    pub status: String,
    /// Why it failed.
    pub error: Option<String>,
    /// When it started (RFC 3339).
    pub started_at: String,
    /// Wall seconds in all.
    pub seconds: f64,
    /// The stages, in order.
    pub stages: Vec<StageRow>,
    /// The graph stage's SVG, when it ran.
    pub graph_svg: Option<PathBuf>,
}

/// What the report shows, for the caller's summary and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReportSummary {
    /// Error rows in `sequences`.
    pub errors: usize,
    /// Takes pictured.
    pub takes_pictured: usize,
    /// True when a confusion matrix is in it.
    pub confusion: bool,
    /// True when the graph picture is in it.
    pub graph: bool,
}

fn html_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Standard base64 (RFC 4648), for data URIs.
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], chunk.get(1).copied().unwrap_or(0), chunk.get(2).copied().unwrap_or(0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn png_data_uri(canvas: &Canvas) -> Result<String, ReportError> {
    let bytes = canvas.png_bytes().map_err(|e| ReportError::Io { path: PathBuf::from("<png>"), message: e.to_string() })?;
    Ok(format!("data:image/png;base64,{}", base64(&bytes)))
}

/// A `file://` link for a source path (archive members link to their archive).
fn file_link(source_path: &str) -> String {
    let file = crate::archive::outer_file(source_path);
    let absolute = std::fs::canonicalize(file).unwrap_or_else(|_| PathBuf::from(file));
    let mut href = String::from("file://");
    for b in absolute.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"/-_.~".contains(&b) {
            href.push(b as char);
        } else {
            let _ = write!(href, "%{b:02X}");
        }
    }
    href
}

struct ErrorRow {
    path: String,
    stage: String,
    kind: String,
    message: String,
}

fn error_rows(lake: &Lake) -> Result<Vec<ErrorRow>, ReportError> {
    let mut out = Vec::new();
    for b in lake.read_table("sequences")? {
        let t = "sequences";
        let status = column::<StringArray>(&b, t, "status")?;
        let path = column::<StringArray>(&b, t, "source_path")?;
        let stage = column::<StringArray>(&b, t, "error_stage")?;
        let kind = column::<StringArray>(&b, t, "error_kind")?;
        let message = column::<StringArray>(&b, t, "error")?;
        for i in 0..b.num_rows() {
            if status.value(i) == "error" {
                out.push(ErrorRow {
                    path: read::text(path, i),
                    stage: read::text(stage, i),
                    kind: read::text(kind, i),
                    message: read::text(message, i),
                });
            }
        }
    }
    out.sort_by(|a, b| (&a.kind, &a.path).cmp(&(&b.kind, &b.path)));
    Ok(out)
}

/// Segments of the lake's model output, or else the auto-labels, by take; with the source's name.
fn primary_segments(lake: &Lake) -> Result<Option<(String, BTreeMap<String, Vec<Segment>>)>, ReportError> {
    if !lake.table_files(SEGMENTS_TABLE)?.is_empty() {
        let (name, segs) = table::read_source_named(lake, &SourceRef::in_table(SEGMENTS_TABLE, SourceRef::ONLY))?;
        if !segs.is_empty() {
            return Ok(Some((format!("segments ({name})"), segs)));
        }
    }
    if table::list_sources(lake, LABELS_TABLE)?.contains_key(AUTO) {
        let (name, segs) = table::read_source_named(lake, &SourceRef::labels(AUTO))?;
        if !segs.is_empty() {
            return Ok(Some((format!("labels ({name})"), segs)));
        }
    }
    Ok(None)
}

const STYLE: &str = "body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}\
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ddd;padding-bottom:.2em}\
table{border-collapse:collapse;margin:.5em 0}td,th{padding:.25em .8em;border-bottom:1px solid #eee;text-align:left;vertical-align:top}\
td.n,th.n{text-align:right;font-variant-numeric:tabular-nums}.meta{color:#666}.ok{color:#137333}.bad{color:#b3261e}\
.note{color:#666;font-style:italic}img{max-width:100%;image-rendering:pixelated;border:1px solid #eee}\
figure{margin:1em 0}figcaption{color:#555;font-size:.9em}details{margin:.3em 0}code{font-size:.92em}\
.graph svg{max-width:100%;height:auto}";

/// Writes `report.html` for the run into `path` (through a temporary file and a rename).
pub fn write_report(lake: &Lake, input: &ReportInput, path: &Path) -> Result<ReportSummary, ReportError> {
    let mut summary = ReportSummary::default();
    let mut h = String::new();
    let status_class = if input.status == "ok" { "ok" } else { "bad" };
    let _ = write!(
        h,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>motionlake run {id}</title><style>{STYLE}</style></head><body>\n\
         <h1>motionlake run report</h1>\n<p class=\"meta\">pipeline <code>{pipeline}</code> · run <code>{id}</code> · started {started} · \
         {secs:.1} s · status <b class=\"{status_class}\">{status}</b> · motionlake {version}</p>\n",
        id = html_escape(&input.run_id),
        pipeline = html_escape(&input.pipeline),
        started = html_escape(&input.started_at),
        secs = input.seconds,
        status = html_escape(&input.status),
        version = env!("CARGO_PKG_VERSION"),
    );
    if let Some(e) = &input.error {
        let _ = writeln!(h, "<p class=\"bad\">{}</p>", html_escape(e));
    }

    // Stages.
    h.push_str("<section id=\"stages\"><h2>Stages</h2>\n<table><tr><th>stage</th><th class=\"n\">seconds</th><th>what it did</th></tr>\n");
    for s in &input.stages {
        let _ = writeln!(h, "<tr><td>{}</td><td class=\"n\">{:.2}</td><td>{}</td></tr>", html_escape(&s.name), s.seconds, html_escape(&s.counts));
    }
    h.push_str("</table>\n");
    let sequences = read::sequences(lake)?;
    let (ok, frames): (usize, usize) = (sequences.iter().filter(|s| s.ok).count(), sequences.iter().map(|s| s.frame_count).sum());
    let _ = writeln!(h, "<p>The lake holds {ok} takes ({frames} frames) from {} rows of <code>sequences</code>.</p></section>", sequences.len());

    // Errors grouped by kind.
    let errors = error_rows(lake)?;
    summary.errors = errors.len();
    h.push_str("<section id=\"errors\"><h2>Errors</h2>\n");
    if errors.is_empty() {
        h.push_str("<p class=\"note\">No file in the lake failed to read or decode.</p>\n");
    } else {
        let mut by_kind: BTreeMap<&str, Vec<&ErrorRow>> = BTreeMap::new();
        for e in &errors {
            by_kind.entry(e.kind.as_str()).or_default().push(e);
        }
        let _ = writeln!(h, "<p>{} files are error rows in <code>sequences</code> (status = 'error'), by kind:</p>", errors.len());
        for (kind, rows) in by_kind {
            let _ = writeln!(h, "<details open><summary><b>{}</b>: {} files</summary><table>", html_escape(kind), rows.len());
            for e in rows {
                let _ = writeln!(
                    h,
                    "<tr><td><a href=\"{}\">{}</a></td><td>{}</td><td>{}</td></tr>",
                    html_escape(&file_link(&e.path)),
                    html_escape(&e.path),
                    html_escape(&e.stage),
                    html_escape(&e.message)
                );
            }
            h.push_str("</table></details>\n");
        }
    }
    h.push_str("</section>\n");

    // Primitive statistics.
    let primary = primary_segments(lake)?;
    let fps: BTreeMap<&str, f64> = sequences.iter().map(|s| (s.sequence_id.as_str(), s.fps)).collect();
    h.push_str("<section id=\"primitives\"><h2>Primitives</h2>\n");
    match &primary {
        None => h.push_str("<p class=\"note\">No segments or auto-labels in the lake yet.</p>\n"),
        Some((name, by_take)) => {
            let mut stats: BTreeMap<&str, (usize, usize, f64)> = BTreeMap::new();
            for (id, segs) in by_take {
                let rate = fps.get(id.as_str()).copied().filter(|f| *f > 0.0).unwrap_or(30.0);
                for s in segs {
                    let e = stats.entry(s.primitive.as_str()).or_default();
                    e.0 += 1;
                    e.1 += s.end - s.start;
                    e.2 += (s.end - s.start) as f64 / rate;
                }
            }
            let total: usize = stats.values().map(|v| v.1).sum();
            let _ = writeln!(h, "<p>From {} over {} takes.</p>", html_escape(name), by_take.len());
            h.push_str("<table><tr><th>primitive</th><th class=\"n\">segments</th><th class=\"n\">frames</th><th class=\"n\">share</th><th class=\"n\">mean length (s)</th></tr>\n");
            let mut rows: Vec<_> = stats.into_iter().collect();
            rows.sort_by(|a, b| b.1 .1.cmp(&a.1 .1).then(a.0.cmp(b.0)));
            for (p, (n, f, secs)) in rows {
                let _ = writeln!(
                    h,
                    "<tr><td>{}</td><td class=\"n\">{n}</td><td class=\"n\">{f}</td><td class=\"n\">{:.1} %</td><td class=\"n\">{:.2}</td></tr>",
                    html_escape(p),
                    100.0 * f as f64 / total.max(1) as f64,
                    secs / n.max(1) as f64
                );
            }
            h.push_str("</table>\n");
        }
    }
    h.push_str("</section>\n");

    // Motion images with segment strips.
    let map = LabelMap::builtin(DEFAULT_MAP)?;
    h.push_str("<section id=\"takes\"><h2>Takes</h2>\n");
    // An absent source is "none yet"; a source that is there but cannot be read says why.
    let mut unreadable = Vec::new();
    let mut read_present = |present: bool, source: SourceRef| -> BTreeMap<String, Vec<Segment>> {
        if !present {
            return BTreeMap::new();
        }
        table::read_source(lake, &source).unwrap_or_else(|e| {
            unreadable.push(format!("{source} could not be read: {e}"));
            BTreeMap::new()
        })
    };
    let auto = read_present(table::list_sources(lake, LABELS_TABLE)?.contains_key(AUTO), SourceRef::labels(AUTO));
    let model = read_present(!lake.table_files(SEGMENTS_TABLE)?.is_empty(), SourceRef::in_table(SEGMENTS_TABLE, SourceRef::ONLY));
    for note in &unreadable {
        let _ = writeln!(h, "<p class=\"bad\">{}</p>", html_escape(note));
    }
    let mut candidates: Vec<&SequenceInfo> = sequences.iter().filter(|s| s.ok && s.frame_count > 0).collect();
    // The longest takes that have strips to show first; ties by id so reruns picture the same takes.
    candidates.sort_by(|a, b| {
        let strips = |s: &SequenceInfo| usize::from(auto.contains_key(&s.sequence_id)) + usize::from(model.contains_key(&s.sequence_id));
        strips(b).cmp(&strips(a)).then(b.frame_count.cmp(&a.frame_count)).then(a.sequence_id.cmp(&b.sequence_id))
    });
    if candidates.is_empty() {
        h.push_str("<p class=\"note\">No decoded takes to picture.</p>\n");
    }
    for info in candidates.into_iter().take(PICTURED) {
        let image = plot::lake_motion_image(lake, info, plot::PICTURE_IMAGE_HEIGHT)?;
        let mut sources = Vec::new();
        if let Some(s) = auto.get(&info.sequence_id) {
            sources.push((AUTO.to_string(), s.clone()));
        }
        if let Some(s) = model.get(&info.sequence_id) {
            sources.push(("segments".to_string(), s.clone()));
        }
        let px = if info.frame_count > 1000 { 1 } else { 2 };
        let canvas = plot::take_picture(&image, &sources, &map, None, px)?;
        let name = if info.clip.is_empty() { info.source_path.clone() } else { format!("{} · {}", info.source_path, info.clip) };
        let _ = writeln!(
            h,
            "<figure><img alt=\"motion image of {alt}\" src=\"{src}\"><figcaption>{alt}: {} frames at {:.0} fps; strips: {}</figcaption></figure>",
            info.frame_count,
            info.fps,
            if sources.is_empty() { "none yet".to_string() } else { sources.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>().join(", ") },
            alt = html_escape(&name),
            src = png_data_uri(&canvas)?,
        );
        summary.takes_pictured += 1;
    }
    h.push_str("</section>\n");

    // Confusion matrix: the model's segments against the auto-labels.
    h.push_str("<section id=\"confusion\"><h2>Confusion matrix</h2>\n");
    let scored = if auto.is_empty() || model.is_empty() {
        None
    } else {
        Some(eval::evaluate_sources(lake, &SourceRef::labels(AUTO), &SourceRef::in_table(SEGMENTS_TABLE, SourceRef::ONLY), &map, None))
    };
    match scored {
        None => h.push_str("<p class=\"note\">Needs both auto-labels and a model's segments for the same takes.</p>\n"),
        Some(Err(e)) => {
            let _ = writeln!(h, "<p class=\"bad\">The model's segments could not be scored against the auto-labels: {}</p>", html_escape(&e.to_string()));
        }
        Some(Ok(report)) => {
            let m = &report.metrics;
            let title = format!("{} vs {} ({})", report.candidate, report.reference, report.label_map);
            let canvas = plot::confusion_canvas(&m.confusion, &m.classes, &title);
            let _ = writeln!(
                h,
                "<p>{} against {} over {} takes: frame accuracy {:.1} %, edit {:.1}, F1@{{10,25,50}} {:.1} / {:.1} / {:.1}. \
                 Against its own training labels this measures fit, not generalisation.</p>",
                html_escape(&report.candidate),
                html_escape(&report.reference),
                m.takes,
                m.all.accuracy,
                m.all.edit,
                m.all.f1.first().copied().unwrap_or(0.0),
                m.all.f1.get(1).copied().unwrap_or(0.0),
                m.all.f1.get(2).copied().unwrap_or(0.0)
            );
            let _ = writeln!(h, "<figure><img alt=\"confusion matrix\" src=\"{}\"></figure>", png_data_uri(&canvas)?);
            summary.confusion = true;
        }
    }
    h.push_str("</section>\n");

    // The motion graph.
    h.push_str("<section id=\"graph\" class=\"graph\"><h2>Motion graph</h2>\n");
    match input.graph_svg.as_ref().map(|p| (p, std::fs::read_to_string(p))) {
        Some((p, Err(e))) => {
            let _ = writeln!(h, "<p class=\"bad\">{} could not be read: {}</p>", html_escape(&p.display().to_string()), html_escape(&e.to_string()));
        }
        Some((p, Ok(svg))) => {
            let start = svg.find("<svg").unwrap_or(0);
            let _ = writeln!(h, "<p>From <code>{}</code>.</p>", html_escape(&p.display().to_string()));
            h.push_str(&svg[start..]);
            h.push('\n');
            summary.graph = true;
        }
        None => h.push_str("<p class=\"note\">The pipeline has no [graph] stage, or it did not run.</p>\n"),
    }
    h.push_str("</section>\n</body></html>\n");

    crate::lake::write_atomic(path, h.as_bytes()).map_err(|e| ReportError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        let cases = [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")];
        for (plain, coded) in cases {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
    }

    #[test]
    fn escaping_and_links() {
        assert_eq!(html_escape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
        assert!(file_link("/tmp/a b.zip!/x.bvh").ends_with("/tmp/a%20b.zip"));
    }
}
