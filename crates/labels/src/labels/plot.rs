//! Pictures for people: label strips over a motion image with contact curves, and confusion
//! matrices (as thesis Fig. 5.2).
//!
//! The motion image and its strips are drawn by [`crate::features::render_rgb`]; this module adds
//! curve panels below it and draws confusion matrices and line charts. The canvas, its 5×7 font and
//! the PNG encoder are `motionlake_viz`'s ([`Canvas`], re-exported here); output is 8-bit RGB PNG.

use crate::features::{render_rgb, LabelStrip, MotionImage, RenderOptions};
use crate::lake::read::{self, SequenceInfo};
use crate::lake::Lake;

pub use motionlake_viz::{text_width, Canvas, CHAR_H, CHAR_W};

use super::contact::{ContactAnalysis, ContactParams};
use super::vocab::{LabelMap, Target};
use super::{primitive_per_frame, LabelError, Segment};

/// One line of a [`Panel`]: a value per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Printed in the panel's key.
    pub name: String,
    /// Per frame.
    pub values: Vec<f32>,
    /// Line colour.
    pub colour: [u8; 3],
}

/// A strip chart under the motion image: curves over frames on a fixed value range.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    /// Printed at the top left.
    pub title: String,
    /// The lines.
    pub curves: Vec<Curve>,
    /// Value at the bottom and the top edge; values outside are clamped.
    pub range: (f32, f32),
    /// Dashed horizontal guides (thresholds), in values.
    pub guides: Vec<f32>,
}

const PANEL_H: usize = 56;
/// Height of a label strip in take pictures.
const STRIP_H: usize = 14;
const PANEL_GAP: usize = 14;

/// Draws a motion image with label strips and legend ([`render_rgb`]), then curve panels below.
pub fn take_canvas(
    image: &MotionImage,
    strips: &[LabelStrip],
    legend: &[(&str, [u8; 3])],
    panels: &[Panel],
    px_per_frame: usize,
) -> Result<Canvas, LabelError> {
    let options = RenderOptions { px_per_frame: px_per_frame.max(1), strip_height: STRIP_H };
    let mut canvas = render_rgb(image, strips, legend, &options).map_err(|e| LabelError::Invalid(format!("rendering: {e}")))?;
    let px = options.px_per_frame;
    let plot_w = image.frames * px;
    for panel in panels {
        let top = canvas.height + PANEL_GAP;
        canvas.extend(PANEL_GAP + PANEL_H, plot_w);
        let (lo, hi) = panel.range;
        let span = if hi > lo { hi - lo } else { 1.0 };
        let y_of = |v: f32| -> i64 {
            let u = ((v - lo) / span).clamp(0.0, 1.0);
            (top + PANEL_H - 1) as i64 - (u * (PANEL_H - 1) as f32).round() as i64
        };
        canvas.fill(0, top, plot_w, PANEL_H, [248, 248, 248]);
        for g in &panel.guides {
            let y = y_of(*g);
            for x in (0..plot_w).step_by(4) {
                canvas.put(x, y as usize, [150, 150, 150]);
                canvas.put(x + 1, y as usize, [150, 150, 150]);
            }
        }
        for c in &panel.curves {
            let mut prev: Option<(i64, i64)> = None;
            for (f, v) in c.values.iter().enumerate().take(image.frames) {
                if !v.is_finite() {
                    prev = None;
                    continue;
                }
                let p = ((f * px + px / 2) as i64, y_of(*v));
                if let Some(q) = prev {
                    canvas.line(q.0, q.1, p.0, p.1, c.colour);
                } else {
                    canvas.put(p.0 as usize, p.1 as usize, c.colour);
                }
                prev = Some(p);
            }
        }
        // Title and key on a white box, top left.
        let mut key = panel.title.clone();
        for c in &panel.curves {
            key.push_str("  ");
            key.push_str(&c.name);
        }
        canvas.fill(0, top - PANEL_GAP + 3, text_width(&key) + 4, CHAR_H + 2, [255, 255, 255]);
        canvas.text(2, top - PANEL_GAP + 4, &panel.title, [0, 0, 0]);
        let mut x = 2 + text_width(&panel.title) + 2 * CHAR_W;
        for c in &panel.curves {
            canvas.text(x, top - PANEL_GAP + 4, &c.name, c.colour);
            x += text_width(&c.name) + 2 * CHAR_W;
        }
    }
    Ok(canvas)
}

