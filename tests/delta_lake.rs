//! `motionlake delta`: the lake pushed to Delta Lake tables on an S3 server (moto's standalone
//! server from PyPI, started here on 127.0.0.1) and on a local path, read back by the deltalake
//! wheel, polars' scan_delta and DuckDB's delta_scan; retried, concurrent, stale and killed
//! pushes.

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::io::Read;
use std::net::{TcpListener, TcpStream};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use motionlake::lake::Lake;
use serde_json::Value;

/// The venv with deltalake, polars, DuckDB's delta extension and moto (`make test` sets
/// `MOTIONLAKE_DELTA_PYTHON`), or None after [`common::skip`].
fn delta_python() -> Option<PathBuf> {
    let Some(python) = std::env::var_os("MOTIONLAKE_DELTA_PYTHON").map(PathBuf::from) else {
        common::skip("MOTIONLAKE_DELTA_PYTHON is not set (make test sets it to the delta venv)");
        return None;
    };
    let ok = Command::new(&python).args(["-c", "import deltalake, polars, duckdb_extension_delta, duckdb_extension_httpfs, moto, boto3"]).output().is_ok_and(|o| o.status.success());
    if !ok {
        common::skip(&format!("{} lacks deltalake, polars, the DuckDB delta extension or moto (make test installs them)", python.display()));
        return None;
    }
    Some(python)
}

/// moto's S3 server on a free port of 127.0.0.1, with one bucket; stopped on drop.
struct S3Server {
    child: Child,
    endpoint: String,
}

impl S3Server {
    fn start(python: &Path, bucket: &str) -> S3Server {
        let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let server = python.with_file_name("moto_server");
        let child = Command::new(&server).args(["-H", "127.0.0.1", "-p", &port.to_string()]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap_or_else(|e| panic!("starting {}: {e}", server.display()));
        let endpoint = format!("http://127.0.0.1:{port}");
        let started = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(started.elapsed() < Duration::from_secs(60), "moto_server did not listen on {port}");
            std::thread::sleep(Duration::from_millis(100));
        }
        let s3 = S3Server { child, endpoint };
        let make = format!("import boto3; boto3.client('s3', endpoint_url='{}', aws_access_key_id='test', aws_secret_access_key='test', region_name='us-east-1').create_bucket(Bucket='{bucket}')", s3.endpoint);
        let out = Command::new(python).args(["-c", &make]).output().unwrap();
        assert!(out.status.success(), "creating bucket: {}", String::from_utf8_lossy(&out.stderr));
        s3
    }

    /// The environment every S3 client here gets: motionlake (object_store), deltalake, DuckDB.
    fn env(&self) -> Vec<(&'static str, String)> {
        vec![
            ("AWS_ENDPOINT_URL", self.endpoint.clone()),
            ("AWS_ACCESS_KEY_ID", "test".into()),
            ("AWS_SECRET_ACCESS_KEY", "test".into()),
            ("AWS_REGION", "us-east-1".into()),
            ("AWS_ALLOW_HTTP", "true".into()),
        ]
    }
}

