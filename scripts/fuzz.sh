#!/usr/bin/env bash
# Fuzzes motionlake's decoders and archive reader with cargo-fuzz (libFuzzer + AddressSanitizer).
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]     default: 1200 s each, targets bvh gltf archive, in parallel
#
# Seed corpora come from ../shared/corpus (real BVH/glTF files) and the tests' odd and broken
# files; archive seeds are zip/tar/tar.gz files made from them. Every crash input is copied to
# tests/fixtures/fuzz/<target>/, which tests/fuzz_regressions.rs replays on every `make test`.
# At the end a table gives each target's runs, exec/s, coverage and crashes.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-1200}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(bvh gltf archive)
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
# cargo-fuzz passes nightly-only flags (-Zsanitizer); the stable toolchain accepts them with this.
export RUSTC_BOOTSTRAP=1
shared=../shared/corpus
seed() { # seed TARGET FILE...
  local dir=fuzz/corpus/$1; shift
  mkdir -p "$dir"
  for f in "$@"; do
    [ -f "$f" ] && [ "$(stat -c %s "$f")" -le 1048576 ] && cp "$f" "$dir/$(basename "$(dirname "$f")")-$(basename "$f")"
  done
  return 0
}
seed bvh $(find "$shared" tests/fixtures -iname '*.bvh' 2>/dev/null | sort | head -n 400)
seed gltf $(find "$shared" tests/fixtures -iname '*.gltf' -o -iname '*.glb' 2>/dev/null | sort)
mkdir -p fuzz/corpus/archive
python3 - "$shared" <<'PY'
import io, os, sys, tarfile, zipfile, gzip
shared = sys.argv[1]
files = [os.path.join(shared, "permissive/games105", n) for n in ("idle.bvh", "walkF.bvh")]
files = [f for f in files if os.path.exists(f)]
def tar_bytes():
    b = io.BytesIO()
    with tarfile.open(fileobj=b, mode="w") as t:
        for f in files:
            t.add(f, arcname="takes/" + os.path.basename(f))
    return b.getvalue()
inner = io.BytesIO()
with zipfile.ZipFile(inner, "w", zipfile.ZIP_DEFLATED) as a:
    a.write(files[0], "nested.bvh")
z = io.BytesIO()
with zipfile.ZipFile(z, "w", zipfile.ZIP_DEFLATED) as a:
    for f in files:
        a.write(f, "takes/" + os.path.basename(f))
    a.writestr("inner.zip", inner.getvalue())
t = tar_bytes()
# The first byte picks the kind (see motionlake::fuzzing::archive): 0 zip, 1 tar, 2 tar.gz.
for name, sel, data in (("zip", 0, z.getvalue()), ("tar", 1, t), ("tgz", 2, gzip.compress(t))):
    with open(f"fuzz/corpus/archive/seed-{name}", "wb") as out:
        out.write(bytes([sel]) + data)
PY
mkdir -p fuzz/logs
pids=()
for t in "${targets[@]}"; do
  mkdir -p "fuzz/artifacts/$t" "tests/fixtures/fuzz/$t"
  cargo fuzz build --fuzz-dir fuzz "$t"
done
for t in "${targets[@]}"; do
  # -fork style is avoided so one crash stops that target with its input saved.
  cargo fuzz run --fuzz-dir fuzz "$t" "fuzz/corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -max_len=1048576 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="fuzz/artifacts/$t/" >"fuzz/logs/$t.log" 2>&1 &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
printf '%-8s %12s %10s %8s %8s %8s\n' target runs exec/s cov ft crashes
for t in "${targets[@]}"; do
  log=fuzz/logs/$t.log
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  eps=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*')
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*')
  crashes=0
  for a in fuzz/artifacts/"$t"/*; do
    [ -f "$a" ] || continue
    crashes=$((crashes + 1))
    cp "$a" "tests/fixtures/fuzz/$t/$(basename "$a")"
  done
  printf '%-8s %12s %10s %8s %8s %8s\n' "$t" "${runs:-?}" "${eps:-?}" "${cov:-?}" "${ft:-?}" "$crashes"
done
exit $status
