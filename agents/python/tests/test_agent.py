"""serve() against a host written in Python (fakehost.py), each test in a run of its own; every
test checks that no file of its run is left."""
import io
import math
import os
import subprocess
import sys
import threading
import time
import unittest

import _support
from columba_agent import (
    AgentError,
    AgentLost,
    Force,
    HelloRefused,
    HostGone,
    Setpoints,
    serve,
    wire,
)
from columba_agent.space import SECRET_ENV, RunSpace

if _support.HAVE_IOX:
    import fakehost


def level(view):
    """Straight on at the UAV's own height."""
    return Setpoints(18.0, 0.0, view.own.pos[2])


class Agent:
    """serve() on a thread of its own; ``result`` or ``error`` once it ended."""

    def __init__(self, run_id, uavs, controller=level, **kw):
        kw.setdefault("log", io.StringIO())
        kw.setdefault("ready_timeout", 10.0)
        self.log = kw["log"]
        self.result = self.error = None
        self.thread = threading.Thread(target=self._run, args=(run_id, uavs, controller, kw), daemon=True)
        self.thread.start()

    def _run(self, run_id, uavs, controller, kw):
        try:
            self.result = serve(run_id, uavs, controller, **kw)
        except BaseException as e:  # noqa: BLE001 - the test judges it
            self.error = e

    def join(self, timeout=10.0):
        self.thread.join(timeout)
        if self.thread.is_alive():
            raise AssertionError("the agent did not end")
        return self


