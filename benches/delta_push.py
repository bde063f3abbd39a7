"""Commit latency and throughput of `motionlake delta push`: a local path against an S3 server.

Usage (the delta venv of `make test` has moto and boto3):

    .setup/delta-venv/bin/python benches/delta_push.py LAKE [MOTIONLAKE [ROOT]]

LAKE is copied first, and never written. For each target (a local directory, then moto's S3 server
on 127.0.0.1) it runs, each into a fresh Delta lake:
  1. the first push: every part file uploaded, every table created and committed;
  2. the same push again: a no-op, each table's transaction version read and compared;
  3. a push after `motionlake compact` of the copy: every table with several part files gets
     one commit of removes and adds; or, with ROOT, a push after `motionlake index ROOT` into
     the copy (a night that adds takes: new part files, the old ones kept).
and prints one markdown table: wall time, MB uploaded and MB/s, commits, and the median and
largest commit latency (loading the table's log to its commit, uploads excluded).

Then it reads each Delta lake in place with `motionlake query --lake TARGET --as-of N` (a count
over a join of sequences and frames), through a fresh cache: the newest version cold (every
part file downloaded), the same again (cached: no request to the store), and lake version 1
after it (the part files both versions hold are linked from the cache, the rest downloaded), and
prints a second table.
"""
import re
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time

lake_in = sys.argv[1]
binary = sys.argv[2] if len(sys.argv) > 2 else os.path.join(os.environ.get("CARGO_TARGET_DIR", "target"), "release", "motionlake")
add_root = sys.argv[3] if len(sys.argv) > 3 else None


def run(args, env=None):
    out = subprocess.run([binary, *args], capture_output=True, text=True, env={**os.environ, **(env or {})})
    if out.returncode != 0:
        sys.exit(f"{' '.join(args)}: {out.stderr}")
    return out.stdout


def push(lake, to, env):
    started = time.perf_counter()
    summary = json.loads(run(["delta", "push", "--lake", lake, "--to", to, "--json"], env))
    summary["wall"] = time.perf_counter() - started
    return summary


SQL = "SELECT count(*) AS n FROM frames JOIN sequences USING (sequence_id)"


def read(to, as_of, cache, env):
    started = time.perf_counter()
    out = subprocess.run([binary, "query", "--format", "json", "--lake", to, "--as-of", str(as_of), SQL], capture_output=True, text=True, env={**os.environ, **env, "MOTIONLAKE_CACHE_DIR": cache})
    wall = time.perf_counter() - started
    if out.returncode != 0:
        sys.exit(f"query --lake {to} --as-of {as_of}: {out.stderr}")
    m = re.search(r"(\d+) part files downloaded \(([\d.]+) MB\), (\d+) from the cache", out.stderr)
    files, mb, reused = (int(m[1]), float(m[2]), int(m[3])) if m else (0, 0.0, 0)
    return wall, files, mb, reused, json.loads(out.stdout)[0]["n"]


def start_s3():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    server = subprocess.Popen([os.path.join(os.path.dirname(sys.executable), "moto_server"), "-H", "127.0.0.1", "-p", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(600):
        try:
            socket.create_connection(("127.0.0.1", port), 0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    env = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}", "AWS_ACCESS_KEY_ID": "bench", "AWS_SECRET_ACCESS_KEY": "bench", "AWS_REGION": "us-east-1", "AWS_ALLOW_HTTP": "true"}
    import boto3

    boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"], aws_access_key_id="bench", aws_secret_access_key="bench", region_name="us-east-1").create_bucket(Bucket="bench")
    return server, env


rows = []
reads = []
with tempfile.TemporaryDirectory() as tmp:
    server, s3_env = start_s3()
    try:
        for name, to, env in [("local path", os.path.join(tmp, "delta"), {}), ("S3 (moto, 127.0.0.1)", "s3://bench/lake", s3_env)]:
            lake = os.path.join(tmp, "lake")
            shutil.rmtree(lake, ignore_errors=True)
            subprocess.run(["cp", "-a", lake_in, lake], check=True)
            third = ("push after index ROOT", ["index", add_root, "--lake", lake, "--quiet"]) if add_root else ("push after compact", ["compact", "--lake", lake])
            steps = [("first push", None), ("same push again", None), third]
            for step, before in steps:
                if before:
                    run(before)
                s = push(lake, to, env)
                ms = [t["commit_ms"] for t in s["tables"] if t["outcome"] == "committed"]
                mb = s["bytes_uploaded"] / 1e6
                rows.append((name, step, s["wall"], mb, mb / s["wall"] if mb else 0.0, s["commits"], statistics.median(ms) if ms else 0.0, max(ms) if ms else 0.0, sum(t["files"] for t in s["tables"]), sum(t["rows"] for t in s["tables"])))
                newest = s["lake_version"]
            cache = os.path.join(tmp, f"cache-{len(reads)}")
            for step, as_of in [("newest, cold cache", newest), ("newest again, cached", newest), ("lake version 1 after it", 1)]:
                reads.append((name, step, as_of, *read(to, as_of, cache, env)))
    finally:
        server.terminate()

print(f"lake: {lake_in}")
print()
print("| target | push | wall s | MB uploaded | MB/s | commits | median commit ms | max commit ms | part files | rows |")
print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
for r in rows:
    print(f"| {r[0]} | {r[1]} | {r[2]:.2f} | {r[3]:.1f} | {r[4]:.1f} | {r[5]} | {r[6]:.0f} | {r[7]:.0f} | {r[8]} | {r[9]:,} |")
print()
print(f"reading in place: `query --lake TARGET --as-of N \"{SQL}\"`")
print()
print("| target | read | lake version | wall s | part files downloaded | MB downloaded | linked from the cache | rows counted |")
print("|---|---|---:|---:|---:|---:|---:|---:|")
for r in reads:
    print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]:.2f} | {r[4]} | {r[5]:.1f} | {r[6]} | {r[7]:,} |")
