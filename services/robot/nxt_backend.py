"""The real-NXT backend: the hardware interface over nxt-python.

The brick is slow (USB ~10-20 ms a request, Bluetooth ~100-150 ms; an
ultrasonic read is three I2C telegrams) and nxt-python's Brick is not safe
to share between threads. So one owner thread talks to it:

- motor powers are queued and sent only when they change, at the top of each
  cycle or, while the owner waits for replies over a socket, at once (over
  Bluetooth a command had waited ~40 ms for the owner at the median); how
  long a move takes to reach the brick is measured (:meth:`NxtHardware.command_delay_s`);
- the tachos are polled at ``tacho_hz``, each set stamped with when it was
  read; the light sensor and the sonar only when a primitive waits for a
  reading newer than the last one (telemetry reads the last values and asks
  for nothing), so every reading a primitive gets was asked for after it
  asked: never a value left over from before a pause or from where the sonar
  pointed a moment ago;
- where the brick answers requests sent back to back, in order (checked as
  it connects: :meth:`NxtHardware._probe_pipeline`), the tachos and the
  light are asked for in batches, the next on its way while the last one's
  replies come in: a Bluetooth link carries a telegram every ~30 ms but a
  round trip takes four, a USB one a telegram every few milliseconds but a
  round trip takes ~15; the sonar's I2C transaction rides in a batch too
  (its LS_WRITE first, its LS_READ last): over Bluetooth one round trip a
  reading, not nxt-python's three. A brick that does not is asked one
  request at a time;
- on any error the owner tries to stop the motors, drops the brick, reports
  the link as lost and reconnects with backoff; after a reconnect it stops
  every motor first and keeps the tachos continuous, so odometry goes on.

The robot role's loop reads cached values, and :meth:`NxtHardware.tick`
raises :class:`BrickLost` while the brick is gone, which aborts the running
command. A lost brick never gets a new motor command; whatever it was doing
when the link broke, it is told to stop as soon as it is back.

Nothing talks to the brick before :meth:`NxtHardware.open`, which starts the
owner thread and waits for the first connection; :meth:`NxtHardware.close`
stops the motors and the thread.
"""

from __future__ import annotations

import logging
import math
import select
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from common import brick_program
from common.brick_program import Edge, StopOn, Watch
from common.errors import ConfigError, GridnavError
from common.robot_config import RobotConfig
from services.robot.hardware import LineEdge, Reading, straight_move
from services.robot.odometry import RATE_MIN_S

logger = logging.getLogger(__name__)

RECONNECT_S = (0.2, 5.0)  # first and longest wait between connection attempts
SLOW_LINK_S = 0.06        # a cycle slower than this: Bluetooth-like, every telegram counts
SEARCH_KEEP_S = 0.1       # a sensor asked for this recently is read on, every cycle
LIGHT_FIRST_S = 0.025     # tachos slower than this, not batched (USB): while the light is
                          # searched, they are read every other cycle, the light every cycle
PACE_PROBES = 3           # tacho reads timed at connection, for the link's first pace
PROGRAM_PROBES = 3        # round trips timed at the first connection: is the link slow?
MOUNT_SETTLE_S = 1.0      # the mount's tacho is read this long after its motor stopped
POWER_DEADBAND = 3        # a running motor's power is resent when it changes by this much
MODE_ON = 0x01            # SET_OUTPUT_STATE's mode: MOTORON
IN_VALUES_REPLY = 16      # GET_INPUT_VALUES's reply: 3 header bytes, 5 of state, 4 values
SPACINGS_KEPT = 25        # the link's spacing of two replies is the median of this many
BATCHES_AHEAD = 1         # batches left on their way while the oldest one's replies are read
COMMAND_POLL_S = 0.003    # waiting for replies, a motor command asked meanwhile goes out this soon
WAITED_S = 0.0005         # a reply read within this of asking the link for it was there already
OUT_STATE_REPLY = 25      # GET_OUTPUT_STATE's reply: 3 header bytes, 6 of state, 4 counters
# The tacho counter odometry reads, in nxt-python's get_output_state tuple: the rotation count.
# The firmware resets its internal tacho count (the first) whenever a command sets a new
# goal, a tacho limit: every firmware move; the block count, with RESET_MOTOR_POSITION.
ROTATION = 9
LS_READ_REPLY = 20        # LS_READ's reply: 3 header bytes, the count, 16 data bytes
US_ADDRESS, US_DISTANCE = 0x02, 0x42  # the ultrasonic's I2C address, its first distance register
I2C_PENDING = 0x20        # a reply's status: the I2C transaction is not over
STALL_SHARE = 2.0         # a round trip longer than this many quickest ones was held up
REST_READ_S = 0.5         # wheels at rest: read this often while the sonar's batches go on
STEADY_DPS = 20.0         # both wheels turning one way at least this fast [deg/s]: driving
STEADY_SHARE = 0.5        # slower than this share of the pair's smoothed rate: stopping
MESSAGE_READ_REPLY = 64   # MESSAGE_READ's reply: 3 header bytes, inbox, size, 59 bytes
EMPTY_MAILBOX = 0x40      # its status when the program has noted nothing new
PROGRAM_START_S = 2.0     # the brick's UI starts a program within this of START_PROGRAM
TACHOS_KEPT = 200         # each wheel's reads kept, to place the program's crossings by
EDGE_PLACE_S = 1.0        # a crossing not between two of them by this long after: dropped
PLACE_AGREE_S = 0.1       # the two wheels placed it this close in time: the same moment


@dataclass
class _Batch:
    """Requests asked for together (:meth:`NxtHardware._batch`), and the motor states read."""

    asks: list[tuple[Any, int, int]]  # opcode, port, the reply's size
    ports: tuple[int, ...]            # the motors asked for: 0 left, 1 right, 2 mount
    seqs: tuple[int, int]             # the wheels' and the mount's last moves sent before it
    sent_s: float
    queued: int                       # requests still on their way when it went out
    states: list[tuple[int, int, float]] = field(default_factory=list)  # run state, tacho, read
    answered_s: float = 0.0           # when its last reply came
    out_s: float = 0.0                # when the link began to send its first request
    first_read_s: float | None = None  # where its first reply was placed
    last: tuple[float, float] | None = None  # its last reply read: when it came, where placed
    sonar_pending: bool = False       # its LS_READ found the I2C transaction not over


class BrickLost(GridnavError):
    """The brick is not connected (now)."""


