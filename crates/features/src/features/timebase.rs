//! One time base for a model: takes resampled in time to the model's frame rate, and per-frame
//! results mapped back onto the take's own frames.
//!
//! A temporal network counts its receptive field in frames, so the same step spans 3× as many
//! columns at 90 fps as at 30. Resampling every take to one rate before the network makes a
//! model see one time scale, whatever the archive was captured at. What is resampled are the
//! canonical local positions (linear in time), not image bytes: the image is then made from them
//! exactly as the feature stage makes it at any rate ([`super::motion_image`]).
//!
//! Frame `k` of the resampled take sits at native frame `u = k · step` (`step = native fps /
//! model fps`, times the speed factor of an augmentation). The resampled take ends at the last
//! `u ≤ n − 1` (give or take a thousandth of a frame, clamped), so it never extrapolates. The way back reads resampled results at `u = i / step`
//! for every native frame `i`, linearly, clamped at the ends, so every native frame gets a value
//! and probabilities still sum to one.

use super::canonical::{CanonicalJoint, CANONICAL_COUNT};
use super::image::{CanonicalPositions, LocalFrame};

/// The largest ratio of model rate to take rate that is resampled (a 2 fps take at 30 fps is
/// 15×): beyond it the resampled take would be mostly invented frames, and its size is bounded
/// before anything is allocated.
pub const MAX_UPSAMPLING: f64 = 16.0;

/// Two rates closer than this (relative) count as equal: 120.0005 fps is a 120 fps take.
pub const SAME_RATE: f64 = 1e-3;

/// A take's frames on a model's time base.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeBase {
    /// Frames of the take.
    pub native_frames: usize,
    /// Native frames per resampled frame.
    pub step: f64,
    /// Frames after resampling.
    pub frames: usize,
}

impl TimeBase {
    /// The time base taking a take of `frames` frames at `native_fps` to `model_fps`; `Err` says
    /// why a rate cannot be used (not positive, or more than [`MAX_UPSAMPLING`]× up).
    pub fn between(frames: usize, native_fps: f64, model_fps: f64) -> Result<TimeBase, String> {
        if !(native_fps.is_finite() && native_fps > 0.0) {
            return Err(format!("the take's frame rate {native_fps} is not a positive number"));
        }
        if !(model_fps.is_finite() && model_fps > 0.0) {
            return Err(format!("the model's frame rate {model_fps} is not a positive number"));
        }
        if ((native_fps - model_fps) / model_fps).abs() < SAME_RATE {
            return TimeBase::with_step(frames, 1.0);
        }
        TimeBase::with_step(frames, native_fps / model_fps)
    }

    /// The time base that reads every `step`-th native frame (fractional: interpolated).
    pub fn with_step(frames: usize, step: f64) -> Result<TimeBase, String> {
        if !(step.is_finite() && step >= 1.0 / MAX_UPSAMPLING) {
            return Err(format!("resampling by {step} native frames per frame is more than {MAX_UPSAMPLING}× up"));
        }
        let out = if frames == 0 { 0 } else { ((frames - 1) as f64 / step + 1e-3).floor() as usize + 1 };
        Ok(TimeBase { native_frames: frames, step, frames: out })
    }

    /// True when resampling changes nothing (same rate).
    pub fn is_identity(&self) -> bool {
        self.step == 1.0
    }

    /// Where resampled frame `k` reads the take: native frames `i`, `i + 1` and the weight of
    /// `i + 1`.
    fn read_native(&self, k: usize) -> (usize, usize, f32) {
        interpolation(k as f64 * self.step, self.native_frames)
    }

    /// The nearest native frame to resampled frame `k`.
    pub fn nearest_native(&self, k: usize) -> usize {
        ((k as f64 * self.step).round() as usize).min(self.native_frames.saturating_sub(1))
    }

    /// The positions resampled (linear in time, per joint and axis).
    pub fn resample_positions(&self, positions: &CanonicalPositions) -> CanonicalPositions {
        const ROW: usize = CANONICAL_COUNT * 3;
        let frames = if positions.frames == 0 { 0 } else { self.frames };
        let mut xyz = Vec::with_capacity(frames * ROW);
        for k in 0..frames {
            let (i, j, w) = self.read_native(k);
            let (a, b) = (positions.frame_values(i), positions.frame_values(j));
            if a.len() != ROW || b.len() != ROW {
                break;
            }
            xyz.extend(a.iter().zip(b).map(|(&a, &b)| if w == 0.0 { a } else { a + (b - a) * w }));
        }
        CanonicalPositions { frames: xyz.len() / ROW, xyz, frame: positions.frame, leg_length: positions.leg_length }
    }

    /// Per-frame values (e.g. classes) taken over from the nearest native frame.
    pub fn nearest<T: Copy>(&self, native: &[T]) -> Vec<T> {
        if native.is_empty() {
            return Vec::new();
        }
        (0..self.frames).map(|k| native[self.nearest_native(k).min(native.len() - 1)]).collect()
    }

