//! motionlake's BVH decoder and forward kinematics against an independent reference, on every
//! real corpus file: `../shared/corpus/permissive/**/*.bvh` and `../shared/corpus/bandai1/data/*.bvh`.
//!
//! - `matches_bvh_anim_on_every_corpus_file`: the file is parsed again by the `bvh_anim` crate and
//!   posed by a deliberately plain f64 4×4-matrix FK written here
//!   (`local = T(offset, each position channel replacing its component) · R(c1) · R(c2) · R(c3)`,
//!   degrees, `world = parent_world · local`); skeleton, frame count, frame time and every joint
//!   position in every frame must agree with `decode` + `world_positions`.
//! - `bones_keep_their_length`: a joint whose local translation is constant over the take must stay
//!   at exactly that distance from its parent in every frame.
//! - `cmu_16_27_root_follows_the_file`: the root of CMU 16_27 sits where the file's first three
//!   motion values put it, read straight from the text.
//!
//! Each test skips, saying so, where the corpus is absent; under `make test` that fails it instead.

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

use motionlake_oracle::bvh_anim;
use bvh_anim::ChannelType;
use motionlake::decode::bvh::decode;
use motionlake::kinematics::world_positions;
use motionlake::limits::Limits;
use motionlake::motion::{Channel, Take};
use rayon::prelude::*;

/// Files `bvh_anim` 0.4 cannot read because of its own bugs, with the reason. Only these may skip
/// the comparison; any other `bvh_anim` failure fails the test.
const KNOWN_BVH_ANIM_FAILURES: &[(&str, &str)] = &[];

fn corpus_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus")
}

fn is_bvh(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh"))
}

/// Every corpus BVH, sorted; `None` (after saying so) when the corpus is absent.
fn corpus_files(test: &str) -> Option<Vec<PathBuf>> {
    let root = corpus_root();
    if !root.is_dir() {
        common::skip(&format!("{test}: no corpus at {}", root.display()));
        return None;
    }
    let mut files = Vec::new();
    let permissive = root.join("permissive");
    if permissive.is_dir() {
        for entry in walkdir::WalkDir::new(&permissive).sort_by_file_name() {
            let entry = entry.expect("walk permissive corpus");
            if entry.file_type().is_file() && is_bvh(entry.path()) {
                files.push(entry.into_path());
            }
        }
    } else {
        println!("{test}: note: {} is absent", permissive.display());
    }
    let bandai = root.join("bandai1/data");
    if bandai.is_dir() {
        for entry in std::fs::read_dir(&bandai).expect("read bandai1/data") {
            let path = entry.expect("bandai1/data entry").path();
            if path.is_file() && is_bvh(&path) {
                files.push(path);
            }
        }
    } else {
        println!("{test}: note: {} is absent", bandai.display());
    }
    files.sort();
    if files.is_empty() {
        common::skip(&format!("{test}: no .bvh files under {}", root.display()));
        return None;
    }
    Some(files)
}

fn short(path: &Path) -> String {
    let root = corpus_root();
    path.strip_prefix(&root).unwrap_or(path).display().to_string()
}

fn decode_file(path: &Path) -> Result<Take, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("read: {e}"))?;
    decode(&bytes, &Limits::default()).map_err(|e| format!("motionlake decode failed: {e}"))
}

// ---------------------------------------------------------------------------------------------
// The reference: bvh_anim for parsing, plain f64 matrices for posing
// ---------------------------------------------------------------------------------------------

type M4 = [[f64; 4]; 4];

const IDENTITY: M4 = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]];

fn mul(a: &M4, b: &M4) -> M4 {
    let mut m = [[0.0; 4]; 4];
    for (r, row) in m.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            *cell = (0..4).map(|k| a[r][k] * b[k][c]).sum();
        }
    }
    m
}

fn translation(t: [f64; 3]) -> M4 {
    let mut m = IDENTITY;
    m[0][3] = t[0];
    m[1][3] = t[1];
    m[2][3] = t[2];
    m
}