class NxtHardware:
    """:class:`services.robot.hardware.Hardware` over an nxt-python Brick.

    ``pipelined``: the brick answers requests sent back to back, each in turn, and reads
    are batched (True), or it is asked one request at a time (False); None: checked as it
    connects (:meth:`_probe_pipeline`)."""

    def __init__(self, connect: Callable[[], Any], config: RobotConfig,
                 connect_timeout_s: float = 30.0, pipelined: bool | None = None) -> None:
        # nxt-python logs a traceback for every refused connection; while the
        # brick is away that is every retry. The loss is reported here instead.
        logging.getLogger("nxt.backend.socket").setLevel(logging.CRITICAL)
        self._connect = connect
        self.cfg = config
        self.connect_timeout_s = connect_timeout_s
        self._lock = threading.Lock()
        self._want = [0, 0, 0]               # left, right, mount: powers in robot terms
        self._tachos = (0.0, 0.0, 0.0)      # wheel and mount degrees, continuous
        self._tacho_t = 0.0                 # when they were read [s, this backend's time]
        self._raw = (0, 0, 0)               # the motors' own counts, as last read
        self._wheels_still = False          # the wheels' counts the same two reads running
        self._wheel_last: list[tuple[int, float] | None] = [None, None]  # count, when read
        # Both wheels' ways (forward +1, back -1) and their speed [deg/s], moving steadily.
        self._pair_rate: tuple[tuple[int, int], float] | None = None
        # Both wheels synced by the firmware at (power, turn, which run); what the brick was
        # last told. A run begun anew is sent even as the last one was: told to stop and to
        # run again before the owner's next cycle (the brick had braked the last run by
        # itself), the same command looked sent, and the robot stood still.
        self._sync: tuple[int, int, int] | None = None
        self._sync_sent: tuple[int, int, int] | None = None
        self._sync_runs = 0
        self._tacho_interval = 0.0          # between two tacho reads, smoothed [s]
        self._rt_min = math.inf             # the quickest batch's first round trip [s]
        self._plain_rt_min = math.inf       # the quickest request asked the plain way [s]
        self._inflight: deque[_Batch] = deque()  # batches asked for, not yet answered
        # Requests sent back to back, answered in order (None: not known yet, checked as the
        # brick connects; False after a failed check).
        self._pipelined = pipelined
        self._rx = b""                      # replies received, not yet parsed
        self._parts: dict[str, Any] | None = None  # the connected brick's, while it is served
        # Between two replies of one batch as they came, lately (see _spacing) [s].
        self._spacings: deque[float] = deque(maxlen=SPACINGS_KEPT)
        self._link_free_s = 0.0             # when the link has sent what it was handed (see _handed)
        self._move_asked = 0.0              # when the primitives asked for the last move [monotonic]
        self._command_delay = 0.0           # from a move asked to its telegram at the brick, smoothed
        # A tacho-limited move of the wheels: (left deg, right deg, power, seq), or None;
        # the move the brick has started, and the last one it reported done.
        self._move: tuple[float, float, int, int] | None = None
        self._move_seq = self._move_sent_seq = self._move_done_seq = 0
        # The same for a tacho-limited move of the mount: (deg, power, seq), or None.
        self._mount_move: tuple[float, int, int] | None = None
        self._mount_seq = self._mount_sent_seq = self._mount_done_seq = 0
        self._mount_busy_until = -math.inf  # read the mount's tacho until then
        self._mount_other = False           # the mount was read last cycle (see _read_tachos)
        self._offset = (0.0, 0.0, 0.0)
        self._readings: dict[str, Reading | None] = {"light": None, "sonar": None}
        self._wanted = {"light": -math.inf, "sonar": -math.inf}  # a reading asked for since
        # When one was last asked for (the program's crossings: waited for).
        self._asked_at = {"light": -math.inf, "sonar": -math.inf, "edges": -math.inf}
        self._placed_at = -math.inf         # a light reading with tachos read with it, asked then
        # The brick program that notes the light's crossings (common.brick_program): running,
        # what it was told last and is to be told, its crossings in the host's tachos (not
        # yet placed in time), those placed, and the wheels' tacho reads that place them.
        self._edges_on = False
        self._program_wanted: bool | None = None  # brick.edge_program "auto": by the link, once
        self._watch: tuple[Watch, int] | None = None  # the watch, and each arming's number
        self._watch_sent: tuple[Watch, int] | None = None
        # What the program noted: onto white, the wheels' counts as the brick has them, and
        # when the host read it.
        self._edges_raw: deque[tuple[bool, int, int, float]] = deque(maxlen=32)
        self._edges: deque[LineEdge] = deque(maxlen=32)
        # Each wheel's reads as they came: when the brick read it, the count it had.
        self._wheel_reads: tuple[deque[tuple[float, int]], ...] = (
            deque(maxlen=TACHOS_KEPT), deque(maxlen=TACHOS_KEPT))
        self.edges_untimed = 0              # crossings no two tacho reads placed in time
        self._edges_empty_s = -math.inf     # a read of them sent then found none left
        self._edges_more = False            # the last read of them found one: more may wait
        self.link = "connecting"
        self.connects = 0
        self.last_error: str | None = None
        self._t0 = time.monotonic()
        self._next_tick = self._t0
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._connected = threading.Event()
        self._thread = threading.Thread(target=self._owner, name="nxt-owner", daemon=True)

    def open(self, stop: threading.Event | None = None) -> None:
        """Start the owner thread and wait for the brick; GridnavError if it does not answer."""
        if not self._thread.is_alive():
            self._thread.start()
        deadline = time.monotonic() + self.connect_timeout_s
        while not self._connected.wait(0.1):
            if stop is not None and stop.is_set():
                return
            if time.monotonic() > deadline:
                raise GridnavError(f"no NXT brick within {self.connect_timeout_s:g} s: "
                                   f"{self.last_error}")

    # --- the hardware interface (called from the robot role's loop) -------------------

    def now(self) -> float:
        return time.monotonic() - self._t0

    def tick(self, dt_s: float) -> None:
        self._next_tick = max(self._next_tick + dt_s, time.monotonic() - dt_s)
        delay = self._next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if self.link != "connected":
            raise BrickLost(f"the brick is {self.link}" +
                            (f" ({self.last_error})" if self.last_error else ""))

    def set_wheel_power(self, left: int, right: int) -> None:
        with self._lock:
            self._want[0], self._want[1] = _clamp(left), _clamp(right)
            self._move = None  # a plain power cancels a move, and a synced drive
            self._sync = None
        self._wake.set()

    def move_wheels(self, left_deg: float, right_deg: float, power: int) -> None:
        with self._lock:
            self._want[0] = self._want[1] = 0
            self._sync = None
            self._move_seq += 1
            self._move = (left_deg, right_deg, _clamp(power), self._move_seq)
            self._move_asked = time.monotonic()
        self._wake.set()

    def drive_synced(self, power: int, turn: int = 0) -> None:
        with self._lock:
            self._want[0] = self._want[1] = 0
            self._move = None
            if self._sync is None:
                self._sync_runs += 1
            self._sync = (_clamp(power), _clamp(turn), self._sync_runs)
        self._wake.set()

    def wheels_moving(self) -> bool:
        with self._lock:
            # Until the brick has said its wheels are idle after this move's telegrams.
            return self._move is not None and self._move[3] != self._move_done_seq

    def set_mount_power(self, power: int) -> None:
        with self._lock:
            self._want[2] = _clamp(power)
            self._mount_move = None
        self._wake.set()

    def move_mount(self, deg: float, power: int) -> None:
        with self._lock:
            self._want[2] = 0
            self._mount_seq += 1
            self._mount_move = (deg, _clamp(power), self._mount_seq)
        self._wake.set()

    def mount_moving(self) -> bool:
        with self._lock:
            return self._mount_move is not None and self._mount_move[2] != self._mount_done_seq

    def stop_all(self) -> None:
        with self._lock:
            self._want = [0, 0, 0]
            self._move = None
            self._sync = None
            self._mount_move = None
        self._sync_sent = None
        self._wake.set()

    def wheel_tachos_deg(self) -> tuple[int, int]:
        t = self._tachos
        return (int(math.floor(t[0])), int(math.floor(t[1])))

    def mount_tacho_deg(self) -> int:
        return int(math.floor(self._tachos[2]))

    def light_since(self, t_s: float, placed: bool = False) -> Reading | None:
        if placed:
            self._placed_at = self.now()
        return self._since("light", t_s)

    def sonar_since(self, t_s: float) -> Reading | None:
        return self._since("sonar", t_s)

    def edges_noted(self) -> bool:
        return self._edges_on and self.link == "connected"

    def watch_lines(self, threshold_pct: float, stop_on: StopOn = StopOn.NOTHING,
                    run_on_deg: float = 0.0) -> None:
        # In the motors' own degrees (a geared wheel turns its motor further).
        on = max(0, min(Watch.MAX_RUN_ON, round(run_on_deg * self.cfg.wheel_ratio)))
        watch = Watch(self.cfg.light - 1, round(threshold_pct * 1023 / 100), stop_on,
                      self._wheel_ports(), on)
        with self._lock:
            # Each call is sent, the same as the last one too: it arms a stop anew, and the
            # program clears its mailbox of crossings from before.
            armed = self._watch[1] + 1 if self._watch is not None else 1
            self._watch = (watch, armed)
        self._wake.set()

    def line_edges_since(self, t_s: float) -> list[LineEdge]:
        with self._lock:
            self._asked_at["edges"] = self.now()
            self._place_edges()
            got = [e for e in self._edges if e.t_s >= t_s]
        self._wake.set()
        return got

    def line_edges_in(self, t_s: float) -> bool:
        with self._lock:
            self._asked_at["edges"] = self.now()
            self._place_edges()
            done = self._edges_empty_s >= t_s and not self._edges_raw
        self._wake.set()
        return done

    def _place_edges(self) -> None:
        """Each crossing noted, placed in time once tachos read after it are in. One that no
        two reads bracket (a sweep's pass that turned back between two reads, its peak in
        neither) is passed on at the time of the reads nearest it in counts (counted in
        ``edges_untimed``): its counts still place it on the robot's path. Under the lock."""
        logs = [list(reads) for reads in self._wheel_reads]
        while self._edges_raw:
            white, left, right, noted_s = self._edges_raw[0]
            t = _time_at(logs, (left, right))
            if t is None and self.now() - noted_s < EDGE_PLACE_S and \
                    min((log[-1][0] for log in logs if log), default=-math.inf) < noted_s:
                return  # the reads that place it are still to come
            self._edges_raw.popleft()
            host = self._host_tachos((left, right, 0))
            if t is None:
                self.edges_untimed += 1
                logger.debug("a crossing at counts %d, %d not placed in time", left, right)
                near = _nearest_read_s(logs, (left, right))
                if near is not None:
                    self._edges.append(LineEdge(white, host[0], host[1], near))
            else:
                self._edges.append(LineEdge(white, host[0], host[1], t))

    def _since(self, sensor: str, t_s: float) -> Reading | None:
        with self._lock:
            reading = self._readings[sensor]
            if reading is not None and reading.asked_s >= t_s:
                return reading
            self._wanted[sensor] = max(self._wanted[sensor], t_s)
            self._asked_at[sensor] = self.now()
        self._wake.set()  # the owner takes one now
        return None

    @property
    def pipelined(self) -> bool | None:
        """Are reads batched (None: the brick not connected yet)?"""
        return self._pipelined

    def tacho_time_s(self) -> float:
        return self._tacho_t

    def tacho_interval_s(self) -> float:
        return self._tacho_interval

    def command_delay_s(self) -> float:
        return self._command_delay

    def last_readings(self) -> tuple[int | None, int | None]:
        """The last light and sonar values, without asking for new ones."""
        light, sonar = self._readings["light"], self._readings["sonar"]
        return (light.value if light else None), (sonar.value if sonar else None)

    def faults(self) -> tuple[str, ...]:
        return ()

    def close(self) -> None:
        self.stop_all()
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(5)

    # --- the owner thread ----------------------------------------------------------

    def _owner(self) -> None:
        wait = RECONNECT_S[0]
        while not self._stop.is_set():
            try:
                parts = self._open()
            except Exception as exc:  # not found, refused, USB errors: all retried
                self.last_error = f"{type(exc).__name__}: {exc}"
                if self.link == "connected":
                    self.link = "lost"
                logger.debug("no brick yet: %s", self.last_error)
                self._stop.wait(wait)
                wait = min(RECONNECT_S[1], wait * 2)
                continue
            wait = RECONNECT_S[0]
            try:
                self._serve(parts)
            except Exception as exc:  # the link broke mid-command
                self.last_error = f"{type(exc).__name__}: {exc}"
                logger.warning("brick lost: %s", self.last_error)
                if self._pipelined and self._inflight and _timed_out(exc):
                    # A reply to requests sent together never came, the link up (pyusb's
                    # read timed out): this brick drops some, under load at least.
                    self._pipelined = False
                    logger.warning("a batched read timed out: the brick is asked one "
                                   "request at a time from now on")
                self.link = "lost"
                self._connected.clear()
                self._forget_wishes()
                self._safe_stop(parts)
            finally:
                self._parts = None
                self._close(parts)

    def _open(self) -> dict[str, Any]:
        import nxt.motor
        import nxt.sensor
        import nxt.sensor.generic

        brick = self._connect()
        if batchable(brick):
            brick._sock = _Outgoing(brick._sock, self._handed)
            # The owner sends a wheel command while it waits for replies (:meth:`_more`),
            # under the lock it holds for them: its own, to take again.
            brick._lock = threading.RLock()
        c = self.cfg
        # Whether a reply is in, for :meth:`_more` (found once: nxt-python's socket inside).
        parts: dict[str, Any] = {"brick": brick,
                                 "ready": _ready(brick._sock) if batchable(brick) else None}
        try:
            # First: a program's start resets the motors, the sensors and every count.
            self._edges_on = self._wants_program(brick) and _start_program(brick)
            parts["ports"] = [nxt.motor.Port[p] for p in (c.left_wheel, c.right_wheel, c.sonar_mount)]
            parts["motors"] = [brick.get_motor(p) for p in parts["ports"]]
            for motor in parts["motors"]:  # whatever it did before, it stops now
                motor.brake()
            parts["light"] = nxt.sensor.generic.Light(brick, nxt.sensor.Port(c.light - 1))
            if c.line_count:
                # The firmware counts the light's changes by itself, every millisecond: a line
                # that passed between two readings shows in their counts (the value read is the
                # normalised one in any mode).
                parts["light"].set_input_mode(nxt.sensor.Type.LIGHT_ACTIVE, nxt.sensor.Mode.EDGE)
                parts["light"].reset_input_scaled_value()
            parts["sonar"] = nxt.sensor.generic.Ultrasonic(brick, nxt.sensor.Port(c.ultrasonic - 1))
            raw = self._read_raw(parts)
            self._raw = raw
            probed = self._probe_pipeline(parts) if self._pipelined is None else None
        except Exception:
            self._close(parts)
            raise
        # Continuous tachos across reconnects: a restarted brick counts from 0.
        now = self._convert(raw)
        self._offset = tuple(t - n for t, n in zip(self._tachos, now))  # type: ignore[assignment]
        self._forget_wishes()  # asked of a brick that was gone: not to be resumed now
        self._sent = [0, 0, 0]  # what the brakes above just did
        self._inflight.clear()  # asked of the link before: gone with it
        self._wheel_last = [None, None]
        self._pair_rate = None
        self._rx = b""
        self._watch_sent = None  # a started program waits to be told again
        for reads in self._wheel_reads:
            reads.clear()
        with self._lock:
            self._edges_empty_s = -math.inf
            self._edges_raw.clear()
            self._edges.clear()
        if probed is not None:
            self._tacho_interval = self._tacho_interval or probed
        if not self._tacho_interval:
            # The link's pace, before a primitive steers by it: a first guess of a fast
            # link would drive a Bluetooth robot over its first line between two readings.
            t0 = time.monotonic()
            for _ in range(PACE_PROBES):
                self._read_raw(parts)
            self._tacho_interval = (time.monotonic() - t0) / PACE_PROBES
        self.connects += 1
        self.link = "connected"
        self.last_error = None
        self._connected.set()
        logger.info("brick connected (%d)", self.connects)
        return parts

    def _wants_program(self, brick: Any) -> bool:
        """Is the brick program to run (``brick.edge_program``)? "auto": where the link's
        quickest of PROGRAM_PROBES round trips is over SLOW_LINK_S (Bluetooth's 100-150 ms;
        USB's 10-20 ms gain nothing from it: the known map 20.3 s with it, 19.3 without),
        judged at the first connection and kept."""
        if self.cfg.edge_program != "auto":
            return self.cfg.edge_program == "on"
        if self._program_wanted is None:
            trips = round_trips(brick, PROGRAM_PROBES)
            self._program_wanted = program_wanted("auto", min(trips))
            logger.info("the link's round trip %.0f ms: the brick program %s (brick.edge_program "
                        "auto)", 1e3 * min(trips), "runs" if self._program_wanted else "is not run")
        return self._program_wanted

    def _probe_pipeline(self, parts: dict[str, Any]) -> float | None:
        """Does the brick answer requests sent back to back, each in turn
        (:func:`answers_in_turn`, every motor asked)? The time the replies took is the
        link's first pace (a batch's round trip). None: nxt-python's Brick has no socket a
        batch can use. A brick that answers out of turn, or not at all (a read's timeout),
        raises after marking the link so: the reconnect that follows starts clean, and asks
        one request at a time from then on."""
        brick = parts["brick"]
        self._pipelined = False  # until shown otherwise, also if this raises
        if not batchable(brick):
            return None
        first, took = answers_in_turn(brick, [p.value for p in parts["ports"]])
        self._rt_min = min(self._rt_min, first)
        self._pipelined = True
        logger.info("the brick answers requests sent together: reads are batched")
        return took

    def _serve(self, parts: dict[str, Any]) -> None:
        """The owner's cycle: motors, tachos, the sensors a primitive waits for.

        Every telegram costs a round trip (10-20 ms over USB, 100-150 ms over
        Bluetooth), so a cycle asks only for what is needed: the mount's tacho
        while the mount moves, the light and the sonar while a primitive waits
        for them. Where the brick answers requests sent together, the light and the
        tachos are asked for in one batch (:meth:`_batch`): the pose a light reading is
        placed at comes from tachos read with it, not interpolated over half a second.
        """
        period = 1.0 / self.cfg.tacho_hz
        self._parts = parts

        def light() -> tuple[int, int | None]:
            values = parts["light"].get_valid_input_values()
            return self._light_of(values.normalized_value, values.scaled_value)

        sensors = {"light": light, "sonar": lambda: (int(parts["sonar"].get_distance()), None)}
        light_only = False  # this cycle reads the light and not the tachos
        while not self._stop.is_set():
            start = time.monotonic()
            self._send_motors(parts)
            light, sonar = self._is_wanted("light"), self._is_wanted("sonar")
            edges = self._edges_on and self._is_wanted("edges")
            batch = bool(self._pipelined)
            # A line search or a sweep over a link whose tacho pair costs two round trips
            # (USB), or two telegrams beside the light's one (Bluetooth): the tachos every
            # other reading (the primitives place each reading between the tachos read
            # around it, or carry the last two on).
            # Not in a sweep, which places each reading by the tachos read with it: over
            # Bluetooth, read every other batch (~0.17 s apart, a pass's turn of 13 deg),
            # its passes' fixes were 0.74 deg rms off the truth, 0.52 with each.
            light_only = light and self._tacho_interval > LIGHT_FIRST_S and not light_only \
                and self.now() - self._placed_at >= SEARCH_KEEP_S
            if batch and (light or sonar or edges):
                # A search over a slow link keeps its next batch on the way while it reads
                # the last; a sonar reading's batch is read to its end (its LS_READ last),
                # and with the wheels at rest (a scan) it leaves them out, two telegrams
                # each way less, but for one read every REST_READ_S.
                self._read_tachos(parts, pace=False, batch=True, light=light, sonar=sonar,
                                  edges=edges, ahead=not sonar,
                                  wheels=not light_only and not (sonar and self._resting()))
            elif not light_only:
                # The pace the primitives steer by is the ordinary cycle's, not a search's.
                self._read_tachos(parts, pace=not light, batch=batch, ahead=batch)
            if edges and not batch:
                self._drain(parts["brick"])
                sent = self.now()
                edge = _message_read(parts["brick"])
                self._take_edge(edge)
                if edge is None:
                    self._took_all_edges(sent)
            for sensor, read in sensors.items():
                if batch:
                    continue  # both in the batches
                if self._is_wanted(sensor):  # a primitive waits for a reading newer than the last
                    self._drain(parts["brick"])
                    # A sonar reading holds the link for three round trips: a stop asked for
                    # meanwhile goes out first.
                    self._send_motors(parts)
                    asked = self.now()
                    value, edges = read()
                    with self._lock:
                        self._readings[sensor] = Reading(value, asked, 0.5 * (asked + self.now()),
                                                         edges)
            self._wake.wait(max(0.0, period - (time.monotonic() - start)))
            self._wake.clear()
        self._parts = None  # stopping: nothing more goes out while the last replies come
        self._safe_stop(parts)
        # The replies still on their way are read before the link closes: a socket closed
        # with replies unread is reset, and the stops just sent behind them were lost.
        self._drain(parts["brick"])

    def _light_of(self, normalised: int, scaled: int) -> tuple[int, int | None]:
        """A light reading's value [%] and the firmware's count of its changes (EDGE mode),
        from GET_INPUT_VALUES's normalised and scaled values."""
        return _light_percent(normalised), scaled & 0xFFFF if self.cfg.line_count else None

    def _is_wanted(self, sensor: str) -> bool:
        """A reading newer than the last is waited for; or one was, a moment ago: a search
        goes on, and the next reading it asks for is then already on its way (a primitive
        takes each reading in its own period, and a cycle that missed its ask would wait a
        round trip for nothing). Readings are never older than their ask either way."""
        with self._lock:
            if sensor == "edges":  # what the program noted is read while a primitive looks
                return self.now() - self._asked_at[sensor] < SEARCH_KEEP_S
            have = self._readings[sensor]
            return self._wanted[sensor] > (have.asked_s if have else -math.inf) or \
                self.now() - self._asked_at[sensor] < SEARCH_KEEP_S

    def _read_tachos(self, parts: dict[str, Any], pace: bool = True, batch: bool = False,
                     light: bool = False, sonar: bool = False, ahead: bool = False,
                     wheels: bool = True, edges: bool = False) -> None:
        """The wheels' tachos, and the mount's while it moves (or just stopped); ``pace``: count
        the interval since the last read into :meth:`tacho_interval_s`; ``batch``: asked for
        together (:meth:`_batch`, a slow link), ``light`` and ``sonar`` too; ``ahead``: the
        batch is left on its way, and the one before it is read; not ``wheels``: the
        sensors alone (the sonar's with the mount's tacho while it moves)."""
        with self._lock:
            if self._want[2] or self._mount_move is not None:
                self._mount_busy_until = time.monotonic() + MOUNT_SETTLE_S
            driven = self._mount_move is None  # by the primitives' loop, not the firmware
        mount = time.monotonic() < self._mount_busy_until
        # The mount's tacho is a third request (over USB a third round trip): where the
        # primitives' loop drives it, it is read every other cycle, so the wheels' tachos
        # keep their pace (a turn or a run while the mount turns to its next look was judged
        # by tachos half as quick again). A firmware move's end is read at once.
        self._mount_other = mount and not self._mount_other
        ports = (0, 1, 2) if mount and (self._mount_other or not driven) else (0, 1)
        if not wheels:  # a batch of the light alone, or the sonar's at rest (and a moving mount)
            ports = (2,) if sonar and 2 in ports else ()
        seqs = (self._move_sent_seq, self._mount_sent_seq)
        brick = parts["brick"]
        if batch:
            answered = self._batch(brick, parts, ports, seqs, light, ahead, sonar, edges)
        else:
            self._drain(brick)
            answered = [_Batch([], ports, seqs, 0.0, 0)]
            for i in ports:
                sent = self.now()
                state = brick.get_output_state(parts["ports"][i])
                _check_on(state[2].value)
                answered[0].states.append((state[5].value, state[ROTATION], self._read_at(sent)))
        for done in answered:
            self._take_states(done, pace)
            if done.sonar_pending:
                self._sonar_when_over(parts, done)

    def _read_at(self, sent_s: float) -> float:
        """When the brick read a request sent at ``sent_s`` whose reply is in now: half its
        round trip on, but no later than the quickest round trip's share allows. A process
        held up after the reply came (a loaded machine) made the read look later than it was,
        and a wheel carried on to its pair's time by ~60 ms at speed (15-25 deg: a turn that
        was not there, or odometry that went back after a reconnect)."""
        rt = self.now() - sent_s
        self._plain_rt_min = min(self._plain_rt_min, rt)
        return sent_s + 0.5 * min(rt, STALL_SHARE * self._plain_rt_min)

    def _resting(self) -> bool:
        """The wheels told to stay, still over their last two reads, and read lately."""
        with self._lock:
            told = self._want[0] == self._want[1] == 0 and self._move is None and \
                self._sync is None
        last = self._wheel_last[0]  # the wheels' last read (None: none since connecting)
        return told and self._wheels_still and last is not None and \
            self.now() - last[1] < REST_READ_S

    def _take_states(self, done: _Batch, pace: bool) -> None:
        """The motors' states one batch read: tachos, and moves the brick has finished."""
        if not done.ports:
            return
        raw = list(self._raw)
        idle = mount_idle = True
        read_at = [0.0, 0.0, 0.0]
        for i, (run_state, tacho, at) in zip(done.ports, done.states):
            raw[i], read_at[i] = tacho, at
            if run_state != 0:  # RunState.IDLE is 0x00
                if i < 2:
                    idle = False
                else:
                    mount_idle = False
        # Asked after the move's telegrams (the link keeps their order): idle means done.
        sent_seq, mount_sent_seq = done.seqs
        if idle and sent_seq:
            with self._lock:
                self._move_done_seq = max(self._move_done_seq, sent_seq)
        if 2 in done.ports and mount_idle and mount_sent_seq:
            with self._lock:
                self._mount_done_seq = max(self._mount_done_seq, mount_sent_seq)
        if 0 in done.ports and 1 in done.ports:
            self._wheels_still = raw[:2] == list(self._raw[:2])
        self._raw = (raw[0], raw[1], raw[2])
        # The two wheels are read one telegram apart (over Bluetooth ~30 ms, over USB a
        # round trip, ~15 ms): at speed the pair shows a turn that is not there (over
        # Bluetooth ~2-4 deg while a run drove on, steered by it, and the robot ended a
        # few cm aside). Where both turn steadily, each is carried to the pair's mean time.
        wheels = 0 in done.ports and 1 in done.ports  # or the mount's alone (a scan's batch)
        t = 0.5 * (read_at[0] + read_at[1]) if wheels else self._tacho_t
        counts: list[float] = [float(n) for n in raw]
        if wheels:
            counts[0], counts[1] = self._at_one_time(raw, read_at, t)
        self._tachos = self._host_tachos(counts)
        if not wheels:
            return  # the wheels' tachos, and their time, are the last read's
        # The pace is a batch's round trip where batches overlap: the primitives judge by it
        # how old tachos are when they come, and how late a stop is.
        gap = done.answered_s - done.sent_s if done.asks else t - self._tacho_t
        if pace and 0.0 < gap < 2.0:
            self._tacho_interval = gap if not self._tacho_interval else \
                0.8 * self._tacho_interval + 0.2 * gap
        self._tacho_t = t
        if self._edges_on:  # what the program's crossings are placed by
            for i in (0, 1):
                self._wheel_reads[i].append((read_at[i], raw[i]))

    def _at_one_time(self, raw: list[int], read_at: list[float], t: float) -> tuple[float, float]:
        """The wheels' counts at ``t`` (between their reads). Both wheels moving, each at
        STEADY_DPS or more since its last read, each is carried on (or back) to ``t`` at the
        pair's speed, smoothed (the mean with the last: a read's time is known to ~10 ms of
        the ~100 between two over Bluetooth, so one interval's rate is off by up to half),
        each its own way: driving straight, and turning on the spot. Otherwise as read:
        starting, stopping (slower than STEADY_SHARE of that speed), at rest.

        Turning on the spot too: over Bluetooth the brick is told to move each wheel one
        telegram (~30 ms) after the other, so one starts and stops before the other and the
        axle swings. Read in the same order, the two counts as read looked alike all the
        way: each 180 deg turn moved the axle ~0.75 cm, unseen, and the runs up and down a
        column drifted 3-4 cm across it."""
        signs = (self.cfg.left_sign, self.cfg.right_sign)
        rates: list[float | None] = [None, None]  # forward, in the robot's terms [deg/s]
        for i in (0, 1):
            last = self._wheel_last[i]
            # Two reads placed within RATE_MIN_S (a late reply's batch placed as it came,
            # the next one by its place on the link) give no rate: one degree over 0.7 ms
            # carried a wheel 2000 degrees on.
            if last is not None and RATE_MIN_S <= read_at[i] - last[1] < 1.0:
                rates[i] = signs[i] * (raw[i] - last[0]) / (read_at[i] - last[1])
            self._wheel_last[i] = (raw[i], read_at[i])
        r0, r1 = rates
        if r0 is None or r1 is None or min(abs(r0), abs(r1)) < STEADY_DPS:
            self._pair_rate = None
            return float(raw[0]), float(raw[1])
        ways = (1 if r0 > 0 else -1, 1 if r1 > 0 else -1)
        now = 0.5 * (abs(r0) + abs(r1))
        last_pair = self._pair_rate
        pace = now if last_pair is None or last_pair[0] != ways else 0.5 * (last_pair[1] + now)
        self._pair_rate = (ways, pace)
        if now < STEADY_SHARE * pace:
            return float(raw[0]), float(raw[1])
        return (raw[0] + signs[0] * ways[0] * pace * (t - read_at[0]),
                raw[1] + signs[1] * ways[1] * pace * (t - read_at[1]))

    def _batch(self, brick: Any, parts: dict[str, Any], ports: tuple[int, ...],
               seqs: tuple[int, int], light: bool, ahead: bool,
               sonar: bool = False, edges: bool = False) -> list[_Batch]:
        """GET_OUTPUT_STATE of each motor of ``ports`` (its run state, tacho count and when it
        was read), after the light's GET_INPUT_VALUES if ``light``, as one batch; with
        ``sonar``, the ultrasonic's distance too, its I2C transaction's LS_WRITE before them
        all and its LS_READ after them (by then the bus is done: on a slow link each
        telegram is ~30 ms behind the last, the transaction ~7 ms). The readings are kept as
        the owner keeps any. The batches answered, oldest first: with ``ahead`` this one
        stays on its way (its replies are read with the next), otherwise every batch is read.

        The requests go out together and the replies are read after: the brick
        answers each as it arrives, so they are read one telegram apart, not a
        round trip apart (nxt-python's calls wait for each reply before they ask
        again): over Bluetooth the two wheels ~30 ms apart, not ~0.12 s, which at
        speed showed ~8 deg turns that were not there. And a search asks again
        before the last batch's replies are in: a link whose telegrams take ~30 ms
        each but whose round trip is four of them carries a batch every three
        telegrams, not every six. Each reply is placed at its arrival less half
        the quickest round trip, but never later than its place on the link
        allows (:meth:`_placed`): a reply that comes late (Bluetooth, now and
        then, by a quarter of a second) was read when the others were. Only on
        a slow link. The telegram layout is nxt-python's; its socket and lock
        are private, so a Brick without them is asked the plain way
        (``batchable``).
        """
        from nxt.telegram import Opcode, Telegram

        sock, lock = brick._sock, brick._lock
        us = self.cfg.ultrasonic - 1
        # The program's next crossing first: the tachos read after it place it. Two, where
        # the last read found one: a sweep notes four, and read one a batch (~0.24 s over
        # Bluetooth), those left at its end held the squaring up ~0.3 s.
        reads = 2 if self._edges_more else 1
        asks = [(Opcode.DIRECT_MESSAGE_READ, brick_program.EDGE_MAILBOX, MESSAGE_READ_REPLY)] * \
            (reads if edges else 0) \
            + ([(Opcode.DIRECT_GET_IN_VALS, self.cfg.light - 1, IN_VALUES_REPLY)] if light else []) \
            + [(Opcode.DIRECT_GET_OUT_STATE, parts["ports"][i].value, OUT_STATE_REPLY)
               for i in ports] + ([(Opcode.DIRECT_LS_READ, us, LS_READ_REPLY)] if sonar else [])
        with lock:
            queued = sum(len(b.asks) for b in self._inflight)
            batch = _Batch(asks, ports, seqs, self.now(), queued)
            if sonar:  # the distance register, one byte; no reply: its LS_READ answers
                write = Telegram(Opcode.DIRECT_LS_WRITE, reply_req=False)
                write.add_u8(us)
                write.add_u8(2)
                write.add_u8(1)
                write.add_bytes(bytes((US_ADDRESS, US_DISTANCE)))
                sock.send(write.to_bytes())
            free = self._link_free_s  # the link busy until then with what was handed before
            for k, (opcode, port, _) in enumerate(asks):
                request = Telegram(opcode)
                request.add_u8(port)
                if opcode is Opcode.DIRECT_MESSAGE_READ:
                    request.add_u8(0)       # the local inbox: the brick echoes it
                    request.add_bool(True)  # remove what it answers with
                sock.send(request.to_bytes())
                if k == 0:
                    # Timed once handed over: timed before, an owner thread held up on its way
                    # to the socket (a loaded CI machine) placed a read 25 ms before the brick
                    # made it. Held up after, it is placed by its arrival, as before.
                    batch.out_s = max(time.monotonic(), free) - self._t0
            self._inflight.append(batch)
            return self._answered(sock, BATCHES_AHEAD if ahead else 0)

    def _drain(self, brick: Any) -> None:
        """Read what is still on its way, before a request whose reply nxt-python waits for."""
        if self._inflight:
            with brick._lock:
                for done in self._answered(brick._sock, 0):
                    self._take_states(done, pace=False)

    def _answered(self, sock: Any, keep: int) -> list[_Batch]:
        """Read the oldest batches' replies until ``keep`` are left on their way; those read,
        oldest first (under the brick's lock)."""
        answered: list[_Batch] = []
        while len(self._inflight) > keep:
            self._answer(sock, self._inflight[0])
            answered.append(self._inflight.popleft())
        return answered

    def _answer(self, sock: Any, batch: _Batch) -> None:
        """Read the replies to ``batch`` (the oldest on its way): the light's is kept, the
        motors' states go into ``batch.states``."""
        from nxt.telegram import Opcode, Telegram

        for k, (opcode, _, size) in enumerate(batch.asks):
            # nxt-server's socket has no framing: one recv may hold several replies, or part
            # of one; each has its opcode's length.
            if opcode is Opcode.DIRECT_LS_READ:
                # A batch's last reply, nothing on its way behind it. Its status first: one
                # that says the I2C transaction is not over carries no data (and whatever the
                # brick padded it with came in the same recv, as nxt-python's calls assume).
                while len(self._rx) < 3:
                    self._more(sock)
                if self._rx[2] != 0:
                    # Not over: asked again once it is. A bus error (a real sensor has them
                    # now and then): no reading, and the next cycle asks again.
                    batch.sonar_pending = self._rx[2] == I2C_PENDING
                    if not batch.sonar_pending:
                        logger.debug("sonar: I2C status 0x%02x", self._rx[2])
                    self._rx = b""
                    continue
            wanted = self.now()
            while len(self._rx) < size:
                self._more(sock)
            came = self.now()
            if k == 0 and not batch.queued:
                self._rt_min = min(self._rt_min, came - batch.sent_s)
            waited = came - wanted > WAITED_S
            if waited and batch.last is not None:
                self._spacings.append(came - batch.last[0])
            read = self._placed(batch, came)
            batch.answered_s = came
            if batch.first_read_s is None:
                batch.first_read_s = read
            batch.last = (came, read)
            reply = Telegram(opcode=opcode, pkt=self._rx[:size])
            pkt, self._rx = self._rx[:size], self._rx[size:]
            if opcode is Opcode.DIRECT_MESSAGE_READ:
                if pkt[2] != EMPTY_MAILBOX:
                    reply.check_status()  # no program running any more: the link is reset
                    self._take_edge(Edge.decode(pkt[5:5 + pkt[4]]))
                else:
                    self._took_all_edges(batch.sent_s)
                continue
            reply.check_status()
            if opcode is Opcode.DIRECT_LS_READ:
                count = reply.parse_u8()
                if count >= 1:
                    self._take_sonar(reply.parse_bytes(count)[0], batch)
                continue
            reply.parse_u8()  # port
            if opcode is Opcode.DIRECT_GET_IN_VALS:
                valid = reply.parse_bool()
                reply.parse_bool(), reply.parse_u8(), reply.parse_u8()  # calibrated, type, mode
                reply.parse_u16()  # raw
                normalised, scaled = reply.parse_u16(), reply.parse_s16()
                if valid:  # right after its mode was set the brick says not yet
                    value, edges = self._light_of(normalised, scaled)
                    with self._lock:
                        self._readings["light"] = Reading(value, batch.sent_s, read, edges)
                continue
            reply.parse_s8()  # power
            _check_on(reply.parse_u8())
            reply.parse_u8(), reply.parse_s8()  # regulation, turn ratio
            run_state = reply.parse_u8()
            reply.parse_u32()  # tacho limit
            reply.parse_s32(), reply.parse_s32()  # the tacho and block counts (see ROTATION)
            batch.states.append((run_state, reply.parse_s32(), read))

    def _placed(self, batch: _Batch, came: float) -> float:
        """When the brick read the request whose reply came in at ``came``: no later than half
        the quickest round trip before it came, nor than its place on the link. The first
        request of a batch has its place half that round trip after the link began to send
        it (:meth:`_handed`: behind whatever was handed to it before); each later one a
        telegram behind the one before it, which it followed out (the link's spacing of two
        replies, the median of the last ones seen).

        By when it came alone, a reply is placed late by whatever held it: over Bluetooth
        the replies to the batch before it, ahead of it on the way back (the reads looked
        ~5 ms late at the median, 12 at p90); a reply that comes late (Bluetooth, now and
        then, by a quarter of a second; the second wheel's read placed by it had looked a
        quarter of a second late, and at speed the pair ~30 deg apart); an owner thread
        held up as it came (a loaded machine: 16 ms over the ideal link); or a batch left
        on its way and read a cycle after it went out (on a quick link its replies wait for
        that: over USB each batch looked read ~20 ms late, and two reads 20 ms apart 1 ms
        apart, odometry's rate 15 deg over that millisecond, and a turn that took it for its
        coasting stopped 30-110 deg short). By its place alone, late where the link is
        quicker than its quickest round trip so far."""
        seen = came - 0.5 * self._rt_min
        if batch.last is None:
            return max(batch.sent_s, min(seen, batch.out_s + 0.5 * self._rt_min))
        last_read = batch.last[1]
        return max(last_read, min(seen, last_read + self._spacing()))

    def _spacing(self) -> float:
        """Between two telegrams on the link, lately [s] (0 until replies have shown it). Two
        replies further apart than the quickest round trip were not the link's pace but a
        late reply: right after connecting, one such was the median of the few seen, and the
        next wheel read was placed by its arrival (a quarter of a second late)."""
        pace = [s for s in self._spacings if s <= self._rt_min]
        return statistics.median(pace) if pace else 0.0

    def _handed(self) -> None:
        """A telegram was handed to the link: it is sent after those handed before it, a
        spacing each (a request's read is placed by when its sending began: _placed)."""
        now = time.monotonic()
        self._link_free_s = max(now, self._link_free_s) + self._spacing()

    def _more(self, sock: Any) -> None:
        """More of the replies on their way. Until they come, a motor command asked for
        meanwhile goes out at once (where the link has a socket to wait on): over Bluetooth
        a command waited ~40 ms for the owner at the median, a late reply's quarter of a
        second at worst, and the brick stopped a pass of a sweep, or a run at its line, late."""
        parts = self._parts
        ready = parts.get("ready") if parts is not None else None
        if ready is not None:
            while not ready(COMMAND_POLL_S):
                self._send_motors(parts)
        self._rx += _received(sock)

    def _take_edge(self, edge: Edge | None) -> None:
        """A crossing the program noted (None: nothing new), in the host's tachos."""
        if edge is None:
            return
        self._edges_more = True
        ports = self._parts["ports"] if self._parts is not None else None
        if ports is None:
            return
        left, right = (edge.rotation_deg[p.value] for p in ports[:2])
        with self._lock:
            self._edges_raw.append((edge.white, left, right, self.now()))

    def _took_all_edges(self, asked_s: float) -> None:
        """A read of the program's crossings asked at ``asked_s`` found none left."""
        self._edges_more = False
        with self._lock:
            self._edges_empty_s = max(self._edges_empty_s, asked_s)

    def _take_sonar(self, cm: int, batch: _Batch) -> None:
        """A batch's sonar reading: asked for when its LS_WRITE went out, first in the batch,
        and read when that arrived, one telegram before the batch's first reply (placed
        there: a telegram late, ~30 ms, ~3 mm at a guarded run's speed)."""
        taken = batch.first_read_s if batch.first_read_s is not None else self.now()
        with self._lock:
            self._readings["sonar"] = Reading(int(cm), batch.sent_s, taken)

    def _sonar_when_over(self, parts: dict[str, Any], batch: _Batch) -> None:
        """A batch's LS_READ came before its I2C transaction was over: asked again, the
        plain way, once the brick says it is (the distance is the one the bus read then)."""
        import nxt.sensor

        parts["sonar"]._ls_get_status(1)  # nxt-python's own polls (private: the pinned version's)
        data = parts["brick"].ls_read(nxt.sensor.Port(self.cfg.ultrasonic - 1))
        if data:
            self._take_sonar(data[0], batch)

    def _forget_wishes(self) -> None:
        with self._lock:
            self._want = [0, 0, 0]
            self._move = None
            self._sync = None
            self._mount_move = None
        self._sync_sent = None

    def _send_motors(self, parts: dict[str, Any]) -> None:
        import nxt.motor as m

        c = self.cfg
        with self._lock:
            watch = self._watch
        if self._edges_on and watch is not None and watch != self._watch_sent:
            _message_write(parts["brick"], brick_program.COMMAND_INBOX, watch[0].message())
            self._watch_sent = watch
        with self._lock:
            want = list(self._want)
            move = self._move
            sync = self._sync
            mount_move = self._mount_move
        signs = (c.left_sign, c.right_sign, c.mount_sign)
        wheels = (c.left_wheel, c.right_wheel)
        if sync is not None and sync != self._sync_sent:
            power, turn, run = sync
            if c.left_sign == c.right_sign:
                if self._sync_sent is None or self._sync_sent[2] != run:
                    # A run begins (not a steer): in step from here.
                    _reset_blocks(parts["brick"], wheels)
                # One telegram a wheel; the firmware then keeps the two in step by itself. Its
                # turn ratio slows the port after the lower one when positive (NXT convention).
                left_first = m.Port[wheels[0]].value < m.Port[wheels[1]].value
                for i in (0, 1):
                    _run_regulated(parts["brick"], wheels[i], power * signs[i],
                                   m.RegulationMode.SYNC, turn_ratio=-turn if left_first else turn)
            else:
                # One motor mounted the other way round: the firmware would keep their counts,
                # which run opposite, together (the robot barely moved). Each wheel's speed is
                # regulated instead, the turn as the two speeds' ratio.
                share = (1.0 - max(0, turn) / 50.0, 1.0 + min(0, turn) / 50.0)  # left, right
                for i in (0, 1):
                    _run_regulated(parts["brick"], wheels[i], int(round(power * share[i])) * signs[i],
                                   m.RegulationMode.SPEED)
            for i in (0, 1):
                self._sent[i] = MOVING
            self._sync_sent = sync
        elif sync is None:
            self._sync_sent = None
        if move is not None and move[3] != self._move_sent_seq:
            # One telegram a wheel: the firmware drives it to its angle, then brakes; a
            # straight move in step (SYNC), or the wheels' own starts turn it on its way.
            regulation = m.RegulationMode.SYNC if straight_move(move[0], move[1]) and \
                c.left_sign == c.right_sign else m.RegulationMode.SPEED
            self._took_command()
            degs = [move[i] * signs[i] for i in (0, 1)]
            powers = [move[2] if deg >= 0 else -move[2] for deg in degs]
            limits = [int(round(abs(deg) * c.wheel_ratio)) for deg in degs]
            if self._edges_on and self._tacho_interval > SLOW_LINK_S and \
                    max(limits) <= brick_program.Move.MAX_LIMIT:
                # The program starts both at once (one telegram, not two ~30 ms apart: a
                # turn's axle swung between the wheels' starts). Only where telegrams come
                # that far apart: a read reaching the brick with the move, before the
                # program ran, would find the wheels idle and take the move as done.
                _message_write(parts["brick"], brick_program.MOVE_INBOX, brick_program.Move(
                    self._wheel_ports(), (powers[0], powers[1]), (limits[0], limits[1]),
                    regulation.value).message())
            else:
                if regulation is m.RegulationMode.SYNC:
                    _reset_blocks(parts["brick"], wheels)
                for i in (0, 1):
                    _run_regulated(parts["brick"], wheels[i], powers[i], regulation, limits[i])
            for i in (0, 1):
                self._sent[i] = MOVING
            self._move_sent_seq = move[3]
        if mount_move is not None and mount_move[2] != self._mount_sent_seq:
            deg = mount_move[0] * signs[2]
            _run_regulated(parts["brick"], c.sonar_mount,
                           mount_move[1] if deg >= 0 else -mount_move[1],
                           m.RegulationMode.SPEED, int(round(abs(deg) * c.mount_ratio)))
            self._sent[2] = MOVING
            self._mount_sent_seq = mount_move[2]
        for i, motor in enumerate(parts["motors"]):
            if (move is not None or sync is not None) and i < 2:
                continue  # the firmware has the wheels
            if mount_move is not None and i == 2:
                continue  # and the mount
            power = want[i] * signs[i]
            sent = self._sent[i]
            # Each change is a telegram, and over Bluetooth a telegram holds the link
            # (~30 ms): there small corrections wait until they add up to a real change.
            deadband = POWER_DEADBAND if self._tacho_interval > SLOW_LINK_S else 1
            if power != sent and (sent is MOVING or power == 0 or sent == 0
                                  or (power > 0) != (sent > 0)
                                  or abs(power - sent) >= deadband):
                if power == 0:
                    motor.brake()
                else:
                    motor.run(power)
                self._sent[i] = power

    def _took_command(self) -> None:
        """A move's telegrams are being handed to the link: how long it waited for the owner,
        for the telegrams handed before it (:meth:`_handed`), and half the quickest round trip
        on its way to the brick, smoothed into :meth:`command_delay_s`."""
        now = time.monotonic()
        rt = min(self._rt_min, self._plain_rt_min)
        delay = (now - self._move_asked) + max(0.0, self._link_free_s - now) + \
            (0.5 * rt if math.isfinite(rt) else 0.0)
        self._command_delay = delay if self._command_delay == 0.0 else \
            0.7 * self._command_delay + 0.3 * delay

    def _read_raw(self, parts: dict[str, Any]) -> tuple[int, int, int]:
        return tuple(m.get_tacho().rotation_count for m in parts["motors"])  # type: ignore[return-value]

    def _wheel_ports(self) -> tuple[int, int]:
        """The wheels' output ports as the brick numbers them (0-2: A-C)."""
        import nxt.motor

        return (nxt.motor.Port[self.cfg.left_wheel].value,
                nxt.motor.Port[self.cfg.right_wheel].value)

    def _host_tachos(self, raw: Sequence[float]) -> tuple[float, float, float]:
        """The brick's rotation counts of the three motors as :meth:`wheel_tachos_deg` counts
        them: geared, signed, and continuous across reconnects."""
        now = self._convert(raw)
        return (now[0] + self._offset[0], now[1] + self._offset[1], now[2] + self._offset[2])

    def _convert(self, raw: Sequence[float]) -> tuple[float, float, float]:
        c = self.cfg
        return (raw[0] * c.left_sign / c.wheel_ratio, raw[1] * c.right_sign / c.wheel_ratio,
                raw[2] * c.mount_sign / c.mount_ratio)

    def _safe_stop(self, parts: dict[str, Any]) -> None:
        for motor in parts.get("motors", []):
            try:
                motor.idle()
            except Exception:  # the link is gone: the brick is told again on reconnect
                pass

    def _close(self, parts: dict[str, Any]) -> None:
        brick = parts["brick"]
        try:
            brick.close()
        except Exception:  # the link is already broken
            pass
        brick.close = lambda: None  # nxt-python closes again when collected: once is enough


