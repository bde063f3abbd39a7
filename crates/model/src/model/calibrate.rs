//! Confidence calibration: one temperature, fitted on takes the network did not train on.
//!
//! A softmax network is usually over-confident on data it has not seen: a frame it calls 0.95
//! sure is right less often than 95 % of the time. Temperature scaling (Guo et al. 2017) divides
//! the logits by one number `T`, chosen to minimize the negative log-likelihood of held-out frames;
//! it changes no arg-max and no Viterbi path (every frame's log-probabilities shift by the same
//! amount per class), only how sure the numbers say the model is. On probabilities it is
//! `p_k^(1/T) / Σ p_j^(1/T)`, so the exported graph stays as it is and `segment` applies `T`
//! from the card.

use serde::{Deserialize, Serialize};

use super::net::Model;
use super::train::{native_probabilities, Example};
use super::ModelError;

/// What calibration found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The temperature (1 = unchanged, above 1 = less confident).
    pub temperature: f64,
    /// Expected calibration error of the held-out frames before, % (15 bins).
    pub ece_before: f64,
    /// The same after.
    pub ece_after: f64,
    /// Scored held-out frames it was fitted on.
    pub frames: usize,
}

/// Scored frames of held-out takes: each frame's probabilities and its reference class.
#[derive(Debug, Clone, Default)]
pub struct HeldOutFrames {
    classes: usize,
    probabilities: Vec<f32>,
    targets: Vec<usize>,
}

impl HeldOutFrames {
    /// No frames yet, of `classes` classes.
    pub fn new(classes: usize) -> HeldOutFrames {
        HeldOutFrames { classes, ..HeldOutFrames::default() }
    }

    /// Adds every held-out example's scored frames, predicted by `net` on the takes' own frames.
    pub fn add_predictions(&mut self, net: &Model, examples: &[&Example]) -> Result<(), ModelError> {
        use rayon::prelude::*;
        let all: Vec<(Vec<f32>, &Example)> = examples.par_iter().map(|ex| Ok((native_probabilities(net, ex)?, *ex))).collect::<Result<_, ModelError>>()?;
        for (p, ex) in all {
            self.add(&p, &ex.native_targets);
        }
        Ok(())
    }

    /// Adds one take: frame-major probabilities and a class (or a negative value: unscored) per frame.
    pub fn add(&mut self, probabilities: &[f32], targets: &[i32]) {
        let c = self.classes.max(1);
        for (p, &t) in probabilities.chunks_exact(c).zip(targets) {
            if let Ok(t) = usize::try_from(t) {
                if t < c {
                    self.probabilities.extend_from_slice(p);
                    self.targets.push(t);
                }
            }
        }
    }

    /// Frames held.
    pub fn len(&self) -> usize {
        self.targets.len()
    }

    /// True without frames.
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }

    fn frames(&self) -> impl Iterator<Item = (&[f32], usize)> {
        self.probabilities.chunks_exact(self.classes.max(1)).zip(self.targets.iter().copied())
    }

    /// Mean negative log-likelihood at temperature `t`.
    fn nll(&self, t: f64) -> f64 {
        let mut sum = 0.0;
        for (p, target) in self.frames() {
            let logs: Vec<f64> = p.iter().map(|&v| f64::from(v.max(1e-12)).ln() / t).collect();
            let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let z: f64 = logs.iter().map(|l| (l - max).exp()).sum::<f64>().ln() + max;
            sum += z - logs[target];
        }
        sum / self.len().max(1) as f64
    }

    /// ECE, %, of the arg-max's probability at temperature `t` (15 bins).
    pub fn ece(&self, t: f64) -> f64 {
        let mut buf = Vec::new();
        let frames: Vec<(f32, bool)> = self
            .frames()
            .map(|(p, target)| {
                buf.clear();
                buf.extend_from_slice(p);
                apply(&mut buf, self.classes, t);
                let best = (0..buf.len()).fold(0, |b, k| if buf[k] > buf[b] { k } else { b });
                (buf[best], best == target)
            })
            .collect();
        expected_calibration_error(&frames, 15)
    }

    /// The temperature of least held-out NLL in [0.05, 20] (golden-section search on log T);
    /// `None` without frames.
    pub fn fit(&self) -> Option<Calibration> {
        if self.is_empty() {
            return None;
        }
        let (mut lo, mut hi) = (0.05f64.ln(), 20f64.ln());
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let (mut a, mut b) = (hi - g * (hi - lo), lo + g * (hi - lo));
        let (mut fa, mut fb) = (self.nll(a.exp()), self.nll(b.exp()));
        for _ in 0..60 {
            if fa < fb {
                hi = b;
                (b, fb) = (a, fa);
                a = hi - g * (hi - lo);
                fa = self.nll(a.exp());
            } else {
                lo = a;
                (a, fa) = (b, fb);
                b = lo + g * (hi - lo);
                fb = self.nll(b.exp());
            }
        }
        let temperature = ((lo + hi) / 2.0).exp();
        Some(Calibration { temperature, ece_before: self.ece(1.0), ece_after: self.ece(temperature), frames: self.len() })
    }
}

