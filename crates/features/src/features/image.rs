//! Canonical joint positions in a local frame, their scaling to bytes, and motion images.
//!
//! Per frame, every canonical joint's world position comes from forward kinematics (a derived
//! point is its joint's world transform applied to the point's offset). The *root* is the joint
//! mapped to [`CanonicalJoint::Hips`] (for most rigs the skeleton's root; for Bandai Namco's
//! `joint_Root → Hips` it is `Hips`), with world rotation `R` and translation `t` in that frame.
//! Positions are then expressed in a [`LocalFrame`], scaled to 0..=255 per axis ([`Scaling`]),
//! and the 19 rows are resized to `H` rows ([`Resampler`]).

use std::fmt;

use glam::{Affine3A, Mat3A, Vec3, Vec3A};
use serde::{Deserialize, Serialize};

use super::canonical::{CanonicalJoint, CanonicalMapping, CANONICAL_COUNT};
use super::fk;
use super::resize::Resampler;
use crate::motion::{Motion, Skeleton};

/// Default motion-image height, as in the thesis.
pub const DEFAULT_HEIGHT: usize = 224;

const ROW_VALUES: usize = CANONICAL_COUNT * 3;

/// The coordinate frame canonical positions are expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LocalFrame {
    /// The thesis' local coordinates: the root transform zeroed, `p' = Rᵀ (p − t)`, in the root
    /// joint's own axes. Those axes are whatever the rig uses (X along the spine for Bandai Namco),
    /// so images of different rigs are not comparable channel for channel.
    Root,
    /// [`Root`](Self::Root), then one constant rotation per take into body axes:
    /// x = the body's left, y = up the spine, z = forward (`p' = Cᵀ Rᵀ (p − t)`). `C` is built in the
    /// root's frame from the mean thigh-to-thigh vector (the knees' parents, right to left: exact
    /// x) and the mean root-to-upper-spine vector (y, made orthogonal to x). For rigs whose root
    /// axes already are left/up/forward (CMU, GAMES-105) this differs from `Root` only by the
    /// spine's lean. The default: it makes images of different rigs comparable.
    #[default]
    Body,
    /// Heading only: the root's translation in the ground plane and its yaw about the up axis are
    /// removed; height is kept. x = left, y = height along up, z = forward, where forward is the
    /// body's forward axis (as in `Body`) projected on the ground plane. If it points straight up
    /// or down, the previous frame's heading is kept.
    Heading,
    /// No local frame: world coordinates in file units, as forward kinematics gives them. Not an
    /// image input; for stages that need the canonical points in the world (foot contacts),
    /// derived points included, which world joint positions alone cannot give.
    World,
}

impl LocalFrame {
    /// snake_case name for lake columns.
    pub fn as_str(self) -> &'static str {
        match self {
            LocalFrame::Root => "root",
            LocalFrame::Body => "body",
            LocalFrame::Heading => "heading",
            LocalFrame::World => "world",
        }
    }
}

/// How [`canonical_positions`] works.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureOptions {
    /// The frame positions are expressed in.
    pub frame: LocalFrame,
    /// The world up axis (used by [`LocalFrame::Heading`]); Y for every corpus file.
    pub up: Vec3,
}

impl Default for FeatureOptions {
    fn default() -> Self {
        FeatureOptions { frame: LocalFrame::default(), up: Vec3::Y }
    }
}

/// The 19 canonical positions of every frame, in file units.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CanonicalPositions {
    /// Number of frames.
    pub frames: usize,
    /// `xyz[(frame * 19 + joint) * 3 + axis]`, joint in [`CanonicalJoint::ALL`] order.
    pub xyz: Vec<f32>,
    /// The frame the values are expressed in.
    pub frame: LocalFrame,
    /// Mean over frames and both legs of |thigh→knee| + |knee→ankle|, in file units (thigh = the
    /// knee's parent joint); 0 without frames. Dividing by it makes positions unit-free (cm, m and
    /// inches rigs agree) and body-size-free, which is what [`DatasetRanges`] does.
    pub leg_length: f32,
}