def _reset_blocks(brick: Any, ports: Sequence[str]) -> None:
    """A relative RESET_MOTOR_POSITION of each of ``ports``, no reply asked. The firmware keeps
    a SYNC pair in step by their block counts, which a SET_OUTPUT_STATE does not reset (LEGO's
    d_output.c): a synced straight after a turn on the spot would make up the turn's
    difference first (the virtual brick: the robot turned back, the move never ended)."""
    import nxt.motor as m
    from nxt.telegram import Opcode, Telegram

    for port in ports:
        telegram = Telegram(Opcode.DIRECT_RESET_POSITION, reply_req=False)
        telegram.add_u8(m.Port[port].value)
        telegram.add_bool(True)
        brick._cmd_noreply(telegram)


def _run_regulated(brick: Any, port: str, power: int, regulation: Any, limit_deg: int = 0,
                   turn_ratio: int = 0) -> None:
    """One SET_OUTPUT_STATE: run ``port`` regulated (SPEED or SYNC, with ``turn_ratio``),
    braking at the end of a tacho limit of ``limit_deg`` (0: until told otherwise)."""
    import nxt.motor as m

    brick.set_output_state(m.Port[port], power, m.Mode.ON | m.Mode.BRAKE | m.Mode.REGULATED,
                           regulation, turn_ratio, m.RunState.RUNNING, limit_deg)


