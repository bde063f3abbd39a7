"""Reads a Delta copy of a motionlake lake with three independent readers.

Usage: read_lake.py URL [LAKE_VERSION]

Resolves the lake version (the newest, or LAKE_VERSION) through the lake_versions table, the
way docs/delta.md tells readers to, then counts every table's rows at its Delta version with the
deltalake wheel, polars' scan_delta and DuckDB's delta_scan (the PyPI delta and httpfs extension
packages, loaded from their files: nothing is downloaded). Prints one JSON object.
S3 settings come from the AWS_* environment variables, as motionlake reads them.
"""
import glob
import json
import os
import sys
from urllib.parse import urlparse

import deltalake
import duckdb
import duckdb_extension_delta
import duckdb_extension_httpfs
import polars as pl

url = sys.argv[1].rstrip("/")
wanted = int(sys.argv[2]) if len(sys.argv) > 2 else None
s3 = url.startswith("s3://")
options = {}
if s3:
    options = {k: os.environ[k] for k in ("AWS_ENDPOINT_URL", "AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_REGION", "AWS_ALLOW_HTTP") if k in os.environ}

versions = deltalake.DeltaTable(f"{url}/lake_versions", storage_options=options).to_pyarrow_dataset().to_table().to_pylist()
lake_version = wanted if wanted is not None else max(r["lake_version"] for r in versions)
rows = [r for r in versions if r["lake_version"] == lake_version]

con = duckdb.connect(config={"autoinstall_known_extensions": "false", "autoload_known_extensions": "false"})
for module in (duckdb_extension_httpfs, duckdb_extension_delta):
    con.load_extension(glob.glob(os.path.join(os.path.dirname(module.__file__), "extensions", "*", "*.duckdb_extension"))[0])
if s3:
    endpoint = urlparse(os.environ["AWS_ENDPOINT_URL"])
    con.execute(
        "CREATE SECRET (TYPE S3, KEY_ID ?, SECRET ?, REGION ?, ENDPOINT ?, URL_STYLE 'path', USE_SSL ?)",
        [os.environ["AWS_ACCESS_KEY_ID"], os.environ["AWS_SECRET_ACCESS_KEY"], os.environ.get("AWS_REGION", "us-east-1"), endpoint.netloc, endpoint.scheme == "https"],
    )

out = {"lake_version": lake_version, "snapshot": rows[0]["snapshot"] if rows else None, "tables": {}}
for r in rows:
    table, version = r["table_name"], r["table_version"]
    where = f"{url}/{table}"
    dt = deltalake.DeltaTable(where, version=version, storage_options=options)
    out["tables"][table] = {
        "version": version,
        "recorded": r["rows"],
        "deltalake": dt.to_pyarrow_dataset().count_rows(),
        "polars": pl.scan_delta(where, version=version, storage_options=options).select(pl.len()).collect().item(),
        "duckdb": con.execute(f"SELECT count(*) FROM delta_scan('{where}', version => {version})").fetchone()[0],
        "files": len(dt.file_uris()),
    }
print(json.dumps(out))