    /// Per-frame probabilities `[frames][classes]` on the resampled frames, read back onto every
    /// native frame (linear, clamped at both ends): `[native_frames][classes]`.
    pub fn to_native(&self, resampled: &[f32], classes: usize) -> Vec<f32> {
        if self.is_identity() || classes == 0 {
            return resampled.to_vec();
        }
        let m = resampled.len() / classes;
        let mut out = Vec::with_capacity(self.native_frames * classes);
        if m == 0 {
            return out;
        }
        for i in 0..self.native_frames {
            let (a, b, w) = interpolation(i as f64 / self.step, m);
            let (pa, pb) = (&resampled[a * classes..(a + 1) * classes], &resampled[b * classes..(b + 1) * classes]);
            out.extend(pa.iter().zip(pb).map(|(&x, &y)| x + (y - x) * w));
        }
        out
    }
}

/// Frames `i`, `i + 1` around position `u` of `n` frames and the weight of `i + 1`, clamped.
fn interpolation(u: f64, n: usize) -> (usize, usize, f32) {
    let last = n.saturating_sub(1);
    if !(u > 0.0) {
        return (0, 0, 0.0);
    }
    let i = (u.floor() as usize).min(last);
    let j = (i + 1).min(last);
    let w = if i == j { 0.0 } else { (u - i as f64) as f32 };
    (i, j, w)
}

/// True for the local frames that have a lateral axis to mirror ([`mirrored`]).
pub fn mirrorable(frame: LocalFrame) -> bool {
    matches!(frame, LocalFrame::Body | LocalFrame::Heading)
}

/// The take as its mirror image: left and right joints swapped and the lateral axis negated.
/// Only the `body` and `heading` frames have a lateral axis (x = the body's left); in the `root`
/// frame the axes are the rig's own, so there is no mirror (`None`).
pub fn mirrored(positions: &CanonicalPositions) -> Option<CanonicalPositions> {
    if !mirrorable(positions.frame) {
        return None;
    }
    let mut xyz = vec![0f32; positions.xyz.len()];
    for (src, dst) in positions.xyz.chunks_exact(CANONICAL_COUNT * 3).zip(xyz.chunks_exact_mut(CANONICAL_COUNT * 3)) {
        for joint in CanonicalJoint::ALL {
            let (s, d) = (joint.index() * 3, joint.mirror().index() * 3);
            dst[d] = -src[s];
            dst[d + 1] = src[s + 1];
            dst[d + 2] = src[s + 2];
        }
    }
    Some(CanonicalPositions { xyz, ..positions.clone() })
}

/// The take played backwards: the frames in reverse order.
pub fn reversed(positions: &CanonicalPositions) -> CanonicalPositions {
    let xyz = positions.xyz.chunks_exact(CANONICAL_COUNT * 3).rev().flatten().copied().collect();
    CanonicalPositions { xyz, ..positions.clone() }
}

/// The joints below the hips, held still by [`legs_held`].
pub const LEG_JOINTS: [CanonicalJoint; 6] =
    [CanonicalJoint::LeftKnee, CanonicalJoint::RightKnee, CanonicalJoint::LeftAnkle, CanonicalJoint::RightAnkle, CanonicalJoint::LeftFoot, CanonicalJoint::RightFoot];