MOVING = object()  # a wheel's last telegram was a move: any plain power differs from it


def answers_in_turn(brick: Any, ports: Sequence[int]) -> tuple[float, float]:
    """Send every port's GET_OUTPUT_STATE back to back, then read the replies: how long the
    first and the last took [s]. ConnectionError if one answers another port (out of turn);
    a reply that never comes ends with the backend's read timeout (pyusb's: a second). On
    nxt-python's socket, under its lock (private members of the pinned version:
    :func:`batchable`)."""
    from nxt.telegram import Opcode, Telegram

    rx = b""
    with brick._lock:
        sent = time.monotonic()
        for port in ports:
            request = Telegram(Opcode.DIRECT_GET_OUT_STATE)
            request.add_u8(port)
            brick._sock.send(request.to_bytes())
        first = 0.0
        for k, port in enumerate(ports):
            while len(rx) < OUT_STATE_REPLY:
                rx += _received(brick._sock)
            if k == 0:
                first = time.monotonic() - sent
            reply = Telegram(opcode=Opcode.DIRECT_GET_OUT_STATE, pkt=rx[:OUT_STATE_REPLY])
            rx = rx[OUT_STATE_REPLY:]
            reply.check_status()
            if reply.parse_u8() != port:
                raise ConnectionError("the brick answers requests sent together out of turn: "
                                      "asked one at a time from now on")
    return first, time.monotonic() - sent