/// Draws a confusion matrix as thesis Fig. 5.2: rows = reference (true) classes, columns =
/// candidate (predicted) classes, each cell shaded by its share of the row and printed as a
/// percentage with the frame count below.
///
/// `counts[r][c]` = frames of reference class `r` given class `c`; an optional extra last column
/// (`counts[r].len() == classes.len() + 1`) is drawn as "unlabelled".
pub fn confusion_canvas(counts: &[Vec<u64>], classes: &[String], title: &str) -> Canvas {
    let n = classes.len();
    let extra = counts.iter().any(|r| r.len() > n);
    let cols = n + extra as usize;
    let row_names: Vec<String> = classes.iter().enumerate().map(|(i, c)| format!("{i} {c}")).collect();
    let (left, top) = confusion_origin(&row_names);
    const FOOTNOTE: &str = "cells: % of the reference row, frames";
    let width = (left + cols * CELL + 20).max(text_width(title) + 20).max(left + text_width(FOOTNOTE) + 10);
    let height = top + n * CELL + 40;
    let mut c = Canvas::new(width, height);
    c.text(10, 8, title, [0, 0, 0]);
    c.text(left, 24, "candidate (predicted)", [60, 60, 60]);
    // Vertical axis caption, one letter per line.
    for (k, ch) in "reference".chars().enumerate() {
        c.text(2, top + 4 + k * (CHAR_H + 2), &ch.to_string(), [60, 60, 60]);
    }
    for (r, name) in row_names.iter().enumerate() {
        let row = counts.get(r).cloned().unwrap_or_default();
        let total: u64 = row.iter().sum();
        let y = top + r * CELL;
        c.text(left - 6 - text_width(name), y + CELL / 2 - 3, name, [0, 0, 0]);
        for col in 0..cols {
            let v = row.get(col).copied().unwrap_or(0);
            let share = if total > 0 { v as f64 / total as f64 } else { 0.0 };
            // White → dark blue, as matplotlib's Blues.
            let shade = |lo: f64, hi: f64| (lo + (hi - lo) * share).round() as u8;
            let bg = [shade(247.0, 8.0), shade(251.0, 48.0), shade(255.0, 107.0)];
            let x = left + col * CELL;
            c.fill(x, y, CELL - 1, CELL - 1, bg);
            let fg = if share > 0.5 { [255, 255, 255] } else { [0, 0, 0] };
            let pct = if total > 0 { format!("{:.1}", 100.0 * share) } else { "-".into() };
            c.text(x + (CELL - text_width(&pct)) / 2, y + CELL / 2 - 8, &pct, fg);
            let cnt = compact(v);
            c.text(x + (CELL - text_width(&cnt)) / 2, y + CELL / 2 + 3, &cnt, fg);
        }
    }
    for col in 0..cols {
        let label = if col < n { col.to_string() } else { "unl".to_string() };
        c.text(left + col * CELL + (CELL - text_width(&label)) / 2, top + n * CELL + 6, &label, [0, 0, 0]);
    }
    c.text(left, top + n * CELL + 22, FOOTNOTE, [90, 90, 90]);
    c
}

const CELL: usize = 46;

/// Rows of the motion image in take pictures (the model's 224 would dwarf the strips).
pub const PICTURE_IMAGE_HEIGHT: usize = 76;

/// A take's motion image from the lake's `motion_images`, with its rows thinned to at most
/// `height` ([`thin_rows`]); an empty image of the take's length when the lake has none.
pub fn lake_motion_image(lake: &Lake, info: &SequenceInfo, height: usize) -> Result<MotionImage, LabelError> {
    let Some(image) = read::motion_image(lake, &info.sequence_id)? else {
        return Ok(MotionImage { height: 0, frames: info.frame_count, pixels: Vec::new() });
    };
    Ok(thin_rows(image, height))
}

