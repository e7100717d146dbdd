#!/usr/bin/env python3
"""Why did a run fail? Reads a `columba sim --out DIR` directory (trajectory.csv, scenario.toml)
and prints: the most UAVs inside R_arrive at once and who was outside then; the informed UAVs'
closest approach to T; the groups of the R_comm graph over time (size, informed members, centroid);
and the last positions. Usage: tools/trace.py DIR [--every SECONDS]"""
import sys, math, tomllib
import numpy as np

def groups(xy, r):
    n = len(xy); parent = list(range(n))
    def f(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]; a = parent[a]
        return a
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    for i, j in zip(*np.nonzero(np.triu(d < r, 1))):
        parent[f(i)] = f(j)
    out = {}
    for i in range(n):
        out.setdefault(f(i), []).append(i)
    return sorted(out.values(), key=len, reverse=True)

def main():
    d = sys.argv[1]
    every = float(sys.argv[sys.argv.index('--every') + 1]) if '--every' in sys.argv else 25.0
    scn = tomllib.load(open(f'{d}/scenario.toml', 'rb'))
    T = np.array(scn['mission']['target']); ra = scn['mission']['r_arrive']; rc = scn['params']['r_comm']
    a = np.genfromtxt(f'{d}/trajectory.csv', delimiter=',', names=True, dtype=None, encoding=None)
    ticks = np.unique(a['tick']); n = int(a['uav'].max()) + 1
    a = a.reshape(len(ticks), n)
    pos = np.stack([a['x'], a['y'], a['z']], -1)
    dist = np.linalg.norm(pos - T, axis=-1)
    inside = (dist < ra).sum(1)
    k = int(inside.argmax()); t = a['t'][:, 0]
    inf = a['informed'][0] > 0
    print(f'{n} UAVs, {len(ticks)} ticks; most inside R_arrive = {ra:g} m at once: {inside[k]} at t = {t[k]:.1f} s')
    out = np.nonzero(dist[k] >= ra)[0]
    print('  outside then:', ', '.join(f'{i}{"*" if inf[i] else ""}:{dist[k, i]:.0f}m' for i in out[:30]))
    for i in np.nonzero(inf)[0]:
        j = int(dist[:, i].argmin())
        print(f'  informed {i}: closest to T {dist[j, i]:.0f} m at t = {t[j]:.1f} s; last {dist[-1, i]:.0f} m')
    step = max(1, int(round(every / (t[1] - t[0]))))
    for k in list(range(0, len(ticks), step)) + [len(ticks) - 1]:
        g = groups(pos[k, :, :2], rc)
        desc = []
        for m in g[:5]:
            c = pos[k, m, :2].mean(0)
            desc.append(f'{len(m)}({int(inf[m].sum())} inf) at ({c[0]:.0f},{c[1]:.0f})')
        print(f't={t[k]:6.1f} inside {inside[k]:3d}  H {(a["mode"][k] == "H").mean():.2f}  groups: ' + '; '.join(desc))
    far = np.argsort(-dist[-1])[:10]
    print('farthest at the end:', ', '.join(f'{i}{"*" if inf[i] else ""}:({pos[-1,i,0]:.0f},{pos[-1,i,1]:.0f})' for i in far))

if __name__ == "__main__":
    main()
