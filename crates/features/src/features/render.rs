//! PNG rendering of a motion image with label strips and a legend, for people.
//!
//! Layout, top to bottom on a white canvas: the image (frame `f` = columns
//! `f·px_per_frame ..`, row 0 on top), then one strip per [`LabelStrip`] (`strip_height` px, 2 px
//! apart, the strip's name printed at its left end), then the legend (a colour box and the name
//! per entry, wrapped to the canvas width). The canvas is at least as wide as the widest legend
//! entry. The canvas, its 5×7 font, the palette and the PNG encoder are `motionlake_viz`'s.

use std::io;
use std::path::Path;

use motionlake_viz::{text_width, Canvas, CHAR_H, UNLABELLED};

use super::image::MotionImage;

/// One track of per-frame labels (ground truth, a prediction, …).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelStrip {
    /// Printed at the strip's left end.
    pub name: String,
    /// Per frame, an index into the legend/palette; `None` = unlabelled (grey). Frames beyond the
    /// vector are unlabelled; entries beyond the image's frames are ignored.
    pub per_frame: Vec<Option<usize>>,
}

/// Sizes for [`render_png_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RenderOptions {
    /// Horizontal pixels per frame (at least 1).
    pub px_per_frame: usize,
    /// Height of each label strip in pixels.
    pub strip_height: usize,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { px_per_frame: 1, strip_height: 16 }
    }
}

const GAP: usize = 2;
const LEGEND_PAD: usize = 4;
const LEGEND_LINE: usize = 12;
const LEGEND_BOX: usize = 9;
const LEGEND_SPACING: usize = 10;

fn entry_width(name: &str) -> usize {
    LEGEND_BOX + 3 + text_width(name)
}

/// Lays out the legend entries from x = `LEGEND_PAD`, wrapping at `width`; returns each entry's
/// (x, line) and the number of lines.
fn legend_layout(legend: &[(&str, [u8; 3])], width: usize) -> (Vec<(usize, usize)>, usize) {
    let mut out = Vec::with_capacity(legend.len());
    let (mut x, mut line) = (LEGEND_PAD, 0);
    for (name, _) in legend {
        let w = entry_width(name);
        if x > LEGEND_PAD && x + w > width.saturating_sub(LEGEND_PAD) {
            x = LEGEND_PAD;
            line += 1;
        }
        out.push((x, line));
        x += w + LEGEND_SPACING;
    }
    (out, if legend.is_empty() { 0 } else { line + 1 })
}

/// Draws the image, strips and legend into a canvas (what [`render_png_with`] encodes).
///
/// Fails when a strip refers to a label index outside `legend`.
pub fn render_rgb(
    image: &MotionImage,
    strips: &[LabelStrip],
    legend: &[(&str, [u8; 3])],
    options: &RenderOptions,
) -> io::Result<Canvas> {
    let px = options.px_per_frame.max(1);
    let image_w = image.frames * px;
    let widest = legend.iter().map(|(n, _)| entry_width(n) + 2 * LEGEND_PAD).max().unwrap_or(0);
    let width = image_w.max(widest).max(1);
    let (places, lines) = legend_layout(legend, width);
    let strips_h = strips.len() * (options.strip_height + GAP);
    let legend_h = if lines == 0 { 0 } else { LEGEND_PAD + lines * LEGEND_LINE + LEGEND_PAD };
    let height = (image.height + GAP + strips_h + legend_h).max(1);
    let mut canvas = Canvas::new(width, height);

    for f in 0..image.frames {
        let col = image.column(f);
        for (row, rgb) in col.chunks_exact(3).enumerate() {
            for dx in 0..px {
                canvas.put(f * px + dx, row, [rgb[0], rgb[1], rgb[2]]);
            }
        }
    }
    let mut y = image.height + GAP;
    for strip in strips {
        for f in 0..image.frames {
            let colour = match strip.per_frame.get(f).copied().flatten() {
                None => UNLABELLED,
                Some(k) => match legend.get(k) {
                    Some((_, c)) => *c,
                    None => {
                        return Err(io::Error::new(
                            io::ErrorKind::InvalidInput,
                            format!("strip '{}' frame {f}: label {k} has no legend entry ({} entries)", strip.name, legend.len()),
                        ))
                    }
                },
            };
            canvas.fill(f * px, y, px, options.strip_height, colour);
        }
        if !strip.name.is_empty() && options.strip_height >= CHAR_H + 2 {
            let w = text_width(&strip.name) + 2;
            let ty = y + (options.strip_height - CHAR_H) / 2;
            canvas.fill(0, ty - 1, w + 1, CHAR_H + 2, [255, 255, 255]);
            canvas.text(2, ty, &strip.name, [0, 0, 0]);
        }
        y += options.strip_height + GAP;
    }
    let legend_top = y + LEGEND_PAD;
    for ((name, colour), (x, line)) in legend.iter().zip(places) {
        let ly = legend_top + line * LEGEND_LINE;
        // A 1 px dark frame keeps white-ish and yellow boxes visible on white.
        canvas.fill(x, ly, LEGEND_BOX, LEGEND_BOX, [64, 64, 64]);
        canvas.fill(x + 1, ly + 1, LEGEND_BOX - 2, LEGEND_BOX - 2, *colour);
        canvas.text(x + LEGEND_BOX + 3, ly + 1, name, [0, 0, 0]);
    }
    Ok(canvas)
}

/// Writes a motion image with strips and a legend as an 8-bit RGB PNG, one pixel per frame and
/// 16 px strips. `legend` is also the palette strips index into (usually a label map's legend, or
/// [`PRIMITIVE_COLOURS`](motionlake_viz::PRIMITIVE_COLOURS)).
pub fn render_png(
    image: &MotionImage,
    strips: &[LabelStrip],
    legend: &[(&str, [u8; 3])],
    path: impl AsRef<Path>,
) -> io::Result<()> {
    render_png_with(image, strips, legend, &RenderOptions::default(), path)
}

/// [`render_png`] with explicit sizes.
pub fn render_png_with(
    image: &MotionImage,
    strips: &[LabelStrip],
    legend: &[(&str, [u8; 3])],
    options: &RenderOptions,
    path: impl AsRef<Path>,
) -> io::Result<()> {
    render_rgb(image, strips, legend, options)?.write_png(path)
}
