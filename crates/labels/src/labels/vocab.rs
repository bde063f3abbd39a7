//! The primitive vocabulary and label maps (granularities).
//!
//! A *primitive* is what the `labels` table stores per segment: a snake_case id such as
//! `left_step`. The ten primitives of thesis Table 4.1 are [`PRIMITIVES`]; they are the default
//! vocabulary, not a closed set: a [`LabelMap`] may name primitives of its own.
//!
//! A *label map* turns primitives into the classes one experiment trains and evaluates on (thesis
//! §4.2.1: *Walk 3*, *Walk 7*, *Mixed 3/5/6/10*). It is a TOML file:
//!
//! ```toml
//! name = "walk-3"
//! description = "Walk 3-labels: none, right step, left step"
//! classes = ["none", "right_step", "left_step"]       # ordered: class index = position
//! [primitives]                                        # every primitive the map knows → class
//! none = "none"
//! left_step = "left_step"
//! begin_left_step = "left_step"
//! reach = "ignore"                                    # `ignore`: no class, no loss, not scored
//! # other = "none"                                    # optional: class for unlisted primitives
//! [colours]                                           # optional, for classes that are not primitives
//! # shuffle = [10, 200, 30]
//! ```
//!
//! The built-in maps live in `pipelines/labels/*.toml` and are compiled in; [`LabelMap::load`]
//! takes a built-in name or a path. The reserved primitive [`IGNORE`] (written by
//! `labels corrupt --mask-boundaries`) maps to [`Target::Ignore`] in every map.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use super::LabelError;
use motionlake_viz::PRIMITIVE_COLOURS;

/// The ten motion primitives of thesis Table 4.1, in the table's (and the palette's) order.
pub const PRIMITIVES: [&str; 10] = [
    NONE,
    LEFT_STEP,
    RIGHT_STEP,
    BEGIN_LEFT_STEP,
    BEGIN_RIGHT_STEP,
    END_LEFT_STEP,
    END_RIGHT_STEP,
    REACH,
    RETRIEVE,
    TURN,
];

/// Standing, or the background class of coarser granularities.
pub const NONE: &str = "none";
/// The left foot swings: from the right foot's landing to the left foot's landing.
pub const LEFT_STEP: &str = "left_step";
/// The right foot swings: from the left foot's landing to the right foot's landing.
pub const RIGHT_STEP: &str = "right_step";
/// The first left step after standing (starts at the left foot's lift-off).
pub const BEGIN_LEFT_STEP: &str = "begin_left_step";
/// The first right step after standing (starts at the right foot's lift-off).
pub const BEGIN_RIGHT_STEP: &str = "begin_right_step";
/// The last left step before standing.
pub const END_LEFT_STEP: &str = "end_left_step";
/// The last right step before standing.
pub const END_RIGHT_STEP: &str = "end_right_step";
/// Reaching an arm out to pick or place something.
pub const REACH: &str = "reach";
/// Bringing the arm back after picking or placing.
pub const RETRIEVE: &str = "retrieve";
/// Turning while standing: a step-like event with a large heading change and little travel.
pub const TURN: &str = "turn";
/// Reserved primitive for frames that carry no label information (masked boundaries): never a
/// class, zero loss in training, excluded from evaluation.
pub const IGNORE: &str = "ignore";

/// The label map used when none is given: the ten primitives as ten classes (*Mixed 10*).
pub const DEFAULT_MAP: &str = "mixed-10";

/// The built-in maps: (name, TOML text), from `pipelines/labels/`.
pub const BUILTIN_MAPS: &[(&str, &str)] = &[
    ("walk-3", include_str!("../../../../pipelines/labels/walk-3.toml")),
    ("walk-7", include_str!("../../../../pipelines/labels/walk-7.toml")),
    ("mixed-3", include_str!("../../../../pipelines/labels/mixed-3.toml")),
    ("mixed-5", include_str!("../../../../pipelines/labels/mixed-5.toml")),
    ("mixed-6", include_str!("../../../../pipelines/labels/mixed-6.toml")),
    ("mixed-10", include_str!("../../../../pipelines/labels/mixed-10.toml")),
];

