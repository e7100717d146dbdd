"""The run's info blackboard ``columba/RUN/info`` (key type u64): key 0 holds the
:class:`~columba_agent.wire.RunInfo`, key ``1 + a`` agent ``a``'s
:class:`~columba_agent.wire.AgentInfo`. The host writes them; agents read them before their hello
(what to say), after it (the verdict) and while they fly (rejected commands).

``python -m columba_agent.runinfo --run RUN`` prints what the board holds as JSON.
"""
from __future__ import annotations

import ctypes
import time
from typing import Any, Dict, Optional

from . import wire
from .errors import InfoError
from .space import RunSpace


def iceoryx2():
    """The iceoryx2 module, or a clear error when it is not installed."""
    try:
        import iceoryx2 as iox
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise InfoError(
            f"the iceoryx2 Python package is not installed ({e}): pip install iceoryx2==0.10.0"
        ) from None
    return iox


def config(space: RunSpace):
    """The iceoryx2 configuration of the run: the defaults with the run's prefix and root path."""
    iox = iceoryx2()
    cfg = iox.config.default()
    cfg.global_cfg.prefix = iox.FileName.new(space.prefix)
    cfg.global_cfg.root_path = iox.Path.new(space.root)
    return cfg


def error_name(e: BaseException) -> str:
    """The variant name an iceoryx2 error carries (``DoesNotExist``, ...)."""
    return str(e.args[0]) if e.args else type(e).__name__


class InfoReader:
    """An agent's reader of the run's info blackboard, on a node of the run.

    :meth:`run` and :meth:`agent` return copies of the current values. Call :meth:`close` to
    release the reader and the service before the node goes.
    """

    def __init__(self, node, space: RunSpace):
        iox = iceoryx2()
        self.space = space
        name = iox.ServiceName.new(space.info_service())
        try:
            self._svc = node.service_builder(name).blackboard_opener(ctypes.c_uint64).open()
        except iox.BlackboardOpenError as e:
            raise InfoError(f"opening the info blackboard of run {space.run_id}: {error_name(e)}", error_name(e)) from None
        try:
            self._reader = self._svc.reader_builder().create()
        except iox.ReaderCreateError as e:
            raise InfoError(f"a reader of the info blackboard of run {space.run_id}: {error_name(e)}", error_name(e)) from None
        self._run = self._entry(wire.INFO_RUN_KEY, wire.RunInfo, "the run's entry")
        self._agent = None
        self._agent_index = None

    def _entry(self, key: int, value, what: str):
        iox = iceoryx2()
        try:
            return self._reader.entry(ctypes.c_uint64(key), value)
        except iox.EntryHandleError as e:
            raise InfoError(
                f"{what} of the info blackboard of run {self.space.run_id}: {error_name(e)} (a host of another "
                f"protocol than this agent's {value.type_name()}?)",
                error_name(e),
            ) from None

    def run(self) -> wire.RunInfo:
        """The run's facts (``version`` 0: the host has not written them yet)."""
        return self._run.get().decode_as(wire.RunInfo)

    def agent(self, a: int) -> wire.AgentInfo:
        """Agent ``a``'s entry (the first call opens it; one agent per reader)."""
        if self._agent is None or self._agent_index != a:
            self._agent = self._entry(
                wire.INFO_AGENT_KEY0 + a, wire.AgentInfo, f"agent {a}'s entry (has the run fewer agents?)"
            )
            self._agent_index = a
        return self._agent.get().decode_as(wire.AgentInfo)

    def close(self) -> None:
        self._run = None
        self._agent = None
        if self._reader is not None:
            self._reader.delete()
            self._reader = None
        if self._svc is not None:
            self._svc.delete()
            self._svc = None


