"""Message schemas: one frozen dataclass per message, msgpack on the wire.

Every message is a msgpack map with ``_s`` (schema name) and ``_v`` (schema
version) beside its fields. :meth:`Message.decode` checks the schema, the
version and every field's type, and raises :class:`MessageError` for
anything else: garbage bytes, another schema, a newer version, a missing or
mistyped field, a non-finite float, an oversized payload. Fields a decoder
does not know are ignored, so a newer sender can add optional fields.

Units are in the field names (``range_cm``, ``yaw_rad``); cells are [x, y].
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
import zlib
from typing import Any, ClassVar, TypeVar, Union, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

from common.cells import Heading
from common.errors import MessageError

MAX_PAYLOAD_BYTES = 64 << 20  # larger payloads are refused before decoding [bytes]

M = TypeVar("M", bound="Message")


class Message:
    """Base of every schema. Subclasses are frozen dataclasses with SCHEMA and VERSION."""

    SCHEMA: ClassVar[str]
    VERSION: ClassVar[int] = 1
    _hints: ClassVar[dict[str, Any]]

    def encode(self) -> bytes:
        body: dict[str, Any] = {"_s": self.SCHEMA, "_v": self.VERSION}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            body[f.name] = _to_wire(getattr(self, f.name))
        return msgpack.packb(body, use_bin_type=True)

    @classmethod
    def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
        body = unpack(payload)
        return cls.from_wire(body)

    @classmethod
    def from_wire(cls: type[M], body: Any) -> M:
        if not isinstance(body, dict):
            raise MessageError(f"{cls.SCHEMA}: expected a map, got {type(body).__name__}")
        schema = body.get("_s")
        if schema != cls.SCHEMA:
            raise MessageError(f"expected schema {cls.SCHEMA}, got {schema!r}")
        version = body.get("_v")
        if isinstance(version, bool) or not isinstance(version, int):
            raise MessageError(f"{cls.SCHEMA}: missing or bad schema version {version!r}")
        if version > cls.VERSION:
            raise MessageError(f"{cls.SCHEMA}: version {version} is newer than {cls.VERSION}")
        hints = _hints_of(cls)
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name in body:
                values[f.name] = _check(hints[f.name], body[f.name], f"{cls.SCHEMA}.{f.name}")
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise MessageError(f"{cls.SCHEMA}: missing field {f.name!r}")
        try:
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise MessageError(f"{cls.SCHEMA}: {exc}") from None


def unpack(payload: bytes | bytearray | memoryview) -> Any:
    """msgpack bytes to Python values; MessageError on garbage or oversize."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload of {len(payload)} bytes is over {MAX_PAYLOAD_BYTES}")
    try:
        return msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise MessageError(f"not a msgpack message: {type(exc).__name__}: {exc}") from None


def decode_any(payload: bytes | bytearray | memoryview, *schemas: type[Message]) -> Message:
    """Decode a payload that may be any of ``schemas``, chosen by its ``_s`` field."""
    body = unpack(payload)
    name = body.get("_s") if isinstance(body, dict) else None
    for cls in schemas:
        if cls.SCHEMA == name:
            return cls.from_wire(body)
    raise MessageError(f"unexpected schema {name!r}; expected one of "
                       + ", ".join(c.SCHEMA for c in schemas))


def _hints_of(cls: type) -> dict[str, Any]:
    cached = cls.__dict__.get("_hints_cache")
    if cached is None:
        cached = get_type_hints(cls)
        setattr(cls, "_hints_cache", cached)
    return cached


def _to_wire(value: Any) -> Any:
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (tuple, list)):
        return [_to_wire(v) for v in value]
    if isinstance(value, dict):
        return {_to_wire(k): _to_wire(v) for k, v in value.items()}
    return value