/// Right-handed rotation by `degrees` about axis 0 (x), 1 (y) or 2 (z).
fn rotation(axis: usize, degrees: f64) -> M4 {
    let (s, c) = degrees.to_radians().sin_cos();
    let r3 = match axis {
        0 => [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]],
        1 => [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        _ => [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
    };
    let mut m = IDENTITY;
    for r in 0..3 {
        m[r][..3].copy_from_slice(&r3[r]);
    }
    m
}

fn axis_of(c: ChannelType) -> usize {
    match c {
        ChannelType::PositionX | ChannelType::RotationX => 0,
        ChannelType::PositionY | ChannelType::RotationY => 1,
        ChannelType::PositionZ | ChannelType::RotationZ => 2,
    }
}

fn same_channel(ours: Channel, theirs: ChannelType) -> bool {
    matches!(
        (ours, theirs),
        (Channel::Xposition, ChannelType::PositionX)
            | (Channel::Yposition, ChannelType::PositionY)
            | (Channel::Zposition, ChannelType::PositionZ)
            | (Channel::Xrotation, ChannelType::RotationX)
            | (Channel::Yrotation, ChannelType::RotationY)
            | (Channel::Zrotation, ChannelType::RotationZ)
    )
}

struct RefJoint {
    name: String,
    parent: Option<usize>,
    offset: [f64; 3],
    end_site: Option<[f64; 3]>,
    channels: Vec<bvh_anim::Channel>,
}

struct Reference {
    joints: Vec<RefJoint>,
    frame_count: usize,
    frame_time: f64,
    /// `positions[frame * joints + joint]`, f64.
    positions: Vec<[f64; 3]>,
}

/// bvh_anim's `mint::Vector3<f32>` as f64 (a macro, since `mint` is not a dependency of ours).
macro_rules! vec3 {
    ($v:expr) => {{
        let v = $v;
        [v.x as f64, v.y as f64, v.z as f64]
    }};
}

/// Parses with bvh_anim (catching its panics) and poses every frame in f64.
fn reference(bytes: &[u8]) -> Result<Reference, String> {
    let parsed = catch_unwind(AssertUnwindSafe(|| bvh_anim::from_bytes(bytes)));
    let bvh = match parsed {
        Ok(Ok(bvh)) => bvh,
        Ok(Err(e)) => return Err(format!("bvh_anim error: {e}")),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "(non-string panic)".into());
            return Err(format!("bvh_anim panicked: {msg}"));
        }
    };
    let joints: Vec<RefJoint> = bvh
        .joints()
        .map(|j| {
            let d = j.data();
            RefJoint {
                name: String::from_utf8_lossy(d.name().as_bytes()).into_owned(),
                parent: d.parent_index(),
                offset: vec3!(d.offset()),
                end_site: d.end_site().map(|v| vec3!(v)),
                channels: d.channels().to_vec(),
            }
        })
        .collect();
    let mut positions = Vec::new();
    let mut world = vec![IDENTITY; joints.len()];
    let mut frame_count = 0;
    for frame in bvh.frames() {
        frame_count += 1;
        for (j, joint) in joints.iter().enumerate() {
            let mut t = joint.offset;
            let mut r = IDENTITY;
            for ch in &joint.channels {
                let v = *frame.get(ch).expect("channel index inside the frame") as f64;
                let ty = ch.channel_type();
                if ty.is_position() {
                    t[axis_of(ty)] = v;
                } else {
                    r = mul(&r, &rotation(axis_of(ty), v));
                }
            }
            let local = mul(&translation(t), &r);
            world[j] = match joint.parent {
                Some(p) => {
                    assert!(p < j, "bvh_anim parent {p} after child {j}");
                    mul(&world[p], &local)
                }
                None => local,
            };
            positions.push([world[j][0][3], world[j][1][3], world[j][2][3]]);
        }
    }
    Ok(Reference { joints, frame_count, frame_time: bvh.frame_time().as_secs_f64(), positions })
}

struct Compared {
    joints: usize,
    frames: usize,
    /// Largest position difference divided by the allowed tolerance.
    worst_ratio: f64,
    worst_abs: f64,
}

enum Outcome {
    Agree(Compared),
    Disagree(String),
    ReferenceFailed(String),
}

fn compare(path: &Path) -> Outcome {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => return Outcome::Disagree(format!("read: {e}")),
    };
    let take = match decode(&bytes, &Limits::default()) {
        Ok(t) => t,
        Err(e) => return Outcome::Disagree(format!("motionlake decode failed: {e}")),
    };
    let r = match reference(&bytes) {
        Ok(r) => r,
        Err(e) => return Outcome::ReferenceFailed(e),
    };
    match compare_take(&take, &r) {
        Ok(c) => Outcome::Agree(c),
        Err(e) => Outcome::Disagree(e),
    }
}

