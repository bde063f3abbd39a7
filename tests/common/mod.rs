//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use arrow_array::{Array, ArrayRef, BinaryArray, BooleanArray, Float32Array, Float64Array, Int32Array, Int64Array, ListArray, RecordBatch, StringArray};

/// Says why part of a test cannot run. Under `make test` (`MOTIONLAKE_REQUIRE_ALL=1`) that is a
/// failure: missing data or a missing tool must not pass for green. A developer running a subset
/// without the variable sees SKIP and the test goes on to its next part.
pub fn skip(why: &str) {
    if std::env::var_os("MOTIONLAKE_REQUIRE_ALL").is_some_and(|v| v == "1") {
        panic!("{why}; make test requires it (without MOTIONLAKE_REQUIRE_ALL=1 this part is skipped)");
    }
    eprintln!("SKIP: {why}");
}

/// The shared corpus, or None (after [`skip`]) where this checkout has none.
pub fn corpus(sub: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus").join(sub);
    if p.exists() {
        Some(p)
    } else {
        skip(&format!("{} is absent", p.display()));
        None
    }
}

/// `MOTIONLAKE_PYTHON` when it can import every one of `modules`, else None (after [`skip`]).
/// `make test` sets it to the setup venv, which has them all.
pub fn python_with(modules: &[&str]) -> Option<String> {
    let Ok(python) = std::env::var("MOTIONLAKE_PYTHON") else {
        skip(&format!("MOTIONLAKE_PYTHON is not set (make test sets it to the setup venv, which has {})", modules.join(", ")));
        return None;
    };
    for m in modules {
        let ok = std::process::Command::new(&python).args(["-c", &format!("import {m}")]).output().is_ok_and(|o| o.status.success());
        if !ok {
            skip(&format!("{python} has no {m} module (make setup installs it)"));
            return None;
        }
    }
    Some(python)
}

/// The project's sample data.
pub fn sample_data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data")
}

/// Rows in a set of batches.
pub fn rows(batches: &[RecordBatch]) -> usize {
    batches.iter().map(|b| b.num_rows()).sum()
}

/// All values of a string column, across batches (nulls as None).
pub fn strings(batches: &[RecordBatch], column: &str) -> Vec<Option<String>> {
    let mut out = Vec::new();
    for b in batches {
        let col = b.column_by_name(column).unwrap_or_else(|| panic!("no column {column}"));
        let col = col.as_any().downcast_ref::<StringArray>().unwrap_or_else(|| panic!("{column} is not utf8"));
        for i in 0..col.len() {
            out.push(col.is_valid(i).then(|| col.value(i).to_string()));
        }
    }
    out
}

/// The ONNX Runtime library, or `None` after a SKIP message. With `MOTIONLAKE_REQUIRE_ORT=1`
/// (set by `make test`) a missing library fails the test instead: CI must not skip silently.
pub fn ort_lib_or_skip() -> Option<PathBuf> {
    match motionlake::model::runtime::resolve_library(None) {
        Ok(p) => Some(p),
        Err(e) if std::env::var_os("MOTIONLAKE_REQUIRE_ORT").is_some_and(|v| v == "1") => {
            panic!("MOTIONLAKE_REQUIRE_ORT=1 but ONNX Runtime is not available: {e}")
        }
        Err(e) => {
            eprintln!("SKIP: ONNX Runtime is not available ({e})");
            None
        }
    }
}

/// Columns that name the run rather than describe the data.
pub const RUN_COLUMNS: [&str; 2] = ["run_id", "last_run"];

/// One value as text, for [`sorted_rows`].
pub fn cell(a: &ArrayRef, i: usize) -> String {
    if a.is_null(i) {
        return "∅".into();
    }
    let any = a.as_any();
    if let Some(v) = any.downcast_ref::<StringArray>() {
        return v.value(i).to_string();
    }
    if let Some(v) = any.downcast_ref::<Int32Array>() {
        return v.value(i).to_string();
    }
    if let Some(v) = any.downcast_ref::<Int64Array>() {
        return v.value(i).to_string();
    }
    // Bit patterns: "identical" means identical, not close.
    if let Some(v) = any.downcast_ref::<Float32Array>() {
        return format!("{:08x}", v.value(i).to_bits());
    }
    if let Some(v) = any.downcast_ref::<Float64Array>() {
        return format!("{:016x}", v.value(i).to_bits());
    }
    if let Some(v) = any.downcast_ref::<BooleanArray>() {
        return v.value(i).to_string();
    }
    if let Some(v) = any.downcast_ref::<BinaryArray>() {
        return blake3::hash(v.value(i)).to_hex().to_string();
    }
    if let Some(v) = any.downcast_ref::<ListArray>() {
        let inner = v.value(i);
        return format!("[{}]", (0..inner.len()).map(|k| cell(&inner, k)).collect::<Vec<_>>().join(","));
    }
    panic!("no formatter for {:?}", a.data_type());
}

/// Every row of a table as text (floats as bit patterns), run columns left out, sorted: equal
/// for two lakes exactly when their contents are, whatever the part files and row order.
pub fn sorted_rows(lake: &motionlake::lake::Lake, table: &str) -> Vec<String> {
    let mut rows = Vec::new();
    for b in lake.read_table(table).unwrap() {
        let schema = b.schema();
        let keep: Vec<usize> = (0..b.num_columns()).filter(|&c| !RUN_COLUMNS.contains(&schema.field(c).name().as_str())).collect();
        for i in 0..b.num_rows() {
            rows.push(keep.iter().map(|&c| cell(b.column(c), i)).collect::<Vec<_>>().join("|"));
        }
    }
    rows.sort();
    rows
}


