//! Hierarchy analysis behind [`super::canonical`]: topology, the name-free heuristic, the chain
//! and side checks every mapping goes through.
//!
//! Lengths here are rest bone lengths, `|OFFSET|`, which are rotation-free: they mean the same for
//! rigs whose rest pose is a T-pose (CMU, GAMES-105) and for rigs whose bones lie along a local
//! axis with the pose in the rotations (Bandai Namco, glTF). Only the side check needs a pose.

use glam::{Affine3A, Vec3};

use super::canonical::{
    CanonicalJoint as CJ, CanonicalMapping, Derivation, MappingOverrides, Side, SideCheck, Source, SourceSpec,
    Unmapped, CANONICAL_COUNT,
};
use super::names;
use super::profiles::{self, find_joint, Profile};
use crate::motion::Skeleton;

/// Default `factor` of a bone extension: a hand point 0.4 forearm lengths beyond the wrist (about
/// the knuckles for human proportions).
pub const DEFAULT_EXTEND_FACTOR: f32 = 0.4;

/// Two sibling limbs count as a mirrored pair when their lengths differ by less than this ratio.
const PAIR_LENGTH_RATIO: f64 = 0.8;
/// A limb of a pair must be at least this fraction of the skeleton's extent (drops fingers, toes,
/// IK helpers).
const PAIR_MIN_FRACTION: f64 = 0.2;
/// From the far end of a limb, the first bone at least this fraction of the limb's longest bone is
/// the forearm (or shin).
const LONG_BONE_FRACTION: f64 = 0.6;
/// Upper arm / forearm (thigh / shin) length ratios outside this range mean the chain is not read
/// right (a missing wrist, a collar taken for the upper arm).
const LIMB_RATIO: (f64, f64) = (0.45, 2.2);

/// Rest-pose facts about a skeleton's hierarchy.
pub(crate) struct Topology {
    pub parent: Vec<Option<usize>>,
    pub children: Vec<Vec<usize>>,
    /// Joints in the subtree, the joint included.
    pub size: Vec<usize>,
    /// `|OFFSET|`: the rest distance to the parent.
    pub off_len: Vec<f64>,
    /// `|End Site|`, 0 without one.
    pub end_len: Vec<f64>,
    /// Longest rest path from the joint down to a tip (End Sites included).
    pub reach: Vec<f64>,
    /// The leaf at the end of that path.
    pub far_leaf: Vec<usize>,
    /// Rest world positions (sums of offsets).
    pub rest: Vec<[f64; 3]>,
    /// The longest reach from a root.
    pub extent: f64,
    /// Joints closer than this to their parent are "at the same place".
    pub eps: f64,
}

fn len3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl Topology {
    pub(crate) fn new(skeleton: &Skeleton) -> Result<Topology, String> {
        let n = skeleton.len();
        if n == 0 {
            return Err("the skeleton has no joints".into());
        }
        let mut parent = Vec::with_capacity(n);
        let mut children = vec![Vec::new(); n];
        let mut rest: Vec<[f64; 3]> = Vec::with_capacity(n);
        for (i, j) in skeleton.joints.iter().enumerate() {
            if j.offset.iter().chain(j.end_site.iter().flatten()).any(|v| !v.is_finite()) {
                return Err(format!("joint {} has a non-finite offset", j.name));
            }
            match j.parent {
                Some(p) if p >= i => return Err(format!("joint {} comes before its parent", j.name)),
                Some(p) => {
                    children[p].push(i);
                    let r = rest[p];
                    rest.push([r[0] + j.offset[0], r[1] + j.offset[1], r[2] + j.offset[2]]);
                }
                None => rest.push(j.offset),
            }
            parent.push(j.parent);
        }
        let off_len: Vec<f64> =
            skeleton.joints.iter().map(|j| if j.parent.is_some() { len3(j.offset) } else { 0.0 }).collect();
        let end_len: Vec<f64> = skeleton.joints.iter().map(|j| j.end_site.map_or(0.0, len3)).collect();
        // Children have larger indices, so a reverse pass sees every child before its parent.
        let mut reach = vec![0.0f64; n];
        let mut far_leaf: Vec<usize> = (0..n).collect();
        let mut seen = vec![false; n];
        let mut size = vec![1usize; n];
        for i in (0..n).rev() {
            if children[i].is_empty() {
                reach[i] = end_len[i];
            }
            if let Some(p) = parent[i] {
                size[p] += size[i];
                let r = off_len[i] + reach[i];
                if !seen[p] || r > reach[p] {
                    reach[p] = r;
                    far_leaf[p] = far_leaf[i];
                    seen[p] = true;
                }
            }
        }
        let extent = (0..n).filter(|&i| parent[i].is_none()).map(|i| reach[i]).fold(0.0, f64::max);
        Ok(Topology { parent, children, size, off_len, end_len, reach, far_leaf, rest, extent, eps: extent * 1e-4 })
    }

    /// True when `a` is `b` or one of its ancestors.
    pub(crate) fn is_ancestor_or_self(&self, a: usize, b: usize) -> bool {
        let mut x = Some(b);
        while let Some(i) = x {
            if i == a {
                return true;
            }
            if i < a {
                return false; // parents have smaller indices
            }
            x = self.parent[i];
        }
        false
    }

    /// Joints from just below `from` down to `to` (inclusive); empty unless `from` is above `to`.
    pub(crate) fn path_down(&self, from: usize, to: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut x = Some(to);
        while let Some(i) = x {
            if i == from {
                out.reverse();
                return out;
            }
            out.push(i);
            x = self.parent[i];
        }
        Vec::new()
    }

    fn lca(&self, a: usize, b: usize) -> Option<usize> {
        let mut x = Some(a);
        while let Some(i) = x {
            if self.is_ancestor_or_self(i, b) {
                return Some(i);
            }
            x = self.parent[i];
        }
        None
    }

    /// The rest vector of the bone ending at `j`: from the nearest ancestor at another place.
    fn bone_vector(&self, j: usize) -> Option<[f64; 3]> {
        let mut x = self.parent[j];
        while let Some(k) = x {
            let v = sub3(self.rest[j], self.rest[k]);
            if len3(v) > self.eps {
                return Some(v);
            }
            x = self.parent[k];
        }
        None
    }

    fn limb_len(&self, c: usize) -> f64 {
        self.off_len[c] + self.reach[c]
    }
}

