"""Fly the UAVs of one Columba agent from Python: :func:`serve`.

The agent opens its run's services over iceoryx2 shared memory, says its hello, waits for the
host's verdict on the run's info blackboard, then answers every view batch with a command batch
until the host says stop (docs/wire.md, "Tick protocol"; docs/python.md).

A controller is a function of one UAV's view::

    def controller(view: ViewRef) -> Setpoints | tuple:
        ...

It returns :class:`Setpoints` in a fixed-wing run (``view.params.dynamics`` 0) and a force
``(ux, uy, uz)`` in newtons (a :class:`Force` or any 3-sequence of numbers) in a point-mass run
(dynamics 1). It may update ``view.state``, the :class:`~columba_agent.wire.ControllerState` that
goes into the command and comes back in the next view: everything that persists between ticks
belongs there (the host echoes it, so a restarted agent resumes where its predecessor left).
"""
from __future__ import annotations

import ctypes
import math
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple, Union

from . import wire
from .errors import AgentError
from .info import InfoError, InfoReader, config, error_name, iceoryx2, wait_run
from .space import SECRET_ENV, RunSpace

__all__ = [
    "AgentError",
    "AgentLost",
    "Force",
    "HelloRefused",
    "HostGone",
    "PortsTaken",
    "Rejection",
    "Setpoints",
    "ViewRef",
    "serve",
]

#: How long one wait on the wake-up listener lasts before the agent looks after its host.
WAIT_SLICE = 0.1
#: A service of another payload type for this long is another protocol's (not one being made).
OTHER_PROTOCOL_AFTER = 0.5
#: How long a port found taken is tried again (a dead predecessor's is freed meanwhile).
PORT_RETRY = 1.0


# --- Errors ---------------------------------------------------------------------------------


class HelloRefused(AgentError):
    """The host refused the hello: ``reason`` is its name (``version``, ``wrong-secret``,
    ``wrong-incarnation``, ``not-its-uav``, ``taken``, ``restarts-exhausted``), ``text`` the host's
    sentence (the exception's message)."""

    def __init__(self, reason: str, text: str, incarnation: int):
        super().__init__(text or f"the host refused the hello ({reason})")
        self.reason = reason
        self.text = text
        self.incarnation = incarnation


class HostGone(AgentError):
    """The run's host process is gone."""


class PortsTaken(AgentError):
    """Another process holds one of the agent's ports (a second agent of these UAVs)."""


class AgentLost(AgentError):
    """The host declared this agent lost, or a newer incarnation replaced it."""


# --- What a controller sees and returns -----------------------------------------------------


class Setpoints(NamedTuple):
    """A fixed-wing command: speed ``v_c`` (m/s, within ``[v_min, v_max]``), heading ``psi_c``
    (rad, within ``[-pi, pi]``) and altitude ``h_c`` (m, within ``climb_max * max(t_h, tau_a +
    tau_b)`` of the UAV's height ``own.pos[2]``); the host rejects anything else.

    ``force`` is the summed force Σf the controller computed (N), a control-effort metric the
    host records but does not act on; ``activated`` says a temporary target was chosen at this
    tick; ``overridden`` holds the ``OVERRIDE_*`` bits of setpoints a safety rule replaced.
    """

    v_c: float
    psi_c: float
    h_c: float
    force: Optional[Sequence[float]] = None
    activated: bool = False
    overridden: int = 0


class Force(NamedTuple):
    """A point-mass command: the input force u (N)."""

    x: float
    y: float
    z: float


