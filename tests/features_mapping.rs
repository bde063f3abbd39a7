//! Canonical-joint mapping on every corpus rig, renamed rigs, overrides and failures.
//!
//! Corpus files are read from `../shared/corpus`; tests that need them skip with a message where
//! they are absent.

mod features_common;

use features_common::*;
use motionlake::features::*;
use motionlake::motion::{Joint, Skeleton, Take};

/// The 19 descriptions in canonical order, as `CanonicalMapping::describe` prints them.
fn described(m: &CanonicalMapping, s: &Skeleton) -> Vec<String> {
    m.describe(s).into_iter().map(|(_, d)| d).collect()
}

fn expect(names: &[&str]) -> Vec<String> {
    assert_eq!(names.len(), 19);
    names.iter().map(|s| s.to_string()).collect()
}

fn confirmed(m: &CanonicalMapping) -> bool {
    m.notes.iter().any(|n| n.starts_with("left/right confirmed by the geometry"))
}

const CMU_3DSMAX: [&str; 19] = [
    "Hips", "Chest", "Chest2", "Neck", "Head", "LeftShoulder", "RightShoulder", "LeftElbow", "RightElbow", "LeftWrist",
    "RightWrist", "LFingers", "RFingers", "LeftKnee", "RightKnee", "LeftAnkle", "RightAnkle", "LeftToe", "RightToe",
];
const CMU_HAHNE: [&str; 19] = [
    "Hips", "Spine", "Spine1", "Neck1", "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand",
    "RightHand", "LeftHandIndex1", "RightHandIndex1", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot", "LeftToeBase",
    "RightToeBase",
];
const GAMES105: [&str; 19] = [
    "RootJoint", "pelvis_lowerback", "lowerback_torso", "torso_head", "torso_head End Site", "lShoulder", "rShoulder",
    "lElbow", "rElbow", "lWrist", "rWrist", "lWrist End Site", "rWrist End Site", "lKnee", "rKnee", "lAnkle", "rAnkle",
    "lToeJoint", "rToeJoint",
];
const BANDAI: [&str; 19] = [
    "Hips", "Spine", "Chest", "Neck", "Head", "UpperArm_L", "UpperArm_R", "LowerArm_L", "LowerArm_R", "Hand_L", "Hand_R",
    "Hand_L + 0.4 × its bone", "Hand_R + 0.4 × its bone", "LowerLeg_L", "LowerLeg_R", "Foot_L", "Foot_R", "Toes_L", "Toes_R",
];
const ROBOT: [&str; 19] = [
    "Body", "Abdomen", "Torso_1", "Neck", "Head", "UpperArmL", "UpperArmR", "LowerArmL", "LowerArmR", "Palm2L", "Palm2R",
    "Middle1L", "Middle1R", "LowerLegL", "LowerLegR", "FootL", "FootR", "FootL + (0, 0.0032555, 0)", "FootR + (0, 0.0032555, 0)",
];
const RIGGED_FIGURE: [&str; 19] = [
    "torso_joint_1", "torso_joint_2", "torso_joint_3", "neck_joint_1", "neck_joint_2", "arm_joint_L_1", "arm_joint_R_1",
    "arm_joint_L_2", "arm_joint_R_2", "arm_joint_L_3", "arm_joint_R_3", "arm_joint_L_3 + 0.4 × its bone",
    "arm_joint_R_3 + 0.4 × its bone", "leg_joint_L_2", "leg_joint_R_2", "leg_joint_L_3", "leg_joint_R_3", "leg_joint_L_5",
    "leg_joint_R_5",
];

/// Maps `take` and checks method, the 19 names and that sides were confirmed by geometry.
fn check(label: &str, take: &Take, method: &str, names: &[&str; 19]) -> CanonicalMapping {
    let m = map_take(&take.skeleton, &take.motion, None).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert_eq!(m.method, method, "{label}");
    assert_eq!(described(&m, &take.skeleton), expect(names), "{label}");
    assert!(confirmed(&m), "{label}: sides not confirmed: {:?}", m.notes);
    m
}

#[test]
fn cmu_3dsmax_files_map_with_their_profile() {
    let Some(dir) = corpus("permissive/cmu") else { return };
    let files: Vec<_> = bvh_files(&dir).into_iter().filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("131_"))).collect();
    assert_eq!(files.len(), 3);
    for f in files {
        let m = check(&f.display().to_string(), &load_bvh(&f), "cmu-3dsmax", &CMU_3DSMAX);
        assert_eq!(m.confidence, 1.0);
    }
}