/// `image` with its rows thinned to at most `height` (nearest row; 0 keeps them all).
pub fn thin_rows(image: MotionImage, height: usize) -> MotionImage {
    if image.height <= height || height == 0 {
        return image;
    }
    let mut pixels = Vec::with_capacity(image.frames * height * 3);
    for f in 0..image.frames {
        let col = image.column(f);
        for r in 0..height {
            let src = (r * image.height + image.height / 2) / height;
            pixels.extend_from_slice(&col[src * 3..src * 3 + 3]);
        }
    }
    MotionImage { height, frames: image.frames, pixels }
}

/// Colours of the contact strips: foot down, foot up.
const FOOT_DOWN: [u8; 3] = [40, 40, 40];
const FOOT_UP: [u8; 3] = [236, 236, 236];
const LEFT_COLOUR: [u8; 3] = [0, 114, 178];
const RIGHT_COLOUR: [u8; 3] = [213, 94, 0];

/// Per-frame class indices of segments under a map (`None`: unlabelled or ignored).
pub fn class_strip(name: &str, segments: &[Segment], frames: usize, map: &LabelMap) -> LabelStrip {
    let per_frame = primitive_per_frame(segments, frames)
        .into_iter()
        .map(|p| match p.and_then(|p| map.map(p)) {
            Some(Target::Class(c)) => Some(c),
            _ => None,
        })
        .collect();
    LabelStrip { name: name.to_string(), per_frame }
}

/// The `motionlake render` picture: a motion image with one strip per label source, every frame
/// coloured by its primitive's class under `map` ([`class_strip`]: the map's `[colours]`, else
/// the primitive palette, else a fallback), grey where unlabelled, ignored or unknown to the map;
/// the legend is the map's classes ([`LabelMap::legend`]).
pub fn label_picture(image: &MotionImage, sources: &[(String, Vec<Segment>)], map: &LabelMap, options: &RenderOptions) -> Result<Canvas, LabelError> {
    let strips: Vec<LabelStrip> = sources.iter().map(|(name, segs)| class_strip(name, segs, image.frames, map)).collect();
    render_rgb(image, &strips, &map.legend(), options).map_err(|e| LabelError::Invalid(format!("rendering: {e}")))
}

/// Both feet's thresholds as guide lines, each value once (they differ only where they adapted).
fn guides(per_foot: [[f32; 2]; 2]) -> Vec<f32> {
    let mut out: Vec<f32> = Vec::new();
    for v in per_foot.into_iter().flatten() {
        if !out.iter().any(|g| (g - v).abs() < 1e-6) {
            out.push(v);
        }
    }
    out
}

/// A picture of one take: the motion image, one strip per label source (classes of `map`), and
/// with `analysis` the two contact strips and panels of foot height, foot speed, root speed and
/// heading with the thresholds each foot was judged by (and `params`' standing speed) as dashed
/// guides.
pub fn take_picture(
    image: &MotionImage,
    sources: &[(String, Vec<Segment>)],
    map: &LabelMap,
    analysis: Option<(&ContactAnalysis, &ContactParams)>,
    px_per_frame: usize,
) -> Result<Canvas, LabelError> {
    let frames = image.frames;
    let mut legend = map.legend();
    let down = legend.len();
    let mut strips: Vec<LabelStrip> = sources.iter().map(|(name, segs)| class_strip(name, segs, frames, map)).collect();
    let mut panels = Vec::new();
    if let Some((a, p)) = analysis {
        legend.push(("foot down", FOOT_DOWN));
        legend.push(("foot up", FOOT_UP));
        for (s, name) in ["left foot", "right foot"].into_iter().enumerate() {
            let per_frame = (0..frames).map(|t| a.contact[s].get(t).map(|&c| if c { down } else { down + 1 })).collect();
            strips.push(LabelStrip { name: name.to_string(), per_frame });
        }
        let pair = |v: &[Vec<f32>; 2]| {
            vec![
                Curve { name: "left".into(), values: v[0].clone(), colour: LEFT_COLOUR },
                Curve { name: "right".into(), values: v[1].clone(), colour: RIGHT_COLOUR },
            ]
        };
        panels.push(Panel {
            title: "foot height (leg lengths)".into(),
            curves: pair(&a.foot_height),
            range: (0.0, 0.3),
            guides: guides(a.thresholds.map(|t| [t.height_on, t.height_off])),
        });
        panels.push(Panel { title: "foot speed (l/s)".into(), curves: pair(&a.foot_speed), range: (0.0, 3.0), guides: guides(a.thresholds.map(|t| [t.speed_on, t.speed_off])) });
        panels.push(Panel {
            title: "root speed (l/s)".into(),
            curves: vec![Curve { name: "root".into(), values: a.root_speed.clone(), colour: [0, 0, 0] }],
            range: (0.0, 3.0),
            guides: vec![p.stand_root_speed],
        });
        let deg: Vec<f32> = a.heading.iter().map(|h| h.to_degrees()).collect();
        let lo = deg.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = deg.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let (lo, hi) = if hi - lo < 90.0 { ((lo + hi) / 2.0 - 45.0, (lo + hi) / 2.0 + 45.0) } else { (lo, hi) };
        panels.push(Panel {
            title: format!("heading (deg, {lo:.0} to {hi:.0})"),
            curves: vec![Curve { name: "root".into(), values: deg, colour: [0, 158, 115] }],
            range: (lo, hi),
            guides: Vec::new(),
        });
    }
    take_canvas(image, &strips, &legend, &panels, px_per_frame)
}

