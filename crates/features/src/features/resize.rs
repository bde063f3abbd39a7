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
//! and is reused for every frame of every take. Output rows that read the same four source rows
//! form a group (about `dst_rows / src_rows` of them), and the RGB path runs a group as one loop
//! over its rows with the four source values held: the loop vectorizes, and the arithmetic is the
//! same in the same order, so the bytes are too.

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
    /// Runs of consecutive output rows with the same four source rows: (first, end, sources).
    groups: Vec<(usize, usize, [usize; 4])>,
    /// `rgb_weights[k][3d + c]`: tap `k`'s weight for output row `d`, once per channel, then
    /// [`PATTERN`] zeros, so that a group's loop runs whole patterns past its end.
    rgb_weights: [Vec<f32>; 4],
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
        Some(Resampler::from_taps(src_rows, dst_rows, taps))
    }

    fn from_taps(src_rows: usize, dst_rows: usize, taps: Vec<([usize; 4], [f32; 4])>) -> Resampler {
        let mut groups: Vec<(usize, usize, [usize; 4])> = Vec::new();
        let mut weights: [Vec<f32>; 4] = Default::default();
        for (d, (idx, w)) in taps.iter().enumerate() {
            match groups.last_mut() {
                Some(g) if g.2 == *idx => g.1 = d + 1,
                _ => groups.push((d, d + 1, *idx)),
            }
            for (plane, &wk) in weights.iter_mut().zip(w) {
                plane.push(wk);
            }
        }
        let rgb_weights = weights.map(|w| w.iter().flat_map(|&v| [v; 3]).chain([0.0; PATTERN]).collect());
        Resampler { src_rows, dst_rows, taps, groups, rgb_weights }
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

    /// The motion-image case, one column.
    fn resample_rgb(&self, src: &[f32], dst: &mut [u8]) {
        let (src, n) = (&src[..self.src_rows * 3], self.dst_rows * 3);
        if dst.len() >= n {
            self.resample_rgb_columns(src, &mut dst[..n]);
        } else {
            // A short `dst` gets the rows that fit, as in the general path.
            let mut full = vec![0u8; n];
            self.resample_rgb_columns(src, &mut full);
            let fit = dst.len() / 3 * 3;
            dst[..fit].copy_from_slice(&full[..fit]);
        }
    }

    /// Resizes many three-channel columns to bytes, exactly as [`resample_u8`](Self::resample_u8)
    /// does each: `src` holds `src_rows × 3` values per column, `dst` `height × 3` bytes per
    /// column; columns are taken while both have one left.
    ///
    /// Output rows come in runs that read the same four source rows (about 12 rows each at
    /// 19 → 224). A run's values, channels interleaved as in `dst`, are its weights times the four
    /// source pixels repeated: with the source pixels laid out [`PATTERN`] (4 pixels, 12 floats)
    /// wide, a run is a few fixed-width loops that need no shuffle, and the floats are converted
    /// straight into `dst` (no separate pass to interleave the channels).
    pub fn resample_rgb_columns(&self, src: &[f32], dst: &mut [u8]) {
        let n = self.dst_rows * 3;
        // The last pattern of the last run writes up to PATTERN - 1 values past the column.
        let mut plane = vec![0f32; n + PATTERN];
        let [w0, w1, w2, w3] = &self.rgb_weights;
        for (src, dst) in src.chunks_exact(self.src_rows * 3).zip(dst.chunks_exact_mut(n)) {
            // Runs are in row order, so a run's overrun is rewritten by the next run.
            for &(d0, d1, idx) in &self.groups {
                let pixel = |k: usize| -> [f32; PATTERN] {
                    let i = idx[k] * 3;
                    let rgb = [src[i], src[i + 1], src[i + 2]];
                    std::array::from_fn(|t| rgb[t % 3])
                };
                let (p0, p1, p2, p3) = (pixel(0), pixel(1), pixel(2), pixel(3));
                for j in (3 * d0..3 * d1).step_by(PATTERN) {
                    // j + PATTERN <= n + PATTERN, the length of `plane` and of every weight plane.
                    let (Ok(out), Ok(a), Ok(b), Ok(c), Ok(d)) = (
                        <&mut [f32; PATTERN]>::try_from(&mut plane[j..j + PATTERN]),
                        <&[f32; PATTERN]>::try_from(&w0[j..j + PATTERN]),
                        <&[f32; PATTERN]>::try_from(&w1[j..j + PATTERN]),
                        <&[f32; PATTERN]>::try_from(&w2[j..j + PATTERN]),
                        <&[f32; PATTERN]>::try_from(&w3[j..j + PATTERN]),
                    ) else {
                        continue;
                    };
                    weigh_pattern(out, [a, b, c, d], [&p0, &p1, &p2, &p3]);
                }
            }
            to_bytes(&plane[..n], dst);
        }
    }
}

