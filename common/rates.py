"""Telemetry rates: due by the robot's time, capped by the wall clock."""

from __future__ import annotations

import math
import time


class Throttle:
    """Due every ``period_s`` of robot time, but at most once per ``min_wall_s`` of wall time."""

    def __init__(self, period_s: float, min_wall_s: float) -> None:
        self.period_s = period_s
        self.min_wall_s = min_wall_s
        self._next_t = -math.inf
        self._last_wall = -math.inf

    def due(self, t_s: float) -> bool:
        wall = time.monotonic()
        if t_s >= self._next_t and wall - self._last_wall >= self.min_wall_s:
            self._next_t = t_s + self.period_s
            self._last_wall = wall
            return True
        return False
