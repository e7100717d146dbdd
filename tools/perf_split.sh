#!/usr/bin/env bash
# Who uses the cores during a lockstep benchmark (BENCHMARKS.md, "Where a tick's time goes"): starts
# `columba bench runtime --configs 100:1 --ticks 8000 [ARGS...]`, records 1 s of `perf record -a`
# (cpu-clock) once its agents run, and prints the share of all cores' time spent by the host
# (the bench process), by the agents and idle, split into user and kernel, then the agents' and
# the host's top symbols. With the run's ticks/s, a share s is s × cores / (ticks/s) seconds per tick.
# Usage: tools/perf_split.sh [extra bench runtime args]  (needs perf, root)
set -euo pipefail
. "$(dirname "$0")/bench_running.sh"
bench_running 100:1 8000 100 4 "$@"
perf record -a -F 4999 -e cpu-clock -o "$T/perf.data" -- sleep 1 > /dev/null 2>&1
wait "$BENCH"
grep -E '^ +100 ' "$T/bench.txt"
perf report -i "$T/perf.data" --no-children --sort pid,dso,sym -g none -q -F overhead,pid,dso,sym 2> /dev/null \
  > "$T/rows.txt"
python3 - "$T/rows.txt" "$BENCH" <<'EOF'
import collections, re, sys
path, host = sys.argv[1], sys.argv[2]
share = collections.Counter()
syms = {"host": collections.Counter(), "agents": collections.Counter()}
for line in open(path):
    m = re.match(r"\s*([\d.]+)%\s+(\d+):(\S+)\s+(\S+)\s+\[(.)\]\s+(.*)", line)
    if not m:
        continue
    pct, pid, comm, dso, ring, sym = float(m[1]), m[2], m[3], m[4], m[5], m[6].strip()
    if pid == "0":
        who = "idle"
    elif pid == host:
        who = "host"
    elif comm == "columba":
        who = "agents"
    else:
        who = "other"
    space = "kernel" if ring == "k" else "user"
    share[(who, space)] += pct
    if who in syms:
        syms[who][sym] += pct
for who in ("host", "agents", "idle", "other"):
    u, k = share[(who, "user")], share[(who, "kernel")]
    print(f"{who:7s} {u + k:5.1f}% of all cores' time (user {u:.1f}%, kernel {k:.1f}%)")
for who in ("agents", "host"):
    print(f"top symbols of the {who} (% of all cores' time):")
    for sym, pct in syms[who].most_common(12):
        print(f"  {pct:5.2f}  {sym[:110]}")
EOF
