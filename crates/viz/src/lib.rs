//! motionlake's pictures: one RGB canvas, its 5×7 font, the primitive palette and the one PNG
//! encoder that every picture of the workspace goes through.
//!
//! Pictures are drawn by the stages that know what they show (`features::render`: motion images
//! with label strips; `labels::plot`: take pictures, confusion matrices, line charts; the run
//! report embeds those) on a [`Canvas`], and leave as 8-bit RGB PNG through
//! [`Canvas::png_bytes`] (or [`Canvas::write_png`], which writes those bytes to a file).
//!
//! Coordinates are pixels, x to the right and y down from the top-left corner; drawing outside
//! the canvas is ignored. Colours are `[r, g, b]` bytes. The font is 5×7 on a 6 px advance
//! ([`CHAR_W`], [`CHAR_H`]); capitals print as lowercase and characters it lacks as a hollow box.
//!
//! # Example
//!
//! ```
//! use motionlake_viz::{Canvas, PRIMITIVE_COLOURS};
//! let mut c = Canvas::new(40, 12);
//! c.fill(0, 0, 10, 10, PRIMITIVE_COLOURS[1].1);
//! c.text(12, 2, "left", [0, 0, 0]);
//! assert_eq!(c.pixel(5, 5), Some([0, 114, 178]));
//! let png = c.png_bytes().unwrap();
//! assert_eq!(&png[1..4], b"PNG");
//! ```
#![deny(missing_docs)]

use std::io;
use std::path::Path;

pub mod html;

/// Colours of the 10 motion primitives of thesis Table 4.1, in label-index order.
///
/// Left-foot labels are blues, right-foot labels oranges/reds, so sides read at a glance; the
/// colours come from or follow the Okabe–Ito colour-blind-safe palette. Label maps colour their
/// classes from here when a class is one of these primitives (`labels::vocab`).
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

/// Colour of unlabelled frames in label strips.
pub const UNLABELLED: [u8; 3] = [128, 128, 128];

/// Horizontal advance of one character of the built-in font, in pixels.
pub const CHAR_W: usize = 6;
/// Height of the built-in font, in pixels.
pub const CHAR_H: usize = 7;

/// Width in pixels of `s` in the built-in font.
pub fn text_width(s: &str) -> usize {
    s.chars().count() * CHAR_W
}

/// An RGB drawing surface: row-major, 3 bytes per pixel, white when new.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height × width × 3` bytes, rows top to bottom.
    pub data: Vec<u8>,
}

impl Canvas {
    /// A white canvas.
    pub fn new(width: usize, height: usize) -> Canvas {
        Canvas { width, height, data: vec![255; width * height * 3] }
    }

    /// Adds `rows` white rows at the bottom (and widens to at least `min_width`, white on the right).
    pub fn extend(&mut self, rows: usize, min_width: usize) {
        let width = self.width.max(min_width);
        if width != self.width {
            let mut data = vec![255; width * self.height * 3];
            for y in 0..self.height {
                let src = &self.data[y * self.width * 3..(y + 1) * self.width * 3];
                data[y * width * 3..y * width * 3 + src.len()].copy_from_slice(src);
            }
            self.data = data;
            self.width = width;
        }
        self.data.resize((self.height + rows) * self.width * 3, 255);
        self.height += rows;
    }

