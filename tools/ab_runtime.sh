#!/usr/bin/env bash
# Paired A/B of two `columba` binaries on `bench runtime` (BENCHMARKS.md, "How to read these
# figures"): ROUNDS rounds, each running A and B back to back with the same arguments, so the
# machine's minute-to-minute drift hits both alike; odd rounds run A first, even rounds B first,
# because on this VM the second of two back-to-back runs reads slower (a run of A against
# itself, A then B always, gave a median of about 0.78 at 100:1). Prints every pair's ticks/s per
# configuration and their B/A ratio, then each configuration's median ratio. Each binary runs
# with its own defaults (placement, wake) unless ARGS say otherwise. Check the tool with A = B:
# its medians should read about 1.
# Usage: tools/ab_runtime.sh BIN_A BIN_B [CONFIGS=10:1,100:1,1000:50] [ROUNDS=5] [TICKS=1000] [ARGS...]
set -euo pipefail
a=$1 b=$2 configs=${3:-10:1,100:1,1000:50} rounds=${4:-5} ticks=${5:-1000}
shift $(($# < 5 ? $# : 5))
rows() {
  # "N:K ticks/s" per configuration row of the throughput table (the phase table has no agents column).
  "$1" bench runtime --configs "$configs" --ticks "$ticks" "${@:2}" 2> /dev/null \
    | awk '$1 ~ /^[0-9]+$/ && $3 ~ /^[0-9]+$/ && $6 ~ /^[0-9]+$/ {print $1 ":" $2, $6}'
}
out=$(mktemp)
trap 'rm -f "$out"' EXIT
for k in $(seq "$rounds"); do
  if ((k % 2)); then
    ra=$(rows "$a" "$@")
    rb=$(rows "$b" "$@")
  else
    rb=$(rows "$b" "$@")
    ra=$(rows "$a" "$@")
  fi
  join <(sort <<< "$ra") <(sort <<< "$rb") | while read -r cfg ta tb; do
    r=$(awk -v x="$tb" -v y="$ta" 'BEGIN {printf "%.3f", x / y}')
    printf 'round %d  %-8s A %6s  B %6s  B/A %s\n' "$k" "$cfg" "$ta" "$tb" "$r"
    echo "$cfg $r" >> "$out"
  done
done
for cfg in $(cut -d' ' -f1 "$out" | sort -u -t: -k1,1n); do
  awk -v c="$cfg" '$1 == c {print $2}' "$out" | sort -n \
    | awk -v c="$cfg" '{v[NR] = $1} END {m = NR % 2 ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
        printf "%-8s median B/A %.3f of %d (range %s to %s)\n", c, m, NR, v[1], v[NR]}'
done
