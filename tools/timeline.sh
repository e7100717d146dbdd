#!/usr/bin/env bash
# What each core runs during a lockstep benchmark (BENCHMARKS.md, "Where a tick's time goes"): starts
# `columba bench runtime --configs CONFIG --ticks TICKS [ARGS...]`, records 0.3 s of `perf sched`
# once it runs, and draws both cores as rows of characters, one per RES µs: H the host, a an
# agent, . idle, o anything else; then each core's total per kind over the 0.3 s.
# Usage: tools/timeline.sh [CONFIG (100:1)] [TICKS (6000)] [RES_US (10)] [extra bench args]
# (needs perf, root; SETTLE seconds to wait after the agents are up, default 4)
set -euo pipefail
CONFIG=${1:-100:1}
TICKS=${2:-6000}
RES=${3:-10}
shift $(($# < 3 ? $# : 3))
. "$(dirname "$0")/bench_running.sh"
bench_running "$CONFIG" "$TICKS" $(( ${CONFIG%%:*} / ${CONFIG##*:} )) 4 "$@"
perf sched record -o "$T/sched.data" -- sleep 0.3 > /dev/null 2>&1
wait "$BENCH"
grep -E "^ +${CONFIG%%:*} " "$T/bench.txt"
perf sched timehist -i "$T/sched.data" -w 2> /dev/null > "$T/timehist.txt"
python3 - "$T/timehist.txt" "$BENCH" "$RES" <<'EOF'
import re, sys
path, host, res = sys.argv[1], sys.argv[2], float(sys.argv[3]) * 1e-6
segs = {}
for line in open(path):
    m = re.match(r"\s*([\d.]+)\s+\[(\d+)\]\s+(\S+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s*$", line)
    if not m:
        continue
    # At time t the task on that cpu switched out after running r ms.
    t, cpu, name, run = float(m[1]), int(m[2]), m[3], float(m[6]) / 1e3
    pid = re.search(r"\[(\d+)\]", name)
    if "<idle>" in name:
        c = "."
    elif pid and pid[1] == host:
        c = "H"
    elif name.startswith("columba"):
        c = "a"
    else:
        c = "o"
    segs.setdefault(cpu, []).append((t - run, t, c))
if not segs:
    sys.exit("no scheduling events recorded")
t0 = min(s[0][0] for s in segs.values()) + 0.05
width = 200
for start in (t0, t0 + width * res):
    for cpu in sorted(segs):
        row = [" "] * width
        for a, b, c in segs[cpu]:
            for i in range(max(int((a - start) / res), 0), min(int((b - start) / res) + 1, width)):
                if row[i] == " " or c != ".":
                    row[i] = c
        print(f"cpu{cpu} {''.join(row)}")
    print()
for cpu in sorted(segs):
    tot = {}
    for a, b, c in segs[cpu]:
        tot[c] = tot.get(c, 0.0) + b - a
    span = sum(tot.values())
    kinds = {"H": "host", "a": "agents", ".": "idle", "o": "other"}
    print(f"cpu{cpu}: " + ", ".join(f"{kinds[k]} {100 * v / span:.0f}%" for k, v in sorted(tot.items())))
EOF
