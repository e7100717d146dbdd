#!/usr/bin/env bash
# A series of `columba bench sim` runs at one N on 1 and 2 threads, one line each with the
# speed-up and the share of CPU time the hypervisor took from this VM during the run (steal, from
# /proc/stat): on a shared VM a stolen vCPU stalls the thread the other waits for, so the
# speed-up of a run is only read beside its steal share (BENCHMARKS.md, "In-process simulation
# speed"). Usage: tools/sim_series.sh [RUNS=8] [N=2000] [BIN=target/release/columba]
set -euo pipefail
runs=${1:-8} n=${2:-2000} bin=${3:-target/release/columba}
cpu() { awk '/^cpu /{print $2 + $3 + $4 + $5 + $6 + $7 + $8 + $9, $9}' /proc/stat; }
printf '%-4s %14s %14s %8s %7s\n' run "1 thread /s" "2 threads /s" speedup steal
for k in $(seq "$runs"); do
  read -r t0 s0 <<< "$(cpu)"
  out=$("$bin" bench sim --n "$n" --threads 1,2 --ticks 200 --repeats 3 --json)
  read -r t1 s1 <<< "$(cpu)"
  OUT=$out python3 -c '
import json, os, sys
k, steal, total = sys.argv[1], int(sys.argv[2]), max(int(sys.argv[3]), 1)
rows = {r["threads"]: r["uav_steps_per_s"] for r in json.loads(os.environ["OUT"])["rows"]}
print(f"{k:<4} {rows[1]:>14,.0f} {rows[2]:>14,.0f} {rows[2] / rows[1]:>7.2f}x {steal / total:>6.1%}")' "$k" "$((s1 - s0))" "$((t1 - t0))"
done