def _check(tp: Any, value: Any, where: str) -> Any:
    """Check ``value`` against annotation ``tp``; return it in its Python form."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _check(arg, value, where)
            except MessageError as exc:
                errors.append(str(exc))
        raise MessageError(errors[0] if errors else f"{where}: bad value")
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except (ValueError, TypeError):
            names = ", ".join(str(m.value) for m in tp)
            raise MessageError(f"{where}: expected one of {names}, got {value!r}") from None
    if tp is bool:
        if not isinstance(value, bool):
            raise MessageError(f"{where}: expected a boolean, got {type(value).__name__}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise MessageError(f"{where}: expected an integer, got {type(value).__name__}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MessageError(f"{where}: expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise MessageError(f"{where}: {value} is not a finite number")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise MessageError(f"{where}: expected a string, got {type(value).__name__}")
        return value
    if tp is bytes:
        if not isinstance(value, (bytes, bytearray)):
            raise MessageError(f"{where}: expected bytes, got {type(value).__name__}")
        return bytes(value)
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise MessageError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise MessageError(f"{where}: expected {len(args)} items, got {len(value)}")
        return tuple(_check(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        key_t, val_t = get_args(tp)
        if not isinstance(value, dict):
            raise MessageError(f"{where}: expected a map, got {type(value).__name__}")
        return {_check(key_t, k, f"{where} key"): _check(val_t, v, f"{where}[{k!r}]")
                for k, v in value.items()}
    raise TypeError(f"unsupported annotation {tp!r} at {where}")  # a bug in a schema


def message(schema: str, version: int = 1) -> typing.Callable[[type[M]], type[M]]:
    """Class decorator: a frozen dataclass registered as a message schema."""

    def wrap(cls: type[M]) -> type[M]:
        cls.SCHEMA = schema
        cls.VERSION = version
        return dataclasses.dataclass(frozen=True)(cls)

    return wrap


CellT = tuple[int, int]


# --- robot -----------------------------------------------------------------

@message("gridnav.Odom")
class Odom(Message):
    """Odometry from the wheel tachos, as the NXT stacks compute it."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float        # 0 = east, counter-clockwise positive
    v_mps: float
    w_radps: float
    # The pose the primitives steer by: the same integration plus the fixes the white lines
    # gave (x, y, yaw); the raw pose above drifts. (ROS: map -> odom is est * odom^-1.)
    est: tuple[float, float, float] | None = None


@message("gridnav.Sonar")
class Sonar(Message):
    t_s: float
    range_cm: int         # 0..255, 255 = no echo
    mount_rad: float      # sonar mount angle in the robot frame, 0 = ahead


@message("gridnav.Light")
class Light(Message):
    t_s: float
    level: int            # reflected light [%], green ~35, white ~60


@message("gridnav.JointStates")
class JointStates(Message):
    t_s: float
    names: tuple[str, ...]
    position_rad: tuple[float, ...]
    velocity_radps: tuple[float, ...]


# Teleop's limits: beyond what an NXT drives, refused (not clamped) by the robot and the bridges.
MAX_LINEAR_MPS = 1.0
MAX_ANGULAR_RADPS = 20.0


@message("gridnav.CmdVel")
class CmdVel(Message):
    linear_mps: float
    angular_radps: float


@message("gridnav.Angle")
class Angle(Message):
    target_rad: float     # sonar mount target in the robot frame


@message("gridnav.SimClock")
class SimClock(Message):
    t_s: float


@message("gridnav.SimTruth")
class SimTruth(Message):
    """The simulator's true state, for tests and viewers."""

    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    cones: tuple[CellT, ...] = ()
    faults: tuple[str, ...] = ()


@message("gridnav.RobotStatus")
class RobotStatus(Message):
    """The robot role's state: what it believes and what it is doing."""

    t_s: float
    state: str                       # idle, busy, fault
    cell: CellT
    heading: str
    command: str | None = None       # the running nav/cmd op
    commands: int = 0                # nav/cmd commands finished
    faults: tuple[str, ...] = ()
    heading_fixes: int = 0           # line squarings that fixed the heading
    lines_missed: int = 0            # lines crossed between two light readings, found again
    lines_counted: int = 0           # lines crossed between two readings, the firmware counted
    backend: str = "sim"
    link: str = "up"                 # the brick: connected, connecting, lost (sim: up)