#[test]
fn cmu_hahne_files_map_with_their_profile() {
    let Some(dir) = corpus("permissive/cmu") else { return };
    let files: Vec<_> = bvh_files(&dir).into_iter().filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("16_"))).collect();
    assert_eq!(files.len(), 3);
    for f in files {
        let take = load_bvh(&f);
        let m = check(&f.display().to_string(), &take, "cmu-hahne", &CMU_HAHNE);
        // The semantic trap of this convention: LeftShoulder is the clavicle, LeftArm the shoulder.
        let s = &take.skeleton;
        assert_eq!(m.source(CanonicalJoint::LeftShoulder), Source::Joint(s.find("LeftArm").unwrap()));
        assert_eq!(m.source(CanonicalJoint::RightShoulder), Source::Joint(s.find("RightArm").unwrap()));
    }
}

#[test]
fn games105_files_map_with_their_profile() {
    let Some(dir) = corpus("permissive/games105") else { return };
    let files = bvh_files(&dir);
    assert_eq!(files.len(), 6);
    for f in files {
        // Joint order differs between files (walkF, run_forward); names must not.
        check(&f.display().to_string(), &load_bvh(&f), "games105", &GAMES105);
    }
}

#[test]
fn bandai_namco_maps_with_its_profile_using_a_motion_frame() {
    let Some(f) = corpus("bandai1/data/dataset-1_walk_normal_001.bvh") else { return };
    let take = load_bvh(&f);
    let m = check("bandai walk", &take, "bandai-namco", &BANDAI);
    assert!(m.notes.iter().any(|n| n.contains("frame 0")), "{:?}", m.notes);
    // Bones lie along local X, so the rest pose is no pose: from the skeleton alone the profile
    // still maps, but the side check stays inconclusive and confidence drops.
    let rest = map_skeleton(&take.skeleton, None).unwrap();
    assert_eq!(rest.sources, m.sources);
    assert!(rest.notes.iter().any(|n| n.contains("not checked against geometry")), "{:?}", rest.notes);
    assert!(rest.confidence < m.confidence);
}

#[test]
fn all_bandai_takes_share_one_rig() {
    let Some(dir) = corpus("bandai1/data") else { return };
    let files = bvh_files(&dir);
    assert!(files.len() > 100);
    // Hierarchy text only: decoding all 174 takes is not needed to see they share names.
    let first = hierarchy_names(&files[0]);
    for f in &files[1..] {
        assert_eq!(hierarchy_names(f), first, "{}", f.display());
    }
}

fn hierarchy_names(path: &std::path::Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    let mut words = text.split_whitespace();
    while let Some(w) = words.next() {
        match w {
            "ROOT" | "JOINT" => out.extend(words.next().map(str::to_string)),
            "MOTION" => break,
            _ => {}
        }
    }
    out
}

#[test]
fn robot_expressive_maps_with_its_profile_in_every_clip() {
    let Some(f) = corpus("permissive/gltf/RobotExpressive.glb") else { return };
    let takes = load_gltf(&f);
    assert_eq!(takes.len(), 14);
    for t in &takes {
        check(&format!("robot {}", t.clip), t, "quaternius-robot", &ROBOT);
    }
}

#[test]
fn rigged_figure_maps_by_heuristic() {
    let Some(f) = corpus("permissive/gltf/RiggedFigure.gltf") else { return };
    let takes = load_gltf(&f);
    let m = check("RiggedFigure", &takes[0], "heuristic", &RIGGED_FIGURE);
    assert!(m.notes.iter().any(|n| n.contains("side words")), "{:?}", m.notes);
    assert!(m.confidence < 1.0);
}

#[test]
fn rigged_simple_is_reported_not_guessed() {
    let Some(f) = corpus("permissive/gltf/RiggedSimple.gltf") else { return };
    let takes = load_gltf(&f);
    let e = map_take(&takes[0].skeleton, &takes[0].motion, None).unwrap_err();
    assert_eq!(e.missing.len(), 19);
    assert!(e.reason.contains("mirrored limb pair"), "{e}");
}

