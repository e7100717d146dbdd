#!/usr/bin/env bash
# Instructions a binary executes (valgrind --tool=callgrind, which counts instructions, not
# seconds: the same figure on a busy machine as on a quiet one), to compare two builds where wall
# time is too noisy. Prints `bench sim` on one thread at N = 2000 (30 ticks) and N = 100 (300
# ticks), and the host process of a 200-tick lockstep run of swarm30 (its agents are not counted;
# its waits poll, so that figure varies by a few percent from run to run).
# With KEEP=DIR the profiles stay in DIR (sim-2000.out, sim-100.out, host.out) for
# callgrind_annotate, which says where the instructions go.
# Usage: [KEEP=DIR] tools/instructions.sh [BIN=target/release/columba]   (needs valgrind)
set -euo pipefail
bin=${1:-target/release/columba}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
keep=${KEEP:-$dir}
mkdir -p "$keep"
count() {
  local name=$1
  shift
  valgrind --tool=callgrind --callgrind-out-file="$keep/$name.out" "$@" > /dev/null 2> "$dir/err"
  awk '/Collected/ {print $4}' "$dir/err"
}
# A binary whose `bench sim` measures one thread count only takes no --threads.
threads=$("$bin" bench sim --help | grep -q -- --threads && echo "--threads 1" || true)
echo "bench sim N=2000: $(count sim-2000 "$bin" bench sim --n 2000 --ticks 30 --repeats 1 $threads)"
echo "bench sim N=100:  $(count sim-100 "$bin" bench sim --n 100 --ticks 300 --repeats 1 $threads)"
scn=scenarios/swarm30.toml
grep -q '^t_max = 300.0' "$scn" || { echo "$scn has no t_max = 300.0 to shorten" >&2; exit 2; }
sed 's/^t_max = 300.0/t_max = 20.0/' "$scn" > "$dir/swarm30-short.toml"
echo "host, swarm30 200 ticks: $(count host "$bin" run --scenario "$dir/swarm30-short.toml" --host-threads 1 --placement none --json)"
