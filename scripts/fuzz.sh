#!/usr/bin/env bash
# Fuzzes motionlake with cargo-fuzz (libFuzzer + AddressSanitizer): the decoders and the archive
# reader, the annotation importer (label CSV, JSON, Parquet), the node map, joint-map overrides
# and ranges files; one target per entry point of motionlake::fuzzing.
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]     default: 1200 s each, every target, in parallel
#   MERGE=1 scripts/fuzz.sh ...               then add the inputs that found new coverage to
#                                              tests/fixtures/fuzz/<target>/ (see below)
#
# libFuzzer reads three folders per target: fuzz/corpus/<target>/ (what it found in earlier runs,
# plus the big real BVH/glTF files of ../shared/corpus), fuzz/corpus/_seeds/<target>/ (made anew by
# scripts/fuzz-seeds.sh from the repo's own files), and tests/fixtures/fuzz/<target>/ (the
# committed corpus, which tests/fuzz_regressions.rs replays on every `make test`). Every crash
# input is copied to tests/fixtures/fuzz/<target>/. With MERGE=1, a libFuzzer set-cover merge then
# adds to that folder the inputs of fuzz/corpus/<target>/ (up to 1 KiB each) that reach edges the
# folder's inputs do not, named by their SHA-1; raise the test's minimum for that target to match.
# At the end a table gives each target's runs, exec/s, coverage and crashes.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-1200}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(bvh gltf archive labels_csv labels_json labels_parquet node_map joint_map ranges pipeline)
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
seed bvh $(find "$shared" -iname '*.bvh' 2>/dev/null | sort | head -n 400)
seed gltf $(find "$shared" -iname '*.gltf' -o -iname '*.glb' 2>/dev/null | sort)
# Seeds of every target, from the repo's files and fixed mutations of them.
scripts/fuzz-seeds.sh fuzz/corpus/_seeds >/dev/null
mkdir -p fuzz/logs
pids=()
for t in "${targets[@]}"; do
  mkdir -p "fuzz/artifacts/$t" "tests/fixtures/fuzz/$t"
  cargo fuzz build --fuzz-dir fuzz "$t"
done
for t in "${targets[@]}"; do
  # -fork style is avoided so one crash stops that target with its input saved.
  mkdir -p "fuzz/corpus/$t"
  cargo fuzz run --fuzz-dir fuzz "$t" "fuzz/corpus/$t" "fuzz/corpus/_seeds/$t" "tests/fixtures/fuzz/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -max_len=1048576 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="fuzz/artifacts/$t/" >"fuzz/logs/$t.log" 2>&1 &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
if [ "${MERGE:-0}" = 1 ]; then
  for t in "${targets[@]}"; do
    # Candidates: what libFuzzer kept, up to 1 KiB each (the folder is replayed by every
    # `make test` and stays small); edges only, so inputs that merely hit an edge more often or
    # compare other bytes are not added.
    small=fuzz/corpus/_merge/$t
    rm -rf "$small" && mkdir -p "$small"
    find "fuzz/corpus/$t" -type f -size -1025c -exec cp {} "$small/" \;
    cargo fuzz run --fuzz-dir fuzz "$t" -- -set_cover_merge=1 -use_counters=0 -use_cmp=0 -max_len=65535 \
      -rss_limit_mb=2048 -timeout=10 "tests/fixtures/fuzz/$t" "$small" >"fuzz/logs/$t.merge.log" 2>&1 || status=1
    grep -o 'MERGE-OUTER: [0-9]* new files' "fuzz/logs/$t.merge.log" | sed "s|^|$t: |" || true
  done
fi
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