/// Joint indices (file order) the renamed fixtures must map to, in canonical order. Both files
/// keep their source's joint order, so these are the source rigs' indices too.
const NONSENSE_131: [usize; 19] = [0, 12, 13, 15, 16, 18, 25, 19, 26, 20, 27, 22, 29, 3, 8, 4, 9, 5, 10];
const NONSENSE_16: [usize; 19] = [0, 12, 13, 15, 16, 18, 25, 19, 26, 20, 27, 22, 29, 3, 8, 4, 9, 5, 10];

#[test]
fn renamed_rigs_map_through_structure() {
    for (file, want, original, profile) in [
        ("nonsense_cmu131.bvh", NONSENSE_131, "permissive/cmu/131_01.bvh", "cmu-3dsmax"),
        ("nonsense_cmu16.bvh", NONSENSE_16, "permissive/cmu/16_27.bvh", "cmu-hahne"),
    ] {
        let take = load_bvh(&fixture(file));
        for m in [map_skeleton(&take.skeleton, None), map_take(&take.skeleton, &take.motion, None)] {
            let m = m.unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(m.method, "heuristic", "{file}");
            let got: Vec<usize> = m.sources.iter().map(|s| match s {
                Source::Joint(j) => *j,
                other => panic!("{file}: unexpected derived source {other:?}"),
            }).collect();
            assert_eq!(got, want, "{file}: {:?}", m.describe(&take.skeleton));
            assert!(m.notes.iter().any(|n| n.starts_with("sides decided by the geometry")), "{:?}", m.notes);
        }
        // The same joints as the named rig's profile picks.
        if let Some(p) = corpus(original) {
            let named = load_bvh(&p);
            let m = map_take(&named.skeleton, &named.motion, None).unwrap();
            assert_eq!(m.method, profile);
            assert_eq!(m.sources.to_vec(), want.map(Source::Joint).to_vec(), "{original}");
        }
    }
}

/// Replaces every joint name by `j<index>`: only structure and geometry are left.
fn anonymised(s: &Skeleton) -> Skeleton {
    Skeleton { joints: s.joints.iter().enumerate().map(|(i, j)| Joint { name: format!("j{i}"), ..j.clone() }).collect() }
}

#[test]
fn heuristic_agrees_with_every_bvh_profile_on_anonymised_rigs() {
    let mut files = Vec::new();
    for d in ["permissive/cmu", "permissive/games105"] {
        if let Some(p) = corpus(d) {
            files.extend(bvh_files(&p));
        }
    }
    files.extend(corpus("bandai1/data/dataset-1_walk_normal_001.bvh"));
    for f in files {
        let take = load_bvh(&f);
        let named = map_take(&take.skeleton, &take.motion, None).unwrap();
        let anon = anonymised(&take.skeleton);
        let m = map_take(&anon, &take.motion, None).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert_eq!(m.method, "heuristic");
        for j in CanonicalJoint::ALL {
            assert_eq!(m.source(j), named.source(j), "{}: {j}", f.display());
        }
    }
}

/// Swaps Left/Right (and l/r, _L/_R) in every name.
fn mirrored_names(s: &Skeleton) -> Skeleton {
    let swap = |n: &str| -> String {
        if n.contains("Left") || n.contains("Right") {
            return n.replace("Left", "\u{1}").replace("Right", "Left").replace('\u{1}', "Right");
        }
        let b = n.as_bytes();
        match b.first() {
            Some(b'L') if b.len() > 1 && b[1].is_ascii_uppercase() => format!("R{}", &n[1..]),
            Some(b'R') if b.len() > 1 && b[1].is_ascii_uppercase() => format!("L{}", &n[1..]),
            _ => n.to_string(),
        }
    };
    Skeleton { joints: s.joints.iter().map(|j| Joint { name: swap(&j.name), ..j.clone() }).collect() }
}

#[test]
fn names_that_contradict_geometry_are_an_error() {
    let Some(f) = corpus("permissive/cmu/16_27.bvh") else { return };
    let take = load_bvh(&f);
    let swapped = mirrored_names(&take.skeleton);
    assert!(swapped.find("RightArm").unwrap() < swapped.find("LeftArm").unwrap(), "names were swapped");
    let e = map_take(&swapped, &take.motion, None).unwrap_err();
    assert!(e.reason.contains("do not lie on the body's left"), "{e}");
    assert!(e.reason.contains("trust_names"), "{e}");
    // Told to trust the names, it maps (mirrored), says so and is less confident.
    let o = MappingOverrides::from_toml("sides = \"trust_names\"").unwrap();
    let m = map_take(&swapped, &take.motion, Some(&o)).unwrap();
    assert_eq!(m.method, "cmu-hahne");
    assert!(m.confidence < 0.8, "{}", m.confidence);
    assert!(m.notes.iter().any(|n| n.contains("kept because sides")), "{:?}", m.notes);
}

