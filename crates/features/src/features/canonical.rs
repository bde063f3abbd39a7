//! The 19 canonical joints and the mapping of any skeleton onto them.
//!
//! # How a skeleton is mapped
//!
//! 1. **Profiles** (`pipelines/profiles/*.toml`, compiled in): a profile applies when every name
//!    in its `detect` list exists (a `namespace:` prefix is ignored). It names the joint for each
//!    canonical joint, with alternatives. See [`builtin_profiles`] for the list and the files for
//!    the choices made per convention.
//! 2. **Heuristic** (unknown rigs, or a profile whose names match but whose structure does not):
//!    find two *mirrored limb pairs* (sibling subtrees with equal joint counts and similar lengths);
//!    the pair whose joint contains the other pair in a third branch is the legs, the inner pair the
//!    arms. Hips = where the legs branch, upper spine = where the arms branch, the remaining branch
//!    there is the neck/head. Along a limb (joints at the same place as their parent are collapsed)
//!    the first long bone from the far end is the forearm / shin; the joints before and after it
//!    follow. Sides come from side words in names (`Left`, `l` + camel case, `_L`, `.L`, `L` suffix)
//!    or, without them, from geometry.
//! 3. **Overrides** ([`MappingOverrides`]) replace single joints.
//! 4. **Checks**, whatever produced the mapping: each joint is on the right chain (shoulder above
//!    elbow above wrist, legs and arms on different branches, everything below the hips), and,
//!    in the first *reference pose* that is upright and shows which way the feet point, the left
//!    limbs lie on the body's left: left = up × forward, forward = where the toes point. Up is Y
//!    unless [`MapOptions::up`] says otherwise, and the check assumes right-handed coordinates
//!    (BVH and glTF are). A mapping whose sides disagree with the geometry is an error unless
//!    [`SideCheck::TrustNames`] is set; a side that neither names nor geometry decide is an error.
//!
//! [`map_skeleton`] can only use the rest pose (all rotations zero). That is meaningless for rigs
//! whose bones lie along local axes (Bandai Namco, most glTF), so side checks there stay
//! *inconclusive* (noted, lower confidence). [`map_take`] also tries frames of the motion.

use std::collections::BTreeMap;
use std::fmt;

use glam::{Affine3A, Vec3};
use serde::{Deserialize, Serialize};

use super::fk;
use super::profiles;
pub use super::structure::DEFAULT_EXTEND_FACTOR;
use super::structure::{self, Topology};
use crate::motion::{Motion, Skeleton};

/// Number of canonical joints (rows of a motion image before resizing).
pub const CANONICAL_COUNT: usize = 19;

/// One of the 19 joints of thesis §4.3, in row order (top to bottom of a motion image).
///
/// Semantics, rig-independent: *shoulder* is the upper-arm root (not the clavicle), *elbow* the
/// forearm root, *wrist* the hand root, *hand* a point beyond the wrist (finger base, End Site or
/// bone extension), *knee* the shin root, *ankle* the foot root, *foot* the toe joint.
///
/// Serialises as its [`id`](Self::id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CanonicalJoint {
    /// The root of the body (pelvis); its transform is removed for local coordinates.
    Hips,
    /// A joint about halfway up the spine.
    LowerSpine,
    /// The top of the spine, normally where the arms branch off.
    UpperSpine,
    /// The neck.
    Neck,
    /// The head.
    Head,
    /// Left upper-arm root.
    LeftShoulder,
    /// Right upper-arm root.
    RightShoulder,
    /// Left forearm root.
    LeftElbow,
    /// Right forearm root.
    RightElbow,
    /// Left hand root.
    LeftWrist,
    /// Right hand root.
    RightWrist,
    /// A point of the left hand beyond the wrist.
    LeftHand,
    /// A point of the right hand beyond the wrist.
    RightHand,
    /// Left shin root.
    LeftKnee,
    /// Right shin root.
    RightKnee,
    /// Left foot root.
    LeftAnkle,
    /// Right foot root.
    RightAnkle,
    /// Left toe joint.
    LeftFoot,
    /// Right toe joint.
    RightFoot,
}

impl CanonicalJoint {
    /// All canonical joints in row order.
    pub const ALL: [CanonicalJoint; CANONICAL_COUNT] = [
        CanonicalJoint::Hips,
        CanonicalJoint::LowerSpine,
        CanonicalJoint::UpperSpine,
        CanonicalJoint::Neck,
        CanonicalJoint::Head,
        CanonicalJoint::LeftShoulder,
        CanonicalJoint::RightShoulder,
        CanonicalJoint::LeftElbow,
        CanonicalJoint::RightElbow,
        CanonicalJoint::LeftWrist,
        CanonicalJoint::RightWrist,
        CanonicalJoint::LeftHand,
        CanonicalJoint::RightHand,
        CanonicalJoint::LeftKnee,
        CanonicalJoint::RightKnee,
        CanonicalJoint::LeftAnkle,
        CanonicalJoint::RightAnkle,
        CanonicalJoint::LeftFoot,
        CanonicalJoint::RightFoot,
    ];

