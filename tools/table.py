#!/usr/bin/env python3
"""Markdown table of clean runs from the compare JSON files of a tools/sweep.sh directory:
one row per scenario, one column per controller (and rule set): clean (arrive/pen/col), failed seeds.
With --groups, one row per group instead (the generated forests, traps, and traps of each shape
summed; each shipped scenario alone): clean runs, penetration runs (and where), collision runs.
Usage: tools/table.py [--groups] DIR [DIR2 ...] (several directories: their columns side by side)."""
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

groups = '--groups' in sys.argv
dirs = [a for a in sys.argv[1:] if a != '--groups']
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

def group(n):
    parts = n.split('-')
    if n in order or not parts[-1].isdigit():
        return n
    return '-'.join(parts[:-1]) + ' 1-10'

if groups:
    gnames = list(dict.fromkeys(group(n) for n in names))
    for g in gnames + ['total']:
        cells = [g]
        for c in cols:
            rs = [(n, r) for n in names if g == 'total' or group(n) == g
                  for r in data[c[0]].get(n, []) if (r['controller'], r['rules']) == c[1:]]
            pen = [(n, r['penetration_runs']) for n, r in rs if r['penetration_runs']]
            single = len(rs) == 1
            where = ', '.join(f"{n} {k}" for n, k in pen) if pen and g != 'total' and not single else ''
            cell = f"{sum(r['clean_runs'] for _, r in rs)}; pen {sum(k for _, k in pen)}"
            cell += f" ({where})" if where and len(pen) < 6 else ''
            cell += f", col {sum(r['collision_runs'] for _, r in rs)}"
            cells.append(cell)
        print('| ' + ' | '.join(cells) + ' |')
    sys.exit(0)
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
