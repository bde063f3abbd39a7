//! `motionlake query`: the README's examples give the answers the tables hold, every table is
//! registered with the row count DuckDB and pyarrow see, and wrong queries fail clearly.

#![cfg(feature = "sql")]

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use arrow_array::{Array, Float32Array, Float64Array, Int32Array, StringArray};
use motionlake::lake::Lake;
use serde_json::Value;

/// The SQL of every `motionlake query --lake out/lake "..."` line in the README, in order.
fn readme_queries() -> Vec<String> {
    let readme = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    readme
        .lines()
        .filter_map(|l| l.trim().strip_prefix("motionlake query --lake out/lake \""))
        .filter_map(|rest| rest.strip_suffix('"'))
        .map(str::to_string)
        .collect()
}

fn query_json(lake: &Path, sql: &str) -> Vec<serde_json::Map<String, Value>> {
    let out = common::bin().args(["query", "--format", "json", "--lake"]).arg(lake).arg(sql).output().unwrap();
    assert!(out.status.success(), "{sql}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&out.stdout)));
    v.as_array().unwrap().iter().map(|r| r.as_object().unwrap().clone()).collect()
}

/// One segments row with its take's path.
struct Seg {
    path: String,
    sequence_id: String,
    model_id: String,
    index: i32,
    primitive: String,
    start: i64,
    end: i64,
    seconds: f64,
    confidence: f32,
}

fn segments(lake: &Lake) -> Vec<Seg> {
    let paths: BTreeMap<String, String> = motionlake::lake::read::sequences(lake).unwrap().into_iter().map(|s| (s.sequence_id, s.source_path)).collect();
    let mut out = Vec::new();
    for b in lake.read_table("segments").unwrap() {
        let s = |n: &str| b.column_by_name(n).unwrap().as_any().downcast_ref::<StringArray>().unwrap().clone();
        let (ids, models, prims) = (s("sequence_id"), s("model_id"), s("primitive"));
        let idx = b.column_by_name("segment_index").unwrap().as_any().downcast_ref::<Int32Array>().unwrap().clone();
        let i32s = |n: &str| b.column_by_name(n).unwrap().as_any().downcast_ref::<Int32Array>().unwrap().clone();
        let f64s = |n: &str| b.column_by_name(n).unwrap().as_any().downcast_ref::<Float64Array>().unwrap().clone();
        let (start, end, t0, t1) = (i32s("start_frame"), i32s("end_frame"), f64s("start_time"), f64s("end_time"));
        let conf = b.column_by_name("confidence").unwrap().as_any().downcast_ref::<Float32Array>().unwrap().clone();
        for i in 0..b.num_rows() {
            out.push(Seg {
                path: paths[ids.value(i)].clone(),
                sequence_id: ids.value(i).to_string(),
                model_id: models.value(i).to_string(),
                index: idx.value(i),
                primitive: prims.value(i).to_string(),
                start: i64::from(start.value(i)),
                end: i64::from(end.value(i)),
                seconds: t1.value(i) - t0.value(i),
                confidence: conf.value(i),
            });
        }
    }
    out
}

fn text(row: &serde_json::Map<String, Value>, k: &str) -> String {
    row[k].as_str().unwrap_or_else(|| panic!("{k} is not text in {row:?}")).to_string()
}

fn int(row: &serde_json::Map<String, Value>, k: &str) -> i64 {
    row[k].as_i64().unwrap_or_else(|| panic!("{k} is not an integer in {row:?}"))
}

fn real(row: &serde_json::Map<String, Value>, k: &str) -> f64 {
    row[k].as_f64().unwrap_or_else(|| panic!("{k} is not a number in {row:?}"))
}

fn sample_lake(tmp: &Path) -> Option<std::path::PathBuf> {
    let ort = common::ort_lib_or_skip()?;
    Some(common::run_sample_pipeline(tmp, &[common::sample_data()], &ort))
}

#[test]
fn readme_examples_give_the_answers_the_tables_hold() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake_dir) = sample_lake(tmp.path()) else { return };
    let lake = Lake::open(&lake_dir).unwrap();
    let segs = segments(&lake);
    assert!(segs.len() > 50, "the sample model segments the sample takes");
    let queries = readme_queries();
    assert_eq!(queries.len(), 4, "the README shows four query examples: {queries:?}");

    // 1. Primitive counts per take.
    let got: BTreeMap<(String, String), i64> = query_json(&lake_dir, &queries[0]).iter().map(|r| ((text(r, "source_path"), text(r, "primitive")), int(r, "segments"))).collect();
    let mut want: BTreeMap<(String, String), i64> = BTreeMap::new();
    for s in &segs {
        *want.entry((s.path.clone(), s.primitive.clone())).or_default() += 1;
    }
    assert_eq!(got, want);

    // 2. The longest left steps, longest first.
    let got: Vec<(String, i64, i64)> = query_json(&lake_dir, &queries[1]).iter().map(|r| (text(r, "source_path"), int(r, "start_frame"), int(r, "end_frame"))).collect();
    let mut left: Vec<&Seg> = segs.iter().filter(|s| s.primitive == "left_step").collect();
    let rounded = |x: f64| (x * 1000.0).round() / 1000.0;
    left.sort_by(|a, b| rounded(b.seconds).total_cmp(&rounded(a.seconds)).then(a.path.cmp(&b.path)).then(a.start.cmp(&b.start)));
    let want: Vec<(String, i64, i64)> = left.iter().take(10).map(|s| (s.path.clone(), s.start, s.end)).collect();
    assert!(!want.is_empty());
    assert_eq!(got, want);

    // 3. Transition counts between consecutive segments of a take.
    let got: BTreeMap<(String, String), i64> = query_json(&lake_dir, &queries[2]).iter().map(|r| ((text(r, "from_primitive"), text(r, "to_primitive")), int(r, "transitions"))).collect();
    let mut by_take: BTreeMap<(&str, &str), Vec<&Seg>> = BTreeMap::new();
    for s in &segs {
        by_take.entry((&s.sequence_id, &s.model_id)).or_default().push(s);
    }
    let mut want: BTreeMap<(String, String), i64> = BTreeMap::new();
    for list in by_take.values_mut() {
        list.sort_by_key(|s| s.index);
        for pair in list.windows(2) {
            *want.entry((pair[0].primitive.clone(), pair[1].primitive.clone())).or_default() += 1;
        }
    }
    assert!(want.values().sum::<i64>() > 20);
    assert_eq!(got, want);

    // 4. Takes with low mean confidence.
    let got: Vec<(String, f64)> = query_json(&lake_dir, &queries[3]).iter().map(|r| (text(r, "source_path"), real(r, "mean_confidence"))).collect();
    let mut sums: BTreeMap<&str, (f64, usize)> = BTreeMap::new();
    for s in &segs {
        let e = sums.entry(&s.path).or_default();
        e.0 += f64::from(s.confidence);
        e.1 += 1;
    }
    let want: BTreeSet<String> = sums.iter().filter(|(_, (t, n))| (t / *n as f64) < 0.9).map(|(p, _)| p.to_string()).collect();
    assert_eq!(got.iter().map(|(p, _)| p.clone()).collect::<BTreeSet<_>>(), want);
    for (p, mean) in &got {
        let (t, n) = sums[p.as_str()];
        assert!((mean - t / n as f64).abs() < 1e-3, "{p}: {mean} vs {}", t / n as f64);
    }
    assert!(got.windows(2).all(|w| w[0].1 <= w[1].1), "sorted by mean confidence");
}

