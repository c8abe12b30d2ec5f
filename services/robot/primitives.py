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
- ``advance()``: drive to the white line, then on to the middle of the next
  cell (the seed's robotGo). The line fixes the position along the motion
  axis, so odometry errors do not pile up. With ``square_on_lines`` the robot
  also sweeps the light sensor across the line both ways: the middle of the
  white stretch is the line's normal, which fixes the heading, the one thing
  a single light sensor crossing a line head-on cannot see. It squares after
  a turn (where heading errors come from) or every few straight advances.
- ``center()``: face N, drive to the line, back to the middle; the same
  facing E; restore the heading (the seed's 2.3.4).
- ``scan(directions)``: turn the sonar to each absolute direction, wait for
  the mount to settle (seed: 2 s), sample for a window (seed: 1 s), keep the
  minimum: below ``cone_distance_cm`` a cone stands in the adjacent cell
  (the seed's findCones, S, E, N, W by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Generator, Iterable

from common.cells import SEED_SCAN_ORDER, Cell, Heading, in_bounds
from common.messages import NavError
from services.robot.guard import AdvanceGuard
from services.robot.hardware import Hardware, Reading
from services.robot.line_squaring import Edge, Sample, crossing, heading_error
from services.robot.motion_params import MotionParams
from services.robot.odometry import Odometry, OdometryCalibration, wrap_rad
from services.robot.pose_history import Pose, PoseHistory, along

Step = Generator[None, None, "Outcome"]

MOTOR_TOP_RADPS = 17.8     # an NXT motor's unloaded top speed, ~170 rpm [rad/s]
LINE_STEP_SHARE = 0.6      # near a line, the sensor moves this share of its width per reading
SWEEP_STEP_RAD = math.radians(3)  # a squaring sweep turns this much per light reading, at most
MIN_POWER = 4              # below this an NXT motor barely turns
FIRMWARE_PACE_S = 0.06     # tachos slower than this: the firmware stops the motors (tacho limits)
FIRMWARE_FINE_POWER = 8    # a firmware turn's gentle move: it coasts ~3 wheel degrees past
FIRMWARE_SETTLE_S = 1.0    # the longest wait for the wheels to come to rest after a move
MAX_OVERSHOOT_DEG = 40.0   # a braked NXT motor at full power stops within this past its limit


class Pace:
    """How often fresh readings come: a smoothed interval between them [s]."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: float | None = None

    def restart(self) -> None:
        """A new search begins: the pause since the last one is not the link's pace."""
        self._last = None

    def came(self, reading: Reading) -> None:
        self.at(reading.asked_s)

    def at(self, t_s: float) -> None:
        """Something new came at ``t_s``."""
        if self._last is not None and t_s > self._last:
            self.interval_s = 0.8 * self.interval_s + 0.2 * (t_s - self._last)
            self._last = t_s
        elif self._last is None:
            self._last = t_s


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
        self.calibration = OdometryCalibration(p.axle_track_m)
        self._missed_fix = False
        self._straight_since_fix = 0   # advances since the last heading fix
        self._turned_since_fix = True  # a turn since the last fix (the start counts as one)
        self._guard: AdvanceGuard | None = None  # set while a guarded advance drives
        self._guard_asked = -math.inf  # the guard's last sonar reading was asked for then
        self.history = PoseHistory()  # where the estimate was, for readings taken a while ago
        self._light_pace = Pace(p.control_period_s)  # how often fresh light readings come
        self._overshoot_deg: dict[int, float] = {}   # a firmware move's overshoot, by power
        self.sense()

    # --- geometry and sensing ----------------------------------------------------------

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        return ((cell[0] + 0.5) * self.cell_m, (cell[1] + 0.5) * self.cell_m)

    @property
    def mount_rad(self) -> float:
        return math.radians(self.hw.mount_tacho_deg())

    def sense(self) -> None:
        """After each control period: odometry from the tachos, the mount's loop, faults."""
        t = self.hw.tacho_time_s()
        left, right = self.hw.wheel_tachos_deg()
        self.odom.update(t, left, right)
        self.est.update(t, left, right)
        self.calibration.moved(self.est.last_turn_rad, self.est.last_step_m)
        turned, driven = self.calibration.since_fix()
        self.history.add(Pose(t, self.est.x_m, self.est.y_m, self.est.yaw_rad, turned, driven))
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
            self.hw.set_wheel_power(0, 0)
            raise MotionError(NavError.FAULT, fault)
        guard = self._guard
        if guard is not None and guard.due(self.hw.now()):
            # Guarded advance: stop if the sonar, looking ahead, sees a cone in the next cell.
            reading = self.hw.sonar_since(max(self._guard_asked, guard.watching_since_s) + 1e-9)
            if reading is not None:
                self._guard_asked = reading.asked_s
                where = along(self.history.at(reading.t_s), guard.axis)
                if guard.blocked(self.hw.now(), where, reading.value):
                    self.hw.set_wheel_power(0, 0)
                    raise MotionError(NavError.BLOCKED, "a cone stands in the next cell")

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

    def _brake(self) -> Generator[None, None, None]:
        self.hw.set_wheel_power(0, 0)
        yield from self._wait(self.params.coast_s * 3)

    # --- rotate --------------------------------------------------------------------------

    def rotate(self, heading: Heading) -> Step:
        """Turn in place to the absolute ``heading``, the short way round."""
        p = self.params
        target = heading.yaw_rad
        try:
            if self._slow_tachos():  # the firmware turns; it does its own fine move
                yield from self._firmware_turn(target, p.rotate_coarse_power,
                                               p.rotate_final_tol_rad)
            else:
                yield from self._turn_to(target, p.rotate_coarse_power, p.rotate_coarse_tol_rad)
            for _ in range(0 if self._slow_tachos() else 8):
                if abs(wrap_rad(target - self.est.yaw_rad)) <= p.rotate_final_tol_rad:
                    break
                yield from self._turn_to(target, p.rotate_fine_power, p.rotate_final_tol_rad)
        finally:
            self.hw.set_wheel_power(0, 0)
        if heading is not self.heading:
            self._turned_since_fix = True
        self.heading = heading
        return Outcome()

    def _turn_to(self, target: float, power: int, tol: float) -> Generator[None, None, None]:
        err = wrap_rad(target - self.est.yaw_rad)
        if abs(err) <= tol:
            return
        if self._slow_tachos():
            yield from self._firmware_turn(target, power, tol)
            return
        sign = 1 if err > 0 else -1
        while True:
            err = wrap_rad(target - self.est.yaw_rad)
            coast = abs(self.est.w_radps) * self.params.coast_s
            if abs(err) - coast <= tol or (err > 0) != (sign > 0):
                break
            self.hw.set_wheel_power(-sign * power, sign * power)
            yield from self._period()
        yield from self._brake()

    # --- straight ----------------------------------------------------------------------------

    def _drive_along(self, yaw: float, direction: int, power: int) -> None:
        """Wheel powers for driving along ``yaw`` (direction +1 forward, -1 back)."""
        corr = self.params.heading_gain * wrap_rad(yaw - self.est.yaw_rad)
        corr = max(-power * 0.6, min(power * 0.6, corr))
        self.hw.set_wheel_power(int(round(direction * power - corr)),
                                int(round(direction * power + corr)))

    def go_straight(self, length_m: float) -> Step:
        """Drive ``length_m`` along the current heading by odometry (negative: back)."""
        try:
            yield from self._straight(length_m)
        finally:
            self.hw.set_wheel_power(0, 0)
        return Outcome()

    def _straight(self, length_m: float) -> Generator[None, None, None]:
        p = self.params
        if self._slow_tachos():
            yield from self._firmware_straight(length_m)
            return
        yaw = self.heading.yaw_rad
        ux, uy = math.cos(yaw), math.sin(yaw)
        x0, y0 = self.est.x_m, self.est.y_m
        direction = 1 if length_m >= 0 else -1
        goal = abs(length_m)
        while True:
            done = ((self.est.x_m - x0) * ux + (self.est.y_m - y0) * uy) * direction
            left = goal - done
            coast = abs(self.est.v_mps) * p.coast_s
            if left - coast <= p.straight_tol_m:
                break
            power = p.drive_power if left > 0.06 else max(p.approach_power * 0.6,
                                                         p.drive_power * left / 0.06)
            self._drive_along(yaw, direction, int(power))
            yield from self._period()
        yield from self._brake()

    # --- firmware moves, where the tachos come too slowly to steer by ----------------------------

    def _slow_tachos(self) -> bool:
        """The tachos come too slowly to stop a motor on time: let the brick's firmware do it."""
        return self.hw.tacho_interval_s() > FIRMWARE_PACE_S

    def _firmware_move(self, left_deg: float, right_deg: float,
                       power: int) -> Generator[None, None, float]:
        """One tacho-limited move, less the overshoot learned at ``power``; the wheel degrees done."""
        size = 0.5 * (abs(left_deg) + abs(right_deg))
        over = min(self._overshoot_deg.get(power, 0.0), 0.5 * size)
        scale = (size - over) / size if size > 0 else 0.0
        asked = self.hw.now()  # count from tachos read from now on: the wheels stand still
        while self.hw.tacho_time_s() <= asked:
            yield from self._period()
        before = self.hw.wheel_tachos_deg()
        self.hw.move_wheels(left_deg * scale, right_deg * scale, power)
        while self.hw.wheels_moving():
            yield from self._period()
        # The wheels coast to a stop after the firmware's: wait for it, and for tachos read after.
        stopped = self.hw.now()
        while self.hw.tacho_time_s() <= stopped or abs(self.est.v_mps) > 0.005 or \
                abs(self.est.w_radps) > 0.02:
            yield from self._period()
            if self.hw.now() - stopped > FIRMWARE_SETTLE_S:
                break
        after = self.hw.wheel_tachos_deg()
        done = 0.5 * (abs(after[0] - before[0]) + abs(after[1] - before[1]))
        seen = done - size * scale
        if size * scale >= 5.0 and 0.0 <= seen <= MAX_OVERSHOOT_DEG:
            # Learnt from moves long enough to reach their speed; a wheel that was still
            # moving when asked (or was stopped by something) teaches nothing.
            self._overshoot_deg[power] = 0.5 * self._overshoot_deg.get(power, seen) + 0.5 * seen
        return done

    def _firmware_turn(self, target: float, power: int, tol: float) -> Generator[None, None, None]:
        """Turn by a tacho-limited move, and one gentle move for what it left.

        The brick cannot turn finer than what its wheels coast past a stop, so
        what remains after the gentle move stays: the next line's squaring
        fixes the heading.
        """
        p = self.params
        for attempt in range(2):
            err = wrap_rad(target - self.est.yaw_rad)
            if abs(err) <= tol:
                return
            wheel_deg = math.degrees(err * self.est.axle_track_m / 2.0 / p.wheel_radius_m)
            if abs(wheel_deg) < 1.0:
                return  # less than the tachos count
            use = power if attempt == 0 and abs(err) > p.rotate_coarse_tol_rad else FIRMWARE_FINE_POWER
            yield from self._firmware_move(-wheel_deg, wheel_deg, use)

    def _firmware_straight(self, length_m: float) -> Generator[None, None, None]:
        """Drive ``length_m`` (negative: back) by one tacho-limited move of both wheels."""
        p = self.params
        wheel_deg = math.degrees(length_m / p.wheel_radius_m)
        if abs(wheel_deg) >= 1.0:
            power = p.drive_power if abs(length_m) > 0.06 else p.approach_power
            yield from self._firmware_move(wheel_deg, wheel_deg, power)

    # --- advance -------------------------------------------------------------------------------

    def _to_middle(self, cell: Cell, heading: Heading) -> Generator[None, None, None]:
        """Drive along ``heading`` (forward or back) to the middle of ``cell`` on that axis."""
        axis, sign = self._axis(heading)
        target = self.cell_center(cell)[axis]
        yield from self._straight((target - (self.est.x_m, self.est.y_m)[axis]) * sign)

    def _axis(self, heading: Heading) -> tuple[int, float]:
        """0 for x, 1 for y; and the sign of motion along it."""
        return (0, float(heading.dx)) if heading.dx else (1, float(heading.dy))

    def _drive_to_line(self, heading: Heading, max_m: float,
                       expected_along_m: float) -> Generator[None, None, None]:
        """Drive along ``heading`` until the light sensor sees white; fix the position."""
        p = self.params
        axis, sign = self._axis(heading)
        yaw = heading.yaw_rad
        start = (self.est.x_m, self.est.y_m)[axis]
        asked = self.hw.now()  # readings from now on: not the white of a line behind
        self._light_pace.restart()
        while True:
            pos = (self.est.x_m, self.est.y_m)[axis]
            if (pos - start) * sign > max_m:
                raise MotionError(NavError.NO_LINE, f"no white line within {max_m:.2f} m")
            reading = self.hw.light_since(asked)
            if reading is not None:
                self._light_pace.came(reading)
                asked = reading.asked_s + 1e-9
                if reading.value >= p.line_threshold:
                    break
            sensor = pos + sign * p.light_offset_m
            # Near the line slow enough that a reading comes every part of its width.
            interval = self._light_pace.interval_s
            window = max(p.approach_window_m, 2.0 * p.drive_power / 100.0 * self._top_mps * interval)
            near = abs(expected_along_m - sensor) < window
            if self._guard is not None and near != self._guard.paused:
                # Near the line the light has the link to itself: a sonar reading is three
                # telegrams. A cone in the next cell shows long before its line.
                if near:
                    self._guard.paused = True
                else:
                    self._guard.resume(self.hw.now())
            self._drive_along(yaw, 1, self._approach_power(interval) if near else p.drive_power)
            yield from self._period()
        self.hw.set_wheel_power(0, 0)
        if self._guard is not None and self._guard.paused:
            self._guard.resume(self.hw.now())
        # When that reading was taken the sensor was at the line's near edge, the
        # axle light_offset behind it; the robot has gone on since.
        border = expected_along_m + sign * p.line_width_m / 2.0  # the line's centre
        axle = border - sign * (p.line_width_m / 2.0 + p.light_offset_m)
        axle += along(self.history.at(self.hw.tacho_time_s()), axis) - \
            along(self.history.at(reading.t_s), axis)
        if axis == 0:
            self._correct(x_m=axle)
        else:
            self._correct(y_m=axle)
        yield from self._brake()

    @property
    def _top_mps(self) -> float:
        """A wheel's speed at full power [m/s] (an NXT motor: ~170 rpm unloaded)."""
        return MOTOR_TOP_RADPS * self.params.wheel_radius_m

    def _approach_power(self, interval_s: float) -> int:
        """Power near a line: the sensor moves at most a share of the line's width per reading."""
        p = self.params
        v = LINE_STEP_SHARE * p.line_width_m / max(interval_s, p.control_period_s)
        return int(max(MIN_POWER, min(p.approach_power, 100.0 * v / self._top_mps)))

    def _sweep_power(self, interval_s: float) -> int:
        """Power for a squaring sweep: a light reading every SWEEP_STEP_RAD of heading, at most."""
        p = self.params
        w = SWEEP_STEP_RAD / max(interval_s, p.control_period_s)  # [rad/s]
        wheel_mps = w * self.est.axle_track_m / 2.0
        return int(max(MIN_POWER, min(p.square_power, 100.0 * wheel_mps / self._top_mps)))

    def _square_on_line(self, heading: Heading) -> Generator[None, None, bool]:
        """Sweep the sensor across the line both ways; fix the heading from the two edges.

        The geometry is in ``services.robot.line_squaring``; a fix also feeds
        the odometry calibration, which then corrects the estimate.
        """
        p = self.params
        nominal = heading.yaw_rad
        axis, sign = self._axis(heading)
        sweep = p.square_sweep_rad * (1.6 if self._missed_fix else 1.0)
        edges: list[Edge] = []
        try:
            for target in (nominal + sweep, nominal - sweep):
                turn = 1 if wrap_rad(target - self.est.yaw_rad) > 0 else -1
                last: Sample | None = None
                asked = self.hw.now()
                self._light_pace.restart()
                while (wrap_rad(target - self.est.yaw_rad) > 0) == (turn > 0):
                    reading = self.hw.light_since(asked)
                    if reading is not None:
                        self._light_pace.came(reading)
                        # Where the robot pointed, and its axle was, when the light was read.
                        asked = reading.asked_s + 1e-9
                        then = self.history.at(reading.t_s)
                        now: Sample = (reading.value, wrap_rad(then.yaw_rad - nominal),
                                       along(then, axis) * sign, (then.turned_rad, then.driven_m))
                        if last is not None and (last[0] >= p.line_threshold) != \
                                (now[0] >= p.line_threshold):
                            edges.append(crossing(last, now, p.line_threshold))
                        last = now
                    power = self._sweep_power(self._light_pace.interval_s)
                    self.hw.set_wheel_power(-turn * power, turn * power)
                    yield from self._period()
                yield from self._brake()
        finally:
            self.hw.set_wheel_power(0, 0)
        fix = heading_error(edges, sweep, p.light_offset_m, p.square_max_fix_rad)
        if fix is not None:
            error, mid = fix
            if p.learn_odometry:
                self.calibration.fix(error, mid)
                self.calibration.apply(self.est)
            else:
                self.calibration.restart(mid)
            self._correct(yaw_rad=self.est.yaw_rad - error)
            self.squares += 1
            self._straight_since_fix = 0
            self._turned_since_fix = False
        self._missed_fix = fix is None
        yield from self._turn_to(nominal, p.rotate_fine_power, p.rotate_final_tol_rad)
        return fix is not None

    def advance(self, square: bool | None = None, guard: bool = False) -> Step:
        """Drive into the next cell along the heading and stop at its middle.

        With ``guard`` the sonar looks ahead while the robot drives: a cone
        that appears in the next cell stops the move, the robot backs to the
        middle of its cell, and the outcome is ``blocked``.
        """
        p = self.params
        target = self.heading.step(self.cell)
        if not in_bounds(target, self.rows, self.cols):
            return Outcome(ok=False, error=NavError.BLOCKED, detail=f"{target} is outside the arena")
        axis, sign = self._axis(self.heading)
        here = self.cell_center(self.cell)[axis]
        border = here + sign * self.cell_m / 2.0
        near_edge = border - sign * p.line_width_m / 2.0
        centre = self.cell_center(target)[axis]
        squared = False
        try:
            if guard:
                if abs(self.mount_rad) > p.mount_tol_rad:
                    yield from self.point_mount(0.0)
                    yield from self._wait(0.3)
                self._guard = AdvanceGuard(centre, float(sign), axis, p.guard_sample_s,
                                           p.guard_margin_cm)
                self._guard.resume(self.hw.now())
            try:
                yield from self._drive_to_line(self.heading, p.line_search_cells * self.cell_m,
                                               near_edge)
                if square is None:
                    # Every time until the odometry calibration has settled.
                    square = p.square_on_lines and (
                        self._turned_since_fix or self._missed_fix
                        or self.calibration.fixes < 6
                        or self._straight_since_fix + 1 >= p.square_after_straight)
                if square:
                    if self._guard is not None:
                        self._guard.paused = True  # sweeping: the sonar looks sideways
                    squared = yield from self._square_on_line(self.heading)
                    if self._guard is not None:
                        self._guard.resume(self.hw.now())
                yield from self._to_middle(target, self.heading)
            except MotionError as exc:
                if exc.code is not NavError.BLOCKED:
                    raise
                self._guard = None
                yield from self._brake()
                yield from self._to_middle(self.cell, self.heading)
                return Outcome(ok=False, error=NavError.BLOCKED, detail=exc.detail)
        finally:
            self._guard = None
            self.hw.set_wheel_power(0, 0)
        self.cell = target
        if not squared:
            self._straight_since_fix += 1
        return Outcome(squared=squared)

    def back_to_cell(self) -> Step:
        """Back to the middle of the believed cell along the heading (after a cut-short advance)."""
        try:
            yield from self._to_middle(self.cell, self.heading)
        finally:
            self.hw.set_wheel_power(0, 0)
        return Outcome()

    # --- center --------------------------------------------------------------------------------

    def center(self) -> Step:
        """Re-centre in the cell: to the line and back facing N, then facing E."""
        start = self.heading
        p = self.params
        try:
            for heading in (Heading.N, Heading.E):
                yield from self.rotate(heading)
                axis, sign = self._axis(heading)
                here = self.cell_center(self.cell)[axis]
                near_edge = here + sign * (self.cell_m - p.line_width_m) / 2.0
                yield from self._drive_to_line(heading, self.cell_m, near_edge)
                if p.square_on_lines:
                    yield from self._square_on_line(heading)
                yield from self._to_middle(self.cell, heading)
            yield from self.rotate(start)
        finally:
            self.hw.set_wheel_power(0, 0)
        return Outcome()

    # --- scan ----------------------------------------------------------------------------------

    def point_mount(self, relative_rad: float) -> Generator[None, None, None]:
        """Turn the sonar mount to ``relative_rad`` (robot frame) and wait for its motor."""
        p = self.params
        self.mount_target_rad = wrap_rad(relative_rad) if abs(relative_rad) > math.pi else \
            relative_rad
        self.mount_active = True
        end = self.hw.now() + p.mount_timeout_s
        while abs(self.mount_target_rad - self.mount_rad) > p.mount_tol_rad:
            if self.hw.now() > end:
                raise MotionError(NavError.FAULT, "the sonar mount did not reach its target")
            yield from self._period()

    def scan(self, directions: Iterable[Heading] = SEED_SCAN_ORDER,
             settle_s: float | None = None, window_s: float | None = None) -> Step:
        """Look at each absolute direction; per direction: cone or not, and the minimum range."""
        p = self.params
        settle = p.scan_settle_s if settle_s is None else settle_s
        window = p.scan_window_s if window_s is None else window_s
        blocked: dict[Heading, bool] = {}
        ranges: dict[Heading, int] = {}
        for d in directions:
            rel = wrap_rad(d.yaw_rad - self.est.yaw_rad)
            if rel >= math.pi - 1e-6:
                rel = -math.pi
            yield from self.point_mount(rel)
            yield from self._wait(settle)
            low = 255
            end = self.hw.now() + window - 1e-9
            readings = 0
            while True:
                # Readings asked for after the mount settled (a slow link takes a while).
                reading = yield from self._fresh(self.hw.sonar_since, self.hw.now())
                low = min(low, reading.value)
                readings += 1
                if self.hw.now() >= end and readings >= p.scan_min_readings:
                    break
                yield from self._wait(p.scan_sample_s)
            blocked[d] = low < p.cone_distance_cm
            ranges[d] = low
        return Outcome(blocked=blocked, range_cm=ranges)