impl CanonicalPositions {
    /// One canonical joint's position in one frame.
    pub fn joint(&self, frame: usize, joint: CanonicalJoint) -> Option<[f32; 3]> {
        let i = (frame * CANONICAL_COUNT + joint.index()) * 3;
        self.xyz.get(i..i + 3).and_then(|s| s.try_into().ok())
    }

    /// The 57 values (19 joints × xyz) of one frame; empty past the end.
    pub fn frame_values(&self, frame: usize) -> &[f32] {
        self.xyz.get(frame * ROW_VALUES..(frame + 1) * ROW_VALUES).unwrap_or(&[])
    }
}

/// A take that cannot be turned into features: a mapping that does not fit the skeleton, or a
/// motion whose arrays do not match its declared shape.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureError {
    /// What is wrong.
    pub message: String,
}

impl FeatureError {
    fn new(message: impl Into<String>) -> FeatureError {
        FeatureError { message: message.into() }
    }
}

impl fmt::Display for FeatureError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for FeatureError {}

/// Columns 0, 1 of `m` made orthonormal (Gram–Schmidt) and completed to a rotation: drops scale
/// (glTF armatures scaled ×100) and float drift.
fn rotation_part(m: Mat3A) -> Mat3A {
    let x = m.x_axis.normalize_or(Vec3A::X);
    let y = (m.y_axis - x * x.dot(m.y_axis)).normalize_or(x.any_orthonormal_vector());
    Mat3A::from_cols(x, y, x.cross(y))
}

