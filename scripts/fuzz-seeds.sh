#!/usr/bin/env bash
# Makes the seed corpus of every fuzz target (motionlake::fuzzing) from the repo's own files, plus a
# fixed set of mutations of them. Nothing here is random and nothing is found by a fuzzer: the
# same repo gives the same files, byte for byte.
#
#   scripts/fuzz-seeds.sh [DIR]     default DIR: tests/fixtures/fuzz
#
# DIR/<target>/ gets, for each target:
#   - seeds: the repo's files of that format (tests/fixtures/**, sample_data/**, pipelines/**),
#     as they are, or converted where the repo has none in that form (a CSV as JSON or Parquet, a
#     BVH cut to its first frames, a .gltf packed as .glb, BVHs zipped);
#   - mutations of some seeds, named <seed>.<mutation>: truncations at several offsets, byte
#     flips, huge and odd numbers, deep nesting, and the empty input.
# What an earlier run wrote to DIR/<target>/ is removed first; README.md and inputs named as
# libFuzzer names them (a SHA-1, crash-<sha1>, …) are kept. Every file is < 64 KiB.
#
# tests/fuzz_regressions.rs replays tests/fixtures/fuzz/; scripts/fuzz.sh seeds libFuzzer with
# this script's output (in fuzz/corpus/_seeds/). The Parquet seeds need pyarrow: the venv of
# `make setup` has it ($MOTIONLAKE_SETUP_DIR/venv, else .setup/venv), or set PYTHON.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-tests/fixtures/fuzz}
if [ -z "${PYTHON:-}" ]; then
  for p in "${MOTIONLAKE_SETUP_DIR:-.setup}/venv/bin/python" "$HOME/.cache/motionlake/setup/venv/bin/python" python3; do
    if command -v "$p" >/dev/null && "$p" -c 'import pyarrow' 2>/dev/null; then PYTHON=$p; break; fi
  done
fi
[ -n "${PYTHON:-}" ] || { echo "fuzz-seeds: no python with pyarrow (run make setup, or set PYTHON)" >&2; exit 2; }
exec "$PYTHON" - "$out" <<'PY'
import base64, csv, gzip, io, json, os, re, struct, sys, tarfile, zipfile

import pyarrow as pa
import pyarrow.parquet as pq

OUT = sys.argv[1]
MAX = 64 * 1024
TARGETS = ["bvh", "gltf", "archive", "labels_csv", "labels_json", "labels_parquet", "node_map", "joint_map", "ranges", "pipeline"]
made = {t: {} for t in TARGETS}


def add(target, name, data):
    if isinstance(data, str):
        data = data.encode()
    assert len(data) < MAX, f"{target}/{name}: {len(data)} bytes"
    assert name not in made[target], f"{target}/{name} twice"
    made[target][name] = data


def read(path):
    with open(path, "rb") as f:
        return f.read()


def files(folder, *exts):
    out = []
    for root, dirs, names in os.walk(folder):
        dirs.sort()
        out += [os.path.join(root, n) for n in sorted(names) if n.lower().endswith(exts)]
    return out


# ---- generic mutations ---------------------------------------------------------------------------

