//! The network's input on the model's time base, and the augmentations training draws.
//!
//! A take is kept as it was indexed ([`TakeSource`]: canonical local positions at the take's own
//! rate, its scaling, its classes per frame). Every input the network sees is made from it the one
//! way the feature stage makes images: resample the positions in time
//! ([`crate::features::TimeBase`]), optionally mirror them, add noise, then scale and resize
//! ([`crate::features::motion_image`]). At the take's own rate, unaugmented, that gives the
//! lake's image byte for byte.

use serde::{Deserialize, Serialize};

use super::ops::{normal, uniform};
use super::ModelError;
use crate::features::timebase::mirrorable;
use crate::features::{legs_held, mirrored, motion_image, reversed, CanonicalPositions, MotionImage, Resampler, Scaling, TimeBase};
use motionlake_random::SplitMix64;

/// The frame rate new models work at unless told otherwise. The corpus' rates are 30 (Bandai
/// Namco, glTF), 60 and 100 (GAMES-105) and 120 (CMU); 30 keeps the receptive field of 243 frames
/// at 8.1 s, downsamples every take but none, and the protocol in docs/cross-dataset showed it
/// holding across sources.
pub const DEFAULT_FRAME_RATE: f64 = 30.0;

/// Training-time augmentation, drawn per take and epoch from a seeded generator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augmentation {
    /// Mirror half of the takes: left and right joints swapped, the lateral axis negated, left
    /// and right classes swapped (body and heading frames only).
    #[serde(default)]
    pub mirror: bool,
    /// Play half of the takes backwards: frames in reverse order, labelled again by the contact
    /// labeller on the reversed motion where it made the labels ([`TakeSource::reversed_targets`]),
    /// else with begin and end steps swapped, and reach and retrieve
    /// ([`crate::labels::vocab::LabelMap::reverse_classes`]). A step played backwards is the same
    /// foot stepping backwards, which is what walking backwards looks like.
    #[serde(default)]
    pub reverse: bool,
    /// Hold the legs of a quarter of the takes still ([`crate::features::legs_held`]) while the
    /// upper body moves on, their step and turn frames relabelled `none`
    /// ([`crate::labels::vocab::LabelMap::still_classes`]): gestures, bows and punches are then
    /// seen with standing legs, not only with steps.
    #[serde(default)]
    pub still: bool,
    /// Speed factors drawn log-uniformly from `[lo, hi]` (1.25 = played 1.25× faster); `[1, 1]`
    /// is off.
    #[serde(default = "no_speed")]
    pub speed: [f64; 2],
    /// Standard deviation of Gaussian noise added to every position, in leg lengths (0 = off).
    #[serde(default)]
    pub noise: f64,
}

fn no_speed() -> [f64; 2] {
    [1.0, 1.0]
}

impl Default for Augmentation {
    /// Off.
    fn default() -> Self {
        Augmentation { mirror: false, reverse: false, still: false, speed: no_speed(), noise: 0.0 }
    }
}

impl Augmentation {
    /// The recipe `train` uses by default: mirroring and 0.8–1.25× speed, no noise
    /// (docs/cross-dataset has the ablation).
    pub fn recipe() -> Augmentation {
        Augmentation { mirror: true, reverse: false, still: false, speed: [0.8, 1.25], noise: 0.0 }
    }

    /// True when nothing is augmented.
    pub fn is_off(&self) -> bool {
        !self.mirror && !self.reverse && !self.still && self.speed == [1.0, 1.0] && self.noise == 0.0
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), ModelError> {
        let [lo, hi] = self.speed;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi && hi <= 4.0) {
            return Err(ModelError::new(format!("speed factors must satisfy 0 < lo ≤ hi ≤ 4, not {lo}..{hi}")));
        }
        if !(self.noise.is_finite() && (0.0..=0.5).contains(&self.noise)) {
            return Err(ModelError::new(format!("noise must be 0 to 0.5 leg lengths, not {}", self.noise)));
        }
        Ok(())
    }

    /// Short words for people: `mirror, speed 0.8-1.25, noise 0.01` or `none`.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if self.mirror {
            parts.push("mirror".to_string());
        }
        if self.reverse {
            parts.push("reverse".to_string());
        }
        if self.still {
            parts.push("still legs".to_string());
        }
        if self.speed != [1.0, 1.0] {
            parts.push(format!("speed {}-{}", self.speed[0], self.speed[1]));
        }
        if self.noise > 0.0 {
            parts.push(format!("noise {}", self.noise));
        }
        if parts.is_empty() {
            "none".into()
        } else {
            parts.join(", ")
        }
    }
}

