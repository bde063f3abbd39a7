//! Structured decoding: the most probable labelling of a take that a person could have written.
//!
//! The arg-max of each frame can flicker: a two-frame `turn` inside a step, a left step followed
//! by another left step. [`Grammar::decode`] finds, by Viterbi, the class sequence of highest
//! summed log-probability under two rules:
//!
//! - **Minimum duration:** a segment lasts at least `min_frames` of its class (the first and the
//!   last segment of a take may be cut by the take's ends, so they are exempt).
//! - **The step grammar**, read from the class names: steps alternate (a step whose name says
//!   `left` is never directly followed by another `left` step, nor `right` by `right`), a
//!   `begin_*` step follows `none`, and an `end_*` step precedes `none`. Maps without such
//!   classes get only the duration rule.
//!
//! Each class is a chain of `min_frames` states (frames spent so far, the last one looping), so a
//! take of T frames costs O(T · (S + C²)) for S chain states and C classes.

use serde::{Deserialize, Serialize};

/// How per-frame probabilities become segments (`Viterbi` is [`Grammar::decode`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Decoder {
    /// Maximal runs of each frame's most probable class.
    #[default]
    Argmax,
    /// The most probable path under minimum durations and the step grammar.
    Viterbi,
}

impl Decoder {
    /// Its name.
    pub fn as_str(self) -> &'static str {
        match self {
            Decoder::Argmax => "argmax",
            Decoder::Viterbi => "viterbi",
        }
    }
}

/// The decoder `segment` uses unless told otherwise (the library's [`Decoder::default`] is
/// [`Decoder::Argmax`], the plain runs): docs/cross-dataset measured Viterbi against arg-max.
pub const DEFAULT_DECODER: Decoder = Decoder::Viterbi;

/// The default minimum duration of every primitive, in seconds: the shortest steps of a run
/// (about 0.25 s) keep well above it, a flicker of a frame or two does not reach it.
pub const DEFAULT_MIN_SECONDS: f64 = 0.1;

/// Learned minimum durations ([`learned_min_seconds`]): this fraction of a class's short
/// segments (its [`LEARNED_PERCENTILE`]th percentile duration) in the training labels.
pub const LEARNED_FRACTION: f64 = 0.5;

/// See [`LEARNED_FRACTION`].
pub const LEARNED_PERCENTILE: f64 = 10.0;

/// A learned minimum never exceeds this many seconds, however long a class's segments are.
pub const MAX_LEARNED_SECONDS: f64 = 1.0;

/// Fewer complete segments of a class than this, and its minimum stays [`DEFAULT_MIN_SECONDS`].
pub const MIN_LEARNING_SEGMENTS: usize = 5;

/// Chain states per class are capped here, bounding memory whatever the rate: a take costs
/// 2 bytes per frame and state (a 65,536-frame take at 120 fps, 10 classes: 16 MB).
const MAX_CHAIN: usize = 64;

/// Which class may follow which, and how long each lasts at least.
#[derive(Debug, Clone, PartialEq)]
pub struct Grammar {
    classes: usize,
    min_frames: Vec<usize>,
    /// `allowed[from * classes + to]`, for `from != to`.
    allowed: Vec<bool>,
}

#[derive(Clone, Copy, PartialEq)]
enum Side {
    Left,
    Right,
}

fn side(name: &str) -> Option<Side> {
    name.split('_').find_map(|w| match w {
        "left" => Some(Side::Left),
        "right" => Some(Side::Right),
        _ => None,
    })
}

fn is_step(name: &str) -> bool {
    name.ends_with("step") && side(name).is_some()
}