# --- mapping ----------------------------------------------------------------

@message("gridnav.Observation")
class Observation(Message):
    """What a sensor saw: each cell blocked (True) or free (False). ``id``: sent as a query,
    unique to its sender; a query again with the same id (a retry) is answered as the
    first was, not applied twice."""

    cells: tuple[tuple[int, int, bool], ...]
    source: str = "sonar"
    t_s: float = 0.0
    id: str | None = None


@message("gridnav.ForgetTick")
class ForgetTick(Message):
    """``count`` completed moves (or re-scans while shut in): blocked cells age. ``id``: as
    :class:`Observation`'s (a tick retried after its reply was late must not age the
    cells twice)."""

    count: int = 1
    source: str = "navigation"
    id: str | None = None


@message("gridnav.GridDelta")
class GridDelta(Message):
    """A change to the grid since revision ``base_rev``.

    Apply ``ticks`` forget ticks first (every blocked cell's counter drops by
    one per tick; cells that reach zero are free), then ``cells``: each
    [x, y, blocked, counter]. The distance field is not sent; it follows from
    the blocked mask and the goal (common.grid_model.GridModel applies a
    delta and updates its field incrementally). A receiver whose revision is
    not ``base_rev`` queries the full state instead.
    """

    rev: int
    base_rev: int
    ticks: int = 0
    cells: tuple[tuple[int, int, bool, int], ...] = ()
    replans: int = 0


