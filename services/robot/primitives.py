"""The seed's motion primitives (its Navigate_Nxt), closed loop on the hardware interface.

Each primitive is a generator: it sets motor powers and yields once per
control period; whoever drives it lets the period pass on the hardware
(``hw.tick``) and calls :meth:`Motion.sense`, which reads the tachos into
odometry and runs the sonar mount's position loop. One thread thus owns the
hardware, a running primitive is cancelled by closing its generator (its
``finally`` stops the motors), and the same code runs on simulated time or
on a real brick. :func:`run` drives a primitive to its end.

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
from typing import Generator, Iterable

from common.grid import SEED_SCAN_ORDER, Cell, Heading, in_bounds
from services.robot.hardware import Hardware
from services.robot.odometry import Odometry, wrap_rad

Step = Generator[None, None, "Outcome"]


@dataclass(frozen=True)
class MotionParams:
    """Tuning of the primitives. The scan timings default to the seed's."""

    control_period_s: float = 0.02
    wheel_radius_m: float = 0.028
    axle_track_m: float = 0.12
    light_offset_m: float = 0.07          # light sensor ahead of the axle
    line_width_m: float = 0.02
    line_threshold: int = 48              # white above, green below [%]
    rotate_coarse_power: int = 40
    rotate_fine_power: int = 12
    rotate_coarse_tol_rad: float = 0.1    # the seed's 0.1
    rotate_final_tol_rad: float = math.radians(0.8)
    coast_s: float = 0.05                 # how long the robot coasts after power off
    drive_power: int = 50
    approach_power: int = 25              # near the expected line, for a precise fix
    approach_window_m: float = 0.05
    heading_gain: float = 150.0           # power per rad of heading error
    straight_tol_m: float = 0.003
    line_search_cells: float = 1.6        # no line within this: error no_line
    square_on_lines: bool = True
    square_after_straight: int = 3        # square after a turn, or after this many advances
    square_sweep_rad: float = math.radians(38)
    square_power: int = 12
    square_max_fix_rad: float = math.radians(15)
    learn_odometry: bool = True           # learn track and wheel-radius errors from fixes
    mount_kp: float = 90.0                # mount power per rad of error
    mount_max_power: int = 70
    mount_tol_rad: float = math.radians(2.5)
    mount_timeout_s: float = 4.0
    scan_settle_s: float = 2.0            # the seed: wait 2 s for the mount to settle
    scan_window_s: float = 1.0            # the seed: then sample for 1 s
    scan_sample_s: float = 0.05
    cone_distance_cm: int = 40
    guard_sample_s: float = 0.05          # guarded advance: sonar reading period
    guard_margin_cm: float = 6.0          # closer than the next cell's cone plus this: stop


