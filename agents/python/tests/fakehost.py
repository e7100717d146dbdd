"""A host written in Python for the tests: it claims a run like `columba host` (root, lock, secret),
creates the info blackboard and every agent's services with the host's limits, judges hellos,
publishes view batches of a small made-up world, validates the commands (docs/wire.md,
Validation), writes verdicts and rejections into the info board, and removes every file at the end.
"""
from __future__ import annotations

import ctypes
import fcntl
import math
import os
import shutil
import time
from typing import Dict, List, Optional

import iceoryx2 as iox

from columba_agent import wire
from columba_agent.info import config
from columba_agent.space import LOCK_FILE, SECRET_FILE, RunSpace

_MAGIC = 0


def unique_run(tag: str) -> str:
    """A run id no other test (or process) uses."""
    global _MAGIC
    _MAGIC += 1
    return f"py{tag}-{os.getpid():x}-{_MAGIC}"[:24]


def shm_leftovers(space: RunSpace) -> List[str]:
    """Every file of the run still on disk: `/dev/shm/<prefix>*` and everything under the root."""
    out = [p for p in space.leftovers() if p != space.root_dir]
    for dirpath, dirnames, filenames in os.walk(space.root_dir):
        out.extend(os.path.join(dirpath, f) for f in filenames)
    return out


def remove_run_files(space: RunSpace) -> None:
    if os.path.isdir(space.root_dir) and not os.path.islink(space.root_dir):
        shutil.rmtree(space.root_dir, ignore_errors=True)
    for p in space.leftovers():
        try:
            os.remove(p)
        except OSError:
            pass