/// Colours for classes that are neither primitives nor coloured by their map (Okabe–Ito-like,
/// then greys are avoided because grey means unlabelled).
const FALLBACK_COLOURS: [[u8; 3]; 8] = [
    [0, 158, 115],
    [204, 121, 167],
    [86, 180, 233],
    [230, 159, 0],
    [0, 114, 178],
    [213, 94, 0],
    [240, 228, 66],
    [120, 60, 160],
];

/// Where a primitive goes under a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Target {
    /// The class with this index in [`LabelMap::classes`].
    Class(usize),
    /// No class: the frames are excluded from loss and metrics.
    Ignore,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMap {
    name: String,
    description: String,
    classes: Vec<String>,
    primitives: BTreeMap<String, String>,
    #[serde(default)]
    other: Option<String>,
    #[serde(default)]
    colours: BTreeMap<String, [u8; 3]>,
}

/// A granularity: ordered classes and the class of every primitive it knows.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelMap {
    /// Short name (`walk-3`); built-in maps are loaded by it.
    pub name: String,
    /// One line for people.
    pub description: String,
    /// Class names; a class's index is its position (the model's output channel).
    pub classes: Vec<String>,
    mapping: BTreeMap<String, Target>,
    other: Option<Target>,
    colours: Vec<[u8; 3]>,
}

/// True for a snake_case id: lowercase ASCII letters, digits and `_`, starting with a letter.
pub fn is_id(s: &str) -> bool {
    s.chars().next().is_some_and(|c| c.is_ascii_lowercase())
        && s.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
}

impl LabelMap {
    /// The class of each class in a mirror image: a class whose name says `left` becomes the one
    /// that says `right` instead, and the other way round, where the map has it; every other class
    /// is its own mirror. Training mirrors takes with it (left/right augmentation).
    pub fn mirror_classes(&self) -> Vec<usize> {
        self.classes_swapping(&[("left", "right")])
    }

    /// The class of each class in a take played backwards: `begin` and `end` trade places, and so
    /// do `reach` and `retrieve` (an arm reaching out, reversed, is one coming back); a step keeps
    /// its foot (the same foot swings, backwards). Training reverses takes with it.
    pub fn reverse_classes(&self) -> Vec<usize> {
        self.classes_swapping(&[("begin", "end"), ("reach", "retrieve")])
    }

    /// The class of each class when the legs stand still: every class a step or `turn` maps to
    /// becomes the class of `none` (unless `none` maps there too); arm classes (`reach`,
    /// `retrieve`) keep theirs. Identity where the map has no class for `none`. Training holds
    /// the legs of some takes with it, so that an upper body that moves is not read as a step.
    pub fn still_classes(&self) -> Vec<usize> {
        let class_of = |p: &str| match self.map(p) {
            Some(Target::Class(c)) => Some(c),
            _ => None,
        };
        let identity: Vec<usize> = (0..self.classes.len()).collect();
        let Some(none) = class_of(NONE) else { return identity };
        let legs = [LEFT_STEP, RIGHT_STEP, BEGIN_LEFT_STEP, BEGIN_RIGHT_STEP, END_LEFT_STEP, END_RIGHT_STEP, TURN];
        let moving: Vec<usize> = legs.iter().filter_map(|p| class_of(p)).collect();
        identity.into_iter().map(|c| if moving.contains(&c) { none } else { c }).collect()
    }

