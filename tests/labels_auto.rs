//! Contact-based auto-labels (`auto:contact-v2`, and what it changes from contact-v1) on the shared corpus: step counts, alternation,
//! begin/end placement, turns and standing, checked against what the takes show.
//!
//! The expected numbers come from inspecting the contact runs and pictures of
//! `motionlake labels explain` (docs/img/labels-*.png, described in docs/labels.md); the ranges
//! are tight enough that a change in contact detection, step tiling or turn detection fails them
//! (checked by perturbing the thresholds).

mod common;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, AutoLabels, ContactParams, StepKind, CONTACT_V1};
use motionlake::labels::table::{self, SourceRef};
use motionlake::labels::vocab::{LabelMap, PRIMITIVES, TURN};
use motionlake::labels::{check_segments, plot};
use motionlake::lake::read::SequenceInfo;
use motionlake::lake::Lake;

struct Corpus {
    _tmp: tempfile::TempDir,
    lake: Lake,
    takes: Vec<(SequenceInfo, AutoLabels)>,
}

fn corpus() -> Option<Corpus> {
    let roots: Vec<PathBuf> = ["permissive/cmu", "permissive/games105", "bandai1/data"].iter().map(|r| common::corpus(r)).collect::<Option<_>>()?;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("lake");
    let options = IndexOptions { jobs: 2, ..IndexOptions::default() };
    index::run(&roots, &dir, &options, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir).unwrap();
    let (takes, skipped) = contact::label_takes(&lake, &ContactParams::default(), None).unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    Some(Corpus { _tmp: tmp, lake, takes })
}

fn find<'a>(c: &'a Corpus, name: &str) -> &'a AutoLabels {
    let hits: Vec<_> = c.takes.iter().filter(|(i, _)| i.source_path.ends_with(name)).collect();
    assert_eq!(hits.len(), 1, "{name}");
    &hits[0].1
}

fn names(l: &AutoLabels) -> Vec<&str> {
    l.segments.iter().map(|s| s.primitive.as_str()).collect()
}

fn count(l: &AutoLabels, primitive: &str) -> usize {
    l.segments.iter().filter(|s| s.primitive == primitive).count()
}

/// Consecutive complete steps of the same foot.
fn same_foot_pairs(l: &AutoLabels) -> usize {
    l.steps.windows(2).filter(|w| w[0].side == w[1].side).count()
}

/// Heading change over the whole take, degrees.
fn total_turn(l: &AutoLabels) -> f32 {
    let h = &l.analysis.heading;
    (h[h.len() - 1] - h[0]).to_degrees()
}

/// Direction of travel (start to end of the take) relative to the mean facing, degrees.
fn travel_vs_facing(l: &AutoLabels) -> f32 {
    let a = &l.analysis;
    let (g0, g1) = (a.ground[0], a.ground[a.ground.len() - 1]);
    let travel = (g1[1] - g0[1]).atan2(g1[0] - g0[0]).to_degrees();
    let facing = (a.heading.iter().sum::<f32>() / a.heading.len() as f32).to_degrees();
    (travel - facing + 540.0).rem_euclid(360.0) - 180.0
}

/// Steps tile walking: each step starts where the previous one ended, unless standing lies between.
fn assert_tiled(name: &str, l: &AutoLabels) {
    for w in l.steps.windows(2) {
        let between_standing = l.analysis.standing[w[0].end..w[1].start].iter().any(|s| *s);
        assert!(w[0].end == w[1].start || between_standing, "{name}: gap between steps {:?} and {:?}", w[0], w[1]);
    }
}

/// The moving intervals (maximal runs of frames that are not standing) as `(start, end)`.
fn moving(l: &AutoLabels) -> Vec<(usize, usize)> {
    let st = &l.analysis.standing;
    let mut out = Vec::new();
    let mut t = 0;
    while t < st.len() {
        if st[t] {
            t += 1;
            continue;
        }
        let start = t;
        while t < st.len() && !st[t] {
            t += 1;
        }
        out.push((start, t));
    }
    out
}

