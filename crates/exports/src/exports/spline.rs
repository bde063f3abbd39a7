//! Clamped cubic B-splines: least-squares fit of sampled frames and evaluation.
//!
//! These are the "static" motion primitive models of DFKI Morphable Graphs: one cubic B-spline per
//! pose dimension, which the loader evaluates with
//! `scipy.interpolate.splev(t, (knots, coeffs[:, d], 3))` at `t = 0, 1, ..., n_canonical_frames - 1`.
//! [`fit`] puts frame `i` at `t = i`, so the domain is `[0, frames - 1]` and the loader reproduces
//! the clip with `n_canonical_frames = frames`.
//!
//! The fit triangularises the banded collocation matrix with Givens rotations, row by row, as
//! FITPACK's `curfit` does: O(frames) work, one factorisation for all dimensions, and no squaring
//! of the condition number as with the normal equations.

use thiserror::Error;

/// Degree of every spline here (cubic), as the loader's `B_SPLINE_DEGREE`.
pub const DEGREE: usize = 3;

/// Basis functions non-zero on one knot span.
const ORDER: usize = DEGREE + 1;

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SplineError {
    /// Fewer than 2 frames: no curve to fit.
    #[error("a spline fit needs at least 2 frames, got {frames}")]
    TooFewFrames {
        /// Frames given.
        frames: usize,
    },
    /// The frames have no values.
    #[error("frames have no dimensions")]
    NoDimensions,
    /// A frame's length differs from frame 0's.
    #[error("frame {frame} has {len} values, frame 0 has {expected}")]
    RaggedRow {
        /// Offending frame.
        frame: usize,
        /// Its length.
        len: usize,
        /// Length of frame 0.
        expected: usize,
    },
    /// A value is NaN or infinite.
    #[error("frame {frame}, dimension {dim} is not finite")]
    NonFinite {
        /// Frame of the value.
        frame: usize,
        /// Dimension of the value.
        dim: usize,
    },
    /// Fewer than `DEGREE + 1` basis functions.
    #[error("a cubic spline needs at least 4 basis functions, got {n_basis}")]
    TooFewBasis {
        /// Basis functions asked for.
        n_basis: usize,
    },
    /// More basis functions than frames (more than 4 for clips under 4 frames).
    #[error("{n_basis} basis functions for {frames} frames: at most {max}")]
    TooManyBasis {
        /// Basis functions asked for.
        n_basis: usize,
        /// Frames given.
        frames: usize,
        /// Most basis functions allowed for that many frames.
        max: usize,
    },
    /// The least-squares system is numerically rank deficient: `n_basis` close to `frames` on a
    /// long clip.
    #[error(
        "least-squares system is singular at control point {index}: use fewer basis functions"
    )]
    Singular {
        /// Control point whose pivot vanished.
        index: usize,
    },
}

/// A clamped cubic B-spline curve in `dims` dimensions over t in [0, knots.last()].
#[derive(Debug, Clone, PartialEq)]
pub struct BSpline {
    /// Knot vector, non-decreasing, length n_basis + DEGREE + 1: DEGREE+1 copies of 0, uniformly spaced interior knots, DEGREE+1 copies of the end.
    pub knots: Vec<f64>,
    /// Control points: n_basis rows, each `dims` long (the loader's `spatial_coeffs`).
    pub coeffs: Vec<Vec<f64>>,
}

/// The clamped uniform knot vector for n_basis cubic basis functions on [0, end] (n_basis >= 4).
///
/// An `n_basis` under 4 is treated as 4.
pub fn clamped_knots(n_basis: usize, end: f64) -> Vec<f64> {
    let n = n_basis.max(ORDER);
    let spans = (n - DEGREE) as f64;
    let mut knots = vec![0.0; ORDER];
    knots.extend((1..n - DEGREE).map(|i| end * i as f64 / spans));
    knots.extend([end; ORDER]);
    knots
}

/// The number of basis functions used for a clip of `frames` frames: `max(4, ceil(frames / 2))`.
///
/// About one control point per two frames: that fits a sinusoid with a period of 15 frames or more
/// to under 5e-4 of its range (20 frames: 1.2e-4, 60 frames: 1e-6), i.e. motion up to 2 Hz at 30
/// fps or 8 Hz at 120 fps, halves the model, and keeps the least-squares system well conditioned,
/// unlike `n_basis` near `frames` (see [`fit`]). Never more than `frames` once `frames >= 4`, and 4
/// for shorter clips, which [`fit`] accepts.
pub fn basis_count(frames: usize) -> usize {
    frames.div_ceil(2).max(ORDER)
}

