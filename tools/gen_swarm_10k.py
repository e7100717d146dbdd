#!/usr/bin/env python3
"""Writes scenarios/swarm-10k.toml: the swarm of `columba bench`'s scaled swarms (bench/src/scaled.rs)
at N = 10,000, with a target and time limit for a whole flight. Every model parameter, rule, type
and the comm model are those of scenarios/paper.toml. Usage: tools/gen_swarm_10k.py > scenarios/swarm-10k.toml"""
import math
import pathlib

N = 10_000
INFORMED = N // 20
paper = (pathlib.Path(__file__).resolve().parent.parent / "scenarios" / "paper.toml").read_text()
# [params] through [comm] of paper.toml, unchanged.
shared = paper[paper.index("# docs/model.md §7, starting values.") : paper.index("[[cylinder]]")].rstrip()
side = math.sqrt(4000.0 * N)

out = []
out.append(f"""# 10,000 UAVs (1 in 20 informed) through a field of cylinders, for the distributed runtime at scale
# (`columba bench runtime --configs 10000:100` flies it). The swarm of bench/src/scaled.rs at N = 10,000:
# the types, parameters and rules of `paper`, ids 0-{INFORMED - 1} type A informed, the others alternating
# B, C; a start box of 4000 m^2 per UAV (the density of `swarm30`), x in [-{side:.1f}, 0], y in
# [-{side / 2:.1f}, {side / 2:.1f}]; three staggered columns of cylinders (radius 20 m, 300 m tall) at
# x = 200, 380 and 560 m, every 180 m across the box. Target (2000, 0, 100): 2 km past the front of the
# box, {side + 2000:.0f} m from its back. r_arrive = 2500 m: at R_desire = 40 m a hexagonal packing takes
# 1386 m^2 per UAV, 13.9 km^2 for 10,000, a disc of radius 2.1 km. t_max = 900 s: the back of the box
# flies {side + 2000:.0f} m at 12-28 m/s. Written by tools/gen_swarm_10k.py.
name = "swarm-10k"
description = "10,000 UAVs ({INFORMED} informed) at the density of swarm30 through a field of cylinders"
seed = 1
dynamics = "fixed-wing"

[mission]
target = [2000.0, 0.0, 100.0]
r_arrive = 2500.0
t_max = 900.0

[swarm]
informed = [""")
ids = list(range(INFORMED))
for k in range(0, len(ids), 20):
    out.append("  " + ", ".join(str(i) for i in ids[k : k + 20]) + ",")
out.append("]")
out.append(f"""groups = [
  {{ count = {INFORMED}, types = ["A"] }},
  {{ count = {N - INFORMED}, types = ["B", "C"] }},
]

[start]
x = [{-side!r}, 0.0]
y = [{-side / 2!r}, {side / 2!r}]
z = [80.0, 120.0]
min_spacing = 50.0
speed = [14.0, 18.0]
heading = [-0.4, 0.4]
""")
out.append(shared)
out.append("")
y, row = -side / 2, 0
while y <= side / 2:
    for k, x in enumerate([200.0, 380.0, 560.0]):
        off = 0.0 if (row + k) % 2 == 0 else 60.0
        out.append(f"[[cylinder]]\nx = {x!r}\ny = {y + off!r}\nradius = 20.0\nheight = 300.0\n")
    y += 180.0
    row += 1
print("\n".join(out).rstrip())