    /// Row index, 0 (hips) to 18 (right foot).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Stable snake_case id, as used in TOML overrides and lake columns.
    pub fn id(self) -> &'static str {
        match self {
            CanonicalJoint::Hips => "hips",
            CanonicalJoint::LowerSpine => "lower_spine",
            CanonicalJoint::UpperSpine => "upper_spine",
            CanonicalJoint::Neck => "neck",
            CanonicalJoint::Head => "head",
            CanonicalJoint::LeftShoulder => "left_shoulder",
            CanonicalJoint::RightShoulder => "right_shoulder",
            CanonicalJoint::LeftElbow => "left_elbow",
            CanonicalJoint::RightElbow => "right_elbow",
            CanonicalJoint::LeftWrist => "left_wrist",
            CanonicalJoint::RightWrist => "right_wrist",
            CanonicalJoint::LeftHand => "left_hand",
            CanonicalJoint::RightHand => "right_hand",
            CanonicalJoint::LeftKnee => "left_knee",
            CanonicalJoint::RightKnee => "right_knee",
            CanonicalJoint::LeftAnkle => "left_ankle",
            CanonicalJoint::RightAnkle => "right_ankle",
            CanonicalJoint::LeftFoot => "left_foot",
            CanonicalJoint::RightFoot => "right_foot",
        }
    }

    /// The joint with this [`id`](Self::id).
    pub fn from_id(id: &str) -> Option<CanonicalJoint> {
        CanonicalJoint::ALL.into_iter().find(|j| j.id() == id)
    }

    /// Left or right for limb joints; `None` for the trunk.
    pub fn side(self) -> Option<Side> {
        match self.index() {
            0..=4 => None,
            i if i % 2 == 1 => Some(Side::Left),
            _ => Some(Side::Right),
        }
    }

    /// The same joint on the other side (trunk joints map to themselves).
    pub fn mirror(self) -> CanonicalJoint {
        match self.side() {
            None => self,
            Some(Side::Left) => CanonicalJoint::ALL[self.index() + 1],
            Some(Side::Right) => CanonicalJoint::ALL[self.index() - 1],
        }
    }
}

impl fmt::Display for CanonicalJoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

/// The body side of a limb.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The character's own left.
    Left,
    /// The character's own right.
    Right,
}

/// How a derived point's offset was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Derivation {
    /// The joint's End Site offset.
    EndSite,
    /// `factor` × the joint's own bone (rest vector from the nearest ancestor at another place),
    /// continued beyond the joint: the bone's direction in the joint's frame at rest, so the point
    /// moves with the joint.
    ExtendBone {
        /// Fraction of the bone's length.
        factor: f32,
    },
    /// A fixed offset named by a profile or an override (`{ at = …, offset = … }`).
    Offset,
    /// `fraction` of the rest vector from the joint to joint `toward`, fixed to the joint (used for
    /// a lower spine when the spine has no joint between hips and chest).
    Between {
        /// The joint the point lies toward.
        toward: usize,
        /// 0 = at the joint, 1 = at `toward` (at rest).
        fraction: f32,
    },
}

/// Where a canonical joint's position comes from.
///
/// JSON: `{"joint": 3}` or `{"derived": {"from": 3, "offset": [0, 1, 0], "how": "end_site"}}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The world position of the skeleton joint with this index.
    Joint(usize),
    /// A fixed point of a joint's frame: `world(from) × offset`, in file units.
    Derived {
        /// Index of the joint whose world transform carries the point.
        from: usize,
        /// The point in that joint's local frame.
        offset: [f32; 3],
        /// Where the offset came from.
        how: Derivation,
    },
}

impl Source {
    /// The skeleton joint whose transform moves this point.
    pub fn joint(&self) -> usize {
        match *self {
            Source::Joint(j) => j,
            Source::Derived { from, .. } => from,
        }
    }

    /// The point's world position given the joints' world transforms.
    pub(crate) fn point(&self, world: &[Affine3A]) -> Vec3 {
        match *self {
            Source::Joint(j) => Vec3::from(world[j].translation),
            Source::Derived { from, offset, .. } => world[from].transform_point3(Vec3::from_array(offset)),
        }
    }