/// Step 5 of the definition (module doc of `labels/contact.rs`), checked from the contact
/// analysis alone, so the numbers follow from the contacts rather than from a snapshot:
/// - every landing inside a moving interval ends exactly one step, of a foot that lands there,
///   and every landed step ends at such a landing;
/// - a begin step follows standing and starts at its foot's lift-off (or where standing ends);
///   an end step is the last step before standing; a plain step neither;
/// - steps of one moving interval tile it from one landing to the next.
fn assert_follows_the_definition(name: &str, l: &AutoLabels) {
    let a = &l.analysis;
    let n = a.frames();
    let landings: [Vec<usize>; 2] = [a.landings(0), a.landings(1)];
    let lifts: [Vec<usize>; 2] = [a.lift_offs(0), a.lift_offs(1)];
    for (start, end) in moving(l) {
        let in_interval = |f: usize| f > start && f <= end;
        let mut landing_frames: Vec<usize> = landings.iter().flatten().copied().filter(|&f| in_interval(f)).collect();
        landing_frames.sort();
        landing_frames.dedup();
        let steps: Vec<_> = l.steps.iter().filter(|s| s.start >= start && s.start < end).collect();
        let landed: Vec<usize> = steps.iter().filter(|s| s.landed).map(|s| s.end).collect();
        assert_eq!(landed, landing_frames, "{name}: the landings in [{start}, {end}) and the landed steps' ends");
        for s in &steps {
            if s.landed {
                assert!(landings[s.side].contains(&s.end), "{name}: {s:?} ends where its foot does not land");
            } else {
                assert_eq!(s.end, n, "{name}: only the take's end cuts a step: {s:?}");
            }
        }
        for (i, s) in steps.iter().enumerate() {
            let after_standing = start > 0;
            let before_standing = end < n;
            let want = if i == 0 && after_standing {
                StepKind::Begin
            } else if i + 1 == steps.len() && before_standing && s.landed {
                StepKind::End
            } else {
                StepKind::Plain
            };
            assert_eq!(s.kind, want, "{name}: step {i} of {} in [{start}, {end}): {s:?}", steps.len());
            if s.kind == StepKind::Begin {
                assert!(s.start == start || lifts[s.side].contains(&s.start), "{name}: a begin step starts at a lift-off: {s:?}");
            }
            if i > 0 {
                assert_eq!(s.start, steps[i - 1].end, "{name}: steps tile from landing to landing");
            }
        }
    }
}

#[test]
fn every_take_gets_valid_non_overlapping_segments() {
    let Some(c) = corpus() else { return };
    assert_eq!(c.takes.len(), 6 + 6 + 174, "every corpus take is labelled");
    for (info, l) in &c.takes {
        assert!(check_segments(&l.segments, info.frame_count).is_ok(), "{}: {:?}", info.source_path, l.segments);
        assert!(l.segments.iter().all(|s| PRIMITIVES.contains(&s.primitive.as_str())), "{}", info.source_path);
        assert!(l.segments.iter().all(|s| s.primitive != "reach" && s.primitive != "retrieve"));
        assert_tiled(&info.source_path, l);
        assert_follows_the_definition(&info.source_path, l);
    }
}

#[test]
fn cmu_16_34_slow_walk_ends_in_a_stop_with_an_end_step() {
    let Some(c) = corpus() else { return };
    let l = find(&c, "cmu/16_34.bvh");
    // Right lands 4 frames in (cut step), then L R L, then the right foot closes: end step.
    assert_eq!(names(l), ["right_step", "left_step", "right_step", "left_step", "end_right_step", "none"]);
    let end = &l.segments[4];
    assert!((240..=262).contains(&end.end), "end step lands at {}", end.end);
    assert!((180..=200).contains(&end.start), "end step starts at {}", end.start);
    let none = &l.segments[5];
    assert_eq!((none.start, none.end), (end.end, 348), "none runs from the last landing to the end");
    // Standing proper (root still) starts later, while the root settles, and lasts > 0.3 s.
    let first_standing = l.analysis.standing.iter().position(|s| *s).unwrap();
    assert!((290..=320).contains(&first_standing), "{first_standing}");
    // A slow walk: about 0.5 s per step at 120 fps.
    for st in l.steps.iter().filter(|s| s.start > 0) {
        let secs = (st.end - st.start) as f64 / 120.0;
        assert!((0.4..0.6).contains(&secs), "{st:?}");
    }
}

#[test]
fn cmu_16_27_and_16_20_turn_90_degrees_while_walking() {
    let Some(c) = corpus() else { return };
    for (name, steps) in [("cmu/16_27.bvh", 6), ("cmu/16_20.bvh", 8)] {
        let l = find(&c, name);
        assert_eq!(l.steps.len(), steps, "{name}");
        assert_eq!(same_foot_pairs(l), 0, "{name}: steps alternate");
        assert!(l.analysis.standing.iter().all(|s| !s), "{name}: never standing");
        // A walking turn: the heading changes by about 90° but every step travels (> 0.5 leg
        // lengths), so no step is `turn` (that is for turning on the spot).
        let turn = total_turn(l).abs();
        assert!((60.0..120.0).contains(&turn), "{name}: heading change {turn}°");
        assert_eq!(count(l, TURN), 0, "{name}");
        assert!(l.steps.iter().filter(|s| s.start > 0 && s.landed).all(|s| s.travel > 0.5), "{name}: {:?}", l.steps);
        let lefts = count(l, "left_step");
        assert_eq!(lefts, steps / 2, "{name}");
    }
}

