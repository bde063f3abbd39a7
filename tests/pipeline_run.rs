//! `motionlake run`: a pipeline file runs its stages in order, and bad files fail clearly before
//! anything runs.

mod common;

use std::fs;
use std::path::Path;
use std::process::Command;

use motionlake::lake::Lake;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

fn toml_path(p: &Path) -> String {
    p.display().to_string().replace('\\', "/")
}

#[test]
fn a_pipeline_runs_index_labels_segment_and_graph() {
    let Some(ort) = common::ort_lib_or_skip() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let (lake, out) = (tmp.path().join("lake"), tmp.path().join("graph"));
    let model = common::sample_data().join("models/dtfcn-sample.onnx");
    let pipeline = tmp.path().join("p.toml");
    fs::write(
        &pipeline,
        format!(
            "lake = \"{}\"\n[index]\nroots = [\"{}\"]\n[labels]\n[segment]\nmodel = \"{}\"\n[graph]\noutput = \"{}\"\nmin_frames = 10\n",
            toml_path(&lake),
            toml_path(&common::sample_data().join("cmu")),
            toml_path(&model),
            toml_path(&out)
        ),
    )
    .unwrap();
    let run = bin().arg("run").arg(&pipeline).args(["--quiet", "--ort-lib"]).arg(&ort).output().unwrap();
    assert_eq!(run.status.code(), Some(0), "{}", String::from_utf8_lossy(&run.stderr));
    let text = String::from_utf8_lossy(&run.stdout);
    assert!(text.contains("indexed 6 files") && text.contains("labels auto:contact-v2") && text.contains("graph of segments:"), "{text}");
    let lake = Lake::open(&lake).unwrap();
    for table in ["sequences", "labels", "segments", "graph_nodes", "graph_edges", "graph_clips"] {
        assert!(common::rows(&lake.read_table(table).unwrap()) > 0, "{table} is empty");
    }
    assert!(out.join("motion_graph.zip").is_file());

    // The run is recorded; a failing run is recorded too, with the stage that failed.
    let runs = lake.read_table("runs").unwrap();
    assert_eq!(common::rows(&runs), 1);
    assert_eq!(common::strings(&runs, "status"), [Some("ok".to_string())]);
    assert_eq!(common::strings(&runs, "stages"), [Some("index,labels,segment,graph,report".to_string())]);
    assert_eq!(common::strings(&runs, "model_id")[0].as_deref().map(str::len), Some(16));
    let failing = tmp.path().join("f.toml");
    fs::write(
        &failing,
        format!("lake = \"{}\"\n[index]\nroots = [\"{}\"]\n[graph]\noutput = \"{}\"\nsource = \"import:nothing\"\n", toml_path(lake.root()), toml_path(&common::sample_data().join("cmu")), toml_path(&out)),
    )
    .unwrap();
    let failed = bin().arg("run").arg(&failing).arg("--quiet").output().unwrap();
    assert_eq!(failed.status.code(), Some(2));
    let runs = lake.read_table("runs").unwrap();
    assert_eq!(common::rows(&runs), 2);
    let mut rows: Vec<(Option<String>, Option<String>, Option<String>)> = common::strings(&runs, "run_id")
        .into_iter()
        .zip(common::strings(&runs, "status"))
        .zip(common::strings(&runs, "error"))
        .map(|((a, b), c)| (a, b, c))
        .collect();
    rows.sort();
    assert_eq!(rows[1].1.as_deref(), Some("failed"));
    assert!(rows[1].2.as_deref().is_some_and(|e| e.starts_with("graph: ") && e.contains("import:nothing")), "{:?}", rows[1].2);
    assert!(out.join("motion_graph.zip").is_file(), "the failed export left the previous one in place");
}

