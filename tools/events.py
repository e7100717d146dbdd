#!/usr/bin/env python3
"""Where and when a run went wrong. Reads a `columba sim --out DIR` directory and prints every
penetration (UAV, type, time, position, heading, speed, mode, which obstacle) and every pair
closer than r_collision after the grace time, at the 0.1 s resolution of trajectory.csv, with
the informed UAVs' state at that moment, and for a pair how many of the 3 s before the safety rule
replaced each one's command. Usage: tools/events.py DIR [--pairs-only|--pen-only]"""
import sys, math, tomllib
import numpy as np

def main():
    d = sys.argv[1]
    scn = tomllib.load(open(f'{d}/scenario.toml', 'rb'))
    a = np.genfromtxt(f'{d}/trajectory.csv', delimiter=',', names=True, dtype=None, encoding=None)
    ticks = np.unique(a['tick']); n = int(a['uav'].max()) + 1
    a = a.reshape(len(ticks), n)
    t = a['t'][:, 0]
    types = []
    for g in scn['swarm']['groups']:
        for k in range(g['count']):
            types.append(g['types'][k % len(g['types'])])
    pos = np.stack([a['x'], a['y'], a['z']], -1)
    inf = a['informed'][0] > 0
    cyl = scn.get('cylinder', []); box = scn.get('box', [])
    rc = scn['params']['r_collision']; grace = scn['params'].get('collision_grace', 2.0)
    def ctx(k):
        return '; '.join(f'inf{i} ({pos[k,i,0]:.0f},{pos[k,i,1]:.0f}) hd {math.degrees(a["heading"][k,i]):.0f} tmp {a["temp_active"][k,i]}:({a["temp_x"][k,i]:.0f},{a["temp_y"][k,i]:.0f})' for i in np.nonzero(inf)[0])
    if '--pairs-only' not in sys.argv:
        # (label, inside[tick, uav]) per obstacle; a penetration is a tick where a UAV enters one.
        inside = []
        for oi, c in enumerate(cyl):
            dd = np.hypot(pos[:, :, 0] - c['x'], pos[:, :, 1] - c['y']) - c['radius']
            inside.append((f'cyl{oi} ({c["x"]:.0f},{c["y"]:.0f},r{c["radius"]:.0f})', (dd < 0) & (pos[:, :, 2] < c['height'])))
        for oi, b in enumerate(box):
            lo, hi = np.array(b['min']), np.array(b['max'])
            inside.append((f'box{oi} {b["min"][:2]}-{b["max"][:2]}', np.all((pos > lo) & (pos < hi), -1)))
        for label, ins in inside:
            for i in range(n):
                ent = np.nonzero(ins[1:, i] & ~ins[:-1, i])[0] + 1
                for k in ent:
                    k0 = max(0, k - 30)
                    print(f'PEN t={t[k]:6.1f} uav {i}{"*" if inf[i] else ""} {types[i]} at ({pos[k,i,0]:.0f},{pos[k,i,1]:.0f}) {label} '
                          f'hd {math.degrees(a["heading"][k,i]):.0f} (3s before {math.degrees(a["heading"][k0,i]):.0f}) v {a["speed"][k,i]:.1f} mode {a["mode"][k,i]} rank {a["rank"][k,i]} | {ctx(k)}')
    if '--pen-only' not in sys.argv:
        seen = set()
        for k in range(len(t)):
            if t[k] <= grace:
                continue
            p = pos[k]
            dm = np.linalg.norm(p[:, None] - p[None], axis=-1)
            ii, jj = np.nonzero(np.triu(dm < rc, 1))
            for i, j in zip(ii, jj):
                if (i, j) in seen:
                    continue
                seen.add((i, j))
                k0 = max(0, k - 30)
                dv = a['heading'][k, i] - a['heading'][k, j]
                print(f'PAIR t={t[k]:6.1f} {i}{"*" if inf[i] else ""}{types[i]}-{j}{"*" if inf[j] else ""}{types[j]} d {dm[i,j]:.1f} at ({p[i,0]:.0f},{p[i,1]:.0f},{p[i,2]:.0f})/({p[j,0]:.0f},{p[j,1]:.0f},{p[j,2]:.0f}) '
                      f'hd {math.degrees(a["heading"][k,i]):.0f}/{math.degrees(a["heading"][k,j]):.0f} (3s before {math.degrees(a["heading"][k0,i]):.0f}/{math.degrees(a["heading"][k0,j]):.0f}, d {np.linalg.norm(pos[k0,i]-pos[k0,j]):.0f}) '
                      f'v {a["speed"][k,i]:.1f}/{a["speed"][k,j]:.1f} modes {a["mode"][k,i]}{a["mode"][k,j]}'
                      + (f' safety-rule ticks in the 3 s before {a["safety"][k0:k+1,i].sum()}/{a["safety"][k0:k+1,j].sum()}' if 'safety' in a.dtype.names else ''))

if __name__ == "__main__":
    main()