    /// Sets one pixel; outside the canvas is ignored.
    pub fn put(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.data[i..i + 3].copy_from_slice(&c);
        }
    }

    /// The pixel at (x, y), `None` outside the canvas.
    pub fn pixel(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y * self.width + x) * 3;
        self.data.get(i..i + 3).and_then(|s| s.try_into().ok())
    }

    /// Fills a `w × h` rectangle with its top-left corner at (x, y), clipped to the canvas.
    pub fn fill(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..(y + h).min(self.height) {
            for xx in x..(x + w).min(self.width) {
                self.put(xx, yy, c);
            }
        }
    }

    /// A 1 px line from (x0, y0) to (x1, y1), both ends included (Bresenham).
    pub fn line(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            if x >= 0 && y >= 0 {
                self.put(x as usize, y as usize, c);
            }
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// Text in the built-in 5×7 font ([`glyph`]), top-left at (x, y), [`CHAR_W`] per character.
    pub fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            for (row, bits) in glyph(ch).iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.put(x + k * CHAR_W + col, y + row, c);
                    }
                }
            }
        }
    }

    /// The canvas encoded as an 8-bit RGB PNG (the png crate's default compression and filter).
    ///
    /// This is the one PNG encoder of the workspace. Fails when a side does not fit a PNG's
    /// 32 bits (`InvalidInput`) or the encoder refuses the data.
    pub fn png_bytes(&self) -> io::Result<Vec<u8>> {
        let side = |n: usize, what: &str| {
            u32::try_from(n).map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, format!("image too {what} for PNG ({n} px)")))
        };
        let (w, h) = (side(self.width, "wide")?, side(self.height, "tall")?);
        let mut out = Vec::new();
        let mut encoder = png::Encoder::new(&mut out, w.max(1), h.max(1));
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(io::Error::other)?;
        writer.write_image_data(&self.data).map_err(io::Error::other)?;
        writer.finish().map_err(io::Error::other)?;
        Ok(out)
    }

    /// [`Canvas::png_bytes`] as a `data:image/png;base64,…` URI, for self-contained pages.
    pub fn png_data_uri(&self) -> io::Result<String> {
        Ok(format!("data:image/png;base64,{}", html::base64(&self.png_bytes()?)))
    }

    /// Writes [`Canvas::png_bytes`] to `path`; an error names the file.
    pub fn write_png(&self, path: impl AsRef<Path>) -> io::Result<()> {
        let path = path.as_ref();
        let named = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
        let bytes = self.png_bytes().map_err(named)?;
        std::fs::write(path, bytes).map_err(named)
    }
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
    fn glyphs_fit_and_differ() {
        let chars = "abcdefghijklmnopqrstuvwxyz0123456789_-.,:%/()[]+=@<>'* ";
        for ch in chars.chars() {
            assert!(glyph(ch).iter().all(|r| *r < 0x20), "{ch}");
        }
        let mut seen: Vec<[u8; 7]> = chars.chars().map(glyph).collect();
        seen.sort();
        seen.dedup();
        assert_eq!(seen.len(), chars.chars().count(), "two characters share a glyph");
        assert_eq!(glyph('A'), glyph('a'));
    }

    #[test]
    fn extend_keeps_pixels() {
        let mut c = Canvas::new(3, 2);
        c.put(2, 1, [1, 2, 3]);
        c.extend(4, 5);
        assert_eq!((c.width, c.height), (5, 6));
        assert_eq!(c.pixel(2, 1), Some([1, 2, 3]));
        assert_eq!(c.pixel(4, 5), Some([255, 255, 255]));
        assert_eq!(c.pixel(5, 0), None);
    }

    #[test]
    fn png_round_trips_through_the_decoder() {
        let mut c = Canvas::new(7, 4);
        c.line(0, 0, 6, 3, [10, 20, 30]);
        c.text(1, 0, "x", [1, 2, 3]);
        let bytes = c.png_bytes().unwrap();
        let mut reader = png::Decoder::new(io::Cursor::new(bytes)).read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height, info.color_type, info.bit_depth), (7, 4, png::ColorType::Rgb, png::BitDepth::Eight));
        assert_eq!(&buf[..info.buffer_size()], &c.data[..]);
        let dir = std::env::temp_dir().join(format!("motionlake-viz-{}", std::process::id()));
        let e = c.write_png(dir.join("missing").join("x.png")).unwrap_err();
        assert!(e.to_string().contains("x.png"), "{e}");
    }
}
