#!/usr/bin/env bash
# Trajectory hashes of every built-in scenario over two seeds and two controllers (`columba sim
# --json`), one line each: diff the output of two binaries to check that a change keeps every
# trajectory bit for bit. Usage: tools/hashes.sh [COLUMBA_BINARY] [EXTRA_SIM_ARGS...]
set -euo pipefail
bin=${1:-target/release/columba}
shift || true
for scn in paper trap swarm30 forest forest-b forest-c forest-d forest-e narrow-gap boxes swarm-200; do
  for seed in 1 2; do
    for ctl in pigeon olfati-saber; do
      # (exit 1: a run that did not arrive clean still has its hash)
      out=$("$bin" sim --scenario "$scn" --seed "$seed" --controller "$ctl" --json "$@" || [ $? -eq 1 ])
      h=$(python3 -c 'import json,sys; print(json.load(sys.stdin)["trajectory_hash"])' <<<"$out")
      echo "$scn $seed $ctl $h"
    done
  done
done
