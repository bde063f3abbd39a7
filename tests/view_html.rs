//! The take player (`motionlake view`) in headless Chromium: the page loads with no errors and
//! no requests, steps and plays, draws the lake's joints where the `frames` table puts them,
//! and a correction made with synthesized events goes back through `labels import` and `eval`.
//!
//! The page under test is the written page plus two scripts (tests/js/view_errors.js first, to
//! catch every error; tests/js/view_scenario.js last, to drive it with DOM events and report
//! what it saw as JSON in <pre id="test-result">, which --dump-dom prints).

mod common;

use std::collections::HashSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use motionlake::labels::eval;
use motionlake::labels::table::{self, SourceRef};
use motionlake::labels::vocab::LabelMap;
use motionlake::labels::{primitive_per_frame, Segment};
use motionlake::lake::{read, Lake};
use serde_json::Value;

const WINDOW: &str = "--window-size=1000,1000";

/// The sample pipeline's lake over sample_data/cmu (auto-labels and the sample model's segments),
/// made once for the tests of this file.
fn sample_lake() -> Option<&'static Path> {
    static LAKE: OnceLock<PathBuf> = OnceLock::new();
    let ort = common::ort_lib_or_skip()?;
    Some(LAKE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap().keep();
        common::run_sample_pipeline(&dir, &[common::sample_data().join("cmu")], &ort)
    }))
}

fn view(lake: &Path, args: &[&str], out: &Path) -> String {
    let o = common::bin().arg("view").arg("--lake").arg(lake).args(args).arg("-o").arg(out).output().unwrap();
    assert!(o.status.success(), "view failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn take_id(lake: &Path, path_part: &str) -> String {
    let lake = Lake::open(lake).unwrap();
    let takes = read::sequences(&lake).unwrap();
    takes.into_iter().find(|s| s.source_path.contains(path_part)).unwrap().sequence_id
}

/// The page with the test scripts in it, written beside it.
fn instrumented(page: &Path) -> PathBuf {
    let html = fs::read_to_string(page).unwrap();
    let js = |name: &str| fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js").join(name)).unwrap();
    assert!(html.contains("<head>") && html.contains("</body>"));
    let html = html.replacen("<head>", &format!("<head><script>{}</script>", js("view_errors.js")), 1).replacen("</body>", &format!("<script>{}</script></body>", js("view_scenario.js")), 1);
    let out = page.with_extension("test.html");
    fs::write(&out, html).unwrap();
    out
}

fn url(page: &Path, hash: &str) -> String {
    format!("file://{}#{hash}", fs::canonicalize(page).unwrap().display())
}

/// Runs a scenario in Chromium and returns its report.
fn scenario(browser: &Path, page: &Path, hash: &str) -> Value {
    let profile = tempfile::tempdir().unwrap();
    let out = common::headless(browser, profile.path()).args([WINDOW, "--virtual-time-budget=60000", "--dump-dom"]).arg(url(&instrumented(page), hash)).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let dom = String::from_utf8_lossy(&out.stdout);
    let start = dom.rfind("<pre id=\"test-result\">").expect("the scenario reported") + "<pre id=\"test-result\">".len();
    let end = start + dom[start..].find("</pre>").unwrap();
    let text = dom[start..end].replace("&quot;", "\"").replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&");
    let v: Value = serde_json::from_str(&text).unwrap();
    assert!(v.get("exception").is_none(), "the scenario failed: {}", v["exception"]);
    assert_eq!(v["errors"], serde_json::json!([]), "console errors, rejections or CSP violations");
    assert_eq!(v["resources"], serde_json::json!([]), "the page requested something");
    v
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}
fn int(v: &Value) -> usize {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}")) as usize
}