/// `out = w0·p0 + w1·p1 + w2·p2 + w3·p3`, lane by lane, evaluated left to right (so the same
/// value as the per-row formula). SSE on x86-64: LLVM leaves the twelve lanes scalar.
#[inline(always)]
fn weigh_pattern(out: &mut [f32; PATTERN], w: [&[f32; PATTERN]; 4], p: [&[f32; PATTERN]; 4]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_add_ps, _mm_loadu_ps, _mm_mul_ps, _mm_storeu_ps};
        for q in (0..PATTERN).step_by(4) {
            // SAFETY: SSE is part of x86-64; q + 4 <= PATTERN, the length of every array here.
            unsafe {
                let term = |k: usize| _mm_mul_ps(_mm_loadu_ps(w[k].as_ptr().add(q)), _mm_loadu_ps(p[k].as_ptr().add(q)));
                let v = _mm_add_ps(_mm_add_ps(_mm_add_ps(term(0), term(1)), term(2)), term(3));
                _mm_storeu_ps(out.as_mut_ptr().add(q), v);
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    for t in 0..PATTERN {
        out[t] = w[0][t] * p[0][t] + w[1][t] * p[1][t] + w[2][t] * p[2][t] + w[3][t] * p[3][t];
    }
}

/// Floats per step of the interleaved loop: four RGB pixels, so that the channel of every lane
/// is the same in each step (and three SSE vectors, or one and a half AVX ones).
const PATTERN: usize = 12;

/// [`to_byte`] of every value, 16 at a time with SSE2 on x86-64 (the scalar conversion was half
/// of the resize): max/min to 0..=255 (maxps takes 0 for NaN, as the clamp-then-cast does),
/// + 0.5, truncate, then saturating packs to bytes. The same IEEE operations, so the same bytes.
fn to_bytes(src: &[f32], dst: &mut [u8]) {
    let n = src.len().min(dst.len());
    #[cfg(target_arch = "x86_64")]
    let done = {
        use std::arch::x86_64::{
            _mm_add_ps, _mm_cvttps_epi32, _mm_loadu_ps, _mm_max_ps, _mm_min_ps, _mm_packs_epi32, _mm_packus_epi16, _mm_set1_ps, _mm_storeu_si128, __m128i,
        };
        let full = n / 16 * 16;
        for (s, d) in src[..full].chunks_exact(16).zip(dst[..full].chunks_exact_mut(16)) {
            // SAFETY: SSE2 is part of x86-64; every load reads 4 floats inside `s` (16 long) and
            // the store writes 16 bytes inside `d` (16 long).
            unsafe {
                let (lo, hi, half) = (_mm_set1_ps(0.0), _mm_set1_ps(255.0), _mm_set1_ps(0.5));
                let int = |k: usize| _mm_cvttps_epi32(_mm_add_ps(_mm_min_ps(_mm_max_ps(_mm_loadu_ps(s.as_ptr().add(k)), lo), hi), half));
                let packed = _mm_packus_epi16(_mm_packs_epi32(int(0), int(4)), _mm_packs_epi32(int(8), int(12)));
                _mm_storeu_si128(d.as_mut_ptr().cast::<__m128i>(), packed);
            }
        }
        full
    };
    #[cfg(not(target_arch = "x86_64"))]
    let done = 0;
    for (d, &v) in dst[done..n].iter_mut().zip(&src[done..n]) {
        *d = to_byte(v);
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
            .unwrap_or_else(|| Resampler::from_taps(1, 1, vec![([0; 4], [0.0, 1.0, 0.0, 0.0])]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vector conversion gives [`to_byte`]'s byte for every kind of value, and the tail that
    /// does not fill a vector is converted too.
    #[test]
    fn vector_conversion_matches_the_scalar_one() {
        let mut values = vec![f32::NAN, -f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0, 0.0, 0.49999997, 0.5, 1.5, 2.5, 254.5, 254.99998, 255.0, 255.49, 255.5, 256.0, -1e-30, 1e30];
        values.extend((0..1000).map(|i| i as f32 * 0.2571 - 10.0));
        for len in [0, 1, 15, 16, 17, 33, values.len()] {
            let mut got = vec![7u8; len];
            to_bytes(&values[..len], &mut got);
            let want: Vec<u8> = values[..len].iter().map(|&v| to_byte(v)).collect();
            assert_eq!(got, want, "{len} values");
        }
    }

    /// The grouped RGB path gives the bytes of the plain per-value formula, column by column,
    /// on upsizing, downsizing, identity and tiny sizes, with NaN and out-of-range inputs.
    #[test]
    fn grouped_rgb_path_gives_the_per_value_bytes() {
        for (src_rows, dst_rows) in [(19, 224), (19, 10), (19, 19), (5, 7), (1, 3), (2, 64)] {
            let r = Resampler::with_rows(src_rows, dst_rows).unwrap();
            let columns = 37;
            let src: Vec<f32> = (0..columns * src_rows * 3)
                .map(|i| match i % 11 {
                    0 => f32::NAN,
                    1 => -7.5,
                    2 => 300.0,
                    3 => 127.5,
                    _ => ((i * 7919) % 2560) as f32 / 10.0,
                })
                .collect();
            let mut got = vec![0u8; columns * dst_rows * 3];
            r.resample_rgb_columns(&src, &mut got);
            for (k, (s, g)) in src.chunks_exact(src_rows * 3).zip(got.chunks_exact(dst_rows * 3)).enumerate() {
                let want: Vec<u8> = r
                    .taps
                    .iter()
                    .flat_map(|(idx, w)| (0..3).map(move |c| to_byte(w[0] * s[idx[0] * 3 + c] + w[1] * s[idx[1] * 3 + c] + w[2] * s[idx[2] * 3 + c] + w[3] * s[idx[3] * 3 + c])))
                    .collect();
                assert_eq!(g, &want[..], "{src_rows} → {dst_rows} rows, column {k}");
            }
            // One column through resample_u8; a short dst gets the whole rows that fit.
            let mut one = vec![0u8; dst_rows * 3];
            r.resample_u8(&src[..src_rows * 3], 3, &mut one);
            assert_eq!(one, got[..dst_rows * 3]);
            let mut short = vec![9u8; dst_rows * 3 - 2];
            r.resample_u8(&src[..src_rows * 3], 3, &mut short);
            let fit = (dst_rows * 3 - 2) / 3 * 3;
            assert_eq!(short[..fit], got[..fit]);
            assert!(short[fit..].iter().all(|&b| b == 9));
        }
    }
}
