"""The demo controller on made-up views (no iceoryx2), and `python -m columba_agent.demo` as a
process against the Python host."""
import math
import random
import signal
import subprocess
import sys
import unittest

import _support
from columba_agent import Force, Setpoints, ViewRef, demo, wire

if _support.HAVE_IOX:
    import fakehost


def body(i, x, y, z, vx=16.0, vy=0.0, flags=0):
    b = wire.Body()
    b.id, b.flags = i, flags
    b.pos[0], b.pos[1], b.pos[2] = x, y, z
    b.vel[0], b.vel[1] = vx, vy
    b.speed, b.heading = math.hypot(vx, vy), math.atan2(vy, vx)
    return b


def cylinder(x, y, r):
    o = wire.ObstacleWire()
    o.kind = wire.OBSTACLE_CYLINDER
    o.a[0], o.a[1], o.b[0], o.b[1] = x, y, r, 100.0
    return o


def box(lo, hi):
    o = wire.ObstacleWire()
    o.kind = wire.OBSTACLE_BOX
    for k in range(3):
        o.a[k], o.b[k] = lo[k], hi[k]
    return o


def make_view(own, neighbours=(), obstacles=(), informed=True, target=(2000.0, 0.0, 100.0),
              dynamics=wire.DYNAMICS_FIXED_WING, state=None):
    op = wire.OwnParams()
    op.v_min, op.v_max, op.turn_rate, op.climb_max, op.r_sense = 12.0, 25.0, 0.6, 5.0, 150.0
    op.target[0], op.target[1], op.target[2] = target
    op.informed = 1 if informed else 0
    p = wire.ControllerParams()
    p.mass, p.damping, p.t_c, p.t_h, p.r_desire, p.r_safe, p.v_ref, p.h_ref = 1.0, 0.5, 2.0, 2.0, 40.0, 25.0, 18.0, 100.0
    p.ft_max, p.dynamics = 3.0, dynamics
    return ViewRef(0, 0.0, own.id, 0, p, own, op, state or wire.ControllerState.initial(), list(neighbours), [],
                   list(obstacles))


