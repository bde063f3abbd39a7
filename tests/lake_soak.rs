//! Two writers, one lake: every kind of writing command, run against one lake in overlapping
//! seeded random order, some killed by SIGKILL at random moments, while readers loop over the
//! lake. Afterwards one clean pass of the same commands must leave exactly the lake that pass
//! alone gives on a fresh lake, with no staging left behind; and no reader ever saw a half
//! published run.
//!
//! Bounded: a fixed number of rounds of short commands (about a minute in a release build).

mod common;

use std::collections::{BTreeMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::bin;
use motionlake::lake::Lake;

/// Seeded, so a failure replays.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// The soak's world: three archives, one lake, one graph folder, the model and ONNX Runtime.
struct World {
    roots: [PathBuf; 3],
    model: PathBuf,
    ort: PathBuf,
    tmp: PathBuf,
}

/// The kinds of job; a job is one command, or the three of a sharded index.
const JOBS: [&str; 9] = ["index a", "index b", "index c", "labels auto", "segment", "graph", "compact", "run", "shards b"];

impl World {
    /// The command lines of job `kind` on `lake` (the sharded index is three, in order).
    fn commands(&self, kind: &str, lake: &Path) -> Vec<Command> {
        let graph_out = lake.with_extension("graph");
        let mut c = bin();
        match kind {
            "index a" | "index b" | "index c" => {
                let root = &self.roots[(kind.as_bytes()[6] - b'a') as usize];
                c.args(["index", "-q", "-j", "1", "--lake"]).arg(lake).arg(root);
            }
            "labels auto" => {
                c.args(["labels", "auto", "--lake"]).arg(lake);
            }
            "segment" => {
                c.args(["segment", "--quiet", "--lake"]).arg(lake).arg("--model").arg(&self.model).arg("--ort-lib").arg(&self.ort);
            }
            "graph" => {
                c.args(["graph", "--quiet", "--lake"]).arg(lake).args(["--source", "labels", "--min-frames", "10", "-o"]).arg(&graph_out);
            }
            "compact" => {
                c.args(["compact", "--lake"]).arg(lake);
            }
            "run" => {
                let pipeline = self.tmp.join(format!("{}.toml", lake.file_name().unwrap().to_string_lossy()));
                if !pipeline.exists() {
                    let text = format!("lake = \"{}\"\n[index]\nroots = [\"{}\"]\n[labels]\nauto = true\n", common::toml_path(lake), common::toml_path(&self.roots[0]));
                    fs::write(&pipeline, text).unwrap();
                }
                c.args(["run", "--quiet"]).arg(&pipeline);
            }
            "shards b" => {
                let stage = |k: u32| {
                    let mut c = bin();
                    c.args(["index", "-q", "-j", "1", "--shard", &format!("{k}/2"), "--lake"]).arg(lake).arg(&self.roots[1]);
                    c
                };
                let mut commit = bin();
                commit.args(["commit", "--lake"]).arg(lake);
                return vec![stage(1), stage(2), commit];
            }
            other => panic!("no job {other}"),
        }
        vec![c]
    }

    /// Runs job `kind` to completion and panics unless every command succeeds.
    fn run_clean(&self, kind: &str, lake: &Path) {
        for mut c in self.commands(kind, lake) {
            let out = c.output().unwrap();
            assert!(out.status.success(), "{kind} failed on {}: {}", lake.display(), String::from_utf8_lossy(&out.stderr));
        }
    }
}

/// What one job of the soak did.
struct Outcome {
    kind: &'static str,
    started: Instant,
    ended: Instant,
    killed: bool,
    stderr: String,
    success: bool,
}

/// Runs `commands` in order, killing the one running at `kill_at` (if given); stops at the first
/// command that does not complete.
fn run_job(kind: &'static str, commands: Vec<Command>, delay: Duration, kill_at: Option<Duration>) -> Outcome {
    std::thread::sleep(delay);
    let started = Instant::now();
    let (mut killed, mut success, mut stderr) = (false, true, String::new());
    for mut c in commands {
        let mut child: Child = c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
        loop {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            if kill_at.is_some_and(|k| started.elapsed() >= k) && !killed {
                // SAFETY: kill(2) with the pid of a child this thread spawned and has not reaped.
                unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
                killed = true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let out = child.wait_with_output().unwrap();
        stderr.push_str(&String::from_utf8_lossy(&out.stderr));
        if !out.status.success() {
            success = false;
            break;
        }
    }
    Outcome { kind, started, ended: Instant::now(), killed, stderr, success }
}

/// Checks one pinned version of the lake: unique keys in every table, and every take referred
/// to by another table present in `sequences`. Returns the problems found.
fn check_version(lake: &Lake) -> Vec<String> {
    let mut problems = Vec::new();
    let keys = |table: &str, columns: &[&str]| -> Vec<String> {
        let mut out = Vec::new();
        for b in lake.read_table(table).unwrap_or_else(|e| panic!("a pinned reader could not read {table}: {e}")) {
            let cols: Vec<_> = columns.iter().map(|c| b.column_by_name(c).unwrap_or_else(|| panic!("{table} has no {c}")).clone()).collect();
            for i in 0..b.num_rows() {
                out.push(cols.iter().map(|c| common::cell(c, i)).collect::<Vec<_>>().join("|"));
            }
        }
        out
    };
    let ids: HashSet<String> = keys("sequences", &["sequence_id"]).into_iter().collect();
    let tables: [(&str, &[&str]); 7] = [
        ("sequences", &["sequence_id"]),
        ("manifest", &["source_key"]),
        ("motion_images", &["sequence_id", "frame"]),
        ("frames", &["sequence_id", "frame"]),
        ("labels", &["sequence_id", "source", "start_frame"]),
        ("segments", &["sequence_id", "model_id", "start_frame"]),
        ("frame_predictions", &["sequence_id", "model_id", "frame"]),
    ];
    for (table, columns) in tables {
        let rows = keys(table, columns);
        let unique: HashSet<&String> = rows.iter().collect();
        if unique.len() != rows.len() {
            problems.push(format!("{table}: {} rows but {} distinct keys {columns:?}", rows.len(), unique.len()));
        }
        if columns[0] == "sequence_id" {
            // The key starts with the take.
            let orphans = rows.iter().filter(|r| !ids.contains(r.split('|').next().unwrap_or(""))).count();
            if orphans > 0 {
                problems.push(format!("{table}: {orphans} rows of takes that sequences does not have"));
            }
        }
    }
    problems
}

/// A DuckDB reader loop (Python), run beside the soak until `stop` exists: through pinned
/// snapshots it checks keys and takes across tables; through the table links (the plain glob
/// every tool uses) it checks keys per table, retrying when a publication lands between its
/// listing and its reading. Prints a JSON summary.
const DUCKDB_READER: &str = r#"
import duckdb, fcntl, json, os, sys, time
lake, stop = sys.argv[1], sys.argv[2]
con = duckdb.connect()
out = {"pinned": 0, "glob": 0, "glob_retries": 0, "violations": []}
def dups(path, keys):
    n, d = con.execute(f"select count(*), count(distinct ({keys})) from read_parquet('{path}/*.parquet')").fetchone()
    return n - d
while not os.path.exists(stop):
    current = os.path.join(lake, ".lake", "current")
    with open(os.path.join(lake, ".lake", "readers"), "a+") as readers:
        fcntl.flock(readers, fcntl.LOCK_SH)
        if os.path.islink(current):
            snap = os.path.join(lake, ".lake", os.readlink(current))
            have = set(os.listdir(snap))
            for table, keys in [("sequences", "sequence_id"), ("frames", "sequence_id, frame"), ("labels", "source, sequence_id, start_frame"), ("segments", "model_id, sequence_id, start_frame")]:
                if table in have and os.listdir(os.path.join(snap, table)):
                    if dups(os.path.join(snap, table), keys):
                        out["violations"].append(f"pinned {table}: duplicate keys")
            for table in ["frames", "labels", "segments"]:
                if table in have and os.listdir(os.path.join(snap, table)) and os.listdir(os.path.join(snap, "sequences")):
                    orphans = con.execute(f"select count(*) from (select distinct sequence_id from read_parquet('{snap}/{table}/*.parquet')) t anti join read_parquet('{snap}/sequences/*.parquet') s using (sequence_id)").fetchone()[0]
                    if orphans:
                        out["violations"].append(f"pinned {table}: {orphans} takes not in sequences")
            out["pinned"] += 1
    for table, keys in [("sequences", "sequence_id"), ("labels", "source, sequence_id, start_frame")]:
        path = os.path.join(lake, table)
        try:
            if os.path.isdir(path) and os.listdir(path) and dups(path, keys):
                out["violations"].append(f"glob {table}: duplicate keys")
            out["glob"] += 1
        except (duckdb.IOException, duckdb.InvalidInputException, FileNotFoundError) as e:
            out["glob_retries"] += 1
    time.sleep(0.02)
print(json.dumps(out))
"#;

#[test]
fn overlapping_writers_and_kills_leave_the_lake_a_clean_sequence_would() {
    let Some(ort) = common::ort_lib_or_skip() else { return };
    let python = std::env::var_os("MOTIONLAKE_PYTHON").map(PathBuf::from);
    if python.is_none() && std::env::var_os("MOTIONLAKE_REQUIRE_ORT").is_some_and(|v| v == "1") {
        panic!("make test sets MOTIONLAKE_PYTHON (the venv with duckdb) for the DuckDB reader of this test");
    }
    let tmp = tempfile::tempdir().unwrap();
    let sample = common::sample_data();
    let roots = ["cmu", "games105", "gltf"].map(|d| {
        let to = tmp.path().join("archive").join(d);
        fs::create_dir_all(&to).unwrap();
        for e in fs::read_dir(sample.join(d)).unwrap().flatten() {
            if e.path().is_file() {
                fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
        to
    });
    let world = World { roots, model: sample.join("models/dtfcn-sample.onnx"), ort, tmp: tmp.path().to_path_buf() };
    let lake_dir = tmp.path().join("soak");
    // Last night's lake: takes and labels exist, so every job has something to do.
    world.run_clean("index a", &lake_dir);
    world.run_clean("labels auto", &lake_dir);

    // Readers: the library's pinned reader in a thread, DuckDB in a process.
    let stop = Arc::new(AtomicBool::new(false));
    let reader_problems: Arc<Mutex<Vec<String>>> = Arc::default();
    let reader = {
        let (stop, problems, lake_dir) = (stop.clone(), reader_problems.clone(), lake_dir.clone());
        std::thread::spawn(move || {
            let (mut versions, mut queries) = (0u64, 0u64);
            while !stop.load(Ordering::Relaxed) {
                if let Ok(lake) = Lake::open(&lake_dir).and_then(|l| l.pinned()) {
                    let found = check_version(&lake);
                    problems.lock().unwrap().extend(found);
                    versions += 1;
                }
                // `motionlake query` reads one version of every table it joins.
                if cfg!(feature = "sql") && versions % 5 == 0 {
                    let sql = "SELECT 'dups' AS k, count(*) - count(DISTINCT sequence_id) AS v FROM sequences \
                               UNION ALL SELECT 'labels' AS k, count(*) AS v FROM labels \
                               UNION ALL SELECT 'joined' AS k, count(*) AS v FROM labels JOIN sequences USING (sequence_id)";
                    let out = bin().args(["query", "--format", "csv", "--lake"]).arg(&lake_dir).arg(sql).output().unwrap();
                    if out.status.success() {
                        let text = String::from_utf8_lossy(&out.stdout).to_string();
                        let v: BTreeMap<&str, &str> = text.lines().skip(1).filter_map(|l| l.split_once(',')).collect();
                        if v.get("dups") != Some(&"0") || v.get("labels") != v.get("joined") || v.len() != 3 {
                            problems.lock().unwrap().push(format!("motionlake query saw {text:?}"));
                        }
                        queries += 1;
                    } else {
                        problems.lock().unwrap().push(format!("motionlake query failed: {}", String::from_utf8_lossy(&out.stderr)));
                    }
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            (versions, queries)
        })
    };
    let stop_file = tmp.path().join("stop-readers");
    let duck = python.as_ref().map(|py| {
        Command::new(py).arg("-c").arg(DUCKDB_READER).arg(&lake_dir).arg(&stop_file).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
    });

    // The soak: rounds of 2 to 5 overlapping jobs, about one in three killed somewhere inside.
    let mut rng = Lcg(0x5eed_0000_0021_2026);
    let soak_started = Instant::now();
    let mut outcomes: Vec<Outcome> = Vec::new();
    for _round in 0..30 {
        let n = 2 + rng.below(4) as usize;
        let mut handles = Vec::new();
        let mut chosen = Vec::new();
        for _ in 0..n {
            let mut kind = JOBS[rng.below(JOBS.len() as u64) as usize];
            // One set of shards is staged at a time (that is what `commit` commits).
            while kind == "shards b" && chosen.contains(&kind) {
                kind = JOBS[rng.below(JOBS.len() as u64) as usize];
            }
            chosen.push(kind);
            let delay = Duration::from_millis(rng.below(250));
            // Most commands here take 50 to 500 ms: kill points fall inside them.
            let kill_at = (rng.below(3) == 0).then(|| Duration::from_millis(5 + rng.below(250)));
            let commands = world.commands(kind, &lake_dir);
            handles.push(std::thread::spawn(move || run_job(kind, commands, delay, kill_at)));
        }
        outcomes.extend(handles.into_iter().map(|h| h.join().unwrap()));
    }
    let soak_seconds = soak_started.elapsed().as_secs_f64();

    stop.store(true, Ordering::Relaxed);
    let (versions, queries) = reader.join().unwrap();
    fs::write(&stop_file, b"").unwrap();
    let duck = duck.map(|child| {
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "the DuckDB reader failed: {}", String::from_utf8_lossy(&out.stderr));
        serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()
    });

    let killed = outcomes.iter().filter(|o| o.killed).count();
    let mut overlaps = 0;
    for (i, a) in outcomes.iter().enumerate() {
        for b in &outcomes[i + 1..] {
            if a.started < b.ended && b.started < a.ended {
                overlaps += 1;
            }
        }
    }
    let mut by_kind: BTreeMap<&str, usize> = BTreeMap::new();
    for o in &outcomes {
        *by_kind.entry(o.kind).or_default() += 1;
    }
    let waited = outcomes.iter().filter(|o| o.stderr.contains("waiting for the lake's lock")).count();
    println!(
        "soak: {} jobs ({by_kind:?}) in {soak_seconds:.1} s, {overlaps} overlapping pairs, {killed} killed, {waited} said they waited for the lock; \
         pinned reader checked {versions} versions, motionlake query {queries}; DuckDB reader: {}",
        outcomes.len(),
        duck.as_ref().map_or("not run".to_string(), |d| d.to_string())
    );
    // Every job that was not killed completed: none broke another.
    for o in outcomes.iter().filter(|o| !o.killed) {
        assert!(o.success, "{} failed beside other writers:\n{}", o.kind, o.stderr);
    }
    assert!(killed >= 8, "only {killed} jobs were killed");
    assert!(overlaps >= 40, "only {overlaps} pairs of jobs overlapped");
    assert!(versions >= 5, "the reader checked only {versions} versions");
    let problems = reader_problems.lock().unwrap().clone();
    assert!(problems.is_empty(), "a reader saw a half-published lake: {problems:?}");
    if let Some(d) = &duck {
        assert_eq!(d["violations"].as_array().map(Vec::len), Some(0), "DuckDB saw: {d}");
        assert!(d["pinned"].as_u64().unwrap_or(0) >= 5, "{d}");
    }

    // One clean pass on the soaked lake, and the same pass on a fresh lake: equal tables.
    let fresh_dir = tmp.path().join("fresh");
    for kind in ["index a", "index b", "index c", "shards b", "labels auto", "segment", "graph"] {
        world.run_clean(kind, &lake_dir);
        world.run_clean(kind, &fresh_dir);
    }
    let (soaked, fresh) = (Lake::open(&lake_dir).unwrap(), Lake::open(&fresh_dir).unwrap());
    let tables = [
        "sequences",
        "skeletons",
        "frames",
        "motion_images",
        "joint_maps",
        "manifest",
        "labels",
        "segments",
        "frame_predictions",
        "graph_nodes",
        "graph_edges",
        "graph_clips",
    ];
    for table in tables {
        let (got, want) = (common::sorted_rows(&soaked, table), common::sorted_rows(&fresh, table));
        assert!(!want.is_empty(), "{table} is empty on the fresh lake");
        assert_eq!(got.len(), want.len(), "{table}: {} rows after the soak, {} from a clean sequence", got.len(), want.len());
        if let Some(k) = (0..got.len()).find(|&k| got[k] != want[k]) {
            panic!("{table} differs after the soak\n  soaked: {:.300}\n  clean:  {:.300}", got[k], want[k]);
        }
    }
    // Nothing left behind: no staging, no shard, one snapshot, no export staging.
    let meta = lake_dir.join(".lake");
    let leftovers = |dir: &Path| -> Vec<String> { fs::read_dir(dir).map(|r| r.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect()).unwrap_or_default() };
    assert_eq!(leftovers(&meta.join("staging")), Vec::<String>::new(), "orphaned private staging");
    assert_eq!(leftovers(&meta.join("shards")), Vec::<String>::new(), "orphaned shards");
    assert_eq!(leftovers(&meta.join("snapshots")).len(), 1, "snapshots: {:?}", leftovers(&meta.join("snapshots")));
    let graph_out = lake_dir.with_extension("graph");
    assert!(leftovers(&graph_out).iter().all(|n| !n.starts_with(".motionlake-staging-")), "{:?}", leftovers(&graph_out));
}

#[test]
fn a_waiting_writer_says_who_holds_the_lock_and_gives_up_at_the_timeout() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let lake = Lake::open(&lake_dir).unwrap();
    // This process holds the lock, as a long run would.
    let held = lake.lock().unwrap();
    let t0 = Instant::now();
    let out = bin().args(["compact", "--lock-timeout", "0.5", "--lake"]).arg(&lake_dir).output().unwrap();
    let waited = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().filter(|l| l.starts_with("motionlake: waiting for the lake's lock, held by")).count(), 1, "says so once: {err}");
    assert!(err.contains(&format!("pid {}", std::process::id())), "names the holder: {err}");
    assert!(err.contains("gave up waiting") && err.contains("--lock-timeout"), "{err}");
    assert!(waited >= Duration::from_millis(500), "gave up after {waited:?}");
    // Without a timeout it waits, and completes once the lock is free.
    let mut child = bin().args(["compact", "--lake"]).arg(&lake_dir).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    assert!(child.try_wait().unwrap().is_none(), "a writer went ahead while the lock was held");
    drop(held);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
