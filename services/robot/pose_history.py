"""Where the robot was: its recent estimated poses, by the time of the tachos they came from.

A reading from a brick over Bluetooth was taken a round trip ago (~0.1 s);
at 0.25 m/s the robot has moved 2.5 cm since, more than a white line is
wide. So the primitives place each reading on the robot's path at the time
it was taken, and a fix made from it (the line's position, the heading) is
carried forward to now. Pure code.
"""

from __future__ import annotations

import math
from collections import deque
from itertools import pairwise
from dataclasses import dataclass, replace
from typing import Callable

from services.robot.odometry import wrap_rad

AHEAD_S = 0.5  # a pose asked for after the newest is carried on this far at most [s]


@dataclass(frozen=True)
class Pose:
    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    turned_rad: float = 0.0   # the odometry calibration's running totals then
    driven_m: float = 0.0
    tachos_deg: tuple[float, float] | None = None  # the wheels' tachos it came from


class PoseHistory:
    """The last ``keep_s`` of poses; :meth:`at` interpolates between them."""

    def __init__(self, keep_s: float = 3.0) -> None:
        self.keep_s = keep_s
        # Poses are kept less the fixes made before they came (dx, dy, dyaw), so that a fix
        # moves every pose kept so far at once, however many there are.
        self._poses: deque[Pose] = deque()
        self._fixed = (0.0, 0.0, 0.0)

    def add(self, pose: Pose) -> None:
        dx, dy, dyaw = self._fixed
        kept = pose if not (dx or dy or dyaw) else \
            Pose(pose.t_s, pose.x_m - dx, pose.y_m - dy, wrap_rad(pose.yaw_rad - dyaw),
                 pose.turned_rad, pose.driven_m, pose.tachos_deg)
        if self._poses and pose.t_s <= self._poses[-1].t_s:
            self._poses[-1] = replace(kept, t_s=self._poses[-1].t_s)  # the same tachos: now
            return
        self._poses.append(kept)
        while self._poses[0].t_s < pose.t_s - self.keep_s:
            self._poses.popleft()

    def at(self, t_s: float) -> Pose:
        """The pose at ``t_s``: interpolated; the oldest one before what is kept; after the
        newest, carried on along the last two for up to ``AHEAD_S`` (a reading taken after
        the tachos the newest came from: over Bluetooth they may be a third of a second
        older, and the robot has gone on meanwhile)."""
        poses = self._poses
        if not poses:
            raise LookupError("no pose yet")
        if t_s >= poses[-1].t_s:
            if len(poses) < 2 or t_s == poses[-1].t_s:
                return self._as_fixed(poses[-1])
            a, b = poses[-2], poses[-1]
            f = 1.0 + min(t_s - b.t_s, AHEAD_S) / (b.t_s - a.t_s)
        elif t_s <= poses[0].t_s:
            return self._as_fixed(poses[0])
        else:
            hi = len(poses) - 1
            while poses[hi - 1].t_s > t_s:  # the newest entries are the ones asked for
                hi -= 1
            a, b = poses[hi - 1], poses[hi]
            f = (t_s - a.t_s) / (b.t_s - a.t_s)
        return self._as_fixed(_between(a, b, f, t_s))

    def at_tachos(self, left_deg: float, right_deg: float,
                  step: Callable[[float, float], tuple[float, float]]) -> Pose | None:
        """The pose at which the wheels' tachos were these: the newest two kept poses whose
        tachos bracket both, interpolated by the share of the wheels' travel between them;
        where none do (the wheels turned back between two), the pose nearest in tachos
        carried on by ``step`` (odometry's: the wheels' turns [deg] to the axle's way [m]
        and the heading's [rad]). None: no pose with tachos kept."""
        kept = [(p, p.tachos_deg) for p in self._poses if p.tachos_deg is not None]
        at = (left_deg, right_deg)
        for (a, (la, ra)), (b, (lb, rb)) in zip(reversed(kept[:-1]), reversed(kept[1:])):
            if min(la, lb) <= left_deg <= max(la, lb) and min(ra, rb) <= right_deg <= max(ra, rb):
                span = abs(lb - la) + abs(rb - ra)
                f = 0.0 if span == 0 else (abs(left_deg - la) + abs(right_deg - ra)) / span
                return self._as_fixed(_between(a, b, f, a.t_s + f * (b.t_s - a.t_s), at))
        if not kept:
            return None
        near, _ = min(reversed(kept), key=lambda pt: abs(pt[1][0] - left_deg) +
                      abs(pt[1][1] - right_deg))
        return self._as_fixed(carried(near, left_deg, right_deg, step))

    def widest_turn_rad(self, t0_s: float, t1_s: float) -> float:
        """The most the heading turned between two poses kept one after the other, from the
        one at or before ``t0_s`` to the one at or after ``t1_s``: how coarsely the tachos
        show a turn in that span (a reading between two is placed by interpolation)."""
        widest = 0.0
        for a, b in pairwise(self._poses):
            if b.t_s >= t0_s and a.t_s <= t1_s:
                widest = max(widest, abs(wrap_rad(b.yaw_rad - a.yaw_rad)))
        return widest

    def _as_fixed(self, kept: Pose) -> Pose:
        dx, dy, dyaw = self._fixed
        return replace(kept, x_m=kept.x_m + dx, y_m=kept.y_m + dy,
                       yaw_rad=wrap_rad(kept.yaw_rad + dyaw))

    def shift(self, dx_m: float = 0.0, dy_m: float = 0.0, dyaw_rad: float = 0.0) -> None:
        """A fix moved the estimate: the poses before it move with it."""
        dx, dy, dyaw = self._fixed
        self._fixed = (dx + dx_m, dy + dy_m, dyaw + dyaw_rad)


def _between(a: Pose, b: Pose, f: float, t_s: float,
             tachos_deg: tuple[float, float] | None = None) -> Pose:
    """The pose ``f`` of the way from ``a`` to ``b`` (0..1, or past 1 to carry on), at ``t_s``."""
    return Pose(t_s, a.x_m + f * (b.x_m - a.x_m), a.y_m + f * (b.y_m - a.y_m),
                a.yaw_rad + f * wrap_rad(b.yaw_rad - a.yaw_rad),
                a.turned_rad + f * (b.turned_rad - a.turned_rad),
                a.driven_m + f * (b.driven_m - a.driven_m), tachos_deg)


def carried(pose: Pose, left_deg: float, right_deg: float,
            step: Callable[[float, float], tuple[float, float]]) -> Pose:
    """``pose`` (which has tachos) carried on by odometry's ``step`` to the wheels' tachos
    ``left_deg``, ``right_deg``: the axle along the mid-way heading, in one step."""
    assert pose.tachos_deg is not None
    d, d_yaw = step(left_deg - pose.tachos_deg[0], right_deg - pose.tachos_deg[1])
    mid = pose.yaw_rad + 0.5 * d_yaw
    return Pose(pose.t_s, pose.x_m + d * math.cos(mid), pose.y_m + d * math.sin(mid),
                wrap_rad(pose.yaw_rad + d_yaw), pose.turned_rad + d_yaw, pose.driven_m + d,
                (left_deg, right_deg))


def along(pose: Pose, axis: int) -> float:
    """The pose's coordinate on ``axis`` (0: x, 1: y) [m]."""
    return pose.x_m if axis == 0 else pose.y_m