class ViewRef:
    """One UAV's view of a tick, as its controller reads it.

    Attributes (treat all but ``state`` as read-only; they are this tick's snapshot, in the
    agent's own copy of the view batch):

    - ``tick`` (int), ``t`` (simulated s), ``uav`` (id), ``incarnation``
    - ``params``: :class:`~columba_agent.wire.ControllerParams`, the model parameters
      (``dynamics``: 0 fixed wing, 1 point mass; ``t_h``, ``r_safe``, ``dt_ctrl``, ...)
    - ``own``: :class:`~columba_agent.wire.Body` (``pos``, ``vel``, ``speed``, ``heading``, ...)
    - ``own_params``: :class:`~columba_agent.wire.OwnParams` (``v_min``, ``v_max``,
      ``turn_rate``, ``climb_max``, ``r_sense``, ``target``, ``informed``, ``rank``)
    - ``state``: :class:`~columba_agent.wire.ControllerState`, writable: it goes into the command
      and comes back in the next view (an uninformed UAV's tail, ``stall_hist`` and
      ``sensed_prev``, is not carried: it reads zero)
    - ``neighbours``, ``extra_leaders``: sequences of :class:`~columba_agent.wire.Body`
      (nearest first; leaders carry ``FLAG_LEADER``, lost UAVs ``FLAG_LOST``)
    - ``obstacles``: a sequence of :class:`~columba_agent.wire.ObstacleWire` within
      ``own_params.r_sense``, nearest first
    """

    __slots__ = (
        "tick", "t", "uav", "incarnation", "params", "own", "own_params", "state",
        "neighbours", "extra_leaders", "obstacles",
    )

    def __init__(self, tick, t, uav, incarnation, params, own, own_params, state, neighbours, extra_leaders, obstacles):
        self.tick = tick
        self.t = t
        self.uav = uav
        self.incarnation = incarnation
        self.params = params
        self.own = own
        self.own_params = own_params
        self.state = state
        self.neighbours = neighbours
        self.extra_leaders = extra_leaders
        self.obstacles = obstacles

    @property
    def informed(self) -> bool:
        """Whether the UAV knows the mission target (``own_params.target``)."""
        return self.own_params.informed != 0

    def __repr__(self) -> str:
        return (
            f"ViewRef(uav={self.uav}, tick={self.tick}, t={self.t:g}, neighbours={len(self.neighbours)}, "
            f"extra_leaders={len(self.extra_leaders)}, obstacles={len(self.obstacles)})"
        )


def _num(x: float) -> str:
    if math.isfinite(x) and x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


@dataclass(frozen=True)
class Rejection:
    """A command the host rejected (the last one, when ``count`` > 1 were since the last look):
    the reason (``not-finite``, ``out-of-limits``, ``wrong-tick``, ...), the UAV, the host's tick,
    the field, its value and the range ``(lo, hi)`` it had to be in (None for a value without
    one, such as a NaN)."""

    reason: str
    uav: int
    tick: int
    field: str
    value: float
    limit: Optional[Tuple[float, float]]
    count: int = 1

    def __str__(self) -> str:
        s = f"{self.reason}, UAV {self.uav}, tick {self.tick}: {self.field} = {_num(self.value)}"
        if self.limit is not None:
            lo, hi = self.limit
            s += f", expected {_num(lo)}" if lo == hi else f" not in [{_num(lo)}, {_num(hi)}]"
        if self.count > 1:
            s += f" ({self.count} rejections since the last one reported)"
        return s


def _rejection(info: wire.AgentInfo, count: int) -> Rejection:
    limit = (info.reject_limit[0], info.reject_limit[1]) if info.reject_has_limit == 1 else None
    return Rejection(
        wire.text(info.reject_reason), info.reject_uav, info.reject_tick, wire.text(info.reject_field),
        info.reject_value, limit, count,
    )


# --- Start-up -------------------------------------------------------------------------------


def _range_text(uavs: Sequence[int]) -> str:
    if not uavs:
        return "none"
    if len(uavs) == 1:
        return str(uavs[0])
    if list(uavs) == list(range(uavs[0], uavs[-1] + 1)):
        return f"{uavs[0]}-{uavs[-1]}"
    return ", ".join(str(u) for u in uavs)


def _secret(space: RunSpace, secret) -> bytes:
    if secret is not None:
        try:
            return wire.parse_secret(secret)
        except ValueError as e:
            raise AgentError(f"the secret given: {e}") from None
    env = os.environ.get(SECRET_ENV)
    if env:
        try:
            return wire.parse_secret(env)
        except ValueError:
            raise AgentError(f"{SECRET_ENV} is not a run secret (32 hex digits)") from None
    try:
        return space.read_secret()
    except (OSError, ValueError) as e:
        raise AgentError(str(e)) from None