/// The page's projection (player.js `camera`/`project`), done again here from the camera it
/// reports: eye, target, y up, a 45° vertical field of view.
fn project(camera: &Value, p: [f64; 3]) -> Option<[f64; 2]> {
    let v = |k: &str| -> [f64; 3] { [num(&camera[k][0]), num(&camera[k][1]), num(&camera[k][2])] };
    let (eye, target) = (v("eye"), v("target"));
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let norm = |a: [f64; 3]| {
        let l = dot(a, a).sqrt();
        [a[0] / l, a[1] / l, a[2] / l]
    };
    let forward = norm(sub(target, eye));
    let right = norm(cross(forward, [0.0, 1.0, 0.0]));
    let up = cross(right, forward);
    let (w, h) = (num(&camera["width"]), num(&camera["height"]));
    let focal = (h / 2.0) / (num(&camera["fov"]) / 2.0).tan();
    let d = sub(p, eye);
    let z = dot(d, forward);
    (z > 1e-6).then(|| [w / 2.0 + dot(d, right) / z * focal, h / 2.0 - dot(d, up) / z * focal])
}

/// Largest distance, in canvas pixels, between the page's joints and the `frames` table's
/// joints of `frame` seen through the page's camera.
fn worst_joint_error(lake: &Path, id: &str, frame: usize, snapshot: &Value) -> f64 {
    let lake = Lake::open(lake).unwrap();
    let positions = read::positions(&lake, Some(&HashSet::from([id.to_string()]))).unwrap().remove(id).unwrap();
    let j = positions.joint_count;
    let drawn = snapshot["projected"].as_array().unwrap();
    assert_eq!(drawn.len(), j);
    let mut worst: f64 = 0.0;
    for (k, d) in drawn.iter().enumerate() {
        let p = &positions.xyz[(frame * j + k) * 3..(frame * j + k) * 3 + 3];
        let want = project(&snapshot["camera"], [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]).expect("joint in front of the camera");
        worst = worst.max((want[0] - num(&d[0])).hypot(want[1] - num(&d[1])));
    }
    worst
}

