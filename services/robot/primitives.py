"""The seed's motion primitives (its Navigate_Nxt), closed loop on the hardware interface.

Each primitive is a generator: it sets motor powers and yields once per
control period; whoever drives it lets the period pass on the hardware
(``hw.tick``) and calls :meth:`Motion.sense`, which reads the tachos into
odometry and runs the sonar mount's position loop. One thread thus owns the
hardware, a running primitive is cancelled by closing its generator (its
``finally`` stops the motors), and the same code runs on simulated time or
on a real brick. ``services.robot.drive`` drives them.

- ``rotate(heading)``: absolute N/E/S/W, the short way round, in two phases
  (the seed's 2.3.1): coarse until within 0.1 rad or the error changes sign,
  then fine, with less power, until within the final threshold. Each phase
  cuts the power early by the distance the robot still coasts.
- ``go_straight(length_m)``: drive until odometry shows the length, holding
  the heading (the seed's robotGoStraight); negative lengths back up.
- ``advance(to)``: drive to the white line, then on to the middle of the
  next cell (the seed's robotGo), or, with ``to``, on over several cells in
  one run without stopping, counting the lines. Each line fixes the position
  along the motion axis (a run crosses at the speed the link allows a reading
  on the line), so odometry errors do not pile up. With ``square_on_lines``
  the robot also stops on a line (over a slow link: crosses it, and comes
  back onto it by a firmware move) and sweeps the light sensor across it both
  ways: the middle of the white stretch is the line's normal, which fixes the
  heading, the one thing a single light sensor crossing a line head-on cannot
  see (where the brick's program notes the crossings, the sweep reads no light:
  its edges are the brick's, placed by the wheels' counts, and it turns at a
  pace no reading limits). It squares where the heading may have drifted too
  far by the next chance, by what the odometry calibration still does not
  know of the track and the wheels (so every line while a new robot learns
  them, then after turns and long runs), or after a sweep that found no fix.
- ``center()``: face N, drive to the line, back to the middle; the same
  facing E; restore the heading (the seed's 2.3.4).
- ``scan(directions)``: turn the sonar to each absolute direction, wait for
  the mount to settle (seed: 2 s; or, given a tolerance, as long as the
  model of the head's ringing says, ``services.robot.mount_ring``), sample
  for a window (seed: 1 s), keep the minimum: below ``cone_distance_cm`` a
  cone stands in the adjacent cell (the seed's findCones, S, E, N, W by
  default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Generator, Iterable, Mapping

from common.brick_program import StopOn
from common.cells import SEED_SCAN_ORDER, Cell, Heading, in_bounds
from common.messages import NavError
from services.robot.along_fix import AlongSpread, counted_error
from services.robot.guard import AdvanceGuard, AsideWatch
from services.robot.hardware import Hardware, LineEdge, Reading
from services.robot.line_squaring import (Edge, Sample, crossing, crossings, heading_error,
                                          threshold_share)
from services.robot.motion_params import MotionParams
from services.robot.mount_ring import RATE_WINDOW_S, MountRing
from services.robot.odometry import (FIX_SD_RAD, SLOW_FIX_SD_RAD, Odometry, OdometryCalibration,
                                     wrap_rad)
from services.robot.pose_history import Pose, PoseHistory, along, carried

Step = Generator[None, None, "Outcome"]

MOTOR_TOP_RADPS = 17.8     # an NXT motor's unloaded top speed, ~170 rpm [rad/s]
LINE_ACCEPT_CELLS = 0.4    # white this far (in cells) from where the line is expected is another line
DETECT_STEP_SHARE = 0.5    # crossing a line at speed, the sensor moves this share of its width per reading
LINE_STEP_SHARE = 0.6      # near a line, the sensor moves this share of its width per reading
COUNTED_STEP_M = 0.03      # where the firmware counts the light's changes: this per reading
COUNTED_MIN_SHARE = 0.1    # a count shows a line met if the sensor moved this share of it (not at rest)
INTERPOLATE_STEP_SHARE = 0.25  # a line met between readings further apart: placed by their light
SWEEP_STEP_RAD = math.radians(5)  # a squaring sweep turns this much per light reading, at most
SLOW_SWEEP_STEP_RAD = math.radians(8)
SLOW_SWEEP_S = 0.1         # light readings this far apart: a sweep steps SLOW_SWEEP_STEP_RAD
SWEEP_CLEAR_RAD = math.radians(6)  # a sweep's pass ends this far past its last edge
EDGE_AGREE_STEPS = 1.5     # one edge's crossings, either way round, agree within this many steps
CROSSING_MAX_STEPS = 2.0   # a sweep's crossing counts between readings at most this many steps apart
ONTO_AHEAD_SHARE = 0.15    # back onto a line to square on: the sensor this share of it past the middle
RUN_ON_ACROSS_M = 0.006    # a run driven on from its last line ends this near its row's middle
RUN_ON_TOL_M = 0.008       # and, ended this near its cell's middle, stays there
STOP_HOLD_M = 0.03         # a run the brick stops steers no more this far (and a delay) before it
STOPPED_MIN_SHARE = 0.3    # stopped on it, the sensor this share of the line past its near edge,
STOPPED_MAX_SHARE = 1.5    # to this: swept from where it is (else moved onto the line first)
FIRMWARE_SWEEP_MARGIN_RAD = math.radians(12)  # a firmware pass: this past where its edge should be
NOTED_SWEEP_POWER = 40     # a firmware sweep's passes where the brick notes the crossings
NOTED_SWEEP_MARGIN_RAD = math.radians(15)  # and their margin past the edge (they turn back slower)
STOPPED_SWEEP_MARGIN_RAD = math.radians(6)  # from where the brick stopped (its place known)
SWEEP_MARGIN_SIGMAS = 3.0  # with this many of the heading's spreads more
NOTED_STEP_RAD = math.radians(2)  # their crossings' step: one edge's agree within 1.5 of them
FIRMWARE_SWEEP_CUT_RAD = math.radians(5)  # the next pass sent at most this before a pass's end
ONTO_CUT_M = 0.003         # and the first at most this before the move back onto the line ends
FINAL_ACROSS_M = 0.01      # a goal's last run squares where its heading would leave it this off
FIX_GATE_SIGMAS = 4.0      # a fix further from the belief than this many spreads is doubted
FIX_GATE_MIN_RAD = math.radians(6)  # and only one further than this
PLACED_SD_M = 0.01         # the robot put down in its start cell's middle, to about this
PLACED_SD_RAD = math.radians(2)  # and facing its heading, to about this
SEEN_FIX_SD_M = 0.003      # a line seen: the position on its axis good to this, at best
COUNT_BLUR_M = 0.003       # a line counted: where each of the two readings is placed, to this
MOUNT_FIRMWARE_POWER = 40  # a firmware move of the mount (then a gentle one for what is left)
MOUNT_REST_S = 0.1         # a mount move's tachos are taken this long after it stopped
MOUNT_LEARN_DEG = 45.0     # a mount move this long reaches its speed: its overshoot is learnt
SLOW_LINK_RUN_MPS = 0.15   # where tachos come slower than SYNC_TACHOS_S: a run's top speed
COUNTED_RUN_MPS = 0.25     # and where the firmware counts the light's changes
SYNC_TACHOS_S = 0.1        # tachos slower than this: straight drives synced by the firmware
SYNC_TURN_PER_RAD = 57.0   # a synced drive's turn ratio per rad of heading error (1 per degree)
ASIDE_REACH_CELLS = 0.2    # a look aside while driving counts readings this near the middle
ASIDE_MAX_MPS = 0.25       # and passes the middle no faster
ASIDE_WAIT_M = 0.02        # it waits this far before that for a mount far behind (over a link)
ASIDE_MOUNT_BEHIND_RAD = math.radians(20)
ASIDE_SETTLE_DEG = 6.0     # its readings count once the head rings within this, unless told
SYNC_TURN_MAX = 5          # at most: one wheel at 90 % of the other
STEER_DELAY_S = 0.04       # the heading gain holds for a loop delay up to this; beyond, it shrinks
CROSS_GAIN_RAD_PER_M = 3.5  # driving straight: steer this much per metre off the row's middle
CROSS_MAX_RAD = math.radians(3)
TRIM_RATE = 4.0            # the wheels' power trim learns this much per rad of heading error per s
TRIM_MAX = 0.15            # one wheel's power at most this share above the other's
MIN_POWER = 4              # below this an NXT motor barely turns
LAGGING_TACHOS_S = 0.03    # tachos slower than this: stops at a point by the firmware too
FINE_TACHOS_S = 0.015      # tachos slower than this (any link's): fine turns by the firmware
FIRMWARE_PACE_S = 0.06     # tachos slower than this: the firmware stops the motors (tacho limits)
FIRMWARE_FINE_POWER = 8    # a firmware turn's gentle move: it coasts ~3 wheel degrees past
REAIM_RAD = math.radians(1.5)  # off its way this far, a firmware straight turns first
AIM_ACROSS_M = 0.005           # a firmware straight that would end this far across its row
AIM_MAX_RAD = math.radians(8)  # aims at most this far off its way
AIM_MIN_M = 0.05               # to end in the middle of the row, if at least this long
STILL_TACHO_DEG = 1.1      # a wheel this far between two reads is still (a degree, and a margin)
FIRMWARE_SETTLE_S = 1.0    # the longest wait for the wheels to come to rest after a move
MAX_OVERSHOOT_DEG = 40.0   # a braked NXT motor at full power stops within this past its limit
OVERSHOOT_PRIOR_DEG_PER_POWER = 0.2  # until learnt: a braked motor stops some 15 deg past at speed


class Pace:
    """How often fresh readings come: a smoothed interval between them [s]."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: float | None = None

    def restart(self, at_least_s: float = 0.0) -> None:
        """A new search begins: the pause since the last one is not the link's pace. Until
        readings show otherwise, they come no quicker than ``at_least_s`` (the pace of an
        earlier search may have been a faster link's, or the first one's a guess)."""
        self._last = None
        self.interval_s = max(self.interval_s, at_least_s)

    def came(self, reading: Reading) -> None:
        self.at(reading.asked_s)

    def at(self, t_s: float) -> None:
        """Something new came at ``t_s``."""
        if self._last is not None and t_s > self._last:
            self.interval_s = 0.8 * self.interval_s + 0.2 * (t_s - self._last)
            self._last = t_s
        elif self._last is None:
            self._last = t_s


class ConeAside(Exception):
    """A look aside while driving saw a cone there (the range [cm] in ``args[0]``)."""


class MotionError(Exception):
    """A primitive could not finish; ``code`` says why, as nav/cmd replies do."""

    def __init__(self, code: NavError, detail: str) -> None:
        super().__init__(f"{code.value}: {detail}")
        self.code = code
        self.detail = detail


@dataclass
class Outcome:
    """How a primitive ended; a scan's reading per direction."""

    ok: bool = True
    error: NavError | None = None
    detail: str | None = None
    blocked: dict[Heading, bool] | None = None
    range_cm: dict[Heading, int] | None = None
    squared: bool = False