class MotionError(Exception):
    """A primitive could not finish; ``code`` is the nav/cmd error."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(f"{code}: {detail}")
        self.code = code
        self.detail = detail


@dataclass
class Outcome:
    ok: bool = True
    error: str | None = None
    detail: str | None = None
    blocked: dict[str, bool] | None = None
    range_cm: dict[str, int] | None = None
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
        self._guard: tuple[float, float, int, float] | None = None  # centre, sign, axis, next t
        self._guard_hits = 0
        self.sense()

    # --- geometry and sensing ----------------------------------------------------------

    def cell_center(self, cell: Cell) -> tuple[float, float]:
        return ((cell[0] + 0.5) * self.cell_m, (cell[1] + 0.5) * self.cell_m)

    @property
    def mount_rad(self) -> float:
        return math.radians(self.hw.mount_tacho_deg())

    def sense(self) -> None:
        """After each control period: odometry from the tachos, the mount's loop, faults."""
        t = self.hw.now()
        left, right = self.hw.wheel_tachos_deg()
        self.odom.update(t, left, right)
        self.est.update(t, left, right)
        self.calibration.moved(self.est.last_turn_rad, self.est.last_step_m)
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
            raise MotionError("fault", fault)
        if self._guard is not None:
            self._check_guard()

    def _check_guard(self) -> None:
        """Guarded advance: stop if the sonar, looking ahead, sees a cone in the next cell."""
        assert self._guard is not None
        centre, sign, axis, next_t = self._guard
        now = self.hw.now()
        if now < next_t:
            return
        self._guard = (centre, sign, axis, now + self.params.guard_sample_s)
        to_centre_cm = (centre - (self.est.x_m, self.est.y_m)[axis]) * sign * 100.0
        expected = to_centre_cm - 100.0 * 0.05  # the surface of a cone standing there
        reading = self.hw.sonar_cm()
        if reading < 255 and reading < expected + self.params.guard_margin_cm:
            self._guard_hits += 1
            if self._guard_hits >= 2:  # two readings in a row: not noise
                self.hw.set_wheel_power(0, 0)
                raise MotionError("blocked", "a cone stands in the next cell")
        else:
            self._guard_hits = 0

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
            yield from self._turn_to(target, p.rotate_coarse_power, p.rotate_coarse_tol_rad)
            for _ in range(8):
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
        while True:
            pos = (self.est.x_m, self.est.y_m)[axis]
            if (pos - start) * sign > max_m:
                raise MotionError("no_line", f"no white line within {max_m:.2f} m")
            if self.hw.light_level() >= p.line_threshold:
                break
            sensor = pos + sign * p.light_offset_m
            near = abs(expected_along_m - sensor) < p.approach_window_m
            self._drive_along(yaw, 1, p.approach_power if near else p.drive_power)
            yield from self._period()
        self.hw.set_wheel_power(0, 0)
        # The sensor is at the line's near edge: the axle is light_offset behind it.
        border = expected_along_m + sign * p.line_width_m / 2.0  # the line's centre
        axle = border - sign * (p.line_width_m / 2.0 + p.light_offset_m)
        if axis == 0:
            self.est.correct(x_m=axle)
        else:
            self.est.correct(y_m=axle)
        yield from self._brake()

    def _square_on_line(self, heading: Heading) -> Generator[None, None, bool]:
        """Sweep the sensor across the line both ways; fix the heading from the two edges.

        Turning in place, the sensor (``light_offset_m`` ahead of the axle)
        draws an arc; it leaves the line's near edge at two angles, one each
        side of the line's normal. Were the axle still, the normal would lie
        half-way. But unequal motors make the axle creep forward while the
        robot turns one way and back the other way, which skews the arc.
        Odometry sees that creep, so with the axle's positions s1, s2 along
        the normal at the two crossings, psi1 and psi2 (their headings,
        relative to the nominal one), half-gap h and middle m, the normal
        lies at e = m - asin((s2 - s1) / (2 r sin h)).
        """
        p = self.params
        nominal = heading.yaw_rad
        axis, sign = self._axis(heading)
        sweep = p.square_sweep_rad * (1.6 if self._missed_fix else 1.0)
        # Where the light crosses the threshold, interpolated between two
        # periods: (heading - nominal, axle along the normal, calibration totals).
        edges: list[tuple[float, float, tuple[float, float]]] = []
        try:
            for target in (nominal + sweep, nominal - sweep):
                turn = 1 if wrap_rad(target - self.est.yaw_rad) > 0 else -1
                last: tuple[int, float, float, tuple[float, float]] | None = None
                while (wrap_rad(target - self.est.yaw_rad) > 0) == (turn > 0):
                    now = (self.hw.light_level(), wrap_rad(self.est.yaw_rad - nominal),
                           (self.est.x_m, self.est.y_m)[axis] * sign,
                           self.calibration.since_fix())
                    if last is not None and (last[0] >= p.line_threshold) != \
                            (now[0] >= p.line_threshold):
                        edges.append(_crossing(last, now, p.line_threshold))
                    last = now
                    self.hw.set_wheel_power(-turn * p.square_power, turn * p.square_power)
                    yield from self._period()
                yield from self._brake()
        finally:
            self.hw.set_wheel_power(0, 0)
        edge = sweep - math.radians(3)
        fixed = False
        if len(edges) >= 2:
            psi1, s1, at1 = min(edges)
            psi2, s2, at2 = max(edges)
            half = 0.5 * (psi2 - psi1)
            if -edge < psi1 and psi2 < edge and half > math.radians(3):
                skew = (s2 - s1) / (2.0 * p.light_offset_m * math.sin(half))
                error = 0.5 * (psi1 + psi2) - math.asin(max(-1.0, min(1.0, skew)))
                if abs(error) <= p.square_max_fix_rad:
                    # The error stands at the sweep's middle: what turned and
                    # drove since then belongs to the next segment.
                    mid = (0.5 * (at1[0] + at2[0]), 0.5 * (at1[1] + at2[1]))
                    if p.learn_odometry:
                        self.calibration.fix(error, mid)
                        self.calibration.apply(self.est)
                    else:
                        self.calibration.restart(mid)
                    self.est.correct(yaw_rad=self.est.yaw_rad - error)
                    self.squares += 1
                    fixed = True
        self._missed_fix = not fixed
        if fixed:
            self._straight_since_fix = 0
            self._turned_since_fix = False
        yield from self._turn_to(nominal, p.rotate_fine_power, p.rotate_final_tol_rad)
        return fixed

    def advance(self, square: bool | None = None, guard: bool = False) -> Step:
        """Drive into the next cell along the heading and stop at its middle.

        With ``guard`` the sonar looks ahead while the robot drives: a cone
        that appears in the next cell stops the move, the robot backs to the
        middle of its cell, and the outcome is ``blocked``.
        """
        p = self.params
        target = self.heading.step(self.cell)
        if not in_bounds(target, self.rows, self.cols):
            return Outcome(ok=False, error="blocked", detail=f"{target} is outside the arena")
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
                self._guard = (centre, float(sign), axis, self.hw.now())
                self._guard_hits = 0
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
                    self._guard = None  # sweeping: the sonar looks sideways
                    squared = yield from self._square_on_line(self.heading)
                    if guard:
                        self._guard = (centre, float(sign), axis, self.hw.now())
                yield from self._to_middle(target, self.heading)
            except MotionError as exc:
                if exc.code != "blocked":
                    raise
                self._guard = None
                yield from self._brake()
                yield from self._to_middle(self.cell, self.heading)
                return Outcome(ok=False, error="blocked", detail=exc.detail)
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
                raise MotionError("fault", "the sonar mount did not reach its target")
            yield from self._period()

    def scan(self, directions: Iterable[Heading] = SEED_SCAN_ORDER,
             settle_s: float | None = None, window_s: float | None = None) -> Step:
        """Look at each absolute direction; per direction: cone or not, and the minimum range."""
        p = self.params
        settle = p.scan_settle_s if settle_s is None else settle_s
        window = p.scan_window_s if window_s is None else window_s
        blocked: dict[str, bool] = {}
        ranges: dict[str, int] = {}
        for d in directions:
            rel = wrap_rad(d.yaw_rad - self.est.yaw_rad)
            if rel >= math.pi - 1e-6:
                rel = -math.pi
            yield from self.point_mount(rel)
            yield from self._wait(settle)
            low = 255
            end = self.hw.now() + window - 1e-9
            while True:
                low = min(low, self.hw.sonar_cm())
                if self.hw.now() >= end:
                    break
                yield from self._wait(p.scan_sample_s)
            blocked[d.value] = low < p.cone_distance_cm
            ranges[d.value] = low
        return Outcome(blocked=blocked, range_cm=ranges)


