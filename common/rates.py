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


class TruthPacer:
    """When a simulated world's ``sim/truth`` goes out: every 0.1 s of its time (at most 20
    times a wall second), and at once, lossless, when it has news a report counts: a fault (a
    cone or another robot touched) or a cell the body entered (a fleet's timeline)."""

    def __init__(self) -> None:
        self._throttle = Throttle(0.1, 0.05)
        self._faults = 0
        self._cell: tuple[int, int] | None = None

    def due(self, faults: int, cell: tuple[int, int], t_s: float,
            force: bool = False) -> tuple[bool, bool]:
        """(send now, lossless) for a world with ``faults`` recorded, its body in ``cell``."""
        news = force or faults > self._faults or cell != self._cell
        if news or self._throttle.due(t_s):
            self._faults, self._cell = faults, cell
            return True, news
        return False, False
