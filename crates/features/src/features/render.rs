//! PNG rendering of a motion image with label strips and a legend, for people.
//!
//! Layout, top to bottom on a white canvas: the image (frame `f` = columns
//! `f·px_per_frame ..`, row 0 on top), then one strip per [`LabelStrip`] (`strip_height` px, 2 px
//! apart, the strip's name printed at its left end), then the legend (a colour box and the name
//! per entry, wrapped to the canvas width). The canvas is at least as wide as the widest legend
//! entry. Text uses a built-in 5×7 font for `a-z 0-9 _ - .` and space (capitals print as lowercase,
//! anything else as a hollow box).

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::Path;

use super::image::MotionImage;

/// Colours of the 10 motion primitives of thesis Table 4.1, in label-index order.
///
/// Left-foot labels are blues, right-foot labels oranges/reds, so sides read at a glance; the
/// colours come from or follow the Okabe–Ito colour-blind-safe palette.
pub const PRIMITIVE_COLOURS: [(&str, [u8; 3]); 10] = [
    ("none", [0, 0, 0]),
    ("left_step", [0, 114, 178]),
    ("right_step", [213, 94, 0]),
    ("begin_left_step", [86, 180, 233]),
    ("begin_right_step", [230, 159, 0]),
    ("end_left_step", [0, 60, 110]),
    ("end_right_step", [140, 50, 0]),
    ("reach", [0, 158, 115]),
    ("retrieve", [240, 228, 66]),
    ("turn", [204, 121, 167]),
];

/// Colour of unlabelled frames (`None`) in strips.
pub const UNLABELLED: [u8; 3] = [128, 128, 128];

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

/// An RGB canvas, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbCanvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height × width × 3` bytes, rows top to bottom.
    pub data: Vec<u8>,
}

impl RgbCanvas {
    fn new(width: usize, height: usize) -> RgbCanvas {
        RgbCanvas { width, height, data: vec![255; width * height * 3] }
    }

    fn put(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    fn fill(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..(y + h).min(self.height) {
            for xx in x..(x + w).min(self.width) {
                self.put(xx, yy, c);
            }
        }
    }

    fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.put(x + k * GLYPH_ADVANCE + col, y + row, c);
                    }
                }
            }
        }
    }

    /// The pixel at (x, y).
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y * self.width + x) * 3;
        self.data.get(i..i + 3).and_then(|s| s.try_into().ok())
    }
}

const GLYPH_ADVANCE: usize = 6;
const GLYPH_HEIGHT: usize = 7;
const GAP: usize = 2;
const LEGEND_PAD: usize = 4;
const LEGEND_LINE: usize = 12;
const LEGEND_BOX: usize = 9;
const LEGEND_SPACING: usize = 10;

fn text_width(s: &str) -> usize {
    s.chars().count() * GLYPH_ADVANCE
}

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
) -> io::Result<RgbCanvas> {
    let px = options.px_per_frame.max(1);
    let image_w = image.frames * px;
    let widest = legend.iter().map(|(n, _)| entry_width(n) + 2 * LEGEND_PAD).max().unwrap_or(0);
    let width = image_w.max(widest).max(1);
    let (places, lines) = legend_layout(legend, width);
    let strips_h = strips.len() * (options.strip_height + GAP);
    let legend_h = if lines == 0 { 0 } else { LEGEND_PAD + lines * LEGEND_LINE + LEGEND_PAD };
    let height = (image.height + GAP + strips_h + legend_h).max(1);
    let mut canvas = RgbCanvas::new(width, height);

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
        if !strip.name.is_empty() && options.strip_height >= GLYPH_HEIGHT + 2 {
            let w = text_width(&strip.name) + 2;
            let ty = y + (options.strip_height - GLYPH_HEIGHT) / 2;
            canvas.fill(0, ty - 1, w + 1, GLYPH_HEIGHT + 2, [255, 255, 255]);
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
/// 16 px strips. `legend` is also the palette strips index into (usually [`PRIMITIVE_COLOURS`]).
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
    let canvas = render_rgb(image, strips, legend, options)?;
    let too_big = || io::Error::new(io::ErrorKind::InvalidInput, "image too large for PNG");
    let w = u32::try_from(canvas.width).map_err(|_| too_big())?;
    let h = u32::try_from(canvas.height).map_err(|_| too_big())?;
    let file = BufWriter::new(File::create(path)?);
    let mut encoder = png::Encoder::new(file, w, h);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(io::Error::other)?;
    writer.write_image_data(&canvas.data).map_err(io::Error::other)?;
    writer.finish().map_err(io::Error::other)
}

/// 5×7 glyph rows, bit 4 = leftmost column. Capitals print as lowercase; unknown characters as
/// a hollow box.
pub fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_lowercase() {
        'a' => [0x00, 0x00, 0x0E, 0x01, 0x0F, 0x11, 0x0F],
        'b' => [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1E],
        'c' => [0x00, 0x00, 0x0E, 0x10, 0x10, 0x11, 0x0E],
        'd' => [0x01, 0x01, 0x0D, 0x13, 0x11, 0x11, 0x0F],
        'e' => [0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E],
        'f' => [0x06, 0x09, 0x08, 0x1C, 0x08, 0x08, 0x08],
        'g' => [0x00, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x0E],
        'h' => [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11],
        'i' => [0x04, 0x00, 0x0C, 0x04, 0x04, 0x04, 0x0E],
        'j' => [0x02, 0x00, 0x06, 0x02, 0x02, 0x12, 0x0C],
        'k' => [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12],
        'l' => [0x0C, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'm' => [0x00, 0x00, 0x1A, 0x15, 0x15, 0x11, 0x11],
        'n' => [0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11],
        'o' => [0x00, 0x00, 0x0E, 0x11, 0x11, 0x11, 0x0E],
        'p' => [0x00, 0x00, 0x1E, 0x11, 0x1E, 0x10, 0x10],
        'q' => [0x00, 0x00, 0x0D, 0x13, 0x0F, 0x01, 0x01],
        'r' => [0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10],
        's' => [0x00, 0x00, 0x0E, 0x10, 0x0E, 0x01, 0x1E],
        't' => [0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06],
        'u' => [0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D],
        'v' => [0x00, 0x00, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'w' => [0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0A],
        'x' => [0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11],
        'y' => [0x00, 0x00, 0x11, 0x11, 0x0F, 0x01, 0x0E],
        'z' => [0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F],
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '-' => [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        ':' => [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '/' => [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '[' => [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E],
        ']' => [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '@' => [0x0E, 0x11, 0x17, 0x15, 0x17, 0x10, 0x0E],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        '\'' => [0x04, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00],
        ' ' => [0x00; 7],
        '*' => [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn palette_is_distinct_and_not_grey() {
        for (i, (a, ca)) in PRIMITIVE_COLOURS.iter().enumerate() {
            assert_ne!(*ca, UNLABELLED, "{a}");
            for (b, cb) in &PRIMITIVE_COLOURS[i + 1..] {
                assert_ne!(ca, cb, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn glyphs_fit_five_columns() {
        for c in "abcdefghijklmnopqrstuvwxyz0123456789_-. ?".chars() {
            assert!(glyph(c).iter().all(|r| *r < 0x20), "{c}");
        }
    }
}