#[test]
fn bad_pipeline_files_fail_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let write = |name: &str, body: &str| {
        let p = tmp.path().join(name);
        fs::write(&p, body).unwrap();
        p
    };
    let roots = toml_path(&common::sample_data().join("cmu"));
    let cases = [
        (write("key.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\nrootz = 1\n", toml_path(&lake))), "line 4"),
        (write("stage.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\n[reports]\n", toml_path(&lake))), "unknown field `reports`"),
        (write("type.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\nimage_height = \"tall\"\n", toml_path(&lake))), "invalid type"),
        (write("frame.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\nlocal_frame = \"world\"\n", toml_path(&lake))), "unknown variant `world`"),
        (write("missing.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}/nope\"]\n", toml_path(&lake))), "does not exist"),
        (write("model.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\n[segment]\nmodel = \"none.onnx\"\n", toml_path(&lake))), "[segment] model"),
    ];
    for (file, needle) in cases {
        let out = bin().arg("run").arg(&file).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{}", file.display());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{}: expected '{needle}' in {err}", file.display());
    }
    assert!(!lake.exists(), "a bad pipeline must not write anything");

    // Values are checked as the subcommands check their flags, by --check as by a run.
    let values = [
        ("gltf_fps = 0", "[index] gltf_fps (--gltf-fps) must be a positive number up to 10000, not 0"),
        ("scaling = \"dataset\"", "[index] scaling (--scaling) dataset needs a ranges file"),
        ("image_height = 5000", "[index] image_height (--image-height) must be 1 to 4096 rows, not 5000"),
        ("[graph]\noutput = \"o\"\nmin_confidence = 1.5", "[graph] min_confidence (--min-confidence) must be between 0 and 1"),
        ("[graph]\noutput = \"o\"\nclip_fps = 0", "[graph] clip_fps (--clip-fps) must be a rate above 0"),
    ];
    for (extra, needle) in values {
        let file = write("value.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\n{extra}\n", toml_path(&lake)));
        for check in [true, false] {
            let out = bin().arg("run").arg(&file).args(check.then_some("--check")).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{extra} (--check {check}): {err}");
            assert!(err.contains(needle), "{extra} (--check {check}): expected '{needle}' in {err}");
        }
    }
    // The same value on the command line gets the same message.
    let out = bin().args(["index", "--quiet", "--gltf-fps", "0", "--lake"]).arg(&lake).arg(common::sample_data().join("cmu")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(values[0].1), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(!lake.exists(), "a bad value must not write anything");

    // --check runs nothing either.
    let good = write("good.toml", &format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\n[labels]\n", toml_path(&lake)));
    let check = bin().arg("run").arg(&good).arg("--check").output().unwrap();
    assert_eq!(check.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&check.stdout).contains("index → labels"));
    assert!(!lake.exists());
}

/// Records what a run reports, as a program driving the library would.
#[derive(Default)]
struct Recorder {
    begun: Vec<motionlake::pipeline::Stage>,
    done: Vec<String>,
}

impl motionlake::pipeline::Observer for Recorder {
    fn begin(&mut self, stage: motionlake::pipeline::Stage) {
        self.begun.push(stage);
    }
    fn done(&mut self, outcome: &motionlake::pipeline::StageOutcome) {
        self.done.push(outcome.counts());
    }
}

