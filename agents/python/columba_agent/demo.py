"""An example controller in Python, and a command line to fly it::

    python -m columba_agent.demo --run RUN --uav I
    python -m columba_agent.demo --run RUN --uavs FIRST-LAST
    python -m columba_agent.demo --run RUN --uav 0 --bad out-of-limits --bad-at 50

The controller (:func:`control`) is a plain flocking rule, not the pigeon model: informed UAVs
head for their target; every UAV aligns with and coheres to its neighbours (its leaders count
more), keeps clear of neighbours closer than ``params.r_safe`` and steers around the obstacles
within ``own_params.r_sense``, keeping the side it chose in ``state.escape_side`` while an
obstacle is near. Its setpoints always stay within what the host accepts: the speed in
``[v_min, v_max]``, the heading in ``[-pi, pi]``, the altitude within ``climb_max * t_h`` of the
UAV's height. In a point-mass run it sends the force that steers the velocity to the same
desired velocity.

``--bad nan|out-of-limits --bad-at K`` sends, once, at tick K a command the host rejects (a NaN
speed, or an altitude far beyond the climb limit) and prints what the host said back.

Exit status: 0 when the host said stop (or on SIGTERM/SIGINT), 2 when it refused the hello, 3
when it is gone, 4 when another process holds the agent's ports, 1 on any other error.
"""
from __future__ import annotations

import argparse
import math
import sys
from typing import List, Optional, Tuple

from . import wire
from .agent import (
    AgentError,
    Force,
    HelloRefused,
    HostGone,
    PortsTaken,
    Rejection,
    Setpoints,
    ViewRef,
    serve,
)

#: Weights of the rule's terms (dimensionless: each term is at most about 1 before weighting).
W_TARGET = 1.0
W_ALIGN = 0.6
W_LEADER = 1.5
W_COHESION = 0.4
W_SEPARATION = 3.0
W_OBSTACLE = 4.0
W_TANGENT = 2.5
#: The share of ``climb_max * t_h`` the altitude setpoint may use (the host's limit is all of it).
CLIMB_SHARE = 0.9


def _unit(x: float, y: float) -> Tuple[float, float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n, n) if n > 1e-9 else (0.0, 0.0, 0.0)


def obstacle_offset(o: wire.ObstacleWire, x: float, y: float) -> Tuple[float, float, float]:
    """From the obstacle's nearest horizontal surface point to (x, y): ``(ux, uy, d)``, a unit
    vector away from the obstacle and the distance to its surface (negative inside)."""
    if o.kind == wire.OBSTACLE_BOX:
        cx = min(max(x, o.a[0]), o.b[0])
        cy = min(max(y, o.a[1]), o.b[1])
        if (cx, cy) != (x, y):
            ux, uy, d = _unit(x - cx, y - cy)
            return ux, uy, d
        # Inside: out through the nearest side.
        sides = ((x - o.a[0], -1.0, 0.0), (o.b[0] - x, 1.0, 0.0), (y - o.a[1], 0.0, -1.0), (o.b[1] - y, 0.0, 1.0))
        d, ux, uy = min(sides)
        return ux, uy, -d
    ux, uy, r = _unit(x - o.a[0], y - o.a[1])
    if r == 0.0:
        ux, uy = 1.0, 0.0
    return ux, uy, r - o.b[0]