class FakeHost:
    """A host of ``n_uavs`` UAVs, ``per_agent`` per agent. UAV ``i`` starts at (−100 + 30·i, 20·i,
    100) heading east at 16 m/s; the informed UAVs know the target (2000, 0, 100). One cylinder
    (radius 30) stands at (300, 0)."""

    def __init__(
        self,
        run_id: str,
        n_uavs: int = 1,
        per_agent: int = 1,
        dynamics: int = wire.DYNAMICS_FIXED_WING,
        informed=(0,),
        expect: int = 0,
        version: int = wire.WIRE_VERSION,
        host_pid: Optional[int] = None,
        view_buffer: int = 1,
        write_run: bool = True,
    ):
        self.space = RunSpace(run_id)
        self.n_uavs, self.per_agent = n_uavs, per_agent
        self.n_agents = (n_uavs + per_agent - 1) // per_agent
        self.dynamics = dynamics
        self.informed = set(informed)
        self.tick_no = 0
        self._claim()
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new("columba-host"))
            .config(config(self.space))
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        sn = iox.ServiceName.new
        b = self.node.service_builder(sn(self.space.info_service())).blackboard_creator(ctypes.c_uint64)
        b = b.max_readers(self.n_agents + 8).max_nodes(1 + 2 * self.n_agents + 8)
        b = b.add(ctypes.c_uint64(wire.INFO_RUN_KEY), wire.RunInfo())
        for a in range(self.n_agents):
            b = b.add(ctypes.c_uint64(wire.INFO_AGENT_KEY0 + a), wire.AgentInfo.zeroed())
        self.board = b.create()
        self.writer = self.board.writer_builder().create()
        self.run_entry = self.writer.entry(ctypes.c_uint64(wire.INFO_RUN_KEY), wire.RunInfo)
        self.agent_entries = [
            self.writer.entry(ctypes.c_uint64(wire.INFO_AGENT_KEY0 + a), wire.AgentInfo) for a in range(self.n_agents)
        ]
        self.ports: List[Dict] = []
        for a in range(self.n_agents):
            k = len(self.uavs(a))
            view = (
                self.node.service_builder(sn(self.space.view_service(a)))
                .publish_subscribe(iox.Slice[wire.ViewWord])
                .max_publishers(1).max_subscribers(1).max_nodes(4).history_size(0)
                .subscriber_max_buffer_size(view_buffer).subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(True).create()
            )
            cmd = (
                self.node.service_builder(sn(self.space.cmd_service(a)))
                .publish_subscribe(iox.Slice[wire.CommandWord])
                .max_publishers(1).max_subscribers(1).max_nodes(4).history_size(0)
                .subscriber_max_buffer_size(2).subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(True).create()
            )
            wake = (
                self.node.service_builder(sn(self.space.wake_service(a))).event()
                .max_notifiers(2).max_listeners(1).max_nodes(4).event_id_max_value(15).create()
            )
            done = (
                self.node.service_builder(sn(self.space.done_service(a))).event()
                .max_notifiers(2).max_listeners(1).max_nodes(4).event_id_max_value(15).create()
            )
            self.ports.append({
                "services": [view, cmd, wake, done],
                "pub": view.publisher_builder().initial_max_slice_len(wire.view_batch_words(k)).create(),
                "sub": cmd.subscriber_builder().create(),
                "wake": wake.notifier_builder().create(),
                "done": done.listener_builder().create(),
            })
        # The world.
        self.pos = [[-100.0 + 30.0 * i, 20.0 * i, 100.0] for i in range(n_uavs)]
        self.vel = [[16.0, 0.0, 0.0] for _ in range(n_uavs)]
        self.heading = [0.0] * n_uavs
        self.speed = [16.0] * n_uavs
        self.states = [wire.ControllerState.initial() for _ in range(n_uavs)]
        self.commands: Dict[int, List[wire.Command]] = {}
        self.rejections: List[dict] = []
        self.agents = [
            {"status": wire.AGENT_STARTING, "incarnation": expect, "expect": expect, "told": wire.AgentInfo.zeroed(),
             "hello": set()}
            for _ in range(self.n_agents)
        ]
        self.run = wire.RunInfo()
        self.run.version = version
        self.run.n_uavs, self.run.n_agents, self.run.uavs_per_agent = n_uavs, self.n_agents, per_agent
        self.run.dt_ctrl = 0.1
        self.run.host_pid = os.getpid() if host_pid is None else host_pid
        self.run.tick_timeout_ms, self.run.ready_timeout_ms = 2000, 30000
        wire.put_text(self.run.run_id, run_id)
        wire.put_text(self.run.scenario, "fake")
        if write_run:
            self.announce()

    # --- The claim ---

    def _claim(self) -> None:
        s = self.space
        os.mkdir(s.root_dir, 0o700)
        self._lock = open(os.path.join(s.root_dir, LOCK_FILE), "w")
        fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        self.secret = os.urandom(16)
        fd = os.open(os.path.join(s.root_dir, SECRET_FILE), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        os.write(fd, (self.secret.hex() + "\n").encode())
        os.close(fd)

    def uavs(self, a: int) -> List[int]:
        return list(range(a * self.per_agent, min((a + 1) * self.per_agent, self.n_uavs)))

    # --- The info board ---

    def announce(self) -> None:
        self.run_entry.update_with_copy(self.run)
        for a in range(self.n_agents):
            self.write_agent(a)

    def write_agent(self, a: int) -> None:
        s = self.agents[a]
        t = s["told"]
        t.agent, t.first_uav, t.n_uavs = a, self.uavs(a)[0], len(self.uavs(a))
        t.status, t.incarnation = s["status"], s["incarnation"]
        t.expect_incarnation = s["expect"]
        self.agent_entries[a].update_with_copy(t)

    def verdict(self, a: int, uav: int, inc: int, verdict: int, reason: str, text: str) -> None:
        if not getattr(self, "tell", True):
            return
        t = self.agents[a]["told"]
        t.verdict_seq = (t.verdict_seq + 1) % (1 << 32)
        t.verdict, t.verdict_uav, t.verdict_incarnation = verdict, uav, inc
        wire.put_text(t.verdict_reason, reason)
        wire.put_text(t.verdict_text, text)
        self.write_agent(a)

    def tell_reject(self, a: int, d: dict) -> None:
        t = self.agents[a]["told"]
        t.rejected += 1
        t.reject_tick, t.reject_uav, t.reject_value = d["tick"], d["uav"], d["value"]
        t.reject_has_limit = 1 if d["limit"] is not None else 0
        t.reject_limit[0], t.reject_limit[1] = d["limit"] if d["limit"] is not None else (0.0, 0.0)
        wire.put_text(t.reject_reason, d["reason"])
        wire.put_text(t.reject_field, d["field"])
        self.write_agent(a)

    # --- Receiving ---

    def _batches(self, a: int) -> List[bytearray]:
        out = []
        sub = self.ports[a]["sub"]
        while True:
            s = sub.receive()
            if s is None:
                return out
            n = s.header.number_of_elements * 8
            buf = bytearray(n)
            ctypes.memmove((ctypes.c_char * n).from_buffer(buf), s.payload_ptr, n)
            s.delete()
            out.append(buf)

    def _wait(self, a: int, timeout: float) -> None:
        self.ports[a]["done"].timed_wait(iox.Duration.from_secs_f64(timeout))
        while self.ports[a]["done"].try_wait():
            pass

    def wait_hellos(self, timeout: float = 10.0, refuse: Optional[Dict[int, tuple]] = None, tell: bool = True) -> bool:
        """Judges hellos until every agent is live (True) or ``timeout`` (False). ``refuse``:
        agent → (reason, text) to refuse its hellos with; ``tell``: write the verdicts (a host
        slow to write them: False)."""
        refuse = refuse or {}
        self.tell = tell
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for a in range(self.n_agents):
                for buf in self._batches(a):
                    head, cmds = wire.read_command_batch(buf, len(self.uavs(a)))
                    for c in cmds:
                        self._judge_hello(a, c, refuse.get(a))
            if all(s["status"] == wire.AGENT_LIVE for s in self.agents):
                return True
            for a in range(self.n_agents):
                self._wait(a, 0.01)
        return False

    def _judge_hello(self, a: int, c: wire.Command, refusal) -> None:
        s = self.agents[a]
        if c.tick != wire.READY_TICK:
            return
        why = None
        if c.version != wire.WIRE_VERSION:
            why = ("version", f"a hello of another protocol version: this host speaks {wire.WIRE_VERSION}")
        elif (c.recv_stamp_ns, c.send_stamp_ns) != wire.secret_stamps(self.secret):
            why = ("wrong-secret", "the hello does not carry the run's secret")
        elif c.uav not in self.uavs(a):
            why = ("not-its-uav", f"UAV {c.uav} is not agent {a}'s")
        elif c.incarnation != s["expect"]:
            why = ("wrong-incarnation", f"a hello of incarnation {c.incarnation}: the host expects incarnation {s['expect']} of agent {a}")
        elif refusal is not None:
            why = refusal
        if why is not None:
            # Like the host: a hello without the secret gets no verdict.
            if why[0] != "wrong-secret":
                self.verdict(a, c.uav, c.incarnation, wire.VERDICT_REFUSED, why[0], why[1])
            return
        s["hello"].add(c.uav)
        if s["hello"] >= set(self.uavs(a)):
            s["status"], s["incarnation"] = wire.AGENT_LIVE, c.incarnation
            s["expect"] = c.incarnation + 1
            self.verdict(a, self.uavs(a)[0], c.incarnation, wire.VERDICT_ACCEPTED, "",
                         f"agent {a} incarnation {c.incarnation}: every UAV said hello; the agent is live")

    # --- Ticks ---

    def view(self, i: int, tick: int) -> wire.View:
        v = wire.View()
        v.version, v.uav, v.tick, v.t = wire.WIRE_VERSION, i, tick, tick * 0.1
        a = i // self.per_agent
        v.incarnation = self.agents[a]["incarnation"]
        self._body(v.own, i)
        op = v.own_params
        op.v_min, op.v_max, op.turn_rate, op.climb_max, op.r_sense = 12.0, 25.0, 0.6, 5.0, 150.0
        op.target[0], op.target[1], op.target[2] = 2000.0, 0.0, 100.0
        op.informed = 1 if i in self.informed else 0
        op.rank = 1 if i in self.informed else 2
        p = v.params
        p.mass, p.damping, p.t_c, p.t_h, p.r_desire, p.r_comm, p.r_safe = 1.0, 0.5, 2.0, 2.0, 40.0, 250.0, 25.0
        p.v_ref, p.h_ref, p.dt_ctrl, p.ft_max = 18.0, 100.0, 0.1, 3.0
        p.dynamics = self.dynamics
        p.stall_ticks = 100
        ctypes.memmove(ctypes.addressof(v.state), ctypes.addressof(self.states[i]), wire.STATE_ALL)
        if not op.informed:
            ctypes.memset(ctypes.addressof(v.state) + wire.STATE_HEAD, 0, wire.STATE_ALL - wire.STATE_HEAD)
        others = sorted(
            (j for j in range(self.n_uavs) if j != i),
            key=lambda j: (math.dist(self.pos[i][:2], self.pos[j][:2]), j),
        )
        others = [j for j in others if math.dist(self.pos[i][:2], self.pos[j][:2]) <= 250.0][: wire.MAX_NEIGHBOURS]
        for k, j in enumerate(others):
            self._body(v.neighbours[k], j)
        v.n_neighbours = len(others)
        d = math.hypot(self.pos[i][0] - 300.0, self.pos[i][1]) - 30.0
        if d <= op.r_sense:
            o = v.obstacles[0]
            o.id, o.kind = 0, wire.OBSTACLE_CYLINDER
            o.a[0], o.a[1], o.b[0], o.b[1] = 300.0, 0.0, 30.0, 200.0
            v.n_obstacles = 1
        return v

    def _body(self, b: wire.Body, i: int) -> None:
        b.id, b.rank = i, 1 if i in self.informed else 2
        b.flags = wire.FLAG_INFORMED if i in self.informed else 0
        for k in range(3):
            b.pos[k], b.vel[k] = self.pos[i][k], self.vel[i][k]
        b.speed, b.heading = self.speed[i], self.heading[i]

    def send_views(self, tick: int, agents=None) -> None:
        for a in range(self.n_agents) if agents is None else agents:
            if self.agents[a]["status"] != wire.AGENT_LIVE:
                continue
            self._publish(a, lambda w: [w.push(self.view(i, tick)) for i in self.uavs(a)])

    def _publish(self, a: int, fill) -> None:
        p = self.ports[a]
        k = len(self.uavs(a))
        words = wire.view_batch_words(k)
        sample = p["pub"].loan_slice_uninit(words)
        buf = (ctypes.c_char * (words * 8)).from_address(sample.payload_ptr)
        w = wire.ViewBatchWriter(buf, a)
        fill(w)
        w.finish(time.monotonic_ns())
        sample.assume_init().send()
        p["wake"].notify()

    def send_stop(self) -> None:
        for a in range(self.n_agents):
            self._publish(a, lambda w: None)

    def collect(self, tick: int, timeout: float = 5.0) -> Dict[int, wire.Command]:
        """Waits for every live UAV's command of ``tick``; judges and applies them."""
        want = {i for a in range(self.n_agents) if self.agents[a]["status"] == wire.AGENT_LIVE for i in self.uavs(a)}
        got: Dict[int, wire.Command] = {}
        deadline = time.monotonic() + timeout
        while want - set(got) and time.monotonic() < deadline:
            for a in range(self.n_agents):
                for buf in self._batches(a):
                    head, cmds = wire.read_command_batch(buf, len(self.uavs(a)))
                    for slot, c in enumerate(cmds):
                        c = wire.Command.from_buffer_copy(c)
                        if self._judge(a, slot, c, tick):
                            got[c.uav] = c
                        elif c.tick == tick:
                            got.setdefault(c.uav, None)
            if want - set(got):
                for a in range(self.n_agents):
                    self._wait(a, 0.005)
        for i, c in got.items():
            if c is not None:
                self.commands.setdefault(i, []).append(c)
                self._apply(i, c)
        return got

    def _judge(self, a: int, slot: int, c: wire.Command, tick: int) -> bool:
        reason = field = limit = None
        value = 0.0
        s = self.agents[a]
        if c.version != wire.WIRE_VERSION:
            reason, field, value, limit = "version", "version", c.version, (8.0, 8.0)
        elif c.uav != self.uavs(a)[slot]:
            reason, field, value = "wrong-uav", "uav", c.uav
        elif c.incarnation != s["incarnation"]:
            reason, field, value, limit = "old-incarnation", "incarnation", c.incarnation, (s["incarnation"],) * 2
        elif c.tick != tick:
            reason, field, value, limit = "wrong-tick", "tick", c.tick, (tick, tick)
        else:
            nf = wire.not_finite(c)
            if nf is not None:
                reason, (field, value) = "not-finite", nf
            else:
                i = c.uav
                ol = wire.out_of_limits(c, self.view_own_params(i), self.pos[i][2], 2.0)
                if ol is not None:
                    reason, (field, value, limit) = "out-of-limits", ol
        if reason is None:
            return True
        d = {"reason": reason, "uav": c.uav, "agent": a, "tick": tick, "field": field, "value": float(value),
             "limit": None if limit is None else (float(limit[0]), float(limit[1]))}
        self.rejections.append(d)
        self.tell_reject(a, d)
        return False

    def view_own_params(self, i: int) -> wire.OwnParams:
        return self.view(i, 0).own_params

    def _apply(self, i: int, c: wire.Command) -> None:
        dt = 0.1
        ctypes.memmove(ctypes.addressof(self.states[i]), ctypes.addressof(c.state), wire.STATE_ALL)
        if c.kind == wire.DYNAMICS_POINT_MASS:
            for k in range(3):
                self.vel[i][k] += (c.u[k] - 0.5 * self.vel[i][k]) * dt
            self.speed[i] = math.hypot(self.vel[i][0], self.vel[i][1])
            self.heading[i] = math.atan2(self.vel[i][1], self.vel[i][0])
        else:
            self.speed[i] += (c.v_c - self.speed[i]) * min(1.0, dt / 5.0)
            turn = math.remainder(c.psi_c - self.heading[i], math.tau)
            self.heading[i] = math.remainder(self.heading[i] + max(-0.06, min(0.06, turn)), math.tau)
            climb = max(-5.0, min(5.0, (c.h_c - self.pos[i][2]) / 2.0))
            self.vel[i] = [self.speed[i] * math.cos(self.heading[i]), self.speed[i] * math.sin(self.heading[i]), climb]
        for k in range(3):
            self.pos[i][k] += self.vel[i][k] * dt

    def step(self, timeout: float = 5.0) -> Dict[int, wire.Command]:
        """One lockstep tick: views out, commands in."""
        tick = self.tick_no
        self.send_views(tick)
        got = self.collect(tick, timeout)
        self.tick_no += 1
        return got

    # --- The end ---

    def finish(self) -> None:
        for a in range(self.n_agents):
            self.agents[a]["status"] = wire.AGENT_FINISHED
            self.agents[a]["expect"] = wire.NO_INCARNATION
            self.write_agent(a)

    def close(self) -> List[str]:
        """Drops every port, the services and the node, and removes the run's files; returns the
        files iceoryx2 left that it should not have (any but its management file, once every
        process of the run released its resources), before they were removed."""
        for p in self.ports:
            for name in ("pub", "sub", "wake", "done"):
                p[name].delete()
            p["services"] = None
        self.ports = []
        self.run_entry = None
        self.agent_entries = []
        self.writer.delete()
        self.board.delete()
        self.writer = self.board = None
        self.node = None
        expected = {os.path.join(self.space.root_dir, LOCK_FILE), os.path.join(self.space.root_dir, SECRET_FILE)}
        left = [p for p in shm_leftovers(self.space) if p not in expected and not p.endswith(".global_mgmt")]
        self._lock.close()
        remove_run_files(self.space)
        return left


def main(argv=None) -> int:
    """A fake host as a process of its own: ``python fakehost.py --run RUN --ticks T [--die]``
    says ``ready`` on stdout once its services exist, flies T ticks once the agents said hello,
    then stops them, or with --die exits at once without releasing anything (as if killed)."""
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--uavs", type=int, default=1)
    p.add_argument("--ticks", type=int, default=10)
    p.add_argument("--die", action="store_true")
    args = p.parse_args(argv)
    h = FakeHost(args.run, n_uavs=args.uavs)
    print("ready", flush=True)
    if not h.wait_hellos(20):
        print("no hello", flush=True)
        h.close()
        return 1
    for _ in range(args.ticks):
        h.step()
    print("flew", flush=True)
    if args.die:
        os._exit(9)
    h.finish()
    h.send_stop()
    time.sleep(0.2)
    h.close()
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
