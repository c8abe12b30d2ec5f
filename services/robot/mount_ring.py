"""How far the sonar head may still be ringing: the mount's model, driven by what the tachos saw.

The head sits on a flexible coupling: a damped spring (``spring_hz``,
``damping``) between the mount's motor and the head. Its angle off the
motor, e, obeys

    e'' + 2 z wn e' + wn^2 e = -(motor'' + yaw'') + a sin(mount) / arm

(the body's frame: the body's angular acceleration pulls the head back, and
its linear acceleration a swings it by the sine of where it points; ``arm``
is the head's moment of inertia over its mass times the offset of its centre
from the axis), as the simulator models it. The robot cannot see e, but it
knows every term on the right from its tachos: each change of the mount's
rate, of the body's yaw rate and of its speed is a kick to e'. Between kicks
e rings down freely, so its amplitude is known in closed form, and the time
until it is within a tolerance is ln(amplitude / tolerance) / (z wn). That
is a scan's settle time, per direction, instead of a fixed figure. Pure code.
"""

from __future__ import annotations

import math

RATE_WINDOW_S = 0.04  # rates from tachos at least this far apart (1 deg steps every 20 ms are noise)


class MountRing:
    """The head's ringing e (rad) and e' (rad/s) at ``t_s``, kicked by the measured motion.

    Time only goes forward: asking about a time before ``t_s`` answers for ``t_s``."""

    def __init__(self, spring_hz: float, damping: float, arm_m: float) -> None:
        self.wn = 2.0 * math.pi * spring_hz
        self.zeta = damping
        self.wd = self.wn * math.sqrt(1.0 - damping * damping)
        self.arm_m = arm_m
        self.e = self.de = 0.0
        self.t_s: float | None = None
        self._last: tuple[float, float, float, float] | None = None  # t, mount, yaw, distance
        self._rates: tuple[float, float, float] | None = None  # mount, yaw [rad/s], speed [m/s]

    @property
    def decay_per_s(self) -> float:
        return self.zeta * self.wn

    def _free(self, t_s: float) -> None:
        """Ring freely from ``self.t_s`` to ``t_s``."""
        if self.t_s is None:
            self.t_s = t_s
            return
        if t_s <= self.t_s:
            return
        dt = t_s - self.t_s
        k = math.exp(-self.decay_per_s * dt)
        c, s = math.cos(self.wd * dt), math.sin(self.wd * dt)
        e, de, zw = self.e, self.de, self.decay_per_s
        b = (de + zw * e) / self.wd
        self.e = k * (e * c + b * s)
        self.de = k * (-zw * (e * c + b * s) + self.wd * (-e * s + b * c))
        self.t_s = t_s

    def observe(self, t_s: float, mount_rad: float, yaw_rad: float, distance_m: float) -> None:
        """Tachos read at ``t_s``: the mount's angle, the body's yaw and the distance it drove."""
        if self._last is None:
            self._last, self.t_s = (t_s, mount_rad, yaw_rad, distance_m), t_s
            return
        t0, m0, y0, d0 = self._last
        dt = t_s - t0
        if dt < RATE_WINDOW_S:
            return
        turned = math.remainder(yaw_rad - y0, 2.0 * math.pi)
        rates = ((mount_rad - m0) / dt, turned / dt, (distance_m - d0) / dt)
        self._last = (t_s, mount_rad, yaw_rad, distance_m)
        before = self._rates or (0.0, 0.0, 0.0)
        self._rates = rates
        # The change happened somewhere in the window: kick at its middle.
        self._free(t0 + 0.5 * dt)
        self.de += -(rates[0] - before[0]) - (rates[1] - before[1]) + \
            (rates[2] - before[2]) * math.sin(mount_rad) / self.arm_m
        self._free(t_s)

    def amplitude_rad(self, t_s: float) -> float:
        """How far off the head may swing from ``t_s`` on, if nothing else moves."""
        self._free(t_s)
        b = (self.de + self.decay_per_s * self.e) / self.wd
        return math.hypot(self.e, b)

    def settle_s(self, t_s: float, tol_rad: float) -> float:
        """How long from ``t_s`` until the head swings within ``tol_rad``, if nothing moves."""
        a = self.amplitude_rad(t_s)
        return 0.0 if a <= tol_rad else math.log(a / tol_rad) / self.decay_per_s