fn compare_take(take: &Take, r: &Reference) -> Result<Compared, String> {
    let sk = &take.skeleton;
    if sk.len() != r.joints.len() {
        return Err(format!("joint count: motionlake {} vs bvh_anim {}", sk.len(), r.joints.len()));
    }
    for (i, (ours, theirs)) in sk.joints.iter().zip(&r.joints).enumerate() {
        if ours.name != theirs.name {
            return Err(format!("joint {i} name: motionlake {:?} vs bvh_anim {:?}", ours.name, theirs.name));
        }
        if ours.parent != theirs.parent {
            return Err(format!("joint {i} ({}) parent: motionlake {:?} vs bvh_anim {:?}", ours.name, ours.parent, theirs.parent));
        }
        let close = |a: [f64; 3], b: [f64; 3]| (0..3).all(|k| (a[k] - b[k]).abs() <= 1e-6 * b[k].abs().max(1.0));
        if !close(ours.offset, theirs.offset) {
            return Err(format!("joint {i} ({}) offset: motionlake {:?} vs bvh_anim {:?}", ours.name, ours.offset, theirs.offset));
        }
        // bvh_anim keeps End Sites only on non-root joints.
        if theirs.parent.is_some() {
            let agree = match (ours.end_site, theirs.end_site) {
                (Some(a), Some(b)) => close(a, b),
                (None, None) => true,
                _ => false,
            };
            if !agree {
                return Err(format!("joint {i} ({}) end site: motionlake {:?} vs bvh_anim {:?}", ours.name, ours.end_site, theirs.end_site));
            }
        }
        let same = ours.channels.len() == theirs.channels.len()
            && ours.channels.iter().zip(&theirs.channels).all(|(a, b)| same_channel(*a, b.channel_type()));
        if !same {
            let theirs: Vec<_> = theirs.channels.iter().map(|c| c.channel_type()).collect();
            return Err(format!("joint {i} ({}) channels: motionlake {:?} vs bvh_anim {theirs:?}", ours.name, ours.channels));
        }
    }
    let frames = take.motion.frame_count();
    if frames != r.frame_count {
        return Err(format!("frame count: motionlake {frames} vs bvh_anim {}", r.frame_count));
    }
    if frames == 0 {
        return Err("no frames: nothing compared".into());
    }
    // bvh_anim keeps the frame time as whole nanoseconds.
    let ours_dt = 1.0 / take.motion.fps;
    if (ours_dt - r.frame_time).abs() > 1e-8 {
        return Err(format!("frame time: motionlake {ours_dt} vs bvh_anim {}", r.frame_time));
    }

    let world = world_positions(sk, &take.motion);
    let n = sk.len();
    if world.frame_count() != frames || world.joint_count != n {
        return Err(format!("world_positions has {} frames × {} joints", world.frame_count(), world.joint_count));
    }
    let scale = r.positions.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let tol = 1e-4 * scale + 1e-4;
    let mut worst_abs = 0.0f64;
    for f in 0..frames {
        for j in 0..n {
            let want = r.positions[f * n + j];
            let got = world.joint(f, j);
            let got = [got.x as f64, got.y as f64, got.z as f64];
            let err = (0..3).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
            if err > tol || err.is_nan() {
                return Err(format!(
                    "frame {f}, joint {j} ({}): motionlake {got:?} vs reference {want:?} (error {err:.3e}, tolerance {tol:.3e})",
                    sk.joints[j].name
                ));
            }
            worst_abs = worst_abs.max(err);
        }
    }
    Ok(Compared { joints: n, frames, worst_ratio: worst_abs / tol, worst_abs })
}