/// Checks that samples are a non-ragged, finite table of at least 2 frames; returns the frame count.
fn check_samples(samples: &[Vec<f64>]) -> Result<usize, SplineError> {
    let frames = samples.len();
    let Some(first) = samples.first().filter(|_| frames >= 2) else {
        return Err(SplineError::TooFewFrames { frames });
    };
    let dims = first.len();
    if dims == 0 {
        return Err(SplineError::NoDimensions);
    }
    for (frame, row) in samples.iter().enumerate() {
        if row.len() != dims {
            return Err(SplineError::RaggedRow { frame, len: row.len(), expected: dims });
        }
        if let Some(dim) = row.iter().position(|v| !v.is_finite()) {
            return Err(SplineError::NonFinite { frame, dim });
        }
    }
    Ok(frames)
}

/// Knots for cubic interpolation of `frames >= 4` samples at t = 0..frames-1: clamped ends and
/// interior knots at the samples 2..=frames-3 ("not-a-knot"). Knots on the samples keep the
/// collocation matrix well conditioned at any length, which uniform knots with `n_basis ==
/// frames` are not (see [`fit`]).
pub fn interpolation_knots(frames: usize) -> Vec<f64> {
    let end = frames.saturating_sub(1) as f64;
    let mut knots = vec![0.0; ORDER];
    knots.extend((2..frames.saturating_sub(2)).map(|i| i as f64));
    knots.extend([end; ORDER]);
    knots
}

/// The cubic spline through every sample (t = 0, 1, ..., frames-1): one control point per
/// frame, on [`interpolation_knots`]. Clips of 2 or 3 frames get the line or parabola through
/// them, as in [`fit`].
pub fn interpolate(samples: &[Vec<f64>]) -> Result<BSpline, SplineError> {
    let frames = check_samples(samples)?;
    if frames < ORDER {
        return Ok(BSpline { knots: clamped_knots(ORDER, (frames - 1) as f64), coeffs: short_clip(samples) });
    }
    let knots = interpolation_knots(frames);
    let coeffs = least_squares(samples, &knots, frames)?;
    Ok(BSpline { knots, coeffs })
}

/// Least-squares fit of frames sampled at t = 0, 1, ..., frames-1 (`samples[frame][dim]`), with n_basis basis functions.
///
/// With `n_basis == frames` the spline interpolates the samples, but only short clips allow that in
/// f64: with uniform knots the integer samples drift across span midpoints, where odd-degree
/// cardinal interpolation is singular, so the conditioning decays exponentially in `frames` (pivot
/// ratio 1e-7 at 100 frames, 1e-14 at 200, which fails with [`SplineError::Singular`]). A few basis
/// functions fewer, or [`basis_count`], is well conditioned. Clips of 2 or 3 frames leave a cubic
/// underdetermined; they need `n_basis == 4` and get the lowest-degree interpolant: the line or
/// parabola through the samples, written as a cubic Bézier. That reproduces the samples exactly
/// and, unlike a minimum-norm solution, does not bend the curve towards zero between frames.
pub fn fit(samples: &[Vec<f64>], n_basis: usize) -> Result<BSpline, SplineError> {
    let frames = check_samples(samples)?;
    if n_basis < ORDER {
        return Err(SplineError::TooFewBasis { n_basis });
    }
    let max = frames.max(ORDER);
    if n_basis > max {
        return Err(SplineError::TooManyBasis {
            n_basis,
            frames,
            max,
        });
    }
    let knots = clamped_knots(n_basis, (frames - 1) as f64);
    let coeffs = if frames < ORDER {
        short_clip(samples)
    } else {
        least_squares(samples, &knots, n_basis)?
    };
    Ok(BSpline { knots, coeffs })
}

impl BSpline {
    /// Number of basis functions (control points).
    pub fn n_basis(&self) -> usize {
        self.coeffs.len()
    }

    /// Dimensions.
    pub fn dims(&self) -> usize {
        self.coeffs.first().map_or(0, Vec::len)
    }