    /// Each class mapped to the class whose name has every `_`-separated word of a pair replaced
    /// by the pair's other word, where the map has such a class; else to itself.
    fn classes_swapping(&self, pairs: &[(&str, &str)]) -> Vec<usize> {
        let swap = |name: &str| -> String {
            name.split('_')
                .map(|w| pairs.iter().find_map(|&(a, b)| if w == a { Some(b) } else if w == b { Some(a) } else { None }).unwrap_or(w))
                .collect::<Vec<_>>()
                .join("_")
        };
        (0..self.classes.len())
            .map(|c| {
                let other = swap(&self.classes[c]);
                self.classes.iter().position(|k| *k == other).unwrap_or(c)
            })
            .collect()
    }

    /// Parses and checks a map; `origin` names the file in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<LabelMap, LabelError> {
        let bad = |message: String| LabelError::Map { origin: origin.to_string(), message };
        let raw: RawMap = toml::from_str(text).map_err(|e| bad(crate::limits::clip_lines(&e.to_string(), 160, 12)))?;
        if raw.classes.is_empty() {
            return Err(bad("`classes` is empty".into()));
        }
        let mut index = BTreeMap::new();
        for (i, c) in raw.classes.iter().enumerate() {
            if !is_id(c) {
                return Err(bad(format!("class '{c}' is not a snake_case id (a-z, 0-9, _)")));
            }
            if c == IGNORE {
                return Err(bad(format!("'{IGNORE}' is reserved and cannot be a class; map primitives to it instead")));
            }
            if index.insert(c.as_str(), i).is_some() {
                return Err(bad(format!("class '{c}' is listed twice")));
            }
        }
        let target = |what: &str, class: &str| -> Result<Target, LabelError> {
            if class == IGNORE {
                return Ok(Target::Ignore);
            }
            index.get(class).map(|&i| Target::Class(i)).ok_or_else(|| {
                bad(format!("{what} maps to '{class}', which is not one of the classes [{}] nor '{IGNORE}'", raw.classes.join(", ")))
            })
        };
        let mut mapping = BTreeMap::new();
        for (primitive, class) in &raw.primitives {
            if !is_id(primitive) {
                return Err(bad(format!("primitive '{primitive}' is not a snake_case id (a-z, 0-9, _)")));
            }
            if primitive == IGNORE {
                return Err(bad(format!("'{IGNORE}' is reserved and always ignored; do not list it")));
            }
            mapping.insert(primitive.clone(), target(&format!("primitive '{primitive}'"), class)?);
        }
        let other = raw.other.as_deref().map(|c| target("`other`", c)).transpose()?;
        for name in raw.colours.keys() {
            if !index.contains_key(name.as_str()) {
                return Err(bad(format!("[colours] names '{name}', which is not a class")));
            }
        }
        let mut fallback = FALLBACK_COLOURS.iter().cycle();
        let colours = raw
            .classes
            .iter()
            .map(|c| {
                raw.colours
                    .get(c)
                    .copied()
                    .or_else(|| PRIMITIVE_COLOURS.iter().find(|(n, _)| n == c).map(|(_, rgb)| *rgb))
                    .unwrap_or_else(|| *fallback.next().unwrap_or(&[0, 0, 0]))
            })
            .collect();
        Ok(LabelMap { name: raw.name, description: raw.description, classes: raw.classes, mapping, other, colours })
    }

    /// A built-in map by name (see [`BUILTIN_MAPS`]).
    pub fn builtin(name: &str) -> Result<LabelMap, LabelError> {
        let (_, text) = BUILTIN_MAPS.iter().find(|(n, _)| *n == name).ok_or_else(|| LabelError::Map {
            origin: name.to_string(),
            message: format!("no built-in label map '{name}' (built-in: {})", builtin_names().join(", ")),
        })?;
        LabelMap::from_toml(text, &format!("pipelines/labels/{name}.toml"))
    }

    /// A built-in map name, or else the path of a map TOML file.
    pub fn load(spec: &str) -> Result<LabelMap, LabelError> {
        if BUILTIN_MAPS.iter().any(|(n, _)| *n == spec) {
            return LabelMap::builtin(spec);
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(LabelError::Map {
                origin: spec.to_string(),
                message: format!("neither a built-in label map ({}) nor an existing file", builtin_names().join(", ")),
            });
        }
        let text = crate::config::read_settings_file(path).map_err(|message| LabelError::Io { path: path.to_path_buf(), message })?;
        LabelMap::from_toml(&text, spec)
    }

    /// The target of a primitive, `None` when the map does not know it (and has no `other`).
    pub fn map(&self, primitive: &str) -> Option<Target> {
        if primitive == IGNORE {
            return Some(Target::Ignore);
        }
        self.mapping.get(primitive).copied().or(self.other)
    }

    /// Whether a primitive is acceptable under this map (listed, `ignore`, or covered by `other`).
    pub fn knows(&self, primitive: &str) -> bool {
        self.map(primitive).is_some()
    }

    /// The primitives the map lists, sorted.
    pub fn primitives(&self) -> impl Iterator<Item = &str> {
        self.mapping.keys().map(|s| s.as_str())
    }

    /// Number of classes.
    pub fn class_count(&self) -> usize {
        self.classes.len()
    }

    /// Index of a class by name.
    pub fn class_index(&self, class: &str) -> Option<usize> {
        self.classes.iter().position(|c| c == class)
    }

    /// Display colour of each class, in class order: the map's `[colours]`, else the primitive
    /// palette when the class is a primitive, else a fixed fallback cycle.
    pub fn colours(&self) -> &[[u8; 3]] {
        &self.colours
    }

    /// `(class name, colour)` pairs, the legend/palette form `features::render` takes.
    pub fn legend(&self) -> Vec<(&str, [u8; 3])> {
        self.classes.iter().map(|c| c.as_str()).zip(self.colours.iter().copied()).collect()
    }
}