def _host_alive(pid: int) -> bool:
    if pid <= 0:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class _Agent:
    """The ports of one agent and its loop; :meth:`close` drops them, the node last."""

    def __init__(self, space: RunSpace, uavs: List[int], log, stopped: Callable[[], bool]):
        self.iox = iceoryx2()
        self.space = space
        self.uavs = uavs
        self.log = log
        self.stopped = stopped
        self.node = None
        self.info: Optional[InfoReader] = None
        self.sub = self.pub = self.listener = self.notifier = None
        self.services: List[Any] = []
        self.agent = -1
        self.run: Optional[wire.RunInfo] = None
        self.incarnation = 0
        self.rejected = 0

    # The node and the info board.

    def _node(self, name: str):
        iox = self.iox
        try:
            return (
                iox.NodeBuilder.new()
                .name(iox.NodeName.new(name))
                .config(config(self.space))
                .signal_handling_mode(iox.SignalHandlingMode.Disabled)
                .create(iox.ServiceType.Ipc)
            )
        except iox.NodeCreationFailure as e:
            raise AgentError(f"creating the node {name} of run {self.space.run_id}: {error_name(e)}") from None

    def _open_info(self, node, deadline: float) -> InfoReader:
        """The run's info board; retried until ``deadline`` (the host may be creating it)."""
        while True:
            try:
                return InfoReader(node, self.space)
            except InfoError as e:
                if time.monotonic() < deadline and not self.stopped():
                    time.sleep(0.02)
                    continue
                if e.kind == "DoesNotExist":
                    raise InfoError(
                        f"run {self.space.run_id} has no info blackboard ({self.space.info_service()}): its host is "
                        "not running yet, or is of a release without one",
                        e.kind,
                    ) from None
                raise

    def start(self, deadline: float) -> None:
        """Waits for the host, reads the run's info and creates the agent's node."""
        space = self.space
        while not space.claimed():
            if time.monotonic() >= deadline or self.stopped():
                raise AgentError(f"no host has started run {space.run_id} (its root {space.root} does not exist)")
            time.sleep(0.02)
        try:
            space.check_global_mgmt()
        except PermissionError as e:
            raise AgentError(str(e)) from None
        self.iox.set_log_level_from_env_or(self.iox.LogLevel.Error)
        # The agent's index (its node's name) depends on the run's packing: a probe node reads it.
        probe = self._node("columba-agent-probe")
        try:
            reader = self._open_info(probe, deadline)
            try:
                run = wait_run(reader, deadline, self.stopped)
            finally:
                reader.close()
        finally:
            del probe
        self.run = run
        if run.version != wire.WIRE_VERSION:
            raise AgentError(
                f"the host of run {space.run_id} speaks protocol version {run.version} and this agent "
                f"{wire.WIRE_VERSION}: use an agent of the host's columba release"
            )
        n, k = run.n_uavs, run.uavs_per_agent
        if k == 0 or n == 0:
            raise AgentError(f"run {space.run_id} has {n} UAVs and {k} UAVs per agent: nothing to fly")
        first = self.uavs[0]
        if first >= n:
            raise AgentError(f"run {space.run_id} has {n} UAVs (0-{n - 1}): there is no UAV {first}")
        a = first // k
        own = list(range(a * k, min((a + 1) * k, n)))
        if self.uavs != own:
            what = f"UAV {first} is not a whole agent" if len(self.uavs) == 1 else (
                f"UAVs {_range_text(self.uavs)} are not one agent's")
            raise AgentError(
                f"{what}: run {space.run_id} packs {k} UAVs per agent, and UAV {first}'s agent, agent {a}, flies "
                f"UAVs {_range_text(own)}"
            )
        self.agent = a
        self.node = self._node(RunSpace.agent_node(a))
        self.info = self._open_info(self.node, deadline)

    def agent_info(self) -> wire.AgentInfo:
        return self.info.agent(self.agent)

    def wait_agent_info(self, deadline: float) -> wire.AgentInfo:
        """The agent's entry once the host wrote it (its UAVs are set)."""
        while True:
            info = self.agent_info()
            if info.n_uavs != 0:
                break
            if time.monotonic() >= deadline or self.stopped():
                raise AgentError(f"the host of run {self.space.run_id} has not written agent {self.agent}'s info")
            time.sleep(0.005)
        if (info.first_uav, info.n_uavs) != (self.uavs[0], len(self.uavs)):
            raise AgentError(
                f"the host says agent {self.agent} flies UAVs {info.first_uav}-{info.first_uav + info.n_uavs - 1}, "
                f"not {_range_text(self.uavs)}"
            )
        return info

    # The services.

    def _open(self, what: str, make, deadline: float):
        iox = self.iox
        other_since = None
        while True:
            try:
                return make()
            except (iox.PublishSubscribeOpenError, iox.EventOpenError) as e:
                name = error_name(e)
                now = time.monotonic()
                if name == "IncompatibleTypes":
                    other_since = other_since or now
                    if now - other_since >= OTHER_PROTOCOL_AFTER:
                        raise AgentError(
                            f"the {what} service's payload is not this agent's ({wire.ViewWord.type_name()}, "
                            f"{wire.CommandWord.type_name()}): the host speaks another protocol than this agent's "
                            f"{wire.WIRE_VERSION}; run an agent of the host's columba release"
                        ) from None
                else:
                    other_since = None
                # Anything else may be a service still being created: retried until the deadline.
                if now >= deadline or self.stopped():
                    raise AgentError(f"opening the {what} service of agent {self.agent} of run {self.space.run_id}: {name}") from None
                time.sleep(0.02)

    def _port(self, what: str, make, full: str, error):
        # A port held by a dead predecessor is freed once the host (or iceoryx2) cleans up after
        # it: a port found taken is tried again for a moment before it counts as another's.
        until = time.monotonic() + PORT_RETRY
        while True:
            try:
                return make()
            except error as e:
                taken = error_name(e) == full
                if taken and time.monotonic() < until and not self.stopped():
                    time.sleep(0.02)
                    continue
                if taken:
                    raise PortsTaken(
                        f"the {what} of agent {self.agent} is held by another process (a second agent of these "
                        "UAVs, or a process that is not the run's)"
                    ) from None
                raise AgentError(f"the {what} of agent {self.agent}: {error_name(e)}") from None

    def open_ports(self, deadline: float) -> None:
        iox, s, a, node = self.iox, self.space, self.agent, self.node
        sn = iox.ServiceName.new
        view = self._open("view", lambda: node.service_builder(sn(s.view_service(a))).publish_subscribe(
            iox.Slice[wire.ViewWord]).open(), deadline)
        cmd = self._open("command", lambda: node.service_builder(sn(s.cmd_service(a))).publish_subscribe(
            iox.Slice[wire.CommandWord]).open(), deadline)
        wake = self._open("wake-up", lambda: node.service_builder(sn(s.wake_service(a))).event().open(), deadline)
        done = self._open("done", lambda: node.service_builder(sn(s.done_service(a))).event().open(), deadline)
        self.services = [view, cmd, wake, done]
        self.sub = self._port("view subscriber", lambda: view.subscriber_builder().create(),
                              "ExceedsMaxSupportedSubscribers", iox.SubscriberCreateError)
        words = wire.command_batch_words(len(self.uavs))
        self.pub = self._port("command publisher",
                              lambda: cmd.publisher_builder().initial_max_slice_len(words).create(),
                              "ExceedsMaxSupportedPublishers", iox.PublisherCreateError)
        self.listener = self._port("wake-up listener", lambda: wake.listener_builder().create(),
                                   "ExceedsMaxSupportedListeners", iox.ListenerCreateError)
        self.notifier = self._port("done notifier", lambda: done.notifier_builder().create(),
                                   "ExceedsMaxSupportedNotifiers", iox.NotifierCreateError)

    # The hello.

    def hello(self, incarnation: int, secret: bytes) -> None:
        k = len(self.uavs)
        sample = self.pub.loan_slice_uninit(wire.command_batch_words(k))
        base = sample.payload_ptr
        ctypes.memset(base, 0, wire.command_batch_words(k) * 8)
        head = wire.CommandBatch.from_address(base)
        head.version, head.agent, head.tick, head.incarnation, head.n_commands = (
            wire.WIRE_VERSION, self.agent, wire.READY_TICK, incarnation, k)
        for m, u in enumerate(self.uavs):
            wire.hello(wire.Command.from_address(base + wire.COMMAND_BATCH_HEAD + m * wire.COMMAND), u, incarnation, secret)
        sample.assume_init().send()
        self.notifier.notify()

    def wait_verdict(self, seq0: int, incarnation: int, deadline: float, timeout: float) -> bool:
        """Waits for the host's verdict on the hello; False when stopped by a signal."""
        next_check = 0.0
        while True:
            info = self.agent_info()
            if info.verdict_seq != seq0 and info.verdict_incarnation == incarnation:
                if info.verdict == wire.VERDICT_ACCEPTED:
                    return True
                if info.verdict == wire.VERDICT_REFUSED:
                    raise HelloRefused(wire.text(info.verdict_reason), wire.text(info.verdict_text), incarnation)
            if self.sub.has_samples():
                return True  # views came: the hello was taken
            if self.stopped():
                return False
            now = time.monotonic()
            if now >= next_check:
                next_check = now + WAIT_SLICE
                if not _host_alive(self.run.host_pid):
                    raise HostGone(f"the host of run {self.space.run_id} (pid {self.run.host_pid}) is gone")
            if now >= deadline:
                raise AgentError(
                    f"the host of run {self.space.run_id} gave no verdict on the hello of agent {self.agent} "
                    f"(incarnation {incarnation}) in {timeout:g} s; a hello without the run's secret gets "
                    f"none: check the secret"
                )
            time.sleep(0.002)

    # The loop.

    def receive_newest(self) -> Tuple[Optional[bytearray], int, int]:
        """Every view batch waiting, copied out of shared memory and released; the newest, the
        time it was read and how many older ones it replaced."""
        newest, older, recv = None, 0, 0
        sub = self.sub
        while True:
            sample = sub.receive()
            if sample is None:
                break
            recv = time.monotonic_ns()
            try:
                ptr = sample.payload_ptr
                have = sample.header.number_of_elements * 8
                n = have
                if have >= wire.VIEW_BATCH_HEAD:
                    n = min(have, ctypes.c_uint32.from_address(ptr + wire.ViewBatch.bytes.offset).value)
                buf = bytearray(n)
                if n:
                    ctypes.memmove((ctypes.c_char * n).from_buffer(buf), ptr, n)
            finally:
                sample.delete()
            if newest is not None:
                older += 1
            newest = buf
        return newest, recv, older

    def answer(self, buf: bytearray, recv_ns: int, controller) -> Tuple[int, bool]:
        """Runs the controller on every view of the batch and publishes the command batch;
        returns (commands sent, whether the batch was a stop)."""
        try:
            head, records = wire.read_view_batch(buf)
        except wire.BatchError as e:
            raise AgentError(f"a view batch of agent {self.agent}: {e}") from None
        if head.tick == wire.STOP_TICK:
            return 0, True
        if head.version != wire.WIRE_VERSION:
            raise AgentError(
                f"the host speaks protocol version {head.version} and this agent {wire.WIRE_VERSION}: run an agent "
                "of the host's columba release"
            )
        k = len(self.uavs)
        n = len(records)
        if n > k:
            raise AgentError(f"a view batch of {n} views for agent {self.agent}, which flies {k} UAVs")
        tick, t, inc, params = head.tick, head.t, head.incarnation, head.params
        dynamics = params.dynamics
        sample = self.pub.loan_slice_uninit(wire.command_batch_words(k))
        sent = False
        ready = None
        try:
            base = sample.payload_ptr
            _BATCH_HEAD.pack_into(_HEAD.from_address(base), 0,
                                  wire.WIRE_VERSION, self.agent, tick, inc, n)
            at = base + wire.COMMAND_BATCH_HEAD
            for r in records:
                rec = r.record
                uav = rec.uav
                state = r.state()
                view = ViewRef(tick, t, uav, inc, params, rec.own, rec.own_params, state,
                               r.neighbours, r.extra_leaders, r.obstacles)
                kind, sp, u, force, activated, overridden = _command_of(controller(view), dynamics, uav)
                slot = _SLOT.from_address(at)
                # The state first (its head only for an uninformed UAV: the host keeps no tail for
                # it), then every other field, the send stamp last.
                ctypes.memmove(at + _STATE_AT, ctypes.addressof(state), r.state_bytes)
                if r.state_bytes < wire.STATE_ALL:
                    ctypes.memset(at + _STATE_AT + r.state_bytes, 0, wire.STATE_ALL - r.state_bytes)
                _FORCE.pack_into(slot, _FORCE_AT, *force)
                _COMMAND_HEAD.pack_into(slot, 0, wire.WIRE_VERSION, uav, tick, inc, kind, sp[0], sp[1], sp[2],
                                        u[0], u[1], u[2], recv_ns, time.monotonic_ns(), activated, overridden)
                at += wire.COMMAND
            ready = sample.assume_init()
            sent = True
        finally:
            if not sent:
                sample.delete()  # the controller failed: the loan goes back
        ready.send()
        self.notifier.notify()
        return n, False

    def check_rejections(self, on_reject) -> int:
        info = self.agent_info()
        new = info.rejected - self.rejected
        if new <= 0:
            return 0
        self.rejected = info.rejected
        on_reject(_rejection(info, new))
        return new

    def close(self) -> None:
        """Drops every port, the services, the info reader and the node, in that order."""
        for name in ("sub", "pub", "listener", "notifier"):
            port = getattr(self, name)
            if port is not None:
                try:
                    port.delete()
                except Exception:  # noqa: BLE001 - already gone: nothing to release
                    pass
                setattr(self, name, None)
        self.services = []
        if self.info is not None:
            self.info.close()
            self.info = None
        self.node = None