    /// Value at parameter t (clamped to the domain), same result as scipy's splev with these knots and coefficients.
    ///
    /// A spline whose knot count is not `n_basis + 4`, or with fewer than 4 control points,
    /// evaluates to NaN.
    pub fn evaluate(&self, t: f64) -> Vec<f64> {
        let n = self.n_basis();
        let mut out = vec![0.0; self.dims()];
        if n < ORDER || self.knots.len() != n + ORDER {
            out.fill(f64::NAN);
            return out;
        }
        // max/min rather than clamp: clamp panics on NaN bounds, and the fields are public.
        let t = t.max(self.knots[DEGREE]).min(self.knots[n]);
        let (span, b) = basis(&self.knots, n, t);
        for (bk, row) in b.iter().zip(&self.coeffs[span - DEGREE..=span]) {
            for (o, c) in out.iter_mut().zip(row) {
                *o += bk * c;
            }
        }
        out
    }
}

/// The knot span `s` holding t (knots[s] <= t < knots[s + 1], or the last non-empty span at the
/// end, as FITPACK picks) and the basis functions N_{s-3}..N_s there, by the Cox–de Boor recursion.
///
/// Needs `knots.len() == n_basis + ORDER` and `n_basis >= ORDER`.
fn basis(knots: &[f64], n_basis: usize, t: f64) -> (usize, [f64; ORDER]) {
    let span = knots[..n_basis]
        .partition_point(|&k| k <= t)
        .saturating_sub(1)
        .max(DEGREE);
    let mut n = [0.0; ORDER];
    let (mut left, mut right) = ([0.0; ORDER], [0.0; ORDER]);
    n[0] = 1.0;
    for j in 1..ORDER {
        left[j] = t - knots[span + 1 - j];
        right[j] = knots[span + j] - t;
        let mut saved = 0.0;
        for r in 0..j {
            // Zero only for degenerate hand-made knots; a zero term beats a NaN.
            let denom = right[r + 1] + left[j - r];
            let temp = if denom == 0.0 { 0.0 } else { n[r] / denom };
            n[r] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        n[j] = saved;
    }
    (span, n)
}

/// Cubic Bézier control points of the line (2 frames) or parabola (3 frames) through the samples.
fn short_clip(samples: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let (y0, y2) = (&samples[0], &samples[samples.len() - 1]);
    let mut coeffs = vec![Vec::new(); ORDER];
    for (d, (&a, &b)) in y0.iter().zip(y2).enumerate() {
        // Middle control point of the quadratic Bézier on [0, frames - 1].
        let q1 = match samples.get(1).filter(|_| samples.len() == 3) {
            Some(mid) => (4.0 * mid[d] - a - b) / 2.0,
            None => (a + b) / 2.0,
        };
        // Degree elevation from quadratic to cubic.
        for (row, v) in coeffs
            .iter_mut()
            .zip([a, (a + 2.0 * q1) / 3.0, (2.0 * q1 + b) / 3.0, b])
        {
            row.push(v);
        }
    }
    coeffs
}

/// Least-squares control points by Givens QR of the banded collocation matrix.
fn least_squares(
    samples: &[Vec<f64>],
    knots: &[f64],
    n_basis: usize,
) -> Result<Vec<Vec<f64>>, SplineError> {
    let dims = samples.first().map_or(0, Vec::len);
    // Upper-triangular R in band form: r[i][l] is entry (i, i + l). z is Q^T y.
    let mut r = vec![[0.0_f64; ORDER]; n_basis];
    let mut z = vec![vec![0.0; dims]; n_basis];
    let mut y = vec![0.0; dims];
    for (frame, row) in samples.iter().enumerate() {
        let (span, mut h) = basis(knots, n_basis, frame as f64);
        y.copy_from_slice(row);
        // Rows arrive in order of t, so R has nothing right of column `span` yet and the rotations
        // stay in the band.
        for k in 0..ORDER {
            let piv = h[k];
            if piv == 0.0 {
                continue;
            }
            let i = span - DEGREE + k;
            let ri = &mut r[i];
            let rho = ri[0].hypot(piv);
            let (c, s) = (ri[0] / rho, piv / rho);
            ri[0] = rho;
            for l in 1..ORDER - k {
                let (a, b) = (ri[l], h[k + l]);
                ri[l] = c * a + s * b;
                h[k + l] = c * b - s * a;
            }
            for (zd, yd) in z[i].iter_mut().zip(y.iter_mut()) {
                let (a, b) = (*zd, *yd);
                *zd = c * a + s * b;
                *yd = c * b - s * a;
            }
        }
    }
    let scale = r.iter().fold(0.0, |m: f64, ri| m.max(ri[0]));
    let mut coeffs = vec![vec![0.0; dims]; n_basis];
    for i in (0..n_basis).rev() {
        let pivot = r[i][0];
        // Below n * eps of the largest pivot the solution is noise.
        if !(pivot > scale * f64::EPSILON * n_basis as f64) {
            return Err(SplineError::Singular { index: i });
        }
        let (head, solved) = coeffs.split_at_mut(i + 1);
        let x = &mut head[i];
        x.copy_from_slice(&z[i]);
        for (rl, xl) in r[i][1..].iter().zip(solved.iter()) {
            for (xd, v) in x.iter_mut().zip(xl) {
                *xd -= rl * v;
            }
        }
        x.iter_mut().for_each(|xd| *xd /= pivot);
    }
    Ok(coeffs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_exact_and_well_conditioned_at_any_length() {
        for frames in [2usize, 3, 4, 5, 17, 240, 2000] {
            let mut seed = 0x9e3779b97f4a7c15u64 ^ frames as u64;
            let mut next = || {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let samples: Vec<Vec<f64>> = (0..frames).map(|_| vec![next(), 10.0 * next(), next()]).collect();
            let s = interpolate(&samples).unwrap();
            assert_eq!(s.knots.len(), s.n_basis() + ORDER);
            assert_eq!(*s.knots.last().unwrap(), (frames - 1) as f64);
            for (t, want) in samples.iter().enumerate() {
                let got = s.evaluate(t as f64);
                for (g, w) in got.iter().zip(want) {
                    assert!((g - w).abs() < 1e-9, "{frames} frames, t={t}: {g} vs {w}");
                }
            }
        }
        assert_eq!(interpolation_knots(6), vec![0.0, 0.0, 0.0, 0.0, 2.0, 3.0, 5.0, 5.0, 5.0, 5.0]);
    }

    /// Deterministic values in [-1, 1).
    fn lcg(seed: u64, count: usize) -> Vec<f64> {
        let mut state = seed;
        (0..count)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
            })
            .collect()
    }

    fn random_clip(frames: usize, dims: usize, seed: u64) -> Vec<Vec<f64>> {
        lcg(seed, frames * dims)
            .chunks(dims)
            .map(<[f64]>::to_vec)
            .collect()
    }

    fn max_error(spline: &BSpline, samples: &[Vec<f64>]) -> f64 {
        let mut worst = 0.0_f64;
        for (i, row) in samples.iter().enumerate() {
            for (a, b) in spline.evaluate(i as f64).iter().zip(row) {
                worst = worst.max((a - b).abs());
            }
        }
        worst
    }

    #[test]
    fn knots_are_clamped_and_uniform() {
        for (n_basis, frames) in [(4, 4), (5, 10), (7, 60), (61, 121)] {
            let end = (frames - 1) as f64;
            let knots = clamped_knots(n_basis, end);
            assert_eq!(knots.len(), n_basis + DEGREE + 1);
            assert!(knots[..ORDER].iter().all(|&k| k == 0.0));
            assert!(knots[n_basis..].iter().all(|&k| k == end));
            assert_eq!(knots.last(), Some(&end));
            let step = end / (n_basis - DEGREE) as f64;
            for w in knots[DEGREE..=n_basis].windows(2) {
                assert!((w[1] - w[0] - step).abs() < 1e-12, "{knots:?}");
            }
        }
    }

    #[test]
    fn basis_is_a_partition_of_unity() {
        for n_basis in [4, 5, 9, 30] {
            let knots = clamped_knots(n_basis, 17.0);
            for i in 0..=1700 {
                let (_, b) = basis(&knots, n_basis, i as f64 / 100.0);
                assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-14);
                assert!(b.iter().all(|&v| v >= -1e-15));
            }
            let (span, b) = basis(&knots, n_basis, 17.0);
            assert_eq!((span, b[DEGREE]), (n_basis - 1, 1.0));
        }
    }

    #[test]
    fn interpolates_when_n_basis_equals_frames() {
        for frames in [4, 5, 8, 33, 90] {
            let clip = random_clip(frames, 5, frames as u64);
            let spline = fit(&clip, frames).unwrap();
            assert_eq!((spline.n_basis(), spline.dims()), (frames, 5));
            assert!(max_error(&spline, &clip) < 1e-9, "frames {frames}");
        }
    }

    #[test]
    fn reproduces_cubic_polynomials() {
        let cubic = |t: f64| {
            [
                1.5 - 0.2 * t + 0.03 * t * t - 0.0004 * t * t * t,
                2.0 * t - 7.0,
            ]
        };
        let clip: Vec<Vec<f64>> = (0..60).map(|i| cubic(i as f64).to_vec()).collect();
        for n_basis in [4, 5, 13, 30, 59, 60] {
            let spline = fit(&clip, n_basis).unwrap();
            assert!(max_error(&spline, &clip) < 1e-9, "n_basis {n_basis}");
            for t in [0.5, 13.25, 58.9] {
                let (got, want) = (spline.evaluate(t), cubic(t));
                assert!(got.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-9));
            }
        }
    }

    #[test]
    fn smooth_signal_fits_tightly_with_default_basis_count() {
        let frames = 121;
        let signal = |t: f64| {
            [
                (t / 7.0).sin() + 0.3 * (t / 3.0).cos(),
                0.5 * (t / 11.0).cos() - 0.2 * (t / 5.0).sin(),
            ]
        };
        let clip: Vec<Vec<f64>> = (0..frames).map(|i| signal(i as f64).to_vec()).collect();
        let spline = fit(&clip, basis_count(frames)).unwrap();
        for d in 0..2 {
            let column = clip.iter().map(|row| row[d]);
            let range = column.clone().fold(f64::MIN, f64::max) - column.fold(f64::MAX, f64::min);
            let worst = (0..frames)
                .map(|i| (spline.evaluate(i as f64)[d] - clip[i][d]).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-3 * range, "dim {d}: {worst} of {range}");
        }
    }

    #[test]
    fn evaluates_end_exactly_and_clamps_outside() {
        let clip = random_clip(12, 3, 7);
        let spline = fit(&clip, 12).unwrap();
        let end = spline.evaluate(11.0);
        assert!(end.iter().zip(&clip[11]).all(|(a, b)| (a - b).abs() < 1e-9));
        assert_eq!(spline.evaluate(11.0), spline.coeffs[11]);
        assert_eq!(spline.evaluate(40.0), end);
        assert_eq!(spline.evaluate(-3.0), spline.evaluate(0.0));
        assert_eq!(spline.evaluate(0.0), spline.coeffs[0]);
    }

    #[test]
    fn rejects_bad_input() {
        let clip = random_clip(10, 2, 3);
        assert_eq!(fit(&[], 4), Err(SplineError::TooFewFrames { frames: 0 }));
        assert_eq!(
            fit(&clip[..1], 4),
            Err(SplineError::TooFewFrames { frames: 1 })
        );
        assert_eq!(fit(&[vec![], vec![]], 4), Err(SplineError::NoDimensions));
        let mut ragged = clip.clone();
        ragged[4].push(1.0);
        assert_eq!(
            fit(&ragged, 5),
            Err(SplineError::RaggedRow {
                frame: 4,
                len: 3,
                expected: 2
            })
        );
        let mut nan = clip.clone();
        nan[6][1] = f64::NAN;
        assert_eq!(
            fit(&nan, 5),
            Err(SplineError::NonFinite { frame: 6, dim: 1 })
        );
        assert_eq!(
            fit(&clip, 11),
            Err(SplineError::TooManyBasis {
                n_basis: 11,
                frames: 10,
                max: 10
            })
        );
        assert_eq!(
            fit(&clip[..3], 5),
            Err(SplineError::TooManyBasis {
                n_basis: 5,
                frames: 3,
                max: 4
            })
        );
        assert_eq!(fit(&clip, 3), Err(SplineError::TooFewBasis { n_basis: 3 }));
        // Interpolation with uniform knots is hopelessly ill-conditioned on long clips.
        assert!(matches!(
            fit(&random_clip(400, 1, 5), 400),
            Err(SplineError::Singular { .. })
        ));
        assert!(fit(&random_clip(400, 1, 5), basis_count(400)).is_ok());
    }

    #[test]
    fn short_clips_are_reproduced() {
        for frames in [2, 3] {
            let clip = random_clip(frames, 4, 11 + frames as u64);
            let spline = fit(&clip, basis_count(frames)).unwrap();
            assert_eq!(spline.n_basis(), 4);
            assert_eq!(spline.knots.last(), Some(&((frames - 1) as f64)));
            assert!(max_error(&spline, &clip) < 1e-12, "frames {frames}");
        }
        // Two frames give the straight line between them.
        let spline = fit(&[vec![1.0], vec![4.0]], 4).unwrap();
        assert!((spline.evaluate(0.25)[0] - 1.75).abs() < 1e-12);
    }

    #[test]
    fn malformed_spline_evaluates_to_nan() {
        let spline = BSpline {
            knots: vec![0.0; 3],
            coeffs: vec![vec![1.0, 2.0]; 4],
        };
        assert!(spline.evaluate(0.5).iter().all(|v| v.is_nan()));
    }
}
