#!/usr/bin/env python3
"""Classify the failed runs of a tools/sweep.sh directory: for each failed seed, run `columba sim
--out` and report collisions, penetrations, the most UAVs inside R_arrive at once, the groups of the
R_comm graph at the end (and how many hold an informed UAV), and the informed UAVs outside at the
best moment. Usage: tools/classify.py SWEEPDIR [SCENARIO ...]"""
import json, os, subprocess, sys, tempfile
import numpy as np
sys.path.insert(0, os.path.dirname(__file__))

bin_ = os.environ.get('COLUMBA', os.path.join(os.path.dirname(__file__), '..', 'target', 'release', 'columba'))
d = sys.argv[1]
only = sys.argv[2:]
for f in sorted(os.listdir(d)):
    if not f.endswith('.json'):
        continue
    name = f[:-5]
    if only and name not in only:
        continue
    scn = os.path.join(d, 'gen', name + '.toml')
    scn = scn if os.path.exists(scn) else name
    for r in json.load(open(os.path.join(d, f))):
        if r['controller'] != 'pigeon':
            continue
        for seed in r['failed_seeds']:
            with tempfile.TemporaryDirectory() as td:
                out = subprocess.run([bin_, 'sim', '--scenario', scn, '--seed', str(seed), '--out', td, '--json'], capture_output=True, text=True)
                s = json.loads(out.stdout)
                a = np.genfromtxt(f'{td}/trajectory.csv', delimiter=',', names=True, dtype=None, encoding=None)
                n = s['n_uavs']; a = a.reshape(-1, n)
                import tomllib
                sc = tomllib.load(open(f'{td}/scenario.toml', 'rb'))
                T = np.array(sc['mission']['target']); ra = sc['mission']['r_arrive']
                pos = np.stack([a['x'], a['y'], a['z']], -1)
                dist = np.linalg.norm(pos - T, axis=-1)
                inside = (dist < ra).sum(1); k = int(inside.argmax())
                inf = a['informed'][0] > 0
                outside_inf = int(((dist[k] >= ra) & inf).sum())
                from trace import groups
            print(f"{name:10s} seed {seed:2d}: arrived {s['arrived']!s:5s} col {s['collisions']} pen {s['penetrations']} "
                  f"max-in {inside[k]}/{n} (t {a['t'][k,0]:.0f}, {outside_inf} informed out) comps_final {s['components_final']}")
