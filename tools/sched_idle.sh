#!/usr/bin/env bash
# Where the cores idle during a lockstep benchmark (BENCHMARKS.md, "Where a tick's time goes"):
# starts `columba bench runtime --configs 100:1 --ticks 4000 [ARGS...]`, records 0.5 s of
# `perf sched` once its agents run, and prints the host's share of one core, the idle share of
# all cores and how much of that idle fell while the host was running.
# Usage: tools/sched_idle.sh [extra bench runtime args, e.g. --placement spread]  (needs perf, root)
set -euo pipefail
. "$(dirname "$0")/bench_running.sh"
bench_running 100:1 4000 100 1 "$@"
perf sched record -o "$T/sched.data" -- sleep 0.5 > /dev/null 2>&1
wait "$BENCH"
grep -E '^ +100 ' "$T/bench.txt"
perf sched timehist -i "$T/sched.data" 2> /dev/null > "$T/timehist.txt"
python3 - "$T/timehist.txt" "$BENCH" "$(nproc)" <<'EOF'
import bisect, re, sys
path, host, cores = sys.argv[1], sys.argv[2], int(sys.argv[3])
rows = []
for line in open(path):
    m = re.match(r"\s*([\d.]+)\s+\[(\d+)\]\s+(\S+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)", line)
    if m:
        # at time t the task on that cpu switched out after running r ms
        t, name, r = float(m[1]), m[3], float(m[6]) / 1e3
        rows.append((t - r, t, name))
span = max(b for _, b, _ in rows) - min(a for a, _, _ in rows)
hosts = sorted((a, b) for a, b, n in rows if n.endswith(f"[{host}]"))
idle = [(a, b) for a, b, n in rows if n == "<idle>"]
starts = [a for a, _ in hosts]
def host_runs(t):
    k = bisect.bisect_right(starts, t) - 1
    return k >= 0 and hosts[k][0] <= t <= hosts[k][1]
idle_s = sum(b - a for a, b in idle)
while_host = 0.0
for a, b in idle:
    t = a
    while t < b:
        while_host += min(5e-6, b - t) if host_runs(t) else 0.0
        t += 5e-6
print(f"host {100 * sum(b - a for a, b in hosts) / span:.0f}% of a core, idle {100 * idle_s / (cores * span):.0f}% "
      f"of all {cores} cores, {100 * while_host / max(idle_s, 1e-12):.0f}% of the idle while the host ran")
EOF