/// Computes the canonical positions of every frame of a take.
///
/// One forward-kinematics pass over the joints the mapping needs (and their ancestors), then one
/// pass to express the points in `options.frame`; per-frame work allocates nothing.
pub fn canonical_positions(
    skeleton: &Skeleton,
    motion: &Motion,
    mapping: &CanonicalMapping,
    options: &FeatureOptions,
) -> Result<CanonicalPositions, FeatureError> {
    let frames = fk::check_motion(skeleton, motion).map_err(FeatureError::new)?;
    let n = skeleton.len();
    if let Some(j) = CanonicalJoint::ALL.into_iter().find(|j| mapping.source(*j).joint() >= n) {
        return Err(FeatureError::new(format!("the mapping's {j} refers to joint {} of {n}", mapping.source(j).joint())));
    }
    let up = Vec3A::from(options.up.normalize_or_zero());
    if up == Vec3A::ZERO || !up.is_finite() {
        return Err(FeatureError::new("the up axis must be a non-zero vector"));
    }
    let parent_of = |j: usize| skeleton.joints[j].parent;
    let hips = mapping.source(CanonicalJoint::Hips).joint();
    let knees = [mapping.source(CanonicalJoint::LeftKnee), mapping.source(CanonicalJoint::RightKnee)];
    let ankles = [mapping.source(CanonicalJoint::LeftAnkle), mapping.source(CanonicalJoint::RightAnkle)];
    let thighs = knees.map(|k| parent_of(k.joint()).unwrap_or(k.joint()));
    let spine_top = mapping.source(CanonicalJoint::UpperSpine);

    // Only the joints that carry a canonical point, and their ancestors, need transforms.
    let mut needed = vec![false; n];
    for start in mapping.sources.iter().map(|s| s.joint()).chain(thighs) {
        let mut x = Some(start);
        while let Some(i) = x {
            if needed[i] {
                break;
            }
            needed[i] = true;
            x = parent_of(i);
        }
    }

    let mut world = vec![Affine3A::IDENTITY; n];
    let mut xyz = vec![0f32; frames * ROW_VALUES];
    let mut root: Vec<(Mat3A, Vec3A)> = Vec::with_capacity(frames);
    let mut lateral = Vec3A::ZERO;
    let mut spine = Vec3A::ZERO;
    let mut legs = 0f64;
    for (f, out) in xyz.chunks_exact_mut(ROW_VALUES).enumerate() {
        fk::frame_world(skeleton, motion, f, Some(&needed), &mut world);
        for (src, o) in mapping.sources.iter().zip(out.chunks_exact_mut(3)) {
            o.copy_from_slice(&src.point(&world).to_array());
        }
        let r = rotation_part(world[hips].matrix3);
        let t = world[hips].translation;
        let rt = r.transpose();
        lateral += rt * (world[thighs[0]].translation - world[thighs[1]].translation);
        spine += rt * (Vec3A::from(spine_top.point(&world)) - t);
        let mut leg = 0.0;
        for s in 0..2 {
            let knee = Vec3A::from(knees[s].point(&world));
            leg += (knee - world[thighs[s]].translation).length() + (Vec3A::from(ankles[s].point(&world)) - knee).length();
        }
        legs += f64::from(leg) / 2.0;
        root.push((r, t));
    }
    let leg_length = if frames > 0 { (legs / frames as f64) as f32 } else { 0.0 };

    // Body axes in the root's frame; a degenerate mean (thighs on top of each other) falls back to
    // the root's own axes.
    let bx = lateral.normalize_or(Vec3A::X);
    let by = (spine - bx * bx.dot(spine)).normalize_or(bx.any_orthonormal_vector());
    let body = Mat3A::from_cols(bx, by, bx.cross(by));

    let mut heading = None::<Vec3A>;
    for (out, &(r, t)) in xyz.chunks_exact_mut(ROW_VALUES).zip(&root) {
        let (m, origin) = match options.frame {
            LocalFrame::World => break,
            LocalFrame::Root => (r.transpose(), t),
            LocalFrame::Body => ((r * body).transpose(), t),
            LocalFrame::Heading => {
                let fwd = r * body.z_axis;
                let flat = fwd - up * fwd.dot(up);
                if flat.length() > 1e-6 {
                    heading = Some(flat.normalize());
                }
                let z = heading.unwrap_or_else(|| up.any_orthonormal_vector());
                let x = up.cross(z);
                // Rows of m are the axes: p' = (x·d, up·d, z·d).
                (Mat3A::from_cols(x, up, z).transpose(), t - up * t.dot(up))
            }
        };
        for o in out.chunks_exact_mut(3) {
            let p = m * (Vec3A::new(o[0], o[1], o[2]) - origin);
            o.copy_from_slice(&p.to_array());
        }
    }
    Ok(CanonicalPositions { frames, xyz, frame: options.frame, leg_length: if leg_length.is_finite() { leg_length } else { 0.0 } })
}

/// How positions become byte values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scaling {
    /// The thesis' mode: per take and per axis, the minimum over all 19 joints and all frames maps
    /// to 0 and the maximum to 255. Values are in file units.
    PerTake,
    /// Fixed per-axis ranges for a whole corpus (from [`DatasetRanges`]), in *leg lengths*:
    /// each value is divided by the take's [`CanonicalPositions::leg_length`] first.
    Dataset {
        /// Per-axis value mapped to 0.
        min: [f32; 3],
        /// Per-axis value mapped to 255.
        max: [f32; 3],
    },
}

/// Which [`Scaling`] variant produced an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScalingMode {
    /// [`Scaling::PerTake`].
    PerTake,
    /// [`Scaling::Dataset`].
    Dataset,
}

impl ScalingMode {
    /// snake_case name for lake columns.
    pub fn as_str(self) -> &'static str {
        match self {
            ScalingMode::PerTake => "per_take",
            ScalingMode::Dataset => "dataset",
        }
    }
}