def _crossing(a: tuple, b: tuple, threshold: int) -> tuple[float, float, tuple[float, float]]:
    """Linear interpolation between two samples at the light threshold."""
    span = b[0] - a[0]
    f = 0.5 if span == 0 else max(0.0, min(1.0, (threshold - a[0]) / span))
    lerp = lambda u, v: u + f * (v - u)  # noqa: E731
    return (lerp(a[1], b[1]), lerp(a[2], b[2]), (lerp(a[3][0], b[3][0]), lerp(a[3][1], b[3][1])))


class OdometryCalibration:
    """Learns the two systematic odometry errors from the heading fixes.

    Between two fixes the estimate turns R and drives D (both as it sees
    them); the yaw error that piles up is e = R * (a_true - a) + D * (b_true
    - b): ``a`` is the effective axle track's relative error (tyres touch the
    floor off their middle), ``b`` the curvature per metre of "straight"
    driving that unequal wheel radii cause. Each fix is one equation;
    recursive least squares with a slow forgetting factor tracks a and b,
    and :meth:`apply` puts them into the estimate's track and wheel radii.
    """

    def __init__(self, axle_track_m: float, forgetting: float = 0.98) -> None:
        self.nominal_track_m = axle_track_m
        self.a = 0.0
        self.b = 0.0
        self.fixes = 0
        self._lam = forgetting
        self._p = [[0.04 ** 2, 0.0], [0.0, 0.12 ** 2]]  # prior spread of a [1] and b [rad/m]
        self._turn = 0.0
        self._dist = 0.0
        self._base = (0.0, 0.0)

    def moved(self, turn_rad: float, step_m: float) -> None:
        self._turn += turn_rad
        self._dist += step_m

    def since_fix(self) -> tuple[float, float]:
        return (self._turn, self._dist)

    def restart(self, at: tuple[float, float]) -> None:
        """A fix at running totals ``at``: the next segment starts there."""
        self._base = at

    def fix(self, error_rad: float, at: tuple[float, float]) -> None:
        x = (at[0] - self._base[0], at[1] - self._base[1])
        self.restart(at)
        if abs(x[0]) + abs(x[1]) < 0.05:
            return
        y = error_rad + x[0] * self.a + x[1] * self.b  # = x . (a_true, b_true)
        p = self._p
        px = (p[0][0] * x[0] + p[0][1] * x[1], p[1][0] * x[0] + p[1][1] * x[1])
        noise = math.radians(1.5) ** 2  # a fix's own spread
        denom = self._lam * noise + x[0] * px[0] + x[1] * px[1]
        k = (px[0] / denom, px[1] / denom)
        resid = y - (x[0] * self.a + x[1] * self.b)
        self.a += k[0] * resid
        self.b += k[1] * resid
        self.a = max(-0.12, min(0.12, self.a))
        self.b = max(-0.4, min(0.4, self.b))
        self._p = [[(p[0][0] - k[0] * px[0]) / self._lam, (p[0][1] - k[0] * px[1]) / self._lam],
                   [(p[1][0] - k[1] * px[0]) / self._lam, (p[1][1] - k[1] * px[1]) / self._lam]]
        self.fixes += 1

    def apply(self, odom: Odometry) -> None:
        odom.axle_track_m = self.nominal_track_m * (1.0 + self.a)
        delta = -self.b * self.nominal_track_m  # right radius minus left, relative
        odom.radius_scale = (1.0 - 0.5 * delta, 1.0 + 0.5 * delta)


def run(motion: Motion, primitive: Step, max_s: float = 600.0) -> Outcome:
    """Drive a primitive to its end on ``motion.hw`` (tests, benches, the robot loop)."""
    dt = motion.params.control_period_s
    deadline = motion.hw.now() + max_s
    try:
        while True:
            try:
                next(primitive)
            except StopIteration as done:
                return done.value
            except MotionError as exc:
                return Outcome(ok=False, error=exc.code, detail=exc.detail)
            motion.hw.tick(dt)
            motion.sense()
            if motion.hw.now() > deadline:
                primitive.close()
                return Outcome(ok=False, error="timeout", detail=f"over {max_s} s")
    finally:
        motion.hw.set_wheel_power(0, 0)
