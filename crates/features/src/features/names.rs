//! Joint-name words: namespace stripping, tokenising, side words, limb words.
//!
//! Only used as evidence next to the hierarchy: a side word decides left/right when geometry
//! cannot, and a limb word breaks a tie between legs and arms.

use super::canonical::Side;

/// The name without a `namespace:` prefix (`mixamorig:LeftArm` → `LeftArm`).
pub(crate) fn strip_namespace(name: &str) -> &str {
    match name.rfind(':') {
        Some(i) => &name[i + 1..],
        None => name,
    }
}

/// Lowercase words of a name: split at separators, digits and camel-case humps
/// (`LeftUpLeg` → left, up, leg; `LHipJoint` → l, hip, joint; `arm_joint_L_1` → arm, joint, l).
pub(crate) fn tokens(name: &str) -> Vec<String> {
    let name = strip_namespace(name);
    let chars: Vec<char> = name.chars().collect();
    let mut out = Vec::new();
    let mut cur = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphabetic() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        if c.is_uppercase() && !cur.is_empty() {
            let prev = chars[i - 1];
            let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
            // A hump starts at lower→Upper, or at the last capital of a run followed by lowercase
            // ("LHip": L | Hip).
            if prev.is_lowercase() || (prev.is_uppercase() && next_lower) {
                out.push(std::mem::take(&mut cur));
            }
        }
        cur.extend(c.to_lowercase());
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    // Glued side letters as in CMU's `lhand`, `rfingers`: split only when the rest is a body word,
    // so `lowerback` or `root` stay whole.
    let mut split = Vec::with_capacity(out.len());
    for t in out {
        if t.len() > 2 && (t.starts_with('l') || t.starts_with('r')) && is_body_word(&t[1..]) {
            split.push(t[..1].to_string());
            split.push(t[1..].to_string());
        } else {
            split.push(t);
        }
    }
    split
}

const LEG_WORDS: &[&str] = &[
    "leg", "upleg", "upperleg", "lowerleg", "thigh", "hip", "knee", "shin", "calf", "foot", "ankle", "toe", "toes",
    "toebase",
];
const ARM_WORDS: &[&str] = &[
    "arm", "uparm", "upperarm", "forearm", "lowerarm", "shoulder", "elbow", "wrist", "hand", "clavicle", "collar",
    "finger", "fingers", "thumb", "palm", "index", "middle", "ring", "pinky",
];
const TRUNK_WORDS: &[&str] = &["spine", "chest", "back", "torso", "abdomen", "neck", "head", "pelvis"];

fn is_body_word(w: &str) -> bool {
    LEG_WORDS.contains(&w) || ARM_WORDS.contains(&w) || TRUNK_WORDS.contains(&w)
}

/// The side a name's words state, if exactly one side is stated.
pub(crate) fn side_of(name: &str) -> Option<Side> {
    let mut left = false;
    let mut right = false;
    for t in tokens(name) {
        match t.as_str() {
            "left" | "l" | "lft" => left = true,
            "right" | "r" | "rt" | "rgt" => right = true,
            _ => {}
        }
    }
    match (left, right) {
        (true, false) => Some(Side::Left),
        (false, true) => Some(Side::Right),
        _ => None,
    }
}

/// Leg words minus arm words in a name: positive for leg-like names, negative for arm-like ones.
pub(crate) fn limb_score(name: &str) -> i32 {
    tokens(name)
        .iter()
        .map(|t| {
            if LEG_WORDS.contains(&t.as_str()) {
                1
            } else if ARM_WORDS.contains(&t.as_str()) {
                -1
            } else {
                0
            }
        })
        .sum()
}

/// True when the name contains the word `head`.
pub(crate) fn says_head(name: &str) -> bool {
    tokens(name).iter().any(|t| t == "head")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_names() {
        assert_eq!(tokens("LeftUpLeg"), ["left", "up", "leg"]);
        assert_eq!(tokens("LHipJoint"), ["l", "hip", "joint"]);
        assert_eq!(tokens("mixamorig:LeftHandIndex1"), ["left", "hand", "index"]);
        assert_eq!(tokens("arm_joint_L_1"), ["arm", "joint", "l"]);
        assert_eq!(tokens("UpperArmL"), ["upper", "arm", "l"]);
        assert_eq!(tokens("lhand"), ["l", "hand"]);
        assert_eq!(tokens("lowerback"), ["lowerback"]);
        assert_eq!(tokens("Shoulder.R"), ["shoulder", "r"]);
    }

    #[test]
    fn sides() {
        assert_eq!(side_of("lTorso_Clavicle"), Some(Side::Left));
        assert_eq!(side_of("RThumb"), Some(Side::Right));
        assert_eq!(side_of("FootL"), Some(Side::Left));
        assert_eq!(side_of("Toes_R"), Some(Side::Right));
        assert_eq!(side_of("Hips"), None);
        assert_eq!(side_of("lowerback"), None);
        assert_eq!(side_of("RootJoint"), None);
    }
}