def _ready(sock: Any) -> Callable[[float], bool] | None:
    """For nxt-python's socket (TCP, Bluetooth): whether a reply is in within a timeout [s];
    None for a link without a socket to wait on (USB)."""
    inner = sock
    while inner is not None and not hasattr(inner, "fileno"):
        inner = getattr(inner, "_sock", None)  # through _Outgoing and nxt-python's own
    if inner is None:
        return None

    def ready(timeout_s: float) -> bool:
        return bool(select.select([inner], [], [], timeout_s)[0])
    return ready


def _received(sock: Any) -> bytes:
    """What the link brought in (one recv of nxt-python's socket); ConnectionError if it closed."""
    more = sock.recv()
    if not more:  # the brick, or the server in front of it, went away
        raise ConnectionError("the link closed mid-reply")
    return more


class _Outgoing:
    """nxt-python's socket, telling ``handed`` of every telegram handed to it (requests,
    motor commands, I2C writes: all take their turn on the link)."""

    def __init__(self, sock: Any, handed: Callable[[], None]) -> None:
        self._sock = sock
        self._handed = handed

    def send(self, data: bytes) -> Any:
        self._handed()
        return self._sock.send(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._sock, name)


def _timed_out(exc: BaseException) -> bool:
    """A read that waited for a reply in vain (pyusb's USBTimeoutError, a socket's timeout)."""
    return isinstance(exc, TimeoutError) or type(exc).__name__ == "USBTimeoutError"


