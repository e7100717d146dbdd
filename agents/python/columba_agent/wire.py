"""The payloads between a Columba host and its agents, as ``ctypes`` mirrors of the Rust
``#[repr(C)]`` structs (``columba_model::wire``, ``batch`` and ``info``; docs/wire.md).

Every class has the Rust struct's name, its fields in the same order with the same names, and a
``type_name()`` staticmethod returning the pinned iceoryx2 type name (``""`` for the parts of a
batch, which travel as words). ctypes' default C alignment gives exactly the Rust offsets; the
``columba_agent.layout`` table and the Rust layout test check it field by field.

This module needs nothing but the standard library: it also serves tests, tools and fake hosts
that never touch shared memory. Besides the types it has the helpers to walk a view batch
(:func:`read_view_batch`), to write one (:class:`ViewBatchWriter`, what a host does), to write
a command batch in place (:func:`command_slots`) and to read one (:func:`read_command_batch`).
"""
from __future__ import annotations

import ctypes
import math
import struct
from ctypes import c_double, c_int32, c_uint8, c_uint32, c_uint64
from typing import List, Optional, Tuple, Union

# --- Protocol -------------------------------------------------------------------------------

#: The protocol version in every view, command, batch and the run info.
WIRE_VERSION = 9
#: ``Command.tick`` of a hello.
READY_TICK = (1 << 64) - 1
#: ``ViewBatch.tick`` of the batch that tells an agent to exit (it holds no view).
STOP_TICK = (1 << 64) - 1

#: Capacities of a view's parts.
MAX_NEIGHBOURS = 32
MAX_LEADERS = 64
MAX_OBSTACLES = 64
#: Slots of ``ControllerState.stall_hist``.
STALL_SLOTS = 128

#: ``Body.flags``.
FLAG_INFORMED = 1
FLAG_MODE_H = 2
FLAG_LOST = 4
FLAG_LEADER = 8

#: ``ObstacleWire.kind``: a vertical cylinder (``a`` = centre x, y, 0; ``b`` = radius, height, 0)
#: or an axis-aligned box (``a`` = min corner, ``b`` = max corner).
OBSTACLE_CYLINDER = 0
OBSTACLE_BOX = 1

#: ``ControllerParams.variant``.
VARIANT_PIGEON = 0
VARIANT_EGALITARIAN = 1
VARIANT_HIERARCHICAL = 2
VARIANT_NO_TEMP_TARGETS = 3
VARIANT_OLFATI_SABER = 4

#: ``ControllerParams.dynamics`` and ``Command.kind``: fixed-wing setpoints or a point-mass force.
DYNAMICS_FIXED_WING = 0
DYNAMICS_POINT_MASS = 1

#: ``Command.overridden`` bits.
OVERRIDE_COURSE = 1
OVERRIDE_ALTITUDE = 2


class Rule:
    """``ControllerParams.rules`` bits: the [SCALE] rules that are on."""

    FT_MAX = 1 << 0
    FORMATION_INCLUDES_LEADERS = 1 << 1
    INFORMED_ATTRACTION_SCALE = 1 << 2
    INFORMED_TURN_ANGLE = 1 << 3
    LEAD_SPEED_MARGIN = 1 << 4
    OBSTACLE_TANGENT = 1 << 5
    TANGENT_FLOW = 1 << 6
    OBSTACLE_LOOKAHEAD = 1 << 7
    COLLISION_LOOKAHEAD = 1 << 8
    TARGET_TURN = 1 << 9
    REJOIN = 1 << 10
    LOOKAHEAD_ONE_SIDE = 1 << 11
    TEMP_TARGET_WALK = 1 << 12
    SPEED_ALONG_HEADING = 1 << 13
    SAFETY = 1 << 14
    SAFETY_DEAD_END = 1 << 15
    SAFETY_TURN_OPENING = 1 << 16
    SAFETY_UNKNOWN_SLOW = 1 << 17
    SAFETY_GRADED = 1 << 18


# --- Run info (columba_model::info) ---------------------------------------------------------

#: Blackboard key of the RunInfo; agent ``a``'s AgentInfo is at ``INFO_AGENT_KEY0 + a``.
INFO_RUN_KEY = 0
INFO_AGENT_KEY0 = 1

#: ``RunInfo.mode``.
MODE_LOCKSTEP = 0
MODE_REALTIME = 1