@unittest.skipUnless(_support.HAVE_IOX, "needs the iceoryx2 package")
class Serve(unittest.TestCase):
    def host(self, tag, **kw):
        h = fakehost.FakeHost(fakehost.unique_run(tag), **kw)
        self.hosts.append(h)
        return h

    def setUp(self):
        self.hosts = []

    def tearDown(self):
        for h in self.hosts:
            left = h.close()
            self.assertEqual(left, [], f"files the run's processes left: {left}")
            self.assertEqual(h.space.leftovers(), [])

    def fly(self, h, ticks, strict=True):
        """``ticks`` lockstep ticks (every command valid when ``strict``), then stop."""
        for _ in range(ticks):
            got = h.step()
            if strict:
                self.assertTrue(got and all(c is not None for c in got.values()), got)
        h.finish()
        h.send_stop()

    def test_a_lockstep_run_is_answered_tick_by_tick_and_the_state_comes_back(self):
        h = self.host("lock", n_uavs=2, per_agent=1, informed=(0,))
        seen = {0: [], 1: []}

        def controller(v):
            seen[v.uav].append((v.tick, v.t, v.incarnation, v.state.temp_target[0], v.state.stall_hist[3],
                                len(v.neighbours), v.informed))
            v.state.temp_target[0] = float(v.tick)
            v.state.stall_hist[3] = 10.0 + v.tick  # a tail: carried for the informed UAV only
            return Setpoints(18.0, 0.5, v.own.pos[2] + 1.0)

        t0 = time.monotonic_ns()
        agents = [Agent(h.space.run_id, [0], controller), Agent(h.space.run_id, [1], controller)]
        self.assertTrue(h.wait_hellos(10))
        self.fly(h, 20)
        for a in agents:
            a.join()
            self.assertIsNone(a.error)
        t1 = time.monotonic_ns()
        self.assertEqual(agents[0].result["ticks"], 20)
        self.assertEqual(agents[1].result["ended"], "stop")
        self.assertEqual((agents[0].result["agent"], agents[1].result["agent"]), (0, 1))
        for i in (0, 1):
            cmds = h.commands[i]
            self.assertEqual([c.tick for c in cmds], list(range(20)))
            for c in cmds:
                self.assertEqual((c.version, c.uav, c.incarnation, c.kind), (9, i, 0, wire.DYNAMICS_FIXED_WING))
                self.assertEqual((c.v_c, c.psi_c), (18.0, 0.5))
                self.assertTrue(t0 <= c.recv_stamp_ns <= c.send_stamp_ns <= t1)
            ticks = [s[0] for s in seen[i]]
            self.assertEqual(ticks, list(range(20)))
            self.assertTrue(all(math.isclose(s[1], 0.1 * s[0]) for s in seen[i]))
            # The state each controller wrote came back in the next view.
            self.assertEqual([s[3] for s in seen[i][1:]], [float(k) for k in range(19)])
            self.assertTrue(all(s[5] == 1 for s in seen[i]), "one neighbour in view")
        self.assertEqual([s[4] for s in seen[0][1:]], [10.0 + k for k in range(19)], "the informed UAV's tail")
        self.assertEqual({s[4] for s in seen[1]}, {0.0}, "an uninformed UAV's tail is not carried")
        self.assertEqual([s[6] for s in seen[0][:1] + seen[1][:1]], [True, False])
        self.assertIn("the host accepted the hello of incarnation 0", agents[0].log.getvalue())

    def test_an_agent_of_several_uavs_answers_every_view_in_order(self):
        h = self.host("multi", n_uavs=7, per_agent=3)
        order = []
        agents = [Agent(h.space.run_id, u, lambda v: (order.append(v.uav), level(v))[1])
                  for u in ([0, 1, 2], [3, 4, 5], [6])]
        self.assertTrue(h.wait_hellos(10))
        self.fly(h, 5)
        for a in agents:
            a.join()
            self.assertIsNone(a.error)
        self.assertEqual([a.result["agent"] for a in agents], [0, 1, 2])
        self.assertEqual(agents[1].result["commands"], 15)
        for i in range(7):
            self.assertEqual([c.tick for c in h.commands[i]], list(range(5)), i)
        self.assertEqual([u for u in order if 3 <= u <= 5][:6], [3, 4, 5, 3, 4, 5])
        self.assertEqual(h.rejections, [])

    def test_uavs_that_are_not_one_agents_are_refused_before_the_hello(self):
        h = self.host("pack", n_uavs=4, per_agent=2)
        for uavs, says in (([1], "UAV 1 is not a whole agent: run {} packs 2 UAVs per agent, and UAV 1's agent, "
                                 "agent 0, flies UAVs 0-1"),
                           ([1, 2], "UAVs 1-2 are not one agent's"),
                           ([9], "run {} has 4 UAVs (0-3): there is no UAV 9")):
            a = Agent(h.space.run_id, uavs).join()
            self.assertIsInstance(a.error, AgentError)
            self.assertIn(says.format(h.space.run_id), str(a.error))
        self.assertEqual(h.agents[0]["told"].verdict_seq, 0, "no hello was said")
        for bad in ([], [-1]):
            with self.assertRaises(AgentError):
                serve(h.space.run_id, bad, level)
        with self.assertRaisesRegex(AgentError, "invalid run id"):
            serve("a/b", [0], level)

    def test_a_host_of_another_protocol_version_is_refused(self):
        h = self.host("ver", version=7)
        a = Agent(h.space.run_id, [0]).join()
        self.assertIsInstance(a.error, AgentError)
        self.assertIn("speaks protocol version 7 and this agent 9", str(a.error))

    def test_a_refused_hello_raises_with_the_hosts_reason_and_text(self):
        h = self.host("refuse")
        a = Agent(h.space.run_id, [0])
        text = "agent 0 incarnation 0 is live already (one process per agent; a replacement says incarnation 1)"
        self.assertFalse(h.wait_hellos(1.0, refuse={0: ("taken", text)}))
        a.join()
        self.assertIsInstance(a.error, HelloRefused)
        self.assertEqual((a.error.reason, a.error.text, str(a.error), a.error.incarnation), ("taken", text, text, 0))

    def test_a_wrong_secret_or_incarnation_is_refused_and_the_right_ones_come_from_the_run(self):
        h = self.host("secret", expect=3)
        # Without the secret: refused without a verdict (a process that does not know the secret
        # must not change what the run's agents read); the agent gives up and says why.
        a = Agent(h.space.run_id, [0], secret="00" * 16, ready_timeout=0.5)
        h.wait_hellos(1.0)
        a.join()
        self.assertNotIsInstance(a.error, HelloRefused)
        self.assertIn("check the secret", str(a.error))
        a = Agent(h.space.run_id, [0], incarnation=2)
        h.wait_hellos(1.0)
        a.join()
        self.assertEqual(a.error.reason, "wrong-incarnation")
        self.assertIn("expects incarnation 3", a.error.text)
        # The secret from the environment (the file gone), the incarnation the host expects.
        os.remove(h.space.secret_path())
        os.environ[SECRET_ENV] = h.secret.hex()
        try:
            a = Agent(h.space.run_id, [0])
            self.assertTrue(h.wait_hellos(5))
        finally:
            del os.environ[SECRET_ENV]
        self.fly(h, 3)
        a.join()
        self.assertIsNone(a.error)
        self.assertEqual(a.result["incarnation"], 3)
        self.assertEqual({c.incarnation for c in h.commands[0]}, {3})

    def test_no_secret_anywhere_is_a_clear_error(self):
        h = self.host("nosecret")
        os.remove(h.space.secret_path())
        a = Agent(h.space.run_id, [0]).join()
        self.assertIsInstance(a.error, AgentError)
        self.assertIn(f"the run's secret {h.space.secret_path()}", str(a.error))

    def test_an_agent_the_host_takes_no_hello_from_says_its_status(self):
        h = self.host("nohello")
        h.agents[0]["status"], h.agents[0]["expect"] = wire.AGENT_LOST, wire.NO_INCARNATION
        h.write_agent(0)
        a = Agent(h.space.run_id, [0]).join()
        self.assertIsInstance(a.error, AgentError)
        self.assertIn("accepts no hello from agent 0 now (it is lost, incarnation 0)", str(a.error))

    def test_rejected_commands_come_back_to_on_reject(self):
        h = self.host("reject")
        got = []

        def controller(v):
            if v.tick == 3:
                return Setpoints(18.0, 0.0, v.own.pos[2] + 1000.0)
            if v.tick == 6:
                return Setpoints(math.nan, 0.0, v.own.pos[2])
            return level(v)

        a = Agent(h.space.run_id, [0], controller, on_reject=got.append)
        self.assertTrue(h.wait_hellos(5))
        self.fly(h, 10, strict=False)
        a.join()
        self.assertIsNone(a.error)
        self.assertEqual(a.result["rejections"], 2)
        self.assertEqual([(r.reason, r.uav, r.tick, r.field) for r in got],
                         [("out-of-limits", 0, 3, "h_c"), ("not-finite", 0, 6, "v_c")])
        z = h.rejections[0]["value"] - 1000.0
        self.assertEqual(got[0].limit, (z - 10.0, z + 10.0))
        self.assertTrue(math.isnan(got[1].value))
        self.assertIsNone(got[1].limit)
        self.assertEqual(str(got[1]), "not-finite, UAV 0, tick 6: v_c = nan")
        r = wire.AgentInfo.zeroed()
        wire.put_text(r.reject_reason, "out-of-limits")
        wire.put_text(r.reject_field, "h_c")
        r.reject_value, r.reject_tick, r.reject_has_limit = 1100.0, 12, 1
        r.reject_limit[0], r.reject_limit[1] = 90.0, 110.0
        from columba_agent.agent import _rejection
        self.assertEqual(str(_rejection(r, 1)), "out-of-limits, UAV 0, tick 12: h_c = 1100 not in [90, 110]")

    def test_the_default_on_reject_prints_a_line(self):
        h = self.host("rejectlog")
        a = Agent(h.space.run_id, [0], lambda v: Setpoints(99.0, 0.0, v.own.pos[2]) if v.tick == 1 else level(v))
        self.assertTrue(h.wait_hellos(5))
        self.fly(h, 4, strict=False)
        a.join()
        self.assertIn("columba-agent: the host rejected a command: out-of-limits, UAV 0, tick 1: v_c = 99 not in "
                      "[12, 25]", a.log.getvalue())

    def test_a_host_gone_before_its_verdict_raises_host_gone(self):
        dead = subprocess.Popen(["true"])
        dead.wait()
        h = self.host("gone", host_pid=dead.pid)
        a = Agent(h.space.run_id, [0])
        h.wait_hellos(1.0)
        a.join(5)
        self.assertIsInstance(a.error, HostGone)
        self.assertIn(f"the host of run {h.space.run_id} (pid {dead.pid}) is gone", str(a.error))

    def test_a_host_that_dies_mid_run_raises_host_gone(self):
        run = fakehost.unique_run("killed")
        host = subprocess.Popen(
            [sys.executable, os.path.join(_support.HERE, "fakehost.py"), "--run", run, "--ticks", "5", "--die"],
            stdout=subprocess.PIPE, text=True, env=_support.subprocess_env())
        try:
            self.assertEqual(host.stdout.readline().strip(), "ready")
            a = Agent(run, [0])
            self.assertEqual(host.stdout.readline().strip(), "flew")
            self.assertEqual(host.wait(10), 9)
            a.join(5)
            self.assertIsInstance(a.error, HostGone)
            self.assertIn(f"(pid {host.pid}) is gone", str(a.error))
        finally:
            if host.poll() is None:
                host.kill()
                host.wait()
            host.stdout.close()
            fakehost.remove_run_files(RunSpace(run))

    def test_the_newest_of_several_waiting_batches_is_answered(self):
        h = self.host("newest", view_buffer=2)
        a = Agent(h.space.run_id, [0])
        # A host that sends views before it writes its verdict: the views say the hello was taken.
        self.assertTrue(h.wait_hellos(5, tell=False))
        h.send_views(0)
        h.send_views(1)
        got = h.collect(1, timeout=5)
        self.assertIsNotNone(got.get(0))
        self.assertEqual([c.tick for c in h.commands[0]], [1])
        h.finish()
        h.send_stop()
        a.join()
        self.assertEqual((a.result["ticks"], a.result["skipped"]), (1, 1))

    def test_a_point_mass_run_takes_a_force(self):
        h = self.host("pm", dynamics=wire.DYNAMICS_POINT_MASS)
        a = Agent(h.space.run_id, [0], lambda v: Force(1.0, 2.0, 3.0) if v.tick % 2 else (0.5, -0.5, 0.0))
        self.assertTrue(h.wait_hellos(5))
        self.fly(h, 4)
        a.join()
        self.assertIsNone(a.error)
        cmds = h.commands[0]
        self.assertEqual({c.kind for c in cmds}, {wire.DYNAMICS_POINT_MASS})
        self.assertEqual([tuple(c.u) for c in cmds], [(0.5, -0.5, 0.0), (1.0, 2.0, 3.0)] * 2)
        self.assertEqual(tuple(cmds[1].force), (1.0, 2.0, 3.0))

    def test_a_controller_error_ends_serve_and_releases_everything(self):
        h = self.host("err", dynamics=wire.DYNAMICS_POINT_MASS)
        a = Agent(h.space.run_id, [0], level)
        self.assertTrue(h.wait_hellos(5))
        h.send_views(0)
        a.join()
        self.assertIsInstance(a.error, TypeError)
        self.assertIn("the run flies point masses", str(a.error))
        h2 = self.host("err2")

        def boom(v):
            raise ValueError("the controller's own bug")

        a = Agent(h2.space.run_id, [0], boom)
        self.assertTrue(h2.wait_hellos(5))
        h2.send_views(0)
        a.join()
        self.assertIsInstance(a.error, ValueError)

    def test_a_view_kept_past_its_tick_still_holds_its_tick(self):
        h = self.host("snap")
        kept = []

        def controller(v):
            kept.append(v)
            return level(v)

        a = Agent(h.space.run_id, [0], controller)
        self.assertTrue(h.wait_hellos(5))
        self.fly(h, 6)
        a.join()
        xs = [v.own.pos[0] for v in kept]
        self.assertEqual([v.tick for v in kept], list(range(6)))
        self.assertEqual(len(set(xs)), 6, f"each view its own tick's: {xs}")
        self.assertEqual(kept[0].params.t_h, 2.0)

    def test_an_agent_declared_lost_or_a_finished_run_ends_it(self):
        h = self.host("lost")
        a = Agent(h.space.run_id, [0])
        self.assertTrue(h.wait_hellos(5))
        self.fly_one(h)
        h.agents[0]["status"] = wire.AGENT_LOST
        h.write_agent(0)
        a.join(5)
        self.assertIsInstance(a.error, AgentLost)
        self.assertEqual(str(a.error), "the host declared agent 0 (incarnation 0) lost (lost): a new process says the "
                                       "hello of incarnation 1")
        h3 = self.host("replaced")
        a = Agent(h3.space.run_id, [0])
        self.assertTrue(h3.wait_hellos(5))
        self.fly_one(h3)
        h3.agents[0]["incarnation"] = 1
        h3.write_agent(0)
        a.join(5)
        self.assertIsInstance(a.error, AgentLost)
        self.assertIn("agent 0 (incarnation 0) was replaced: the host flies its incarnation 1 now", str(a.error))
        h2 = self.host("finished")
        a = Agent(h2.space.run_id, [0])
        self.assertTrue(h2.wait_hellos(5))
        self.fly_one(h2)
        h2.finish()
        a.join(5)
        self.assertIsNone(a.error)
        self.assertEqual(a.result["ended"], "finished")

    def fly_one(self, h):
        got = h.step()
        self.assertIsNotNone(got.get(0))

    def test_the_info_board_reads_back_as_json(self):
        h = self.host("info", n_uavs=5, per_agent=2)
        h.verdict(1, 2, 0, wire.VERDICT_REFUSED, "wrong-secret", "no secret")
        from columba_agent import info

        d = info.read(h.space.run_id)
        self.assertEqual((d["run"]["version"], d["run"]["n_uavs"], d["run"]["uavs_per_agent"]), (9, 5, 2))
        self.assertEqual((d["run"]["run_id"], d["run"]["scenario"], d["run"]["mode"]), (h.space.run_id, "fake", "lockstep"))
        self.assertEqual([a["uavs"] for a in d["agents"]], [[0, 1], [2, 3], [4, 4]])
        self.assertEqual(d["agents"][1]["verdict"]["reason"], "wrong-secret")
        self.assertEqual(d["agents"][0]["expect_incarnation"], 0)
        out = subprocess.run([sys.executable, "-m", "columba_agent.runinfo", "--run", h.space.run_id, "--agent", "2"],
                             capture_output=True, text=True, env=_support.subprocess_env(), check=True).stdout
        import json

        self.assertEqual(json.loads(out)["agents"][0]["status"], "starting")

    def test_no_host_is_a_clear_error(self):
        run = fakehost.unique_run("none")
        a = Agent(run, [0], ready_timeout=0.3).join()
        self.assertIsInstance(a.error, AgentError)
        self.assertIn(f"no host has started run {run}", str(a.error))
        self.assertEqual(RunSpace(run).leftovers(), [], "an agent creates nothing before its host")


if __name__ == "__main__":
    unittest.main()