def round_trips(brick: Any, n: int) -> list[float]:
    """``n`` KEEP_ALIVE requests, one after the other: each one's round trip [s]."""
    trips = []
    for _ in range(n):
        t0 = time.perf_counter()
        brick.keep_alive()
        trips.append(time.perf_counter() - t0)
    return trips


def has_program(brick: Any) -> bool:
    """Has the brick the brick program (common.brick_program) in its flash?"""
    import nxt.error

    try:
        handle, _ = brick.file_open_read(brick_program.NAME)
    except nxt.error.FileNotFoundError:
        return False
    brick.file_close(handle)
    return True


def program_wanted(setting: str, round_trip_s: float) -> bool:
    """Is the brick program run, by ``brick.edge_program`` and the link's quickest round trip?"""
    return setting == "on" or (setting == "auto" and round_trip_s > SLOW_LINK_S)


def _start_program(brick: Any) -> bool:
    """Download the brick program (common.brick_program) unless the brick has it, start it,
    and wait until it runs; False (logged) where the brick will not."""
    import nxt.error

    name = brick_program.NAME
    try:
        if not has_program(brick):
            data = brick_program.EXECUTABLE.read_bytes()
            with brick.open_file(name, "wb", len(data)) as f:
                f.write(data)
            logger.info("downloaded %s to the brick (%d bytes)", name, len(data))
        brick.start_program(name)
        deadline = time.monotonic() + PROGRAM_START_S
        while time.monotonic() < deadline:
            try:
                if brick.get_current_program_name() == name:
                    return True
            except nxt.error.NoActiveProgramError:
                pass
            time.sleep(0.02)  # the brick's UI starts it on one of its next passes
        logger.warning("%s did not start: the primitives place crossings by the light", name)
    except nxt.error.ProtocolError as exc:
        logger.warning("the brick program is not run (%s): the primitives place crossings by "
                       "the light", exc)
    return False