def desired(view: ViewRef) -> Tuple[float, float, float, float]:
    """The rule's desired horizontal direction (unit ``dx, dy``, or zeros: no preference), its
    desired speed and its desired altitude. Updates ``view.state.escape_side``."""
    own, op, p = view.own, view.own_params, view.params
    x, y, z = own.pos[0], own.pos[1], own.pos[2]
    hx, hy = math.cos(own.heading), math.sin(own.heading)
    dx = dy = 0.0
    v_ref = p.v_ref if p.v_ref > 0 else 0.5 * (op.v_min + op.v_max)
    speed = v_ref
    alt = op.target[2] if op.informed and op.target[2] > 0 else (p.h_ref if p.h_ref > 0 else z)

    if op.informed:
        tx, ty, _ = _unit(op.target[0] - x, op.target[1] - y)
        dx += W_TARGET * tx
        dy += W_TARGET * ty

    # Neighbours and leaders: alignment, cohesion, separation.
    r_safe = p.r_safe if p.r_safe > 0 else 20.0
    r_desire = p.r_desire if p.r_desire > 0 else 2.0 * r_safe
    ax = ay = cx = cy = cz = speeds = 0.0
    weights = 0.0
    flock = 0
    for group in (view.neighbours, view.extra_leaders):
        for b in group:
            bx, by, bz = b.pos[0] - x, b.pos[1] - y, b.pos[2] - z
            d = math.sqrt(bx * bx + by * by + bz * bz)
            if d < 2.0 * r_safe:
                # Separation from anyone too close, lost UAVs too.
                push = (1.0 - d / (2.0 * r_safe)) ** 2
                ux, uy, _ = _unit(-bx, -by)
                dx += W_SEPARATION * push * ux
                dy += W_SEPARATION * push * uy
                if abs(bz) < r_safe:
                    alt += (-1.0 if bz > 0 else 1.0) * push * r_safe
            if b.flags & wire.FLAG_LOST:
                continue
            w = W_LEADER if b.flags & wire.FLAG_LEADER else 1.0
            vx, vy, vn = _unit(b.vel[0], b.vel[1])
            ax += w * vx
            ay += w * vy
            cx += w * b.pos[0]
            cy += w * b.pos[1]
            cz += w * b.pos[2]
            speeds += w * b.speed
            weights += w
            flock += 1
    if flock:
        ux, uy, _ = _unit(ax, ay)
        w_align = W_ALIGN * (0.5 if op.informed else 1.0)
        dx += w_align * ux
        dy += w_align * uy
        gx, gy, gd = _unit(cx / weights - x, cy / weights - y)
        pull = min(1.0, max(0.0, (gd - r_desire) / r_desire))
        dx += W_COHESION * pull * gx
        dy += W_COHESION * pull * gy
        if not op.informed:
            speed = 0.5 * v_ref + 0.5 * speeds / weights
            alt = 0.5 * alt + 0.5 * cz / weights

    # Obstacles: away from the surface, and around it on one side (kept in the state).
    r_sense = op.r_sense if op.r_sense > 0 else 100.0
    near = None
    for o in view.obstacles:
        ux, uy, d = obstacle_offset(o, x, y)
        if d >= r_sense:
            continue
        closeness = 1.0 - max(d, 0.0) / r_sense
        dx += W_OBSTACLE * closeness * closeness * ux
        dy += W_OBSTACLE * closeness * closeness * uy
        if near is None or d < near[2]:
            near = (ux, uy, d, closeness)
    state = view.state
    if near is None:
        state.escape_side = 0
    else:
        ux, uy, d, closeness = near
        if state.escape_side == 0:
            # The side the heading already points to: +1 left (counter-clockwise), -1 right.
            state.escape_side = 1 if (hx * -uy + hy * ux) >= 0 else -1
        s = state.escape_side
        tx, ty = -s * uy, s * ux
        dx += W_TANGENT * closeness * tx
        dy += W_TANGENT * closeness * ty
        speed = min(speed, op.v_min + (v_ref - op.v_min) * max(0.3, 1.0 - closeness))

    ux, uy, n = _unit(dx, dy)
    return ux, uy, speed, alt


def control(view: ViewRef):
    """The demo's controller: :class:`Setpoints` for fixed wing, a :class:`Force` for point mass."""
    own, op, p = view.own, view.own_params, view.params
    ux, uy, speed, alt = desired(view)
    if ux == 0.0 and uy == 0.0:
        ux, uy = math.cos(own.heading), math.sin(own.heading)
    speed = min(max(speed, op.v_min), op.v_max)
    t_h = p.t_h if p.t_h > 0 else 1.0
    z = own.pos[2]
    if p.dynamics == wire.DYNAMICS_POINT_MASS:
        climb = min(max((alt - z) / t_h, -op.climb_max), op.climb_max)
        t_c = p.t_c if p.t_c > 0 else 1.0
        mass = p.mass if p.mass > 0 else 1.0
        want = (speed * ux, speed * uy, climb)
        f = [mass * (want[k] - own.vel[k]) / t_c for k in range(3)]
        limit = p.ft_max * mass if p.ft_max > 0 else 5.0 * mass
        norm = math.sqrt(sum(c * c for c in f))
        if norm > limit:
            f = [c * limit / norm for c in f]
        # Eq. 2: u = Σf + k·v cancels the damping.
        return Force(*(f[k] + p.damping * own.vel[k] for k in range(3)))
    psi = math.atan2(uy, ux)
    reach = CLIMB_SHARE * op.climb_max * t_h
    h_c = z + min(max(alt - z, -reach), reach)
    # The force that would steer the velocity there over t_c (the control-effort metric).
    k = (p.mass if p.mass > 0 else 1.0) / (p.t_c if p.t_c > 0 else 1.0)
    force = (k * (speed * ux - own.vel[0]), k * (speed * uy - own.vel[1]), k * (h_c - z) / t_h)
    return Setpoints(speed, max(-math.pi, min(math.pi, psi)), h_c, force=force)


