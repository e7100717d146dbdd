#!/usr/bin/env bash
# The machine's phase beside the runtime's throughput (BENCHMARKS.md, "Lockstep throughput"):
# RUNS default `columba bench runtime` runs, one line each: the UTC time, the run's machine-speed
# reading (its in-process simulation of N = 1000 on one core, UAV-steps/s, as `columba bench sim
# --n 1000 --ticks 100 --repeats 1`), the fan-out floors of 10 and 100 processes, and ticks/s of the
# N = 10, N = 100 and 1000-packed-50 rows. The same binary reads about twice as fast in some
# minutes as in others on the shared VM; this puts each throughput figure next to the speed the
# machine had when it was taken.
# Usage: tools/phase_series.sh [RUNS (5)] [PAUSE_S between runs (0)]
set -euo pipefail
runs=${1:-5} pause=${2:-0}
B=${COLUMBA:-$(dirname "$0")/../target/release/columba}
printf '%-8s %12s %10s %10s %8s %8s %8s\n' utc sim_steps/s floor10 floor100 n10 n100 n1000
for k in $(seq "$runs"); do
  t=$(date -u +%H:%M:%S)
  out=$("$B" bench runtime 2> /dev/null)
  sim=$(awk '/^machine speed:/ {for (i = 1; i < NF; i++) if ($(i + 1) == "UAV-steps/s") print $i}' <<< "$out")
  f10=$(awk '/fan-out floor, 10 processes/ {print $(NF-8)}' <<< "$out")
  f100=$(awk '/fan-out floor, 100 processes/ {print $(NF-8)}' <<< "$out")
  row() { awk -v n="$1" -v k="$2" '$1 == n && $2 == k && $6 ~ /^[0-9]+$/ {print $6; exit}' <<< "$out"; }
  printf '%-8s %12s %10s %10s %8s %8s %8s\n' "$t" "$sim" "$f10" "$f100" "$(row 10 1)" "$(row 100 1)" "$(row 1000 50)"
  if [ "$k" -lt "$runs" ]; then sleep "$pause"; fi
done