/// One augmentation drawn for one take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// Mirror it.
    pub mirror: bool,
    /// Play it backwards.
    pub reverse: bool,
    /// Hold its legs still.
    pub still: bool,
    /// Speed factor.
    pub speed: f64,
    /// Noise σ in leg lengths.
    pub noise: f64,
}

impl Draw {
    /// No augmentation.
    pub const NONE: Draw = Draw { mirror: false, reverse: false, still: false, speed: 1.0, noise: 0.0 };

    /// Draws from `a` with `rng`.
    pub fn from(a: &Augmentation, rng: &mut SplitMix64) -> Draw {
        let mirror = a.mirror && rng.next_u64() & 1 == 1;
        let [lo, hi] = a.speed;
        let speed = if lo == hi { lo } else { (lo.ln() + uniform(rng) * (hi.ln() - lo.ln())).exp() };
        // Drawn last, and only when on, so that recipes without them draw what they always drew.
        let reverse = a.reverse && rng.next_u64() & 1 == 1;
        let still = a.still && rng.next_u64() & 3 == 0;
        Draw { mirror, reverse, still, speed, noise: a.noise }
    }
}

/// A take as indexed: what every input of it is made from.
#[derive(Debug, Clone, PartialEq)]
pub struct TakeSource {
    /// Canonical local positions at the take's own rate.
    pub positions: CanonicalPositions,
    /// The take's frame rate.
    pub fps: f64,
    /// How its image is scaled (per take, or the dataset's ranges).
    pub scaling: Scaling,
    /// Class per native frame, or [`super::ops::IGNORE_TARGET`].
    pub targets: Vec<i32>,
    /// Class per native frame of the take played backwards, where the labeller that made
    /// `targets` labelled the reversed motion (frame `f` here is the reversed take's frame
    /// `frames − 1 − f`); `None`: a reversed take's classes are `targets` reversed, through
    /// `reverse_classes`.
    pub reversed_targets: Option<Vec<i32>>,
    /// The class of each class in a mirror image ([`crate::labels::vocab::LabelMap::mirror_classes`]).
    pub mirror_classes: Vec<usize>,
    /// The class of each class played backwards ([`crate::labels::vocab::LabelMap::reverse_classes`]).
    pub reverse_classes: Vec<usize>,
    /// The class of each class with the legs held ([`crate::labels::vocab::LabelMap::still_classes`]).
    pub still_classes: Vec<usize>,
}

/// The time base of a take at `fps` for a model at `model_fps` (`None`: the take's own rate).
pub fn time_base(frames: usize, fps: f64, model_fps: Option<f64>) -> Result<TimeBase, ModelError> {
    match model_fps {
        Some(rate) => TimeBase::between(frames, fps, rate).map_err(ModelError::new),
        None => TimeBase::with_step(frames, 1.0).map_err(ModelError::new),
    }
}

/// The motion image of `positions` on `time`, drawn with `draw` (noise from `rng`).
pub fn image_on(positions: &CanonicalPositions, scaling: &Scaling, time: &TimeBase, draw: Draw, rng: &mut SplitMix64, resampler: &Resampler) -> Result<MotionImage, ModelError> {
    let mut p = time.resample_positions(positions);
    if draw.reverse {
        p = reversed(&p);
    }
    if draw.still {
        p = legs_held(&p);
    }
    if draw.mirror {
        if let Some(m) = mirrored(&p) {
            p = m;
        }
    }
    if draw.noise > 0.0 {
        let sigma = draw.noise * f64::from(if p.leg_length > 0.0 { p.leg_length } else { 1.0 });
        for v in &mut p.xyz {
            *v += (sigma * normal(rng)) as f32;
        }
    }
    motion_image(&p, scaling, resampler).map(|(image, _)| image).map_err(|e| ModelError::new(e.to_string()))
}

