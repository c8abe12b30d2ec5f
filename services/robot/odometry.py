"""Wheel odometry from tacho counts, as the NXT ROS stacks compute it.

Wheel travel d = dtheta * r for each wheel; heading += (d_r - d_l) / track;
position += (d_r + d_l) / 2 along the mid-step heading. Pure code.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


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

    def update(self, t_s: float, left_deg: int, right_deg: int) -> None:
        """Integrate from the previous tacho reading to this one."""
        if self._last is None or self._last_t is None:
            self._last, self._last_t = (left_deg, right_deg), t_s
            return
        d_l = math.radians(left_deg - self._last[0]) * self.wheel_radius_m * self.radius_scale[0]
        d_r = math.radians(right_deg - self._last[1]) * self.wheel_radius_m * self.radius_scale[1]
        d = 0.5 * (d_l + d_r)
        d_yaw = (d_r - d_l) / self.axle_track_m
        self.last_step_m, self.last_turn_rad = d, d_yaw
        mid = self.yaw_rad + 0.5 * d_yaw
        self.x_m += d * math.cos(mid)
        self.y_m += d * math.sin(mid)
        self.yaw_rad = wrap_rad(self.yaw_rad + d_yaw)
        dt = t_s - self._last_t
        if dt > 0:
            self.v_mps = d / dt
            self.w_radps = d_yaw / dt
        self._last, self._last_t = (left_deg, right_deg), t_s

    def correct(self, x_m: float | None = None, y_m: float | None = None,
                yaw_rad: float | None = None) -> None:
        if x_m is not None:
            self.x_m = x_m
        if y_m is not None:
            self.y_m = y_m
        if yaw_rad is not None:
            self.yaw_rad = wrap_rad(yaw_rad)