/// Frame-major probabilities `[frames][classes]` at temperature `t`, in place: each frame's
/// `p_k^(1/t)`, renormalized. `t = 1` leaves them as they are.
pub fn apply(probabilities: &mut [f32], classes: usize, t: f64) {
    if t == 1.0 || classes == 0 || !(t.is_finite() && t > 0.0) {
        return;
    }
    for frame in probabilities.chunks_exact_mut(classes) {
        let logs: Vec<f64> = frame.iter().map(|&v| f64::from(v.max(1e-30)).ln() / t).collect();
        let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let z: f64 = logs.iter().map(|l| (l - max).exp()).sum();
        for (v, l) in frame.iter_mut().zip(&logs) {
            *v = ((l - max).exp() / z) as f32;
        }
    }
}

/// Expected calibration error, %: the frame-weighted mean gap between confidence and accuracy
/// over `bins` equal-width confidence bins.
pub fn expected_calibration_error(frames: &[(f32, bool)], bins: usize) -> f64 {
    let bins = bins.max(1);
    let mut sum = vec![(0.0f64, 0.0f64, 0usize); bins];
    for &(p, right) in frames {
        let b = ((f64::from(p) * bins as f64) as usize).min(bins - 1);
        sum[b].0 += f64::from(p);
        sum[b].1 += f64::from(u8::from(right));
        sum[b].2 += 1;
    }
    let n = frames.len().max(1) as f64;
    100.0 * sum.iter().filter(|s| s.2 > 0).map(|s| (s.0 - s.1).abs() / n).sum::<f64>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_error_is_the_gap_between_confidence_and_accuracy() {
        // 0.9 confident and right 90 % of the time: calibrated.
        let calibrated: Vec<(f32, bool)> = (0..100).map(|i| (0.9, i % 10 != 0)).collect();
        assert!(expected_calibration_error(&calibrated, 15) < 1e-4);
        // 0.9 confident and right half the time: 40 points over-confident.
        let over: Vec<(f32, bool)> = (0..100).map(|i| (0.9, i % 2 == 0)).collect();
        assert!((expected_calibration_error(&over, 15) - 40.0).abs() < 1e-4);
        assert_eq!(expected_calibration_error(&[], 15), 0.0);
    }

    #[test]
    fn an_over_confident_model_gets_a_temperature_above_one_that_cuts_its_error() {
        // Three classes; the model says 0.96 for its pick and is right 70 % of the time.
        let mut h = HeldOutFrames::new(3);
        for i in 0..1000 {
            let target = if i % 10 < 7 { 0 } else { 1 };
            h.add(&[0.96, 0.02, 0.02], &[target]);
        }
        h.add(&[0.2, 0.3, 0.5], &[-1]); // unscored: not counted
        assert_eq!(h.len(), 1000);
        let c = h.fit().unwrap();
        assert!(c.temperature > 1.5, "{c:?}");
        assert!(c.ece_before > 20.0 && c.ece_after < 3.0, "{c:?}");
        // At the fitted temperature the pick's probability is about its accuracy.
        let mut p = [0.96f32, 0.02, 0.02];
        apply(&mut p, 3, c.temperature);
        assert!((p[0] - 0.7).abs() < 0.03 && (p.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{p:?}");
        assert!(HeldOutFrames::new(3).fit().is_none());
    }

    #[test]
    fn temperature_keeps_the_arg_max_and_one_changes_nothing() {
        let mut p = [0.1f32, 0.6, 0.3, 0.5, 0.25, 0.25];
        let orig = p;
        apply(&mut p, 3, 1.0);
        assert_eq!(p, orig);
        apply(&mut p, 3, 2.5);
        assert!(p[1] > p[2] && p[2] > p[0] && p[3] > p[4]);
        assert!(p[1] < 0.6, "softer");
    }
}