@message("gridnav.GridState")
class GridState(Message):
    """The full grid, for late joiners (the reply to a ``map/grid`` query).

    ``blocked`` is the mask, row-major [y, x], bit-packed (numpy.packbits)
    then zlib-compressed; ``counters`` one little-endian int32 per blocked
    cell in the same order (-1 = permanent); ``field`` the distance field as
    little-endian int32, zlib-compressed.
    """

    rev: int
    rows: int
    cols: int
    start: CellT
    goal: CellT
    blocked: bytes
    counters: bytes
    field: bytes
    replans: int = 0
    unknown_map: bool = False
    forget_after_moves: int = 0
    cell_size_m: float = 0.30        # the side of a cell (the map file's cell_size_m)

    def __post_init__(self) -> None:
        if not 0.0 < self.cell_size_m <= 5.0:
            raise ValueError(f"bad cell size {self.cell_size_m}")
        if not (0 < self.rows <= 1 << 14 and 0 < self.cols <= 1 << 14):
            raise ValueError(f"bad size {self.rows} x {self.cols}")

    @staticmethod
    def pack_mask(mask: np.ndarray) -> bytes:
        return zlib.compress(np.packbits(mask.astype(bool).reshape(-1)).tobytes(), 1)

    def blocked_mask(self) -> np.ndarray:
        n = self.rows * self.cols
        try:
            bits = np.frombuffer(_inflate(self.blocked, (n + 7) // 8 + 1), dtype=np.uint8)
        except zlib.error as exc:
            raise MessageError(f"{self.SCHEMA}.blocked: {exc}") from None
        if bits.size != (n + 7) // 8:
            raise MessageError(f"{self.SCHEMA}.blocked: {bits.size} bytes for {n} cells")
        return np.unpackbits(bits, count=n).astype(bool).reshape(self.rows, self.cols)

    def counter_values(self, count: int) -> np.ndarray:
        values = np.frombuffer(self.counters, dtype="<i4")
        if values.size != count:
            raise MessageError(f"{self.SCHEMA}.counters: {values.size} values for {count} cells")
        return values.astype(np.int32)

    def distance_field(self) -> np.ndarray:
        n = self.rows * self.cols
        try:
            raw = _inflate(self.field, 4 * n + 1)
        except zlib.error as exc:
            raise MessageError(f"{self.SCHEMA}.field: {exc}") from None
        if len(raw) != 4 * n:
            raise MessageError(f"{self.SCHEMA}.field: {len(raw)} bytes for {n} cells")
        return np.frombuffer(raw, dtype="<i4").astype(np.int32).reshape(self.rows, self.cols)


def _inflate(data: bytes, max_len: int) -> bytes:
    """zlib-decompress at most ``max_len`` bytes: a zip bomb stops there."""
    d = zlib.decompressobj()
    out = d.decompress(data, max_len)
    if d.unconsumed_tail:
        raise MessageError(f"compressed data expands past {max_len} bytes")
    return out


# --- navigation -----------------------------------------------------------------

@message("gridnav.NavStatus")
class NavStatus(Message):
    """The mission as the navigation role sees it; ``outcome`` is set at the end."""

    state: str                       # starting, planning, scanning, moving, shut_in, reached, ...
    cell: CellT
    heading: str
    t_s: float = 0.0                 # simulated (or robot) time since the mission started
    path: tuple[CellT, ...] = ()     # the planned path from the current cell
    moves: int = 0
    scans: int = 0
    replans: int = 0
    outcome: str | None = None       # reached, unreachable, timeout, stopped, error
    visited: tuple[CellT, ...] = ()  # the cells visited, start first (sent with the outcome)
    start: CellT = (0, 0)
    goal: CellT = (0, 0)
    strategy: str = "fast"
    detail: str | None = None
    distance: int = -1               # cells from here to the goal on the map as known (-1: none)


# --- nav/cmd: the robot's motion commands ------------------------------------------

class NavOp(enum.Enum):
    """What a ``nav/cmd`` request asks the robot to do (the seed's primitives, and stop)."""

    ROTATE = "rotate"      # turn in place to an absolute heading
    ADVANCE = "advance"    # along the heading to the middle of the next cell (or of ``to``)
    CENTER = "center"      # re-centre in the cell on its lines
    SCAN = "scan"          # look at neighbouring cells with the sonar
    STOP = "stop"          # cancel the running command, halt the motors
    WAIT = "wait"          # stand still for ``settle_s`` of robot time (a fleet robot's turn)


class NavError(enum.Enum):
    """Why a ``nav/cmd`` command did not succeed; each says what a client may do next."""

    BAD_REQUEST = "bad_request"          # not a valid request: nothing moved
    BUSY = "busy"                        # another command is running: wait for it
    BLOCKED = "blocked"                  # a cone (or the arena's edge) in the way
    FAULT = "fault"                      # the hardware failed: a collision, a lost brick
    STOPPED = "stopped"                  # cancelled by a stop request or the robot's shutdown
    TELEOP = "teleop"                    # teleop took the robot over (nxt/cmd_vel): the next
    #                                      command waits until it ends and the robot re-localised
    NAVIGATION_GONE = "navigation_gone"  # cancelled because the navigation role went out of
    #                                      sight (a broken link): send it again once back
    NO_LINE = "no_line"                  # no white line where one was expected
    TIMEOUT = "timeout"                  # the primitive ran past its time limit


MAX_SCAN_DIRECTIONS = 8
MAX_SCAN_TIMING_S = 30.0
MAX_SETTLE_DEG = 45.0


@message("gridnav.NavRequest")
class NavRequest(Message):
    """A motion command, sent as a query on ``nav/cmd``; the reply is a :class:`NavReply`.

    ``rotate`` needs ``heading``; ``wait`` needs ``settle_s`` (it stands still
    that long in robot time: on one clock with other robots, a wait is time
    that passes, where a pause between commands stops the clock); ``scan`` takes ``directions`` (absolute, the
    seed's S, E, N, W when absent) and may override the seed's 2 s settle and
    1 s window: ``settle_s`` waits that long in each direction, ``settle_deg``
    waits in each direction until the robot's model of the sonar mount says the
    head rings within that many degrees; ``advance`` with ``guard`` watches ahead with the sonar and
    stops, back in its cell, if a cone appears. ``advance`` with ``to`` (a cell
    straight ahead) drives there in one run, counting the lines, without
    stopping in the cells between; it names the cell, not a count, so a
    command sent again after a run cut short goes only the rest of the way.
    ``advance`` with ``look_at`` (cells of the run, in order) and as many
    ``directions`` (each to the side) looks that way with the sonar mount as it
    drives into each of those cells (``settle_deg``, ``window_s`` as for a
    scan): a free cell aside ends the run there, a cone lets it drive on
    without stopping; the reply's ``blocked`` and ``range_cm`` say what the
    last look saw. ``advance`` with ``final`` is the last move of a goal: nothing follows
    it, so the robot squares on a line of the run only where its heading would not hold
    to the end's middle (within a centimetre), not to keep it for the moves after.
    ``id`` makes a retry safe: the
    robot answers a repeated id from memory, or attaches it to the running
    command, and never runs it twice.
    """

    op: NavOp
    id: int | str | None = None
    heading: Heading | None = None
    directions: tuple[Heading, ...] | None = None
    settle_s: float | None = None
    window_s: float | None = None
    guard: bool = False
    to: CellT | None = None
    settle_deg: float | None = None
    look_at: tuple[CellT, ...] | None = None
    final: bool = False

    def __post_init__(self) -> None:
        if self.final and self.op is not NavOp.ADVANCE:
            raise ValueError("final: an advance's, the last move of a goal")
        if self.look_at is not None and (self.op is not NavOp.ADVANCE or
                                         self.directions is None or
                                         len(self.directions) != len(self.look_at)):
            raise ValueError("look_at: an advance, and as many directions, one to look each")
        if self.op is NavOp.ROTATE and self.heading is None:
            raise ValueError("rotate needs a heading (N, E, S or W)")
        if self.op is NavOp.WAIT and self.settle_s is None:
            raise ValueError("wait needs settle_s, the seconds to stand still")
        if self.directions is not None and not 0 < len(self.directions) <= MAX_SCAN_DIRECTIONS:
            raise ValueError(f"directions: expected 1 to {MAX_SCAN_DIRECTIONS} of N, E, S, W")
        for name in ("settle_s", "window_s"):
            value = getattr(self, name)
            if value is not None and not 0.0 <= value <= MAX_SCAN_TIMING_S:
                raise ValueError(f"{name}: expected seconds between 0 and {MAX_SCAN_TIMING_S:g}, "
                                 f"got {value}")
        if self.settle_deg is not None and not 0.1 <= self.settle_deg <= MAX_SETTLE_DEG:
            raise ValueError(f"settle_deg: expected degrees between 0.1 and {MAX_SETTLE_DEG:g}, "
                             f"got {self.settle_deg}")
        if self.settle_deg is not None and self.settle_s is not None:
            raise ValueError("settle_s and settle_deg: one or the other")


@message("gridnav.NavReply")
class NavReply(Message):
    """The answer to a :class:`NavRequest`, sent once the command has finished (or was refused).

    ``cell`` and ``heading`` are what the robot believes after the command;
    ``t_s`` its time (simulated, or the wall clock beside a real brick). A
    scan's reply has, per direction asked, ``blocked`` and ``range_cm`` (the
    minimum reading, 255 = no echo).
    """

    ok: bool
    cell: CellT
    heading: Heading
    t_s: float
    op: NavOp | None = None
    id: int | str | None = None
    error: NavError | None = None
    detail: str | None = None
    blocked: dict[Heading, bool] | None = None
    range_cm: dict[Heading, int] | None = None


# --- nav/goal: goals as a service -------------------------------------------------------

@message("gridnav.NavGoal")
class NavGoal(Message):
    """A request to the navigation role: ``go`` to cell ``to`` (a new goal, replacing the
    current one), ``cancel`` the current goal (the robot stops where it is and waits), or
    ``check`` (nothing changes; the answer says the asker may set goals)."""

    op: str = "go"                   # go, cancel, check
    to: CellT | None = None
    source: str = ""                 # who asked (bridge, teleop, page): for the log


@message("gridnav.NavGoalReply")
class NavGoalReply(Message):
    """The answer: ``accepted``, or refused with ``reason`` (outside, on_cone, unreachable,
    busy, bad_request)."""

    accepted: bool
    goal: CellT | None = None
    reason: str | None = None
    detail: str | None = None


# --- fleet/step: the coordinator's cell hand-overs ---------------------------------

@message("gridnav.FleetStep")
class FleetStep(Message):
    """A robot of a fleet asks where to go next; ``cell`` is where it is now (an arrival).
    ``blocked``: the cell it was handed holds a cone (its sonar saw it), so it stayed."""

    robot: str
    cell: CellT
    blocked: CellT | None = None


@message("gridnav.FleetGrant")
class FleetGrant(Message):
    """The coordinator's answer: drive into ``cell`` now, or wait (``cell`` None), or ``done``
    (the robot's route has ended; ``detail`` says why when not at its goal). ``shut_in``:
    wait, with no way to the goal on the map as known (an unknown map's cones, which age:
    the coordinator plans again as they are forgotten or seen gone)."""

    cell: CellT | None = None
    done: bool = False
    detail: str | None = None
    shut_in: bool = False


@message("gridnav.FleetGoal")
class FleetGoal(Message):
    """A robot of a fleet has a new goal (its navigation role accepted it from ``nav/goal``):
    the coordinator plans the fleet again. Answered with a NavGoalReply."""

    robot: str
    to: CellT
    source: str = ""


@message("gridnav.FleetHold")
class FleetHold(Message):
    """Hold the fleet (every robot stops at the end of the cell it is driving to and waits) or
    let it go on. Answered with a ControlReply."""

    hold: bool
    source: str = ""


@message("gridnav.SimCone")
class SimCone(Message):
    """Put a cone in (``present``) or take one out of a simulated arena's cell: an operator's
    event. Answered with a ControlReply; a real brick's role refuses it."""

    cell: CellT
    present: bool
    source: str = ""


@message("gridnav.ControlReply")
class ControlReply(Message):
    """Done (``accepted``), or refused with ``reason`` and ``detail``."""

    accepted: bool
    reason: str | None = None
    detail: str | None = None


def control_reply(payload: bytes, cls: type[M], act: typing.Callable[[M], Message],
                  refusal: type[ControlReply] | type[NavGoalReply] = ControlReply) -> bytes:
    """``act`` on the request decoded from ``payload``; a bad one refused (a ``refusal``
    with reason ``bad_request``)."""
    try:
        msg = cls.decode(payload)
    except MessageError as exc:
        return refusal(accepted=False, reason="bad_request", detail=str(exc)).encode()
    return act(msg).encode()


@message("gridnav.FleetStatus")
class FleetStatus(Message):
    """The coordinator's hand-overs: the cells each robot holds now (where it is, and those it
    drives over and to), and the robots given up for gone."""

    held: dict[str, tuple[CellT, ...]]
    gone: tuple[str, ...] = ()


SCHEMAS: tuple[type[Message], ...] = (Odom, Sonar, Light, JointStates, CmdVel, Angle, SimClock,
                                      SimTruth, RobotStatus, Observation, ForgetTick, GridDelta,
                                      GridState, NavStatus, NavRequest, NavReply, NavGoal,
                                      NavGoalReply, FleetStep, FleetGrant, FleetGoal, FleetHold,
                                      SimCone, ControlReply, FleetStatus)
