//! Determinism: runs over the same input with different `--jobs` give identical table contents
//! (part-file names and row order may differ; the rows, sorted, may not).

mod common;

use std::path::Path;

use indicatif::ProgressBar;
use motionlake::exports::{self, ExportOptions};
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::table::SourceRef;
use motionlake::lake::Lake;

fn build(dir: &Path, jobs: usize) -> Lake {
    let roots = [common::sample_data()];
    index::run(&roots, &dir.join("lake"), &IndexOptions { jobs, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    let lake = Lake::open(&dir.join("lake")).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs).build().unwrap();
    pool.install(|| {
        contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
        exports::export(&lake, &ExportOptions::new(SourceRef::labels("auto:contact-v2")).unwrap(), &dir.join("graph"), &ProgressBar::hidden()).unwrap();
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
        let (x, y) = (common::sorted_rows(&one, table), common::sorted_rows(&two, table));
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