#[test]
fn every_table_has_the_same_row_count_in_motionlake_duckdb_and_pyarrow() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake_dir) = sample_lake(tmp.path()) else { return };
    let lake = Lake::open(&lake_dir).unwrap();
    let tables = lake.published_tables().unwrap();
    for t in ["sequences", "frames", "motion_images", "skeletons", "joint_maps", "manifest", "labels", "segments", "frame_predictions", "graph_nodes", "graph_edges", "graph_clips", "runs"] {
        assert!(tables.contains(&t.to_string()), "{t} is not published: {tables:?}");
    }
    let mut ours = BTreeMap::new();
    for t in &tables {
        let n = common::rows(&lake.read_table(t).unwrap()) as i64;
        let rows = query_json(&lake_dir, &format!("SELECT count(*) AS n FROM {t}"));
        assert_eq!(int(&rows[0], "n"), n, "{t}: motionlake query and the lake reader disagree");
        ours.insert(t.clone(), n);
    }
    let Some(python) = common::python_with(&["duckdb", "pyarrow"]) else { return };
    let script = r#"
import sys, glob, duckdb, pyarrow.parquet as pq, pyarrow.dataset as ds
lake = sys.argv[1]
for table in sys.argv[2:]:
    pattern = f"{lake}/{table}/*.parquet"
    n_duck = duckdb.sql(f"select count(*) from '{pattern}'").fetchall()[0][0]
    n_arrow = sum(pq.read_metadata(f).num_rows for f in glob.glob(pattern))
    n_ds = ds.dataset(f"{lake}/{table}", format="parquet").count_rows()
    print(table, n_duck, n_arrow, n_ds)