#[test]
fn matches_bvh_anim_on_every_corpus_file() {
    let Some(files) = corpus_files("matches_bvh_anim_on_every_corpus_file") else { return };
    let outcomes: Vec<(PathBuf, Outcome)> = files.par_iter().map(|p| (p.clone(), compare(p))).collect();

    let mut agreed = 0;
    let mut values = 0usize;
    let mut worst: Option<(f64, f64, String)> = None;
    let mut disagreements = Vec::new();
    let mut unexpected_reference_failures = Vec::new();
    let mut known_reference_failures = Vec::new();
    for (path, outcome) in &outcomes {
        let name = short(path);
        match outcome {
            Outcome::Agree(c) => {
                agreed += 1;
                values += c.joints * c.frames;
                if worst.as_ref().is_none_or(|w| c.worst_ratio > w.0) {
                    worst = Some((c.worst_ratio, c.worst_abs, name));
                }
            }
            Outcome::Disagree(why) => disagreements.push(format!("{name}: {why}")),
            Outcome::ReferenceFailed(why) => {
                let file_name = path.file_name().unwrap().to_string_lossy();
                match KNOWN_BVH_ANIM_FAILURES.iter().find(|(f, _)| *f == file_name) {
                    Some((_, reason)) => known_reference_failures.push(format!("{name}: {why} (known: {reason})")),
                    None => unexpected_reference_failures.push(format!("{name}: {why}")),
                }
            }
        }
    }
    println!(
        "bvh_anim oracle: {} corpus files, {agreed} agree ({values} joint positions compared), {} disagree, {} bvh_anim failures",
        outcomes.len(),
        disagreements.len(),
        known_reference_failures.len() + unexpected_reference_failures.len()
    );
    if let Some((ratio, abs, name)) = &worst {
        println!("largest difference: {abs:.3e} ({:.1}% of the tolerance) in {name}", ratio * 100.0);
    }
    for f in &known_reference_failures {
        println!("bvh_anim cannot read (not compared): {f}");
    }
    assert!(disagreements.is_empty(), "motionlake disagrees with the reference on:\n{}", disagreements.join("\n"));
    assert!(
        unexpected_reference_failures.is_empty(),
        "bvh_anim failed on files not listed in KNOWN_BVH_ANIM_FAILURES:\n{}",
        unexpected_reference_failures.join("\n")
    );
    assert!(agreed > 0, "nothing was compared");
}

// ---------------------------------------------------------------------------------------------
// Plausibility: rigid bones stay rigid
// ---------------------------------------------------------------------------------------------

struct BoneCheck {
    joints: usize,
    checked: usize,
    /// Non-root joints left out because their position channels move them.
    varying: Vec<String>,
}

fn check_bones(path: &Path) -> Result<BoneCheck, String> {
    let take = decode_file(path)?;
    let sk = &take.skeleton;
    let n = sk.len();
    let frames = take.motion.frame_count();
    if frames == 0 {
        return Err("no frames".into());
    }
    let world = world_positions(sk, &take.motion);
    let scale = world.xyz.iter().fold(0.0f32, |m, v| m.max(v.abs())) as f64;
    let t = |f: usize, j: usize| take.motion.translations[f * n + j].as_dvec3();
    let mut checked = 0;
    let mut varying = Vec::new();
    for (j, joint) in sk.joints.iter().enumerate() {
        let Some(p) = joint.parent else { continue };
        let t0 = t(0, j);
        let rest = t0.length();
        // "Constant" allows the last-digit noise of exporters that write position channels equal
        // to the OFFSET (Bandai: 5.1e-06 where the OFFSET says 0).
        let drift = (0..frames).map(|f| (t(f, j) - t0).length()).fold(0.0, f64::max);
        if drift > 1e-4 * rest + 1e-5 {
            if !joint.channels.iter().any(|c| c.is_position()) {
                return Err(format!("joint {} has no position channels but its translation drifts by {drift}", joint.name));
            }
            varying.push(joint.name.clone());
            continue;
        }
        let tol = 1e-3 * rest + 1e-6 * scale + 1e-6;
        for f in 0..frames {
            let d = (world.joint(f, j) - world.joint(f, p)).length() as f64;
            if (d - rest).abs() > tol {
                return Err(format!(
                    "frame {f}: joint {} is {d} from its parent {}, but its bone is {rest} long (tolerance {tol:.2e})",
                    joint.name, sk.joints[p].name
                ));
            }
        }
        checked += 1;
    }
    Ok(BoneCheck { joints: n, checked, varying })
}

#[test]
fn bones_keep_their_length() {
    let Some(files) = corpus_files("bones_keep_their_length") else { return };
    let results: Vec<(PathBuf, Result<BoneCheck, String>)> = files.par_iter().map(|p| (p.clone(), check_bones(p))).collect();
    let mut failures = Vec::new();
    let mut bones = 0;
    let mut varying_names = std::collections::BTreeSet::new();
    for (path, result) in &results {
        let name = short(path);
        match result {
            Ok(c) => {
                bones += c.checked;
                varying_names.extend(c.varying.iter().cloned());
                // Only joints that position channels move may be left out, and at most one per
                // file in this corpus (Bandai's Hips, below the static joint_Root), so the check
                // cannot pass by checking nothing.
                if c.checked + 1 + c.varying.len() != c.joints || c.varying.len() > 1 {
                    failures.push(format!("{name}: {} joints, {} checked, left out {:?}", c.joints, c.checked, c.varying));
                }
            }
            Err(e) => failures.push(format!("{name}: {e}")),
        }
    }
    println!(
        "bone lengths: {} files, {bones} rigid bones checked in every frame; joints left out (moving position channels): {varying_names:?}",
        results.len()
    );
    assert!(failures.is_empty(), "bone length failures:\n{}", failures.join("\n"));
}