#[test]
fn overrides_replace_joints_and_are_validated() {
    let Some(f) = corpus("permissive/cmu/16_27.bvh") else { return };
    let take = load_bvh(&f);
    let s = &take.skeleton;
    let o = MappingOverrides::from_toml(
        r#"
        [joints]
        left_hand = { end_site = "LeftHandIndex1" }
        right_hand = { extend = "RightHand", factor = 0.5 }
        head = { at = "Head", offset = [0.0, 1.0, 0.0] }
        "#,
    )
    .unwrap();
    let m = map_take(s, &take.motion, Some(&o)).unwrap();
    assert_eq!(m.method, "override");
    assert_eq!(m.base_method, "cmu-hahne");
    let idx = |n: &str| s.find(n).unwrap();
    assert!(matches!(m.source(CanonicalJoint::LeftHand), Source::Derived { from, how: Derivation::EndSite, .. } if from == idx("LeftHandIndex1")));
    match m.source(CanonicalJoint::RightHand) {
        Source::Derived { from, offset, how: Derivation::ExtendBone { factor } } => {
            assert_eq!(from, idx("RightHand"));
            assert_eq!(factor, 0.5);
            // Half of RightHand's own OFFSET (its forearm bone), continued beyond it.
            let o = s.joints[idx("RightHand")].offset;
            for a in 0..3 {
                assert!((offset[a] - 0.5 * o[a] as f32).abs() < 1e-5);
            }
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(m.source(CanonicalJoint::Head), Source::Derived { from: idx("Head"), offset: [0.0, 1.0, 0.0], how: Derivation::Offset });
    assert!(m.notes.iter().any(|n| n == "overridden: head, left_hand, right_hand"), "{:?}", m.notes);

    // A name the rig does not have is an error naming the joint.
    let bad = MappingOverrides::from_toml("[joints]\nleft_wrist = \"LeftPaw\"").unwrap();
    let e = map_take(s, &take.motion, Some(&bad)).unwrap_err();
    assert_eq!(e.missing, vec![CanonicalJoint::LeftWrist]);
    assert!(e.reason.contains("LeftPaw"), "{e}");
    // An override that breaks the chain is caught by the same checks as any mapping.
    let wrong = MappingOverrides::from_toml("[joints]\nleft_elbow = \"RightForeArm\"").unwrap();
    let e = map_take(s, &take.motion, Some(&wrong)).unwrap_err();
    assert!(e.missing.contains(&CanonicalJoint::LeftWrist) || e.missing.contains(&CanonicalJoint::LeftElbow), "{e}");
}

#[test]
fn override_toml_errors() {
    for (text, needle) in [
        ("[joints]\nleft_wirst = \"LeftHand\"", "unknown canonical joint 'left_wirst'"),
        ("colour = 3", "unknown field"),
        ("[joints]\nleft_hand = { end_site = \"A\", extend = \"A\" }", "exactly one"),
        ("[joints]\nleft_hand = { bone = \"A\" }", "unknown key `bone`"),
        ("[joints]\nleft_hand = { at = \"A\" }", "needs an `offset`"),
        ("[joints]\nleft_hand = { at = \"A\", offset = [1, 2] }", "three numbers"),
        ("[joints]\nleft_hand = { extend = \"A\", factor = -1 }", "positive"),
        ("[joints]\nleft_hand = [\"A\", \"B\"]", "expected a joint name or a table"),
        ("sides = \"sometimes\"", "sides"),
    ] {
        let e = MappingOverrides::from_toml(text).unwrap_err();
        assert!(e.contains(needle), "{text:?}: {e}");
    }
    let ok = MappingOverrides::from_toml("").unwrap();
    assert_eq!(ok, MappingOverrides::default());
}

/// Removes leaf joint `i` (re-indexing parents) and clears the new leaf's End Site.
fn without_leaf(s: &Skeleton, i: usize) -> Skeleton {
    let parent = s.joints[i].parent;
    let mut joints: Vec<Joint> = Vec::new();
    for (k, j) in s.joints.iter().enumerate() {
        if k == i {
            continue;
        }
        let mut j = j.clone();
        j.parent = j.parent.map(|p| if p > i { p - 1 } else { p });
        joints.push(j);
    }
    if let Some(p) = parent {
        joints[p].end_site = None;
    }
    Skeleton { joints }
}

#[test]
fn reports_exactly_what_it_cannot_map() {
    let take = load_bvh(&fixture("nonsense_cmu131.bvh"));
    // Joint 10 is the right toe (RightToe in 131_01): without it and the ankle's End Site there is
    // nothing to use as the right foot.
    let s = without_leaf(&take.skeleton, 10);
    let e = map_skeleton(&s, None).unwrap_err();
    assert_eq!(e.missing, vec![CanonicalJoint::RightFoot], "{e}");
    assert!(e.reason.contains("no toe joint or End Site beyond the ankle Vex09"), "{e}");
    // An override fills the gap.
    let o = MappingOverrides::from_toml("[joints]\nright_foot = { at = \"Vex09\", offset = [0.0, -0.4, 2.0] }").unwrap();
    let m = map_skeleton(&s, Some(&o)).unwrap();
    assert_eq!(m.method, "override");
    assert_eq!(m.base_method, "heuristic");

    // Without joints at all, or without any shape, nothing is guessed.
    let e = map_skeleton(&Skeleton::default(), None).unwrap_err();
    assert_eq!(e.missing.len(), 19);
    let flat = Skeleton { joints: take.skeleton.joints.iter().map(|j| Joint { offset: [0.0; 3], end_site: None, ..j.clone() }).collect() };
    let e = map_skeleton(&flat, None).unwrap_err();
    assert!(e.reason.contains("every offset is zero"), "{e}");
    assert!(e.to_string().contains("(missing: hips, lower_spine"), "{e}");
}

#[test]
fn sides_that_nothing_decides_are_an_error() {
    // The renamed 131 rig lying on its back (up axis = Z here): geometry cannot say left from
    // right, and the names say nothing.
    let take = load_bvh(&fixture("nonsense_cmu131.bvh"));
    let options = MapOptions { up: glam::Vec3::Z, ..MapOptions::default() };
    let e = map_with(&take.skeleton, &[rest_pose(&take.skeleton)], &options).unwrap_err();
    assert!(e.reason.contains("cannot tell left from right"), "{e}");
    assert!(e.reason.contains("not upright"), "{e}");
}

/// A Mixamo T-pose rig (cm, Y up, facing +Z), names with the `mixamorig:` namespace.
fn mixamo_rig() -> Skeleton {
    let mut joints: Vec<Joint> = Vec::new();
    let add = |name: &str, parent: Option<&str>, offset: [f64; 3], joints: &mut Vec<Joint>| {
        let parent = parent.map(|p| joints.iter().position(|j| j.name == format!("mixamorig:{p}")).unwrap());
        joints.push(Joint { name: format!("mixamorig:{name}"), parent, offset, end_site: None, channels: vec![] });
    };
    add("Hips", None, [0.0, 100.0, 0.0], &mut joints);
    add("Spine", Some("Hips"), [0.0, 10.0, 0.0], &mut joints);
    add("Spine1", Some("Spine"), [0.0, 12.0, 0.0], &mut joints);
    add("Spine2", Some("Spine1"), [0.0, 13.0, 0.0], &mut joints);
    add("Neck", Some("Spine2"), [0.0, 15.0, 0.0], &mut joints);
    add("Head", Some("Neck"), [0.0, 10.0, 0.0], &mut joints);
    add("HeadTop_End", Some("Head"), [0.0, 18.0, 0.0], &mut joints);
    for (side, x) in [("Left", 1.0), ("Right", -1.0)] {
        let j = |n: &str| format!("{side}{n}");
        add(&j("Shoulder"), Some("Spine2"), [6.0 * x, 10.0, 0.0], &mut joints);
        add(&j("Arm"), Some(&j("Shoulder")), [12.0 * x, 0.0, 0.0], &mut joints);
        add(&j("ForeArm"), Some(&j("Arm")), [27.0 * x, 0.0, 0.0], &mut joints);
        add(&j("Hand"), Some(&j("ForeArm")), [27.0 * x, 0.0, 0.0], &mut joints);
        add(&j("HandIndex1"), Some(&j("Hand")), [9.0 * x, 0.0, 2.0], &mut joints);
        add(&j("HandIndex2"), Some(&j("HandIndex1")), [4.0 * x, 0.0, 0.0], &mut joints);
        add(&j("HandMiddle1"), Some(&j("Hand")), [9.5 * x, 0.0, 0.0], &mut joints);
        add(&j("HandMiddle2"), Some(&j("HandMiddle1")), [4.5 * x, 0.0, 0.0], &mut joints);
        add(&j("UpLeg"), Some("Hips"), [9.0 * x, -6.0, 0.0], &mut joints);
        add(&j("Leg"), Some(&j("UpLeg")), [0.0, -42.0, 0.0], &mut joints);
        add(&j("Foot"), Some(&j("Leg")), [0.0, -42.0, 0.0], &mut joints);
        add(&j("ToeBase"), Some(&j("Foot")), [0.0, -8.0, 12.0], &mut joints);
        add(&j("Toe_End"), Some(&j("ToeBase")), [0.0, 0.0, 8.0], &mut joints);
    }
    // Parents first, as the model requires: every side's joints come after the trunk, in order.
    Skeleton { joints }
}

#[test]
fn mixamo_rig_maps_with_its_profile() {
    let s = mixamo_rig();
    let m = map_skeleton(&s, None).unwrap();
    assert_eq!(m.method, "mixamo");
    let want = [
        "Hips", "Spine", "Spine2", "Neck", "Head", "LeftArm", "RightArm", "LeftForeArm", "RightForeArm", "LeftHand",
        "RightHand", "LeftHandMiddle1", "RightHandMiddle1", "LeftLeg", "RightLeg", "LeftFoot", "RightFoot", "LeftToeBase",
        "RightToeBase",
    ];
    let got: Vec<String> = described(&m, &s).into_iter().map(|d| d.trim_start_matches("mixamorig:").to_string()).collect();
    assert_eq!(got, expect(&want));
    assert!(confirmed(&m), "{:?}", m.notes);
    // Without names the structure finds the same limbs (the spine midpoint rule picks Spine1).
    let anon = map_skeleton(&anonymised(&s), None).unwrap();
    for j in CanonicalJoint::ALL.into_iter().filter(|j| *j != CanonicalJoint::LowerSpine) {
        assert_eq!(anon.source(j), m.source(j), "{j}");
    }
    assert_eq!(anon.source(CanonicalJoint::LowerSpine), Source::Joint(s.find("mixamorig:Spine1").unwrap()));
}

#[test]
fn canonical_ids_are_stable() {
    let ids: Vec<&str> = CanonicalJoint::ALL.iter().map(|j| j.id()).collect();
    assert_eq!(
        ids,
        [
            "hips", "lower_spine", "upper_spine", "neck", "head", "left_shoulder", "right_shoulder", "left_elbow",
            "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand", "left_knee", "right_knee", "left_ankle",
            "right_ankle", "left_foot", "right_foot"
        ]
    );
    for (i, j) in CanonicalJoint::ALL.iter().enumerate() {
        assert_eq!(j.index(), i);
        assert_eq!(CanonicalJoint::from_id(j.id()), Some(*j));
        assert_eq!(j.mirror().mirror(), *j);
    }
    assert_eq!(CanonicalJoint::LeftKnee.mirror(), CanonicalJoint::RightKnee);
    assert_eq!(CanonicalJoint::Neck.side(), None);
    assert_eq!(CanonicalJoint::RightFoot.side(), Some(Side::Right));
    let m = CanonicalMapping {
        sources: [Source::Joint(0); 19],
        method: "m".into(),
        base_method: "m".into(),
        confidence: 0.5,
        notes: vec![],
    };
    let mut m = m;
    m.sources[4] = Source::Derived { from: 3, offset: [0.0, 1.0, 0.0], how: Derivation::EndSite };
    let json = serde_json::to_value(&m).unwrap();
    assert_eq!(json["sources"][0], serde_json::json!({"joint": 0}));
    assert_eq!(json["sources"][4], serde_json::json!({"derived": {"from": 3, "offset": [0.0, 1.0, 0.0], "how": "end_site"}}));
    assert_eq!(serde_json::to_value(CanonicalJoint::LeftHand).unwrap(), "left_hand");
    let names: Vec<&str> = builtin_profiles().iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["cmu-3dsmax", "cmu-hahne", "bandai-namco", "games105", "mixamo", "quaternius-robot"]);
}