#: A Command's fields up to its state, a CommandBatch header and a Command's force, packed in
#: place (native order, no padding: the layouts are explicit).
_COMMAND_HEAD = struct.Struct("=IIQII3d3dQQII")
_BATCH_HEAD = struct.Struct("=IIQII")
_FORCE = struct.Struct("=3d")
_SLOT = ctypes.c_char * wire.COMMAND
_HEAD = ctypes.c_char * wire.COMMAND_BATCH_HEAD
_STATE_AT = wire.Command.state.offset
_FORCE_AT = wire.Command.force.offset
_ZERO3 = (0.0, 0.0, 0.0)
assert _COMMAND_HEAD.size == _STATE_AT and _BATCH_HEAD.size == wire.COMMAND_BATCH_HEAD


def _command_of(result, dynamics: int, uav: int):
    """What a controller returned as ``(kind, setpoints, u, force, activated, overridden)``."""
    if isinstance(result, Setpoints):
        if dynamics != wire.DYNAMICS_FIXED_WING:
            raise TypeError(
                f"the controller returned Setpoints for UAV {uav}, but the run flies point masses (dynamics "
                f"{dynamics}): return a force (ux, uy, uz)"
            )
        force = _ZERO3 if result.force is None else tuple(float(x) for x in result.force)
        if len(force) != 3:
            raise TypeError(f"Setpoints.force for UAV {uav} is {result.force!r}: give three numbers (N)")
        return (wire.DYNAMICS_FIXED_WING, (float(result.v_c), float(result.psi_c), float(result.h_c)), _ZERO3, force,
                1 if result.activated else 0, int(result.overridden))
    try:
        ux, uy, uz = result
        u = (float(ux), float(uy), float(uz))
    except (TypeError, ValueError):
        raise TypeError(
            f"the controller returned {result!r} for UAV {uav}: return Setpoints(v_c, psi_c, h_c) (fixed wing) or a "
            "force (ux, uy, uz) (point mass)"
        ) from None
    if dynamics != wire.DYNAMICS_POINT_MASS:
        raise TypeError(
            f"the controller returned a force for UAV {uav}, but the run flies fixed-wing UAVs (dynamics {dynamics}): "
            "return Setpoints(v_c, psi_c, h_c)"
        )
    return wire.DYNAMICS_POINT_MASS, _ZERO3, u, u, 0, 0