#[test]
fn cmu_16_27_root_follows_the_file() {
    let path = corpus_root().join("permissive/cmu/16_27.bvh");
    if !path.is_file() {
        common::skip(&format!("cmu_16_27_root_follows_the_file: {} is absent", path.display()));
        return;
    }
    let text = String::from_utf8(std::fs::read(&path).unwrap()).unwrap();
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    lines.by_ref().find(|l| l.starts_with("Frame Time")).expect("a Frame Time line");
    let motion: Vec<&str> = lines.collect();
    let first_three = |line: &str| -> [f32; 3] {
        let v: Vec<f32> = line.split_whitespace().take(3).map(|t| t.parse().unwrap()).collect();
        [v[0], v[1], v[2]]
    };
    let first = first_three(motion[0]);
    let last = first_three(motion[motion.len() - 1]);
    assert_eq!(first, [-9.1874, 16.8342, -32.4243], "the file's own first frame");

    let take = decode_file(&path).unwrap();
    assert_eq!(take.skeleton.joints[0].name, "Hips");
    assert_eq!(take.skeleton.joints[0].parent, None);
    assert_eq!(take.motion.frame_count(), 244);
    assert_eq!(motion.len(), 244, "one line per frame in this file");
    assert!((take.motion.fps - 1.0 / 0.0083333).abs() < 1e-6);
    let world = world_positions(&take.skeleton, &take.motion);
    for (frame, want) in [(0, first), (243, last)] {
        let got = world.joint(frame, 0);
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() <= 1e-4, "frame {frame}: root at {got}, file says {want:?}");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The hand-written odd/ fixtures, where bvh_anim can read them
// ---------------------------------------------------------------------------------------------

/// odd/ fixtures bvh_anim 0.4 reads correctly: motionlake must agree with the reference on them.
const ODD_AGREE: &[&str] = &[
    "channels_zero.bvh",
    "hand_checked.bvh",
    "number_forms.bvh",
    "position_channels_anywhere.bvh",
    "six_channel_children.bvh",
    "wrapped_frames.bvh",
];

/// odd/ fixtures bvh_anim 0.4 gets wrong or refuses, and why (checked by hand in bvh_decode.rs).
const ODD_BEYOND_BVH_ANIM: &[(&str, &str)] = &[
    ("mixamo_names.bvh", "splits names at ':' ('mixamorig:Hips' becomes 'mixamorig')"),
    ("multiple_roots.bvh", "stops after the first ROOT, then wants MOTION"),
    ("name_with_space.bvh", "keeps only the first word of a name"),
    ("root_without_children.bvh", "overwrites the root's OFFSET with its End Site's"),
    ("short_last_frame.bvh", "is not asked: keeping the whole frames of a file cut inside its last one is our reading (checked in bvh_decode.rs)"),
    ("tabs_crlf_bom.bvh", "panics on a UTF-8 BOM ('Unexpected root')"),
    ("trailing_values.bvh", "rejects values after the last frame"),
];

#[test]
fn odd_fixtures_match_bvh_anim_where_it_can_read_them() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bvh/odd");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| is_bvh(p)).collect();
    files.sort();
    let mut problems = Vec::new();
    for path in &files {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if ODD_AGREE.contains(&name.as_str()) {
            match compare(path) {
                Outcome::Agree(c) => println!("{name}: agrees with bvh_anim ({} joints × {} frames)", c.joints, c.frames),
                Outcome::Disagree(why) => problems.push(format!("{name}: {why}")),
                Outcome::ReferenceFailed(why) => problems.push(format!("{name}: bvh_anim should read this file: {why}")),
            }
        } else if let Some((_, reason)) = ODD_BEYOND_BVH_ANIM.iter().find(|(f, _)| *f == name) {
            // Not even handed to bvh_anim: one of these makes it panic, which only adds noise.
            println!("{name}: not compared, bvh_anim {reason}");
        } else {
            problems.push(format!("{name}: new odd/ fixture; list it in ODD_AGREE or ODD_BEYOND_BVH_ANIM"));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}
