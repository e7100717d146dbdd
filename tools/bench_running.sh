# Sourced by the profiling tools (sched_idle.sh, perf_split.sh, timeline.sh): starts
# `columba bench runtime --configs CONFIG --ticks TICKS [ARGS...]` in the background, its output
# in $T/bench.txt (T: a temporary folder removed on exit), and returns once its AGENTS agents run
# and SETTLE more seconds (default DEFAULT_SETTLE) have passed. Sets B (the binary), T and BENCH
# (the benchmark's pid: the host runs in it).
# Usage: bench_running CONFIG TICKS AGENTS DEFAULT_SETTLE [extra bench runtime args]
bench_running() {
  local config=$1 ticks=$2 agents=$3 settle=$4
  shift 4
  B=${COLUMBA:-$(dirname "$0")/../target/release/columba}
  T=$(mktemp -d)
  trap 'rm -rf "$T"' EXIT
  "$B" bench runtime --configs "$config" --ticks "$ticks" "$@" > "$T/bench.txt" 2>&1 &
  BENCH=$!
  for _ in $(seq 600); do
    [ "$(pgrep -P "$BENCH" | wc -l)" -ge "$agents" ] && break
    sleep 0.1
  done
  sleep "${SETTLE:-$settle}"
}