    /// A short description naming the skeleton joint: `LeftArm`, `lWrist End Site`, ….
    pub fn describe(&self, skeleton: &Skeleton) -> String {
        let name = |i: usize| skeleton.joints.get(i).map_or_else(|| format!("#{i}"), |j| j.name.clone());
        match *self {
            Source::Joint(j) => name(j),
            Source::Derived { from, how: Derivation::EndSite, .. } => format!("{} End Site", name(from)),
            Source::Derived { from, how: Derivation::ExtendBone { factor }, .. } => {
                format!("{} + {factor} × its bone", name(from))
            }
            Source::Derived { from, offset, how: Derivation::Offset } => {
                format!("{} + ({}, {}, {})", name(from), offset[0], offset[1], offset[2])
            }
            Source::Derived { from, how: Derivation::Between { toward, fraction }, .. } => {
                format!("{fraction} of the way from {} to {}", name(from), name(toward))
            }
        }
    }
}

/// The result of mapping a skeleton: one [`Source`] per canonical joint, and how sure we are.
///
/// Serialises (e.g. with `serde_json`) with `sources` as a 19-element array in canonical order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CanonicalMapping {
    /// Source per canonical joint, indexed by [`CanonicalJoint::index`].
    pub sources: [Source; CANONICAL_COUNT],
    /// What produced the mapping: a profile name (`cmu-3dsmax`, `cmu-hahne`, `bandai-namco`,
    /// `games105`, `mixamo`, `quaternius-robot`), `heuristic`, or `override` when any joint was
    /// overridden (then [`base_method`](Self::base_method) says what produced the rest).
    pub method: String,
    /// The profile name or `heuristic` that produced the non-overridden joints.
    pub base_method: String,
    /// A rough 0..=1 ranking, not a probability: 1 = profile with structure and sides confirmed;
    /// lower for heuristics, sides that geometry could not confirm, and estimated (bone-extension)
    /// points.
    pub confidence: f32,
    /// For people: choices, derived points, checks that could not run.
    pub notes: Vec<String>,
}

impl CanonicalMapping {
    /// The source of one canonical joint.
    pub fn source(&self, joint: CanonicalJoint) -> Source {
        self.sources[joint.index()]
    }

    /// `(canonical id, description)` per canonical joint, for reports.
    pub fn describe(&self, skeleton: &Skeleton) -> Vec<(&'static str, String)> {
        CanonicalJoint::ALL.iter().map(|j| (j.id(), self.source(*j).describe(skeleton))).collect()
    }
}

/// Why a skeleton could not be mapped: a reason for people and the joints left without a source.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unmapped {
    /// What went wrong, naming joints.
    pub reason: String,
    /// The canonical joints without a (trustworthy) source; empty when the problem is not one of
    /// missing joints (for example sides that contradict the geometry).
    pub missing: Vec<CanonicalJoint>,
}

impl fmt::Display for Unmapped {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.reason)?;
        if !self.missing.is_empty() {
            let ids: Vec<&str> = self.missing.iter().map(|j| j.id()).collect();
            write!(f, " (missing: {})", ids.join(", "))?;
        }
        Ok(())
    }
}

impl std::error::Error for Unmapped {}

/// One override or profile entry: a joint name, a joint's End Site, or a bone extension.
///
/// TOML: `"LeftHand"`, `{ end_site = "LeftHand" }`, `{ extend = "LeftHand", factor = 0.4 }`,
/// `{ at = "FootL", offset = [0.0, 0.0033, 0.0] }` (a fixed point in the joint's local frame, in
/// the joint's local units).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(try_from = "RawSpec")]
pub enum SourceSpec {
    /// The joint with this name (exact, or after stripping a `namespace:` prefix).
    Name(String),
    /// A table form.
    Table(SpecTable),
}

/// The table form of a [`SourceSpec`]: exactly one of `end_site`, `extend` and `at`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecTable {
    /// A fixed point of this joint's frame, given by `offset`.
    pub at: Option<String>,
    /// The point for `at`, in the joint's local frame and units.
    pub offset: Option<[f32; 3]>,
    /// The End Site of this joint (must be present and non-zero).
    pub end_site: Option<String>,
    /// The point `factor` × this joint's bone beyond the joint.
    pub extend: Option<String>,
    /// Fraction for `extend`; default [`DEFAULT_EXTEND_FACTOR`] (0.4).
    pub factor: Option<f32>,
}