/// The exact scaling an image was made with: `byte = clamp((v / divisor − min) · 255 / (max − min))`
/// per axis, before the resize. An axis with `max ≤ min` (all values equal) maps to 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImageScaling {
    /// The mode.
    pub mode: ScalingMode,
    /// Per-axis value mapped to 0 (file units for per-take, leg lengths for dataset).
    pub min: [f32; 3],
    /// Per-axis value mapped to 255.
    pub max: [f32; 3],
    /// What positions were divided by first: 1 for per-take, the leg length for dataset.
    pub divisor: f32,
}

impl ImageScaling {
    /// The unrounded 0..=255 value of `v` on `axis` (0, 1, 2; out-of-range values clamp, NaN and
    /// other axes give 0).
    pub fn scale(&self, axis: usize, v: f32) -> f32 {
        let (Some(&lo), Some(&hi)) = (self.min.get(axis), self.max.get(axis)) else { return 0.0 };
        let range = hi - lo;
        if range.is_nan() || range <= 0.0 {
            return 0.0;
        }
        let s = (v / self.divisor - lo) * (255.0 / (hi - lo));
        if s.is_nan() {
            0.0
        } else {
            s.clamp(0.0, 255.0)
        }
    }
}

/// Per-axis ranges over many takes, in leg lengths, for [`Scaling::Dataset`].
///
/// Accumulate every training take (same [`LocalFrame`]), merge partial results from parallel
/// workers, then call [`scaling`](Self::scaling). Values are divided by each take's leg length, so
/// cm, m and inch rigs, and tall and short performers, share one range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetRanges {
    /// Per-axis minimum so far (+∞ when empty).
    pub min: [f32; 3],
    /// Per-axis maximum so far (−∞ when empty).
    pub max: [f32; 3],
    /// Frames accumulated.
    pub frames: u64,
    /// Takes accumulated.
    pub takes: u64,
    /// The local frame of the accumulated takes; `None` while empty.
    pub frame: Option<LocalFrame>,
}

impl Default for DatasetRanges {
    fn default() -> Self {
        DatasetRanges { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3], frames: 0, takes: 0, frame: None }
    }
}

impl DatasetRanges {
    /// Empty ranges.
    pub fn new() -> DatasetRanges {
        DatasetRanges::default()
    }