#[test]
fn player_steps_plays_and_corrections_go_back_as_labels() {
    let Some(browser) = common::chromium() else { return };
    let Some(lake) = sample_lake() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let page = tmp.path().join("view.html");
    let id = take_id(lake, "131_02");
    let printed = view(lake, &["--sequence", "131_02"], &page);
    assert!(printed.contains("1 take") && printed.contains(" MB"), "{printed}");
    let html = fs::read_to_string(&page).unwrap();
    assert!(!html.contains("http://") && !html.contains("https://"), "self-contained: no URL to fetch");
    assert!(html.contains("Content-Security-Policy") && html.contains("default-src 'none'"));

    // From frame 300, where the walk is under way (the take starts standing still).
    let r = scenario(&browser, &page, &format!("take={id}&scenario=interact&frame=300"));
    assert_eq!(r["take"], Value::from(id.clone()));
    let step = int(&r["step"]);
    assert_eq!(step, 2, "120 fps is drawn at 60");

    // Five → keys step five drawn frames; the figure moves, and every joint sits within a
    // pixel of where the frames table puts it.
    assert_eq!(int(&r["frame0"]["state"]["frame"]), 300);
    assert_eq!(int(&r["stepped"]["state"]["frame"]), 300 + 5 * step);
    for (name, frame) in [("frame0", 300), ("stepped", 300 + 5 * step)] {
        let worst = worst_joint_error(lake, &id, frame, &r[name]);
        assert!(worst < 1.0, "{name}: a joint is drawn {worst:.3} px from the lake's position");
    }
    let moved = r["frame0"]["projected"].as_array().unwrap().iter().zip(r["stepped"]["projected"].as_array().unwrap()).map(|(a, b)| (num(&a[0]) - num(&b[0])).hypot(num(&a[1]) - num(&b[1]))).fold(0.0, f64::max);
    assert!(moved > 1.0, "stepping moved no joint ({moved:.3} px)");

    // A double-clicked segment plays from its start and, without looping, stops on its last frame.
    let (s, e) = (int(&r["segment"][0]), int(&r["segment"][1]));
    assert_eq!(int(&r["play_start"]["frame"]), s);
    assert_eq!(r["play_start"]["playing"], Value::Bool(true));
    assert_eq!(r["play_end"]["playing"], Value::Bool(false), "it stopped");
    assert_eq!(int(&r["play_end"]["frame"]), e - 1, "on the segment's last frame");
    let looped: Vec<usize> = r["loop_seen"].as_array().unwrap().iter().map(int).collect();
    assert!(looped.iter().all(|f| (s..e).contains(f)), "looping stays inside {s}..{e}: {looped:?}");
    assert!(looped.windows(2).any(|w| w[1] < w[0]), "and starts again: {looped:?}");
    assert_eq!(r["loop_playing"], Value::Bool(true));
    assert_eq!(r["after_space"]["playing"], Value::Bool(false), "space pauses");
    let view_span = num(&r["zoomed_view"][1]) - num(&r["zoomed_view"][0]);
    assert!(view_span < int(&r["frames"]) as f64 / 5.0, "the wheel zoomed the timeline ({view_span} frames shown)");

    // The drag moved one shared boundary by five frames.
    let (i, from) = (int(&r["dragged"]["index"]), int(&r["dragged"]["from"]));
    let after = &r["dragged"]["corrections"];
    assert_eq!((int(&after[i]["e"]), int(&after[i + 1]["s"])), (from + 5, from + 5), "{after}");

    // Download → labels import → the labels table and eval against the model show the edits.
    let csv = r["csv"].as_str().expect("the download's CSV");
    let csv_path = tmp.path().join("review-test.csv");
    fs::write(&csv_path, csv).unwrap();
    let o = common::bin().args(["labels", "import"]).arg(&csv_path).arg("--lake").arg(lake).output().unwrap();
    assert!(o.status.success(), "labels import: {}", String::from_utf8_lossy(&o.stderr));
    let opened = Lake::open(lake).unwrap();
    let imported = table::read_source(&opened, &SourceRef::labels("import:review-test.csv")).unwrap();
    assert_eq!(imported.keys().collect::<Vec<_>>(), vec![&id], "only the touched take");
    let corrected = &imported[&id];
    let model = table::read_source(&opened, &SourceRef::in_table("segments", SourceRef::ONLY)).unwrap().remove(&id).unwrap();
    let (relabelled, to) = (int(&r["relabelled"]["index"]), r["relabelled"]["to"].as_str().unwrap());
    assert_eq!(corrected[relabelled].primitive, to);
    assert_eq!(corrected[i].end, from + 5);
    let split_at = int(&r["split"]["at"]);
    assert!(corrected.iter().any(|g| g.start == split_at) && !model.iter().any(|g| g.start == split_at), "the split is a new boundary");
    assert_eq!(corrected.len(), model.len() + 1, "one split, nothing else added or lost");
    let frames = corrected.last().unwrap().end;
    let changed = changed_frames(corrected, &model, frames);
    assert!(changed >= 5, "the drag and the relabel changed {changed} frames");
    let map = LabelMap::load(motionlake::labels::vocab::DEFAULT_MAP).unwrap();
    let report = eval::evaluate_sources(&opened, &SourceRef::labels("import:review-test.csv"), &SourceRef::in_table("segments", SourceRef::ONLY), &map, None).unwrap();
    let all = &report.metrics.all;
    assert_eq!(all.frames as usize, frames, "eval scores the corrected take");
    let want = 100.0 * (1.0 - changed as f64 / frames as f64);
    assert!((all.accuracy - want).abs() < 1e-9, "eval's accuracy {} % is not 100 × (1 − {changed}/{frames})", all.accuracy);
}

