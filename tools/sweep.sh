#!/usr/bin/env bash
# Clean runs of 20 per scenario: every shipped scenario, then 10 generated forests and 10
# generated traps (generator seeds 1..10), and 10 traps of each shape in SHAPES (e.g.
# SHAPES="u v l canyon"; none by default). SET='key = value;key = value' replaces those
# [rules] keys in a copy of every scenario file (e.g. SET='safety_margin = 10.0;safety_turn_deg
# = 360.0'). Usage:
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
root=$(dirname "$0")/..
for s in "${list[@]}"; do
  name=$(basename "$s" .toml)
  if [ -n "${SET-}" ]; then
    src=$s; [ -f "$src" ] || src=$root/scenarios/$s.toml
    mkdir -p "$out/set"; cp "$src" "$out/set/$name.toml"
    IFS=';' read -ra pairs <<<"$SET"
    for kv in "${pairs[@]}"; do
      key=$(echo "${kv%%=*}" | xargs)
      grep -q "^$key = " "$out/set/$name.toml" || { echo "sweep.sh: $name has no key $key" >&2; exit 2; }
      sed -i "s|^$key = .*|$kv|" "$out/set/$name.toml"
    done
    s=$out/set/$name.toml
  fi
  nice -n 19 "$bin" compare --scenario "$s" --seeds ${SEEDS:-20} --controllers "$ctrl" --json "$@" > "$out/$name.json"
done
python3 "$(dirname "$0")/table.py" "$out"