    /// True before anything was accumulated.
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    fn check_frame(&mut self, frame: Option<LocalFrame>) -> Result<(), FeatureError> {
        match (self.frame, frame) {
            (Some(a), Some(b)) if a != b => {
                Err(FeatureError::new(format!("ranges are in the {} frame, positions in the {}", a.as_str(), b.as_str())))
            }
            (None, f) => {
                self.frame = f;
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Adds one take. Takes without frames are skipped; a take without a leg length, or in another
    /// local frame than earlier takes, is an error.
    pub fn accumulate(&mut self, positions: &CanonicalPositions) -> Result<(), FeatureError> {
        if positions.frames == 0 {
            return Ok(());
        }
        let leg = positions.leg_length;
        if !(leg.is_finite() && leg > 0.0) {
            return Err(FeatureError::new("the take has no leg length to normalise by"));
        }
        self.check_frame(Some(positions.frame))?;
        for p in positions.xyz.chunks_exact(3) {
            for (a, &value) in p.iter().enumerate() {
                let v = value / leg;
                if v.is_finite() {
                    self.min[a] = self.min[a].min(v);
                    self.max[a] = self.max[a].max(v);
                }
            }
        }
        self.frames += positions.frames as u64;
        self.takes += 1;
        Ok(())
    }

    /// Adds another accumulator's ranges.
    pub fn merge(&mut self, other: &DatasetRanges) -> Result<(), FeatureError> {
        if other.is_empty() {
            return Ok(());
        }
        self.check_frame(other.frame)?;
        for a in 0..3 {
            self.min[a] = self.min[a].min(other.min[a]);
            self.max[a] = self.max[a].max(other.max[a]);
        }
        self.frames += other.frames;
        self.takes += other.takes;
        Ok(())
    }

    /// The scaling these ranges define; `None` while empty.
    pub fn scaling(&self) -> Option<Scaling> {
        (!self.is_empty()).then_some(Scaling::Dataset { min: self.min, max: self.max })
    }
}

/// An RGB motion image, stored **column-major**: one column per frame, left to right.
///
/// Layout: `pixels[(frame * height + row) * 3 + channel]`, i.e. for each frame `height × 3` bytes,
/// rows top to bottom (row 0 = hips side of the resized canonical order, row `height − 1` = right
/// foot side), channels interleaved R, G, B = x, y, z of the [`LocalFrame`]. A frame's column is
/// one contiguous slice ([`column`](Self::column)), which is what the per-frame classifier and the
/// lake's list column want; [`super::render`] transposes to rows for PNG.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MotionImage {
    /// Rows per column (`H`, 224 by default).
    pub height: usize,
    /// Columns (frames).
    pub frames: usize,
    /// `frames × height × 3` bytes as described above.
    pub pixels: Vec<u8>,
}

impl MotionImage {
    /// The `height × 3` bytes of one frame; empty past the last frame.
    pub fn column(&self, frame: usize) -> &[u8] {
        let n = self.height * 3;
        self.pixels.get(frame * n..(frame + 1) * n).unwrap_or(&[])
    }

    /// One pixel, `None` outside the image.
    pub fn pixel(&self, frame: usize, row: usize) -> Option<[u8; 3]> {
        if row >= self.height {
            return None;
        }
        self.column(frame).get(row * 3..row * 3 + 3).and_then(|s| s.try_into().ok())
    }
}

/// Scales canonical positions to bytes and resizes the 19 rows to `resampler.height()` rows.
///
/// Per frame: each value → `ImageScaling::scale` (float, clamped to 0..=255), then the column is
/// resized on floats and rounded ([`Resampler::resample_rgb_columns`]). Fails only when the resampler's
/// source is not 19 rows.
pub fn motion_image(
    positions: &CanonicalPositions,
    scaling: &Scaling,
    resampler: &Resampler,
) -> Result<(MotionImage, ImageScaling), FeatureError> {
    if resampler.src_rows() != CANONICAL_COUNT {
        return Err(FeatureError::new(format!("the resampler reads {} rows, not {CANONICAL_COUNT}", resampler.src_rows())));
    }
    let frames = positions.frames.min(positions.xyz.len() / ROW_VALUES);
    let values = &positions.xyz[..frames * ROW_VALUES];
    let scaling = match *scaling {
        Scaling::PerTake => {
            let mut min = [f32::INFINITY; 3];
            let mut max = [f32::NEG_INFINITY; 3];
            for p in values.chunks_exact(3) {
                for a in 0..3 {
                    if p[a].is_finite() {
                        min[a] = min[a].min(p[a]);
                        max[a] = max[a].max(p[a]);
                    }
                }
            }
            for a in 0..3 {
                if min[a] > max[a] {
                    (min[a], max[a]) = (0.0, 0.0); // no finite value on this axis
                }
            }
            ImageScaling { mode: ScalingMode::PerTake, min, max, divisor: 1.0 }
        }
        Scaling::Dataset { min, max } => {
            let leg = positions.leg_length;
            let divisor = if leg.is_finite() && leg > 0.0 { leg } else { 1.0 };
            ImageScaling { mode: ScalingMode::Dataset, min, max, divisor }
        }
    };
    let height = resampler.height();
    let mut pixels = vec![0u8; frames * height * 3];
    let mut scaled = vec![0f32; values.len()];
    for (p, v) in scaled.chunks_exact_mut(3).zip(values.chunks_exact(3)) {
        for a in 0..3 {
            p[a] = scaling.scale(a, v[a]);
        }
    }
    resampler.resample_rgb_columns(&scaled, &mut pixels);
    Ok((MotionImage { height, frames, pixels }, scaling))
}