class Controller(unittest.TestCase):
    def test_setpoints_always_stay_within_what_the_host_accepts(self):
        rng = random.Random(7)
        for _ in range(500):
            own = body(0, rng.uniform(-500, 500), rng.uniform(-500, 500), rng.uniform(20, 300),
                       rng.uniform(-25, 25), rng.uniform(-25, 25))
            nbs = [body(k + 1, own.pos[0] + rng.uniform(-60, 60), own.pos[1] + rng.uniform(-60, 60),
                        own.pos[2] + rng.uniform(-30, 30), rng.uniform(-25, 25), rng.uniform(-25, 25),
                        rng.choice((0, wire.FLAG_LEADER, wire.FLAG_LOST)))
                   for k in range(rng.randrange(0, 8))]
            obs = [cylinder(own.pos[0] + rng.uniform(-150, 150), own.pos[1] + rng.uniform(-150, 150), rng.uniform(5, 50))
                   for _ in range(rng.randrange(0, 3))]
            obs += [box((own.pos[0] + 10, own.pos[1] - 20, 0), (own.pos[0] + 40, own.pos[1] + 20, 200))] * rng.randrange(0, 2)
            v = make_view(own, nbs, obs, informed=rng.random() < 0.3,
                          target=(rng.uniform(-3000, 3000), rng.uniform(-3000, 3000), rng.uniform(50, 150)))
            s = demo.control(v)
            self.assertIsInstance(s, Setpoints)
            self.assertTrue(12.0 <= s.v_c <= 25.0, s)
            self.assertTrue(-math.pi <= s.psi_c <= math.pi, s)
            self.assertLessEqual(abs(s.h_c - own.pos[2]), 5.0 * 2.0, s)
            self.assertTrue(all(math.isfinite(x) for x in (s.v_c, s.psi_c, s.h_c) + tuple(s.force)), s)

    def test_an_informed_uav_heads_for_its_target_and_climbs_within_its_limit(self):
        s = demo.control(make_view(body(0, 0, 0, 40.0, 0.0, 16.0), target=(1000.0, 0.0, 100.0)))
        self.assertAlmostEqual(s.psi_c, 0.0, places=6)
        self.assertAlmostEqual(s.h_c, 40.0 + 0.9 * 5.0 * 2.0)
        s = demo.control(make_view(body(0, 0, 0, 100.0), target=(0.0, -1000.0, 100.0)))
        self.assertAlmostEqual(s.psi_c, -math.pi / 2, places=6)

    def test_a_neighbour_too_close_is_avoided(self):
        own = body(0, 0, 0, 100.0)
        s = demo.control(make_view(own, [body(1, 0.0, 8.0, 100.0)], informed=False))
        self.assertLess(math.sin(s.psi_c), -0.3, "away from the neighbour to the north")

    def test_uninformed_uavs_align_with_their_leaders(self):
        own = body(0, 0, 0, 100.0, 16.0, 0.0)
        leader = body(1, 0.0, 100.0, 100.0, 0.0, 18.0, flags=wire.FLAG_LEADER)
        s = demo.control(make_view(own, [leader], informed=False))
        self.assertGreater(s.psi_c, 0.5, "turning north with the leader")

    def test_an_obstacle_ahead_is_flown_around_on_the_side_kept_in_the_state(self):
        own = body(0, 0, 0, 100.0)
        v = make_view(own, obstacles=[cylinder(60.0, 2.0, 30.0)])
        s = demo.control(v)
        self.assertGreater(abs(s.psi_c), 0.3, "steers off the line")
        side = v.state.escape_side
        self.assertIn(side, (1, -1))
        self.assertLess(s.v_c, 18.0, "slows near the obstacle")
        # The state comes back: the side is kept even when the heading would pick the other.
        st = wire.ControllerState.from_buffer_copy(v.state)
        own2 = body(0, 0, 0, 100.0, 16.0 * math.cos(0.2 * side * -1), 16.0 * math.sin(0.2 * side * -1))
        v2 = make_view(own2, obstacles=[cylinder(60.0, 2.0, 30.0)], state=st)
        demo.control(v2)
        self.assertEqual(v2.state.escape_side, side)
        v3 = make_view(own, state=wire.ControllerState.from_buffer_copy(v2.state))
        demo.control(v3)
        self.assertEqual(v3.state.escape_side, 0, "no obstacle in reach: no side")

    def test_obstacle_offsets(self):
        ux, uy, d = demo.obstacle_offset(cylinder(0, 0, 10), 30.0, 0.0)
        self.assertEqual((ux, uy, d), (1.0, 0.0, 20.0))
        b = box((0, 0, 0), (10, 20, 50))
        self.assertEqual(demo.obstacle_offset(b, -5.0, 10.0), (-1.0, 0.0, 5.0))
        self.assertEqual(demo.obstacle_offset(b, 8.0, 10.0), (1.0, 0.0, -2.0))

    def test_a_point_mass_run_gets_a_force(self):
        own = body(0, 0, 0, 100.0, 10.0, 0.0)
        f = demo.control(make_view(own, dynamics=wire.DYNAMICS_POINT_MASS))
        self.assertIsInstance(f, Force)
        self.assertGreater(f.x, 0.0)

    def test_the_bad_command_is_sent_once(self):
        import io

        bad = demo.BadOnce(demo.control, "out-of-limits", 3, io.StringIO())
        own = body(0, 0, 0, 100.0)
        hs = []
        for tick in range(6):
            v = make_view(own)
            v.tick = tick
            hs.append(bad(v).h_c)
        self.assertEqual([h > 1000 for h in hs], [False, False, False, True, False, False])
        nan = demo.BadOnce(demo.control, "nan", 0, io.StringIO())
        self.assertTrue(math.isnan(nan(make_view(own)).v_c))