/// The take with its legs standing still: each joint of [`LEG_JOINTS`] at its mean position over
/// the take in every frame, the upper body as it was. In a walk the means put both feet under
/// the hips, a standing pose; the arms still swing and the trunk still sways, which is what a
/// network must learn not to read as steps.
pub fn legs_held(positions: &CanonicalPositions) -> CanonicalPositions {
    let mut xyz = positions.xyz.clone();
    if positions.frames == 0 {
        return CanonicalPositions { xyz, ..positions.clone() };
    }
    for joint in LEG_JOINTS {
        let at = joint.index() * 3;
        let mut sum = [0f64; 3];
        for frame in positions.xyz.chunks_exact(CANONICAL_COUNT * 3) {
            for (s, v) in sum.iter_mut().zip(&frame[at..at + 3]) {
                *s += f64::from(*v);
            }
        }
        let mean = sum.map(|s| (s / positions.frames as f64) as f32);
        for frame in xyz.chunks_exact_mut(CANONICAL_COUNT * 3) {
            frame[at..at + 3].copy_from_slice(&mean);
        }
    }
    CanonicalPositions { xyz, ..positions.clone() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(frames: usize) -> CanonicalPositions {
        let xyz = (0..frames * CANONICAL_COUNT * 3).map(|v| (v / (CANONICAL_COUNT * 3)) as f32).collect();
        CanonicalPositions { frames, xyz, frame: LocalFrame::Body, leg_length: 1.0 }
    }

    #[test]
    fn a_120_fps_take_at_30_keeps_every_fourth_frame_and_maps_back_onto_every_frame() {
        let tb = TimeBase::between(9, 120.0005, 30.0).unwrap();
        assert_eq!((tb.frames, tb.is_identity()), (3, false));
        let p = tb.resample_positions(&ramp(9));
        assert_eq!(p.frames, 3);
        assert_eq!(p.xyz[0], 0.0);
        // Exact positions: frame k reads native k · 4.00002.
        assert!((p.xyz[57] - 4.0).abs() < 1e-3 && (p.xyz[114] - 8.0).abs() < 1e-3, "{:?}", [p.xyz[57], p.xyz[114]]);
        // Back: 9 native frames, probabilities linear between the 3 resampled ones, sums kept.
        let probs = [1.0, 0.0, 0.0, 1.0, 0.5, 0.5];
        let back = TimeBase::between(9, 120.0, 30.0).unwrap().to_native(&probs[..6], 2);
        assert_eq!(back.len(), 18);
        assert_eq!(&back[..2], &[1.0, 0.0]);
        assert_eq!(&back[4..6], &[0.5, 0.5], "native frame 2 is halfway between resampled 0 and 1");
        assert_eq!(&back[8..10], &[0.0, 1.0]);
        assert_eq!(&back[16..18], &[0.5, 0.5]);
        assert!(back.chunks(2).all(|c| (c[0] + c[1] - 1.0).abs() < 1e-6));
    }

    #[test]
    fn same_rates_change_nothing_and_absurd_ones_are_refused() {
        let tb = TimeBase::between(5, 30.0, 30.0).unwrap();
        assert!(tb.is_identity());
        assert_eq!(tb.resample_positions(&ramp(5)), ramp(5));
        assert_eq!(tb.nearest(&[1, 2, 3, 4, 5]), [1, 2, 3, 4, 5]);
        assert!(TimeBase::between(5, 1.0, 30.0).unwrap_err().contains("16"));
        assert!(TimeBase::between(5, 0.0, 30.0).is_err() && TimeBase::between(5, f64::NAN, 30.0).is_err());
        assert_eq!(TimeBase::between(0, 60.0, 30.0).unwrap().frames, 0);
        assert_eq!(TimeBase::between(1, 60.0, 30.0).unwrap().frames, 1);
    }

    #[test]
    fn upsampling_interpolates_and_nearest_classes_follow_time() {
        let tb = TimeBase::between(3, 15.0, 30.0).unwrap();
        assert_eq!(tb.frames, 5);
        let p = tb.resample_positions(&ramp(3));
        let firsts: Vec<f32> = (0..5).map(|k| p.xyz[k * 57]).collect();
        assert_eq!(firsts, [0.0, 0.5, 1.0, 1.5, 2.0]);
        assert_eq!(TimeBase::between(8, 60.0, 30.0).unwrap().nearest(&[0, 0, 1, 1, 2, 2, 3, 3]), [0, 1, 2, 3]);
    }

    #[test]
    fn the_mirror_swaps_sides_and_negates_only_x() {
        let mut p = ramp(1);
        for (v, x) in p.xyz.iter_mut().enumerate() {
            *x = v as f32;
        }
        let m = mirrored(&p).unwrap();
        let (l, r) = (CanonicalJoint::LeftFoot.index() * 3, CanonicalJoint::RightFoot.index() * 3);
        assert_eq!(&m.xyz[l..l + 3], &[-p.xyz[r], p.xyz[r + 1], p.xyz[r + 2]]);
        assert_eq!(&m.xyz[r..r + 3], &[-p.xyz[l], p.xyz[l + 1], p.xyz[l + 2]]);
        assert_eq!(&m.xyz[3..6], &[-3.0, 4.0, 5.0], "the trunk stays, x negated");
        assert_eq!(mirrored(&m).unwrap(), p, "twice is the identity");
        assert!(mirrored(&CanonicalPositions { frame: LocalFrame::Root, ..p }).is_none());
    }

    #[test]
    fn reversing_reverses_frames_and_held_legs_stand_at_their_means() {
        let mut p = ramp(4);
        for (v, x) in p.xyz.iter_mut().enumerate() {
            *x = (v * v % 97) as f32;
        }
        let r = reversed(&p);
        let n = CANONICAL_COUNT * 3;
        for f in 0..4 {
            assert_eq!(&r.xyz[f * n..(f + 1) * n], &p.xyz[(3 - f) * n..(4 - f) * n], "frame {f}");
        }
        assert_eq!(reversed(&r), p, "twice is the identity");

        let h = legs_held(&p);
        for joint in CanonicalJoint::ALL {
            let at = joint.index() * 3;
            for axis in 0..3 {
                let values: Vec<f32> = (0..4).map(|f| p.xyz[f * n + at + axis]).collect();
                let held: Vec<f32> = (0..4).map(|f| h.xyz[f * n + at + axis]).collect();
                if LEG_JOINTS.contains(&joint) {
                    let mean = values.iter().sum::<f32>() / 4.0;
                    assert!(held.iter().all(|&v| (v - mean).abs() < 1e-4), "{joint:?} axis {axis}: {held:?}, mean {mean}");
                } else {
                    assert_eq!(held, values, "{joint:?} moves as before");
                }
            }
        }
        assert_eq!(legs_held(&ramp(0)), ramp(0));
    }
}
