#!/usr/bin/env bash
# Paired A/B of two `columba` binaries on `bench sim` (BENCHMARKS.md, "How to read these figures"):
# ROUNDS rounds, each running A then B back to back on CPU 1, so the machine's minute-to-minute
# drift hits both alike. Prints every pair's B/A ratio of UAV-steps/s and of the dynamics share
# (dynamics / (prepare + controllers)), then the
# median ratio.
# Usage: [THREADS=T] tools/ab_sim.sh BIN_A BIN_B [N=2000] [ROUNDS=10] [TICKS=100]
# One thread on CPU 1 by default; with THREADS=T (T > 1) both binaries run on T threads on every
# CPU (their `bench sim` must take --threads).
set -euo pipefail
a=$1 b=$2 n=${3:-2000} rounds=${4:-10} ticks=${5:-100}
threads=${THREADS:-1}
if [ "$threads" = 1 ]; then
  run=(taskset -c 1)
else
  run=(env)
fi
# A binary's `bench sim --json` row of N: UAV-steps/s and the dynamics share.
row() {
  local t=()
  "$1" bench sim --help | grep -q -- --threads && t=(--threads "$threads")
  "${run[@]}" "$1" bench sim --n "$n" --ticks "$ticks" --repeats 1 --json "${t[@]}" | python3 -c '
import json, sys
r = json.load(sys.stdin)["rows"][0]
print(r["uav_steps_per_s"], "%.3f" % (r["dynamics_ns"] / (r["prepare_ns"] + r["controllers_ns"])))'
}
ratios=()
for _ in $(seq "$rounds"); do
  read -r sa da <<< "$(row "$a")"
  read -r sb db <<< "$(row "$b")"
  r=$(awk -v x="$sb" -v y="$sa" 'BEGIN {printf "%.3f", x / y}')
  ratios+=("$r")
  printf 'A %s  B %s  B/A %s   dynamics share A %s B %s\n' "$sa" "$sb" "$r" "$da" "$db"
done
printf '%s\n' "${ratios[@]}" | sort -n | awk '{v[NR] = $1} END {printf "median B/A %s of %d (range %s to %s)\n", v[int((NR + 1) / 2)], NR, v[1], v[NR]}'