@unittest.skipUnless(_support.HAVE_IOX, "needs the iceoryx2 package")
class DemoProcess(unittest.TestCase):
    def setUp(self):
        self.hosts = []
        self.procs = []

    def tearDown(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for h in self.hosts:
            left = h.close()
            self.assertEqual(left, [], f"files the run's processes left: {left}")
            self.assertEqual(h.space.leftovers(), [])

    def start(self, tag, *args, **host):
        h = fakehost.FakeHost(fakehost.unique_run(tag), **host)
        self.hosts.append(h)
        p = subprocess.Popen([sys.executable, "-m", "columba_agent.demo", "--run", h.space.run_id, *args],
                             stderr=subprocess.PIPE, text=True, env=_support.subprocess_env())
        self.procs.append(p)
        return h, p

    def end(self, p, timeout=20):
        _, err = p.communicate(timeout=timeout)
        return p.returncode, err

    def test_the_demo_flies_toward_the_target_and_stops_cleanly(self):
        h, p = self.start("fly", "--uav", "0", n_uavs=1)
        self.assertTrue(h.wait_hellos(20))
        d0 = math.dist(h.pos[0][:2], (2000.0, 0.0))
        clearance = math.inf
        for _ in range(400):
            got = h.step()
            self.assertIsNotNone(got.get(0))
            clearance = min(clearance, math.dist(h.pos[0][:2], (300.0, 0.0)) - 30.0)
        d1 = math.dist(h.pos[0][:2], (2000.0, 0.0))
        h.finish()
        h.send_stop()
        rc, err = self.end(p)
        self.assertEqual(rc, 0, err)
        self.assertLess(d1, d0 - 400 * 0.1 * 12.0, "it closed in on the target")
        self.assertGreater(h.pos[0][0], 330.0, "past the cylinder")
        self.assertGreater(clearance, 10.0, "around the cylinder at (300, 0), radius 30, not through it")
        self.assertEqual(h.rejections, [])
        self.assertIn("the host accepted the hello of incarnation 0", err)
        self.assertIn("agent 0 (stop): 400 ticks answered, 0 commands rejected", err)
        self.assertTrue(any(c.state.escape_side != 0 for c in h.commands[0]), "a side was kept in the state")

    def test_a_bad_command_is_rejected_and_reported_then_the_demo_flies_on(self):
        for kind, reason, field in (("out-of-limits", "out-of-limits", "h_c"), ("nan", "not-finite", "v_c")):
            h, p = self.start("bad", "--uav", "0", "--bad", kind, "--bad-at", "5")
            self.assertTrue(h.wait_hellos(20))
            for _ in range(12):
                h.step()
            h.finish()
            h.send_stop()
            rc, err = self.end(p)
            self.assertEqual(rc, 0, err)
            self.assertEqual([(r["reason"], r["tick"], r["field"]) for r in h.rejections], [(reason, 5, field)])
            self.assertIn(f"the host rejected a command: {reason}, UAV 0, tick 5: {field} = ", err)
            self.assertIn("1 commands rejected", err)
            self.assertEqual(len(h.commands[0]), 11, "every other tick was answered")

    def test_a_refused_hello_exits_2_with_the_hosts_reason(self):
        h, p = self.start("refused", "--uav", "0", "--incarnation", "4", "--ready-timeout", "10")
        h.wait_hellos(2.0)
        rc, err = self.end(p)
        self.assertEqual(rc, 2, err)
        self.assertIn("the host refused the hello: wrong-incarnation: a hello of incarnation 4", err)

    def test_a_gone_host_exits_3(self):
        dead = subprocess.Popen(["true"])
        dead.wait()
        h, p = self.start("gone", "--uav", "0", host_pid=dead.pid)
        h.wait_hellos(2.0)
        rc, err = self.end(p)
        self.assertEqual(rc, 3, err)
        self.assertIn("is gone", err)

    def test_sigterm_ends_the_demo_cleanly(self):
        h, p = self.start("term", "--uav", "0")
        self.assertTrue(h.wait_hellos(20))
        for _ in range(3):
            h.step()
        p.send_signal(signal.SIGTERM)
        rc, err = self.end(p)
        self.assertEqual(rc, 0, err)
        self.assertIn("agent 0 (signal)", err)

    def test_a_second_agent_of_the_same_uav_exits_4(self):
        h, p = self.start("twice", "--uav", "0")
        self.assertTrue(h.wait_hellos(20))
        q = subprocess.Popen([sys.executable, "-m", "columba_agent.demo", "--run", h.space.run_id, "--uav", "0",
                              "--incarnation", "1"],
                             stderr=subprocess.PIPE, text=True, env=_support.subprocess_env())
        self.procs.append(q)
        rc, err = self.end(q)
        self.assertEqual(rc, 4, err)
        self.assertIn("the view subscriber of agent 0 is held by another process", err)
        h.finish()
        h.send_stop()
        self.assertEqual(self.end(p)[0], 0)


if __name__ == "__main__":
    unittest.main()