/// The durations, in seconds, of every complete segment of each class in per-frame `targets`
/// (class indices, negative = unlabelled) at `fps`: runs cut by a take's ends or by unlabelled
/// frames are left out, since their length is not the segment's.
pub fn class_durations<'a>(targets: impl IntoIterator<Item = &'a [i32]>, classes: usize, fps: f64) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new(); classes];
    for t in targets {
        let mut start = 0;
        while start < t.len() {
            let mut end = start + 1;
            while end < t.len() && t[end] == t[start] {
                end += 1;
            }
            let cut = start == 0 || end == t.len() || t[start - 1] < 0 || t[end] < 0;
            if let (false, Ok(k)) = (cut, usize::try_from(t[start])) {
                if let Some(d) = out.get_mut(k) {
                    d.push((end - start) as f64 / fps);
                }
            }
            start = end;
        }
    }
    out
}

/// Per-class minimum durations from the training labels' [`class_durations`]: half a class's
/// 10th-percentile duration, between [`DEFAULT_MIN_SECONDS`] and [`MAX_LEARNED_SECONDS`], so
/// that a decoded segment is never much shorter than the short ones a labeller writes; a class
/// with fewer than [`MIN_LEARNING_SEGMENTS`] complete segments keeps the default.
pub fn learned_min_seconds(durations: &[Vec<f64>]) -> Vec<f64> {
    durations
        .iter()
        .map(|d| {
            let mut d: Vec<f64> = d.iter().copied().filter(|x| x.is_finite() && *x > 0.0).collect();
            if d.len() < MIN_LEARNING_SEGMENTS {
                return DEFAULT_MIN_SECONDS;
            }
            d.sort_by(f64::total_cmp);
            let i = ((LEARNED_PERCENTILE / 100.0) * (d.len() - 1) as f64).round() as usize;
            (LEARNED_FRACTION * d[i.min(d.len() - 1)]).clamp(DEFAULT_MIN_SECONDS, MAX_LEARNED_SECONDS)
        })
        .collect()
}

impl Grammar {
    /// The step grammar over `names` (a label map's classes, in order), every class lasting at
    /// least `min_seconds` at `fps` (at least one frame).
    pub fn steps(names: &[String], min_seconds: f64, fps: f64) -> Grammar {
        Grammar::steps_with(names, &vec![min_seconds; names.len()], fps)
    }

    /// [`Grammar::steps`] with a minimum per class (`min_seconds[k]` for `names[k]`; a class
    /// without one gets [`DEFAULT_MIN_SECONDS`]).
    pub fn steps_with(names: &[String], min_seconds: &[f64], fps: f64) -> Grammar {
        let c = names.len();
        // Back-pointers are u16: every class's chain fits in 65,535 states together.
        let cap = MAX_CHAIN.min(usize::from(u16::MAX) / c.max(1)).max(1);
        let min_frames: Vec<usize> = (0..c)
            .map(|k| {
                let frames = (min_seconds.get(k).copied().unwrap_or(DEFAULT_MIN_SECONDS) * fps).round();
                if frames.is_finite() && frames >= 1.0 { (frames as usize).min(cap) } else { 1 }
            })
            .collect();
        let none = names.iter().position(|n| n == "none");
        let mut allowed = vec![true; c * c];
        for (a, from) in names.iter().enumerate() {
            for (b, to) in names.iter().enumerate() {
                let ok = if a == b {
                    false
                } else if is_step(from) && is_step(to) && side(from) == side(to) {
                    false
                } else if to.starts_with("begin_") && is_step(to) && none.is_some() {
                    Some(a) == none
                } else if from.starts_with("end_") && is_step(from) && none.is_some() {
                    Some(b) == none
                } else {
                    true
                };
                allowed[a * c + b] = ok;
            }
        }
        Grammar { classes: c, min_frames, allowed }
    }

    /// The minimum frames of each class.
    pub fn min_frames(&self) -> &[usize] {
        &self.min_frames
    }

    /// Whether class `to` may directly follow class `from`.
    pub fn allows(&self, from: usize, to: usize) -> bool {
        from != to && self.allowed.get(from * self.classes + to).copied().unwrap_or(false)
    }

