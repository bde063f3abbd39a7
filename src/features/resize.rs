//! Bicubic resize of a motion image's rows (19 canonical joints → `H` rows), one column at a time.
//!
//! Exactly:
//! - **Kernel**: Keys' cubic convolution with `a = -0.5` ([`keys_cubic`]), the kernel of PIL's
//!   and OpenCV's bicubic.
//! - **Alignment**: half-pixel centres: output row `d` (0-based) samples the source at
//!   `s = (d + 0.5) · src_rows / dst_rows − 0.5`, with taps `floor(s) − 1 ..= floor(s) + 2`
//!   weighted by the kernel at their distance from `s`.
//! - **Edges**: taps outside `0..src_rows` take the nearest edge row (replicate border). The four
//!   weights always sum to 1, so no renormalisation. (PIL instead drops outside taps and
//!   renormalises, so the two agree except in the first and last couple of output rows.)
//! - **Values**: computed on floats, then rounded half away from zero and clamped to 0..=255.
//! - **No antialiasing**: when shrinking (`dst_rows < src_rows`) the kernel is not widened.
//!
//! The tap indices and weights depend only on the two sizes, so a [`Resampler`] computes them once
//! and is reused for every frame of every take.

/// Keys' cubic convolution kernel with `a = -0.5`.
pub fn keys_cubic(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x <= 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A
    } else {
        0.0
    }
}

/// Precomputed taps for resizing `src_rows` rows to `dst_rows` rows.
#[derive(Debug, Clone, PartialEq)]
pub struct Resampler {
    src_rows: usize,
    dst_rows: usize,
    /// Per output row: four source row indices (already clamped) and their weights.
    taps: Vec<([usize; 4], [f32; 4])>,
}

impl Resampler {
    /// A resampler from the 19 canonical rows to `height` rows; `None` when `height` is 0.
    pub fn new(height: usize) -> Option<Resampler> {
        Resampler::with_rows(super::canonical::CANONICAL_COUNT, height)
    }

    /// A resampler between any two non-zero row counts.
    pub fn with_rows(src_rows: usize, dst_rows: usize) -> Option<Resampler> {
        if src_rows == 0 || dst_rows == 0 {
            return None;
        }
        let scale = src_rows as f64 / dst_rows as f64;
        let last = (src_rows - 1) as i64;
        let taps = (0..dst_rows)
            .map(|d| {
                let s = (d as f64 + 0.5) * scale - 0.5;
                let base = s.floor();
                let mut idx = [0usize; 4];
                let mut w = [0f32; 4];
                for k in 0..4 {
                    let i = base as i64 - 1 + k as i64;
                    idx[k] = i.clamp(0, last) as usize;
                    w[k] = keys_cubic(s - i as f64) as f32;
                }
                (idx, w)
            })
            .collect();
        Some(Resampler { src_rows, dst_rows, taps })
    }

    /// Source row count.
    pub fn src_rows(&self) -> usize {
        self.src_rows
    }

    /// Output row count (`H`).
    pub fn height(&self) -> usize {
        self.dst_rows
    }

    /// The four (clamped) source rows and weights of output row `row`.
    pub fn taps(&self, row: usize) -> Option<([usize; 4], [f32; 4])> {
        self.taps.get(row).copied()
    }

    /// Resizes one column of `channels` interleaved values per row, without rounding.
    ///
    /// `src` holds `src_rows × channels` values, `dst` receives `height × channels`; shorter slices
    /// leave the rest untouched.
    pub fn resample_f32(&self, src: &[f32], channels: usize, dst: &mut [f32]) {
        if src.len() < self.src_rows * channels {
            return;
        }
        for (row, out) in self.taps.iter().zip(dst.chunks_exact_mut(channels)) {
            let (idx, w) = row;
            for (c, o) in out.iter_mut().enumerate() {
                *o = w[0] * src[idx[0] * channels + c]
                    + w[1] * src[idx[1] * channels + c]
                    + w[2] * src[idx[2] * channels + c]
                    + w[3] * src[idx[3] * channels + c];
            }
        }
    }

    /// Resizes one column to bytes: resample, round half away from zero, clamp to 0..=255.
    ///
    /// `src` holds `src_rows × channels` values, `dst` receives `height × channels` bytes; shorter
    /// slices leave the rest untouched.
    pub fn resample_u8(&self, src: &[f32], channels: usize, dst: &mut [u8]) {
        if src.len() < self.src_rows * channels {
            return;
        }
        if channels == 3 {
            return self.resample_rgb(src, dst);
        }
        for (row, out) in self.taps.iter().zip(dst.chunks_exact_mut(channels)) {
            let (idx, w) = row;
            for (c, o) in out.iter_mut().enumerate() {
                let v = w[0] * src[idx[0] * channels + c]
                    + w[1] * src[idx[1] * channels + c]
                    + w[2] * src[idx[2] * channels + c]
                    + w[3] * src[idx[3] * channels + c];
                *o = to_byte(v);
            }
        }
    }

    /// The motion-image case: three channels, one bounds check per tap rather than per value
    /// (this runs for every frame of every take).
    fn resample_rgb(&self, src: &[f32], dst: &mut [u8]) {
        let rgb = |i: usize| -> [f32; 3] {
            match src.get(i * 3..i * 3 + 3) {
                Some(&[r, g, b]) => [r, g, b],
                _ => [0.0; 3], // unreachable: callers checked src holds src_rows rows
            }
        };
        for ((idx, w), out) in self.taps.iter().zip(dst.chunks_exact_mut(3)) {
            let (a, b, c, d) = (rgb(idx[0]), rgb(idx[1]), rgb(idx[2]), rgb(idx[3]));
            for k in 0..3 {
                out[k] = to_byte(w[0] * a[k] + w[1] * b[k] + w[2] * c[k] + w[3] * d[k]);
            }
        }
    }
}

/// Clamps to 0..=255, then rounds half away from zero. For non-negative values that is
/// `(v + 0.5)` truncated, which avoids a `roundf` call on targets without SSE4.1; NaN gives 0.
#[inline]
fn to_byte(v: f32) -> u8 {
    (v.clamp(0.0, 255.0) + 0.5) as u8
}


impl Default for Resampler {
    /// 19 → [`DEFAULT_HEIGHT`](super::image::DEFAULT_HEIGHT) (224) rows.
    fn default() -> Self {
        // Both sizes are non-zero constants; the fallback (identity on one row) is unreachable.
        Resampler::with_rows(super::canonical::CANONICAL_COUNT, super::image::DEFAULT_HEIGHT)
            .unwrap_or(Resampler { src_rows: 1, dst_rows: 1, taps: vec![([0; 4], [0.0, 1.0, 0.0, 0.0])] })
    }
}