def _print_rejection(log):
    def on_reject(r: Rejection) -> None:
        print(f"columba-agent: the host rejected a command: {r}", file=log, flush=True)

    return on_reject


def serve(
    run_id: str,
    uavs: Iterable[int],
    controller: Callable[[ViewRef], Union[Setpoints, Sequence[float]]],
    *,
    secret: Union[str, bytes, None] = None,
    incarnation: Optional[int] = None,
    ready_timeout: float = 30.0,
    on_reject: Optional[Callable[[Rejection], None]] = None,
    log=None,
) -> Dict[str, Any]:
    """Flies ``uavs`` of run ``run_id`` with ``controller`` until the host says stop.

    - ``uavs``: exactly one agent's UAVs (agent ``a`` flies ``a*K .. min((a+1)*K, N)`` for K UAVs
      per agent; K = 1: one UAV, ``[i]``).
    - ``controller(view)``: called once per UAV per tick with a :class:`ViewRef`; returns
      :class:`Setpoints` (fixed wing) or a force ``(ux, uy, uz)`` (point mass). An exception it
      raises ends ``serve`` (the ports are released first).
    - ``secret``: the run's secret (32 hex digits or 16 bytes); default: the environment variable
      ``COLUMBA_RUN_SECRET``, else the file ``/dev/shm/cb-RUN/secret``.
    - ``incarnation``: the incarnation the hello says; default: the one the host expects now
      (``AgentInfo.expect_incarnation``), so a restarted agent just works.
    - ``ready_timeout``: how long to wait for the host (its services and info), and then for its
      verdict on the hello (s).
    - ``on_reject(rejection)``: called with a :class:`Rejection` when the host reports a rejected
      command; default: a line on ``log``.
    - ``log``: where the agent's messages go (default ``sys.stderr``).

    Returns a summary dict: ``agent``, ``uavs``, ``incarnation``, ``ticks`` (batches answered),
    ``commands``, ``skipped`` (older batches replaced by a newer one before being answered),
    ``rejections`` (seen on the info board) and ``ended`` (``stop``, ``signal`` or ``finished``).

    Raises :class:`HelloRefused` (the host's reason and text), :class:`HostGone`,
    :class:`PortsTaken`, :class:`AgentLost` or :class:`AgentError` (all with a sentence saying
    why). SIGTERM and SIGINT end it cleanly (when called on the main thread).
    """
    log = sys.stderr if log is None else log
    try:
        space = RunSpace(run_id)
    except ValueError as e:
        raise AgentError(str(e)) from None
    uavs = [int(u) for u in uavs]
    if not uavs or any(u < 0 for u in uavs):
        raise AgentError(f"no UAVs to fly: {uavs!r}")
    on_reject = on_reject or _print_rejection(log)

    stop = threading.Event()
    restore = []
    if threading.current_thread() is threading.main_thread():
        def handler(signum, frame):  # noqa: ARG001
            stop.set()

        for sig in (signal.SIGTERM, signal.SIGINT):
            restore.append((sig, signal.signal(sig, handler)))

    summary: Dict[str, Any] = {
        "agent": None, "uavs": uavs, "incarnation": None, "ticks": 0, "commands": 0, "skipped": 0,
        "rejections": 0, "ended": "signal",
    }
    agent = None
    try:
        agent = _Agent(space, uavs, log, stop.is_set)
        deadline = time.monotonic() + ready_timeout
        agent.start(deadline)
        summary["agent"] = agent.agent
        info = agent.wait_agent_info(deadline)
        if incarnation is None:
            if info.expect_incarnation == wire.NO_INCARNATION:
                why = "; the host starts it itself" if info.spawned else ""
                raise AgentError(
                    f"the host of run {run_id} accepts no hello from agent {agent.agent} now (it is "
                    f"{wire.status_name(info.status)}, incarnation {info.incarnation}{why})"
                )
            incarnation = info.expect_incarnation
        agent.incarnation = incarnation
        summary["incarnation"] = incarnation
        key = _secret(space, secret)
        agent.open_ports(deadline)
        agent.rejected = info.rejected
        seq0 = agent.agent_info().verdict_seq
        agent.hello(incarnation, key)
        if not agent.wait_verdict(seq0, incarnation, time.monotonic() + ready_timeout, ready_timeout):
            return summary
        print(
            f"columba-agent: agent {agent.agent} (UAVs {_range_text(uavs)}) of run {run_id}: the host accepted the "
            f"hello of incarnation {incarnation}",
            file=log, flush=True,
        )
        _loop(agent, controller, on_reject, summary, stop)
        if summary["ended"] == "stop":
            print(f"columba-agent: agent {agent.agent}: the host said stop after {summary['ticks']} ticks", file=log,
                  flush=True)
        return summary
    finally:
        if agent is not None:
            agent.close()
        for sig, old in restore:
            signal.signal(sig, old)