#[test]
fn cmu_131_start_walk_stop_takes_begin_and_end_with_standing() {
    let Some(c) = corpus() else { return };
    let mut seen = BTreeMap::new();
    for name in ["cmu/131_01.bvh", "cmu/131_02.bvh", "cmu/131_03.bvh"] {
        let l = find(&c, name);
        let n = names(l);
        assert_eq!(n.last(), Some(&"none"), "{name}: ends standing");
        assert!(count(l, "begin_left_step") + count(l, "begin_right_step") >= 1, "{name}: {n:?}");
        assert!(count(l, "end_left_step") + count(l, "end_right_step") >= 1, "{name}: {n:?}");
        assert_follows_the_definition(name, l);
        seen.insert(name, (same_foot_pairs(l), count(l, TURN)));
    }
    // The odd steps of the Michael-Jackson takes: in 131_01 and 131_03 the right foot steps
    // repeatedly while the left stays planted (spins on the left foot), and one of those
    // pivots is a `turn`; 131_02's slides mostly alternate.
    assert!(seen["cmu/131_01.bvh"].0 >= 2 && seen["cmu/131_01.bvh"].1 == 1, "{seen:?}");
    assert!(seen["cmu/131_03.bvh"].0 >= 2 && seen["cmu/131_03.bvh"].1 >= 1, "{seen:?}");
    assert!(seen["cmu/131_02.bvh"].0 <= 2 && seen["cmu/131_02.bvh"].1 == 0, "{seen:?}");
    // 131_02 starts standing: none, then a begin step.
    let l = find(&c, "cmu/131_02.bvh");
    assert_eq!(&names(l)[..2], ["none", "begin_right_step"]);
}

#[test]
fn games105_walks_turns_and_idle() {
    let Some(c) = corpus() else { return };
    let idle = find(&c, "games105/idle.bvh");
    assert_eq!(idle.segments.len(), 1);
    assert_eq!((idle.segments[0].primitive.as_str(), idle.segments[0].start, idle.segments[0].end), ("none", 0, 200));
    let walk = find(&c, "games105/walkF.bvh");
    assert_eq!(walk.steps.len(), 6);
    assert_eq!(same_foot_pairs(walk), 0);
    assert_eq!(count(walk, TURN), 0);
    // walk_and_turn_left turns ~165° left (counter-clockwise about up = positive), of which one
    // pivot step is `turn`; walk_and_ture_right turns ~90° right.
    for (name, lo, hi, turn_frames) in [
        ("games105/walk_and_turn_left.bvh", 130.0, 200.0, 220..320),
        ("games105/walk_and_ture_right.bvh", -120.0, -60.0, 80..140),
    ] {
        let l = find(&c, name);
        let total = total_turn(l);
        assert!((lo..hi).contains(&total), "{name}: {total}");
        let turns: Vec<_> = l.segments.iter().filter(|s| s.primitive == TURN).collect();
        assert_eq!(turns.len(), 1, "{name}: {:?}", l.segments);
        assert!(turn_frames.contains(&turns[0].start) && turn_frames.contains(&(turns[0].end - 1)), "{name}: {:?}", turns[0]);
        assert_eq!(same_foot_pairs(l), 0, "{name}");
        let st = l.steps.iter().find(|s| s.turn).unwrap();
        assert!(st.heading_change_deg.signum() == total.signum() && st.heading_change_deg.abs() >= 45.0, "{st:?}");
        assert!(st.travel < 0.5);
    }
}

/// Bandai content labels: `<take>.json` {"content": i} indexes `cfg/content_label.txt`.
fn bandai_content(data: &Path) -> HashMap<String, String> {
    let names: Vec<String> = std::fs::read_to_string(data.join("../cfg/content_label.txt")).unwrap().lines().map(|l| l.trim().to_string()).collect();
    let mut out = HashMap::new();
    for e in std::fs::read_dir(data).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "json") {
            let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let content = names[v["content"].as_u64().unwrap() as usize].trim_start_matches("dataset-1_").to_string();
            out.insert(p.file_stem().unwrap().to_string_lossy().into_owned(), content);
        }
    }
    out
}

