"""A continuous NXT simulator: a differential-drive robot on the grid arena.

The arena is the map's grid: a green floor with white lines on the cell
borders, cones (cylinders) at the centres of obstacle cells, added or
removed by the map's events. The robot has NXT-like numbers: wheel radius
0.028 m, axle track 0.12 m, motors of about 170 rpm at full power with a
first-order response. What makes odometry drift is modelled as on a real
NXT: each wheel's motor gain differs, each wheel's effective radius and the
effective axle track differ from the nominal ones (tyre contact), and the
wheels slip a little at random. Tachos are quantised to one degree.

The sonar sits on a mount turned by a third motor through a gear train and a
flexible coupling: the head overshoots and rings before it settles, which is
why the seed waits 2 s before it samples. It rings when the body turns or
changes speed too: the head's inertia lags the body's angular acceleration,
and its centre of mass, a little off the mount's axis, swings under the
body's linear acceleration when it points sideways. Its beam is a cone of about
+-15 degrees, 0-255 cm in 1 cm steps, with noise and the odd missing echo.

Faults (the body touching a cone or, in an :class:`~common.simworld.arena.Arena`,
another robot's body; the robot leaving the arena) are recorded with their
time. Physics runs at a fixed step (5 ms by default, at most
10 ms); everything random comes from one seeded generator, so a run is
deterministic for a seed. Pure code: no clocks, no I/O.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Callable

from common.cells import Cell
from common.mapfile import MapEvent, MapSpec
from common.messages import SimTruth
from common.simworld.params import SimParams
from common.simworld.sensors import line_coverage, sonar_range_cm

TWO_PI = 2.0 * math.pi
ENTER_M = 0.03  # a body this far inside a cell has entered it (one on a line does not flicker)


def cell_entered(x_m: float, y_m: float, cell_m: float, last: Cell | None) -> Cell:
    """The cell a body at (x, y) has entered, given the one it entered ``last``: its own cell
    once it is ENTER_M clear of that cell's borders (at once if there is no ``last``), else
    still ``last``."""
    cell = (int(x_m // cell_m), int(y_m // cell_m))
    if last is None or (cell != last and min(
            x_m - cell[0] * cell_m, (cell[0] + 1) * cell_m - x_m,
            y_m - cell[1] * cell_m, (cell[1] + 1) * cell_m - y_m) >= ENTER_M):
        return cell
    return last


@dataclass
class RobotState:
    """The true state of the robot."""

    x_m: float
    y_m: float
    yaw_rad: float
    wheel_radps: list[float] = field(default_factory=lambda: [0.0, 0.0])
    tacho_deg: list[float] = field(default_factory=lambda: [0.0, 0.0])
    mount_motor_rad: float = 0.0          # after the gears: what the tacho sees
    mount_motor_radps: float = 0.0
    head_rad: float = 0.0                 # where the sonar actually points
    head_radps: float = 0.0


class Simulator:
    """The arena and the robot; step it with :meth:`tick`."""

    def __init__(self, spec: MapSpec, params: SimParams | None = None, seed: int | None = None,
                 start_heading_rad: float = math.pi / 2) -> None:
        self.spec = spec
        self.p = params or SimParams()
        if not 0.0 < self.p.physics_step_s <= 0.010:
            raise ValueError("the physics step must be at most 10 ms")
        self.seed = spec.seed if seed is None else seed
        self.rng = random.Random(self.seed)
        # Sensor noise has its own stream, reseeded at every tick: reads made
        # between ticks (telemetry, at wall-clock rates) cannot shift the
        # noise that later reads, or the physics, get.
        self._sensor_rng = random.Random()
        self._telemetry_rng = random.Random(self.seed + 1)
        # And so has a brick's firmware sampling the sensor between reads (its counts).
        self._sample_rng = random.Random(self.seed * 7919 + 13)
        self._ticks = 0
        self.cell_m = spec.cell_size_m
        self.width_m = spec.cols * self.cell_m
        self.height_m = spec.rows * self.cell_m
        self.cones: set[Cell] = set(spec.cones())
        self._events: list[MapEvent] = list(spec.events)
        self.t_s = 0.0
        cx, cy = spec.start
        self.state = RobotState((cx + 0.5) * self.cell_m, (cy + 0.5) * self.cell_m,
                                start_heading_rad)
        self._power: list[float] = [0, 0]
        self._mount_power: float = 0
        self._coast = [False, False]  # a wheel at zero power floats instead of braking
        self._body_rates = (0.0, 0.0)  # speed [m/s], yaw rate [rad/s]
        self._body_acc = (0.0, 0.0)    # their rates of change this step
        g = self.rng.gauss
        p = self.p
        self.motor_gain = [1.0 + g(0, p.motor_gain_sd), 1.0 + g(0, p.motor_gain_sd)]
        self.true_radius_m = [p.wheel_radius_m * (1.0 + g(0, p.wheel_radius_sd)) for _ in range(2)]
        self.true_track_m = p.axle_track_m * (1.0 + abs(g(0, p.axle_track_sd)))
        self._sensor_rng.seed(self.seed * 1_000_003)
        self.fault_log: list[tuple[float, str]] = []
        self._touching: Cell | None = None
        # In an arena: this body's name, and where the other robots' bodies are (name, x, y).
        self.name = "robot"
        self.others: Callable[[], list[tuple[str, float, float]]] | None = None
        self._touching_robots: set[str] = set()
        self._entered: Cell = spec.start
        self._outside = False
        self._apply_events()

    # --- the hardware side ------------------------------------------------------

    def set_wheel_power(self, left: int, right: int) -> None:
        self._power = [max(-100, min(100, int(left))), max(-100, min(100, int(right)))]
        self._coast = [False, False]

    def set_wheel_duty(self, left: float, right: float,
                       coast: tuple[bool, bool] = (False, False)) -> None:
        """Duty cycles [-100..100] as a motor controller sets them; at zero, brake or float."""
        self._power = [max(-100.0, min(100.0, left)), max(-100.0, min(100.0, right))]
        self._coast = list(coast)

    def set_mount_power(self, power: float) -> None:
        self._mount_power = max(-100.0, min(100.0, float(power)))

    def stop_all(self) -> None:
        self._power: list[float] = [0, 0]
        self._mount_power: float = 0
        self._coast = [False, False]  # a wheel at zero power floats instead of braking

    def wheel_tachos_deg(self) -> tuple[int, int]:
        t = self.state.tacho_deg
        return (int(math.floor(t[0])), int(math.floor(t[1])))

    def mount_tacho_deg(self) -> int:
        return int(math.floor(math.degrees(self.state.mount_motor_rad)))

    def light_level(self) -> int:
        return self._light(self._sensor_rng)

    def light_sample(self) -> int:
        """The light sensor [%] as a brick's firmware samples it between the host's reads:
        noise from a stream of its own, so the readings' stream is not shifted."""
        return self._light(self._sample_rng)

    def sonar_cm(self) -> int:
        return self._sonar(self._sensor_rng)

    def last_readings(self) -> tuple[int | None, int | None]:
        """Readings for telemetry, from their own noise stream: they change nothing else."""
        return self._light(self._telemetry_rng), self._sonar(self._telemetry_rng)

    def _light(self, rng: random.Random) -> int:
        s = self.state
        sx = s.x_m + self.p.light_offset_m * math.cos(s.yaw_rad)
        sy = s.y_m + self.p.light_offset_m * math.sin(s.yaw_rad)
        coverage = self.line_coverage(sx, sy)
        level = self.p.light_green + (self.p.light_white - self.p.light_green) * coverage
        if self.p.noise:
            level += rng.gauss(0.0, self.p.light_noise)
        return int(round(max(0.0, min(100.0, level))))

    def _sonar(self, rng: random.Random) -> int:
        s = self.state
        true_cm = self.sonar_true_cm(s.x_m, s.y_m, s.yaw_rad + s.head_rad)
        if true_cm >= 255:
            return 255
        if self.p.noise:
            if rng.random() < self.p.sonar_dropout:
                return 255
            true_cm += rng.gauss(0.0, self.p.sonar_noise_cm)
        return int(max(0, min(255, round(true_cm))))

    def faults(self) -> tuple[str, ...]:
        return tuple(what for _, what in self.fault_log)

    # --- sensor geometry (no noise) --------------------------------------------------

    def line_coverage(self, x_m: float, y_m: float) -> float:
        """Fraction of the light sensor's spot on white, at (x, y)."""
        p = self.p
        return line_coverage(x_m, y_m, self.width_m, self.height_m, self.cell_m, p.line_width_m,
                             p.light_spot_m)

    def sonar_true_cm(self, x_m: float, y_m: float, beam_rad: float) -> float:
        """Range to the nearest cone (or other robot) surface inside the beam [cm]; 255 if none."""
        bodies = [(x, y) for _, x, y in self.others()] if self.others is not None else ()
        return sonar_range_cm(x_m, y_m, beam_rad, self.cones, self.cell_m, self.p.cone_radius_m,
                              self.p.sonar_half_beam_rad, bodies, self.p.body_radius_m)

    # --- time ----------------------------------------------------------------------------

    def tick(self, dt_s: float) -> None:
        """Advance ``dt_s`` in whole physics steps (at least one)."""
        steps = max(1, int(round(dt_s / self.p.physics_step_s)))
        for _ in range(steps):
            self._step(self.p.physics_step_s)
        self._apply_events()
        self._ticks += 1
        self._sensor_rng.seed(self.seed * 1_000_003 + self._ticks)

    def now(self) -> float:
        return self.t_s

    def _step(self, dt: float) -> None:
        s = self.state
        self.t_s += dt
        power = self._power
        wheels = s.wheel_radps
        if power[0] or power[1] or wheels[0] or wheels[1]:
            self._step_wheels(dt)
        elif self._body_acc != (0.0, 0.0):  # the wheels stopped last step
            self._body_acc = (0.0, 0.0)
            self._body_rates = (0.0, 0.0)
        if self._mount_power or s.mount_motor_radps or s.head_radps or \
                s.head_rad != s.mount_motor_rad or self._body_acc[0] or self._body_acc[1]:
            self._step_mount(dt)

    def _step_wheels(self, dt: float) -> None:
        p = self.p
        s = self.state
        slip = p.slip_sd
        travel = [0.0, 0.0]
        for i in (0, 1):
            target = self._power[i] / 100.0 * p.motor_max_radps * self.motor_gain[i]
            tau = p.motor_coast_tau_s if target == 0.0 and self._coast[i] else p.motor_tau_s
            w = s.wheel_radps[i] + (target - s.wheel_radps[i]) * (dt / tau)
            if target == 0.0 and abs(w) < 1e-3:
                w = 0.0  # stopped: the first-order decay would never reach zero
            s.wheel_radps[i] = w
            dtheta = w * dt
            s.tacho_deg[i] += math.degrees(dtheta)
            ground = dtheta * self.true_radius_m[i]
            if slip > 0.0 and ground != 0.0:
                ground *= 1.0 + self.rng.gauss(0.0, slip)
            travel[i] = ground
        # The body's own motion (no slip): what the sonar head on its coupling feels.
        r = self.true_radius_m
        speed = 0.5 * (s.wheel_radps[0] * r[0] + s.wheel_radps[1] * r[1])
        yaw_rate = (s.wheel_radps[1] * r[1] - s.wheel_radps[0] * r[0]) / self.true_track_m
        self._body_acc = ((speed - self._body_rates[0]) / dt, (yaw_rate - self._body_rates[1]) / dt)
        self._body_rates = (speed, yaw_rate)
        d_center = 0.5 * (travel[0] + travel[1])
        d_yaw = (travel[1] - travel[0]) / self.true_track_m
        mid_yaw = s.yaw_rad + 0.5 * d_yaw
        s.x_m += d_center * math.cos(mid_yaw)
        s.y_m += d_center * math.sin(mid_yaw)
        s.yaw_rad = (s.yaw_rad + d_yaw + math.pi) % TWO_PI - math.pi
        if d_center:
            self._check_faults()

    def _step_mount(self, dt: float) -> None:
        """The mount's motor (first order), then the head on its damped spring."""
        p = self.p
        s = self.state
        mt = self._mount_power / 100.0 * p.mount_max_radps
        s.mount_motor_radps += (mt - s.mount_motor_radps) * (dt / p.mount_tau_s)
        if mt == 0.0 and abs(s.mount_motor_radps) < 1e-4:
            s.mount_motor_radps = 0.0
        s.mount_motor_rad += s.mount_motor_radps * dt
        wn = TWO_PI * p.mount_spring_hz
        # head_rad is in the body's frame: the body's angular acceleration pulls it back, its
        # linear acceleration swings it by the sine of where it points.
        linear, angular = self._body_acc
        acc = wn * wn * (s.mount_motor_rad - s.head_rad) + 2.0 * p.mount_damping * wn * (
            s.mount_motor_radps - s.head_radps) - angular + \
            linear * math.sin(s.head_rad) / p.mount_arm_m
        s.head_radps += acc * dt
        s.head_rad += s.head_radps * dt
        if mt == 0.0 and s.mount_motor_radps == 0.0 and abs(s.head_radps) < 1e-5 and \
                abs(s.head_rad - s.mount_motor_rad) < 1e-6:
            s.head_radps = 0.0  # settled: nothing left to integrate
            s.head_rad = s.mount_motor_rad

    def _check_faults(self) -> None:
        s = self.state
        c = self.cell_m
        reach = self.p.body_radius_m + self.p.cone_radius_m
        cx, cy = int(s.x_m // c), int(s.y_m // c)
        touching = None
        for gx in (cx - 1, cx, cx + 1):
            for gy in (cy - 1, cy, cy + 1):
                if (gx, gy) in self.cones and \
                        math.hypot((gx + 0.5) * c - s.x_m, (gy + 0.5) * c - s.y_m) < reach:
                    touching = (gx, gy)
        if touching is not None and touching != self._touching:
            self.fault_log.append((self.t_s, f"touched the cone at {touching}"))
        self._touching = touching
        if self.others is not None:
            near = {name for name, x, y in self.others()
                    if math.hypot(x - s.x_m, y - s.y_m) < 2.0 * self.p.body_radius_m}
            for name in sorted(near - self._touching_robots):
                self.fault_log.append((self.t_s, f"touched robot {name}"))
            self._touching_robots = near
        outside = not (0.0 <= s.x_m <= self.width_m and 0.0 <= s.y_m <= self.height_m)
        if outside and not self._outside:
            self.fault_log.append((self.t_s, f"left the arena at ({s.x_m:.2f}, {s.y_m:.2f}) m"))
        self._outside = outside

    def _apply_events(self) -> None:
        while self._events and self._events[0].t_s <= self.t_s:
            ev = self._events.pop(0)
            if ev.add:
                self.cones.add(ev.cell)
            else:
                self.cones.discard(ev.cell)

    # --- truth ------------------------------------------------------------------------------

    def truth(self) -> SimTruth:
        """The true state as ``sim/truth`` carries it: pose, cones, faults, at the world's time."""
        s = self.state
        return SimTruth(t_s=self.t_s, x_m=s.x_m, y_m=s.y_m, yaw_rad=s.yaw_rad,
                        cones=tuple(sorted(self.cones)), faults=self.faults())

    def true_cell(self) -> Cell:
        c = self.cell_m
        return (int(self.state.x_m // c), int(self.state.y_m // c))

    def cell_entered(self) -> Cell:
        """The cell the body last entered: it is in it, ENTER_M clear of its borders (or was,
        and has not entered another since)."""
        self._entered = cell_entered(self.state.x_m, self.state.y_m, self.cell_m, self._entered)
        return self._entered

    def offset_in_cell_m(self) -> tuple[float, float]:
        """The robot's offset from the centre of its true cell [m]."""
        c = self.cell_m
        cx, cy = self.true_cell()
        return (self.state.x_m - (cx + 0.5) * c, self.state.y_m - (cy + 0.5) * c)
