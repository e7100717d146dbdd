#!/usr/bin/env bash
# Clean runs of 20 per scenario: every shipped scenario, then 10 generated forests and 10
# generated traps (generator seeds 1..10), and 10 traps of each shape in SHAPES (e.g.
# SHAPES="u v l canyon"; none by default). Usage:
#   tools/sweep.sh OUTDIR [CONTROLLERS] [extra compare args, e.g. --without target_turn]
# Writes OUTDIR/<scenario>.json (the compare rows) and prints a table (tools/table.py OUTDIR).
set -euo pipefail
out=$1; shift
ctrl=${1:-pigeon}; shift || true
bin=${COLUMBA:-$(dirname "$0")/../target/release/columba}
mkdir -p "$out/gen"
shipped=${SCENARIOS:-"paper trap swarm30 forest forest-b forest-c forest-d forest-e boxes swarm-200"}
gen=${GENERATED-"forest trap"}
list=()
for s in $shipped; do list+=("$s"); done
for k in $gen; do
  for g in $(seq 1 ${GEN_SEEDS:-10}); do
    "$bin" scenario generate "$k" --seed "$g" --out "$out/gen/$k-$g.toml"
    list+=("$out/gen/$k-$g.toml")
  done
done
for sh in ${SHAPES-}; do
  for g in $(seq 1 ${GEN_SEEDS:-10}); do
    "$bin" scenario generate trap --shape "$sh" --seed "$g" --out "$out/gen/trap-$sh-$g.toml"
    list+=("$out/gen/trap-$sh-$g.toml")
  done
done
for s in "${list[@]}"; do
  name=$(basename "$s" .toml)
  nice -n 19 "$bin" compare --scenario "$s" --seeds ${SEEDS:-20} --controllers "$ctrl" --json "$@" > "$out/$name.json"
done
python3 "$(dirname "$0")/table.py" "$out"