impl TakeSource {
    /// The take's image and classes on time base `base` (from [`time_base`]), augmented by
    /// `draw`: `(image, targets, time base)`. A mirror draw is ignored where the frame has no
    /// lateral axis.
    pub fn input(&self, base: &TimeBase, draw: Draw, rng: &mut SplitMix64, resampler: &Resampler) -> Result<(MotionImage, Vec<i32>, TimeBase), ModelError> {
        let time = if draw.speed == 1.0 { *base } else { TimeBase::with_step(self.positions.frames, base.step * draw.speed).map_err(ModelError::new)? };
        let mirror = draw.mirror && mirrorable(self.positions.frame);
        let image = image_on(&self.positions, &self.scaling, &time, Draw { mirror, ..draw }, rng, resampler)?;
        let labelled_backwards = self.reversed_targets.as_ref().filter(|_| draw.reverse);
        let mut targets = time.nearest(labelled_backwards.unwrap_or(&self.targets));
        if mirror {
            relabel(&mut targets, &self.mirror_classes);
        }
        if draw.reverse {
            targets.reverse();
            if labelled_backwards.is_none() {
                relabel(&mut targets, &self.reverse_classes);
            }
        }
        if draw.still {
            relabel(&mut targets, &self.still_classes);
        }
        Ok((image, targets, time))
    }
}

/// Each target that is a class replaced by its class under `classes`; ignored frames stay.
fn relabel(targets: &mut [i32], classes: &[usize]) {
    for t in targets {
        if let Some(&c) = usize::try_from(*t).ok().and_then(|c| classes.get(c)) {
            *t = c as i32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_and_stay_in_range() {
        let a = Augmentation::recipe();
        let draws = |seed| {
            let mut rng = SplitMix64::new(seed);
            (0..200).map(|_| Draw::from(&a, &mut rng)).collect::<Vec<_>>()
        };
        assert_eq!(draws(7), draws(7));
        let d = draws(7);
        assert!(d.iter().all(|d| (0.8..=1.25).contains(&d.speed)));
        let mirrored = d.iter().filter(|d| d.mirror).count();
        assert!((70..130).contains(&mirrored), "{mirrored} of 200 mirrored");
        assert!(d.iter().all(|x| !Draw::from(&Augmentation::default(), &mut SplitMix64::new(1)).mirror && x.noise == 0.0));
        assert!(Augmentation { speed: [1.3, 1.2], ..a }.validate().is_err());
        assert!(Augmentation { noise: -1.0, ..a }.validate().is_err());
        assert_eq!(Augmentation::default().describe(), "none");
        assert_eq!(a.describe(), "mirror, speed 0.8-1.25");

        // Reversal and held legs come on top: the other parts draw as before.
        let more = Augmentation { reverse: true, still: true, ..a };
        let mut rng = SplitMix64::new(7);
        let e: Vec<Draw> = (0..1).map(|_| Draw::from(&more, &mut rng)).collect();
        assert_eq!((e[0].mirror, e[0].speed), (d[0].mirror, d[0].speed));
        let mut rng = SplitMix64::new(11);
        let e: Vec<Draw> = (0..400).map(|_| Draw::from(&more, &mut rng)).collect();
        let reversed = e.iter().filter(|d| d.reverse).count();
        let still = e.iter().filter(|d| d.still).count();
        assert!((150..250).contains(&reversed), "{reversed} of 400 reversed");
        assert!((60..140).contains(&still), "{still} of 400 with held legs");
        assert!(!more.is_off());
        assert_eq!(more.describe(), "mirror, reverse, still legs, speed 0.8-1.25");
    }

    #[test]
    fn gaussian_noise_has_unit_variance() {
        let mut rng = SplitMix64::new(3);
        let v: Vec<f64> = (0..20_000).map(|_| normal(&mut rng)).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }
}