/// The motionlake binary.
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

/// A path as a TOML string value ('/'-separated).
pub fn toml_path(p: &Path) -> String {
    p.display().to_string().replace('\\', "/")
}

/// Runs a pipeline like pipelines/sample.toml (index `roots`, auto-labels, the sample model's
/// segments, the graph into `dir/graph`) into `dir/lake`, and returns the lake directory.
pub fn run_sample_pipeline(dir: &Path, roots: &[PathBuf], ort: &Path) -> PathBuf {
    let (lake, graph) = (dir.join("lake"), dir.join("graph"));
    let model = sample_data().join("models/dtfcn-sample.onnx");
    let roots: Vec<String> = roots.iter().map(|r| format!("\"{}\"", toml_path(r))).collect();
    let pipeline = dir.join("pipeline.toml");
    let text = format!(
        "lake = \"{}\"\n[index]\nroots = [{}]\n[labels]\n[segment]\nmodel = \"{}\"\n[graph]\noutput = \"{}\"\nmin_frames = 10\n",
        toml_path(&lake),
        roots.join(", "),
        toml_path(&model),
        toml_path(&graph)
    );
    std::fs::write(&pipeline, text).unwrap();
    let out = bin().arg("run").arg(&pipeline).args(["--quiet", "--ort-lib"]).arg(ort).output().unwrap();
    assert!(out.status.success(), "pipeline failed: {}", String::from_utf8_lossy(&out.stderr));
    lake
}

/// Tables whose rows must equal a clean run's.
pub const COMPARED: [&str; 6] = ["sequences", "skeletons", "frames", "motion_images", "joint_maps", "manifest"];

pub fn assert_same_lake(got: &motionlake::lake::Lake, want: &motionlake::lake::Lake, what: &str) {
    for table in COMPARED {
        let (g, w) = (sorted_rows(got, table), sorted_rows(want, table));
        assert!(!w.is_empty(), "{table} is empty in the clean lake");
        assert_eq!(g.len(), w.len(), "{what}: {table} has {} rows, a clean run {}", g.len(), w.len());
        if let Some(k) = (0..g.len()).find(|&k| g[k] != w[k]) {
            panic!("{what}: {table} differs from a clean run\n  got:   {:.300}\n  clean: {:.300}", g[k], w[k]);
        }
    }
}


/// A card for an untrained network of `arch` (classes named `class0`, ...).
pub fn card_for(arch: &motionlake::model::Architecture) -> motionlake::model::ModelCard {
    motionlake::model::ModelCard {
        format: motionlake::model::card::CARD_FORMAT.to_string(),
        model_id: String::new(),
        labels: (0..arch.classes).map(|c| format!("class{c}")).collect(),
        label_map: "test-random".to_string(),
        architecture: arch.clone(),
        receptive_field: arch.receptive_field(),
        canonical_joints: (0..19).map(|j| format!("joint{j}")).collect(),
        image_frame: "body".to_string(),
        image_scaling: "per_take".to_string(),
        dataset_ranges: None,
        frame_rate: None,
        temperature: None,
        min_seconds: None,
        training: serde_json::json!({ "note": "randomly initialized, untrained" }),
        motionlake_version: env!("CARGO_PKG_VERSION").to_string(),
    }
}

/// Debian's Chromium, or None after a SKIP message; with MOTIONLAKE_REQUIRE_CHROMIUM=1 (set by
/// `make test`, whose setup installs it) a missing browser fails the test.
pub fn chromium() -> Option<PathBuf> {
    for name in ["chromium", "chromium-browser"] {
        if let Ok(out) = std::process::Command::new("which").arg(name).output() {
            if out.status.success() {
                return Some(PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()));
            }
        }
    }
    if std::env::var_os("MOTIONLAKE_REQUIRE_CHROMIUM").is_some_and(|v| v == "1") {
        panic!("MOTIONLAKE_REQUIRE_CHROMIUM=1 but chromium is not installed");
    }
    eprintln!("SKIP: chromium is not installed (make test installs Debian's chromium)");
    None
}

pub fn headless(chromium: &Path, profile: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(chromium);
    // The flags keep Chromium off the network (this machine has none) and out of the sandbox root refuses.
    c.args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// Copies every motion file of sample_data's cmu, games105 and gltf sets into `dir`, flat (as
/// `<set>-<name>`): (the sources, the copies), sorted alike.
pub fn copy_sample(dir: &Path) -> (Vec<PathBuf>, Vec<PathBuf>) {
    std::fs::create_dir_all(dir).unwrap();
    let mut out = Vec::new();
    for set in ["cmu", "games105", "gltf"] {
        for e in std::fs::read_dir(sample_data().join(set)).unwrap().flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "bvh" || x == "glb" || x == "gltf") {
                let dest = dir.join(format!("{set}-{}", e.file_name().to_string_lossy()));
                std::fs::copy(&p, &dest).unwrap();
                out.push((p, dest));
            }
        }
    }
    out.sort();
    out.into_iter().unzip()
}

/// `motionlake index ROOT --lake LAKE` through the library, two workers, no progress bar.
pub fn index_dir(root: &Path, lake: &Path) -> motionlake::index::IndexSummary {
    let options = motionlake::index::IndexOptions { jobs: 2, ..motionlake::index::IndexOptions::default() };
    motionlake::index::run(&[root.to_path_buf()], lake, &options, &indicatif::ProgressBar::hidden()).expect("index run")
}