@dataclass
class Motion:
    """The robot's belief (cell, heading, pose) and its primitives."""

    hw: Hardware
    rows: int
    cols: int
    cell_m: float
    cell: Cell
    heading: Heading
    params: MotionParams = field(default_factory=MotionParams)
    # Called with the estimate's yaw [rad] the moment a squaring fixed it (a bench
    # compares it with the truth there).
    on_fix: Callable[[float], None] | None = None
    # Called as a line counted unseen fixes the position: its axis (0: x, 1: y), the
    # estimate's error as weighed and as the span's middle alone would have had it [m],
    # before the estimate (at the tachos' time) is corrected (a bench compares with the truth).
    on_counted: Callable[[int, float, float], None] | None = None

    def __post_init__(self) -> None:
        p = self.params
        x, y = self.cell_center(self.cell)
        # Raw odometry, as published on nxt/odom, and the estimate the
        # primitives steer by: the same integration, plus the line fixes.
        self.odom = Odometry(p.wheel_radius_m, p.axle_track_m, x, y, self.heading.yaw_rad)
        self.est = Odometry(p.wheel_radius_m, p.axle_track_m, x, y, self.heading.yaw_rad)
        self.mount_target_rad = 0.0
        self.mount_active = False
        self._faults = len(self.hw.faults())
        self.fault: str | None = None
        self.squares = 0
        self.lines_missed = 0  # lines crossed between two readings, found again backing up
        self.lines_counted = 0  # lines crossed between two readings, the firmware's count showed
        self.stops_on_line = 0  # lines to square on that the brick stopped the wheels on
        self.runs_on = 0  # runs the brick drove on from their last line to the cell's middle
        self.calibration = OdometryCalibration(p.axle_track_m, placed_sd_rad=PLACED_SD_RAD)
        self._missed_fix = False
        self._fix_sd_rad = PLACED_SD_RAD  # the last heading fix's own spread
        # How far the position may be off on each axis, to weigh a line counted unseen.
        self.spread = AlongSpread(PLACED_SD_M)
        self.fixes_doubted = 0  # fixes not taken: too far from the belief, and not confirmed
        self._doubted: float | None = None  # the last one's error, while none was taken since
        self._straight_since_fix = 0   # advances since the last heading fix
        self._turned_since_fix = True  # a turn since the last fix (the start counts as one)
        self._guard: AdvanceGuard | None = None  # set while a guarded advance drives
        self._guard_asked = -math.inf  # the guard's last sonar reading was asked for then
        self._aside: AsideWatch | None = None  # set while the robot looks aside driving in
        self.history = PoseHistory(keep_s=30.0)  # where the estimate was (a slow sweep, whole)
        self._sweep_from: Pose | None = None  # where a sweep the brick notes began, at rest
        self._light_pace = Pace(p.control_period_s)  # how often fresh light readings come
        self._overshoot_deg: dict[int, float] = {}   # a firmware move's overshoot, by power
        # The mount's first firmware move's overshoot [mount degrees], by power, once learnt.
        self._mount_overshoot_deg: dict[int, float] = {}
        self._trim = 0.0  # the right wheel's extra power driving straight, as a share of the power
        self._stopped_s: float | None = None  # the wheels were told to stop then (None: to move)
        # Tachos read from then on show the wheels at rest: the brick stopped them before, and
        # they coast no longer (None: not known so, a stop the host asked for).
        self._rest_at_s: float | None = None
        self.ring = MountRing(p.mount_spring_hz, p.mount_damping, p.mount_arm_m)
        self._driven_m = 0.0  # by raw odometry, forwards and back
        self.settled_s: dict[Heading, float] = {}  # the last scan's settle, per direction
        self.sense()

    # --- geometry and sensing ----------------------------------------------------------

    def _pose_now(self, t_s: float, tachos_deg: tuple[float, float]) -> Pose:
        """The estimate as a pose, with the calibration's totals and the tachos it came from."""
        turned, driven = self.calibration.since_fix()
        return Pose(t_s, self.est.x_m, self.est.y_m, self.est.yaw_rad, turned, driven,
                    tachos_deg)

    def restore_calibration(self, state: Mapping[str, Any]) -> None:
        """Start the odometry calibration from what an earlier session learnt
        (:meth:`OdometryCalibration.state`), and steer by it from now on."""
        self.calibration.restore(state)
        self.calibration.apply(self.est)

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        return ((cell[0] + 0.5) * self.cell_m, (cell[1] + 0.5) * self.cell_m)

    @property
    def mount_rad(self) -> float:
        return math.radians(self.hw.mount_tacho_deg())

    def sense(self) -> None:
        """After each control period: odometry from the tachos, the mount's loop, faults."""
        t = self.hw.tacho_time_s()
        left, right = self.hw.wheel_tachos_deg()
        if self.est.t_s is None or t > self.est.t_s:
            # Tachos read since the last period (over a link most periods bring none): a step
            # is then what the wheels did between two reads, and "still" means still.
            self.odom.update(t, left, right)
            x, y = self.est.x_m, self.est.y_m
            self.est.update(t, left, right)
            self.spread.moved(self.est.x_m - x, self.est.y_m - y,
                              math.hypot(self.calibration.drift_sd_rad(), self._fix_sd_rad))
            self._driven_m += self.odom.last_step_m
            self.calibration.moved(self.est.last_turn_rad, self.est.last_step_m)
        self.ring.observe(t, self.mount_rad, self.odom.yaw_rad, self._driven_m)
        self.history.add(self._pose_now(t, (left, right)))
        if self.mount_active:
            err = self.mount_target_rad - self.mount_rad
            p = self.params
            power = max(-p.mount_max_power, min(p.mount_max_power, p.mount_kp * err))
            if abs(err) < p.mount_tol_rad * 0.5:
                power = 0.0
            self.hw.set_mount_power(int(round(power)))
        faults = self.hw.faults()
        if len(faults) > self._faults:
            self.fault = faults[-1]
            self._faults = len(faults)

    def _period(self) -> Generator[None, None, None]:
        """One control period; raises MotionError if a fault happened meanwhile."""
        yield
        if self.fault is not None:
            fault, self.fault = self.fault, None
            self._power(0, 0)
            raise MotionError(NavError.FAULT, fault)
        aside = self._aside
        if aside is not None and self._mount_settled(aside.settle_rad):
            reading = self.hw.sonar_since(aside.asked_s + 1e-9)
            if reading is not None:
                aside.asked_s = reading.asked_s
                if aside.take(along(self.history.at(reading.t_s), aside.axis), reading.value):
                    raise ConeAside(reading.value)
        guard = self._guard
        tol = self.params.mount_tol_rad
        if guard is not None and guard.due(self.hw.now()) and \
                abs(self.mount_target_rad) <= tol and abs(self.mount_rad) <= tol:
            # (while the mount turns back from a look aside, its readings are not ahead)
            # Guarded advance: stop if the sonar, looking ahead, sees a cone in the next cell.
            reading = self.hw.sonar_since(max(self._guard_asked, guard.watching_since_s) + 1e-9)
            if reading is not None:
                self._guard_asked = reading.asked_s
                where = along(self.history.at(reading.t_s), guard.axis)
                if guard.blocked(self.hw.now(), where, reading.value):
                    self._power(0, 0)
                    raise MotionError(NavError.BLOCKED, "a cone stands in the next cell")

    def _mount_settled(self, tol_rad: float) -> bool:
        """The mount at its target and its head ringing within ``tol_rad``."""
        return abs(self.mount_target_rad - self.mount_rad) <= self.params.mount_tol_rad and \
            self.ring.amplitude_rad(self.hw.now()) <= tol_rad

    def _fresh(self, read: Callable[[float], Reading | None],
               since_s: float) -> Generator[None, None, Reading]:
        """The first reading asked for at ``since_s`` or later; control periods pass meanwhile."""
        while True:
            reading = read(since_s)
            if reading is not None:
                return reading
            yield from self._period()

    def _correct(self, x_m: float | None = None, y_m: float | None = None,
                 yaw_rad: float | None = None) -> None:
        """A fix of the estimate; the poses it had before move with it."""
        dx = 0.0 if x_m is None else x_m - self.est.x_m
        dy = 0.0 if y_m is None else y_m - self.est.y_m
        dyaw = 0.0 if yaw_rad is None else wrap_rad(yaw_rad - self.est.yaw_rad)
        self.est.correct(x_m=x_m, y_m=y_m, yaw_rad=yaw_rad)
        self.history.shift(dx, dy, dyaw)

    def _wait(self, duration_s: float) -> Generator[None, None, None]:
        end = self.hw.now() + duration_s - 1e-9
        while self.hw.now() < end:
            yield from self._period()

    def _stopping_s(self) -> float:
        """How long the robot goes on at its speed after the estimate says stop: the
        motors' own coasting, plus the tachos' age and the command's way to the brick."""
        return self.params.coast_s + 1.5 * self.hw.tacho_interval_s()

    def _brake(self) -> Generator[None, None, None]:
        """Brake until the tachos stand still (or, at most, three coasting times)."""
        self._power(0, 0)
        end = self.hw.now() + self.params.coast_s * 3 - 1e-9
        seen = self.est.t_s
        while self.hw.now() < end:
            yield from self._period()
            fresh = self.est.t_s  # the tachos odometry took in last (the brick's may be newer)
            if fresh is not None and (seen is None or fresh > seen):
                if self.est.last_step_m == 0.0 and self.est.last_turn_rad == 0.0:
                    break  # fresh tachos, and not one degree moved since the ones before
                seen = fresh

    # --- rotate --------------------------------------------------------------------------

    def rotate(self, heading: Heading) -> Step:
        """Turn in place to the absolute ``heading``, the short way round."""
        try:
            yield from self._turn_in_two_phases(heading.yaw_rad)
        finally:
            self._power(0, 0)
        if heading is not self.heading:
            self._turned_since_fix = True
        self.heading = heading
        return Outcome()

    def _turn_in_two_phases(self, target: float) -> Generator[None, None, None]:
        """The seed's two phases: coarse to within 0.1 rad, then fine to the final threshold."""
        p = self.params
        if self._slow_tachos():  # the firmware turns; it does its own fine move
            yield from self._firmware_turn(target, p.rotate_coarse_power, p.rotate_final_tol_rad)
            return
        yield from self._turn_to(target, p.rotate_coarse_power, p.rotate_coarse_tol_rad)
        if self.hw.tacho_interval_s() > FINE_TACHOS_S:
            # A fine turn starts from rest: by the time tachos show it moving, a link's
            # delay has let it turn past a fine threshold (over USB, ~4 deg a try against
            # 0.8: up to eight tries, ~0.2 s each, from side to side). The brick stops it
            # on time.
            yield from self._firmware_turn(target, p.rotate_fine_power, p.rotate_final_tol_rad)
            return
        for _ in range(8):
            if abs(wrap_rad(target - self.est.yaw_rad)) <= p.rotate_final_tol_rad:
                break
            yield from self._turn_to(target, p.rotate_fine_power, p.rotate_final_tol_rad)

    def _turn_to(self, target: float, power: int, tol: float) -> Generator[None, None, None]:
        err = wrap_rad(target - self.est.yaw_rad)
        if abs(err) <= tol:
            return
        sign = 1 if err > 0 else -1
        while True:
            err = wrap_rad(target - self.est.yaw_rad)
            coast = abs(self.est.w_radps) * self._stopping_s()
            # Past the target: the error's sign flipped near it. Half a turn away it flips
            # when the estimate first moves the other way (a stop's tail, tachos that come
            # late): that is still the whole turn to go.
            if abs(err) - coast <= tol or ((err > 0) != (sign > 0) and abs(err) < 0.5 * math.pi):
                break
            self._power(-sign * power, sign * power)
            yield from self._period()
        yield from self._brake()

    # --- straight ----------------------------------------------------------------------------

    def _left_of_row_m(self, yaw: float) -> float:
        """How far the estimate is left of the middle of its row or column, driving along
        ``yaw`` [m]."""
        axis = 1 if abs(math.cos(yaw)) > 0.5 else 0  # the coordinate across the motion
        across = (self.est.x_m, self.est.y_m)[axis] - self.cell_center(self.cell)[axis]
        return across * (math.cos(yaw) if axis == 1 else -math.sin(yaw))

    def _ends_left_m(self, yaw: float, length_m: float) -> float:
        """How far left of its row's middle a straight of ``length_m`` along ``yaw``, on the
        heading as it is, would end [m] (:meth:`_left_of_row_m`)."""
        return self._left_of_row_m(yaw) + length_m * math.sin(wrap_rad(self.est.yaw_rad - yaw))

    @staticmethod
    def _toward_row_rad(left_m: float, length_m: float) -> float:
        """The turn off its way that a straight of ``length_m`` (negative: back), begun
        ``left_m`` left of the row's middle (:meth:`_left_of_row_m`), takes to end in that
        middle, at most AIM_MAX_RAD; none for a straight under AIM_MIN_M."""
        if abs(length_m) < AIM_MIN_M:
            return 0.0
        return max(-AIM_MAX_RAD, min(AIM_MAX_RAD, math.atan(-left_m / length_m)))

    def _drive_along(self, yaw: float, direction: int, power: int) -> None:
        """Wheel powers for driving along ``yaw`` (direction +1 forward, -1 back).

        The heading is held by a proportional term and a trim that learns,
        over every straight drive, the power one wheel needs more than the
        other (NXT motors differ by a few per cent): without it the heading
        would settle off by the error the proportional term needs to make up
        that difference. A small cross-track term steers back towards the
        middle of the row or column, as far as the estimate sees.
        """
        p = self.params
        left = self._left_of_row_m(yaw)
        want = yaw - max(-CROSS_MAX_RAD, min(CROSS_MAX_RAD, CROSS_GAIN_RAD_PER_M * left * direction))
        err = wrap_rad(want - self.est.yaw_rad)
        if self.hw.tacho_interval_s() > SYNC_TACHOS_S:
            # Tachos this late swing a loop that steers by wheel powers from side to side:
            # the brick keeps the wheels in step instead, and a gentle turn ratio, a step per
            # SYNC_TURN_PER_RAD of heading error, takes out the drift of unequal wheels.
            turn = int(round(max(-SYNC_TURN_MAX, min(SYNC_TURN_MAX, SYNC_TURN_PER_RAD * err))))
            self._stopped_s = self._rest_at_s = None
            self.hw.drive_synced(int(direction * power), turn * direction)
            return
        if abs(self.est.v_mps) > 0.05 and not self._lagging_tachos():
            # Learnt while driving, not while starting or stopping, and from tachos fresh
            # enough: a link's late ones show turns that are not there.
            self._trim = max(-TRIM_MAX, min(TRIM_MAX, self._trim + TRIM_RATE * err * direction
                                            * p.control_period_s))
        # A link's delay in the loop: less gain, or the heading swings from side to side.
        gain = p.heading_gain * min(1.0, STEER_DELAY_S / (p.control_period_s +
                                                          1.5 * self.hw.tacho_interval_s()))
        corr = gain * err + self._trim * power * direction
        corr = max(-power * 0.6, min(power * 0.6, corr))
        self._power(int(round(direction * power - corr)), int(round(direction * power + corr)))

    def go_straight(self, length_m: float) -> Step:
        """Drive ``length_m`` along the current heading by odometry (negative: back)."""
        try:
            yield from self._straight(length_m)
        finally:
            self._power(0, 0)
        return Outcome()

    def _straight(self, length_m: float) -> Generator[None, None, None]:
        p = self.params
        if self._lagging_tachos():
            # Stopping on a point by tachos a link's delay old overshoots, and one wheel
            # stops before the other: the brick stops each at its angle, from rest.
            yaw = self.heading.yaw_rad
            x0, y0 = self.est.x_m, self.est.y_m
            yield from self._at_rest()
            gone = (self.est.x_m - x0) * math.cos(yaw) + (self.est.y_m - y0) * math.sin(yaw)
            # Off its way this far (as the estimate sees) the robot turns back onto it first:
            # the run here was steered by tachos a link's delay old, and it stopped, and a
            # firmware move cannot steer; and after it, as the wheels' own stops at their
            # limits turn it. The way it turns onto is aimed at the row's middle where the
            # straight would end further across (over Bluetooth a robot that knew it was 2 cm
            # across its row ended each one-cell move as far off).
            # A robot that turns anyway (off its way more than REAIM_RAD: a squaring just
            # fixed its heading) aims at the middle whatever its offset.
            rest_m = length_m - gone
            left = self._left_of_row_m(yaw)
            off = wrap_rad(self.est.yaw_rad - yaw)
            ends_left = self._ends_left_m(yaw, rest_m)
            aims = abs(ends_left) > AIM_ACROSS_M or abs(off) > REAIM_RAD
            yield from self._reaim(yaw + (self._toward_row_rad(left, rest_m) if aims else 0.0))
            yield from self._firmware_straight(rest_m / math.cos(wrap_rad(self.est.yaw_rad - yaw)))
            yield from self._reaim(yaw)
            return
        yaw = self.heading.yaw_rad
        ux, uy = math.cos(yaw), math.sin(yaw)
        x0, y0 = self.est.x_m, self.est.y_m
        direction = 1 if length_m >= 0 else -1
        goal = abs(length_m)
        while True:
            done = ((self.est.x_m - x0) * ux + (self.est.y_m - y0) * uy) * direction
            left = goal - done
            coast = abs(self.est.v_mps) * self._stopping_s()
            if left - coast <= p.straight_tol_m:
                break
            power = p.drive_power if left > 0.06 else max(p.approach_power * 0.6,
                                                         p.drive_power * left / 0.06)
            self._drive_along(yaw, direction, int(power))
            yield from self._period()
        yield from self._brake()

    # --- firmware moves, where the tachos come too slowly to steer by ----------------------------

    def _reaim(self, yaw: float) -> Generator[None, None, None]:
        """At rest: a firmware turn back to ``yaw`` if the estimate is more than REAIM_RAD off."""
        if abs(wrap_rad(yaw - self.est.yaw_rad)) > REAIM_RAD:
            p = self.params
            yield from self._firmware_turn(yaw, p.rotate_fine_power, p.rotate_final_tol_rad)

    def _lagging_tachos(self) -> bool:
        """The tachos come late enough that a stop they steer misses: fine turns and stops
        at a point by the firmware."""
        return self.hw.tacho_interval_s() > LAGGING_TACHOS_S

    def _slow_tachos(self) -> bool:
        """The tachos come too slowly to stop a motor on time: let the brick's firmware do it."""
        return self.hw.tacho_interval_s() > FIRMWARE_PACE_S

    def _firmware_move(self, left_deg: float, right_deg: float, power: int,
                       each: Callable[[], None] | None = None, settle: bool = True,
                       then: Callable[[], bool] | None = None) -> Generator[None, None, float]:
        """One tacho-limited move, less the overshoot learned at ``power``; the wheel degrees
        done. It ends at rest too, or (``settle`` False) once the brick says it stopped the
        motors, or as soon as ``then`` says the next move is to be sent (it reaches the brick
        as this one ends: :meth:`_ends_within`). ``each`` runs every control period till then
        (a sweep's light readings). Begun from rest (:meth:`_at_rest`), it learns the
        overshoot; begun as another move ended, its measure began mid-way."""
        size = 0.5 * (abs(left_deg) + abs(right_deg))
        over = min(self._overshoot_at(power), 0.5 * size)
        scale = (size - over) / size if size > 0 else 0.0
        from_rest = not self.hw.wheels_moving()
        before = self.hw.wheel_tachos_deg()
        self._stopped_s = self._rest_at_s = None
        self.hw.move_wheels(left_deg * scale, right_deg * scale, power)
        while self.hw.wheels_moving():
            if each is not None:
                each()
            if then is not None and then():
                return size * scale  # the next move takes over: this one is as good as done
            yield from self._period()
        # The brick stopped them by the tachos it read last (or one read before them, as the
        # owner takes a batch in): the wheels coast on a little, and reads after show them still.
        self._stopped_s = self.hw.tacho_time_s()
        self._rest_at_s = self._stopped_s + self._coasts_s(over)
        if settle:
            yield from self._settled(self._stopped_s, each)
        after = self.hw.wheel_tachos_deg()
        done = 0.5 * (abs(after[0] - before[0]) + abs(after[1] - before[1]))
        seen = done - size * scale
        # Not yet at rest (``settle`` False), the overshoot is not all in.
        if from_rest and settle and size * scale >= 5.0:
            # Learnt from moves long enough to reach their speed; a wheel that was still
            # moving when asked (or was stopped by something) teaches nothing.
            self._learn_overshoot(power, seen)
        return done

    def _overshoot_at(self, power: int) -> float:
        """What a tacho-limited move at ``power`` overshoots its limit [wheel degrees]: as
        learnt, or the prior until then."""
        return self._overshoot_deg.get(power, OVERSHOOT_PRIOR_DEG_PER_POWER * power)

    def _learn_overshoot(self, power: int, seen_deg: float,
                         learnt: dict[int, float] | None = None) -> None:
        """A braked stop from ``power``'s speed went ``seen_deg`` past where the brick braked:
        what a tacho-limited move at that power overshoots, learnt (if within
        MAX_OVERSHOOT_DEG) into ``learnt`` (the wheels' by default)."""
        learnt = self._overshoot_deg if learnt is None else learnt
        if 0.0 <= seen_deg <= MAX_OVERSHOOT_DEG:
            learnt[power] = 0.5 * learnt.get(power, seen_deg) + 0.5 * seen_deg

    def _ends_within(self, left: float, rate: float, most: float) -> bool:
        """A move under way, ``left`` from its end by the last tachos and going toward it at
        ``rate`` (per second, by the estimate), ends within the time a command takes to reach
        the brick (:meth:`Hardware.command_delay_s`), the tachos carried on to now: a command
        sent now arrives as it ends. Never further than ``most`` from the end (a rate
        misjudged would cut the move short by more)."""
        delay = self.hw.command_delay_s()
        if delay <= 0.0 or rate <= 0.0:
            return False  # not under way toward it yet, by the tachos
        unseen = max(0.0, self.hw.now() - self.hw.tacho_time_s())
        return left - rate * unseen <= min(most, rate * delay)

    def _turn_ends_within(self, target: float, way: int, most_rad: float) -> bool:
        """:meth:`_ends_within` for a turn toward ``target`` (``way`` 1 to the left, -1 right)."""
        return self._ends_within(wrap_rad(target - self.est.yaw_rad) * way,
                                 self.est.w_radps * way, most_rad)

    def _at_rest(self) -> Generator[None, None, None]:
        """Stopped, and the estimate from tachos read since the stop: a move is measured from
        there (a quarter of a second of turning the tachos had not shown was a 15 deg
        mistake). Wheels stopped a while ago (a brake, a firmware move) whose reads since
        show them still are at rest already: over Bluetooth each wait was another batch."""
        self._power(0, 0)
        stopped = self._stopped_s
        yield from self._settled(self.hw.now() if stopped is None else stopped)

    def _power(self, left: int, right: int) -> None:
        """Wheel powers, and when the wheels were last told to stop (None: told to move)."""
        if left or right:
            self._stopped_s = self._rest_at_s = None
        elif self._stopped_s is None:
            self._stopped_s = self.hw.now()
        self.hw.set_wheel_power(left, right)

    def _settled(self, since_s: float,
                 each: Callable[[], None] | None = None) -> Generator[None, None, None]:
        """Until odometry has taken in tachos read after ``since_s`` and they show the wheels
        still (at most FIRMWARE_SETTLE_S): neither moved more than a tacho degree since the
        read before (a braked motor holds its place within a degree, and at a link's pace a
        degree between two reads looked like motion: every stop waited ~0.25 s over USB), or
        read once the wheels the brick stopped can coast no more (:meth:`_coasts_s`): over
        Bluetooth the second read after a stop came ~0.15 s after the first. ``each`` runs
        every control period meanwhile."""
        deadline = self.hw.now() + FIRMWARE_SETTLE_S
        while self.hw.now() < deadline:
            t = self.est.t_s
            if t is not None and t > since_s and (
                    self._wheels_still() or (self._rest_at_s is not None and t >= self._rest_at_s)):
                return
            if each is not None:
                each()
            yield from self._period()

    def _coasts_s(self, over_deg: float) -> float:
        """How long after the brick stopped the wheels at a tacho limit (braking) they may still
        turn a tacho degree: a braked motor slows as the coast does, from a speed whose whole
        coast is the move's overshoot, ``over_deg``."""
        return self.params.coast_s * math.log(max(1.0, over_deg / STILL_TACHO_DEG))

    def _wheels_still(self) -> bool:
        """Neither wheel moved more than one tacho degree between the last two reads."""
        e = self.est
        half = 0.5 * e.last_turn_rad * e.axle_track_m
        degree = math.radians(STILL_TACHO_DEG) * self.params.wheel_radius_m
        return abs(e.last_step_m - half) <= degree and abs(e.last_step_m + half) <= degree

    def _spin_wheel_deg(self, turn_rad: float) -> float:
        """How far each wheel turns (the right forward, the left back) for a turn on the spot
        of ``turn_rad`` [deg]."""
        return math.degrees(turn_rad * self.est.axle_track_m / 2.0 / self.params.wheel_radius_m)

    def _firmware_turn(self, target: float, power: int, tol: float) -> Generator[None, None, None]:
        """Turn by a tacho-limited move, and one gentle move for what it left.

        The brick cannot turn finer than what its wheels coast past a stop, so
        what remains after the gentle move stays: the next line's squaring
        fixes the heading.
        """
        p = self.params
        yield from self._at_rest()  # each move below ends at rest as well
        for attempt in range(2):
            err = wrap_rad(target - self.est.yaw_rad)
            if abs(err) <= tol:
                return
            wheel_deg = self._spin_wheel_deg(err)
            if abs(wheel_deg) < 1.0:
                return  # less than the tachos count
            # A short turn at less power: a braked motor overshoots its limit with its speed.
            use = max(FIRMWARE_FINE_POWER, min(power, int(math.degrees(abs(err))))) \
                if attempt == 0 and abs(err) > p.rotate_coarse_tol_rad else FIRMWARE_FINE_POWER
            yield from self._firmware_move(-wheel_deg, wheel_deg, use)

    def _firmware_straight(self, length_m: float,
                           chain_m: float | None = None) -> Generator[None, None, None]:
        """Drive ``length_m`` (negative: back) by one tacho-limited move of both wheels, from
        rest; with ``chain_m``, only until the next move is to be sent (:meth:`_ends_within`,
        at most ``chain_m`` before the end): the wheels may still be turning."""
        p = self.params
        wheel_deg = math.degrees(length_m / p.wheel_radius_m)
        if abs(wheel_deg) >= 1.0:
            power = p.drive_power if abs(length_m) > 0.06 else p.approach_power
            yaw = self.est.yaw_rad
            way = 1.0 if length_m > 0 else -1.0

            def along() -> float:
                return self.est.x_m * math.cos(yaw) + self.est.y_m * math.sin(yaw)
            end = along() + length_m
            then = None if chain_m is None else \
                lambda: self._ends_within((end - along()) * way, self.est.v_mps * way, chain_m)
            yield from self._firmware_move(wheel_deg, wheel_deg, power, settle=then is None,
                                           then=then)

    # --- advance -------------------------------------------------------------------------------

    def _to_middle(self, cell: Cell, heading: Heading) -> Generator[None, None, None]:
        """Drive along ``heading`` (forward or back) to the middle of ``cell`` on that axis."""
        axis, sign = self._axis(heading)
        target = self.cell_center(cell)[axis]
        yield from self._straight((target - (self.est.x_m, self.est.y_m)[axis]) * sign)

    def _run_on_m(self, cell: Cell, near_edge_m: float) -> float:
        """How far the brick is to drive the axle on from the crossing of the line before
        ``cell`` (its near edge at ``near_edge_m``) to the cell's middle, by itself (no stop
        at the line first); 0 where it is not to: the brick's program does not note the
        crossings, or the link is quick enough for the host to stop the run, or the run on
        its heading as it is would end more than RUN_ON_ACROSS_M off its row's middle (it
        stops at the line, and a firmware straight aimed at the middle takes it on)."""
        if not (self.hw.edges_noted() and self._slow_tachos()):
            return 0.0
        axis, sign = self._axis(self.heading)
        axle = near_edge_m - sign * self.params.light_offset_m  # at the crossing
        on_m = max(0.0, (self.cell_center(cell)[axis] - axle) * sign)
        yaw = self.heading.yaw_rad
        ahead_m = on_m + (axle - (self.est.x_m, self.est.y_m)[axis]) * sign
        return on_m if abs(self._ends_left_m(yaw, ahead_m)) <= RUN_ON_ACROSS_M else 0.0

    def _sensor_past_m(self, near_edge_m: float) -> float:
        """How far past a line's near edge, at ``near_edge_m`` on the heading's axis, the light
        sensor is by the estimate [m]."""
        axis, sign = self._axis(self.heading)
        return (self._sensor_at(self.hw.tacho_time_s(), axis, sign) - near_edge_m) * sign

    def _near_edge_m(self, heading: Heading) -> float:
        """Where the near edge of the line ahead of the cell along ``heading`` is, on its axis."""
        axis, sign = self._axis(heading)
        middle = self.cell_center(self.cell)[axis]
        return middle + sign * (self.cell_m - self.params.line_width_m) / 2.0

    def _axis(self, heading: Heading) -> tuple[int, float]:
        """0 for x, 1 for y; and the sign of motion along it."""
        return (0, float(heading.dx)) if heading.dx else (1, float(heading.dy))

    def _cross_line(self, heading: Heading, max_m: float, expected_along_m: float,
                    precise: bool, back: bool = False, stop: bool = False,
                    run_on_m: float = 0.0) -> Generator[None, None, bool]:
        """Drive along ``heading`` until the light sensor sees the line; fix the position on that axis.

        The motors keep running: the caller drives on, or stops. ``precise``:
        slow to the approach power near the line (a fix within a millimetre or
        two, and a stop on the line to square there); otherwise only as slow as
        the link needs for a reading to fall on the line, so a run crosses it
        at speed. ``expected_along_m`` is the line's near edge on the axis. ``back``:
        the robot comes back onto the line after (a slow link's squaring), by the fix:
        crossed as fast as a reading falls on it, not as fast as the firmware's count
        allows (a fix within 1.5 cm put the sensor off the 2 cm line).
        A line crossed between two readings (a host too busy to ask in time, a
        reply late over the link) shows in the firmware's count of the light's
        changes (:attr:`Reading.edges`): the position is fixed from the two
        readings' places (:meth:`_counted_fix`), and a ``precise`` crossing comes
        back onto the line by a firmware move. Where nothing counts, such a line
        is found again backing up slowly (:meth:`_back_to_line`); the robot stops
        on it. ``stop``: where the brick's program notes the crossings, it brakes the
        wheels on the line itself, or ``run_on_m`` on (:meth:`_cross_noted`). True if it did.
        """
        if self.hw.edges_noted() and not precise:
            return (yield from self._cross_noted(heading, max_m, expected_along_m, stop,
                                                 run_on_m))
        p = self.params
        axis, sign = self._axis(heading)
        yaw = heading.yaw_rad
        start = (self.est.x_m, self.est.y_m)[axis]
        asked = self.hw.now()  # readings from now on: not the white of a line behind
        self._light_pace.restart(0.5 * self.hw.tacho_interval_s())
        accept_m = LINE_ACCEPT_CELLS * self.cell_m
        green: Reading | None = None  # the last reading off the line
        edge, toward = expected_along_m, sign  # the edge the sensor meets, and its way
        readings, gap, last_t = 0, 0.0, self.hw.now()  # for the error's detail
        counted: tuple[float, float, float] | None = None  # counted unseen: error, sd, middle
        while True:
            pos = (self.est.x_m, self.est.y_m)[axis]
            if (pos - start) * sign > max_m:
                raise MotionError(NavError.NO_LINE, f"no white line within {max_m:.2f} m "
                                  f"({readings} light readings, at most {gap:.2f} s apart)")
            sensor = pos + sign * p.light_offset_m
            reading, asked = self._next_light(asked)
            if reading is not None:
                readings, gap = readings + 1, max(gap, reading.asked_s - last_t)
                last_t = reading.asked_s
                past = (self._sensor_at(reading.t_s, axis, sign) - expected_along_m) * sign
                if reading.value < p.line_threshold:
                    if green is not None and green.edges is not None and \
                            reading.edges is not None and green.edges != reading.edges:
                        # Placed between two tachos, not carried on past the newest: the
                        # motors run on meanwhile.
                        yield from self._tachos_after(reading.t_s)
                        counted = self._counted_fix(green, reading, axis, sign,
                                                    expected_along_m, accept_m)
                        if counted is not None:
                            break
                    green = reading
                    if past > accept_m + p.line_width_m:
                        # Green where no white would count as this line any more: it was
                        # crossed between two readings.
                        reading, green = yield from self._back_to_line(heading,
                                                                       expected_along_m)
                        edge, toward = expected_along_m + sign * p.line_width_m, -sign
                        break
                elif abs(past) < accept_m:
                    break  # the line expected, not the one just crossed (its edge flickers)
            interval = self._light_pace.interval_s
            counting = green is not None and green.edges is not None and not back
            slow = self._approach_power(interval) if precise else \
                self._detect_power(interval, counting)
            # Slow in time: the robot goes on while the tachos age (between two reads, and
            # the newest's age now), and the motors take a while to slow down. Where the
            # tachos come slowly, a run goes no faster than SLOW_LINK_RUN_MPS between lines,
            # or COUNTED_RUN_MPS where the firmware counts them (no slow-down to see one).
            top = COUNTED_RUN_MPS if counting else SLOW_LINK_RUN_MPS
            fast = p.drive_power if self.hw.tacho_interval_s() <= SYNC_TACHOS_S else \
                min(p.drive_power, int(100.0 * top / self._top_mps))
            unseen = self.hw.tacho_interval_s() + max(0.0, self.hw.now() - self.hw.tacho_time_s())
            window = max(p.approach_window_m, p.line_width_m + fast / 100.0 *
                         self._top_mps * (3.0 * p.coast_s + interval + unseen))
            near = slow < fast and abs(expected_along_m - sensor) < window
            if self._guard is not None and near != self._guard.paused:
                # Near the line the light has the link to itself: a sonar reading is three
                # telegrams. A cone in the next cell shows long before its line.
                if near:
                    self._guard.paused = True
                else:
                    self._guard.resume(self.hw.now())
            self._drive_along(yaw, 1, slow if near else fast)
            yield from self._period()
        if self._guard is not None and self._guard.paused:
            self._guard.resume(self.hw.now())
        if counted is not None:
            self.lines_counted += 1
            if self.on_counted is not None:
                self.on_counted(axis, counted[0], counted[2])
            pos = (self.est.x_m, self.est.y_m)[axis] - counted[0]
            self.spread.fixed(axis, counted[1])
            self._correct(**{("x_m", "y_m")[axis]: pos})
            if precise:  # to stop on it: back onto its middle
                self._power(0, 0)
                yield from self._brake()
                yield from self._onto_line(heading, expected_along_m + sign * p.line_width_m / 2)
            return False
        if precise:
            self._power(0, 0)  # the caller stops on the line
        yield from self._tachos_after(reading.t_s)
        # The sensor met the edge somewhere between the last green reading and this white
        # one: half that step past it (or half the line, were the step longer); where the
        # step is long (over a link: up to 1.2 cm at a crossing to come back onto), where
        # the light crossed the threshold between them, its spot blurring the edge over a
        # few millimetres (over Bluetooth the sweeps then began within -0.3..+0.5 cm of
        # where they were meant to, against -0.2..+1.1).
        then = along(self.history.at(reading.t_s), axis)
        before = then - toward * p.line_width_m if green is None else \
            along(self.history.at(green.t_s), axis)
        step = abs(then - before)
        if green is not None and INTERPOLATE_STEP_SHARE * p.line_width_m < step < p.line_width_m:
            f = threshold_share(green.value, reading.value, p.line_threshold)
            met = before + f * (then - before)  # the axle then
            axle = edge - sign * p.light_offset_m + (then - met)
        else:
            axle = edge + toward * 0.5 * min(step, p.line_width_m) - sign * p.light_offset_m
        axle += along(self.history.at(self.hw.tacho_time_s()), axis) - then
        if axis == 0:
            self._correct(x_m=axle)
        else:
            self._correct(y_m=axle)
        # Between two readings, the edge is anywhere in half that step either way.
        self.spread.fixed(axis, math.hypot(SEEN_FIX_SD_M, 0.5 * min(step, p.line_width_m) /
                                           math.sqrt(3.0)))
        return False

    def _cross_noted(self, heading: Heading, max_m: float, expected_along_m: float,
                     stop: bool = False, run_on_m: float = 0.0) -> Generator[None, None, bool]:
        """:meth:`_cross_line` at a run's speed where the brick's program notes each crossing
        with the wheels' tachos then (:meth:`Hardware.line_edges_since`): no reading need
        fall on the line, so the run crosses it at full power and does not slow near it;
        the sensor met the near edge where the tachos were then. ``stop``: the program
        brakes the wheels on that crossing, or drives the axle ``run_on_m`` on from there
        and brakes them there (:meth:`_stopped_on_line`); True if it did. Near the line the
        run then steers no more (:meth:`_holds_steering`): a steer reaching the brick after
        the crossing would drive the wheels on (and take a run on's limits back)."""
        p = self.params
        axis, sign = self._axis(heading)
        start = (self.est.x_m, self.est.y_m)[axis]
        asked = self.hw.now()  # crossings from now on: not the white of a line behind
        accept_m = LINE_ACCEPT_CELLS * self.cell_m
        # A run on's wheel degrees, less what the brake at its end overshoots.
        over = self._overshoot_at(p.drive_power)
        limit = max(1.0, math.degrees(run_on_m / p.wheel_radius_m) - over) if run_on_m else 0.0
        self.hw.watch_lines(p.line_threshold, StopOn.WHITE if stop else StopOn.NOTHING, limit)
        held = False  # the steering held near the line
        try:
            met = None
            while met is None:
                if ((self.est.x_m, self.est.y_m)[axis] - start) * sign > max_m:
                    raise MotionError(NavError.NO_LINE, f"no white line within {max_m:.2f} m "
                                      f"(the brick noted no crossing near it)")
                for edge in self.hw.line_edges_since(asked):
                    past = (along(self._pose_at(edge), axis) + sign * p.light_offset_m -
                            expected_along_m) * sign
                    if edge.white and abs(past) < accept_m:
                        met = edge
                        break
                    asked = max(asked, edge.t_s + 1e-9)
                if met is None:
                    if not stop or not self._holds_steering(expected_along_m, axis, sign):
                        self._drive_along(heading.yaw_rad, 1, p.drive_power)
                    elif not held:
                        held = True
                        if self.hw.tacho_interval_s() > SYNC_TACHOS_S:
                            # Straight on from here, not turning as last told: a turn ratio
                            # held to a run on's end (~0.3 m) would turn it degrees past.
                            self._stopped_s = self._rest_at_s = None
                            self.hw.drive_synced(p.drive_power, 0)
                        elif self._stopped_s is not None:
                            self._drive_along(heading.yaw_rad, 1, p.drive_power)  # to start
                    yield from self._period()
            yield from self._tachos_after(met.t_s)
            then = along(self._pose_at(met), axis)
            axle = expected_along_m - sign * p.light_offset_m + \
                along(self.history.at(self.hw.tacho_time_s()), axis) - then
            self._correct(**{("x_m", "y_m")[axis]: axle})
            self.spread.fixed(axis, SEEN_FIX_SD_M)
            return stop and (yield from self._stopped_on_line(met, p.drive_power, limit))
        finally:
            if stop:
                # Nothing left armed: a stop the program did not meet (the watch reached it
                # after the crossing) would brake the wheels at the next line.
                self.hw.watch_lines(p.line_threshold)

    def _holds_steering(self, expected_along_m: float, axis: int, sign: float) -> bool:
        """A run the brick is to stop on the line at ``expected_along_m`` is near enough it
        that a steer sent now might reach the brick after the stop: the sensor's place as
        old as the tachos, a command's way out as measured, at the run's top speed (a run
        from rest, judged by its speed so far, sent its last steer too late: the brick's
        run on was taken back), and STOP_HOLD_M for the estimate's error."""
        sensor = self._sensor_at(self.hw.tacho_time_s(), axis, sign)
        late = max(0.0, self.hw.now() - self.hw.tacho_time_s()) + self.hw.tacho_interval_s() + \
            self.hw.command_delay_s()
        top = max(abs(self.est.v_mps), self._top_mps * self.params.drive_power / 100.0)
        return (expected_along_m - sensor) * sign < STOP_HOLD_M + top * late

    def _stopped_on_line(self, met: LineEdge, power: int,
                         limit_deg: float = 0.0) -> Generator[None, None, bool]:
        """Until tachos show the wheels at rest after the crossing ``met``, where the brick was
        told to brake them from a run at ``power`` (or ``limit_deg`` on from it): True if they
        came to rest within MAX_OVERSHOOT_DEG past that. That brake is what a tacho-limited
        move at the power overshoots, learnt (unlearnt, the first move to a cell's middle
        after such a stop ended 1 cm past it). Further, the watch reached the brick too late
        (after the crossing): the host brakes them, False."""
        top_dps = math.degrees(self._top_mps / self.params.wheel_radius_m) * power / 100.0
        deadline = self.hw.now() + FIRMWARE_SETTLE_S + limit_deg / top_dps
        while self.hw.now() < deadline:
            at = self.est.tachos_deg
            on = 0.0 if at is None else 0.5 * abs(at[0] - met.left_deg + at[1] - met.right_deg)
            if on > limit_deg + MAX_OVERSHOOT_DEG:
                break
            t = self.est.t_s
            # At rest: still between two reads, or (a stop on the crossing) read once a brake
            # from the run's speed can have turned them no more (:meth:`_coasts_s`; one batch,
            # not two).
            rest_s = math.inf if limit_deg else \
                met.t_s + self._coasts_s(self._overshoot_deg.get(power, MAX_OVERSHOOT_DEG))
            if t is not None and t > met.t_s and on >= limit_deg and \
                    (self._wheels_still() or t >= rest_s):
                self._power(0, 0)  # the host's own word: the run is over
                # At rest since the brick's stop: a move measured from here waits no more.
                self._stopped_s = self._rest_at_s = met.t_s
                self._learn_overshoot(power, on - limit_deg)
                if limit_deg:
                    self.runs_on += 1
                else:
                    self.stops_on_line += 1
                return True
            yield from self._period()
        self._power(0, 0)
        yield from self._brake()
        return False

    def _counted_fix(self, before: Reading, after: Reading, axis: int, sign: float,
                     expected_along_m: float, accept_m: float
                     ) -> tuple[float, float, float] | None:
        """Two green readings whose firmware counts differ: the sensor met the line's near edge
        somewhere between where it was at the two (and, were both its changes counted, left
        the far edge before the second). The estimate's error along ``axis`` [m] (belief
        minus truth) and its sd, that span weighed against how far odometry may have drifted
        on the axis (``services.robot.along_fix``), and the span's middle; None if the span is
        not near the line expected, or the sensor barely moved between the two (at rest on
        the line's edge, or the count's first change after the firmware began to count)."""
        w = self.params.line_width_m
        q0, q1 = ((self._sensor_at(r.t_s, axis, sign) - expected_along_m) * sign
                  for r in (before, after))
        both = (after.edges - before.edges) & 0xFFFF >= 2  # type: ignore[operator]
        high = q1 - w if both and q1 - w > q0 else q1
        middle = 0.5 * (q0 + high)  # the span's middle: where the belief had the edge met
        if q1 - q0 < COUNTED_MIN_SHARE * w or abs(middle) > accept_m:
            return None
        error, sd = counted_error(q0, high, self.spread.sd_m[axis], COUNT_BLUR_M)
        return error * sign, sd, middle * sign

    def _next_light(self, asked_s: float, placed: bool = False) -> tuple[Reading | None, float]:
        """A light reading asked for at ``asked_s`` or later (None while none is in), counted
        into the light's pace; and when the next one must have been asked for. ``placed``:
        each with tachos read with it (:meth:`Hardware.light_since`)."""
        reading = self.hw.light_since(asked_s, placed)
        if reading is None:
            return None, asked_s
        self._light_pace.came(reading)
        return reading, reading.asked_s + 1e-9

    def _tachos_after(self, t_s: float) -> Generator[None, None, None]:
        """Until odometry has tachos read after ``t_s`` (at most FIRMWARE_SETTLE_S): a reading
        taken then is placed between two, not carried on past the newest along the last
        two. Over Bluetooth a line counted between readings newer than the tachos had the
        sensor's place 1.5-3.7 cm off, and the fix put the robot as far off."""
        deadline = self.hw.now() + FIRMWARE_SETTLE_S
        while self.hw.tacho_time_s() < t_s and self.hw.now() < deadline:
            yield from self._period()

    def _sensor_at(self, t_s: float, axis: int, sign: float) -> float:
        """Where the light sensor was on ``axis`` at ``t_s`` (by the pose history)."""
        return along(self.history.at(t_s), axis) + sign * self.params.light_offset_m

    def _back_to_line(self, heading: Heading, expected_along_m: float
                      ) -> Generator[None, None, tuple[Reading, Reading | None]]:
        """The line before ``expected_along_m`` was crossed unseen: stop, and back up at the
        approach power until a reading falls on it; stop there. The white reading, and the
        last green one before it (None if the first was white)."""
        p = self.params
        axis, sign = self._axis(heading)
        self.lines_missed += 1
        yield from self._brake()
        asked = self.hw.now()
        self._light_pace.restart(0.5 * self.hw.tacho_interval_s())
        accept_m = LINE_ACCEPT_CELLS * self.cell_m
        green: Reading | None = None
        while True:
            sensor = self._sensor_at(self.hw.tacho_time_s(), axis, sign)
            if (expected_along_m - sensor) * sign > accept_m:
                raise MotionError(NavError.NO_LINE, "a line crossed unseen, and not found "
                                                    "again backing up")
            reading, asked = self._next_light(asked)
            if reading is not None:
                if reading.value < p.line_threshold:
                    green = reading
                elif abs(self._sensor_at(reading.t_s, axis, sign) - expected_along_m) < accept_m:
                    break
            self._drive_along(heading.yaw_rad, -1,
                              self._approach_power(self._light_pace.interval_s))
            yield from self._period()
        yield from self._brake()
        return reading, green

    def _drive_to_line(self, heading: Heading, max_m: float,
                       expected_along_m: float) -> Generator[None, None, None]:
        """Drive along ``heading`` to the line, slowly near it, and stop there (position fixed)."""
        yield from self._cross_line(heading, max_m, expected_along_m, precise=True)
        self._power(0, 0)
        yield from self._brake()

    def _onto_line(self, heading: Heading, middle_m: float,
                   chain: bool = False) -> Generator[None, None, None]:
        """Back (or on) to the line just crossed, by one firmware move: the light sensor onto
        its middle, ``middle_m`` on the axis of ``heading`` (the crossing fixed the position
        along it). Over a slow link a stop on a line by the light takes an approach
        slow enough to stop within the line a round trip after the reading (over Bluetooth
        ~3.5 cm/s, ~3 s a line); a crossing at the speed a run crosses lines stops a few
        centimetres past it instead, and the brick stops the way back where it is told."""
        p = self.params
        axis, sign = self._axis(heading)
        yield from self._at_rest()
        sensor = (self.est.x_m, self.est.y_m)[axis] + sign * p.light_offset_m
        # A little past the middle, away from the near edge that the sweep finds: the move
        # ends within ~0.7 cm (Bluetooth), and a sensor left at the near edge leaves the line
        # a few degrees either side, where the axle's creep decides (a fix 5 deg wrong).
        gap = (middle_m - sensor) * sign + ONTO_AHEAD_SHARE * p.line_width_m
        if abs(gap) > p.straight_tol_m:
            # With ``chain``, a firmware sweep's first pass is sent to follow it without a stop.
            yield from self._firmware_straight(gap, chain_m=ONTO_CUT_M if chain else None)

    @property
    def _top_mps(self) -> float:
        """A wheel's speed at full power [m/s] (an NXT motor: ~170 rpm unloaded)."""
        return MOTOR_TOP_RADPS * self.params.wheel_radius_m

    def _approach_power(self, interval_s: float) -> int:
        """Power near a line to stop on it: the sensor moves at most a share of the line's width
        between two readings, and from its edge to where the robot comes to rest (a reading's
        wait for the next one, its way back over the link, the stop's own way to the motors)."""
        p = self.params
        interval = max(interval_s, p.control_period_s)
        # From the edge to rest: up to a reading's gap, then its way back and the stop's way
        # out (together about another gap, or the tachos' round trip where a link carries
        # the next reading before the last one's reply is in), then the motors' coasting.
        back = max(interval, self.hw.tacho_interval_s())
        v = LINE_STEP_SHARE * p.line_width_m / (interval + back + p.coast_s)
        return int(max(MIN_POWER, min(p.approach_power, 100.0 * v / self._top_mps)))

    def _detect_power(self, interval_s: float, counting: bool = False) -> int:
        """Power for crossing a line without a stop: a reading falls on it, even after a gap
        twice the usual (the sensor moves half the line's width per reading); where the
        firmware counts the light's changes, the line shows anyway, and the sensor moves
        up to COUNTED_STEP_M per reading (the fix within half of that)."""
        p = self.params
        step = COUNTED_STEP_M if counting else DETECT_STEP_SHARE * p.line_width_m
        v = step / max(interval_s, p.control_period_s)
        return int(max(MIN_POWER, min(p.drive_power, 100.0 * v / self._top_mps)))

    def _sweep_power(self, interval_s: float) -> int:
        """Power for a squaring sweep: a light reading every :meth:`_sweep_step_rad` of heading,
        and two steps at most between two tachos, which place the readings (tachos 0.25 s
        apart had a firmware sweep turn 57 deg between two, and a crossing's two ways
        disagree by 14)."""
        p = self.params
        pace = max(interval_s, 0.5 * self.hw.tacho_interval_s(), p.control_period_s)
        w = self._sweep_step_rad(interval_s) / pace  # [rad/s]
        wheel_mps = w * self.est.axle_track_m / 2.0
        return int(max(MIN_POWER, min(p.square_power, 100.0 * wheel_mps / self._top_mps)))

    def _sweep_step_rad(self, interval_s: float) -> float:
        """How far a sweep turns between two light readings: SWEEP_STEP_RAD at the control
        period's pace; where readings come slower (over a link), coarser, up to
        SLOW_SWEEP_STEP_RAD, so the sweep turns as fast as on the fastest pace (the edges are
        placed between tachos afterwards, and each is crossed both ways); SLOW_SWEEP_STEP_RAD
        where readings come SLOW_SWEEP_S apart or more."""
        if interval_s >= SLOW_SWEEP_S:
            return SLOW_SWEEP_STEP_RAD
        pace = SWEEP_STEP_RAD * interval_s / self.params.control_period_s
        return max(SWEEP_STEP_RAD, min(SLOW_SWEEP_STEP_RAD, pace))

    def _square_on_line(self, heading: Heading, straight_next: bool = False,
                        past_m: float | None = None) -> Generator[None, None, bool]:
        """Sweep the sensor across the line both ways; fix the heading from the two edges.
        It ends facing along ``heading`` as now fixed, but over a slow link with
        ``straight_next`` (a straight to a point follows), whose own turn onto its way
        (:meth:`_straight`) takes that one's place. ``past_m``: how far past the line's
        near edge the sensor is (None: where :meth:`_onto_line` leaves it).

        The geometry is in ``services.robot.line_squaring``; a fix also feeds
        the odometry calibration, which then corrects the estimate.
        """
        p = self.params
        nominal = heading.yaw_rad
        axis, sign = self._axis(heading)
        sweep = p.square_sweep_rad
        slow = self._slow_tachos()
        noted = slow and self.hw.edges_noted()
        began = self.hw.now()
        if noted:
            self.hw.watch_lines(p.line_threshold)
        # Each pass's readings, to place again at the end; none where the brick notes the
        # crossings (``seen``): each is placed on the path by the wheels' counts it came with
        # (:meth:`_pose_at`), not by a time between two reads of them.
        passes = (yield from self._firmware_sweep(nominal, sweep, noted, past_m)) if slow else \
            (yield from self._powered_sweep(nominal, sweep, axis, sign))
        seen = (yield from self._edges_noted_since(began)) if noted else []
        # While it swept, a reading newer than the tachos was placed by carrying the last
        # pose on; once tachos from after the last reading are in, every reading can be
        # placed between two of them.
        times = [r.t_s for taken in passes for r in taken] + [e.t_s for e in seen]
        last_t = max(times, default=-math.inf)
        yield from self._tachos_after(last_t)
        edges: list[Edge] = []
        step_rad = NOTED_STEP_RAD if noted else self._sweep_step_rad(self._light_pace.interval_s)
        for taken in passes:
            placed = [self.history.at(r.t_s) for r in taken]
            samples: list[Sample] = [(r.value, wrap_rad(then.yaw_rad - nominal),
                                      along(then, axis) * sign, (then.turned_rad, then.driven_m))
                                     for r, then in zip(taken, placed)]
            edges += crossings(samples, p.line_threshold, CROSSING_MAX_STEPS * step_rad)
        for then in self._noted_path(seen):
            edges.append((wrap_rad(then.yaw_rad - nominal), along(then, axis) * sign,
                          (then.turned_rad, then.driven_m)))
        # One edge's crossings either way agree within where a crossing can be placed: the
        # readings' step, or half the turn between two tachos, which places them. (The
        # brick's, placed by their counts, differ by the program's hysteresis, more at a
        # pass's speed: over Bluetooth 1-8 deg; the same bound is kept for them.)
        first_t = min(times, default=last_t)
        coarse_rad = max(step_rad, 0.5 * self.history.widest_turn_rad(first_t, last_t))
        fix = heading_error(edges, sweep, p.light_offset_m, p.square_max_fix_rad,
                            EDGE_AGREE_STEPS * coarse_rad, self._near_edge_m(heading) * sign)
        # A slow link's sweep (its tachos a round trip of SLOW_SWEEP_S or more apart), however
        # close its readings come: they come closer with batches overlapping, and its fixes,
        # trusted as the sim's, let the calibration drift (the Bluetooth walk's heading
        # 3.2-5.4 deg, 2.0 before). Counted as what they measure (SLOW_FIX_SD_RAD), the
        # robot squares less often than at 1.0 deg. Not one by the brick's crossings, each
        # placed by both wheels' counts at one instant: 0.34 deg sd in the Bluetooth walk
        # (bench/walk.py --edge-program), counted as the sim's.
        coarse = max(self._light_pace.interval_s, self.hw.tacho_interval_s()) >= SLOW_SWEEP_S
        fix_sd = SLOW_FIX_SD_RAD if coarse and not noted else FIX_SD_RAD
        learn = p.learn_odometry
        if fix is not None:
            take, taught = self._weigh_fix(fix[0], fix_sd)
            fix, learn = (fix if take else None), learn and taught
        if fix is not None:
            error, mid = fix
            if learn:
                self.calibration.fix(error, mid, fix_sd)
                self.calibration.apply(self.est)
            else:
                self.calibration.restart(mid)
            self._correct(yaw_rad=self.est.yaw_rad - error)
            self._fix_sd_rad = fix_sd
            if self.on_fix is not None:
                self.on_fix(self.est.yaw_rad)
            self.squares += 1
            self._straight_since_fix = 0
            self._turned_since_fix = False
        self._missed_fix = fix is None
        if slow:
            # The last pass ended at the nominal heading as it was believed: within REAIM_RAD
            # of it as now fixed, a firmware straight drives on as it is (a synced run steers).
            if not straight_next:
                yield from self._reaim(nominal)
        else:
            yield from self._turn_in_two_phases(nominal)
        return fix is not None

    def _noted_path(self, seen: list[LineEdge]) -> list[Pose]:
        """Where the robot was at each crossing of a sweep the brick noted, in order: carried
        from the pose at rest the sweep began from, crossing by crossing, by the wheels'
        counts the brick took at each (both at one instant). The kept poses came from tachos
        read a telegram apart (over Bluetooth ~30 ms), carried to one time only where both
        wheels turn steadily: while a pass sped up or slowed down, odometry saw an axle
        creep that was not there, up to 2.2 mm between one edge and the other where the
        world's axle moved 0.3, and the fix was 1.5 deg wrong. By the crossings' own counts,
        nine sweeps' fixes were 0.46 deg rms off the world's, 1.11 by the kept poses."""
        pose = self._sweep_from
        if pose is None:
            return [self._pose_at(e) for e in seen]
        path = []
        for edge in seen:
            pose = carried(pose, edge.left_deg, edge.right_deg, self.est.step_of)
            path.append(pose)
        return path

    def _pose_at(self, edge: LineEdge) -> Pose:
        """Where the robot was at a crossing the brick noted: by the wheels' tachos then."""
        return self.history.at_tachos(edge.left_deg, edge.right_deg, self.est.step_of) or \
            self.history.at(edge.t_s)

    def _edges_noted_since(self, t_s: float) -> Generator[None, None, list[LineEdge]]:
        """The crossings the brick noted since ``t_s``, once all it noted until now are in (at
        most FIRMWARE_SETTLE_S): its mailbox holds five, read one a batch."""
        until = self.hw.now()
        deadline = until + FIRMWARE_SETTLE_S
        while not self.hw.line_edges_in(until) and self.hw.now() < deadline:
            yield from self._period()
        return self.hw.line_edges_since(t_s)

    def _weigh_fix(self, error: float, fix_sd: float) -> tuple[bool, bool]:
        """Whether to take a fix that finds the estimate ``error`` off, and whether the odometry
        calibration learns from it, by how far the heading can have drifted since the last
        fix (that spread and the fix's own, ``fix_sd``, together). Within FIX_GATE_SIGMAS of
        them (FIX_GATE_MIN_RAD at least), both. Further, doubted: not taken, unless the fix
        doubted last agrees with it (within the same bound, none taken since): then taken
        but not learnt (a knock, not the track's or the wheels' error). Two sweeps that see
        the same error are right; one alone need not be (over Bluetooth, one sweep of
        some 500 logged set the heading 14 deg wrong, the passes that followed, aimed by it,
        missed the line's far side, and the robot ended a run a cell off). The first fix is
        taken whatever it says: the robot is as it was put down."""
        if self.squares == 0:
            return True, True
        spread = math.hypot(self.calibration.drift_sd_rad(), fix_sd)
        bound = max(FIX_GATE_MIN_RAD, FIX_GATE_SIGMAS * spread)
        doubted, self._doubted = self._doubted, None
        if abs(error) <= bound:
            return True, True
        if doubted is not None and abs(error - doubted) <= bound:
            return True, False
        self._doubted = error
        self.fixes_doubted += 1
        return False, False

    def _powered_sweep(self, nominal: float, sweep: float, axis: int, sign: float
                       ) -> Generator[None, None, list[list[Reading]]]:
        """A squaring's three passes by wheel power, each ended by its readings (the tachos
        timely enough); each pass's readings, in order."""
        p = self.params
        passes: list[list[Reading]] = []
        try:
            # Out one way until the sensor has left the line, back the other way over the
            # line and off its far side, each pass a few degrees past its last edge (at
            # most ``sweep``: a robot far off square needs more, one that stopped short of
            # the line finds nothing), and back to the nominal heading over the far edge
            # again; the wheels reverse without a stop in between.
            for target in (nominal + sweep, nominal - sweep, nominal):
                turn = 1 if wrap_rad(target - self.est.yaw_rad) > 0 else -1
                last: Sample | None = None
                passed: float | None = None  # this pass's last edge, off the line since
                asked = self.hw.now()
                self._light_pace.restart(0.5 * self.hw.tacho_interval_s())
                passes.append([])
                while (wrap_rad(target - self.est.yaw_rad) > 0) == (turn > 0):
                    reading, asked = self._next_light(asked, placed=True)
                    if reading is not None:
                        passes[-1].append(reading)
                        # Where the robot pointed, and its axle was, when the light was read.
                        then = self.history.at(reading.t_s)
                        now: Sample = (reading.value, wrap_rad(then.yaw_rad - nominal),
                                       along(then, axis) * sign, (then.turned_rad, then.driven_m))
                        if last is not None and (last[0] >= p.line_threshold) != \
                                (now[0] >= p.line_threshold):
                            # Only where this pass ends; the edges are placed after the sweep.
                            back = target == nominal  # the last pass ends back on the line
                            passed = crossing(last, now, p.line_threshold)[0] \
                                if (now[0] >= p.line_threshold) == back else None
                        last = now
                    # Where the robot is by now: it went on turning while the tachos aged
                    # (nothing on the simulator; over USB ~10 deg at a sweep's speed).
                    rel = wrap_rad(self.est.yaw_rad - nominal) + \
                        self.est.w_radps * 1.5 * self.hw.tacho_interval_s()
                    if passed is not None and (rel - passed) * turn > SWEEP_CLEAR_RAD and \
                            (rel * turn > 0 or target == nominal):
                        break  # well past this pass's last edge (off the line, or back on it)
                    power = self._sweep_power(self._light_pace.interval_s)
                    self._power(-turn * power, turn * power)
                    yield from self._period()
        finally:
            self._power(0, 0)
        return passes

    def _firmware_sweep(self, nominal: float, sweep: float, noted: bool = False,
                        past_m: float | None = None
                        ) -> Generator[None, None, list[list[Reading]]]:
        """A squaring's three passes by tacho-limited turns (a slow link), their readings as
        one pass: out to where the line's geometry puts its near edge, the sensor ``past_m``
        past it (None: where :meth:`_onto_line` leaves it), and FIRMWARE_SWEEP_MARGIN_RAD on
        (at most ``sweep``),
        as far the other way, and back to the nominal heading. The brick stops each where it
        is told; the next is sent to reach it as the last one ends (:meth:`_ends_within`;
        the first as the move back onto the line ends, :meth:`_onto_line`),
        and the last ends as the brick stops it: what follows waits for rest. Ended by their
        readings, which come a round trip late, the passes over Bluetooth ran 10-40 deg past
        their edges. ``noted``: the brick's program notes the crossings
        (:meth:`Hardware.line_edges_since`): no readings are taken, and the passes turn at
        NOTED_SWEEP_POWER, not at the pace readings need (over Bluetooth ~3 times as fast),
        NOTED_SWEEP_MARGIN_RAD past the edge: each turns back further past its stop; from
        where the brick stopped the wheels (``past_m`` known from its crossing's counts),
        STOPPED_SWEEP_MARGIN_RAD and SWEEP_MARGIN_SIGMAS of the heading's spread."""
        p = self.params
        taken: list[Reading] = []
        asked = [self.hw.now()]

        def read() -> None:
            reading, asked[0] = self._next_light(asked[0], placed=True)
            if reading is not None:
                taken.append(reading)

        def keep() -> None:  # the crossings read as they come: the mailbox keeps five
            self.hw.line_edges_since(asked[0])

        past_edge = (0.5 + ONTO_AHEAD_SHARE) * p.line_width_m if past_m is None else past_m
        edge = math.acos(max(-1.0, min(1.0, 1.0 - past_edge / p.light_offset_m)))
        # After a sweep that gave no fix (or one doubted), as far as a sweep goes: the heading
        # may be further off than the margin.
        margin = FIRMWARE_SWEEP_MARGIN_RAD if not noted else \
            NOTED_SWEEP_MARGIN_RAD if past_m is None else STOPPED_SWEEP_MARGIN_RAD + \
            SWEEP_MARGIN_SIGMAS * math.hypot(self.calibration.drift_sd_rad(), self._fix_sd_rad)
        reach = sweep if self._missed_fix else min(sweep, edge + margin)
        try:
            if not self.hw.wheels_moving():  # the move back onto the line may still end
                yield from self._at_rest()
            # At rest, the two tachos read together: what the brick's crossings are placed
            # from (:meth:`_noted_path`).
            t, at = self.est.t_s, self.est.tachos_deg
            self._sweep_from = None if not noted or t is None or at is None or \
                self.hw.wheels_moving() else self._pose_now(t, at)
            self._light_pace.restart(0.5 * self.hw.tacho_interval_s())
            begins = self.est.yaw_rad  # where the next pass begins
            for way in (1, -1, 0):
                target = nominal + way * reach
                wheel_deg = self._spin_wheel_deg(wrap_rad(target - begins))
                if abs(wheel_deg) >= 1.0:
                    power = NOTED_SWEEP_POWER if noted else \
                        self._sweep_power(self._light_pace.interval_s)
                    # The passes out are chained: the next is sent to reach the brick as this
                    # one ends, and begins where this one was to end. Over Bluetooth each
                    # stop, seen a round trip late, and the next pass's way out cost ~0.4 s.
                    # The last pass ends as the brick stops it: whatever follows waits for
                    # rest, and reads no light meanwhile (tachos twice as often).
                    yield from self._firmware_move(
                        -wheel_deg, wheel_deg, power, keep if noted else read, settle=False,
                        then=None if way == 0 else
                        lambda: self._turn_ends_within(target, way, FIRMWARE_SWEEP_CUT_RAD))
                begins = target if self.hw.wheels_moving() else self.est.yaw_rad
        finally:
            self._power(0, 0)
        return [taken]

    def _run_cells(self, to: Cell | None) -> list[Cell] | Outcome:
        """The cells an advance to ``to`` (None: the next cell) passes, in order; or why not."""
        first = self.heading.step(self.cell)
        if to is None:
            to = first
        dx, dy = to[0] - self.cell[0], to[1] - self.cell[1]
        count = abs(dx) + abs(dy)
        if count == 0 or (dx and dy) or (dx and dx * self.heading.dx <= 0) or \
                (dy and dy * self.heading.dy <= 0):
            return Outcome(ok=False, error=NavError.BAD_REQUEST,
                           detail=f"{to} is not straight ahead of {self.cell} facing "
                                  f"{self.heading.value}")
        cells = [first]
        while len(cells) < count:
            cells.append(self.heading.step(cells[-1]))
        outside = [c for c in cells if not in_bounds(c, self.rows, self.cols)]
        if outside:
            return Outcome(ok=False, error=NavError.BLOCKED,
                           detail=f"{outside[0]} is outside the arena")
        return cells

    def advance(self, to: Cell | None = None, square: bool | None = None,
                guard: bool = False, looks: dict[Cell, Heading] | None = None,
                look_settle_deg: float | None = None,
                look_window_s: float | None = None, final: bool = False) -> Step:
        """Drive along the heading into the next cell (or on to ``to``) and stop at its middle.

        A run over several cells crosses the lines between them at speed,
        each line fixing the position on the motion axis; the belief's cell
        follows as the robot goes. It squares on the first line when due.
        With ``guard`` the sonar looks ahead while the robot drives: a cone
        that appears in the next cell stops the move, the robot drives to the
        middle of the cell before it, and the outcome is ``blocked``.

        With ``looks`` (cells of the run, each with a direction to the side)
        the robot looks aside in each without turning (:meth:`_look_aside`,
        with ``look_settle_deg`` and ``look_window_s`` as :meth:`scan` takes
        them): a free cell aside ends the run there, a cone lets it drive on.
        The outcome's ``blocked`` and ``range_cm`` hold what the last look saw.

        ``final``: nothing follows the run (a goal's last move), and a squaring when due
        is due by the run's end alone (:meth:`_square_due`).
        """
        p = self.params
        cells = self._run_cells(to)
        if isinstance(cells, Outcome):
            return cells
        looks = looks or {}
        for cell, look in looks.items():
            if cell not in cells or look.dx * self.heading.dx + look.dy * self.heading.dy:
                return Outcome(ok=False, error=NavError.BAD_REQUEST,
                               detail=f"look_at {cell}: a cell of the run, with a direction "
                                      f"to the side")
        seen: tuple[Heading, bool, int] | None = None
        axis, sign = self._axis(self.heading)
        squared = False
        watched = 0  # the guard watches cells[watched]
        try:
            if guard:
                if abs(self.mount_rad) > p.mount_tol_rad:
                    yield from self.point_mount(0.0)
                    yield from self._wait(0.3)
                self._guard = AdvanceGuard(self.cell_center(cells[0])[axis], float(sign), axis,
                                           p.guard_sample_s, p.guard_margin_cm)
                self._guard.resume(self.hw.now())
            try:
                decided: bool | None = None  # squaring on the next line, decided at the last
                for i, target in enumerate(cells):
                    border = self.cell_center(self.cell)[axis] + sign * self.cell_m / 2.0
                    near_edge = self._near_edge_m(self.heading)
                    square_here = self._square_next(square, i, len(cells), final) \
                        if decided is None else decided
                    decided = None
                    # Where the firmware stops the motors (a slow link), the line to square on
                    # is crossed as a run crosses it, and the robot comes back onto it; where
                    # the brick notes the crossings, it stops the wheels on that line itself,
                    # or, on the run's last line, drives them on to the cell's middle.
                    back = square_here and self._slow_tachos()
                    run_on_m = self._run_on_m(target, near_edge) if i + 1 == len(cells) and \
                        not square_here and target not in looks else 0.0
                    stopped = yield from self._cross_line(
                        self.heading, p.line_search_cells * self.cell_m, near_edge,
                        precise=square_here and not back, back=back,
                        stop=(back or run_on_m > 0.0) and self.hw.edges_noted(),
                        run_on_m=run_on_m)
                    if square_here:
                        if not stopped:
                            self._power(0, 0)
                            yield from self._brake()
                        if self._guard is not None:
                            self._guard.paused = True  # sweeping: the sonar looks sideways
                        past = self._sensor_past_m(near_edge) if stopped else None
                        on_it = past is not None and \
                            STOPPED_MIN_SHARE * p.line_width_m <= past <= \
                            STOPPED_MAX_SHARE * p.line_width_m
                        if back and not on_it:
                            # Chained into the sweep's first pass, unless the brick notes the
                            # crossings: those the move back makes would count as the sweep's.
                            yield from self._onto_line(self.heading, border,
                                                       chain=not self.hw.edges_noted())
                            past = None  # where the move leaves it, about
                        straight_next = i + 1 == len(cells) or target in looks
                        squared = (yield from self._square_on_line(
                            self.heading, straight_next and back, past)) or squared
                        if self._guard is not None:
                            self._guard.resume(self.hw.now())
                    if not square_here:
                        self._straight_since_fix += 1
                    if target in looks and self._slow_tachos():
                        # The mount by firmware moves, a sonar reading a third of a second:
                        # a look aside would cost more than a turn to look. The run ends here,
                        # with nothing seen, and the navigator turns to look as it would.
                        # (Looked standing at the middle with the mount, the body still, it
                        # cost more: each pointing of the mount ~1 s over Bluetooth, and the
                        # mission on the seed's map took 67 s, not 52.)
                        yield from self._to_middle(target, self.heading)
                        self.cell = target
                        return Outcome(squared=squared)
                    if target in looks:
                        last = i + 1 == len(cells)
                        look = looks[target]
                        if not last:
                            # Decided as on a run that does not stop here: by the line just
                            # crossed, not by the middle of the cell after it.
                            decided = self._square_next(square, i + 1, len(cells), final)
                        low = yield from self._look_aside(target, look, look_settle_deg,
                                                          look_window_s, stop=last)
                        seen = (look, low < p.cone_distance_cm, low)
                        if not seen[1] or last:
                            self.cell = target
                            return Outcome(squared=squared, **self._seen_aside(seen))
                    if i + 1 < len(cells):
                        # The sensor is on the line; the axle crosses it a little later.
                        # Ahead now is the cell after this one.
                        self.cell = target
                        if self._guard is not None:
                            watched = i + 1
                            self._guard.centre_m = self.cell_center(cells[watched])[axis]
                            self._guard.hits = 0
                middle = self.cell_center(cells[-1])[axis]
                if run_on_m and stopped and \
                        abs(middle - (self.est.x_m, self.est.y_m)[axis]) <= RUN_ON_TOL_M:
                    yield from self._reaim(self.heading.yaw_rad)
                else:
                    yield from self._to_middle(cells[-1], self.heading)
            except MotionError as exc:
                if exc.code is not NavError.BLOCKED:
                    raise
                self._guard = None
                yield from self._brake()
                self.cell = cells[watched - 1] if watched > 0 else self.cell
                yield from self._to_middle(self.cell, self.heading)
                return Outcome(ok=False, error=NavError.BLOCKED, detail=exc.detail,
                               **self._seen_aside(seen))
        finally:
            self._guard = None
            self._power(0, 0)
        self.cell = cells[-1]
        return Outcome(squared=squared, **self._seen_aside(seen))

    @staticmethod
    def _seen_aside(seen: tuple[Heading, bool, int] | None) -> dict:
        """An outcome's ``blocked`` and ``range_cm`` for the last look aside (if any)."""
        if seen is None:
            return {}
        return {"blocked": {seen[0]: seen[1]}, "range_cm": {seen[0]: seen[2]}}

    def _look_aside(self, cell: Cell, look: Heading, settle_deg: float | None,
                    window_s: float | None, stop: bool) -> Generator[None, None, int]:
        """In ``cell`` (its line just crossed), a look along ``look``: the minimum range [cm].

        The mount turns aside while the robot drives on towards the middle,
        and the sonar's readings count once its head has rung down and while
        the robot is near enough the middle to see the side cell (the beam's
        15 degrees): a cone there lets the robot drive on at once, without
        stopping (unless it is to ``stop`` there anyway); enough readings and
        none a cone stop it at the middle. With too few readings on the way,
        it stops at the middle and looks standing. The mount (its own loop:
        not on a slow link, see :meth:`advance`) turns back ahead as the robot
        goes on (the guard reads again once it is)."""
        p = self.params
        if self._guard is not None:
            self._guard.paused = True  # the sonar looks aside
        low: int | None = None
        self.mount_target_rad = self._mount_angle_to(look)
        self.mount_active = True  # it turns while the robot drives
        try:
            low = yield from self._pass_aside(cell, settle_deg)
        except ConeAside as seen:
            low = int(seen.args[0])
        finally:
            self._aside = None
        if low is None:
            yield from self._to_middle(cell, self.heading)
            self._power(0, 0)
            yield from self._brake()
            low = yield from self._look(look, p.scan_settle_s,
                                        p.scan_window_s if window_s is None else window_s,
                                        settle_deg)
        # The mount back ahead as the robot turns (free aside) or drives on (a cone).
        self.mount_target_rad = 0.0
        if low >= p.cone_distance_cm or stop:
            yield from self._to_middle(cell, self.heading)
            self._power(0, 0)
            yield from self._brake()
            return low
        if self._guard is not None:
            self._guard.resume(self.hw.now())  # it reads once the mount is back
        return low

    def _pass_aside(self, cell: Cell,
                    settle_deg: float | None) -> Generator[None, None, int | None]:
        """Drive through ``cell``'s middle while the sonar, aside, reads (see
        :meth:`_look_aside`): the lowest of enough readings and none a cone (the robot then
        stops), or None if it passed the middle without them. A cone raises ConeAside."""
        p = self.params
        axis, sign = self._axis(self.heading)
        centre = self.cell_center(cell)[axis]
        reach = ASIDE_REACH_CELLS * self.cell_m
        # A cone in the side cell shows at about a cell less its radius; one in the cell
        # diagonally before or after, from within ``reach`` of the middle, further than a
        # cell: a moving look counts only the first.
        cone_cm = min(p.cone_distance_cm, int(100.0 * self.cell_m))
        self._aside = AsideWatch(centre, axis, reach_m=reach, cone_cm=cone_cm,
                                 settle_rad=math.radians(ASIDE_SETTLE_DEG if settle_deg is None
                                                         else settle_deg))
        yaw = self.heading.yaw_rad
        last_t: float | None = None
        interval = max(p.scan_sample_s, p.control_period_s)  # between sonar readings, measured
        while True:
            left = (centre - (self.est.x_m, self.est.y_m)[axis]) * sign
            readings = self._aside.readings
            if len(readings) >= p.scan_min_readings:
                return min(readings)
            if left < -reach:
                return None
            if self._aside.asked_s != last_t and self._aside.asked_s > -math.inf:
                if last_t is not None:
                    interval = max(interval, 0.5 * interval + 0.5 * (self._aside.asked_s - last_t))
                last_t = self._aside.asked_s
            # Slow enough through the middle for the readings it needs before the middle, and
            # to stop soon after; not into it while the mount is still far from aside, or,
            # where tachos lag (a link: the mount's loop is slow to settle), not yet there,
            # so the readings it gets there count.
            v = min(ASIDE_MAX_MPS, reach / (p.scan_min_readings * interval + self._stopping_s()))
            power = int(max(MIN_POWER, min(p.drive_power, 100.0 * v / self._top_mps)))
            behind = p.mount_tol_rad if self._lagging_tachos() else ASIDE_MOUNT_BEHIND_RAD
            if left < reach + ASIDE_WAIT_M and \
                    abs(self.mount_target_rad - self.mount_rad) > behind:
                power = 0
            elif left >= reach + 0.05:
                power = p.drive_power
            self._drive_along(yaw, 1, power)
            yield from self._period()

    def _square_next(self, square: bool | None, i: int, count: int, final: bool = False) -> bool:
        """Square on the ``i``-th line of a run over ``count`` cells (``final``: the last run
        of a goal)?"""
        if square is False:
            return False
        # The next line, or the last cell's middle: how far until another chance (a final
        # run's: until its end).
        end = self.cell_m / 2 + self.params.light_offset_m
        ahead = end + (count - 1 - i) * self.cell_m if final else \
            self.cell_m if i + 1 < count else end
        return (square is True and i == 0) or self._square_due(ahead, final)

    def _square_due(self, ahead_m: float, final: bool = False) -> bool:
        """Square on this line? When the heading may have drifted too far
        by the next line or the run's end, ``ahead_m`` on (the calibration's spread of the
        track and wheel errors, over what was turned and driven since the last fix), or
        the last sweep found no fix. On a ``final`` run (nothing follows it) the heading
        needs to hold only to the run's end, ``ahead_m`` on: due where its spread would put
        the robot more than FINAL_ACROSS_M off there (over Bluetooth a squaring took ~4 s
        of a goal's last move, for a heading no move used)."""
        p = self.params
        if not p.square_on_lines:
            return False
        if not p.learn_odometry:
            return self._turned_since_fix or self._missed_fix or \
                self._straight_since_fix + 1 >= p.square_after_straight
        drift = self.calibration.drift_sd_rad(ahead_m)
        if final:
            return self._missed_fix or drift * ahead_m > FINAL_ACROSS_M
        return self._missed_fix or drift > p.square_drift_sd_rad

    def hold(self, duration_s: float) -> Step:
        """Stand still for ``duration_s`` of robot time."""
        self._power(0, 0)
        yield from self._wait(duration_s)
        return Outcome()

    def back_to_cell(self) -> Step:
        """Back to the middle of the believed cell along the heading (after a cut-short advance)."""
        try:
            yield from self._to_middle(self.cell, self.heading)
        finally:
            self._power(0, 0)
        return Outcome()

    def relocalise(self) -> Step:
        """After teleop: the cell odometry puts the robot in and the heading nearest its yaw,
        then the seed's re-centring there (to the lines and back, squared on them)."""
        c = self.cell_m
        x, y = self.est.x_m, self.est.y_m
        self.cell = (min(max(int(x // c), 0), self.cols - 1), min(max(int(y // c), 0), self.rows - 1))
        self.heading = Heading.nearest(self.est.yaw_rad)
        outcome = yield from self.center()
        return outcome

    # --- center --------------------------------------------------------------------------------

    def center(self) -> Step:
        """Re-centre in the cell: to the line and back facing N, then facing E."""
        start = self.heading
        p = self.params
        try:
            for heading in (Heading.N, Heading.E):
                yield from self.rotate(heading)
                yield from self._drive_to_line(heading, self.cell_m, self._near_edge_m(heading))
                if p.square_on_lines:
                    yield from self._square_on_line(heading, straight_next=True)
                yield from self._to_middle(self.cell, heading)
            yield from self.rotate(start)
        finally:
            self._power(0, 0)
        return Outcome()

    # --- scan ----------------------------------------------------------------------------------

    def point_mount(self, relative_rad: float) -> Generator[None, None, None]:
        """Turn the sonar mount to ``relative_rad`` (robot frame) and wait for its motor."""
        p = self.params
        self.mount_target_rad = wrap_rad(relative_rad) if abs(relative_rad) > math.pi else \
            relative_rad
        if self.hw.tacho_interval_s() > SYNC_TACHOS_S:
            yield from self._firmware_mount()
            return
        self.mount_active = True
        end = self.hw.now() + p.mount_timeout_s
        while abs(self.mount_target_rad - self.mount_rad) > p.mount_tol_rad:
            if self.hw.now() > end:
                raise MotionError(NavError.FAULT, "the sonar mount did not reach its target")
            yield from self._period()

    def _firmware_mount(self) -> Generator[None, None, None]:
        """The mount to its target by tacho-limited moves the brick stops itself: a position
        loop on tachos a third of a second old swings past it and back (Bluetooth)."""
        p = self.params
        self.mount_active = False
        end = self.hw.now() + p.mount_timeout_s * 2
        for attempt in range(3):
            err = math.degrees(self.mount_target_rad - self.mount_rad)
            if abs(err) <= math.degrees(p.mount_tol_rad):
                return
            # Less what a move at its power overshoots, as learnt from first moves (over
            # Bluetooth ~6 deg at MOUNT_FIRMWARE_POWER: each pointing took a gentle second
            # move, ~0.8 s).
            power = MOUNT_FIRMWARE_POWER if attempt == 0 else FIRMWARE_FINE_POWER
            over = min(self._mount_overshoot_deg.get(power, 0.0), 0.5 * abs(err))
            asked = math.copysign(abs(err) - over, err)
            start = self.mount_rad
            self.hw.move_mount(asked, power)
            while self.hw.mount_moving() and self.hw.now() < end:
                yield from self._period()
            stopped = self.hw.now()  # where it came to rest: from tachos read after
            while self.hw.tacho_time_s() <= stopped + MOUNT_REST_S and self.hw.now() < end:
                yield from self._period()
            seen = (math.degrees(self.mount_rad - start) - asked) * math.copysign(1.0, asked)
            if attempt == 0 and abs(err) >= MOUNT_LEARN_DEG:
                self._learn_overshoot(power, seen, self._mount_overshoot_deg)
        if abs(self.mount_target_rad - self.mount_rad) > p.mount_tol_rad:
            raise MotionError(NavError.FAULT, "the sonar mount did not reach its target")

    def _rung_down(self, tol_rad: float) -> Generator[None, None, None]:
        """Wait until the head rings within ``tol_rad``, by the model fed with tachos read
        since now (a mount or body still coming to rest after them is a kick still to come)."""
        since = self.hw.now() + RATE_WINDOW_S
        end = since + self.params.mount_timeout_s
        while self.hw.tacho_time_s() < since or self.ring.amplitude_rad(self.hw.now()) > tol_rad:
            if self.hw.now() > end:
                return  # it will not settle by the model: sample anyway, as the seed would
            yield from self._period()

    def scan(self, directions: Iterable[Heading] = SEED_SCAN_ORDER,
             settle_s: float | None = None, window_s: float | None = None,
             settle_deg: float | None = None) -> Step:
        """Look at each absolute direction; per direction: cone or not, and the minimum range.

        Before sampling each direction it waits ``settle_s`` (the seed's 2 s by
        default), or with ``settle_deg`` until the head rings within that."""
        p = self.params
        settle = p.scan_settle_s if settle_s is None else settle_s
        window = p.scan_window_s if window_s is None else window_s
        blocked: dict[Heading, bool] = {}
        ranges: dict[Heading, int] = {}
        self.settled_s = {}
        for d in directions:
            low = yield from self._look(d, settle, window, settle_deg)
            blocked[d] = low < p.cone_distance_cm
            ranges[d] = low
        return Outcome(blocked=blocked, range_cm=ranges)

    def _mount_angle_to(self, d: Heading) -> float:
        """The mount's angle (robot frame) that points the sonar along ``d``."""
        rel = wrap_rad(d.yaw_rad - self.est.yaw_rad)
        return -math.pi if rel >= math.pi - 1e-6 else rel

    def _look(self, d: Heading, settle_s: float, window_s: float,
              settle_deg: float | None) -> Generator[None, None, int]:
        """Point the sonar along ``d``, let it settle (``settle_s``, or until the head rings
        within ``settle_deg``), and sample for ``window_s``: the minimum range [cm]."""
        p = self.params
        yield from self.point_mount(self._mount_angle_to(d))
        pointed = self.hw.now()
        if settle_deg is None:
            yield from self._wait(settle_s)
        else:
            yield from self._rung_down(math.radians(settle_deg))
        self.settled_s[d] = self.hw.now() - pointed
        low = 255
        end = self.hw.now() + window_s - 1e-9
        readings = 0
        since = self.hw.now()
        while True:
            # Readings asked for after the mount settled (a slow link takes a while), each
            # after the last one's ask: one already on its way when that came counts.
            reading = yield from self._fresh(self.hw.sonar_since, since)
            since = reading.asked_s + 1e-9
            low = min(low, reading.value)
            readings += 1
            if self.hw.now() >= end and readings >= p.scan_min_readings:
                break
            # Asked for scan_sample_s apart: where the link took that long to bring this
            # one, the next is asked for at once (over USB a reading is three round trips).
            yield from self._wait(p.scan_sample_s - (self.hw.now() - reading.asked_s))
        return low