fn changed_frames(a: &[Segment], b: &[Segment], frames: usize) -> usize {
    primitive_per_frame(a, frames).iter().zip(primitive_per_frame(b, frames)).filter(|(x, y)| **x != *y).count()
}

/// One screenshot of the page at `hash`.
fn screenshot(browser: &Path, page: &Path, hash: &str, out: &Path) -> (Vec<u8>, usize) {
    let profile = tempfile::tempdir().unwrap();
    let o = common::headless(browser, profile.path()).args([WINDOW, "--virtual-time-budget=10000"]).arg(format!("--screenshot={}", out.display())).arg(url(page, hash)).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut reader = png::Decoder::new(std::io::BufReader::new(fs::File::open(out).unwrap())).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.line_size / info.width as usize;
    buf.truncate(info.buffer_size());
    (buf.chunks(channels).flat_map(|p| [p[0], p[1], p[2]]).collect(), info.width as usize)
}

#[test]
fn screenshots_at_two_frames_differ_where_the_feet_are() {
    let Some(browser) = common::chromium() else { return };
    let Some(lake) = sample_lake() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let page = tmp.path().join("walk.html");
    view(lake, &["--sequence", "16_27"], &page);
    let id = take_id(lake, "16_27");
    let mut boxes = Vec::new();
    let mut shots = Vec::new();
    for frame in [40, 100] {
        let hash = format!("take={id}&frame={frame}");
        let r = scenario(&browser, &page, &hash);
        assert_eq!(int(&r["shown"]["state"]["frame"]), frame);
        let feet = &r["feet"];
        let (left, top) = (num(&r["stage"]["left"]) + 1.0, num(&r["stage"]["top"]) + 1.0);
        for k in 0..2 {
            let p = &r["shown"]["projected"][int(&feet[k])];
            boxes.push(((left + num(&p[0])) as usize, (top + num(&p[1])) as usize, k));
        }
        shots.push(screenshot(&browser, &page, &hash, &tmp.path().join(format!("walk-{frame}.png"))));
    }
    let (a, width) = &shots[0];
    let b = &shots[1].0;
    let px = |img: &[u8], x: usize, y: usize| -> [u8; 3] { [img[(y * width + x) * 3], img[(y * width + x) * 3 + 1], img[(y * width + x) * 3 + 2]] };
    // Each foot of the first frame is drawn in its side's colour (left blue, right orange)...
    for &(x, y, k) in &boxes[..2] {
        let c = px(a, x, y);
        let want: [u8; 3] = if k == 0 { [0, 114, 178] } else { [213, 94, 0] };
        let near = c.iter().zip(want).all(|(g, w)| (i32::from(*g) - i32::from(w)).abs() <= 40);
        assert!(near, "foot {k} at ({x}, {y}) is {c:?}, not its side's colour {want:?}");
    }
    // ...and the two screenshots differ around the feet of both frames.
    let mut differing = 0;
    for &(cx, cy, _) in &boxes {
        for y in cy.saturating_sub(6)..cy + 6 {
            for x in cx.saturating_sub(6)..cx + 6 {
                differing += usize::from(px(a, x, y) != px(b, x, y));
            }
        }
    }
    assert!(differing > 40, "only {differing} pixels differ around the feet");
}