#[test]
fn a_pipeline_runs_from_the_library_without_the_command_line() {
    use motionlake::pipeline::{self, Pipeline, RunSettings, Stage, StageOutcome};
    let tmp = tempfile::tempdir().unwrap();
    let (lake, out) = (tmp.path().join("lake"), tmp.path().join("graph"));
    let text = format!(
        "lake = \"{}\"\n[index]\nroots = [\"{}\"]\n[labels]\n[graph]\noutput = \"{}\"\nsource = \"auto:contact-v2\"\nclips = false\n",
        toml_path(&lake),
        toml_path(&common::sample_data().join("cmu")),
        toml_path(&out)
    );
    let p = Pipeline::from_toml(&text, "inline").unwrap().prepare().unwrap();
    let mut seen = Recorder::default();
    let outcome = pipeline::run(&p, &RunSettings { name: "inline".into(), ..RunSettings::default() }, &mut seen);
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    assert_eq!(seen.begun, [Stage::Index, Stage::Labels, Stage::Graph]);
    assert_eq!(seen.done.len(), 3);
    assert!(seen.done[0].starts_with("6 files read (0 failed)"), "{:?}", seen.done);
    let StageOutcome::Graph(graph) = &outcome.stages[2] else { panic!("the third stage is the graph: {:?}", outcome.stages) };
    assert!(graph.nodes > 0 && out.join("graph.json").is_file());
    assert_eq!((outcome.row.status.as_str(), outcome.row.stages.as_str()), ("ok", "index,labels,graph,report"));
    assert_eq!(outcome.report.as_deref(), Some(lake.join("report.html").as_path()));
    let runs = Lake::open(&lake).unwrap().read_table("runs").unwrap();
    assert_eq!(common::strings(&runs, "pipeline"), [Some("inline".to_string())]);

    // A failing stage is an error value naming the stage, and the run is still recorded.
    let bad = Pipeline::from_toml(&text.replace("auto:contact-v2", "import:nothing"), "inline").unwrap().prepare().unwrap();
    let failed = pipeline::run(&bad, &RunSettings::default(), &mut pipeline::Silent);
    let message = failed.error.map(|e| e.to_string()).unwrap_or_default();
    assert!(message.starts_with("graph: ") && message.contains("import:nothing"), "{message}");
    assert_eq!(failed.row.status, "failed");
    assert_eq!(common::rows(&Lake::open(&lake).unwrap().read_table("runs").unwrap()), 2);
}

#[test]
fn the_shipped_pipelines_parse() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines");
    // sample.toml's paths are relative to the project root.
    let sample = bin().current_dir(env!("CARGO_MANIFEST_DIR")).args(["run", "pipelines/sample.toml", "--check"]).output().unwrap();
    assert_eq!(sample.status.code(), Some(0), "{}", String::from_utf8_lossy(&sample.stderr));
    // nightly.toml names paths of a production machine: it parses, and only they are missing.
    let nightly = bin().arg("run").arg(dir.join("nightly.toml")).arg("--check").output().unwrap();
    let err = String::from_utf8_lossy(&nightly.stderr);
    assert!(err.contains("does not exist") && !err.contains("TOML parse error"), "{err}");
    // The experiments read the shared corpus beside the project.
    if Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus/bandai1").is_dir() {
        for file in ["thesis-comparison.toml", "thesis-comparison-long.toml", "cross-dataset.toml"] {
            let exp = bin().current_dir(env!("CARGO_MANIFEST_DIR")).args(["run", &format!("pipelines/experiments/{file}"), "--check"]).output().unwrap();
            assert_eq!(exp.status.code(), Some(0), "{file}: {}", String::from_utf8_lossy(&exp.stderr));
            assert!(String::from_utf8_lossy(&exp.stdout).contains("index → labels → experiment"), "{file}");
        }
    }
}

#[test]
fn an_experiment_stage_with_a_bad_value_is_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let roots = toml_path(&Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data"));
    for (bad, says) in [
        ("architectures = [\"cnn\"]", "unknown architecture 'cnn'"),
        ("folds = 1", "folds must be at least 2"),
        ("clean = false", "no condition to run"),
        ("dropout = 0.5", "unknown field `dropout`"),
        ("splits = [\"bandai1\"]", "is not TRAIN>TEST"),
        ("splits = [\"a>b\"]\nrecipes = [\"30fps+flip\"]", "unknown part 'flip'"),
        ("splits = [\"a>b\"]\nrandom = [40]", "trains on the clean labels"),
    ] {
        let file = tmp.path().join("bad.toml");
        std::fs::write(&file, format!("lake = \"{}\"\n[index]\nroots = [\"{roots}\"]\n[experiment]\n{bad}\n", toml_path(&lake))).unwrap();
        let out = bin().arg("run").arg(&file).arg("--check").output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {err}");
        assert!(err.contains(says), "{bad}: {err}");
        assert!(!lake.exists());
    }
}