def _loop(agent: _Agent, controller, on_reject, summary: Dict[str, Any], stop: threading.Event) -> None:
    iox = agent.iox
    slice_ = iox.Duration.from_secs_f64(WAIT_SLICE)
    listener = agent.listener
    space, run = agent.space, agent.run
    while not stop.is_set():
        try:
            woke = listener.timed_wait(slice_)
        except iox.ListenerWaitError as e:
            if error_name(e) != "InterruptSignal":
                raise AgentError(f"the wake-up listener of agent {agent.agent}: {error_name(e)}") from None
            woke = [None]
        while listener.try_wait():
            woke = woke or [None]
        buf, recv, older = agent.receive_newest()
        if buf is None:
            if not woke:
                # A wait that timed out: look after the host and this agent's standing.
                if not _host_alive(run.host_pid):
                    raise HostGone(f"the host of run {space.run_id} (pid {run.host_pid}) is gone")
                summary["rejections"] += agent.check_rejections(on_reject)
                info = agent.agent_info()
                if info.status == wire.AGENT_FINISHED:
                    summary["ended"] = "finished"
                    return
                # (An entry not yet rewritten since the hello still says the incarnation before.)
                ahead = (info.incarnation - agent.incarnation) % (1 << 32)
                if 0 < ahead < (1 << 31):
                    raise AgentLost(
                        f"agent {agent.agent} (incarnation {agent.incarnation}) was replaced: the host flies its "
                        f"incarnation {info.incarnation} now"
                    )
                if info.incarnation == agent.incarnation and info.status in (wire.AGENT_LOST, wire.AGENT_RESTARTING):
                    then = ("the host accepts no hello of it now" if info.expect_incarnation == wire.NO_INCARNATION
                            else f"a new process says the hello of incarnation {info.expect_incarnation}")
                    raise AgentLost(
                        f"the host declared agent {agent.agent} (incarnation {agent.incarnation}) lost "
                        f"({wire.status_name(info.status)}): {then}"
                    )
            continue
        summary["skipped"] += older
        n, stopped = agent.answer(buf, recv, controller)
        if stopped:
            summary["ended"] = "stop"
            summary["rejections"] += agent.check_rejections(on_reject)
            return
        summary["ticks"] += 1
        summary["commands"] += n
        summary["rejections"] += agent.check_rejections(on_reject)
    summary["ended"] = "signal"
