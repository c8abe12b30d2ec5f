"""Telemetry rates: due by the robot's time, capped by the wall clock."""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable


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


class Latest:
    """The newest of a stream of payloads, decoded only when asked for (``value``).

    A simulated arena's truth carries every cone: 8,000 on 200 x 200, ~30 ms to decode in
    Python. A listener that decoded each one at 10 Hz spent its time on payloads the next
    replaces (the viewer drew no frame at all); this keeps the bytes and decodes the newest
    once, when it is used. A payload that does not decode is dropped (``value`` keeps the
    last good one).
    """

    def __init__(self, decode: Callable[[bytes], Any]) -> None:
        self._decode = decode
        self._raw: bytes | None = None
        self._value: Any = None
        self._lock = threading.Lock()

    def post(self, payload: bytes) -> None:
        with self._lock:
            self._raw = payload

    @property
    def value(self) -> Any:
        with self._lock:
            raw, self._raw = self._raw, None
        if raw is not None:
            try:
                self._value = self._decode(raw)
            except Exception:  # a bad payload: the last good value stands
                pass
        return self._value