    /// The class of every frame of frame-major `probabilities` (`[frames][classes]`) under the
    /// grammar. Empty input gives an empty path; a take too short for any full segment is still
    /// labelled, since its first segment is exempt from the minimum.
    pub fn decode(&self, probabilities: &[f32]) -> Vec<usize> {
        let c = self.classes;
        if c == 0 {
            return Vec::new();
        }
        let frames = probabilities.len() / c;
        if frames == 0 {
            return Vec::new();
        }
        // State s of class k at chain position j: offset[k] + j.
        let mut offset = Vec::with_capacity(c + 1);
        let mut total = 0usize;
        for &d in &self.min_frames {
            offset.push(total);
            total += d.max(1);
        }
        offset.push(total);
        let class_of: Vec<usize> = (0..c).flat_map(|k| std::iter::repeat_n(k, offset[k + 1] - offset[k])).collect();
        let emit = |t: usize, k: usize| f64::from(probabilities[t * c + k].max(1e-12)).ln();
        // Any chain position may start a take: its first segment began before frame 0.
        let mut score: Vec<f64> = (0..total).map(|s| emit(0, class_of[s])).collect();
        let mut back: Vec<u16> = vec![u16::MAX; frames * total];
        let mut next = vec![f64::NEG_INFINITY; total];
        let mut enter = vec![(f64::NEG_INFINITY, u16::MAX); c];
        for t in 1..frames {
            // The best way into each class from a finished segment of another.
            enter.fill((f64::NEG_INFINITY, u16::MAX));
            for from in 0..c {
                let last = offset[from + 1] - 1;
                let v = score[last];
                if v == f64::NEG_INFINITY {
                    continue;
                }
                for (to, e) in enter.iter_mut().enumerate() {
                    if self.allows(from, to) && v > e.0 {
                        *e = (v, last as u16);
                    }
                }
            }
            for k in 0..c {
                let (o, d) = (offset[k], offset[k + 1] - offset[k]);
                let e = emit(t, k);
                for j in 0..d {
                    let s = o + j;
                    let (mut best, mut from) = if j == 0 { enter[k] } else { (score[s - 1], (s - 1) as u16) };
                    if j == d - 1 && score[s] > best {
                        (best, from) = (score[s], s as u16); // a finished segment goes on
                    }
                    next[s] = best + e;
                    back[t * total + s] = from;
                }
            }
            std::mem::swap(&mut score, &mut next);
        }
        // Any state may end a take: its last segment goes on after the end.
        let mut s = (0..total).fold(0, |b, s| if score[s] > score[b] { s } else { b });
        let mut path = vec![0usize; frames];
        for t in (0..frames).rev() {
            path[t] = class_of[s];
            if t > 0 {
                let b = back[t * total + s];
                if b == u16::MAX {
                    break;
                }
                s = b as usize;
            }
        }
        path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_durations_are_learned_from_complete_segments() {
        // Take 1: a cut run of 0, then 1 ×2, 0 ×4, 1 ×2, 0 ×6, and a cut run of 1.
        let a = [0, 0, 1, 1, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 1];
        // Take 2: runs next to unlabelled frames are cut too.
        let b = [-1, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1, -1];
        let d = class_durations([&a[..], &b[..]], 3, 10.0);
        assert_eq!(d, vec![vec![0.4, 0.6, 0.3], vec![0.2, 0.2], vec![]]);
        // Too few segments keep the default; enough give half the 10th percentile.
        assert_eq!(learned_min_seconds(&d), vec![DEFAULT_MIN_SECONDS; 3]);
        let steps: Vec<f64> = (0..20).map(|i| 0.4 + 0.02 * i as f64).collect();
        let long = vec![5.0; 10];
        let short = vec![0.05; 10];
        assert_eq!(learned_min_seconds(&[steps, long, short]), vec![0.5 * (0.4 + 0.02 * 2.0), MAX_LEARNED_SECONDS, DEFAULT_MIN_SECONDS]);
        // The grammar takes them per class, in frames at the take's rate.
        let g = Grammar::steps_with(&names(&["none", "left_step", "right_step"]), &[0.1, 0.22, 0.5], 30.0);
        assert_eq!(g.min_frames(), [3, 7, 15]);
    }

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    fn probs(path: &[usize], classes: usize, p: f32) -> Vec<f32> {
        path.iter().flat_map(|&k| (0..classes).map(move |c| if c == k { p } else { (1.0 - p) / (classes - 1) as f32 })).collect()
    }

    #[test]
    fn flicker_shorter_than_the_minimum_is_absorbed() {
        let g = Grammar::steps(&names(&["none", "right_step", "left_step"]), 0.1, 30.0);
        assert_eq!(g.min_frames(), [3, 3, 3]);
        // right ×6, a 1-frame none, right ×6, left ×6
        let arg = [1, 1, 1, 1, 1, 1, 0, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 2];
        let path = g.decode(&probs(&arg, 3, 0.6));
        let mut want = arg;
        want[6] = 1;
        assert_eq!(path, want);
    }

    #[test]
    fn steps_alternate_and_begin_and_end_steps_touch_none() {
        let m10 = names(&["none", "begin_right_step", "begin_left_step", "right_step", "left_step", "end_right_step", "end_left_step", "turn", "reach", "retrieve"]);
        let g = Grammar::steps(&m10, 0.1, 30.0);
        let (none, br, bl, r, l, er, el, turn) = (0, 1, 2, 3, 4, 5, 6, 7);
        assert!(g.allows(r, l) && g.allows(l, r) && g.allows(br, l) && g.allows(r, el));
        assert!(!g.allows(l, l) && !g.allows(l, el) && !g.allows(r, er) && !g.allows(bl, l));
        assert!(g.allows(none, bl) && !g.allows(turn, bl) && !g.allows(r, bl));
        assert!(g.allows(el, none) && !g.allows(el, turn) && !g.allows(el, r));
        assert!(g.allows(l, turn) && g.allows(turn, l));
        // A begin-left step followed by a left step (the left foot twice, the arg-max's mistake)
        // becomes begin-left, right where right is a close second.
        let arg = [none, none, none, bl, bl, bl, l, l, l, r, r, r];
        let mut p = probs(&arg, 10, 0.5);
        for t in 6..9 {
            p[t * 10 + r] = 0.45;
        }
        assert_eq!(g.decode(&p), [none, none, none, bl, bl, bl, r, r, r, r, r, r]);
        // Arg-max stays when it already obeys the grammar.
        let ok = [none, none, none, bl, bl, bl, r, r, r, l, l, l, er, er, er, none, none, none];
        assert_eq!(g.decode(&probs(&ok, 10, 0.7)), ok);
    }

    #[test]
    fn ends_are_exempt_and_degenerate_input_is_safe() {
        let g = Grammar::steps(&names(&["none", "right_step", "left_step"]), 0.5, 30.0);
        assert_eq!(g.min_frames(), [15, 15, 15]);
        // A 2-frame segment at each end survives (cut by the take), inside it would not.
        let arg: Vec<usize> = [2, 2].into_iter().chain(std::iter::repeat_n(1, 20)).chain([0, 0]).collect();
        assert_eq!(g.decode(&probs(&arg, 3, 0.9)), arg);
        assert!(g.decode(&[]).is_empty());
        assert_eq!(g.decode(&[0.2, 0.5, 0.3]), [1]);
        assert_eq!(Grammar::steps(&names(&["a"]), 0.1, f64::NAN).min_frames(), [1]);
        assert_eq!(Grammar::steps(&names(&["a", "b"]), 100.0, 1000.0).min_frames(), [MAX_CHAIN, MAX_CHAIN]);
    }
}