impl Drop for S3Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn push_command(lake: &Path, to: &str, env: &[(&'static str, String)]) -> Command {
    let mut cmd = common::bin();
    cmd.args(["delta", "push", "--lake"]).arg(lake).args(["--to", to, "--json"]).envs(env.iter().map(|(k, v)| (*k, v.as_str())));
    cmd
}

/// `motionlake delta push --json`, which must succeed.
fn push(lake: &Path, to: &str, env: &[(&'static str, String)]) -> Value {
    let out = push_command(lake, to, env).output().unwrap();
    assert!(out.status.success(), "delta push failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// tests/delta/read_lake.py: every table of one lake version, counted by three readers.
fn read(python: &Path, to: &str, lake_version: Option<u64>, env: &[(&'static str, String)]) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/delta/read_lake.py");
    let mut cmd = Command::new(python);
    cmd.arg(&script).arg(to).envs(env.iter().map(|(k, v)| (*k, v.as_str())));
    if let Some(v) = lake_version {
        cmd.arg(v.to_string());
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "read_lake.py: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Rows per table as motionlake's own reader sees the published lake.
fn local_rows(lake: &Path) -> BTreeMap<String, u64> {
    let lake = Lake::open(lake).unwrap().pinned().unwrap();
    lake.published_tables().unwrap().into_iter().map(|t| (t.clone(), common::rows(&lake.read_table(&t).unwrap()) as u64)).collect()
}

/// Asserts every reader counted, per table, the rows motionlake has.
fn assert_reads(read: &Value, want: &BTreeMap<String, u64>, what: &str) {
    let tables = read["tables"].as_object().unwrap();
    let got: Vec<&String> = tables.keys().collect();
    assert_eq!(got, want.keys().collect::<Vec<_>>(), "{what}: tables");
    for (table, rows) in want {
        let t = &tables[table];
        for reader in ["recorded", "deltalake", "polars", "duckdb"] {
            assert_eq!(t[reader].as_u64(), Some(*rows), "{what}: {table} read by {reader}: {t}");
        }
    }
}

use common::{copy_sample, index_dir as index};

/// Per table, the Delta version the newest lake version names.
fn table_versions(read: &Value) -> BTreeMap<String, u64> {
    read["tables"].as_object().unwrap().iter().map(|(t, v)| (t.clone(), v["version"].as_u64().unwrap())).collect()
}

fn copy_dir(from: &Path, to: &Path) {
    let status = Command::new("cp").arg("-a").arg(from).arg(to).status().unwrap();
    assert!(status.success());
}

#[test]
fn a_lake_pushed_to_s3_reads_the_same_everywhere_and_survives_retries_races_and_kills() {
    let Some(python) = delta_python() else { return };
    let s3 = S3Server::start(&python, "studio");
    let env = s3.env();
    let to = "s3://studio/mocap/lake";
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("takes");
    let (sources, files) = copy_sample(&root);
    let lake = tmp.path().join("lake");
    index(&root, &lake);

    // Version 1: every table is created and committed, then lake_versions.
    let first = push(&lake, to, &env);
    let want1 = local_rows(&lake);
    assert_eq!(first["lake_version"], 1);
    assert_eq!(first["superseded_by"], Value::Null);
    assert_eq!(first["commits"].as_u64().unwrap() as usize, want1.len() + 1, "{first}");
    assert!(first["tables"].as_array().unwrap().iter().all(|t| t["outcome"] == "committed"), "{first}");
    let read1 = read(&python, to, None, &env);
    assert_eq!(read1["lake_version"], 1);
    assert_reads(&read1, &want1, "lake version 1");

    // The same version again: a no-op, not a duplicate.
    let again = push(&lake, to, &env);
    assert_eq!(again["commits"], 0, "{again}");
    assert_eq!(again["bytes_uploaded"], 0, "{again}");
    assert!(again["tables"].as_array().unwrap().iter().all(|t| t["outcome"] == "already-pushed"), "{again}");
    assert_eq!(again["lake_versions_version"], first["lake_versions_version"]);
    assert_eq!(table_versions(&read(&python, to, None, &env)), table_versions(&read1));

    // A copy of the lake as it is now, to push once the store is ahead of it.
    let stale = tmp.path().join("stale-lake");
    copy_dir(&lake, &stale);

    // Version 2: a take deleted from the archive is retracted, copy-on-write: the tables that
    // held its rows get removes and adds in one commit each.
    fs::remove_file(&files[0]).unwrap();
    index(&root, &lake);
    let second = push(&lake, to, &env);
    let want2 = local_rows(&lake);
    assert_eq!(second["lake_version"], 2);
    let rewritten: Vec<&Value> = second["tables"].as_array().unwrap().iter().filter(|t| t["files_removed"].as_u64().unwrap() > 0).collect();
    assert!(!rewritten.is_empty(), "no table lost a part file: {second}");
    assert!(rewritten.iter().all(|t| t["outcome"] == "committed" && t["files_added"].as_u64().unwrap() > 0), "{second}");
    assert!(want2["sequences"] < want1["sequences"], "the deleted take's sequence row is still there");
    assert_reads(&read(&python, to, None, &env), &want2, "lake version 2");
    // Time travel: lake version 1 is still readable, at the table versions it recorded.
    let back = read(&python, to, Some(1), &env);
    assert_reads(&back, &want1, "lake version 1 read after version 2");
    assert_eq!(table_versions(&back), table_versions(&read1));
    // ... and for motionlake itself: pulled into a new lake, version 1 has the rows of the copy
    // taken at version 1, table by table, and the newest version those of the lake.
    for (version, like) in [(Some(1), &stale), (None, &lake)] {
        let pulled = tmp.path().join(format!("pulled-{version:?}"));
        let mut cmd = common::bin();
        cmd.args(["delta", "pull", "--from", to, "--lake"]).arg(&pulled).envs(env.iter().map(|(k, v)| (*k, v.as_str())));
        if let Some(v) = version {
            cmd.args(["--as-of", &v.to_string()]);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "delta pull: {}", String::from_utf8_lossy(&out.stderr));
        let (got, want) = (Lake::open(&pulled).unwrap(), Lake::open(like).unwrap());
        assert_eq!(got.published_tables().unwrap(), want.published_tables().unwrap());
        for table in want.published_tables().unwrap() {
            assert_eq!(common::sorted_rows(&got, &table), common::sorted_rows(&want, &table), "pulled {version:?}: {table}");
        }
    }

    // ... and read in place by the reading commands, by URL, at either version.
    let cache = tmp.path().join("cache");
    for (as_of, want) in [("1", &want1), ("2", &want2)] {
        assert_eq!(count_sequences(to, Some(as_of), &cache, &env), want["sequences"], "query --lake {to} --as-of {as_of}");
    }

    // Version 3, pushed by two processes at once: each table gets one commit between them,
    // and lake_versions one set of rows.
    fs::copy(&sources[0], &files[0]).unwrap();
    index(&root, &lake);
    let before = table_versions(&read(&python, to, None, &env));
    let racers: Vec<Child> = (0..2).map(|_| push_command(&lake, to, &env).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()).collect();
    let results: Vec<Value> = racers
        .into_iter()
        .map(|c| {
            let out = c.wait_with_output().unwrap();
            assert!(out.status.success(), "a racing push failed: {}", String::from_utf8_lossy(&out.stderr));
            serde_json::from_slice(&out.stdout).unwrap()
        })
        .collect();
    let want3 = local_rows(&lake);
    let read3 = read(&python, to, None, &env);
    assert_eq!(read3["lake_version"], 3);
    assert_reads(&read3, &want3, "lake version 3 after two racing pushes");
    let after = table_versions(&read3);
    for (table, v) in &after {
        let commits: usize = results.iter().map(|r| r["tables"].as_array().unwrap().iter().filter(|t| t["table"] == table.as_str() && t["outcome"] == "committed").count()).sum();
        let moved = v - before.get(table).copied().unwrap_or(0);
        assert!(commits <= 1 && moved == commits as u64, "{table}: {commits} commits, Delta version {} → {v}", before.get(table).copied().unwrap_or(0));
    }
    let history = log(to, &env);
    assert_eq!(history.iter().filter(|v| v["lake_version"] == 3).count(), 1, "{history:?}");

    // The stale copy (lake version 1) must not overwrite version 3.
    let old = push(&stale, to, &env);
    assert_eq!(old["superseded_by"], 3, "{old}");
    assert_eq!(old["commits"], 0);
    assert_eq!(table_versions(&read(&python, to, None, &env)), after);

    // Version 4 pushed under kill -9 at seeded random moments, then once to completion: the
    // same rows as a clean push, each part file listed once.
    fs::remove_file(&files[1]).unwrap();
    index(&root, &lake);
    let mut rng = motionlake::random::SplitMix64::new(19);
    for _ in 0..4 {
        let mut child = push_command(&lake, to, &env).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
        std::thread::sleep(Duration::from_millis(rng.below(1500) as u64));
        let _ = Command::new("kill").args(["-9", &child.id().to_string()]).status();
        let _ = child.wait();
    }
    let last = push(&lake, to, &env);
    assert_eq!(last["lake_version"], 4);
    let want4 = local_rows(&lake);
    let read4 = read(&python, to, None, &env);
    assert_eq!(read4["lake_version"], 4);
    assert_reads(&read4, &want4, "lake version 4 after killed pushes");
    let local = Lake::open(&lake).unwrap().pinned().unwrap();
    for (table, t) in read4["tables"].as_object().unwrap() {
        assert_eq!(t["files"].as_u64().unwrap() as usize, local.table_files(table).unwrap().len(), "{table}: Delta lists another set of files than the lake has");
    }
    assert_eq!(log(to, &env).iter().filter(|v| v["lake_version"] == 4).count(), 1);
}

/// `motionlake query --lake LAKE [--as-of AS_OF] "SELECT count(*) FROM sequences"`, reading
/// Delta lakes through the cache `cache`.
fn count_sequences(lake: &str, as_of: Option<&str>, cache: &Path, env: &[(&'static str, String)]) -> u64 {
    let out = query_command(lake, as_of, cache, env).output().unwrap();
    assert!(out.status.success(), "query --lake {lake} --as-of {as_of:?}: {}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    rows[0]["n"].as_u64().unwrap()
}

fn query_command(lake: &str, as_of: Option<&str>, cache: &Path, env: &[(&'static str, String)]) -> Command {
    let mut cmd = common::bin();
    cmd.args(["query", "--format", "json", "--lake", lake]).env("MOTIONLAKE_CACHE_DIR", cache).envs(env.iter().map(|(k, v)| (*k, v.as_str())));
    if let Some(a) = as_of {
        cmd.args(["--as-of", a]);
    }
    cmd.arg("SELECT count(*) AS n FROM sequences");
    cmd
}

/// `motionlake delta log --json`.
fn log(to: &str, env: &[(&'static str, String)]) -> Vec<Value> {
    let out = common::bin().args(["delta", "log", "--to", to, "--json"]).envs(env.iter().map(|(k, v)| (*k, v.as_str()))).output().unwrap();
    assert!(out.status.success(), "delta log: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice::<Vec<Value>>(&out.stdout).unwrap()
}

#[test]
fn a_lake_pushed_to_a_local_path_reads_back_and_vacuum_removes_only_what_no_version_needs() {
    let Some(python) = delta_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("takes");
    let (_, files) = copy_sample(&root);
    let lake = tmp.path().join("lake");
    let to = tmp.path().join("delta");
    let to = to.to_str().unwrap();
    index(&root, &lake);
    push(&lake, to, &[]);
    let want1 = local_rows(&lake);
    fs::remove_file(&files[0]).unwrap();
    index(&root, &lake);
    let second = push(&lake, to, &[]);
    let removed: u64 = second["tables"].as_array().unwrap().iter().map(|t| t["files_removed"].as_u64().unwrap()).sum();
    assert!(removed > 0, "{second}");
    let want = local_rows(&lake);
    assert_reads(&read(&python, to, None, &[]), &want, "local Delta lake");

    // Time travel for motionlake's readers, by lake version and by the time each was pushed.
    let cache = tmp.path().join("cache");
    let history = log(to, &[]);
    let pushed_at = |v: usize| history[v - 1]["pushed_at"].as_str().unwrap().to_string();
    assert_eq!(count_sequences(to, None, &cache, &[]), want["sequences"]);
    assert_eq!(count_sequences(to, Some("1"), &cache, &[]), want1["sequences"]);
    assert_eq!(count_sequences(to, Some(&pushed_at(1)), &cache, &[]), want1["sequences"]);
    assert_eq!(count_sequences(to, Some(&pushed_at(2)), &cache, &[]), want["sequences"]);
    assert!(want1["sequences"] > want["sequences"]);
    // Version 2 was pulled after version 1: the part files they share are one file on disk.
    let versions: Vec<PathBuf> = fs::read_dir(fs::read_dir(&cache).unwrap().next().unwrap().unwrap().path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(versions.len(), 2, "{versions:?}");
    let linked = versions.iter().flat_map(|v| Lake::open(v).unwrap().pinned().unwrap().table_files("frames").unwrap()).filter(|f| fs::metadata(f).unwrap().nlink() > 1).count();
    assert!(linked >= 2, "no frames part file of version 2 is linked to version 1's");
    // Versions and times no lake version answers, and --as-of on a local lake, are errors.
    for (lake_arg, as_of, says) in [(to, "3", "no lake version 3"), (to, "1970-01-01", "no lake version pushed at or before 1970-01-01T00:00:00.000Z"), (to, "last week", "neither a lake version"), (lake.to_str().unwrap(), "1", "keeps only its current version")] {
        let out = query_command(lake_arg, Some(as_of), &cache, &[]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "--as-of {as_of}: {err}");
        assert!(err.contains(says), "--as-of {as_of}: {err}");
    }

    // A stray upload (as a killed push leaves) and the removed files go; what version 2 reads stays.
    let stray = Path::new(to).join("sequences").join("part-never-committed-00000.parquet");
    fs::write(&stray, b"PAR1").unwrap();
    let out = common::bin().args(["delta", "vacuum", "--to", to, "--retain", "0", "--json"]).output().unwrap();
    assert!(out.status.success(), "vacuum: {}", String::from_utf8_lossy(&out.stderr));
    let done: Vec<Value> = serde_json::from_slice(&out.stdout).unwrap();
    let deleted: u64 = done.iter().map(|t| t["files_deleted"].as_array().unwrap().len() as u64).sum();
    assert!(deleted > removed, "vacuum deleted {deleted} files; {removed} were removed and one was stray: {done:?}");
    assert!(!stray.exists());
    assert!(done.iter().all(|t| t["checkpointed"] == true));
    assert_reads(&read(&python, to, None, &[]), &want, "local Delta lake after vacuum");
    let mut text = String::new();
    fs::File::open(Path::new(to).join("frames/_delta_log/_last_checkpoint")).unwrap().read_to_string(&mut text).unwrap();
    assert!(text.contains("\"version\""), "{text}");
}

#[test]
fn a_pipeline_with_a_delta_table_pushes_after_its_run() {
    let Some(python) = delta_python() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("takes");
    copy_sample(&root);
    let lake = tmp.path().join("lake");
    let to = tmp.path().join("delta");
    let file = tmp.path().join("night.toml");
    fs::write(&file, format!("lake = \"{}\"\n\n[index]\nroots = [\"{}\"]\n\n[delta]\nto = \"{}\"\n", common::toml_path(&lake), common::toml_path(&root), common::toml_path(&to))).unwrap();
    let check = common::bin().args(["run", "--check"]).arg(&file).output().unwrap();
    assert!(String::from_utf8_lossy(&check.stdout).contains("then delta push to"), "{}", String::from_utf8_lossy(&check.stdout));
    for night in 1..=2u64 {
        let out = common::bin().args(["run", "--quiet"]).arg(&file).output().unwrap();
        assert!(out.status.success(), "night {night}: {}", String::from_utf8_lossy(&out.stderr));
        // Each run publishes twice (its tables, then its runs row): the push sees the last.
        let version = Lake::open(&lake).unwrap().version();
        let read = read(&python, to.to_str().unwrap(), None, &[]);
        assert_eq!(read["lake_version"].as_u64(), Some(version), "night {night}");
        assert_reads(&read, &local_rows(&lake), &format!("night {night}"));
    }
}
