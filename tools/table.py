#!/usr/bin/env python3
"""Markdown table of clean runs from the compare JSON files of a tools/sweep.sh directory:
one row per scenario, one column per controller (and rule set): clean (arrive/pen/col), failed seeds.
Usage: tools/table.py DIR [DIR2 ...] (several directories: their columns side by side)."""
import json, sys, os

order = ["paper", "trap", "swarm30", "forest", "forest-b", "forest-c", "forest-d", "forest-e", "boxes", "swarm-200"]

def load(d):
    rows = {}
    for f in os.listdir(d):
        if f.endswith('.json'):
            try:
                runs = json.load(open(os.path.join(d, f)))
            except ValueError:
                continue  # still being written
            for r in runs:
                rows.setdefault(f[:-5], []).append(r)
    return rows

dirs = sys.argv[1:]
data = [load(d) for d in dirs]
names = sorted({n for d in data for n in d}, key=lambda n: (order.index(n) if n in order else 100, n.split('-')[0], int(n.split('-')[-1]) if n.split('-')[-1].isdigit() else 0))
cols = []
for k, d in enumerate(data):
    for n in names:
        for r in d.get(n, []):
            c = (k, r['controller'], r['rules'])
            if c not in cols:
                cols.append(c)
head = ['scenario'] + [f"{c[1]} ({c[2]})" + (f" [{os.path.basename(dirs[c[0]].rstrip('/'))}]" if len(dirs) > 1 else '') for c in cols]
print('| ' + ' | '.join(head) + ' |')
print('|' + '---|' * len(head))
tot = [0] * len(cols)
for n in names:
    cells = [n]
    for i, c in enumerate(cols):
        r = next((r for r in data[c[0]].get(n, []) if (r['controller'], r['rules']) == c[1:]), None)
        if r is None:
            cells.append('')
            continue
        arr = round(r['arrival_rate'] * r['runs'])
        cells.append(f"{r['clean_runs']} ({arr}/{r['penetration_runs']}/{r['collision_runs']})")
        tot[i] += r['clean_runs']
    print('| ' + ' | '.join(cells) + ' |')
print('| total | ' + ' | '.join(str(t) for t in tot) + ' |')