#[test]
fn bandai_walks_and_runs_alternate_at_their_cadence() {
    let Some(c) = corpus() else { return };
    let Some(data) = common::corpus("bandai1/data") else { return };
    let content = bandai_content(&data);
    let mut checked: BTreeMap<String, usize> = BTreeMap::new();
    for (info, l) in &c.takes {
        let stem = Path::new(&info.source_path).file_stem().unwrap().to_string_lossy().into_owned();
        let Some(kind) = content.get(&stem) else { continue };
        let (lo, hi) = match kind.as_str() {
            "walk" | "walk-back" | "walk-left" | "walk-right" => (0.35, 1.0),
            "run" | "dash" => (0.25, 0.5),
            _ => continue,
        };
        *checked.entry(kind.clone()).or_default() += 1;
        let n = names(l);
        // Looping locomotion: only plain steps, strictly alternating, no standing, no turns.
        assert!(n.iter().all(|p| *p == "left_step" || *p == "right_step"), "{stem}: {n:?}");
        assert_eq!(same_foot_pairs(l), 0, "{stem}");
        assert!(l.analysis.standing.iter().all(|s| !s), "{stem}");
        let full: Vec<f64> = l.steps.iter().filter(|s| s.start > 0 && s.landed).map(|s| (s.end - s.start) as f64 / info.fps).collect();
        assert!(!full.is_empty(), "{stem}");
        let mean = full.iter().sum::<f64>() / full.len() as f64;
        assert!((lo..hi).contains(&mean), "{stem}: {mean:.2} s per step");
        // Every frame is labelled except at most a short tail after the last landing.
        let covered: usize = l.segments.iter().map(|s| s.len()).sum();
        assert!(info.frame_count - covered <= 15, "{stem}: {} unlabelled", info.frame_count - covered);
        // The heading is the way the body faces: walk goes forward, walk-back backward, walk-left
        // and walk-right drift 15-30° to that side (counter-clockwise = left = positive).
        let rel = travel_vs_facing(l);
        let ok = match kind.as_str() {
            "walk-back" => rel.abs() > 150.0,
            "walk-left" => (5.0..60.0).contains(&rel),
            "walk-right" => (-60.0..-5.0).contains(&rel),
            _ => rel.abs() < 30.0,
        };
        assert!(ok, "{stem}: travels {rel:+.0}° from where it faces");
        // Step count ≈ duration / step time: a step lost or split would break this.
        let expected = info.frame_count as f64 / info.fps / mean;
        assert!((l.steps.len() as f64 - expected).abs() <= 2.0, "{stem}: {} steps, expected ~{expected:.1}", l.steps.len());
    }
    let expected: BTreeMap<String, usize> =
        [("dash", 15), ("run", 15), ("walk", 30), ("walk-back", 15), ("walk-left", 15), ("walk-right", 15)].iter().map(|(k, v)| (k.to_string(), *v)).collect();
    assert_eq!(checked, expected);
    // Two takes counted by hand from their contact runs.
    let walk = c.takes.iter().find(|(i, _)| i.source_path.ends_with("dataset-1_walk_normal_001.bvh")).unwrap();
    assert_eq!(walk.1.steps.len(), 13);
    let back = c.takes.iter().find(|(i, _)| i.source_path.ends_with("dataset-1_walk-back_angry_001.bvh")).unwrap();
    // Strong torso swing (±40° per step) is gait, not turning.
    assert_eq!((back.1.steps.len(), count(&back.1, TURN)), (17, 0));
}