def truncations(target, name, data, fractions=(1, 3, 5, 7)):
    """data cut at len*k/8, and one byte short."""
    for k in fractions:
        add(target, f"{name}.cut{k}of8", data[: len(data) * k // 8])
    add(target, f"{name}.cut-1", data[:-1])


def flips(target, name, data, chars=b"\x00\xff"):
    """One byte at len*k/5 replaced: by its high bit flipped, and by each of `chars`."""
    for k in (1, 2, 3, 4):
        i = len(data) * k // 5
        add(target, f"{name}.flip{k}of5", data[:i] + bytes([data[i] ^ 0x80]) + data[i + 1 :])
        for c in chars:
            add(target, f"{name}.set{k}of5-{c:02x}", data[:i] + bytes([c]) + data[i + 1 :])


def numbers(target, name, data, values):
    """Every number in the text replaced by one of `values` in turn (one file per value)."""
    text = data.decode()
    for label, v in values:
        add(target, f"{name}.num-{label}", re.sub(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?", v, text))


HUGE = [("1e308", "1e308"), ("1e39", "1e39"), ("2p64", "18446744073709551616"), ("i32max1", "2147483648"),
        ("neg", "-1"), ("half", "0.5"), ("zero", "0")]


# ---- BVH -----------------------------------------------------------------------------------------

def bvh_head(data, frames):
    """The hierarchy and the first `frames` frames of a BVH, its Frames: line made to match."""
    text = data.decode()
    head, motion = text.split("MOTION", 1)
    lines = motion.strip("\r\n").splitlines()
    body = [l for l in lines[2:] if l.strip()][:frames]
    return f"{head}MOTION\nFrames: {len(body)}\n{lines[1].strip()}\n" + "\n".join(body) + "\n"


for path in files("tests/fixtures/bvh", ".bvh") + files("tests/fixtures/features", ".bvh"):
    add("bvh", f"{os.path.basename(os.path.dirname(path))}-{os.path.basename(path)}", read(path))
sample_bvh = files("sample_data/cmu", ".bvh") + files("sample_data/games105", ".bvh")
for path in sample_bvh:
    stem = os.path.splitext(os.path.basename(path))[0]
    add("bvh", f"{stem}.first4.bvh", bvh_head(read(path), 4))
walk = bvh_head(read("sample_data/games105/walkF.bvh"), 8).encode()
truncations("bvh", "walkF.first8.bvh", walk)
flips("bvh", "walkF.first8.bvh", walk, b"{}")
numbers("bvh", "walkF.first4.bvh", bvh_head(read("sample_data/games105/walkF.bvh"), 4).encode(), HUGE)
# Deep nesting: a chain of 300 and 800 joints (past max_joints), and braces with no joints.
def bvh_chain(n):
    s = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n"
    for i in range(n):
        s += f"JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n"
    s += "End Site\n{\nOFFSET 0 1 0\n}\n" + "}\n" * (n + 1)
    return s + f"MOTION\nFrames: 1\nFrame Time: 0.01\n{' '.join(['0'] * 3 * (n + 1))}\n"
add("bvh", "deep-chain-300.bvh", bvh_chain(300))
add("bvh", "deep-chain-800.bvh", bvh_chain(800))
add("bvh", "deep-braces.bvh", "HIERARCHY\nROOT r\n" + "{\n" * 5000)
add("bvh", "empty", b"")

# ---- glTF ----------------------------------------------------------------------------------------

def glb(doc):
    """A .gltf whose buffers are data URIs, packed as .glb (buffer 0 in the BIN chunk)."""
    doc = json.loads(json.dumps(doc))
    bufs = [base64.b64decode(b["uri"].split(",", 1)[1]) for b in doc["buffers"]]
    bin_ = b"".join(bufs)
    views_at = []
    at = 0
    for b in bufs:
        views_at.append(at)
        at += len(b)
    for v in doc.get("bufferViews", []):
        v["byteOffset"] = v.get("byteOffset", 0) + views_at[v["buffer"]]
        v["buffer"] = 0
    doc["buffers"] = [{"byteLength": len(bin_)}]
    j = json.dumps(doc, separators=(",", ":")).encode()
    j += b" " * (-len(j) % 4)
    bin_ += b"\0" * (-len(bin_) % 4)
    chunks = struct.pack("<I4s", len(j), b"JSON") + j + struct.pack("<I4s", len(bin_), b"BIN\0") + bin_
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


simple = read("sample_data/gltf/RiggedSimple.gltf")
figure = json.loads(read("sample_data/gltf/RiggedFigure.gltf"))
add("gltf", "RiggedSimple.gltf", simple)
add("gltf", "RiggedFigure.min.gltf", json.dumps(figure, separators=(",", ":")))
add("gltf", "RiggedSimple.glb", glb(json.loads(simple)))
add("gltf", "RiggedFigure.glb", glb(figure))
simple_glb = glb(json.loads(simple))
truncations("gltf", "RiggedSimple.glb", simple_glb)
flips("gltf", "RiggedSimple.glb", simple_glb, b"")
simple_min = json.dumps(json.loads(simple), separators=(",", ":")).encode()
truncations("gltf", "RiggedSimple.min.gltf", simple_min, (1, 7))
flips("gltf", "RiggedSimple.min.gltf", simple_min, b"")
# Accessor counts and offsets past the buffer, node indices past the list.
doc = json.loads(simple)
for label, value in (("2p32", 4294967296), ("2p64m1", 18446744073709551615), ("i32max1", 2147483648)):
    d = json.loads(simple)
    for a in d["accessors"]:
        a["count"] = value
    add("gltf", f"RiggedSimple.count-{label}.gltf", json.dumps(d, separators=(",", ":")))
    d = json.loads(simple)
    for v in d["bufferViews"]:
        v["byteOffset"] = value
    add("gltf", f"RiggedSimple.offset-{label}.gltf", json.dumps(d, separators=(",", ":")))
d = json.loads(simple)
d["nodes"][0]["children"] = [0]
add("gltf", "RiggedSimple.self-child.gltf", json.dumps(d, separators=(",", ":")))
d = json.loads(simple)
d["skins"][0]["joints"] = [10**6]
add("gltf", "RiggedSimple.joint-past-end.gltf", json.dumps(d, separators=(",", ":")))
# Deep nesting: a node chain of 2000 (past max_joints) and JSON arrays 200 and 20000 deep.
chain = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
         "nodes": [{"children": [i + 1]} for i in range(1999)] + [{}],
         "skins": [{"joints": list(range(0, 2000, 7))}]}
add("gltf", "deep-node-chain.gltf", json.dumps(chain, separators=(",", ":")))
add("gltf", "deep-array-200.gltf", '{"asset":{"version":"2.0"},"extras":' + "[" * 200 + "]" * 200 + "}")
add("gltf", "deep-array-20000.gltf", '{"asset":{"version":"2.0"},"extras":' + "[" * 20000 + "]" * 20000 + "}")
add("gltf", "empty", b"")

# ---- archives (first byte: 0 zip, 1 tar, 2 tar.gz; see motionlake::fuzzing::archive) ------------

members = [("takes/" + os.path.basename(p), read(p)) for p in
           ("tests/fixtures/bvh/odd/hand_checked.bvh", "tests/fixtures/bvh/odd/multiple_roots.bvh",
            "tests/fixtures/bvh/bad/truncated_hierarchy.bvh")]
members.append(("takes/run_forward.first4.bvh", bvh_head(read("sample_data/games105/run_forward.bvh"), 4).encode()))
FIXED = (2020, 1, 1, 0, 0, 0)


def zip_bytes(items, method=zipfile.ZIP_DEFLATED):
    b = io.BytesIO()
    with zipfile.ZipFile(b, "w", method) as z:
        for name, data in items:
            z.writestr(zipfile.ZipInfo(name, FIXED), data, compress_type=method)
    return b.getvalue()


tarfile.RECORDSIZE = 512  # no padding to 10 KiB after the end-of-archive blocks


def tar_bytes(items):
    b = io.BytesIO()
    with tarfile.open(fileobj=b, mode="w", format=tarfile.USTAR_FORMAT) as t:
        for name, data in items:
            info = tarfile.TarInfo(name)
            info.size, info.mtime = len(data), 1577836800
            t.addfile(info, io.BytesIO(data))
    return b.getvalue()


def tgz(data):
    return gzip.compress(data, mtime=0)


inner = zip_bytes([("nested.bvh", members[0][1])])
z = zip_bytes(members + [("inner.zip", inner), ("notes.txt", b"not motion\n")])
t = tar_bytes(members + [("inner.zip", inner)])
seeds = {"zip": b"\0" + z, "zip-stored": b"\0" + zip_bytes(members, zipfile.ZIP_STORED), "tar": b"\1" + t,
         "tgz": b"\2" + tgz(t), "gltf.zip": b"\0" + zip_bytes([("RiggedSimple.glb", simple_glb)])}
for name, data in seeds.items():
    add("archive", f"{name}", data)
truncations("archive", "zip", seeds["zip"])
flips("archive", "zip", seeds["zip"])
truncations("archive", "tgz", seeds["tgz"], (1, 5))
flips("archive", "tar", seeds["tar"])
# A member past the ratio limit (1 MiB of one byte deflates to ~1 KiB), the same gzipped, a tar
# whose size field is huge, a zip nested twice (past max_depth), and each selector with no bytes.
add("archive", "ratio.zip", b"\0" + zip_bytes([("big.bvh", b"0 " * (1 << 19))]))
add("archive", "ratio.tgz", b"\2" + tgz(tar_bytes([("big.bvh", b"0 " * (1 << 19))])))
huge = bytearray(tar_bytes(members[:1]))
huge[124:136] = b"77777777777\0"
add("archive", "huge-size.tar", b"\1" + bytes(huge))
add("archive", "nested-twice.zip", b"\0" + zip_bytes([("a.zip", zip_bytes([("b.zip", inner)]))]))
for sel in (0, 1, 2):
    add("archive", f"selector-{sel}-only", bytes([sel]))
add("archive", "empty", b"")

# ---- labels: CSV, JSON, Parquet ------------------------------------------------------------------

label_csvs = {os.path.basename(p): read(p) for p in files("tests/fixtures/labels", ".csv")}
walks_json = read("tests/fixtures/labels/walks.json")


def csv_rows(data):
    return list(csv.DictReader(io.StringIO(data.decode())))


def typed(rows):
    """CSV cells as JSON values: numbers where they parse, null where empty."""
    out = []
    for r in rows:
        o = {}
        for k, v in r.items():
            if v == "":
                o[k] = None
                continue
            try:
                o[k] = int(v)
            except ValueError:
                try:
                    o[k] = float(v)
                except ValueError:
                    o[k] = v
        out.append(o)
    return out


json_rows = json.loads(walks_json)["segments"]

for name, data in label_csvs.items():
    add("labels_csv", name, data)
# walks.json as CSV (times, confidence), and variants of walks.csv that the importer handles apart.
buf = io.StringIO()
w = csv.DictWriter(buf, fieldnames=list(json_rows[0]), lineterminator="\n")
w.writeheader()
w.writerows(json_rows)
add("labels_csv", "walks-json.csv", buf.getvalue())
walks_csv = label_csvs["walks.csv"].decode()
add("labels_csv", "walks.crlf-bom.csv", "\ufeff" + walks_csv.replace("\n", "\r\n"))
add("labels_csv", "walks.sequence-id.csv", walks_csv.replace("source_path", "sequence_id").replace("cmu/16_34.bvh", "cmu-16-34").replace("cmu/16_27.bvh", "cmu-16-27"))
add("labels_csv", "walks.clip.csv", "source_path,clip,primitive,start_frame,end_frame\nsample_data/gltf/RiggedFigure.gltf,Walk,left_step,0,15\nsample_data/gltf/RiggedFigure.gltf,,none,15,30\n")
add("labels_csv", "walks.quoted-newline.csv", walks_csv.replace("jd,standing", 'jd,"stand\nstill, ""quiet"""'))
add("labels_csv", "walks.unclosed-quote.csv", walks_csv.replace("jd,standing", 'jd,"standing'))
add("labels_csv", "walks.duplicate-column.csv", walks_csv.replace("annotator,notes", "annotator,annotator"))
add("labels_csv", "walks.ragged.csv", walks_csv.replace(",jd,\n", ",jd\n", 1))
add("labels_csv", "header-only.csv", walks_csv.split("\n", 1)[0] + "\n")
add("labels_csv", "odd-numbers.csv", "source_path,primitive,start_time,end_time,confidence\n"
    + "".join(f"cmu/16_34.bvh,none,{a},{b},{c}\n" for a, b, c in
              (("0", "1e300", "1"), ("-0", "inf", "0.5"), ("NaN", "1", "0"), ("1e-320", "0x10", "1.5"),
               (" 2 ", "2.5e0", "-0"), ("1e400", "1e401", "nan"))))
add("labels_csv", "empty", b"")
truncations("labels_csv", "walks.csv", label_csvs["walks.csv"])
flips("labels_csv", "walks.csv", label_csvs["walks.csv"], b'",\n')
numbers("labels_csv", "walks.csv", label_csvs["walks.csv"], HUGE)

add("labels_json", "walks.json", walks_json)
for name, data in label_csvs.items():
    stem = os.path.splitext(name)[0]
    add("labels_json", f"{stem}-csv.json", json.dumps(typed(csv_rows(data)), indent=1))
    add("labels_json", f"{stem}-csv.strings.json", json.dumps({"segments": csv_rows(data)}, indent=1))
add("labels_json", "walks.bad-value.json", json.dumps([dict(json_rows[0], annotator=["kb"]), dict(json_rows[1], confidence={"v": 1})]))
add("labels_json", "walks.not-objects.json", json.dumps([1, "a", None, [json_rows[0]]]))
add("labels_json", "walks.segments-not-array.json", json.dumps({"segments": json_rows[0]}))
add("labels_json", "walks.duplicate-key.json", '[{"source_path":"games105/walkF.bvh","primitive":"none","primitive":"left_step","start_frame":0,"end_frame":5}]')
add("labels_json", "walks.escapes.json", '[{"source_path":"games105\\/walkF.bvh\\u0000","primitive":"\\ud800","annotator":"\\uD83D\\uDE00","start_frame":0,"end_frame":5}]')
add("labels_json", "walks.bom.json", b"\xef\xbb\xbf" + walks_json)
add("labels_json", "scalar.json", "3")
add("labels_json", "deep-array-200.json", "[" * 200 + "]" * 200)
add("labels_json", "deep-array-20000.json", "[" * 20000 + "]" * 20000)
add("labels_json", "deep-object-20000.json", '{"segments":' + '{"a":' * 10000 + "1" + "}" * 10001)
add("labels_json", "empty", b"")
truncations("labels_json", "walks.json", walks_json)
flips("labels_json", "walks.json", walks_json, b'"{]')
numbers("labels_json", "walks.json", walks_json, HUGE + [("1e309", "1e309"), ("u64max", "18446744073709551615")])


def parquet(table, **kw):
    b = io.BytesIO()
    pq.write_table(table, b, **kw)
    return b.getvalue()


def table_of(rows):
    return pa.Table.from_pylist(rows)


walks_rows = typed(csv_rows(label_csvs["walks.csv"]))
pq_seeds = {
    "walks.parquet": parquet(table_of(walks_rows)),
    "bad.parquet": parquet(table_of(csv_rows(label_csvs["bad.csv"]))),  # every column utf8
    "shuffles.zstd.parquet": parquet(table_of(typed(csv_rows(label_csvs["shuffles.csv"]))).cast(
        pa.schema([("source_path", pa.string()), ("primitive", pa.string()), ("start_frame", pa.int32()), ("end_frame", pa.int32())])),
        compression="zstd"),
    "walks-json.lz4.parquet": parquet(table_of(json_rows).cast(pa.schema([
        ("source_path", pa.large_string()), ("primitive", pa.large_string()), ("start_time", pa.float64()),
        ("end_time", pa.float64()), ("annotator", pa.string()), ("confidence", pa.float32())])), compression="lz4"),
    "walks.small-groups.parquet": parquet(table_of(walks_rows), row_group_size=2, use_dictionary=True, data_page_size=64),
    "walks.unsigned.parquet": parquet(table_of(walks_rows).cast(pa.schema([
        ("source_path", pa.string()), ("primitive", pa.dictionary(pa.int8(), pa.string())), ("start_frame", pa.uint64()),
        ("end_frame", pa.uint16()), ("annotator", pa.string()), ("notes", pa.string())]))),
    "walks.snappy.parquet": parquet(table_of(walks_rows), compression="snappy"),  # not built in: an error
    "walks.gzip.parquet": parquet(table_of(walks_rows), compression="gzip"),  # not built in: an error
    "walks.nulls.parquet": parquet(pa.table({
        "sequence_id": pa.array(["cmu-16-34", None, "cmu-16-27", None], pa.string()),
        "source_path": pa.array([None, "cmu/16_34.bvh", None, None], pa.string()),
        "primitive": pa.array(["none", "left_step", None, "none"], pa.string()),
        "start_frame": pa.array([0, 10, None, 5], pa.int64()),
        "end_frame": pa.array([10, None, 30, 2], pa.int8()),
        "confidence": pa.array([None, 1.5, float("nan"), float("inf")], pa.float64()),
        "tags": pa.array([["a"], None, [], ["b", "c"]], pa.list_(pa.string())),
    })),
    "walks.huge-numbers.parquet": parquet(pa.table({
        "source_path": pa.array(["cmu/16_34.bvh"] * 4),
        "primitive": pa.array(["none"] * 4),
        "start_time": pa.array([-1.0, 1e308, 0.0, 1e-320]),
        "end_time": pa.array([1e308, float("inf"), -0.0, 1.0]),
        "start_frame": pa.array([None, None, 2**63 - 1, None], pa.int64()),
        "end_frame": pa.array([None, None, 2**64 - 1, None], pa.uint64()),
    })),
    "empty-table.parquet": parquet(table_of(walks_rows).slice(0, 0)),
}
for name, data in pq_seeds.items():
    add("labels_parquet", name, data)
wp = pq_seeds["walks.parquet"]
truncations("labels_parquet", "walks.parquet", wp)
flips("labels_parquet", "walks.parquet", wp)
for k in (1, 2, 3):  # the footer (thrift metadata) is the file's last part
    i = len(wp) - 8 - k * 40
    add("labels_parquet", f"walks.parquet.footer-flip{k}", wp[:i] + bytes([wp[i] ^ 0xFF]) + wp[i + 1 :])
add("labels_parquet", "walks.parquet.footer-len-huge", wp[:-8] + struct.pack("<I", 0xFFFFFFFF) + b"PAR1")
add("labels_parquet", "walks.parquet.footer-len-zero", wp[:-8] + struct.pack("<I", 0) + b"PAR1")
add("labels_parquet", "magic-only.parquet", b"PAR1PAR1")
add("labels_parquet", "empty", b"")

# ---- node map (motionlake graph --node-map) ------------------------------------------------------

node_map = read("pipelines/graph/morphable-graphs.toml").decode()
add("node_map", "morphable-graphs.toml", node_map)


def drop_table(text, name):
    return re.sub(rf"(?ms)^\[{re.escape(name)}\].*?(?=^\[|\Z)", "", text)


def set_key(text, key, value):
    out, n = re.subn(rf"(?m)^{re.escape(key)} = .*$", f"{key} = {value}", text)
    assert n, key
    return out


add("node_map", "morphable-graphs.no-turn.toml", drop_table(node_map, "turn"))
add("node_map", "morphable-graphs.no-speed-split.toml", drop_table(node_map, "speed_split"))
add("node_map", "morphable-graphs.no-node-types.toml", drop_table(node_map, "node_types"))
add("node_map", "nodes-only.toml", '[nodes]\nnone = "walk:idle"\n')
for label, v in (("nan", "nan"), ("inf", "inf"), ("neg", "-1.0"), ("zero", "0"), ("1e308", "1e308"), ("str", '"fast"')):
    add("node_map", f"morphable-graphs.min-speed-{label}.toml", set_key(node_map, "min_speed", v))
for label, v in (("unknown", '"walk:nowhere"'), ("walk", '"walk:walkLeft"'), ("bad", '"walk_x:idle"')):
    add("node_map", f"morphable-graphs.start-{label}.toml", set_key(node_map, "start_node", v))
for label, v in (("underscore", '"walk_x:y"'), ("two-colons", '"a:b:c"'), ("colon", '":"'), ("empty", '""'), ("no-colon", '"walkleft"')):
    add("node_map", f"nodes.{label}.toml", f"[nodes]\nleft_step = {v}\n")
add("node_map", "turn-in-nodes.toml", node_map.replace("[nodes]\n", '[nodes]\nturn = "walk:idle"\n'))
add("node_map", "unknown-key.toml", "colour = 1\n" + node_map)
add("node_map", "speed-split-same.toml", node_map.replace('fast_action = "run"', 'fast_action = "walk"'))
add("node_map", "deep-array-200.toml", "x = " + "[" * 200 + "]" * 200 + "\n[nodes]\n")
add("node_map", "deep-array-20000.toml", "x = " + "[" * 20000 + "]" * 20000 + "\n[nodes]\n")
add("node_map", "deep-inline-table-5000.toml", "x = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n")
add("node_map", "deep-dotted-key-5000.toml", ".".join(["a"] * 5000) + " = 1\n")
add("node_map", "deep-table-header-5000.toml", "[" + ".".join(["a"] * 5000) + "]\n")
add("node_map", "empty", b"")
nm = node_map.encode()
truncations("node_map", "morphable-graphs.toml", nm)
flips("node_map", "morphable-graphs.toml", nm, b'["=')

# ---- joint map (motionlake index --joint-map) ----------------------------------------------------

doc = read("crates/features/src/features/canonical.rs").decode()
example = re.search(r"/// Per-rig corrections, usually read from TOML:\n///\n/// ```toml\n(.*?)/// ```", doc, re.S).group(1)
example = re.sub(r"(?m)^/// ?", "", example)
add("joint_map", "doc-example.toml", example)
for path in files("pipelines/profiles", ".toml"):
    # A profile's [joints] as overrides: lists of candidates become their first candidate.
    text = read(path).decode()
    joints = re.search(r"(?ms)^\[joints\]\n(.*?)(?=^\[|\Z)", text).group(1)
    joints = re.sub(r"(?m)= \[(\{[^}]*\}|\"[^\"]*\").*\]\s*$", r"= \1", joints)
    add("joint_map", f"profile-{os.path.basename(path)}", "[joints]\n" + joints)
add("joint_map", "trust-names.toml", 'sides = "trust_names"\n')
add("joint_map", "sides-unknown.toml", 'sides = "mirror"\n')
add("joint_map", "games105-swapped.toml", '[joints]\nleft_wrist = "rWrist"\nright_wrist = "lWrist"\nleft_knee = "rKnee"\nright_knee = "lKnee"\n')
add("joint_map", "games105-one-joint-everywhere.toml", "[joints]\n" + "".join(f'{j} = "RootJoint"\n' for j in (
    "hips", "lower_spine", "upper_spine", "neck", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hand", "right_hand", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_foot", "right_foot")))
for label, v in (("zero", "0"), ("neg", "-1"), ("nan", "nan"), ("inf", "inf"), ("1e308", "1e308"), ("tiny", "1e-320")):
    add("joint_map", f"extend-factor-{label}.toml", f'[joints]\nleft_hand = {{ extend = "lWrist", factor = {v} }}\n')
for label, v in (("nan", "[nan, 0, 0]"), ("inf", "[0, inf, 0]"), ("1e308", "[1e308, 1e308, -1e308]"), ("two", "[1, 2]"), ("four", "[1, 2, 3, 4]")):
    add("joint_map", f"at-offset-{label}.toml", f'[joints]\nright_foot = {{ at = "rToeJoint", offset = {v} }}\n')
for name, text in (("end-site-without", '[joints]\nhead = { end_site = "RootJoint" }\n'),
                   ("end-site-missing", '[joints]\nhead = { end_site = "NoSuchJoint" }\n'),
                   ("two-kinds", '[joints]\nleft_hand = { end_site = "lWrist", extend = "lWrist" }\n'),
                   ("unknown-id", '[joints]\nleft_wirst = "lWrist"\n'),
                   ("unknown-key", '[joints]\nleft_hand = { bone = "lWrist" }\n'),
                   ("list", '[joints]\nleft_hand = ["lWrist", "rWrist"]\n'),
                   ("empty-name", '[joints]\nleft_hand = ""\n')):
    add("joint_map", f"{name}.toml", text)
add("joint_map", "deep-array-20000.toml", "[joints]\nhead = " + "[" * 20000 + "]" * 20000 + "\n")
add("joint_map", "deep-inline-table-5000.toml", "[joints]\nhead = " + "{a = " * 5000 + "1" + "}" * 5000 + "\n")
add("joint_map", "deep-dotted-key-5000.toml", "joints." + ".".join(["a"] * 5000) + " = 1\n")
add("joint_map", "empty", b"")
jm = made["joint_map"]["profile-games105.toml"]
truncations("joint_map", "profile-games105.toml", jm)
flips("joint_map", "profile-games105.toml", jm, b'{="')

# ---- ranges (motionlake index --scaling dataset --ranges) ----------------------------------------

# What `motionlake ranges --lake out/lake` writes for the sample lake of `make run`.
sample = {"min": [-1.9058168, -1.2263728, -1.322746], "max": [1.9523232, 2.6252792, 1.5404578],
          "frames": 6216, "takes": 27, "frame": "body"}
r = json.dumps(sample, indent=2)
add("ranges", "sample-lake.json", r)
for f in ("root", "heading", None):
    add("ranges", f"sample-lake.frame-{f}.json", json.dumps(dict(sample, frame=f), indent=2))
add("ranges", "sample-lake.no-frame.json", json.dumps({k: v for k, v in sample.items() if k != "frame"}))
add("ranges", "sample-lake.frame-unknown.json", json.dumps(dict(sample, frame="sideways")))
add("ranges", "sample-lake.extra-field.json", json.dumps(dict(sample, model="dtfcn")))
add("ranges", "sample-lake.no-min.json", json.dumps({k: v for k, v in sample.items() if k != "min"}))
add("ranges", "min-above-max.json", json.dumps(dict(sample, min=sample["max"], max=sample["min"])))
add("ranges", "min-equals-max.json", json.dumps(dict(sample, min=[0, 0, 0], max=[0, 0, 0])))
add("ranges", "no-frames.json", json.dumps(dict(sample, frames=0, takes=0)))
add("ranges", "empty-accumulator.json", '{"min":[1e39,1e39,1e39],"max":[-1e39,-1e39,-1e39],"frames":0,"takes":0,"frame":null}')
for label, mn, mx in (("f32-overflow", "[-1e39,-1e39,-1e39]", "[1e39,1e39,1e39]"), ("f32-max", "[-3.4028235e38,0,0]", "[3.4028235e38,1,1]"),
                      ("denormal", "[0,0,0]", "[1e-45,1e-45,1e-45]"), ("1e308", "[-1e308,0,0]", "[1e308,1,1]"),
                      ("neg-zero", "[-0.0,-0.0,-0.0]", "[0.0,0.0,0.0]"), ("two-axes", "[0,0]", "[1,1]"),
                      ("four-axes", "[0,0,0,0]", "[1,1,1,1]"), ("strings", '["0","0","0"]', '["1","1","1"]'),
                      ("nulls", "[null,0,0]", "[1,null,1]")):
    add("ranges", f"{label}.json", f'{{"min":{mn},"max":{mx},"frames":10,"takes":1,"frame":"body"}}')
for label, v in (("u64max", "18446744073709551615"), ("2p64", "18446744073709551616"), ("neg", "-1"), ("float", "1.5")):
    add("ranges", f"frames-{label}.json", f'{{"min":[0,0,0],"max":[1,1,1],"frames":{v},"takes":{v},"frame":"root"}}')
add("ranges", "deep-array-20000.json", '{"min":' + "[" * 20000 + "]" * 20000 + "}")
add("ranges", "array.json", "[]")
add("ranges", "empty", b"")
rb = r.encode()
truncations("ranges", "sample-lake.json", rb)
flips("ranges", "sample-lake.json", rb, b'"]')
numbers("ranges", "sample-lake.json", rb, HUGE + [("1e309", "1e309")])

# ---- pipeline files (motionlake run) -------------------------------------------------------------

for path in files("pipelines", ".toml"):
    text = read(path).decode()
    if not re.search(r"(?m)^\[index\]", text):
        continue  # label maps, profiles, node maps, the training recipe: not pipelines
    add("pipeline", "shipped-" + path.replace("/", "-"), text)
base = 'lake = "out/lake"\n[index]\nroots = ["sample_data/cmu"]\n'
for name, extra in (("labels", "[labels]\n"),
                    ("graph-native", '[graph]\noutput = "o"\nclip_fps = "native"\n'),
                    ("graph-number", '[graph]\noutput = "o"\nclip_fps = 29.97\nsource = "segments:eb95"\n'),
                    ("graph-source-grammar", '[graph]\noutput = "o"\nsource = "labels:segments"\n'),
                    ("segment", '[segment]\nmodel = "sample_data/models/dtfcn-sample.onnx"\n'),
                    ("limits", "[index.limits]\nmax_frames = 0\nmax_joints = 18446744073709551615\n[index.archives]\nmax_depth = 4294967295\n"),
                    ("dataset-no-ranges", 'scaling = "dataset"\n'),
                    ("ranges-dev-zero", 'scaling = "dataset"\nranges = "/dev/zero"\n'),
                    ("joint-map-dir", 'joint_map = "sample_data"\n'),
                    ("experiment", '[experiment]\narchitectures = ["dtfcn-w1"]\nfolds = 2\nepochs = 1\n')):
    add("pipeline", f"{name}.toml", base + extra)
for label, v in (("zero", "0"), ("neg", "-1"), ("nan", "nan"), ("inf", "inf"), ("1e308", "1e308"), ("string", '"30"')):
    add("pipeline", f"gltf-fps-{label}.toml", base + f"gltf_fps = {v}\n")
    add("pipeline", f"min-confidence-{label}.toml", base + f'[graph]\noutput = "o"\nmin_confidence = {v}\n')
for label, v in (("zero", "0"), ("huge", "18446744073709551615"), ("neg", "-1")):
    add("pipeline", f"image-height-{label}.toml", base + f"image_height = {v}\n")
add("pipeline", "unknown-key.toml", base + "rootz = 1\n")
add("pipeline", "unknown-stage.toml", base + "[report]\n")
add("pipeline", "no-index.toml", 'lake = "out/lake"\n')
add("pipeline", "roots-empty.toml", 'lake = "out/lake"\n[index]\nroots = []\n')
add("pipeline", "deep-array-20000.toml", base + "x = " + "[" * 20000 + "]" * 20000 + "\n")
add("pipeline", "empty", b"")
pb = made["pipeline"]["shipped-pipelines-sample.toml"]
truncations("pipeline", "shipped-pipelines-sample.toml", pb)
flips("pipeline", "shipped-pipelines-sample.toml", pb, b'["=')

# ---- write ---------------------------------------------------------------------------------------

# Names libFuzzer gives (scripts/fuzz.sh copies or merges them in): kept when the seeds are rewritten.
LIBFUZZER = re.compile(r"^([0-9a-f]{40}|(crash|timeout|oom|slow-unit|leak)-[0-9a-f]{40})$")
for target in TARGETS:
    assert not any(LIBFUZZER.match(n) for n in made[target]), target

total = sum(len(v) for m in made.values() for v in m.values())
assert total < 2 * 1024 * 1024, f"{total} bytes in all"
for target in TARGETS:
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    for n in os.listdir(d):
        if n != "README.md" and not LIBFUZZER.match(n):
            os.remove(os.path.join(d, n))
    for name, data in sorted(made[target].items()):
        with open(os.path.join(d, name), "wb") as f:
            f.write(data)
    size = sum(len(v) for v in made[target].values())
    print(f"{target:15} {len(made[target]):4} files {size:9} bytes")
print(f"{'total':15} {sum(len(m) for m in made.values()):4} files {total:9} bytes")
PY