fn to_f32(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

/// Resolves one profile or override entry against a skeleton.
pub(crate) fn resolve_spec(skeleton: &Skeleton, topo: &Topology, spec: &SourceSpec) -> Result<Source, String> {
    let find = |name: &str| find_joint(skeleton, name).ok_or_else(|| format!("no joint named '{name}'"));
    match spec {
        SourceSpec::Name(n) => Ok(Source::Joint(find(n)?)),
        SourceSpec::Table(t) => match (&t.end_site, &t.extend) {
            (None, None) => match (&t.at, t.offset) {
                (Some(n), Some(offset)) => Ok(Source::Derived { from: find(n)?, offset, how: Derivation::Offset }),
                _ => Err("`at` needs an `offset`".into()),
            },
            (Some(n), None) => {
                let j = find(n)?;
                match skeleton.joints[j].end_site {
                    Some(o) if len3(o) > topo.eps.max(f64::MIN_POSITIVE) => {
                        Ok(Source::Derived { from: j, offset: to_f32(o), how: Derivation::EndSite })
                    }
                    Some(_) => Err(format!("the End Site of '{n}' has zero length")),
                    None => Err(format!("'{n}' has no End Site")),
                }
            }
            (None, Some(n)) => {
                let j = find(n)?;
                let factor = t.factor.unwrap_or(DEFAULT_EXTEND_FACTOR);
                let v = topo.bone_vector(j).ok_or_else(|| format!("'{n}' has no bone to extend"))?;
                let f = f64::from(factor);
                Ok(Source::Derived {
                    from: j,
                    offset: to_f32([v[0] * f, v[1] * f, v[2] * f]),
                    how: Derivation::ExtendBone { factor },
                })
            }
            _ => Err("give exactly one of `end_site` and `extend`".into()),
        },
    }
}

/// A mapping in progress: sources found so far and what went wrong.
struct Partial {
    method: String,
    sources: [Option<Source>; CANONICAL_COUNT],
    /// Problems and the canonical joints each leaves without a source.
    problems: Vec<(Vec<CJ>, String)>,
    notes: Vec<String>,
    confidence: f32,
    detached: Vec<CJ>,
}

impl Partial {
    fn new(method: &str, confidence: f32) -> Partial {
        Partial {
            method: method.into(),
            sources: [None; CANONICAL_COUNT],
            problems: Vec::new(),
            notes: Vec::new(),
            confidence,
            detached: Vec::new(),
        }
    }

    fn set(&mut self, j: CJ, s: Option<Source>) {
        self.sources[j.index()] = s;
    }
}

/// Entry point from [`super::canonical::map_with`].
pub(crate) fn map(
    skeleton: &Skeleton,
    topo: &Topology,
    poses: &[(&str, &[Affine3A])],
    up: Vec3,
    overrides: Option<&MappingOverrides>,
) -> Result<CanonicalMapping, Unmapped> {
    let mut failures: Vec<String> = Vec::new();
    for profile in profiles::builtin() {
        if !profile.matches(skeleton) {
            continue;
        }
        match finish(skeleton, topo, from_profile(skeleton, topo, profile), poses, up, overrides) {
            Ok(m) => return Ok(m),
            Err(e) => failures.push(format!("profile {} matched the names but: {e}", profile.name)),
        }
    }
    let mut partial = heuristic(skeleton, topo, poses, up);
    if !failures.is_empty() {
        partial.confidence -= 0.1;
        partial.notes.extend(failures.iter().cloned());
    }
    finish(skeleton, topo, partial, poses, up, overrides).map_err(|mut e| {
        if !failures.is_empty() {
            e.reason = format!("{}; heuristic: {}", failures.join("; "), e.reason);
        }
        e
    })
}

fn from_profile(skeleton: &Skeleton, topo: &Topology, profile: &Profile) -> Partial {
    let mut p = Partial::new(&profile.name, 1.0);
    p.notes.extend(profile.notes.iter().cloned());
    p.detached = profile.detached.iter().filter_map(|id| CJ::from_id(id)).collect();
    for j in CJ::ALL {
        let Some(list) = profile.joints.get(j.id()) else {
            p.problems.push((vec![j], format!("{j}: the profile has no entry")));
            continue;
        };
        let mut tried = Vec::new();
        let mut found = None;
        for spec in list.alternatives() {
            match resolve_spec(skeleton, topo, spec) {
                Ok(s) => {
                    found = Some(s);
                    break;
                }
                Err(e) => tried.push(e),
            }
        }
        if found.is_none() {
            p.problems.push((vec![j], format!("{j}: {}", tried.join(", "))));
        }
        p.set(j, found);
    }
    p
}

/// Applies overrides, then checks completeness, chains, distinctness and sides.
fn finish(
    skeleton: &Skeleton,
    topo: &Topology,
    mut p: Partial,
    poses: &[(&str, &[Affine3A])],
    up: Vec3,
    overrides: Option<&MappingOverrides>,
) -> Result<CanonicalMapping, Unmapped> {
    let mut overridden = Vec::new();
    let side_policy = overrides.map_or(SideCheck::Check, |o| o.sides);
    if let Some(o) = overrides {
        for (id, spec) in &o.joints {
            let Some(j) = CJ::from_id(id) else { continue }; // validated before
            let s = resolve_spec(skeleton, topo, spec)
                .map_err(|e| Unmapped { reason: format!("override {id}: {e}"), missing: vec![j] })?;
            p.set(j, Some(s));
            for (js, _) in p.problems.iter_mut() {
                js.retain(|x| *x != j);
            }
            p.problems.retain(|(js, _)| !js.is_empty());
            overridden.push(j);
        }
    }
    let missing: Vec<CJ> = CJ::ALL.into_iter().filter(|j| p.sources[j.index()].is_none()).collect();
    if !missing.is_empty() || !p.problems.is_empty() {
        let mut reasons: Vec<&str> = p.problems.iter().map(|(_, r)| r.as_str()).collect();
        if reasons.is_empty() {
            reasons.push("no source found");
        }
        let mut all_missing = missing;
        for j in p.problems.iter().flat_map(|(js, _)| js) {
            if !all_missing.contains(j) {
                all_missing.push(*j);
            }
        }
        all_missing.sort();
        return Err(Unmapped { reason: format!("{}: {}", p.method, reasons.join("; ")), missing: all_missing });
    }
    let sources: [Source; CANONICAL_COUNT] = std::array::from_fn(|i| p.sources[i].unwrap_or(Source::Joint(0)));

    let chain_problems = check_chains(skeleton, topo, &sources, &p.detached);
    if !chain_problems.is_empty() {
        let mut missing: Vec<CJ> = chain_problems.iter().map(|(j, _)| *j).collect();
        missing.sort();
        missing.dedup();
        let reasons: Vec<&str> = chain_problems.iter().map(|(_, r)| r.as_str()).collect();
        return Err(Unmapped { reason: format!("{}: {}", p.method, reasons.join("; ")), missing });
    }

    match side_verdict(&sources, topo, poses, up) {
        Verdict::Agree(label) => p.notes.push(format!("left/right confirmed by the geometry of the {label}")),
        Verdict::Inconclusive(why) => {
            p.notes.push(format!("left/right not checked against geometry: {why}"));
            p.confidence -= 0.15;
        }
        Verdict::Swapped(label) | Verdict::Conflict(label) => {
            let what = format!(
                "{}: the joints mapped as left do not lie on the body's left in the {label} \
                 (left = up × forward, forward = where the toes point)",
                p.method
            );
            if side_policy == SideCheck::TrustNames {
                p.notes.push(format!("{what}; kept because sides = \"trust_names\""));
                p.confidence -= 0.3;
            } else {
                return Err(Unmapped {
                    reason: format!(
                        "{what}; a mirrored or left-handed export? Override the joints, or set sides = \"trust_names\""
                    ),
                    missing: Vec::new(),
                });
            }
        }
    }

    for j in CJ::ALL {
        if let Source::Derived { how, .. } = sources[j.index()] {
            p.notes.push(format!("{j} derived: {}", sources[j.index()].describe(skeleton)));
            if !matches!(how, Derivation::EndSite) {
                p.confidence -= 0.05;
            }
        }
    }
    let (method, base) = if overridden.is_empty() {
        (p.method.clone(), p.method.clone())
    } else {
        let ids: Vec<&str> = overridden.iter().map(|j| j.id()).collect();
        p.notes.push(format!("overridden: {}", ids.join(", ")));
        ("override".to_string(), p.method.clone())
    };
    Ok(CanonicalMapping {
        sources,
        method,
        base_method: base,
        confidence: p.confidence.clamp(0.0, 1.0),
        notes: p.notes,
    })
}

/// Every mapped joint on the chain it belongs to. Returns (joint, problem) pairs.
fn check_chains(skeleton: &Skeleton, topo: &Topology, s: &[Source; CANONICAL_COUNT], detached: &[CJ]) -> Vec<(CJ, String)> {
    let mut out = Vec::new();
    let name = |i: usize| skeleton.joints[i].name.as_str();
    let j = |c: CJ| s[c.index()].joint();
    let anc = |a: usize, b: usize| topo.is_ancestor_or_self(a, b);
    let below = |a: usize, b: usize| a != b && anc(a, b);
    let derived = |c: CJ| matches!(s[c.index()], Source::Derived { .. });
    let free = |c: CJ| detached.contains(&c);
    for c in CJ::ALL {
        if s[c.index()].joint() >= skeleton.len() {
            out.push((c, format!("{c}: joint index out of range")));
        }
    }
    if !out.is_empty() {
        return out;
    }
    let hips = j(CJ::Hips);
    if derived(CJ::Hips) {
        out.push((CJ::Hips, "hips must be a joint, not a derived point".into()));
    }
    for c in CJ::ALL.into_iter().skip(1) {
        if !free(c) && !anc(hips, j(c)) {
            out.push((c, format!("{c} ({}) is not below the hips ({})", name(j(c)), name(hips))));
        }
    }
    let mut order = |upper: CJ, lower: CJ, strict: bool| {
        if free(upper) || free(lower) {
            return;
        }
        let (a, b) = (j(upper), j(lower));
        let ok = if strict { below(a, b) } else { anc(a, b) && (a != b || derived(lower)) };
        if !ok {
            out.push((lower, format!("{lower} ({}) is not below {upper} ({})", name(b), name(a))));
        }
    };
    order(CJ::Hips, CJ::LowerSpine, false);
    order(CJ::LowerSpine, CJ::UpperSpine, true);
    order(CJ::UpperSpine, CJ::Neck, true);
    order(CJ::Neck, CJ::Head, false);
    for (sh, el, wr, ha) in [
        (CJ::LeftShoulder, CJ::LeftElbow, CJ::LeftWrist, CJ::LeftHand),
        (CJ::RightShoulder, CJ::RightElbow, CJ::RightWrist, CJ::RightHand),
    ] {
        order(sh, el, true);
        order(el, wr, true);
        order(wr, ha, false);
    }
    for (kn, an, ft) in [(CJ::LeftKnee, CJ::LeftAnkle, CJ::LeftFoot), (CJ::RightKnee, CJ::RightAnkle, CJ::RightFoot)] {
        order(kn, an, true);
        order(an, ft, false);
    }
    // Limbs on separate branches, the trunk on none of them.
    let limb_roots = [CJ::LeftShoulder, CJ::RightShoulder, CJ::LeftKnee, CJ::RightKnee];
    for (i, &a) in limb_roots.iter().enumerate() {
        for &b in &limb_roots[i + 1..] {
            if anc(j(a), j(b)) || anc(j(b), j(a)) {
                out.push((b, format!("{a} ({}) and {b} ({}) are on the same chain", name(j(a)), name(j(b)))));
            }
        }
        for t in [CJ::UpperSpine, CJ::Neck, CJ::Head] {
            if anc(j(a), j(t)) {
                out.push((t, format!("{t} ({}) is inside the limb of {a} ({})", name(j(t)), name(j(a)))));
            }
        }
    }
    for (i, a) in CJ::ALL.into_iter().enumerate() {
        for b in CJ::ALL.into_iter().skip(i + 1) {
            if s[a.index()] == s[b.index()] {
                out.push((b, format!("{a} and {b} have the same source ({})", s[a.index()].describe(skeleton))));
            }
        }
    }
    out
}

enum Verdict {
    Agree(String),
    Swapped(String),
    Conflict(String),
    Inconclusive(String),
}

/// Lateral separations in one pose along the body's left axis: (thighs, shoulders, threshold).
///
/// Points are world positions, pairs ordered [left, right] under the hypothesis being tested;
/// a missing ankle or foot (a limb that could not be read) is skipped.
fn lateral(
    up: Vec3,
    hips: Vec3,
    head: Vec3,
    thigh: [Vec3; 2],
    knee: [Vec3; 2],
    ankle: [Option<Vec3>; 2],
    foot: [Option<Vec3>; 2],
    shoulder: [Vec3; 2],
) -> Result<(f32, f32, f32), String> {
    let ankles: Vec<Vec3> = ankle.iter().flatten().copied().collect();
    if ankles.is_empty() {
        return Err("no ankle to stand on".into());
    }
    let low = ankles.iter().copied().sum::<Vec3>() / ankles.len() as f32;
    let leg = ankles.iter().map(|a| hips.distance(*a)).sum::<f32>() / ankles.len() as f32;
    if !(leg.is_finite() && leg > 0.0) {
        return Err("the ankles coincide with the hips".into());
    }
    if (head - hips).dot(up) < 0.15 * leg || (hips - low).dot(up) < 0.5 * leg {
        return Err("the pose is not upright along the up axis".into());
    }
    // Knees bend forward, whatever the motion: the knee's offset from the thigh–ankle line is
    // the most reliable forward. The toes are the fallback for straight legs; alone they mislead
    // in runs and dashes, where a swinging foot points down and back.
    let mut bend = Vec3::ZERO;
    for ((t, k), a) in thigh.iter().zip(&knee).zip(&ankle) {
        if let Some(a) = a {
            bend += *k - (*t + *a) * 0.5;
        }
    }
    let bend = bend - up * bend.dot(up);
    let forward = if bend.length() >= 0.05 * leg {
        bend
    } else {
        let mut toes = Vec3::ZERO;
        for (a, f) in ankle.iter().zip(&foot) {
            if let (Some(a), Some(f)) = (a, f) {
                toes += *f - *a;
            }
        }
        toes - up * toes.dot(up)
    };
    if forward.length() < 0.05 * leg {
        return Err("neither knees nor feet show a forward direction".into());
    }
    let left = up.cross(forward).normalize();
    Ok(((thigh[0] - thigh[1]).dot(left), (shoulder[0] - shoulder[1]).dot(left), 0.02 * leg))
}

struct Probe {
    hips: Source,
    head: Source,
    thigh: [Source; 2],
    knee: [Source; 2],
    ankle: [Option<Source>; 2],
    foot: [Option<Source>; 2],
    shoulder: [Source; 2],
}

impl Probe {
    fn measure(&self, world: &[Affine3A], up: Vec3) -> Result<(f32, f32, f32), String> {
        let p = |s: &Source| s.point(world);
        let pair = |s: &[Source; 2]| [p(&s[0]), p(&s[1])];
        let opt = |s: &[Option<Source>; 2]| [s[0].map(|x| p(&x)), s[1].map(|x| p(&x))];
        lateral(up, p(&self.hips), p(&self.head), pair(&self.thigh), pair(&self.knee), opt(&self.ankle), opt(&self.foot), pair(&self.shoulder))
    }
}

/// The thigh point used for sides: the knee's parent joint (the leg's root).
fn thigh_of(topo: &Topology, knee: &Source) -> Source {
    let k = knee.joint();
    Source::Joint(topo.parent[k].unwrap_or(k))
}

fn side_verdict(s: &[Source; CANONICAL_COUNT], topo: &Topology, poses: &[(&str, &[Affine3A])], up: Vec3) -> Verdict {
    let g = |c: CJ| s[c.index()];
    let probe = Probe {
        hips: g(CJ::Hips),
        head: g(CJ::Head),
        thigh: [thigh_of(topo, &g(CJ::LeftKnee)), thigh_of(topo, &g(CJ::RightKnee))],
        knee: [g(CJ::LeftKnee), g(CJ::RightKnee)],
        ankle: [Some(g(CJ::LeftAnkle)), Some(g(CJ::RightAnkle))],
        foot: [Some(g(CJ::LeftFoot)), Some(g(CJ::RightFoot))],
        shoulder: [g(CJ::LeftShoulder), g(CJ::RightShoulder)],
    };
    // Every conclusive pose votes, and a side needs a clear majority: one odd pose must not decide.
    let mut why = Vec::new();
    let (mut agree, mut swapped, mut conflict) = (Vec::new(), Vec::new(), Vec::new());
    for (label, world) in poses {
        match probe.measure(world, up) {
            Err(e) => why.push(format!("{label}: {e}")),
            Ok((dl, da, thr)) => {
                let legs = if dl > thr { 1 } else if dl < -thr { -1 } else { 0 };
                let arms = if da > thr { 1 } else if da < -thr { -1 } else { 0 };
                match (legs, arms) {
                    (0, 0) => why.push(format!("{label}: left and right limbs are not apart sideways")),
                    (1, 1) | (1, 0) | (0, 1) => agree.push(label.to_string()),
                    (-1, -1) | (-1, 0) | (0, -1) => swapped.push(label.to_string()),
                    _ => conflict.push(format!("{label} (legs and arms disagree)")),
                }
            }
        }
    }
    let (a, s, c) = (agree.len(), swapped.len(), conflict.len());
    if a > s + c {
        return Verdict::Agree(agree.join(", "));
    }
    if s > a + c {
        return Verdict::Swapped(swapped.join(", "));
    }
    if a + s + c > 0 {
        let mut all = conflict;
        all.extend(agree.into_iter().map(|l| format!("{l} (agrees)")));
        all.extend(swapped.into_iter().map(|l| format!("{l} (swapped)")));
        return Verdict::Conflict(format!("no clear majority of poses: {}", all.join(", ")));
    }
    if why.is_empty() {
        why.push("no reference pose".into());
    }
    Verdict::Inconclusive(why.join("; "))
}

/// A mirrored pair of sibling limbs at joint `at`.
#[derive(Clone, Copy)]
struct Pair {
    at: usize,
    a: usize,
    b: usize,
    len: f64,
}

fn mirrored_pairs(topo: &Topology) -> Vec<Pair> {
    let min_len = PAIR_MIN_FRACTION * topo.extent;
    let mut out = Vec::new();
    for (at, kids) in topo.children.iter().enumerate() {
        let mut best: Option<Pair> = None;
        for (i, &a) in kids.iter().enumerate() {
            for &b in &kids[i + 1..] {
                let (la, lb) = (topo.limb_len(a), topo.limb_len(b));
                let (sa, sb) = (topo.size[a], topo.size[b]);
                let len = la.min(lb);
                let similar_size = sa.abs_diff(sb) as f64 <= (0.25 * sa.max(sb) as f64).max(1.0);
                if len >= min_len && len >= PAIR_LENGTH_RATIO * la.max(lb) && similar_size && best.is_none_or(|p| len > p.len) {
                    best = Some(Pair { at, a, b, len });
                }
            }
        }
        out.extend(best);
    }
    out
}

/// The child of `at` on the way down to `below`.
fn child_towards(topo: &Topology, at: usize, below: usize) -> Option<usize> {
    topo.path_down(at, below).first().copied()
}

enum Kind {
    Arm,
    Leg,
}

const ALL_ROLES: [usize; 4] = [0, 1, 2, 3];

/// Roles along one limb: arm = [shoulder, elbow, wrist, hand], leg = [thigh, knee, ankle, foot].
struct Limb {
    roles: [Option<Source>; 4],
    /// Problems with the roles (indices into `roles`) they leave without a source.
    problems: Vec<(Vec<usize>, String)>,
    name_side: Option<Side>,
}

fn analyze_limb(skeleton: &Skeleton, topo: &Topology, base: usize, child: usize, kind: Kind) -> Limb {
    let name = |i: usize| skeleton.joints[i].name.as_str();
    let leaf = topo.far_leaf[child];
    let mut path = topo.path_down(base, leaf);
    if path.is_empty() {
        path.push(child);
    }
    let (left, right) = path.iter().fold((0, 0), |(l, r), &j| match names::side_of(&skeleton.joints[j].name) {
        Some(Side::Left) => (l + 1, r),
        Some(Side::Right) => (l, r + 1),
        None => (l, r),
    });
    let name_side = if left > 0 && right * 3 <= left { Some(Side::Left) } else if right > 0 && left * 3 <= right { Some(Side::Right) } else { None };
    let mut limb = Limb { roles: [None; 4], problems: Vec::new(), name_side };
    // Joints at the same place as their parent (CMU's LHipJoint, lhand, zero-offset collars) add no
    // bone; keep the upper one.
    let chain: Vec<usize> = path.iter().copied().filter(|&j| topo.off_len[j] >= topo.eps).collect();
    let (what, mid, far) = match kind {
        Kind::Arm => ("arm", "elbow", "wrist"),
        Kind::Leg => ("leg", "knee", "ankle"),
    };
    let start = name(child);
    if chain.is_empty() {
        limb.problems.push((ALL_ROLES.to_vec(), format!("the {what} starting at {start} has no bones")));
        return limb;
    }
    let segs: Vec<f64> = chain.iter().map(|&j| topo.off_len[j]).collect();
    let tip = topo.end_len[leaf];
    let longest = segs.iter().copied().fold(tip, f64::max);
    let thr = LONG_BONE_FRACTION * longest;
    if tip >= thr {
        limb.problems.push((ALL_ROLES.to_vec(), format!("the {what} starting at {start} ends in a long End Site: no {far} joint")));
        return limb;
    }
    let Some(k) = segs.iter().rposition(|&s| s >= thr) else {
        limb.problems.push((ALL_ROLES.to_vec(), format!("the {what} starting at {start} has no long bone")));
        return limb;
    };
    if k == 0 {
        limb.problems.push((ALL_ROLES.to_vec(), format!("the {what} starting at {start}: no {mid} joint before {}", name(chain[0]))));
        return limb;
    }
    let ratio = segs[k - 1] / segs[k];
    if !(LIMB_RATIO.0..=LIMB_RATIO.1).contains(&ratio) {
        limb.problems.push((ALL_ROLES.to_vec(), format!(
            "the {what} starting at {start}: bones {} → {} → {} ({:.3}, {:.3}) do not look like a {what}",
            name(chain.get(k.wrapping_sub(2)).copied().unwrap_or(base)),
            name(chain[k - 1]),
            name(chain[k]),
            segs[k - 1],
            segs[k]
        )));
        return limb;
    }
    limb.roles[1] = Some(Source::Joint(chain[k - 1]));
    limb.roles[2] = Some(Source::Joint(chain[k]));
    if k >= 2 {
        limb.roles[0] = Some(Source::Joint(chain[k - 2]));
    } else if matches!(kind, Kind::Arm) {
        limb.problems.push((vec![0], format!("the arm starting at {start}: no shoulder joint before the elbow {}", name(chain[k - 1]))));
    }
    let min_tip = match kind {
        Kind::Arm => 0.1,
        Kind::Leg => 0.15,
    } * segs[k];
    limb.roles[3] = if let Some(&next) = chain.get(k + 1) {
        Some(Source::Joint(next))
    } else if tip >= min_tip {
        skeleton.joints[leaf].end_site.map(|o| Source::Derived { from: leaf, offset: to_f32(o), how: Derivation::EndSite })
    } else {
        match kind {
            Kind::Arm => resolve_spec(
                skeleton,
                topo,
                &SourceSpec::Table(super::canonical::SpecTable {
                    at: None,
                    offset: None,
                    end_site: None,
                    extend: Some(skeleton.joints[chain[k]].name.clone()),
                    factor: None,
                }),
            )
            .ok(),
            Kind::Leg => {
                limb.problems.push((vec![3], format!("the leg starting at {start}: no toe joint or End Site beyond the ankle {}", name(chain[k]))));
                None
            }
        }
    };
    limb
}

fn limb_ids() -> Vec<CJ> {
    CJ::ALL.into_iter().filter(|j| j.side().is_some()).collect()
}

/// The name-free mapping: mirrored limb pairs, bone lengths, side words, geometry.
fn heuristic(skeleton: &Skeleton, topo: &Topology, poses: &[(&str, &[Affine3A])], up: Vec3) -> Partial {
    let mut p = Partial::new("heuristic", 0.9);
    let name = |i: usize| skeleton.joints[i].name.as_str();
    if topo.extent <= 0.0 {
        p.problems.push((CJ::ALL.to_vec(), "every offset is zero: the hierarchy has no shape to read".into()));
        return p;
    }
    let pairs = mirrored_pairs(topo);
    let (best, nested) = legs_and_arms(skeleton, topo, &pairs, poses, up);
    let Some((legs, arms, _)) = best else {
        p.problems.push((
            CJ::ALL.to_vec(),
            format!("found {} mirrored limb pair(s); need two (legs and arms) to read the hierarchy", pairs.len()),
        ));
        return p;
    };
    let hips = if nested { legs.at } else { topo.lca(legs.at, arms.at).unwrap_or(legs.at) };
    let chest = arms.at;
    if !nested {
        p.notes.push(format!("legs ({}, {}) and arms ({}, {}) branch on separate chains", name(legs.a), name(legs.b), name(arms.a), name(arms.b)));
        p.confidence -= 0.1;
    }
    p.set(CJ::Hips, Some(Source::Joint(hips)));
    p.set(CJ::UpperSpine, Some(Source::Joint(chest)));

    lower_spine(&mut p, skeleton, topo, hips, chest);

    neck_and_head(&mut p, skeleton, topo, chest, arms);

    let leg_limbs = [analyze_limb(skeleton, topo, hips, legs.a, Kind::Leg), analyze_limb(skeleton, topo, hips, legs.b, Kind::Leg)];
    let arm_limbs = [analyze_limb(skeleton, topo, chest, arms.a, Kind::Arm), analyze_limb(skeleton, topo, chest, arms.b, Kind::Arm)];
    let leg_ids = [[CJ::LeftKnee, CJ::LeftAnkle, CJ::LeftFoot], [CJ::RightKnee, CJ::RightAnkle, CJ::RightFoot]];
    let arm_ids = [
        [CJ::LeftShoulder, CJ::LeftElbow, CJ::LeftWrist, CJ::LeftHand],
        [CJ::RightShoulder, CJ::RightElbow, CJ::RightWrist, CJ::RightHand],
    ];
    // Limb problems are attributed to the limb's joints (re-labelled below if sides swap).
    // Legs' role 0 (thigh) is not canonical: leg ids are knee, ankle, foot for roles 1, 2, 3.
    for (l, ids) in leg_limbs.iter().zip(&leg_ids) {
        for (roles, msg) in &l.problems {
            p.problems.push((roles.iter().filter(|&&r| r > 0).map(|&r| ids[r - 1]).collect(), msg.clone()));
        }
    }
    for (l, ids) in arm_limbs.iter().zip(&arm_ids) {
        for (roles, msg) in &l.problems {
            p.problems.push((roles.iter().map(|&r| ids[r]).collect(), msg.clone()));
        }
    }

    let (legs_swapped, arms_swapped) = sides(&mut p, topo, poses, up, hips, &leg_limbs, &arm_limbs);
    let legs_order = if legs_swapped == Some(true) { [1, 0] } else { [0, 1] };
    let arms_order = if arms_swapped == Some(true) { [1, 0] } else { [0, 1] };
    for (slot, &li) in legs_order.iter().enumerate() {
        for (r, id) in leg_ids[slot].iter().enumerate() {
            p.set(*id, leg_limbs[li].roles[r + 1]);
        }
    }
    for (slot, &ai) in arms_order.iter().enumerate() {
        for (r, id) in arm_ids[slot].iter().enumerate() {
            p.set(*id, arm_limbs[ai].roles[r]);
        }
    }
    // Problems were recorded against the limbs' a/b order; re-label them to the chosen sides.
    if legs_swapped == Some(true) || arms_swapped == Some(true) {
        for c in p.problems.iter_mut().flat_map(|(js, _)| js.iter_mut()) {
            let is_leg = matches!(c, CJ::LeftKnee | CJ::RightKnee | CJ::LeftAnkle | CJ::RightAnkle | CJ::LeftFoot | CJ::RightFoot);
            let is_arm = c.side().is_some() && !is_leg;
            if (is_leg && legs_swapped == Some(true)) || (is_arm && arms_swapped == Some(true)) {
                *c = c.mirror();
            }
        }
    }
    p
}

/// The heuristic's first phase: which mirrored pair is the legs and which the arms, and whether
/// the arms' pair sits inside a leg joint's third branch (`nested`: hips → spine → chest → arms)
/// rather than on a sibling branch.
fn legs_and_arms(skeleton: &Skeleton, topo: &Topology, pairs: &[Pair], poses: &[(&str, &[Affine3A])], up: Vec3) -> (Option<(Pair, Pair, f64)>, bool) {
    // Legs contain the arms' pair in their joint's third branch (hips → spine → chest → arms).
    let mut best: Option<(Pair, Pair, f64)> = None;
    for legs in pairs {
        for arms in pairs {
            if legs.at == arms.at || !topo.is_ancestor_or_self(legs.at, arms.at) {
                continue;
            }
            let via = child_towards(topo, legs.at, arms.at);
            if via == Some(legs.a) || via == Some(legs.b) {
                continue;
            }
            let score = legs.len + arms.len;
            if best.is_none_or(|b| score > b.2) {
                best = Some((*legs, *arms, score));
            }
        }
    }
    let nested = best.is_some();
    if best.is_none() {
        // Legs and arms on sibling branches (Hips → Pelvis → legs, Hips → Spine → arms): tell
        // them apart by limb words, then height in a pose, then length.
        for x in pairs {
            for y in pairs {
                let inside = |p: &Pair, j: usize| topo.is_ancestor_or_self(p.a, j) || topo.is_ancestor_or_self(p.b, j);
                if x.at >= y.at || inside(x, y.at) || inside(y, x.at) || topo.is_ancestor_or_self(x.at, y.at) || topo.is_ancestor_or_self(y.at, x.at) {
                    continue;
                }
                let score = x.len + y.len;
                if best.is_none_or(|b| score > b.2) {
                    let words = |p: &Pair| -> i32 {
                        let mut s = 0;
                        for j in 0..skeleton.len() {
                            if topo.is_ancestor_or_self(p.a, j) || topo.is_ancestor_or_self(p.b, j) {
                                s += names::limb_score(&skeleton.joints[j].name);
                            }
                        }
                        s
                    };
                    let height = |p: &Pair| -> Option<f32> {
                        let (_, world) = poses.first()?;
                        let tip = |c: usize| Vec3::from(world[topo.far_leaf[c]].translation).dot(up);
                        Some(tip(p.a) + tip(p.b))
                    };
                    let x_is_legs = match words(x).cmp(&words(y)) {
                        std::cmp::Ordering::Greater => true,
                        std::cmp::Ordering::Less => false,
                        std::cmp::Ordering::Equal => match (height(x), height(y)) {
                            (Some(hx), Some(hy)) if hx != hy => hx < hy,
                            _ => x.len >= y.len,
                        },
                    };
                    best = Some(if x_is_legs { (*x, *y, score) } else { (*y, *x, score) });
                }
            }
        }
    }
    (best, nested)
}

/// The lower spine: the joint about halfway along the rest path hips → chest, else a point
/// halfway between them.
fn lower_spine(p: &mut Partial, skeleton: &Skeleton, topo: &Topology, hips: usize, chest: usize) {
    let name = |i: usize| skeleton.joints[i].name.as_str();
    let spine = topo.path_down(hips, chest);
    let total: f64 = spine.iter().map(|&j| topo.off_len[j]).sum();
    let mut acc = 0.0;
    let mut lower: Option<(usize, f64)> = None;
    for &j in spine.iter().take(spine.len().saturating_sub(1)) {
        acc += topo.off_len[j];
        if topo.off_len[j] < topo.eps {
            continue;
        }
        let d = (acc - total / 2.0).abs();
        if lower.is_none_or(|(_, best)| d < best) {
            lower = Some((j, d));
        }
    }
    match lower {
        Some((j, _)) => p.set(CJ::LowerSpine, Some(Source::Joint(j))),
        None if total > topo.eps => {
            let v = sub3(topo.rest[chest], topo.rest[hips]);
            p.set(
                CJ::LowerSpine,
                Some(Source::Derived {
                    from: hips,
                    offset: to_f32([v[0] * 0.5, v[1] * 0.5, v[2] * 0.5]),
                    how: Derivation::Between { toward: chest, fraction: 0.5 },
                }),
            );
        }
        None => p.problems.push((vec![CJ::LowerSpine], format!("no spine between the hips {} and the chest {}", name(hips), name(chest)))),
    }
}

/// Neck and head: the chest's longest branch that is not an arm.
fn neck_and_head(p: &mut Partial, skeleton: &Skeleton, topo: &Topology, chest: usize, arms: Pair) {
    let name = |i: usize| skeleton.joints[i].name.as_str();
    let neck_root = topo.children[chest].iter().copied().filter(|&c| c != arms.a && c != arms.b).max_by(|&x, &y| topo.limb_len(x).total_cmp(&topo.limb_len(y)));
    match neck_root {
        None => {
            let msg = format!("the chest {} has no branch besides the arms", name(chest));
            p.problems.push((vec![CJ::Neck, CJ::Head], msg));
        }
        Some(n) => {
            let leaf = topo.far_leaf[n];
            let chain: Vec<usize> = topo.path_down(chest, leaf).into_iter().filter(|&j| topo.off_len[j] >= topo.eps).collect();
            match chain.first() {
                None => {
                    let msg = format!("the neck branch at {} has no bones", name(n));
                    p.problems.push((vec![CJ::Neck, CJ::Head], msg));
                }
                Some(&neck) => {
                    p.set(CJ::Neck, Some(Source::Joint(neck)));
                    let named = chain[1..].iter().copied().find(|&j| names::says_head(&skeleton.joints[j].name));
                    let head = match (named, chain.get(1)) {
                        (Some(h), _) | (None, Some(&h)) => Some(Source::Joint(h)),
                        (None, None) if topo.end_len[leaf] >= 0.25 * topo.off_len[neck] => skeleton.joints[leaf]
                            .end_site
                            .map(|o| Source::Derived { from: leaf, offset: to_f32(o), how: Derivation::EndSite }),
                        _ => None,
                    };
                    if head.is_none() {
                        p.problems.push((vec![CJ::Head], format!("nothing beyond the neck {} to use as the head", name(neck))));
                    }
                    p.set(CJ::Head, head);
                }
            }
        }
    }
}

/// Which limb of each pair is the left one: `Some(true)` when the file's second limb is; from side
/// words in the names where both limbs of a pair say opposite sides, else from the geometry of a
/// pose; `None` when neither decides.
fn sides(p: &mut Partial, topo: &Topology, poses: &[(&str, &[Affine3A])], up: Vec3, hips: usize, leg_limbs: &[Limb; 2], arm_limbs: &[Limb; 2]) -> (Option<bool>, Option<bool>) {
    let by_names = |pair: &[Limb; 2]| match (pair[0].name_side, pair[1].name_side) {
        (Some(Side::Left), Some(Side::Right)) => Some(false),
        (Some(Side::Right), Some(Side::Left)) => Some(true),
        _ => None,
    };
    let mut legs_swapped = by_names(leg_limbs);
    let mut arms_swapped = by_names(arm_limbs);
    let named = legs_swapped.is_some() && arms_swapped.is_some();
    if legs_swapped.is_none() || arms_swapped.is_none() {
        let get = |l: &Limb, i: usize| l.roles[i];
        // Knees (for the thighs), shoulders and a head are enough; a missing foot or ankle only
        // removes that limb from the forward estimate.
        let complete = leg_limbs.iter().all(|l| l.roles[1].is_some())
            && arm_limbs.iter().all(|l| l.roles[0].is_some())
            && p.sources[CJ::Head.index()].is_some();
        let mut decided = false;
        if complete {
            let knee = |l: &Limb| get(l, 1).unwrap_or(Source::Joint(0));
            let probe = Probe {
                hips: Source::Joint(hips),
                head: p.sources[CJ::Head.index()].unwrap_or(Source::Joint(hips)),
                thigh: [thigh_of(topo, &knee(&leg_limbs[0])), thigh_of(topo, &knee(&leg_limbs[1]))],
                knee: [knee(&leg_limbs[0]), knee(&leg_limbs[1])],
                ankle: [get(&leg_limbs[0], 2), get(&leg_limbs[1], 2)],
                foot: [get(&leg_limbs[0], 3), get(&leg_limbs[1], 3)],
                shoulder: [get(&arm_limbs[0], 0), get(&arm_limbs[1], 0)].map(|s| s.unwrap_or(Source::Joint(0))),
            };
            let mut why = Vec::new();
            for (label, world) in poses {
                match probe.measure(world, up) {
                    Err(e) => why.push(format!("{label}: {e}")),
                    Ok((dl, da, thr)) => {
                        let legs_geo = (dl.abs() > thr).then_some(dl < 0.0);
                        let arms_geo = (da.abs() > thr).then_some(da < 0.0);
                        if legs_swapped.is_none() {
                            legs_swapped = legs_geo;
                        }
                        if arms_swapped.is_none() {
                            arms_swapped = arms_geo;
                        }
                        if legs_swapped.is_some() && arms_swapped.is_some() {
                            p.notes.push(format!("sides decided by the geometry of the {label}"));
                            decided = true;
                            break;
                        }
                        why.push(format!("{label}: limbs not apart sideways"));
                    }
                }
            }
            if !decided && (legs_swapped.is_none() || arms_swapped.is_none()) {
                p.problems.push((limb_ids(), format!("cannot tell left from right: no side words in the names and no usable pose ({})", why.join("; "))));
            }
        } else {
            p.problems.push((limb_ids(), "left/right not decided (a limb could not be read): left/right above follow the file's limb order".into()));
        }
        if !named {
            p.confidence -= 0.1;
        }
    } else {
        p.notes.push("sides from side words in the joint names".into());
    }
    (legs_swapped, arms_swapped)
}
