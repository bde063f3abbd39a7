//! Naming profiles: which joint of a known convention is which canonical joint.
//!
//! The profiles are data (`pipelines/profiles/*.toml`), compiled in, so adding a convention is a
//! new file plus one line in [`PROFILE_FILES`]. A profile only fixes names; structure and sides are
//! checked afterwards like any other mapping.

use std::collections::BTreeMap;
use std::sync::OnceLock;

use serde::Deserialize;

use super::canonical::SourceSpec;
use super::names::strip_namespace;
use crate::motion::Skeleton;

/// The shipped profiles, in the order they are tried (more specific first: Hahne and Mixamo share
/// many names, and only Hahne has `LHipJoint`).
const PROFILE_FILES: &[(&str, &str)] = &[
    ("cmu-3dsmax.toml", include_str!("../../../../pipelines/profiles/cmu-3dsmax.toml")),
    ("cmu-hahne.toml", include_str!("../../../../pipelines/profiles/cmu-hahne.toml")),
    ("bandai-namco.toml", include_str!("../../../../pipelines/profiles/bandai-namco.toml")),
    ("games105.toml", include_str!("../../../../pipelines/profiles/games105.toml")),
    ("mixamo.toml", include_str!("../../../../pipelines/profiles/mixamo.toml")),
    ("quaternius-robot.toml", include_str!("../../../../pipelines/profiles/quaternius-robot.toml")),
];

/// One naming convention, as read from its TOML file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Short name, stored as the mapping method (`cmu-hahne`).
    pub name: String,
    /// Which rigs this is, for people.
    pub description: String,
    /// Joint names that must all exist for the profile to apply.
    pub detect: Vec<String>,
    /// Canonical ids whose chain check is skipped (IK bones parented outside the limb).
    #[serde(default)]
    pub detached: Vec<String>,
    /// Choices worth knowing, copied into the mapping's notes.
    #[serde(default)]
    pub notes: Vec<String>,
    /// Canonical id → one entry or a list of alternatives, tried in order.
    pub joints: BTreeMap<String, SpecList>,
}

/// One [`SourceSpec`] or a list of alternatives.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum SpecList {
    /// Alternatives, first match wins.
    Many(Vec<SourceSpec>),
    /// A single entry.
    One(SourceSpec),
}

impl SpecList {
    /// The alternatives in order.
    pub fn alternatives(&self) -> &[SourceSpec] {
        match self {
            SpecList::One(s) => std::slice::from_ref(s),
            SpecList::Many(v) => v,
        }
    }
}

impl Profile {
    /// True when every `detect` name is a joint of the skeleton.
    pub fn matches(&self, skeleton: &Skeleton) -> bool {
        self.detect.iter().all(|n| find_joint(skeleton, n).is_some())
    }
}

/// The parsed shipped profiles. A file that fails to parse is left out (a unit test makes sure
/// none does).
pub(crate) fn builtin() -> &'static [Profile] {
    static PROFILES: OnceLock<Vec<Profile>> = OnceLock::new();
    PROFILES.get_or_init(|| PROFILE_FILES.iter().filter_map(|(_, text)| toml::from_str(text).ok()).collect())
}

/// Finds a joint by exact name, else by name without `namespace:` prefix when that is unique.
pub(crate) fn find_joint(skeleton: &Skeleton, name: &str) -> Option<usize> {
    if let Some(i) = skeleton.find(name) {
        return Some(i);
    }
    let want = strip_namespace(name);
    let mut hits = skeleton.joints.iter().enumerate().filter(|(_, j)| strip_namespace(&j.name) == want);
    match (hits.next(), hits.next()) {
        (Some((i, _)), None) => Some(i),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::canonical::CanonicalJoint;

    #[test]
    fn every_profile_parses_and_names_all_joints() {
        for (file, text) in PROFILE_FILES {
            let p: Profile = toml::from_str(text).unwrap_or_else(|e| panic!("{file}: {e}"));
            for j in CanonicalJoint::ALL {
                assert!(p.joints.contains_key(j.id()), "{file}: no entry for {j}");
            }
            for (id, list) in &p.joints {
                assert!(CanonicalJoint::from_id(id).is_some(), "{file}: unknown id {id}");
                for s in list.alternatives() {
                    s.validate().unwrap_or_else(|e| panic!("{file}: {id}: {e}"));
                }
            }
            for id in &p.detached {
                assert!(CanonicalJoint::from_id(id).is_some(), "{file}: unknown detached id {id}");
            }
        }
        assert_eq!(builtin().len(), PROFILE_FILES.len());
    }
}
