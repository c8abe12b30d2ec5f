"""Every simulated robot of a fleet in one process, on one arena and one clock (``gridnav robot --arena``).

Each robot is a :class:`RobotRole` of its own, its keys under its name, as
when each runs as its own process beside its own brick; here their bodies
share one :class:`common.simworld.arena.Arena` (each robot's sonar sees the
others, contacts are recorded) and one loop steps them all, period by
period, in the file's order.

Time: ``speed`` X > 0 runs the arena at X times the wall clock. ``speed`` 0
runs it as fast as possible, and it passes only while every robot whose
navigation role is up has a command running (a waiting robot runs a
``wait``): between two commands a navigation role decides, and the clock
waits for it. Replies of commands that end in the same period go out one
robot at a time, in the file's order, each once that robot's next command
has come (or its navigation is gone), and the clock starts once every
robot's navigation role is up: what one robot tells the fleet's
coordinator before its next command is known before the next robot asks.
So at ``speed`` 0 a fleet's run is the same for the same seed, however fast
its processes talk.
"""

from __future__ import annotations

import logging
import threading
import time

from services.robot.robot_role import RobotRole

logger = logging.getLogger(__name__)

RELEASE_WAIT_S = 10.0  # wall seconds a released robot has to send its next command
START_WAIT_S = 60.0    # wall seconds every robot's navigation role has to come up
IDLE_WAIT_S = 0.05     # wall seconds at most between two looks while the clock waits


class ArenaHost:
    """Steps ``roles`` (one per robot, their hardware bodies of one arena) on one clock."""

    def __init__(self, roles: list[RobotRole], speed: float) -> None:
        self.roles, self.speed = roles, speed
        self._wake = threading.Event()  # something came in for one of the robots
        for role in roles:
            role.hold_replies = speed == 0
            role.inbox.wake = self._wake
        self._released: RobotRole | None = None  # its next command is awaited
        self._released_at = 0.0
        self._started = time.monotonic()  # when the clock began to wait for every robot
        self._warned_start = False
        self.looks = 0  # times the clock was held (speed 0)

    def run(self, stop: threading.Event) -> int:
        for role in self.roles:
            if not role.open(stop):
                return 0
        self._started = time.monotonic()
        first = self.roles[0].hw
        wall0, t0 = time.monotonic(), first.now()
        try:
            while not stop.is_set():
                self._wake.clear()
                for role in self.roles:
                    role.take_inputs()
                if self.speed == 0 and not self._may_step():
                    self.looks += 1
                    for role in self.roles:
                        role.publish()
                    self._wake.wait(IDLE_WAIT_S)
                    continue
                for role in self.roles:
                    role.step()
                if self.speed > 0:
                    ahead = wall0 + (first.now() - t0) / self.speed - time.monotonic()
                    if ahead > 0:
                        stop.wait(ahead)
        finally:
            for role in self.roles:
                role.shut_down()
        return 0

    def _may_step(self) -> bool:
        """At speed 0: whether the clock may move on now (releasing held replies meanwhile)."""
        released = self._released
        if released is not None:
            if not released.active() and released.navigation_up and \
                    time.monotonic() - self._released_at < RELEASE_WAIT_S:
                return False  # its navigation has not sent the next command yet
            if not released.active() and released.navigation_up:
                logger.warning("robot %s sent no command for %.0f s: the clock goes on",
                               released.keys.robot, RELEASE_WAIT_S)
            self._released = None
        for role in self.roles:
            if role.held:
                role.release()
                self._released, self._released_at = role, time.monotonic()
                return False
        missing = [r.keys.robot for r in self.roles if not r.navigation_seen]
        if missing and time.monotonic() - self._started < START_WAIT_S:
            return False  # the clock starts with every robot
        if missing and not self._warned_start:
            self._warned_start = True
            logger.warning("no navigation role for %s after %.0f s: the clock goes on without",
                           ", ".join(missing), START_WAIT_S)
        up = [r for r in self.roles if r.navigation_up]
        return bool(up) and all(r.active() for r in up)

    def close(self) -> None:
        for role in self.roles:
            role.hw.close()
        self.roles[0].bus.close()