def wait_run(reader: InfoReader, deadline: float, stop=lambda: False) -> wire.RunInfo:
    """Reads the RunInfo until the host has written it (``version`` != 0) or ``deadline``
    (``time.monotonic()``) passes (then :class:`InfoError`)."""
    while True:
        r = reader.run()
        if r.version != 0:
            return r
        if time.monotonic() >= deadline or stop():
            raise InfoError(f"the host of run {reader.space.run_id} has not written the run's info")
        time.sleep(0.005)


def run_info_dict(r: wire.RunInfo) -> Dict[str, Any]:
    return {
        "version": r.version,
        "n_uavs": r.n_uavs,
        "n_agents": r.n_agents,
        "uavs_per_agent": r.uavs_per_agent,
        "dt_ctrl": r.dt_ctrl,
        "host_pid": r.host_pid,
        "mode": {wire.MODE_LOCKSTEP: "lockstep", wire.MODE_REALTIME: "realtime"}.get(r.mode, r.mode),
        "tick_timeout_ms": r.tick_timeout_ms,
        "ready_timeout_ms": r.ready_timeout_ms,
        "run_id": wire.text(r.run_id),
        "scenario": wire.text(r.scenario),
    }


def agent_info_dict(a: wire.AgentInfo) -> Dict[str, Any]:
    return {
        "agent": a.agent,
        "uavs": [a.first_uav, a.first_uav + a.n_uavs - 1] if a.n_uavs else [],
        "status": wire.status_name(a.status),
        "incarnation": a.incarnation,
        "expect_incarnation": None if a.expect_incarnation == wire.NO_INCARNATION else a.expect_incarnation,
        "spawned": bool(a.spawned),
        "transport": {wire.TRANSPORT_ICEORYX2: "iceoryx2", wire.TRANSPORT_ZENOH: "zenoh"}.get(a.transport, a.transport),
        "verdict": {
            "seq": a.verdict_seq,
            "verdict": {wire.VERDICT_NONE: None, wire.VERDICT_ACCEPTED: "accepted", wire.VERDICT_REFUSED: "refused"}.get(
                a.verdict, a.verdict
            ),
            "uav": a.verdict_uav,
            "incarnation": a.verdict_incarnation,
            "reason": wire.text(a.verdict_reason),
            "text": wire.text(a.verdict_text),
        },
        "rejected": a.rejected,
        "last_reject": None
        if a.rejected == 0
        else {
            "tick": a.reject_tick,
            "uav": a.reject_uav,
            "reason": wire.text(a.reject_reason),
            "field": wire.text(a.reject_field),
            "value": a.reject_value,
            "limit": list(a.reject_limit) if a.reject_has_limit == 1 else None,
        },
    }


def read(run_id: str, timeout: float = 5.0, agent: Optional[int] = None) -> Dict[str, Any]:
    """What run ``run_id``'s info blackboard holds, as a dict (every agent's entry, or only
    ``agent``'s). Waits up to ``timeout`` s for the host to write the run's facts."""
    iox = iceoryx2()
    space = RunSpace(run_id)
    deadline = time.monotonic() + timeout
    while not space.claimed():
        if time.monotonic() >= deadline:
            raise InfoError(f"no host has started run {run_id} (its root {space.root} does not exist)")
        time.sleep(0.02)
    space.check_global_mgmt()
    iox.set_log_level_from_env_or(iox.LogLevel.Error)
    node = (
        iox.NodeBuilder.new()
        .name(iox.NodeName.new("columba-info"))
        .config(config(space))
        .signal_handling_mode(iox.SignalHandlingMode.Disabled)
        .create(iox.ServiceType.Ipc)
    )
    reader = None
    try:
        while True:
            try:
                reader = InfoReader(node, space)
                break
            except InfoError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.02)
        r = wait_run(reader, deadline)
        agents = range(r.n_agents) if agent is None else [agent]
        return {"run": run_info_dict(r), "agents": [agent_info_dict(reader.agent(a)) for a in agents]}
    finally:
        if reader is not None:
            reader.close()
        del node
