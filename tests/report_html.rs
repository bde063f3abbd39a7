//! The run report: `motionlake run` writes a self-contained report.html into the lake, and
//! headless Chromium opens it, renders it, and finds every section with its content.

mod common;

use std::fs;

#[test]
fn report_opens_in_chromium_with_every_section() {
    let Some(browser) = common::chromium() else { return };
    let Some(ort) = common::ort_lib_or_skip() else { return };
    let tmp = tempfile::tempdir().unwrap();
    // Sample takes plus one broken file, so the errors section has a row to link.
    let broken = tmp.path().join("broken");
    fs::create_dir_all(&broken).unwrap();
    fs::write(broken.join("truncated.bvh"), "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n").unwrap();
    let lake = common::run_sample_pipeline(tmp.path(), &[common::sample_data().join("cmu"), broken], &ort);
    let report = lake.join("report.html");
    let html = fs::read_to_string(&report).expect("the run wrote report.html into the lake");
    assert!(!html.contains("src=\"http") && !html.contains("href=\"http"), "self-contained: no network references");

    let url = format!("file://{}", fs::canonicalize(&report).unwrap().display());
    let dom = common::headless(&browser, &tmp.path().join("profile-a")).args(["--dump-dom", &url]).output().unwrap();
    assert!(dom.status.success(), "{}", String::from_utf8_lossy(&dom.stderr));
    let dom = String::from_utf8_lossy(&dom.stdout).into_owned();
    for id in ["stages", "errors", "primitives", "takes", "player", "confusion", "graph"] {
        assert!(dom.contains(&format!("<section id=\"{id}\"")), "section {id} missing from the rendered page");
    }
    let section = |id: &str| {
        let start = dom.find(&format!("<section id=\"{id}\"")).unwrap();
        let end = dom[start..].find("</section>").map_or(dom.len(), |e| start + e);
        dom[start..end].to_string()
    };
    for stage in ["<td>index</td>", "<td>labels</td>", "<td>segment</td>", "<td>graph</td>"] {
        assert!(section("stages").contains(stage), "{stage} missing from the stages table");
    }
    let errors = section("errors");
    assert!(errors.contains("truncated.bvh") && errors.contains("href=\"file://"), "the broken file is listed with a link");
    assert!(section("primitives").contains("left_step"));
    assert_eq!(section("takes").matches("<img").count(), 4, "four takes pictured");
    let player = section("player");
    assert!(player.contains("class=\"mlp-stage\"") && player.contains("class=\"mlp-timeline\""), "the player built its stage and timeline");
    assert!(html.contains("\"takes\":[") && html.matches("\"positions\":\"").count() == 4, "the player holds the four pictured takes");
    assert!(section("confusion").contains("data:image/png;base64,"));
    assert!(section("graph").contains("<svg"), "the graph picture is inline");

    // A screenshot: the page renders to a full-width picture that is not blank.
    let shot = tmp.path().join("report.png");
    let out = common::headless(&browser, &tmp.path().join("profile-b")).arg(format!("--screenshot={}", shot.display())).arg("--window-size=1200,2400").arg(&url).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (1200, 2400));
    let pixels = &buf[..info.buffer_size()];
    let distinct: std::collections::HashSet<&[u8]> = pixels.chunks(info.line_size / info.width as usize).collect();
    assert!(distinct.len() > 200, "the screenshot shows pictures, not a blank page ({} colours)", distinct.len());
}

#[test]
fn what_cannot_be_read_is_said_so_never_shown_as_missing() {
    use motionlake::exports::report::{self, ReportInput};
    use motionlake::labels::contact::{self, ContactParams};
    use motionlake::lake::Lake;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("lake");
    motionlake::index::run(&[common::sample_data().join("cmu")], &dir, &Default::default(), &indicatif::ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir).unwrap();
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let input = ReportInput {
        pipeline: "p.toml".into(),
        run_id: "r1".into(),
        status: "ok".into(),
        error: None,
        started_at: "2026-12-20T00:00:00Z".into(),
        seconds: 1.0,
        stages: Vec::new(),
        graph_svg: Some(tmp.path().join("gone/graph.svg")),
    };
    let path = tmp.path().join("report.html");
    report::write_report(&lake.pinned().unwrap(), &input, &report::ReportConfig::default(), &path).unwrap();
    let html = fs::read_to_string(&path).unwrap();
    assert!(html.contains("gone/graph.svg could not be read: "), "an unreadable graph picture says so");
    assert!(!html.contains("did not run"), "and is not reported as a graph stage that did not run");
    assert!(html.contains("strips: auto:contact-v2"), "the auto-labels are pictured");

    // A labels table that cannot be read fails the report with the reason, instead of a page
    // that shows the takes without their labels.
    for part in lake.table_files("labels").unwrap() {
        fs::write(&part, b"not parquet").unwrap();
    }
    let e = report::write_report(&lake.pinned().unwrap(), &input, &report::ReportConfig::default(), &tmp.path().join("again.html")).expect_err("an unreadable labels table").to_string();
    assert!(e.contains("labels"), "{e}");
}
