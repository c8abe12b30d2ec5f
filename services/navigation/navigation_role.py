"""The navigation role: the mission, over Zenoh.

Waits for the mapping and robot roles (their liveliness tokens), fetches
the grid and keeps a replica of it (:class:`common.grid_replica.GridReplica`),
then runs the :class:`Navigator`: motion commands as queries on ``nav/cmd``,
observations and forget ticks as queries on ``map/observe`` and ``map/tick``
(answered with the resulting ``GridDelta``, applied to the replica before the
next replan). Deltas published on ``map/grid`` by others are applied too; a
gap in revisions fetches the full state again.

Outputs: ``nav/status`` (NavStatus) on every change of state, and the final
one with the outcome and the cells visited; liveliness token
``alive/navigation`` while it runs. Exit code 0 when the goal was reached (or
the role was told to stop), 3 when not (unreachable, or ``--max-sim-time``
passed), 1 on anything else.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import threading
import time
from typing import Any

from common.bus import Bus
from common.cells import Heading
from common.errors import GridnavError, MessageError
from common.grid_model import GridModel
from common.grid_replica import GridReplica
from common.keys import Keys
from common.lifecycle import wait_for_roles
from common.logs import RateLimitedWarning
from common.mapfile import MapSpec
from common.messages import FleetGrant, FleetStep, ForgetTick, GridDelta, NavOp, NavReply, \
    NavRequest, NavStatus, Observation
from services.navigation.navigator import NavigationError, Navigator, NavParams, NavResult

logger = logging.getLogger(__name__)

EXIT_CODES = {"reached": 0, "stopped": 0, "unreachable": 3, "timeout": 3}


class ZenohRobotLink:
    """nav/cmd over Zenoh, with retries that cannot run a command twice.

    Every command carries an id; without a reply within ``retry_s`` (a
    link that broke, a robot that restarted its session) the same request
    is sent again. The robot answers a finished id from its memory and
    attaches a repeated one to the command still running, so a retry never
    moves the robot twice.
    """

    def __init__(self, bus: Bus, keys: Keys, timeout_s: float = 900.0,
                 retry_s: float = 5.0) -> None:
        self.bus, self.keys, self.timeout_s, self.retry_s = bus, keys, timeout_s, retry_s
        self._prefix = f"{os.getpid()}-{time.monotonic_ns()}"
        self._count = 0
        self.warn = RateLimitedWarning(logger)

    def command(self, request: NavRequest) -> NavReply:
        self._count += 1
        op = request.op.value
        payload = dataclasses.replace(request, id=f"{self._prefix}-{self._count}").encode()
        deadline = time.monotonic() + self.timeout_s
        while True:
            sent = time.monotonic()
            replies = self.bus.get(self.keys.nav_cmd, payload=payload, timeout_s=self.retry_s)
            if replies:
                break
            waited = time.monotonic() - (deadline - self.timeout_s)
            if time.monotonic() > deadline:
                raise NavigationError(f"no reply from the robot to {op}")
            if waited > 30.0:  # a long scan in real time takes ~13 s: that is no news
                self.warn.warn("retry", "no reply from the robot to %s for %.0f s: still asking",
                               op, waited)
            else:
                logger.debug("no reply from the robot to %s yet: asking again", op)
            # With the robot out of reach a query ends at once: pace the retries.
            time.sleep(max(0.0, min(0.5, self.retry_s - (time.monotonic() - sent))))
        try:
            return NavReply.decode(replies[0])
        except MessageError as exc:
            raise NavigationError(f"bad reply from the robot: {exc}") from None


class ZenohMapLink:
    """The mapping role, as the navigator sees it: a replica, observations and ticks as queries."""

    def __init__(self, replica: GridReplica, timeout_s: float = 30.0) -> None:
        self.replica, self.timeout_s = replica, timeout_s
        self.bus, self.keys = replica.bus, replica.keys
        self.warn = RateLimitedWarning(logger)

    @property
    def model(self) -> GridModel:
        self.replica.update(lambda exc: self.warn.warn("grid", "dropped a bad map/grid message: %s",
                                                       exc))
        return self.replica.sync(self.timeout_s)

    def _update(self, key: str, payload: bytes) -> None:
        # Retried while the mapping role is away (restarting): it answers again,
        # or the mission ends after timeout_s.
        deadline = time.monotonic() + self.timeout_s
        while True:
            replies = self.bus.get(key, payload=payload, timeout_s=2.0)
            if replies:
                break
            if time.monotonic() > deadline:
                raise NavigationError(f"the mapping role did not answer {key} for "
                                      f"{self.timeout_s:g} s")
            self.warn.warn("mapping_away", "the mapping role does not answer %s: retrying", key)
        self.model  # apply what others published first  # noqa: B018
        self.replica.apply(GridDelta.decode(replies[0]))
        self.replica.sync(self.timeout_s)

    def observe(self, cells: list[tuple[int, int, bool]]) -> None:
        if cells:
            self._update(self.keys.map_observe,
                         Observation(cells=tuple(cells), source="sonar").encode())

    def tick(self, count: int = 1) -> None:
        self._update(self.keys.map_tick, ForgetTick(count=count).encode())


class ZenohFleetLink:
    """The fleet's coordinator, as one robot's navigator sees it: ``fleet/step`` queries."""

    def __init__(self, bus: Bus, keys: Keys, timeout_s: float = 60.0) -> None:
        self.bus, self.keys, self.timeout_s = bus, keys, timeout_s
        self.warn = RateLimitedWarning(logger)

    def step(self, cell: tuple[int, int], blocked: tuple[int, int] | None = None) -> FleetGrant:
        payload = FleetStep(robot=self.keys.robot, cell=cell, blocked=blocked).encode()
        deadline = time.monotonic() + self.timeout_s
        while True:
            replies = self.bus.get(self.keys.fleet_step, payload=payload, timeout_s=2.0)
            if replies:
                try:
                    return FleetGrant.decode(replies[0])
                except MessageError as exc:
                    raise NavigationError(f"bad reply from the coordinator: {exc}") from None
            if time.monotonic() > deadline:
                raise NavigationError(f"the fleet's coordinator did not answer for "
                                      f"{self.timeout_s:g} s")
            self.warn.warn("away", "the fleet's coordinator does not answer: retrying")
            time.sleep(0.2)


class NavigationRole:
    """Runs the mission for ``spec`` against the robot and mapping roles on the bus."""

    def __init__(self, bus: Bus, keys: Keys, spec: MapSpec, params: NavParams,
                 heading: Heading = Heading.N, wait_s: float = 30.0,
                 wait_for: tuple[str, ...] = ("mapping", "robot"), fleet: bool = False) -> None:
        self.bus, self.keys, self.spec, self.params = bus, keys, spec, params
        self.heading = heading
        self.wait_s = wait_s
        self.wait_for = wait_for
        self.replica = GridReplica(bus, keys)
        self.replica.follow()
        self.robot = ZenohRobotLink(bus, keys)
        self.grid = ZenohMapLink(self.replica)
        self.navigator = Navigator(self.robot, self.grid, spec.start, spec.goal, heading,
                                   spec.unknown_map, params, on_status=self._on_status,
                                   fleet=ZenohFleetLink(bus, keys) if fleet else None)
        self._token: object | None = None  # alive/navigation, while it runs

    def _status(self, nav: Navigator, state: str, outcome: str | None = None,
                detail: str | None = None) -> NavStatus:
        planned = nav.planned_path() if outcome is None else []
        grid = self.replica.model  # as last known: a status never waits for the mapping role
        return NavStatus(state=state, cell=nav.cell, heading=nav.heading.value,
                         t_s=round(nav.sim_time_s, 4), path=tuple(planned), moves=nav.moves,
                         scans=nav.scans, replans=grid.replans if grid is not None else 0,
                         outcome=outcome, visited=tuple(nav.path) if outcome else (),
                         start=nav.start, goal=nav.goal, strategy=self.params.strategy.value,
                         detail=detail)

    def _on_status(self, nav: Navigator, state: str) -> None:
        if state in EXIT_CODES:
            return  # the final status goes out from run(), with the outcome
        self.bus.put(self.keys.nav_status, self._status(nav, state).encode(), lossless=True)

    def run(self, stop: threading.Event) -> int:
        self._token = self.bus.liveliness_token(self.keys.alive("navigation"))
        if not wait_for_roles(self.bus, self.keys, self.wait_for, self.wait_s, stop):
            return 0
        self.replica.sync(self.wait_s)
        box: dict[str, Any] = {}

        def mission() -> None:
            try:
                box["result"] = self.navigator.run(stop.is_set)
            except (NavigationError, GridnavError) as exc:
                box["error"] = str(exc)
            except Exception as exc:  # reported, then the role ends with exit 1
                logger.exception("the mission failed")
                box["error"] = f"{type(exc).__name__}: {exc}"

        worker = threading.Thread(target=mission, name="mission", daemon=True)
        worker.start()
        while worker.is_alive():
            if stop.wait(0.1):
                # Cancel what the robot is doing now: the mission's pending
                # command then returns with 'stopped'.
                try:
                    self.robot.command(NavRequest(op=NavOp.STOP))
                except NavigationError:
                    pass
                worker.join(10)
                break
        nav = self.navigator
        if "result" in box:
            result: NavResult = box["result"]
            outcome, detail = result.reason, None
        elif stop.is_set():
            outcome, detail = "stopped", "stopped by a signal"
        else:
            outcome, detail = "error", box.get("error", "the mission thread did not finish")
        final = self._status(nav, outcome, outcome=outcome, detail=detail)
        self.bus.put(self.keys.nav_status, final.encode(), lossless=True)
        logger.info("mission %s: %d moves, %d scans, %d replans, %.1f s simulated%s", outcome,
                    nav.moves, nav.scans, final.replans, nav.sim_time_s,
                    f" ({detail})" if detail else "")
        if outcome == "error":
            return 1
        return EXIT_CODES[outcome]

    def close(self) -> None:
        self.bus.close()