#: ``AgentInfo.status``.
AGENT_STARTING = 0
AGENT_LIVE = 1
AGENT_LOST = 2
AGENT_RESTARTING = 3
AGENT_FINISHED = 4
#: ``AgentInfo.expect_incarnation``: no hello is accepted now.
NO_INCARNATION = 0xFFFF_FFFF

#: ``AgentInfo.verdict``.
VERDICT_NONE = 0
VERDICT_ACCEPTED = 1
VERDICT_REFUSED = 2

#: ``AgentInfo.transport``.
TRANSPORT_ICEORYX2 = 0
TRANSPORT_ZENOH = 1

RUN_ID_BYTES = 32
SCENARIO_BYTES = 64
REASON_BYTES = 24
FIELD_BYTES = 16
TEXT_BYTES = 128

STATUS_NAMES = {
    AGENT_STARTING: "starting",
    AGENT_LIVE: "live",
    AGENT_LOST: "lost",
    AGENT_RESTARTING: "restarting",
    AGENT_FINISHED: "finished",
}


def status_name(status: int) -> str:
    """The name of an ``AgentInfo.status`` (``status N`` for one this module does not know)."""
    return STATUS_NAMES.get(status, f"status {status}")


# --- Payloads (columba_model::wire) ---------------------------------------------------------