def _message_write(brick: Any, inbox: int, message: bytes) -> None:
    """MESSAGE_WRITE, asking no reply (it rides between batches as a motor command does)."""
    from nxt.telegram import Opcode, Telegram

    tgram = Telegram(Opcode.DIRECT_MESSAGE_WRITE, reply_req=False)
    tgram.add_u8(inbox)
    tgram.add_u8(len(message) + 1)
    tgram.add_bytes(message)
    tgram.add_u8(0)
    brick._cmd_noreply(tgram)


def _message_read(brick: Any) -> Edge | None:
    """The program's next crossing, the plain way (None: nothing new)."""
    import nxt.error

    try:
        return Edge.decode(brick.message_read(brick_program.EDGE_MAILBOX, 0, True)[1])
    except nxt.error.EmptyMailboxError:
        return None


def _time_at(logs: Sequence[Sequence[tuple[float, int]]], counts: Sequence[int]
             ) -> float | None:
    """When the wheels' counts were ``counts``: each wheel placed between two of its own reads
    (``logs``: each wheel's, time and count, oldest first), and the newest moment both wheels
    were there within PLACE_AGREE_S of each other (a sweep's passes take a wheel over one
    count more than once). The mean of the wheels' times; None: no two reads bracket them
    (yet), or neither wheel was moving there. (Each wheel by its own reads, not by the pair
    carried to one time: on a loaded host the pair showed the wheels 28 deg apart, and a
    crossing no pair bracketed was dropped, and its line missed.)"""
    spans = [_wheel_times(log, count) for log, count in zip(logs, counts)]
    for lo0, hi0 in spans[0]:
        for lo1, hi1 in spans[1]:
            if lo0 - PLACE_AGREE_S <= hi1 and lo1 - PLACE_AGREE_S <= hi0:
                moving = [lo for lo, hi in ((lo0, hi0), (lo1, hi1)) if lo == hi]
                return sum(moving) / len(moving) if moving else None
    return None