/// contact-v2 changes nothing where contact-v1 was right (every walk and run, every CMU and
/// GAMES-105 take) and adds the small steps of Bandai's gesture takes, keeping every
/// contact-v1 landing.
#[test]
fn contact_v2_keeps_contact_v1_on_walks_and_runs_and_adds_the_small_steps() {
    let Some(c) = corpus() else { return };
    let Some(data) = common::corpus("bandai1/data") else { return };
    let content = bandai_content(&data);
    let (v1, skipped) = contact::label_takes(&c.lake, &CONTACT_V1, None).unwrap();
    assert!(skipped.is_empty() && v1.len() == c.takes.len());
    let landings = |l: &AutoLabels| [l.analysis.landings(0), l.analysis.landings(1)];
    let (mut identical, mut changed, mut added) = (0, Vec::new(), 0);
    for ((info, new), (_, old)) in c.takes.iter().zip(&v1) {
        let stem = Path::new(&info.source_path).file_stem().unwrap().to_string_lossy().into_owned();
        let gesture = content.get(&stem).is_some_and(|k| !(k.starts_with("walk") || k == "run" || k == "dash"));
        if new.segments == old.segments && landings(new) == landings(old) {
            identical += 1;
            continue;
        }
        assert!(gesture, "{stem}: only gesture takes may change: {:?} -> {:?}", names(old), names(new));
        changed.push(stem.clone());
        let (lo, ln) = (landings(old), landings(new));
        for side in 0..2 {
            for &f in &lo[side] {
                assert!(ln[side].iter().any(|&g| g.abs_diff(f) <= 2), "{stem}: contact-v1's landing at {f} is lost: {ln:?}");
            }
            added += ln[side].len().saturating_sub(lo[side].len());
            // What contact-v2 adds are swings: the foot moved faster than it does standing.
            for r in contact::runs(&new.analysis.contact[side]).iter().filter(|r| !r.on && r.start > 0 && r.end < new.analysis.frames()) {
                if !lo[side].iter().any(|&f| f.abs_diff(r.end) <= 2) {
                    let peak = new.analysis.foot_speed[side][r.start..r.end].iter().copied().fold(0.0, f32::max);
                    assert!(peak > 0.3, "{stem}: a new swing {}..{} peaks at {peak:.2} L/s", r.start, r.end);
                    assert!(new.analysis.thresholds[side].adapted, "{stem}: a new swing of a foot with contact-v1's thresholds");
                }
            }
        }
    }
    // Measured: 175 of 186 takes identical; 11 gesture takes changed, with 19 new landings.
    assert!(identical >= 170, "{identical} identical, changed: {changed:?}");
    assert!((8..=16).contains(&changed.len()), "{changed:?}");
    assert!((12..=30).contains(&added), "{added} landings added in {changed:?}");
    for stem in ["dataset-1_guide_old_001", "dataset-1_byebye_childish_001", "dataset-1_punch_normal_002"] {
        assert!(changed.iter().any(|c| c == stem), "{stem} has steps contact-v1 misses: {changed:?}");
    }
}

#[test]
fn label_lake_writes_the_source_and_a_rerun_replaces_it() {
    let Some(c) = corpus() else { return };
    let s = contact::label_lake(&c.lake, &ContactParams::default(), None).unwrap();
    let written = s.written.clone().unwrap();
    let segments: usize = c.takes.iter().map(|(_, l)| l.segments.len()).sum();
    assert_eq!((written.removed, written.written), (0, segments));
    let stored = table::read_source(&c.lake, &SourceRef::labels(contact::SOURCE)).unwrap();
    for (info, l) in &c.takes {
        assert_eq!(stored.get(&info.sequence_id).cloned().unwrap_or_default(), l.segments, "{}", info.source_path);
    }
    // Relabelling one take keeps the others' rows.
    let one = c.takes.iter().find(|(i, _)| i.source_path.ends_with("cmu/16_34.bvh")).unwrap().0.sequence_id.clone();
    let again = contact::label_lake(&c.lake, &ContactParams::default(), Some(&[one].into())).unwrap().written.unwrap();
    assert_eq!((again.removed, again.written), (segments, segments));
}

#[test]
fn pictures_draw_auto_label_strips_in_the_primitive_colours() {
    let Some(c) = corpus() else { return };
    let (info, l) = c.takes.iter().find(|(i, _)| i.source_path.ends_with("cmu/16_34.bvh")).unwrap();
    let map = LabelMap::builtin("mixed-10").unwrap();
    let image = plot::lake_motion_image(&c.lake, info, plot::PICTURE_IMAGE_HEIGHT).unwrap();
    assert_eq!((image.frames, image.height), (348, plot::PICTURE_IMAGE_HEIGHT));
    let params = ContactParams::default();
    let canvas = plot::take_picture(&image, &[("auto".into(), l.segments.clone())], &map, Some((&l.analysis, &params)), 2).unwrap();
    // The first strip sits 2 px under the image; frame 200 is in the end_right_step.
    let y = image.height + 2 + 7;
    let colour = |f: usize| canvas.pixel(f * 2 + 1, y).unwrap();
    let palette: HashMap<&str, [u8; 3]> = map.legend().into_iter().collect();
    assert_eq!(colour(200), palette["end_right_step"]);
    assert_eq!(colour(100), palette["right_step"]);
    assert_eq!(colour(330), palette["none"]);
    // Steps of the end-step kind only ever close a walk.
    assert!(l.steps.iter().filter(|s| s.kind == StepKind::End).all(|s| s.landed));
}