class Body(ctypes.Structure):
    """``columba.Body.v1`` (80 bytes): a UAV as seen by another (or itself)."""

    _fields_ = [
        ("id", c_uint32),
        ("rank", c_uint32),
        ("flags", c_uint32),
        ("_pad", c_uint32),
        ("pos", c_double * 3),
        ("vel", c_double * 3),
        ("speed", c_double),
        ("heading", c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.Body.v1"

    def has(self, flag: int) -> bool:
        return self.flags & flag != 0


class ObstacleWire(ctypes.Structure):
    """``columba.Obstacle.v1`` (56 bytes): cylinder (``kind`` 0) or box (``kind`` 1)."""

    _fields_ = [
        ("id", c_uint32),
        ("kind", c_uint32),
        ("a", c_double * 3),
        ("b", c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.Obstacle.v1"


class OwnParams(ctypes.Structure):
    """``columba.OwnParams.v1`` (72 bytes): the viewer's type, rank and mission target."""

    _fields_ = [
        ("v_min", c_double),
        ("v_max", c_double),
        ("turn_rate", c_double),
        ("climb_max", c_double),
        ("r_sense", c_double),
        ("target", c_double * 3),
        ("informed", c_uint32),
        ("rank", c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.OwnParams.v1"


class OlfatiParams(ctypes.Structure):
    """``columba.OlfatiParams.v1`` (120 bytes): the Olfati-Saber baseline's parameters."""

    _fields_ = [
        (name, c_double)
        for name in (
            "epsilon", "h_alpha", "h_beta", "a", "b", "d", "r", "d_beta", "r_beta",
            "c1_alpha", "c2_alpha", "c1_beta", "c2_beta", "c1_gamma", "c2_gamma",
        )
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.OlfatiParams.v1"


_CONTROLLER_PARAMS_F64 = (
    "mass", "damping", "t_c", "t_h", "k_f", "r_desire", "r_comm", "k_t", "target_floor",
    "r_lim1", "r_lim2", "margin", "k_o", "k_c", "r_safe", "k_vn_e", "k_vn_h", "lambda", "k_ve",
    "v_ref", "k_he", "h_ref", "theta_turn", "t_hold", "t_stall", "stall_progress",
    "blocked_penalty", "dt_ctrl", "rho_min", "r_arrive", "w_h", "ft_max",
    "informed_attraction_scale", "informed_turn_angle", "lead_speed_margin",
    "obstacle_tangent_gain", "obstacle_lookahead_radii", "obstacle_lookahead_range",
    "collision_lookahead", "collision_lookahead_range", "collision_lookahead_floor",
    "target_turn_gain", "rejoin_horizon", "rejoin_course_time", "safety_margin",
    "safety_horizon", "safety_turn", "safety_separation", "tau_v", "tau_psi", "tau_a", "tau_b",
)


class ControllerParams(ctypes.Structure):
    """``columba.ControllerParams.v6`` (552 bytes): the swarm-wide model parameters.

    ``lambda`` is a Python keyword: read it as ``getattr(params, "lambda")``.
    """

    _fields_ = [(name, c_double) for name in _CONTROLLER_PARAMS_F64] + [
        ("rules", c_uint32),
        ("variant", c_uint32),
        ("dynamics", c_uint32),
        ("stall_ticks", c_uint32),
        ("olfati", OlfatiParams),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.ControllerParams.v6"

    def rule(self, bit: int) -> bool:
        return self.rules & bit != 0


class ControllerState(ctypes.Structure):
    """``columba.ControllerState.v3`` (1376 bytes): what persists between ticks.

    Its first :data:`STATE_HEAD` bytes are the head every view carries; ``stall_hist`` and
    ``sensed_prev`` are the tail, carried only in informed UAVs' views.
    """

    _fields_ = [
        ("mode_h", c_uint32),
        ("temp_active", c_uint32),
        ("temp_blocked", c_uint32),
        ("n_sensed_prev", c_uint32),
        ("t_last_trigger", c_double),
        ("stall_window_start", c_double),
        ("temp_target", c_double * 2),
        ("lead_mem_t", c_double),
        ("lead_mem_pos", c_double * 2),
        ("lead_mem_vel", c_double * 2),
        ("escape_side", c_int32),
        ("_pad", c_uint32),
        ("stall_hist", c_double * STALL_SLOTS),
        ("sensed_prev", c_uint32 * MAX_OBSTACLES),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.ControllerState.v3"

    @classmethod
    def initial(cls) -> "ControllerState":
        """The state before the first tick."""
        s = cls()
        s.t_last_trigger = -1e9
        s.lead_mem_t = -1e9
        return s


class View(ctypes.Structure):
    """``columba.View.v6`` (13392 bytes): everything of one UAV's view in one struct.

    Not on the wire (a view batch carries only what a view holds); what the in-process simulator
    fills, and what :class:`ViewBatchWriter` takes.
    """

    _fields_ = [
        ("version", c_uint32),
        ("uav", c_uint32),
        ("tick", c_uint64),
        ("t", c_double),
        ("send_stamp_ns", c_uint64),
        ("incarnation", c_uint32),
        ("n_neighbours", c_uint32),
        ("n_extra_leaders", c_uint32),
        ("n_obstacles", c_uint32),
        ("own", Body),
        ("own_params", OwnParams),
        ("params", ControllerParams),
        ("state", ControllerState),
        ("neighbours", Body * MAX_NEIGHBOURS),
        ("extra_leaders", Body * MAX_LEADERS),
        ("obstacles", ObstacleWire * MAX_OBSTACLES),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.View.v6"


class Command(ctypes.Structure):
    """``columba.Command.v4`` (1496 bytes): agent → host, one per UAV per tick."""

    _fields_ = [
        ("version", c_uint32),
        ("uav", c_uint32),
        ("tick", c_uint64),
        ("incarnation", c_uint32),
        ("kind", c_uint32),
        ("v_c", c_double),
        ("psi_c", c_double),
        ("h_c", c_double),
        ("u", c_double * 3),
        ("recv_stamp_ns", c_uint64),
        ("send_stamp_ns", c_uint64),
        ("activated", c_uint32),
        ("overridden", c_uint32),
        ("state", ControllerState),
        ("force", c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.Command.v4"


# --- Batches (columba_model::batch) ---------------------------------------------------------


class ViewWord(ctypes.Structure):
    """A word of a view batch: an agent's view service carries a slice of them."""

    _fields_ = [("word", c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "columba.ViewBatch.v2"


class CommandWord(ctypes.Structure):
    """A word of a command batch: an agent's command service carries a slice of them."""

    _fields_ = [("word", c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "columba.CommandBatch.v1"


class ViewBatch(ctypes.Structure):
    """The header of a view batch (600 bytes); ``n_views`` records follow it."""

    _fields_ = [
        ("version", c_uint32),
        ("agent", c_uint32),
        ("tick", c_uint64),
        ("t", c_double),
        ("send_stamp_ns", c_uint64),
        ("incarnation", c_uint32),
        ("n_views", c_uint32),
        ("bytes", c_uint32),
        ("_pad", c_uint32),
        ("params", ControllerParams),
    ]

    @staticmethod
    def type_name() -> str:
        return ""


class ViewRecord(ctypes.Structure):
    """One view of a view batch (176 bytes); its state, bodies and obstacles follow it."""

    _fields_ = [
        ("uav", c_uint32),
        ("n_neighbours", c_uint32),
        ("n_extra_leaders", c_uint32),
        ("n_obstacles", c_uint32),
        ("state_bytes", c_uint32),
        ("bytes", c_uint32),
        ("own", Body),
        ("own_params", OwnParams),
    ]

    @staticmethod
    def type_name() -> str:
        return ""


class CommandBatch(ctypes.Structure):
    """The header of a command batch (24 bytes); ``n_commands`` Commands follow it."""

    _fields_ = [
        ("version", c_uint32),
        ("agent", c_uint32),
        ("tick", c_uint64),
        ("incarnation", c_uint32),
        ("n_commands", c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return ""


# --- Run info (columba_model::info) ---------------------------------------------------------


class RunInfo(ctypes.Structure):
    """``columba.RunInfo.v1`` (136 bytes): the run's facts (``version`` 0 until written)."""

    _fields_ = [
        ("version", c_uint32),
        ("n_uavs", c_uint32),
        ("n_agents", c_uint32),
        ("uavs_per_agent", c_uint32),
        ("dt_ctrl", c_double),
        ("host_pid", c_uint32),
        ("mode", c_uint32),
        ("tick_timeout_ms", c_uint32),
        ("ready_timeout_ms", c_uint32),
        ("run_id", c_uint8 * RUN_ID_BYTES),
        ("scenario", c_uint8 * SCENARIO_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.RunInfo.v1"


class AgentInfo(ctypes.Structure):
    """``columba.AgentInfo.v1`` (288 bytes): one agent as the host sees it."""

    _fields_ = [
        ("agent", c_uint32),
        ("first_uav", c_uint32),
        ("n_uavs", c_uint32),
        ("status", c_uint32),
        ("incarnation", c_uint32),
        ("expect_incarnation", c_uint32),
        ("spawned", c_uint32),
        ("transport", c_uint32),
        ("verdict_seq", c_uint32),
        ("verdict", c_uint32),
        ("verdict_uav", c_uint32),
        ("verdict_incarnation", c_uint32),
        ("verdict_reason", c_uint8 * REASON_BYTES),
        ("verdict_text", c_uint8 * TEXT_BYTES),
        ("rejected", c_uint64),
        ("reject_tick", c_uint64),
        ("reject_uav", c_uint32),
        ("reject_has_limit", c_uint32),
        ("reject_value", c_double),
        ("reject_limit", c_double * 2),
        ("reject_reason", c_uint8 * REASON_BYTES),
        ("reject_field", c_uint8 * FIELD_BYTES),
    ]

    @staticmethod
    def type_name() -> str:
        return "columba.AgentInfo.v1"

    @classmethod
    def zeroed(cls) -> "AgentInfo":
        """All zero but ``expect_incarnation`` (:data:`NO_INCARNATION`), as the host starts it."""
        a = cls()
        a.expect_incarnation = NO_INCARNATION
        return a


#: Every mirrored type, in the order of ``columba_model::layout::payloads()``.
MIRRORED = (
    Body, ObstacleWire, OwnParams, ControllerParams, OlfatiParams, ControllerState, View,
    Command, ViewBatch, ViewRecord, CommandBatch, RunInfo, AgentInfo,
)

# --- Sizes ----------------------------------------------------------------------------------

#: Bytes of ControllerState's head, the part every UAV's view carries.
STATE_HEAD = ControllerState.stall_hist.offset
#: Bytes of the whole ControllerState (informed UAVs' views carry all of it).
STATE_ALL = ctypes.sizeof(ControllerState)
VIEW_BATCH_HEAD = ctypes.sizeof(ViewBatch)
VIEW_RECORD = ctypes.sizeof(ViewRecord)
BODY = ctypes.sizeof(Body)
OBSTACLE = ctypes.sizeof(ObstacleWire)
COMMAND = ctypes.sizeof(Command)
COMMAND_BATCH_HEAD = ctypes.sizeof(CommandBatch)


def view_record_bytes(nn: int, ne: int, no: int, tail: bool) -> int:
    """The length of a view record with these counts (and the state tail when ``tail``)."""
    return VIEW_RECORD + (STATE_ALL if tail else STATE_HEAD) + (nn + ne) * BODY + no * OBSTACLE


def view_batch_words(k: int) -> int:
    """The longest view batch of ``k`` views, in words."""
    return (VIEW_BATCH_HEAD + k * view_record_bytes(MAX_NEIGHBOURS, MAX_LEADERS, MAX_OBSTACLES, True)) // 8


def command_batch_words(k: int) -> int:
    """A command batch of ``k`` commands, in words."""
    return (COMMAND_BATCH_HEAD + k * COMMAND) // 8


# --- Text fields ----------------------------------------------------------------------------


def text(field) -> str:
    """The text of a NUL-padded UTF-8 byte array (invalid bytes replaced)."""
    raw = bytes(field)
    end = raw.find(b"\0")
    if end >= 0:
        raw = raw[:end]
    return raw.decode("utf-8", errors="replace")


def put_text(field, s: str) -> None:
    """Writes ``s`` into a byte array, NUL-padded, cut at a character boundary so that it fits."""
    raw = s.encode("utf-8")[: len(field)]
    while raw:
        try:
            raw.decode("utf-8")
            break
        except UnicodeDecodeError:
            raw = raw[:-1]
    ctypes.memset(ctypes.addressof(field), 0, len(field))
    ctypes.memmove(ctypes.addressof(field), raw, len(raw))


# --- The run's secret -----------------------------------------------------------------------


def parse_secret(secret: Union[str, bytes, bytearray]) -> bytes:
    """A run's secret as its 16 bytes, from 32 hex digits (white space around ignored) or the
    16 bytes themselves. Raises ``ValueError`` for anything else."""
    if isinstance(secret, (bytes, bytearray)) and len(secret) == 16:
        return bytes(secret)
    if isinstance(secret, (bytes, bytearray)):
        try:
            secret = secret.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError("a run secret is 16 bytes or 32 hex digits") from None
    t = secret.strip()
    if len(t) != 32:
        raise ValueError(f"a run secret is 32 hex digits, not {len(t)} characters")
    try:
        return bytes.fromhex(t)
    except ValueError:
        raise ValueError("a run secret is 32 hex digits") from None


def secret_stamps(secret: bytes) -> Tuple[int, int]:
    """The two stamps of a hello: bytes 0-7 and 8-15 of the secret, little-endian."""
    return int.from_bytes(secret[:8], "little"), int.from_bytes(secret[8:16], "little")


def hello(cmd: Command, uav: int, incarnation: int, secret: bytes) -> None:
    """Writes the hello of ``uav`` from ``incarnation`` into ``cmd`` (every field)."""
    ctypes.memset(ctypes.addressof(cmd), 0, COMMAND)
    cmd.version = WIRE_VERSION
    cmd.uav = uav
    cmd.tick = READY_TICK
    cmd.incarnation = incarnation
    cmd.recv_stamp_ns, cmd.send_stamp_ns = secret_stamps(secret)


# --- Reading a view batch -------------------------------------------------------------------


class BatchError(ValueError):
    """A batch that is shorter than it says, or malformed (it came from another process)."""


class Record:
    """One view of a view batch, in place over the batch's buffer.

    ``record`` is the :class:`ViewRecord` (uav, counts, ``own``, ``own_params``);
    ``neighbours``, ``extra_leaders`` and ``obstacles`` are ctypes arrays of exactly the record's
    counts; :meth:`state` copies its controller state (``state_bytes``: :data:`STATE_HEAD` or
    :data:`STATE_ALL`). Every object here keeps the buffer alive (and unresizable).
    """

    __slots__ = ("record", "state_addr", "state_bytes", "neighbours", "extra_leaders", "obstacles")

    def __init__(self, record, state_addr, state_bytes, neighbours, extra_leaders, obstacles):
        self.record = record
        self.state_addr = state_addr
        self.state_bytes = state_bytes
        self.neighbours = neighbours
        self.extra_leaders = extra_leaders
        self.obstacles = obstacles

    def state(self) -> ControllerState:
        """A copy of the record's controller state (a zero tail when the record holds only the
        head)."""
        st = ControllerState()
        ctypes.memmove(ctypes.addressof(st), self.state_addr, self.state_bytes)
        return st


_RECORD_HEAD = struct.Struct("=6I")
_BODIES = tuple(Body * n for n in range(max(MAX_NEIGHBOURS, MAX_LEADERS) + 1))
_OBSTACLES = tuple(ObstacleWire * n for n in range(MAX_OBSTACLES + 1))


def _nbytes(buf) -> int:
    return buf.nbytes if isinstance(buf, memoryview) else len(buf)


def _writable(buf):
    if isinstance(buf, (bytes, memoryview)) and (isinstance(buf, bytes) or buf.readonly):
        return bytearray(buf)
    return buf


def _at(cls, addr: int, keep):
    obj = cls.from_address(addr)
    obj._keep = keep
    return obj


def read_view_batch(buf) -> Tuple[ViewBatch, List[Record]]:
    """The header and the records of the view batch in ``buf`` (a writable buffer: a
    ``bytearray`` or ``memoryview``; ``bytes`` are copied), read in place and checked as the host's
    reader checks them (lengths, counts, capacities). Raises :class:`BatchError`.

    The header's ``version`` and ``tick`` (a stop) are the caller's to judge. The objects
    returned hold the buffer: it cannot be resized while they live.
    """
    buf = _writable(buf)
    have = _nbytes(buf)
    if have < VIEW_BATCH_HEAD:
        raise BatchError(f"a view batch of {have} bytes, {VIEW_BATCH_HEAD} needed")
    pin = (ctypes.c_char * have).from_buffer(buf)
    base = ctypes.addressof(pin)
    head = _at(ViewBatch, base, pin)
    n = head.bytes
    if n < VIEW_BATCH_HEAD or n % 8:
        raise BatchError(f"malformed view batch: its length ({n} bytes)")
    if n > have:
        raise BatchError(f"a view batch of {have} bytes, {n} needed")
    at = VIEW_BATCH_HEAD
    records = []
    unpack = _RECORD_HEAD.unpack_from
    for _ in range(head.n_views):
        if n - at < VIEW_RECORD:
            raise BatchError(f"a view batch of {n} bytes, {at + VIEW_RECORD} needed")
        uav, nn, ne, no, sb, length = unpack(pin, at)
        if nn > MAX_NEIGHBOURS or ne > MAX_LEADERS or no > MAX_OBSTACLES:
            raise BatchError(f"malformed view batch: a count beyond its capacity (UAV {uav})")
        if sb != STATE_HEAD and sb != STATE_ALL:
            raise BatchError(f"malformed view batch: state length {sb} (UAV {uav})")
        want = VIEW_RECORD + sb + (nn + ne) * BODY + no * OBSTACLE
        if length != want:
            raise BatchError(f"malformed view batch: record length {length}, its counts say {want}")
        if n - at < length:
            raise BatchError(f"a view batch of {n} bytes, {at + length} needed")
        a = base + at
        bodies = a + VIEW_RECORD + sb
        records.append(Record(
            _at(ViewRecord, a, pin),
            a + VIEW_RECORD,
            sb,
            _at(_BODIES[nn], bodies, pin),
            _at(_BODIES[ne], bodies + nn * BODY, pin),
            _at(_OBSTACLES[no], bodies + (nn + ne) * BODY, pin),
        ))
        at += length
    if at != n:
        raise BatchError("malformed view batch: bytes after the last view")
    return head, records


# --- Writing a view batch (what a host does) ------------------------------------------------


class ViewBatchWriter:
    """Writes one agent's view batch into a buffer: push each :class:`View`, then finish.

    The fields every view of a batch shares (version, tick, t, incarnation, params) are taken
    from the first view pushed; the state tail goes with a view only when its UAV is informed.
    """

    def __init__(self, buf, agent: int):
        self.buf = buf
        self.len = VIEW_BATCH_HEAD
        self.head = ViewBatch()
        self.head.version = WIRE_VERSION
        self.head.agent = agent

    def push(self, v: View) -> None:
        tail = v.own_params.informed != 0
        nn = min(v.n_neighbours, MAX_NEIGHBOURS)
        ne = min(v.n_extra_leaders, MAX_LEADERS)
        no = min(v.n_obstacles, MAX_OBSTACLES)
        n = view_record_bytes(nn, ne, no, tail)
        if self.len + n > _nbytes(self.buf):
            raise BatchError("view batch buffer full")
        if self.head.n_views == 0:
            h = self.head
            h.version, h.tick, h.t, h.incarnation = v.version, v.tick, v.t, v.incarnation
            h.params = v.params
        r = ViewRecord.from_buffer(self.buf, self.len)
        r.uav, r.n_neighbours, r.n_extra_leaders, r.n_obstacles = v.uav, nn, ne, no
        r.state_bytes = STATE_ALL if tail else STATE_HEAD
        r.bytes = n
        r.own = v.own
        r.own_params = v.own_params
        at = self.len + VIEW_RECORD
        base = ctypes.addressof(v)
        for src, size in (
            (View.state.offset, r.state_bytes),
            (View.neighbours.offset, nn * BODY),
            (View.extra_leaders.offset, ne * BODY),
            (View.obstacles.offset, no * OBSTACLE),
        ):
            if size:
                ctypes.memmove((ctypes.c_char * size).from_buffer(self.buf, at), base + src, size)
            at += size
        self.len = at
        self.head.n_views += 1

    def finish(self, send_stamp_ns: int = 0, tick_if_empty: int = STOP_TICK) -> int:
        """Writes the header (tick ``tick_if_empty`` when no view was pushed, as a stop does);
        returns the batch's length in bytes."""
        if self.head.n_views == 0:
            self.head.tick = tick_if_empty
        self.head.send_stamp_ns = send_stamp_ns
        self.head.bytes = self.len
        dst = (ctypes.c_char * VIEW_BATCH_HEAD).from_buffer(self.buf, 0)
        ctypes.memmove(dst, ctypes.addressof(self.head), VIEW_BATCH_HEAD)
        return self.len


# --- Command batches ------------------------------------------------------------------------


def command_slots(buf, n: int, offset: int = 0) -> Tuple[CommandBatch, List[Command]]:
    """The header and ``n`` command slots of a command batch in ``buf`` (a writable buffer),
    in place, with ``n_commands`` set to ``n``. The slots hold what the buffer held."""
    need = COMMAND_BATCH_HEAD + n * COMMAND
    have = _nbytes(buf)
    if have - offset < need:
        raise BatchError(f"a command batch of {n} commands needs {need} bytes, the buffer has {have - offset}")
    head = CommandBatch.from_buffer(buf, offset)
    head.n_commands = n
    at = offset + COMMAND_BATCH_HEAD
    return head, [Command.from_buffer(buf, at + k * COMMAND) for k in range(n)]


def read_command_batch(buf, max_commands: int) -> Tuple[CommandBatch, List[Command]]:
    """The header and the commands of the command batch in ``buf``, in place; raises
    :class:`BatchError` when the buffer cannot hold what the header counts, or it counts more
    than ``max_commands``."""
    buf = _writable(buf)
    have = _nbytes(buf)
    if have < COMMAND_BATCH_HEAD:
        raise BatchError(f"a command batch of {have} bytes, {COMMAND_BATCH_HEAD} needed")
    head = CommandBatch.from_buffer(buf, 0)
    n = head.n_commands
    if n > max_commands:
        raise BatchError(f"malformed command batch: {n} commands, the agent has {max_commands} UAVs")
    need = COMMAND_BATCH_HEAD + n * COMMAND
    if have < need:
        raise BatchError(f"a command batch of {have} bytes, {need} needed")
    return head, [Command.from_buffer(buf, COMMAND_BATCH_HEAD + k * COMMAND) for k in range(n)]


# --- The host's validation (docs/wire.md, Validation) ---------------------------------------


def out_of_limits(cmd: Command, own_params: OwnParams, z: float, climb_horizon: float) -> Optional[Tuple[str, float, Tuple[float, float]]]:
    """The first setpoint of a fixed-wing command outside what the host accepts, as
    ``(field, value, (lo, hi))``, or None. (A point-mass command has no limits.) The host's
    ``climb_horizon`` is ``max(params.t_h, params.tau_a + params.tau_b)``."""
    if cmd.kind == DYNAMICS_POINT_MASS:
        return None
    if not own_params.v_min <= cmd.v_c <= own_params.v_max:
        return "v_c", cmd.v_c, (own_params.v_min, own_params.v_max)
    if not -math.pi <= cmd.psi_c <= math.pi:
        return "psi_c", cmd.psi_c, (-math.pi, math.pi)
    reach = own_params.climb_max * climb_horizon
    if not abs(cmd.h_c - z) <= reach:
        return "h_c", cmd.h_c, (z - reach, z + reach)
    return None


def not_finite(cmd: Command) -> Optional[Tuple[str, float]]:
    """The first of ``v_c, psi_c, h_c, u`` that is not finite, as ``(field, value)``, or None."""
    for name in ("v_c", "psi_c", "h_c"):
        v = getattr(cmd, name)
        if not math.isfinite(v):
            return name, v
    for k in range(3):
        if not math.isfinite(cmd.u[k]):
            return f"u[{k}]", cmd.u[k]
    return None
