"""The guarded advance's watch: the sonar looks ahead while the robot drives into the next cell.

A cone standing in the next cell shows, at a distance along the motion
axis, as its surface: the distance to the cell's middle less the cone's
radius. Two readings in a row closer than that (plus a margin) mean a cone
arrived after the cell was seen free; one alone may be noise. Pure code:
the caller reads the sonar when :meth:`AdvanceGuard.due` says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

NO_ECHO_CM = 255


@dataclass
class AdvanceGuard:
    """Watches for a cone in the cell whose middle is at ``centre_m`` along ``axis``."""

    centre_m: float           # the next cell's middle along the motion axis [m]
    sign: float               # +1 driving towards larger coordinates, -1 towards smaller
    axis: int                 # 0: x, 1: y
    sample_s: float           # sonar reading period [s]
    margin_cm: float          # closer than a cone there plus this: a hit
    cone_radius_m: float = 0.05
    paused: bool = False      # the sonar looks elsewhere (while squaring on a line)
    hits: int = 0
    watching_since_s: float = -math.inf  # readings asked for before this are not of the way ahead
    _next_t: float = field(default=-math.inf, repr=False)

    def due(self, now_s: float) -> bool:
        return not self.paused and now_s >= self._next_t

    def resume(self, now_s: float) -> None:
        """Watch (again) from now: the next reading is due at once, and must be asked for now."""
        self.paused = False
        self._next_t = now_s
        self.watching_since_s = now_s

    def blocked(self, now_s: float, along_m: float, reading_cm: int) -> bool:
        """Judge one reading, taken with the robot at ``along_m`` on the axis; True once a cone is there."""
        self._next_t = now_s + self.sample_s
        to_centre_cm = (self.centre_m - along_m) * self.sign * 100.0
        expected_cm = to_centre_cm - 100.0 * self.cone_radius_m  # the surface of a cone there
        if reading_cm < NO_ECHO_CM and reading_cm < expected_cm + self.margin_cm:
            self.hits += 1
            return self.hits >= 2  # two readings in a row: not noise
        self.hits = 0
        return False


@dataclass
class AsideWatch:
    """A look aside while the robot drives into a cell: readings taken with the sonar pointed
    to the side (the mount settled) while the robot is within ``reach_m`` of the cell's
    middle along the axis are the side cell's; one closer than ``cone_cm`` is a cone there."""

    centre_m: float           # the cell's middle along the motion axis [m]
    axis: int                 # 0: x, 1: y
    reach_m: float            # readings this close to the middle see the side cell
    cone_cm: int              # closer than this: a cone in the side cell
    settle_rad: float         # readings count once the head rings within this
    readings: list[int] = field(default_factory=list)
    asked_s: float = -math.inf  # the last reading was asked for then

    def take(self, along_m: float, reading_cm: int) -> bool | None:
        """One reading, taken with the robot at ``along_m``: True for a cone aside, None if
        it was taken too far from the middle to count."""
        if abs(along_m - self.centre_m) > self.reach_m:
            return None
        self.readings.append(reading_cm)
        return reading_cm < self.cone_cm
