"""Clocks: the wall clock, and a clock that follows the robot's time.

Time is the robot role's: its hardware's ``now()`` (the simulator's clock, or
the wall clock beside a real brick) runs the primitives and stamps the
telemetry and every ``nav/cmd`` reply. Other roles follow it: a
:class:`FollowingClock` advanced by ``sim/clock`` (see :func:`follow_sim_clock`)
or by message stamps, so they run on simulated time, which may be faster than
the wall (as ROS's ``use_sim_time``). Timeouts on the network stay on the wall.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock's epoch."""

    def sleep(self, duration_s: float, stop: threading.Event | None = None) -> bool:
        """Wait ``duration_s`` of this clock's time; False if ``stop`` was set first."""

    def wait_until(self, t_s: float, stop: threading.Event | None = None) -> bool:
        """Wait until ``now() >= t_s``; False if ``stop`` was set first."""


class WallClock:
    """Monotonic wall time."""

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def sleep(self, duration_s: float, stop: threading.Event | None = None) -> bool:
        if stop is None:
            time.sleep(max(0.0, duration_s))
            return True
        return not stop.wait(max(0.0, duration_s))

    def wait_until(self, t_s: float, stop: threading.Event | None = None) -> bool:
        return self.sleep(t_s - self.now(), stop)


class FollowingClock:
    """Another's time (the robot's), advanced by :meth:`advance` from its messages.

    Waits end when simulated time reaches their target. ``stall_timeout_s`` of
    wall time without an update raises :class:`ClockStalled`, so a role whose
    simulator died does not hang forever.
    """

    def __init__(self, stall_timeout_s: float = 30.0) -> None:
        self._t = 0.0
        self._started = False
        self._cond = threading.Condition()
        self._stall_timeout_s = stall_timeout_s

    @property
    def started(self) -> bool:
        return self._started

    def advance(self, t_s: float) -> None:
        """Set the time (never backwards) and wake the waiters."""
        with self._cond:
            if t_s > self._t or not self._started:
                self._t = max(self._t, t_s)
                self._started = True
                self._cond.notify_all()

    def now(self) -> float:
        with self._cond:
            return self._t

    def sleep(self, duration_s: float, stop: threading.Event | None = None) -> bool:
        return self.wait_until(self.now() + max(0.0, duration_s), stop)

    def wait_until(self, t_s: float, stop: threading.Event | None = None) -> bool:
        with self._cond:
            last = self._t
            deadline = time.monotonic() + self._stall_timeout_s
            while self._t < t_s:
                if stop is not None and stop.is_set():
                    return False
                self._cond.wait(0.05)
                if self._t != last:
                    last = self._t
                    deadline = time.monotonic() + self._stall_timeout_s
                elif time.monotonic() > deadline:
                    raise ClockStalled(f"simulated time stuck at {self._t:.3f} s")
            return True


class ClockStalled(RuntimeError):
    """The simulated clock stopped advancing."""


def follow_sim_clock(bus: "BusLike", key: str, clock: FollowingClock,
                     on_bad: "Callable[[Exception], None] | None" = None) -> object:
    """Subscribe ``key`` (``sim/clock``) on ``bus`` and advance ``clock`` from it.

    Bad messages go to ``on_bad`` (a role's rate-limited warning) and change
    nothing. Returns the subscription.
    """
    from common.errors import MessageError
    from common.messages import SimClock

    def on_sample(_key: str, payload: bytes) -> None:
        try:
            clock.advance(SimClock.decode(payload).t_s)
        except MessageError as exc:
            if on_bad is not None:
                on_bad(exc)

    return bus.subscribe(key, on_sample)


class BusLike(Protocol):
    def subscribe(self, key: str, callback: "Callable[[str, bytes], None]") -> object: ...
