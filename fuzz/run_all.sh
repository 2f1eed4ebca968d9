#!/usr/bin/env bash
# Run every fuzz target (or those named after the seconds) for SECONDS each, two at a time,
# nice'd, with logs in $LOGS (default /tmp/fuzz_logs) and final stats printed at the end.
# Usage: fuzz/run_all.sh [SECONDS] [TARGET...]   (from the repository root or fuzz/)
set -u
cd "$(dirname "$0")/.."
secs=${1:-600}
shift || true
logs=${LOGS:-/tmp/fuzz_logs}
mkdir -p "$logs"
declare -A maxlen=(
  [packet]=4900 [cdr]=4096 [osm]=65536 [mcap]=65536 [db3]=65536 [pcap]=65536
  [opendrive]=65536 [geojson]=32768 [pcd]=16384 [dbc]=16384 [nmea]=8192 [candump]=8192
  [drive_toml]=2048 [projector_info]=2048 [config]=16384 [kitti]=65536
)
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(packet cdr osm mcap db3 pcap opendrive geojson pcd dbc nmea candump drive_toml projector_info config kitti)
# Build once, then run the binaries: `cargo fuzz run` rebuilds, and after a crash rebuilds
# again to print the input, which blocks on the build lock while the other slot builds.
nice -n 19 cargo +nightly fuzz build --sanitizer none >"$logs/build.log" 2>&1 || { cat "$logs/build.log"; exit 1; }
bin=fuzz/target/x86_64-unknown-linux-gnu/release
run() {
  local t=$1
  mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
  RAYON_NUM_THREADS=1 nice -n 19 "$bin/$t" -artifact_prefix="fuzz/artifacts/$t/" \
    -max_total_time="$secs" -max_len="${maxlen[$t]:-16384}" -timeout=10 \
    -rss_limit_mb=2048 -malloc_limit_mb=2048 -print_final_stats=1 "fuzz/corpus/$t" >"$logs/$t.log" 2>&1
  echo "$t: exit $? at $(date -u +%H:%M:%S)"
}
# Two at a time: a slot freed by a target that stops early (a crash) takes the next one.
export -f run
export secs logs bin
export maxlen_def="$(declare -p maxlen)"
printf '%s\n' "${targets[@]}" | xargs -P 2 -I{} bash -c 'eval "$maxlen_def"; run {}'
for t in "${targets[@]}"; do
  echo "== $t"; grep -E '^#[0-9]+.*cov' "$logs/$t.log" | tail -1
  grep -E 'number_of_executed_units|average_exec_per_sec|peak_rss' "$logs/$t.log"
done