/// Names of the built-in maps.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN_MAPS.iter().map(|(n, _)| *n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_match_the_render_palette() {
        let palette: Vec<&str> = PRIMITIVE_COLOURS.iter().map(|(n, _)| *n).collect();
        assert_eq!(palette, PRIMITIVES);
        assert!(PRIMITIVES.iter().all(|p| is_id(p)));
    }

    #[test]
    fn every_builtin_map_parses_and_covers_the_vocabulary() {
        for (name, _) in BUILTIN_MAPS {
            let m = LabelMap::builtin(name).unwrap();
            assert_eq!(&m.name, name);
            for p in PRIMITIVES {
                assert!(m.knows(p), "{name} does not map {p}");
            }
            assert_eq!(m.map(IGNORE), Some(Target::Ignore));
            assert_eq!(m.colours().len(), m.class_count());
        }
    }

    #[test]
    fn thesis_granularities_have_the_thesis_classes() {
        let walk3 = LabelMap::builtin("walk-3").unwrap();
        assert_eq!(walk3.classes, ["none", "right_step", "left_step"]);
        assert_eq!(walk3.map(BEGIN_LEFT_STEP), Some(Target::Class(2)));
        assert_eq!(walk3.map(END_RIGHT_STEP), Some(Target::Class(1)));
        let m5 = LabelMap::builtin("mixed-5").unwrap();
        assert_eq!(m5.map(TURN), Some(Target::Class(0)));
        let m6 = LabelMap::builtin("mixed-6").unwrap();
        assert_eq!(m6.map(TURN), m6.class_index(TURN).map(Target::Class));
        let m10 = LabelMap::builtin("mixed-10").unwrap();
        assert_eq!(m10.class_count(), 10);
        for p in PRIMITIVES {
            assert_eq!(m10.map(p), m10.class_index(p).map(Target::Class));
        }
    }

    #[test]
    fn mirrored_classes_swap_left_and_right_steps_only() {
        let m10 = LabelMap::builtin("mixed-10").unwrap();
        let mirror = m10.mirror_classes();
        let name = |c: usize| m10.classes[mirror[c]].as_str();
        let pairs: Vec<(&str, &str)> = m10.classes.iter().enumerate().map(|(c, k)| (k.as_str(), name(c))).collect();
        assert_eq!(
            pairs,
            [
                ("none", "none"),
                ("begin_right_step", "begin_left_step"),
                ("begin_left_step", "begin_right_step"),
                ("right_step", "left_step"),
                ("left_step", "right_step"),
                ("end_right_step", "end_left_step"),
                ("end_left_step", "end_right_step"),
                ("turn", "turn"),
                ("reach", "reach"),
                ("retrieve", "retrieve"),
            ]
        );
        assert_eq!(LabelMap::builtin("walk-3").unwrap().mirror_classes(), [0, 2, 1]);
    }

    #[test]
    fn reversed_classes_swap_begin_and_end_and_reach_and_retrieve() {
        let m10 = LabelMap::builtin("mixed-10").unwrap();
        let reverse = m10.reverse_classes();
        let pairs: Vec<(&str, &str)> = m10.classes.iter().zip(&reverse).map(|(k, &r)| (k.as_str(), m10.classes[r].as_str())).collect();
        assert_eq!(
            pairs,
            [
                ("none", "none"),
                ("begin_right_step", "end_right_step"),
                ("begin_left_step", "end_left_step"),
                ("right_step", "right_step"),
                ("left_step", "left_step"),
                ("end_right_step", "begin_right_step"),
                ("end_left_step", "begin_left_step"),
                ("turn", "turn"),
                ("reach", "retrieve"),
                ("retrieve", "reach"),
            ]
        );
        let walk7 = LabelMap::builtin("walk-7").unwrap();
        let names: Vec<&str> = walk7.reverse_classes().iter().map(|&r| walk7.classes[r].as_str()).collect();
        assert_eq!(names, ["none", "end_right_step", "end_left_step", "right_step", "left_step", "begin_right_step", "begin_left_step"]);
        assert_eq!(LabelMap::builtin("walk-3").unwrap().reverse_classes(), [0, 1, 2]);
    }

    #[test]
    fn still_legs_make_steps_and_turns_none_and_keep_the_arms() {
        let m10 = LabelMap::builtin("mixed-10").unwrap();
        let names: Vec<&str> = m10.still_classes().iter().map(|&c| m10.classes[c].as_str()).collect();
        assert_eq!(names, ["none", "none", "none", "none", "none", "none", "none", "none", "reach", "retrieve"]);
        assert_eq!(LabelMap::builtin("walk-3").unwrap().still_classes(), [0, 0, 0]);
        let m3 = LabelMap::from_toml(
            "name = \"m\"\ndescription = \"d\"\nclasses = [\"still\", \"walk\", \"arm\"]\n[primitives]\nnone = \"still\"\nleft_step = \"walk\"\nright_step = \"walk\"\nreach = \"arm\"\nretrieve = \"arm\"\n",
            "test",
        )
        .unwrap();
        assert_eq!(m3.still_classes(), [0, 0, 2]);
    }

    #[test]
    fn user_maps_can_add_primitives_and_bad_maps_say_why() {
        let m = LabelMap::from_toml(
            "name = \"mine\"\ndescription = \"d\"\nclasses = [\"still\", \"hop\"]\nother = \"ignore\"\n[primitives]\nnone = \"still\"\njump = \"hop\"\n[colours]\nhop = [1, 2, 3]\n",
            "mine.toml",
        )
        .unwrap();
        assert_eq!(m.map("jump"), Some(Target::Class(1)));
        assert_eq!(m.map("cartwheel"), Some(Target::Ignore));
        assert_eq!(m.colours()[1], [1, 2, 3]);
        let e = LabelMap::from_toml("name = \"x\"\ndescription = \"d\"\nclasses = [\"a\"]\n[primitives]\nb = \"c\"\n", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("'c'"), "{e}");
        let e = LabelMap::from_toml("name = \"x\"\ndescription = \"d\"\nclasses = [\"ignore\"]\n[primitives]\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("reserved"), "{e}");
    }
}