/// What TOML gives before checking: a derived struct would also accept an array as a table.
enum RawSpec {
    Name(String),
    Table(BTreeMap<String, RawValue>),
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawValue {
    Text(String),
    Number(f64),
    Numbers(Vec<f64>),
}

impl<'de> Deserialize<'de> for RawSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = RawSpec;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a joint name or a table such as { end_site = \"Joint\" }")
            }

            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<RawSpec, E> {
                Ok(RawSpec::Name(v.to_string()))
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<RawSpec, A::Error> {
                let mut t = BTreeMap::new();
                while let Some((k, v)) = map.next_entry::<String, RawValue>()? {
                    t.insert(k, v);
                }
                Ok(RawSpec::Table(t))
            }
        }
        d.deserialize_any(V)
    }
}

impl TryFrom<RawSpec> for SourceSpec {
    type Error = String;

    fn try_from(raw: RawSpec) -> Result<Self, String> {
        let table = match raw {
            RawSpec::Name(n) => return Ok(SourceSpec::Name(n)),
            RawSpec::Table(t) => t,
        };
        let mut spec = SpecTable { at: None, offset: None, end_site: None, extend: None, factor: None };
        for (key, value) in table {
            match (key.as_str(), value) {
                ("end_site", RawValue::Text(n)) => spec.end_site = Some(n),
                ("extend", RawValue::Text(n)) => spec.extend = Some(n),
                ("factor", RawValue::Number(f)) => spec.factor = Some(f as f32),
                ("at", RawValue::Text(n)) => spec.at = Some(n),
                ("offset", RawValue::Numbers(v)) if v.len() == 3 => spec.offset = Some([v[0] as f32, v[1] as f32, v[2] as f32]),
                ("offset", _) => return Err("`offset` must be three numbers".into()),
                ("end_site" | "extend" | "at", _) => return Err(format!("`{key}` must be a joint name")),
                ("factor", _) => return Err("`factor` must be a number".into()),
                _ => return Err(format!("unknown key `{key}` (expected end_site, extend, factor, at, offset)")),
            }
        }
        let spec = SourceSpec::Table(spec);
        spec.validate()?;
        Ok(spec)
    }
}

/// How the left/right geometry check treats a mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SideCheck {
    /// A mapping whose sides contradict the reference pose is an error (default).
    #[default]
    Check,
    /// Names decide; a contradiction only lowers confidence and adds a note (for mirrored or
    /// left-handed exports).
    TrustNames,
}

/// Per-rig corrections, usually read from TOML:
///
/// ```toml
/// sides = "check"            # or "trust_names"
/// [joints]
/// left_wrist = "LeftHand"
/// left_hand = { end_site = "LeftHand" }
/// right_hand = { extend = "RightHand", factor = 0.5 }
/// ```
///
/// Unknown keys and unknown canonical ids are errors; a name that no joint has is an [`Unmapped`]
/// error when the overrides are applied.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingOverrides {
    /// Canonical id → source.
    #[serde(default)]
    pub joints: BTreeMap<String, SourceSpec>,
    /// Side-check policy.
    #[serde(default)]
    pub sides: SideCheck,
}

impl MappingOverrides {
    /// Parses and validates overrides TOML.
    pub fn from_toml(text: &str) -> Result<MappingOverrides, String> {
        let o: MappingOverrides = toml::from_str(text).map_err(|e| format!("mapping overrides: {}", crate::limits::clip_lines(&e.to_string(), 160, 12)))?;
        o.validate()?;
        Ok(o)
    }

    /// Checks canonical ids and table forms (not joint names: those need the skeleton).
    pub fn validate(&self) -> Result<(), String> {
        for (id, spec) in &self.joints {
            if CanonicalJoint::from_id(id).is_none() {
                let ids: Vec<&str> = CanonicalJoint::ALL.iter().map(|j| j.id()).collect();
                return Err(format!("unknown canonical joint '{id}' (expected one of {})", ids.join(", ")));
            }
            spec.validate().map_err(|e| format!("joints.{id}: {e}"))?;
        }
        Ok(())
    }
}

impl SourceSpec {
    pub(crate) fn validate(&self) -> Result<(), String> {
        match self {
            SourceSpec::Name(n) if n.is_empty() => Err("empty joint name".into()),
            SourceSpec::Name(_) => Ok(()),
            SourceSpec::Table(t) => {
                let kinds = [t.end_site.is_some(), t.extend.is_some(), t.at.is_some()].iter().filter(|k| **k).count();
                if kinds != 1 {
                    return Err("give exactly one of `end_site`, `extend` and `at`".into());
                }
                if t.factor.is_some() && t.extend.is_none() {
                    return Err("`factor` only goes with `extend`".into());
                }
                if let Some(f) = t.factor {
                    if !(f.is_finite() && f > 0.0) {
                        return Err(format!("factor {f} must be positive"));
                    }
                }
                match (&t.at, t.offset) {
                    (Some(_), None) => Err("`at` needs an `offset`".into()),
                    (None, Some(_)) => Err("`offset` only goes with `at`".into()),
                    (Some(_), Some(o)) if !o.iter().all(|v| v.is_finite()) => Err("`offset` must be finite".into()),
                    _ => Ok(()),
                }
            }
        }
    }
}