/// Top-left corner of the first cell.
fn confusion_origin(row_names: &[String]) -> (usize, usize) {
    let name_w = row_names.iter().map(|s| text_width(s)).max().unwrap_or(0) + 8;
    (name_w + 14, 40)
}

/// 1234 → "1234", 12345 → "12.3k", 1234567 → "1.2m".
fn compact(v: u64) -> String {
    match v {
        0..=9_999 => v.to_string(),
        10_000..=999_999 => format!("{:.1}k", v as f64 / 1e3),
        _ => format!("{:.1}m", v as f64 / 1e6),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_picture_colours_strips_through_the_map() {
        // A map file with a primitive of its own (`jump`, class `hop`) and a colour for a
        // built-in class: both strips take the map's colours, not the palette's or grey.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mine.toml");
        let toml = "name = \"mine\"\ndescription = \"d\"\nclasses = [\"none\", \"left_step\", \"hop\"]\n\
                    [primitives]\nnone = \"none\"\nleft_step = \"left_step\"\njump = \"hop\"\n\
                    [colours]\nhop = [1, 2, 3]\nleft_step = [9, 8, 7]\n";
        std::fs::write(&path, toml).unwrap();
        let map = LabelMap::load(path.to_str().unwrap()).unwrap();
        let image = MotionImage { height: 4, frames: 40, pixels: vec![0; 40 * 4 * 3] };
        let segs = vec![Segment::new("jump", 0, 10), Segment::new("left_step", 10, 20), Segment::new("none", 20, 30), Segment::new("cartwheel", 30, 40)];
        let options = RenderOptions { px_per_frame: 2, strip_height: 16 };
        let c = label_picture(&image, &[("mine".to_string(), segs)], &map, &options).unwrap();
        // The strip is rows 6..22; its name's white box covers rows 9..18 at the left, so read row 21.
        let at = |frame: usize| c.pixel(2 * frame, 21).unwrap();
        assert_eq!(at(5), [1, 2, 3], "custom primitive: its map colour");
        assert_eq!(at(15), [9, 8, 7], "a map colour wins over the palette");
        assert_eq!(at(25), motionlake_viz::PRIMITIVE_COLOURS[0].1, "a primitive class without a map colour: the palette");
        assert_eq!(at(35), motionlake_viz::UNLABELLED, "unknown to the map: grey");
        // The legend (below the strip) lists the map's classes, hop in its colour.
        let hop = (4 + 2 + 18..c.height).flat_map(|y| (0..c.width).map(move |x| (x, y))).filter(|&(x, y)| c.pixel(x, y) == Some([1, 2, 3])).count();
        assert_eq!(hop, 7 * 7, "hop's legend box");
    }

    #[test]
    fn confusion_cells_are_shaded_by_row_share() {
        let counts = vec![vec![90, 10], vec![0, 50]];
        let classes = ["none".to_string(), "left_step".to_string()];
        let c = confusion_canvas(&counts, &classes, "t");
        let (left, top) = confusion_origin(&["0 none".into(), "1 left_step".into()]);
        let at = |col: usize, row: usize| c.pixel(left + col * CELL + 1, top + row * CELL + 1).unwrap();
        // Row 0: 90 % cell dark, 10 % cell light; row 1: 0 % cell white-ish, 100 % darkest.
        assert!(at(0, 0)[0] < 60, "{:?}", at(0, 0));
        assert!(at(1, 0)[0] > 200, "{:?}", at(1, 0));
        assert!(at(0, 1)[0] > 240, "{:?}", at(0, 1));
        assert_eq!(at(1, 1), [8, 48, 107]);
    }
}

/// One line of a [`line_chart`]: `(x, y)` points joined in order, with a marker on each.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Printed in the key.
    pub name: String,
    /// Line colour.
    pub colour: [u8; 3],
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
}

