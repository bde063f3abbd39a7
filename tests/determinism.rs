//! Determinism: runs over the same input with different `--jobs` give identical table contents
//! (part-file names and row order may differ; the rows, sorted, may not).

mod common;

use std::path::Path;

use arrow_array::{Array, ArrayRef, BinaryArray, BooleanArray, Float32Array, Float64Array, Int32Array, Int64Array, ListArray, StringArray};
use indicatif::ProgressBar;
use motionlake::exports::{self, ExportOptions};
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::table::SourceRef;
use motionlake::lake::Lake;

/// Columns that name the run rather than describe the data.
const RUN_COLUMNS: [&str; 1] = ["run_id"];

fn cell(a: &ArrayRef, i: usize) -> String {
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

/// Every row of a table as text, run columns left out, sorted.
fn sorted_rows(lake: &Lake, table: &str) -> Vec<String> {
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

fn build(dir: &Path, jobs: usize) -> Lake {
    let roots = [common::sample_data()];
    index::run(&roots, &dir.join("lake"), &IndexOptions { jobs, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir.join("lake")).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().unwrap();
    pool.install(|| {
        contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
        exports::export(&lake, &ExportOptions::new(SourceRef::labels("auto:contact-v1")).unwrap(), &dir.join("graph"), &ProgressBar::hidden()).unwrap();
    });
    lake
}

#[test]
fn one_and_two_threads_give_identical_tables_and_exports() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let (one, two) = (build(&a, 1), build(&b, 2));
    let tables = index::TABLES.iter().copied().chain(["labels", "graph_nodes", "graph_edges", "graph_clips"]);
    for table in tables {
        let (x, y) = (sorted_rows(&one, table), sorted_rows(&two, table));
        assert!(!x.is_empty(), "{table} is empty");
        assert_eq!(x.len(), y.len(), "{table}: row counts differ");
        if let Some(k) = (0..x.len()).find(|&k| x[k] != y[k]) {
            panic!("{table}: first differing row\n  1 thread:  {}\n  2 threads: {}", x[k], y[k]);
        }
    }
    // The exported files are byte for byte the same.
    for file in ["graph.json", "segments.csv", "motion_graph/graph_definition.json", "motion_graph/skeleton.json"] {
        assert_eq!(std::fs::read(a.join("graph").join(file)).unwrap(), std::fs::read(b.join("graph").join(file)).unwrap(), "{file}");
    }
}
