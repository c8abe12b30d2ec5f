"""Wheel odometry from tacho counts, as the NXT ROS stacks compute it, and its calibration.

Wheel travel d = dtheta * r for each wheel; heading += (d_r - d_l) / track;
position += (d_r + d_l) / 2 along the mid-step heading. The robot learns the
two errors that make this drift (the effective axle track, and the
curvature unequal wheels give "straight" driving) from the heading fixes it
makes on the lines (:class:`OdometryCalibration`). Pure code.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

TWO_PI = 2.0 * math.pi
SLIP_VAR_RAD2_PER_M = math.radians(0.6) ** 2  # random heading error per metre of travel
FIX_SD_RAD = math.radians(0.5)  # a fix's spread as counted (0.32 deg rms: bench/walk.py)
# Where a sweep's light readings come ~5 deg apart, placed between tachos 0.1-0.2 s apart
# (Bluetooth), a fix is coarser: 0.52-0.58 deg rms as it squared (bench/turns.py).
SLOW_FIX_SD_RAD = math.radians(0.7)
# What the calibration may learn at most: the track's relative error, the curvature [rad/m].
TRACK_ERROR_MAX = 0.12
CURVATURE_MAX_PER_M = 0.4
# A calibration an earlier session learnt starts this one with its spread widened this much (a
# robot may have changed since: new tyres, a rebuilt axle), and no narrower than these.
RESTORE_WIDEN = 1.5
RESTORE_MIN_SD = (0.003, 0.01)  # a [1], b [rad/m]
# Speeds are taken over this long at least: two reads a millisecond or two apart (one a
# link's owner placed late) made one tacho degree look like 500 deg/s.
RATE_MIN_S = 0.01


def wrap_rad(angle: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


class Odometry:
    """Pose from the two wheels' tachos; ``correct`` lets a fix overwrite it."""

    def __init__(self, wheel_radius_m: float, axle_track_m: float, x_m: float = 0.0,
                 y_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        self.wheel_radius_m = wheel_radius_m
        self.axle_track_m = axle_track_m
        # Left and right radii relative to wheel_radius_m (1, 1 unless calibrated).
        self.radius_scale = (1.0, 1.0)
        self.last_step_m = 0.0
        self.last_turn_rad = 0.0
        self.x_m, self.y_m, self.yaw_rad = x_m, y_m, wrap_rad(yaw_rad)
        self.v_mps = 0.0
        self.w_radps = 0.0
        self._last: tuple[int, int] | None = None
        self._last_t: float | None = None
        self._span = (0.0, 0.0, 0.0)  # since the speeds were last taken: seconds, metres, rad

    @property
    def t_s(self) -> float | None:
        """The time of the tachos integrated last."""
        return self._last_t

    @property
    def tachos_deg(self) -> tuple[int, int] | None:
        """The tachos integrated last."""
        return self._last

    def update(self, t_s: float, left_deg: int, right_deg: int) -> None:
        """Integrate from the previous tacho reading to this one."""
        if self._last is None or self._last_t is None:
            self._last, self._last_t = (left_deg, right_deg), t_s
            return
        d, d_yaw = self.step_of(left_deg - self._last[0], right_deg - self._last[1])
        self.last_step_m, self.last_turn_rad = d, d_yaw
        mid = self.yaw_rad + 0.5 * d_yaw
        self.x_m += d * math.cos(mid)
        self.y_m += d * math.sin(mid)
        self.yaw_rad = wrap_rad(self.yaw_rad + d_yaw)
        dt, moved, turned = self._span
        dt, moved, turned = dt + t_s - self._last_t, moved + d, turned + d_yaw
        if dt >= RATE_MIN_S:
            self.v_mps = moved / dt
            self.w_radps = turned / dt
            dt = moved = turned = 0.0
        self._span = (dt, moved, turned)
        self._last, self._last_t = (left_deg, right_deg), t_s

    def step_of(self, left_deg: float, right_deg: float) -> tuple[float, float]:
        """What the wheels turning these [deg] move the axle [m] and turn the robot [rad]."""
        d_l = math.radians(left_deg) * self.wheel_radius_m * self.radius_scale[0]
        d_r = math.radians(right_deg) * self.wheel_radius_m * self.radius_scale[1]
        return 0.5 * (d_l + d_r), (d_r - d_l) / self.axle_track_m

    def correct(self, x_m: float | None = None, y_m: float | None = None,
                yaw_rad: float | None = None) -> None:
        if x_m is not None:
            self.x_m = x_m
        if y_m is not None:
            self.y_m = y_m
        if yaw_rad is not None:
            self.yaw_rad = wrap_rad(yaw_rad)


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

    def __init__(self, axle_track_m: float, forgetting: float = 0.98,
                 placed_sd_rad: float = 0.0) -> None:
        self.nominal_track_m = axle_track_m
        self.a = 0.0
        self.b = 0.0
        self.fixes = 0
        self._lam = forgetting
        self._p = [[0.04 ** 2, 0.0], [0.0, 0.12 ** 2]]  # prior spread of a [1] and b [rad/m]
        self._turn = 0.0
        self._dist = 0.0
        self._base = (0.0, 0.0)
        self._travel = 0.0  # the wheels' travel since the last fix [m], either way
        # How the robot was put down [rad]: the first segment's heading error begins with it,
        # the later ones' with a fix. (Taken as a and b's alone, a first fix over Bluetooth
        # ~0.6 deg off was taught as the curvature of a robot put down exactly, and the
        # unsquared run of two cells that followed ended 4-6 deg and up to 6.5 cm off; a
        # robot put down 2 deg off would teach that much wrong.)
        self._placed_sd = placed_sd_rad

    def moved(self, turn_rad: float, step_m: float) -> None:
        self._turn += turn_rad
        self._dist += step_m
        self._travel += abs(step_m) + abs(turn_rad) * 0.5 * self.nominal_track_m

    def since_fix(self) -> tuple[float, float]:
        return (self._turn, self._dist)

    def drift_sd_rad(self, more_m: float = 0.0) -> float:
        """How far the heading may have drifted since the last fix (one standard deviation),
        or will have after ``more_m`` more of straight driving: what the spread of a and b
        leaves of the turns and the driving since then."""
        x = (self._turn - self._base[0], self._dist - self._base[1] + more_m)
        p = self._p
        var = x[0] * (p[0][0] * x[0] + p[0][1] * x[1]) + x[1] * (p[1][0] * x[0] + p[1][1] * x[1])
        # Beside those two errors, slip and uneven floors turn the robot at random: a
        # heading error whose variance grows with the wheels' travel.
        return math.sqrt(max(0.0, var) + SLIP_VAR_RAD2_PER_M * (self._travel + abs(more_m)))

    def restart(self, at: tuple[float, float]) -> None:
        """A fix at running totals ``at``: the next segment starts there."""
        self._base = at
        self._travel = 0.0
        self._placed_sd = 0.0

    def fix(self, error_rad: float, at: tuple[float, float], sd_rad: float = FIX_SD_RAD) -> None:
        """A heading fix: the estimate was ``error_rad`` off at running totals ``at``; the fix
        itself good to ``sd_rad``. The first segment's error is also how the robot was put
        down (``placed_sd_rad``), weighed as such."""
        x = (at[0] - self._base[0], at[1] - self._base[1])
        placed_sd = self._placed_sd
        self.restart(at)
        if abs(x[0]) + abs(x[1]) < 0.05:
            return
        y = error_rad + x[0] * self.a + x[1] * self.b  # = x . (a_true, b_true)
        p = self._p
        px = (p[0][0] * x[0] + p[0][1] * x[1], p[1][0] * x[0] + p[1][1] * x[1])
        noise = sd_rad ** 2 + placed_sd ** 2
        denom = self._lam * noise + x[0] * px[0] + x[1] * px[1]
        k = (px[0] / denom, px[1] / denom)
        resid = y - (x[0] * self.a + x[1] * self.b)
        self._learnt(self.a + k[0] * resid, self.b + k[1] * resid)
        self._p = [[(p[0][0] - k[0] * px[0]) / self._lam, (p[0][1] - k[0] * px[1]) / self._lam],
                   [(p[1][0] - k[1] * px[0]) / self._lam, (p[1][1] - k[1] * px[1]) / self._lam]]
        self.fixes += 1

    def _learnt(self, a: float, b: float) -> None:
        """Take ``a`` and ``b``, each within what a robot can have (TRACK_ERROR_MAX,
        CURVATURE_MAX_PER_M)."""
        self.a = max(-TRACK_ERROR_MAX, min(TRACK_ERROR_MAX, a))
        self.b = max(-CURVATURE_MAX_PER_M, min(CURVATURE_MAX_PER_M, b))

    def state(self) -> dict[str, Any]:
        """What was learnt, to start a later session from (:meth:`restore`)."""
        return {"axle_track_m": self.nominal_track_m, "track_error": self.a,
                "curvature_per_m": self.b, "covariance": [list(row) for row in self._p],
                "fixes": self.fixes}

    def restore(self, state: Mapping[str, Any], widen: float = RESTORE_WIDEN) -> None:
        """Start from what an earlier session learnt (:meth:`state`), its spread widened by
        ``widen``; the fixes of this session then teach it as they would have that one's.
        Raises ValueError for a state not of this robot's geometry, or not a calibration."""
        track = float(state["axle_track_m"])
        if not math.isclose(track, self.nominal_track_m, rel_tol=1e-6):
            raise ValueError(f"learnt for an axle track of {track} m, not "
                             f"{self.nominal_track_m} m")
        a, b = float(state["track_error"]), float(state["curvature_per_m"])
        p = [[float(v) for v in row] for row in state["covariance"]]
        if len(p) != 2 or any(len(row) != 2 for row in p) or not all(
                math.isfinite(v) for v in (a, b, *p[0], *p[1])):
            raise ValueError("not a calibration: track_error, curvature_per_m, a 2x2 covariance")
        det = p[0][0] * p[1][1] - p[0][1] * p[1][0]
        if p[0][0] <= 0.0 or p[1][1] <= 0.0 or det <= 0.0:
            raise ValueError("its covariance is not positive definite")
        # Widened, and each sd no narrower than RESTORE_MIN_SD (the correlation kept).
        sd = [max(math.sqrt(p[i][i]) * widen, RESTORE_MIN_SD[i]) for i in range(2)]
        rho = p[0][1] / math.sqrt(p[0][0] * p[1][1])
        self._learnt(a, b)
        self._p = [[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]]

    def apply(self, odom: Odometry) -> None:
        odom.axle_track_m = self.nominal_track_m * (1.0 + self.a)
        delta = -self.b * self.nominal_track_m  # right radius minus left, relative
        odom.radius_scale = (1.0 - 0.5 * delta, 1.0 + 0.5 * delta)