/// World transforms of every joint in one pose, with a label for notes (`rest`, `frame 0`).
#[derive(Debug, Clone)]
pub struct ReferencePose {
    /// Where the pose came from, for notes.
    pub label: String,
    /// World transform per skeleton joint.
    pub world: Vec<Affine3A>,
}

/// The rest pose: rotations zero, translations the OFFSETs.
pub fn rest_pose(skeleton: &Skeleton) -> ReferencePose {
    ReferencePose { label: "rest pose".into(), world: fk::rest_world(skeleton) }
}

/// The pose of one frame of a motion; `None` when the frame does not exist or the motion does not
/// fit the skeleton.
pub fn frame_pose(skeleton: &Skeleton, motion: &Motion, frame: usize) -> Option<ReferencePose> {
    let frames = fk::check_motion(skeleton, motion).ok()?;
    if frame >= frames {
        return None;
    }
    let mut world = vec![Affine3A::IDENTITY; skeleton.len()];
    fk::frame_world(skeleton, motion, frame, None, &mut world);
    Some(ReferencePose { label: format!("frame {frame}"), world })
}

/// Options for [`map_with`].
#[derive(Debug, Clone, Copy)]
pub struct MapOptions<'a> {
    /// Per-rig corrections.
    pub overrides: Option<&'a MappingOverrides>,
    /// The world up axis of the reference poses (Y for every corpus file).
    pub up: Vec3,
}

impl Default for MapOptions<'_> {
    fn default() -> Self {
        MapOptions { overrides: None, up: Vec3::Y }
    }
}

/// The profiles compiled into the binary, in the order they are tried.
pub fn builtin_profiles() -> &'static [profiles::Profile] {
    profiles::builtin()
}

/// Maps a skeleton using only its rest pose for the side check. See the module doc.
pub fn map_skeleton(skeleton: &Skeleton, overrides: Option<&MappingOverrides>) -> Result<CanonicalMapping, Unmapped> {
    map_with(skeleton, &[rest_pose(skeleton)], &MapOptions { overrides, ..MapOptions::default() })
}

/// Frames of a take (evenly spread) that vote on the sides, besides the rest pose.
const SIDE_POSES: usize = 8;

/// Maps a skeleton, checking sides by a majority of the rest pose and [`SIDE_POSES`] frames spread
/// over the motion.
pub fn map_take(
    skeleton: &Skeleton,
    motion: &Motion,
    overrides: Option<&MappingOverrides>,
) -> Result<CanonicalMapping, Unmapped> {
    let mut poses = vec![rest_pose(skeleton)];
    let frames = motion.frame_count();
    let mut picked: Vec<usize> = (0..SIDE_POSES).map(|k| k * frames / SIDE_POSES).filter(|&f| f < frames).collect();
    picked.dedup();
    poses.extend(picked.into_iter().filter_map(|f| frame_pose(skeleton, motion, f)));
    map_with(skeleton, &poses, &MapOptions { overrides, ..MapOptions::default() })
}

/// Maps a skeleton, checking sides by a clear majority of the conclusive poses in `poses`. See the module doc.
pub fn map_with(skeleton: &Skeleton, poses: &[ReferencePose], options: &MapOptions) -> Result<CanonicalMapping, Unmapped> {
    let all_missing = || CanonicalJoint::ALL.to_vec();
    let topo = Topology::new(skeleton).map_err(|reason| Unmapped { reason, missing: all_missing() })?;
    if let Some(o) = options.overrides {
        o.validate().map_err(|reason| Unmapped { reason, missing: Vec::new() })?;
    }
    let up = options.up.normalize_or_zero();
    if up == Vec3::ZERO || !up.is_finite() {
        return Err(Unmapped { reason: "the up axis must be a non-zero vector".into(), missing: Vec::new() });
    }
    // A pose with the wrong joint count cannot be read; skip it rather than index out of bounds.
    let poses: Vec<(&str, &[Affine3A])> = poses
        .iter()
        .filter(|p| p.world.len() == skeleton.len())
        .map(|p| (p.label.as_str(), p.world.as_slice()))
        .collect();
    structure::map(skeleton, &topo, &poses, up, options.overrides)
}
