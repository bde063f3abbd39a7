//! The run report: one self-contained `report.html` that a person opens after a night's run.
//!
//! Everything is inline (CSS, PNGs as data URIs, the graph's SVG), so the file can be mailed or
//! archived alone. Sections carry stable ids (`stages`, `errors`, `primitives`, `takes`, `player`,
//! `confusion`, `graph`) that the browser test looks for. Where a section has nothing to show,
//! it says why instead of disappearing.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use arrow_array::StringArray;

use crate::config::ConfigError;
use crate::labels::contact;
use crate::labels::eval;
use crate::labels::plot;
use crate::labels::table::{self, SourceRef, LABELS_TABLE};
use crate::labels::vocab::{LabelMap, DEFAULT_MAP};
use crate::labels::{LabelError, Segment};
use crate::lake::read::{self, column, SequenceInfo};
use crate::lake::schema::SEGMENTS_TABLE;
use crate::lake::{Lake, LakeError};
use motionlake_viz::html::escape as html_escape;
use motionlake_viz::Canvas;

/// Most takes a report pictures.
const MAX_PICTURED: usize = 64;

/// What went wrong writing the report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading the lake failed.
    #[error(transparent)]
    Lake(#[from] LakeError),
    /// Reading labels or drawing failed.
    #[error(transparent)]
    Labels(#[from] LabelError),
    /// Making the player failed.
    #[error("the player: {0}")]
    View(#[from] motionlake_view::ViewError),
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

/// `[report]`: what the run report compares and pictures.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportConfig {
    /// The label source drawn beside the model's segments and scored against them [default:
    /// the pipeline's `[labels]` source, else auto:contact-v2].
    #[serde(default)]
    pub labels: Option<String>,
    /// The classes of the strips and the confusion matrix (a built-in map or a TOML file).
    #[serde(default = "default_label_map")]
    pub label_map: String,
    /// Takes pictured, 0 to 64.
    #[serde(default = "default_takes")]
    pub takes: usize,
}

fn default_label_map() -> String {
    DEFAULT_MAP.to_string()
}
fn default_takes() -> usize {
    4
}

impl Default for ReportConfig {
    fn default() -> Self {
        ReportConfig { labels: None, label_map: default_label_map(), takes: default_takes() }
    }
}

impl ReportConfig {
    /// The label source the report reads.
    pub fn labels(&self) -> &str {
        self.labels.as_deref().unwrap_or(contact::SOURCE)
    }

    /// Checks the number of takes and that the label map loads.
    pub fn validate(&self) -> Result<(), ConfigError> {
        // No flags: the report is a pipeline's, so keys are named as the file spells them.
        let bad = |key: &'static str, message: String| ConfigError::new("report", key, message).without_flag();
        if self.takes > MAX_PICTURED {
            return Err(bad("takes", format!("must be 0 to {MAX_PICTURED}, not {}", self.takes)));
        }
        if self.labels().trim().is_empty() {
            return Err(bad("labels", "must name a label source".into()));
        }
        LabelMap::load(&self.label_map).map(|_| ()).map_err(|e| bad("label_map", e.to_string()))
    }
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
    /// Takes in the embedded player (the pictured ones).
    pub takes_played: usize,
}

fn png_data_uri(canvas: &Canvas) -> Result<String, ReportError> {
    canvas.png_data_uri().map_err(|e| ReportError::Io { path: PathBuf::from("<png>"), message: e.to_string() })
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

/// Everything the report shows, read from the lake once: each table and source is read a
/// single time, and a read error fails the report instead of passing for "no data".
struct Gathered {
    sequences: Vec<SequenceInfo>,
    errors: Vec<ErrorRow>,
    /// The auto-labels by take (empty when the lake has none), with the source's name.
    auto: (SourceRef, BTreeMap<String, Vec<Segment>>),
    /// The model's segments by take (empty when none).
    model: (SourceRef, BTreeMap<String, Vec<Segment>>),
    /// The takes pictured, longest first among those with the most strips, and their images.
    pictures: Vec<(SequenceInfo, crate::features::MotionImage)>,
    /// The model against the auto-labels, when both label takes.
    scored: Option<Result<eval::Report, LabelError>>,
    /// The graph's SVG, when the run made one.
    graph: Option<(PathBuf, std::io::Result<String>)>,
    /// The player for the pictured takes (`motionlake view`'s page as a fragment), when any.
    player: Option<(String, motionlake_view::ViewSummary)>,
    map: LabelMap,
}

fn gather(lake: &Lake, input: &ReportInput, settings: &ReportConfig) -> Result<Gathered, ReportError> {
    let sequences = read::sequences(lake)?;
    let errors = error_rows(lake)?;
    let none = |source: SourceRef| (source, BTreeMap::new());
    let labels = SourceRef::labels(settings.labels());
    let auto = if table::list_sources(lake, LABELS_TABLE)?.contains_key(settings.labels()) {
        table::read_source_named(lake, &labels)?
    } else {
        none(labels)
    };
    let models = SourceRef::in_table(SEGMENTS_TABLE, SourceRef::ONLY);
    let model = if lake.table_files(SEGMENTS_TABLE)?.is_empty() { none(models) } else { table::read_source_named(lake, &models)? };
    let mut candidates: Vec<&SequenceInfo> = sequences.iter().filter(|s| s.ok && s.frame_count > 0).collect();
    // The longest takes that have strips to show first; ties by id so reruns picture the same takes.
    let strips = |s: &SequenceInfo| usize::from(auto.1.contains_key(&s.sequence_id)) + usize::from(model.1.contains_key(&s.sequence_id));
    candidates.sort_by(|a, b| strips(b).cmp(&strips(a)).then(b.frame_count.cmp(&a.frame_count)).then(a.sequence_id.cmp(&b.sequence_id)));
    let mut pictures = Vec::new();
    for info in candidates.into_iter().take(settings.takes.min(MAX_PICTURED)) {
        pictures.push((info.clone(), plot::lake_motion_image(lake, info, plot::PICTURE_IMAGE_HEIGHT)?));
    }
    let map = LabelMap::load(&settings.label_map)?;
    let scored = (!auto.1.is_empty() && !model.1.is_empty()).then(|| {
        let frames: BTreeMap<String, usize> = sequences.iter().map(|s| (s.sequence_id.clone(), s.frame_count)).collect();
        let reference = eval::Labelled { name: &auto.0, by_take: &auto.1 };
        let candidate = eval::Labelled { name: &model.0, by_take: &model.1 };
        eval::evaluate_segments(reference, candidate, &frames, &map, None)
    });
    let graph = input.graph_svg.as_ref().map(|p| (p.clone(), std::fs::read_to_string(p)));
    let player = if pictures.is_empty() {
        None
    } else {
        // The same strips as the pictures: the auto-labels and the model, where the lake has them.
        let mut labels = Vec::new();
        if !auto.1.is_empty() {
            labels.push(auto.0.to_string());
        }
        if !model.1.is_empty() {
            labels.push(model.0.to_string());
        }
        let takes = pictures.iter().map(|(info, _)| info.sequence_id.clone()).collect();
        let config = motionlake_view::ViewConfig { labels, label_map: settings.label_map.clone(), title: String::new(), ..Default::default() };
        Some(motionlake_view::player_fragment(lake, &motionlake_view::ViewInput { takes, selection: Vec::new() }, &config)?)
    };
    Ok(Gathered { sequences, errors, auto, model, pictures, scored, graph, player, map })
}

const STYLE: &str = "body{font:14px/1.45 system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}\
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ddd;padding-bottom:.2em}\
table{border-collapse:collapse;margin:.5em 0}td,th{padding:.25em .8em;border-bottom:1px solid #eee;text-align:left;vertical-align:top}\
td.n,th.n{text-align:right;font-variant-numeric:tabular-nums}.meta{color:#666}.ok{color:#137333}.bad{color:#b3261e}\
.note{color:#666;font-style:italic}img{max-width:100%;image-rendering:pixelated;border:1px solid #eee}\
figure{margin:1em 0}figcaption{color:#555;font-size:.9em}details{margin:.3em 0}code{font-size:.92em}\
.graph svg{max-width:100%;height:auto}";

/// Writes `report.html` for the run into `path` (through a temporary file and a rename).
pub fn write_report(lake: &Lake, input: &ReportInput, settings: &ReportConfig, path: &Path) -> Result<ReportSummary, ReportError> {
    let gathered = gather(lake, input, settings)?;
    let (html, summary) = render(&gathered, input)?;
    crate::lake::write_atomic(path, html.as_bytes()).map_err(|e| ReportError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    Ok(summary)
}

/// The page, from what [`gather`] read; touches neither the lake nor the disk.
fn render(g: &Gathered, input: &ReportInput) -> Result<(String, ReportSummary), ReportError> {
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
    render_stages(&mut h, g, input);
    summary.errors = render_errors(&mut h, &g.errors);
    render_primitives(&mut h, g);
    summary.takes_pictured = render_takes(&mut h, g)?;
    summary.takes_played = render_player(&mut h, g);
    summary.confusion = render_confusion(&mut h, g)?;
    summary.graph = render_graph(&mut h, g);
    h.push_str("</body></html>\n");
    Ok((h, summary))
}

fn render_stages(h: &mut String, g: &Gathered, input: &ReportInput) {
    h.push_str("<section id=\"stages\"><h2>Stages</h2>\n<table><tr><th>stage</th><th class=\"n\">seconds</th><th>what it did</th></tr>\n");
    for s in &input.stages {
        let _ = writeln!(h, "<tr><td>{}</td><td class=\"n\">{:.2}</td><td>{}</td></tr>", html_escape(&s.name), s.seconds, html_escape(&s.counts));
    }
    h.push_str("</table>\n");
    let (ok, frames): (usize, usize) = (g.sequences.iter().filter(|s| s.ok).count(), g.sequences.iter().map(|s| s.frame_count).sum());
    let _ = writeln!(h, "<p>The lake holds {ok} takes ({frames} frames) from {} rows of <code>sequences</code>.</p></section>", g.sequences.len());
}

/// Errors grouped by kind; returns how many.
fn render_errors(h: &mut String, errors: &[ErrorRow]) -> usize {
    h.push_str("<section id=\"errors\"><h2>Errors</h2>\n");
    if errors.is_empty() {
        h.push_str("<p class=\"note\">No file in the lake failed to read or decode.</p>\n");
    } else {
        let mut by_kind: BTreeMap<&str, Vec<&ErrorRow>> = BTreeMap::new();
        for e in errors {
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
    errors.len()
}

/// Primitive statistics of the model's segments, else of the auto-labels.
fn render_primitives(h: &mut String, g: &Gathered) {
    let fps: BTreeMap<&str, f64> = g.sequences.iter().map(|s| (s.sequence_id.as_str(), s.fps)).collect();
    h.push_str("<section id=\"primitives\"><h2>Primitives</h2>\n");
    let primary = [("segments", &g.model), ("labels", &g.auto)].into_iter().find(|(_, (_, by_take))| !by_take.is_empty());
    match primary {
        None => h.push_str("<p class=\"note\">No segments or auto-labels in the lake yet.</p>\n"),
        Some((table, (source, by_take))) => {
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
            let _ = writeln!(h, "<p>From {} over {} takes.</p>", html_escape(&format!("{table} ({source})")), by_take.len());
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
}

/// Motion images with segment strips; returns how many takes are pictured.
fn render_takes(h: &mut String, g: &Gathered) -> Result<usize, ReportError> {
    h.push_str("<section id=\"takes\"><h2>Takes</h2>\n");
    if g.pictures.is_empty() {
        h.push_str("<p class=\"note\">No decoded takes to picture.</p>\n");
    }
    for (info, image) in &g.pictures {
        let mut sources = Vec::new();
        if let Some(s) = g.auto.1.get(&info.sequence_id) {
            sources.push((g.auto.0.to_string(), s.clone()));
        }
        if let Some(s) = g.model.1.get(&info.sequence_id) {
            sources.push(("segments".to_string(), s.clone()));
        }
        let px = if info.frame_count > 1000 { 1 } else { 2 };
        let canvas = plot::take_picture(image, &sources, &g.map, None, px)?;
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
    }
    h.push_str("</section>\n");
    Ok(g.pictures.len())
}

/// The pictured takes in the player; returns how many.
fn render_player(h: &mut String, g: &Gathered) -> usize {
    h.push_str("<section id=\"player\"><h2>Player</h2>\n");
    let played = match &g.player {
        Some((fragment, summary)) => {
            h.push_str("<p>The takes above as stick figures with their strips; a page of any takes is <code>motionlake view</code>.</p>\n");
            h.push_str(fragment);
            summary.takes
        }
        None => {
            h.push_str("<p class=\"note\">No decoded takes to play.</p>\n");
            0
        }
    };
    h.push_str("</section>\n");
    played
}

/// The model's segments against the auto-labels; returns true when a matrix is drawn.
fn render_confusion(h: &mut String, g: &Gathered) -> Result<bool, ReportError> {
    h.push_str("<section id=\"confusion\"><h2>Confusion matrix</h2>\n");
    let drawn = match &g.scored {
        None => {
            h.push_str("<p class=\"note\">Needs both auto-labels and a model's segments for the same takes.</p>\n");
            false
        }
        Some(Err(e)) => {
            let _ = writeln!(h, "<p class=\"bad\">The model's segments could not be scored against the auto-labels: {}</p>", html_escape(&e.to_string()));
            false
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
            true
        }
    };
    h.push_str("</section>\n");
    Ok(drawn)
}

/// The motion graph's SVG, inline; returns true when it is in.
fn render_graph(h: &mut String, g: &Gathered) -> bool {
    h.push_str("<section id=\"graph\" class=\"graph\"><h2>Motion graph</h2>\n");
    let shown = match &g.graph {
        Some((p, Err(e))) => {
            let _ = writeln!(h, "<p class=\"bad\">{} could not be read: {}</p>", html_escape(&p.display().to_string()), html_escape(&e.to_string()));
            false
        }
        Some((p, Ok(svg))) => {
            let start = svg.find("<svg").unwrap_or(0);
            let _ = writeln!(h, "<p>From <code>{}</code>.</p>", html_escape(&p.display().to_string()));
            h.push_str(&svg[start..]);
            h.push('\n');
            true
        }
        None => {
            h.push_str("<p class=\"note\">The pipeline has no [graph] stage, or it did not run.</p>\n");
            false
        }
    };
    h.push_str("</section>\n");
    shown
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_and_links() {
        assert!(file_link("/tmp/a b.zip!/x.bvh").ends_with("/tmp/a%20b.zip"));
    }
}