"#;
    let out = Command::new(python).arg("-c").arg(script).arg(&lake_dir).args(&tables).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), tables.len());
    for line in stdout.lines() {
        let parts: Vec<&str> = line.split_whitespace().collect();
        let n = ours[parts[0]].to_string();
        assert_eq!(&parts[1..], &[n.as_str(); 3], "{line}: DuckDB, pyarrow and pyarrow.dataset against motionlake's {n}");
    }
}

#[test]
fn formats_files_and_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let out = common::bin().args(["index", "-q", "--lake"]).arg(&lake_dir).arg(common::sample_data().join("games105")).output().unwrap();
    assert!(out.status.success());
    let q = |args: &[&str]| common::bin().arg("query").arg("--lake").arg(&lake_dir).args(args).output().unwrap();

    let table = q(&["SELECT source_path, frame_count FROM sequences ORDER BY source_path"]);
    assert!(table.status.success());
    let text = String::from_utf8_lossy(&table.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("source_path") && lines[0].contains("frame_count"), "{text}");
    assert!(lines[1].starts_with('─') && lines.last() == Some(&"(6 rows)"), "{text}");

    let csv = q(&["--format", "csv", "SELECT source_path, frame_count FROM sequences"]);
    let csv = String::from_utf8_lossy(&csv.stdout).into_owned();
    assert_eq!(csv.lines().next(), Some("source_path,frame_count"));
    assert_eq!(csv.lines().count(), 7);
    let nd = q(&["--format", "ndjson", "SELECT frame FROM frames"]);
    assert_eq!(String::from_utf8_lossy(&nd.stdout).lines().count() as u64, common::rows(&Lake::open(&lake_dir).unwrap().read_table("frames").unwrap()) as u64);

    // Parquet to a file, read back by the parquet crate; no temporary file is left.
    let file = tmp.path().join("frames.parquet");
    let pq = q(&["--format", "parquet", "-o", file.to_str().unwrap(), "SELECT sequence_id, frame, positions FROM frames WHERE frame < 10"]);
    assert!(pq.status.success(), "{}", String::from_utf8_lossy(&pq.stderr));
    let reader = parquet::file::reader::SerializedFileReader::new(std::fs::File::open(&file).unwrap()).unwrap();
    use parquet::file::reader::FileReader;
    assert_eq!(reader.metadata().file_metadata().num_rows(), 60);
    assert!(std::fs::read_dir(tmp.path()).unwrap().flatten().all(|e| !e.file_name().to_string_lossy().ends_with(".tmp")));
    let no_file = q(&["--format", "parquet", "SELECT 1"]);
    assert_eq!(no_file.status.code(), Some(2));

    // Wrong table, wrong column: exit 2, named, with what exists.
    let bad = q(&["SELECT * FROM segmentz"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("segmentz") && err.contains("sequences, skeletons"), "{err}");
    let bad = q(&["SELECT nocolumn FROM sequences"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("nocolumn") && err.contains("source_path"), "{err}");
    // An empty table is still there, with its columns.
    let empty = q(&["--format", "json", "SELECT count(*) AS n FROM segments"]);
    assert!(empty.status.success(), "{}", String::from_utf8_lossy(&empty.stderr));
    assert_eq!(String::from_utf8_lossy(&empty.stdout).trim(), r#"[{"n":0}]"#);
    let not_lake = common::bin().args(["query", "--lake"]).arg(tmp.path().join("nowhere")).arg("SELECT 1").output().unwrap();
    assert_eq!(not_lake.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&not_lake.stderr).contains("not a motionlake lake"));
}