class BadOnce:
    """Wraps a controller: at the first view of tick ``at`` or later, once, a command the host
    rejects (``nan``: a NaN speed or force; ``out-of-limits``: an altitude far beyond the climb
    limit)."""

    def __init__(self, controller, kind: str, at: int, log):
        self.controller, self.kind, self.at, self.log = controller, kind, at, log
        self.sent: Optional[Tuple[int, int]] = None

    def __call__(self, view: ViewRef):
        r = self.controller(view)
        if self.sent is not None or view.tick < self.at:
            return r
        self.sent = (view.uav, view.tick)
        if self.kind == "nan":
            bad = Force(math.nan, 0.0, 0.0) if isinstance(r, Force) else r._replace(v_c=math.nan)
        else:
            bad = r._replace(h_c=view.own.pos[2] + 1000.0)
        print(f"columba-agent demo: sending a bad command ({self.kind}) for UAV {view.uav} at tick {view.tick}",
              file=self.log, flush=True)
        return bad


def _uavs(args) -> List[int]:
    if args.uavs is None:
        return [args.uav]
    try:
        first, last = (int(s) for s in args.uavs.split("-", 1))
    except ValueError:
        raise SystemExit(f"--uavs {args.uavs}: give FIRST-LAST, e.g. 0-9") from None
    if last < first:
        raise SystemExit(f"--uavs {args.uavs}: LAST is before FIRST")
    return list(range(first, last + 1))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m columba_agent.demo",
        description="Fly one agent's UAVs of a Columba run with the demo's flocking controller.",
    )
    p.add_argument("--run", required=True, help="the run id (`columba host` prints it)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--uav", type=int, help="the agent's one UAV (runs of one UAV per agent)")
    g.add_argument("--uavs", help="the agent's UAVs, FIRST-LAST (inclusive)")
    p.add_argument("--incarnation", type=int, help="the hello's incarnation (default: the one the host expects)")
    p.add_argument("--ready-timeout", type=float, default=30.0, help="how long to wait for the host (s)")
    p.add_argument("--bad", choices=("nan", "out-of-limits"), help="send one command the host rejects")
    p.add_argument("--bad-at", type=int, default=10, help="the tick of the bad command (default 10)")
    args = p.parse_args(argv)
    log = sys.stderr
    controller = BadOnce(control, args.bad, args.bad_at, log) if args.bad else control

    def on_reject(r: Rejection) -> None:
        print(f"columba-agent demo: the host rejected a command: {r}", file=log, flush=True)

    try:
        s = serve(args.run, _uavs(args), controller, incarnation=args.incarnation,
                  ready_timeout=args.ready_timeout, on_reject=on_reject, log=log)
    except HelloRefused as e:
        print(f"columba-agent demo: the host refused the hello: {e.reason}: {e.text}", file=log)
        return 2
    except HostGone as e:
        print(f"columba-agent demo: {e}", file=log)
        return 3
    except PortsTaken as e:
        print(f"columba-agent demo: {e}", file=log)
        return 4
    except AgentError as e:
        print(f"columba-agent demo: {e}", file=log)
        return 1
    print(
        f"columba-agent demo: agent {s['agent']} ({s['ended']}): {s['ticks']} ticks answered, "
        f"{s['rejections']} commands rejected",
        file=log,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