#[test]
fn a_query_lists_segments_and_a_click_plays_one() {
    let Some(browser) = common::chromium() else { return };
    let Some(lake) = sample_lake() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let page = tmp.path().join("steps.html");
    let sql = "SELECT * FROM segments WHERE primitive = 'left_step' ORDER BY sequence_id, start_frame";
    let printed = view(lake, &["--query", sql], &page);
    let opened = Lake::open(lake).unwrap();
    let want = table::read_source(&opened, &SourceRef::in_table("segments", SourceRef::ONLY)).unwrap().values().flatten().filter(|s| s.primitive == "left_step").count();
    assert!(want >= 3, "the sample model finds left steps ({want})");
    assert!(printed.contains(&format!("{want} segments listed")), "{printed}");
    let r = scenario(&browser, &page, "scenario=list&row=2");
    assert_eq!(int(&r["listed"]), want);
    let picked = &r["picked"];
    assert_eq!(r["after_click"]["take"], r["picked_take"]);
    assert_eq!(r["after_click"]["loop"], serde_json::json!([picked["start"], picked["end"]]), "the row's segment plays");
    let (s, e) = (int(&picked["start"]), int(&picked["end"]));
    assert!(r["seen"].as_array().unwrap().iter().map(int).all(|f| (s..e).contains(&f)), "inside {s}..{e}: {}", r["seen"]);

    // A query over the limit, and one without frame columns, are refused with what to do.
    let o = common::bin().args(["view", "--lake"]).arg(lake).args(["--query", sql, "--max-segments", "1", "-o"]).arg(tmp.path().join("no.html")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("more than the limit of 1") && e.contains("--max-segments"), "{e}");
    let o = common::bin().args(["view", "--lake"]).arg(lake).args(["--query", "SELECT primitive FROM segments", "-o"]).arg(tmp.path().join("no.html")).output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("sequence_id, start_frame and end_frame"), "{e}");
    assert!(!tmp.path().join("no.html").exists(), "no page for a refused query");
}

#[test]
fn a_ten_minute_take_at_120_fps_loads_and_plays() {
    let Some(browser) = common::chromium() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // 16_27 (244 frames at 120 fps) played 295 times over: 72,000 frames, 10 minutes. Every
    // value gets a different small jitter (±0.1 cm or degree), as a real take's noise, so the
    // repeats do not compress to nothing.
    let source = fs::read_to_string(common::sample_data().join("cmu/16_27.bvh")).unwrap();
    let (header, motion) = source.split_once("MOTION").unwrap();
    let lines: Vec<&str> = motion.lines().map(str::trim).filter(|l| !l.is_empty() && !l.starts_with("Frame")).collect();
    assert_eq!(lines.len(), 244);
    let frames = 72_000;
    let mut bvh = format!("{header}MOTION\nFrames: {frames}\nFrame Time: 0.0083333\n");
    for k in 0..frames {
        for (c, v) in lines[k % lines.len()].split_whitespace().enumerate() {
            let jitter = (((k * 7919 + c * 104_729) % 1000) as f64 / 1000.0 - 0.5) * 0.2;
            bvh.push_str(&format!("{:.4} ", v.parse::<f64>().unwrap() + jitter));
        }
        bvh.push('\n');
    }
    let dir = tmp.path().join("long");
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("ten_minutes.bvh"), bvh).unwrap();
    let lake = tmp.path().join("lake");
    motionlake::index::run(&[dir], &lake, &Default::default(), &indicatif::ProgressBar::hidden()).unwrap();
    let page = tmp.path().join("long.html");
    let printed = view(&lake, &[], &page);
    let bytes = fs::metadata(&page).unwrap().len();
    let started = std::time::Instant::now();
    let r = scenario(&browser, &page, "scenario=play");
    let wall = started.elapsed().as_secs_f64();
    println!("10-minute take: page {:.2} MB ({printed}), ready {:.0} ms after the script started ({:.0} ms after navigation), Chromium run {wall:.1} s", bytes as f64 / 1e6, num(&r["load_ms"]), num(&r["ready_ms"]));
    assert_eq!(int(&r["frames"]), frames);
    assert_eq!(int(&r["packed"]), frames / 2, "drawn at 60 fps");
    assert!(bytes < 20_000_000, "the page stays small: {bytes} bytes");
    let seen: Vec<usize> = r["seen"].as_array().unwrap().iter().map(int).collect();
    assert!(seen.windows(2).all(|w| w[1] >= w[0]) && seen.last() > seen.first(), "it plays: {seen:?}");
    assert_eq!(r["stopped"]["playing"], Value::Bool(false));
}