/// A line chart on fixed axis ranges, with ticks every `x_step` / `y_step` and a key: accuracy
/// against label noise, as thesis Fig. 7.16.
pub fn line_chart(title: &str, x_label: &str, y_label: &str, x_axis: (f64, f64, f64), y_axis: (f64, f64, f64), series: &[Series]) -> Canvas {
    let (left, top, plot_w, plot_h) = (52usize, 30usize, 560usize, 320usize);
    let key_w = series.iter().map(|s| text_width(&s.name)).max().unwrap_or(0) + 40;
    let mut c = Canvas::new(left + plot_w + 20 + key_w, top + plot_h + 44);
    c.text(10, 8, title, [0, 0, 0]);
    let (x0, x1, xs) = x_axis;
    let (y0, y1, ys) = y_axis;
    let px = |x: f64| left as f64 + (x - x0) / (x1 - x0) * plot_w as f64;
    let py = |y: f64| (top + plot_h) as f64 - (y.clamp(y0, y1) - y0) / (y1 - y0) * plot_h as f64;
    let grid = [225, 225, 225];
    let ticks = |lo: f64, hi: f64, step: f64| {
        let n = ((hi - lo) / step).round().max(0.0) as usize;
        (0..=n).map(move |k| lo + k as f64 * step)
    };
    for y in ticks(y0, y1, ys) {
        let yy = py(y).round() as i64;
        c.line(left as i64, yy, (left + plot_w) as i64, yy, grid);
        let label = format!("{y:.0}");
        c.text(left - 6 - text_width(&label), yy as usize - 3, &label, [60, 60, 60]);
    }
    for x in ticks(x0, x1, xs) {
        let xx = px(x).round() as i64;
        c.line(xx, top as i64, xx, (top + plot_h) as i64, grid);
        let label = format!("{x:.0}");
        c.text((xx as usize).saturating_sub(text_width(&label) / 2), top + plot_h + 6, &label, [60, 60, 60]);
    }
    let axis = [0, 0, 0];
    c.line(left as i64, top as i64, left as i64, (top + plot_h) as i64, axis);
    c.line(left as i64, (top + plot_h) as i64, (left + plot_w) as i64, (top + plot_h) as i64, axis);
    c.text(left + (plot_w - text_width(x_label)) / 2, top + plot_h + 22, x_label, [0, 0, 0]);
    c.text(10, top - 12, y_label, [0, 0, 0]);
    for (k, s) in series.iter().enumerate() {
        let pts: Vec<(i64, i64)> = s.points.iter().map(|&(x, y)| (px(x).round() as i64, py(y).round() as i64)).collect();
        for w in pts.windows(2) {
            // Two pixels wide, so colours stay distinguishable.
            c.line(w[0].0, w[0].1, w[1].0, w[1].1, s.colour);
            c.line(w[0].0, w[0].1 + 1, w[1].0, w[1].1 + 1, s.colour);
        }
        for &(x, y) in &pts {
            c.fill((x - 2).max(0) as usize, (y - 2).max(0) as usize, 5, 5, s.colour);
        }
        let ky = top + 8 + k * 16;
        let kx = left + plot_w + 20;
        c.fill(kx, ky + 2, 18, 3, s.colour);
        c.text(kx + 24, ky, &s.name, [0, 0, 0]);
    }
    c
}