def _nearest_read_s(logs: Sequence[Sequence[tuple[float, int]]], counts: Sequence[int]
                    ) -> float | None:
    """The time of the pair of reads nearest ``counts`` (the wheels' reads taken in order)."""
    pairs = list(zip(*logs))
    if not pairs:
        return None
    nearest = min(pairs, key=lambda pair: sum(abs(c - n) for (_, c), n in zip(pair, counts)))
    return sum(t for t, _ in nearest) / len(nearest)


def _wheel_times(log: Sequence[tuple[float, int]], count: int) -> list[tuple[float, float]]:
    """When one wheel's count was ``count``, newest first, between two of its reads: a time
    where it moved over it (a span of no length), the pair's span where it stood on it."""
    found: list[tuple[float, float]] = []
    for (t0, c0), (t1, c1) in zip(reversed(log[:-1]), reversed(log[1:])):
        if c0 == c1 == count:
            found.append((t0, t1))
        elif min(c0, c1) <= count <= max(c0, c1):
            t = t0 + (t1 - t0) * (count - c0) / (c1 - c0)
            found.append((t, t))
    return found


def _check_on(mode: int) -> None:
    """A motor's state read says its mode: every command the backend sends turns the motor on,
    so one that is not on was reset by the brick itself, with every count (a program's end:
    its grey button, or one that failed; or a program started from its menu). Raises, to
    connect again: the counts from 0 taken as tachos had the wheels jump back to where the
    program began (odometry ~10 cm back), and the reconnect carries them on instead."""
    if not mode & MODE_ON:
        raise ConnectionError("the brick reset its motors and counts (its program ended?)")


def batchable(brick: Any) -> bool:
    """An nxt-python Brick whose socket and lock a batch can use (private: the pinned version's)."""
    return getattr(brick, "_sock", None) is not None and getattr(brick, "_lock", None) is not None


def _light_percent(normalised: int) -> int:
    """The light sensor's normalised value (0-1023) in percent, as thresholds are."""
    return round(normalised / 10.23)


def _clamp(power: int) -> int:
    return max(-100, min(100, int(power)))


def socket_connector(server: str) -> Callable[[], Any]:
    """Connect through nxt-python's socket backend to HOST:PORT (an nxt-server, a virtual brick)."""
    host, _, port = server.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--nxt-server: expected HOST:PORT, got {server!r}")

    def connect() -> Any:
        import nxt.locator

        # Pinned backend, config files off: a refused connection must not fall
        # through to the USB backend (NXT-FACTS).
        return nxt.locator.find(backends=["socket"], config=None, server_host=host,
                                server_port=int(port))

    return connect


def locator_connector(name: str | None, host: str | None, backends: list[str] | None,
                      devfile: str | None = None) -> Callable[[], Any]:
    """Find the brick over USB or Bluetooth (or a paired serial device) with ``nxt.locator.find``."""
    filters = {"filename": devfile} if devfile else {}

    def connect() -> Any:
        import nxt.locator

        return nxt.locator.find(backends=backends or None, name=name, host=host, **filters)

    return connect
