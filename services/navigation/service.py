"""The navigation role: the mission, over Zenoh.

Waits for the mapping and robot roles (their liveliness tokens), fetches
the grid (a ``GridState`` query on ``map/grid``) and keeps a replica of it,
then runs the :class:`Navigator`: motion commands as queries on ``nav/cmd``,
observations and forget ticks as queries on ``map/observe`` and ``map/tick``
(answered with the resulting ``GridDelta``, applied to the replica before the
next replan). Deltas published on ``map/grid`` by others are applied too; a
gap in revisions fetches the full state again.

Outputs: ``nav/status`` (NavStatus) on every change of state, and the final
one with the outcome; liveliness token ``alive/navigation``. Exit code 0 when
the goal was reached (or the role was told to stop), 3 when not
(unreachable, or ``--max-sim-time`` passed), 1 on anything else.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import threading
import time
from pathlib import Path
from typing import Any

import msgpack

from common.bus import Bus, Inbox
from common.errors import BusError, GridnavError, MessageError
from common.grid import Heading
from common.keys import Keys
from common.logs import RateLimitedWarning
from common.mapfile import MapSpec
from common.messages import ForgetTick, GridDelta, GridState, NavStatus, Observation, decode_any
from services.mapping.grid import GridModel
from services.navigation.navigator import (NavigationError, Navigator, NavParams, NavResult)
from services.robot.commands import decode_reply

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

    def command(self, request: dict) -> dict:
        self._count += 1
        payload = msgpack.packb({**request, "id": f"{self._prefix}-{self._count}"})
        deadline = time.monotonic() + self.timeout_s
        while True:
            sent = time.monotonic()
            replies = self.bus.get(self.keys.nav_cmd, payload=payload, timeout_s=self.retry_s)
            if replies:
                break
            waited = time.monotonic() - (deadline - self.timeout_s)
            if time.monotonic() > deadline:
                raise NavigationError(f"no reply from the robot to {request.get('op')}")
            if waited > 30.0:  # a long scan in real time takes ~13 s: that is no news
                self.warn.warn("retry", "no reply from the robot to %s for %.0f s: still asking",
                               request.get("op"), waited)
            else:
                logger.debug("no reply from the robot to %s yet: asking again", request.get("op"))
            # With the robot out of reach a query ends at once: pace the retries.
            time.sleep(max(0.0, min(0.5, self.retry_s - (time.monotonic() - sent))))
        try:
            return decode_reply(replies[0])
        except MessageError as exc:
            raise NavigationError(f"bad reply from the robot: {exc}") from None


class ZenohMapLink:
    """A replica of the mapping role's grid, kept up to date."""

    def __init__(self, bus: Bus, keys: Keys, timeout_s: float = 30.0) -> None:
        self.bus, self.keys, self.timeout_s = bus, keys, timeout_s
        self._pending = Inbox()
        self.warn = RateLimitedWarning(logger)
        bus.subscribe(keys.map_grid, lambda _k, p: self._pending.post("grid", p))
        self._model = self._fetch()
        self.resyncs = 0

    def _fetch(self) -> GridModel:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            replies = self.bus.get(self.keys.map_grid, timeout_s=2.0)
            if replies:
                return GridModel.from_state(GridState.decode(replies[0]))
        raise BusError(f"the mapping role did not answer map/grid within {self.timeout_s} s")

    @property
    def model(self) -> GridModel:
        for _, payload in self._pending.drain():
            try:
                msg = decode_any(payload, GridDelta, GridState)
            except MessageError as exc:
                self.warn.warn("grid", "dropped a bad map/grid message: %s", exc)
                continue
            if isinstance(msg, GridDelta):
                self._apply(msg)
        return self._model

    def _apply(self, delta: GridDelta) -> None:
        if not self._model.apply_delta(delta):
            self.resyncs += 1
            self._model = self._fetch()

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
                                      f"{self.timeout_s} s")
            self.warn.warn("mapping_away", "the mapping role does not answer %s: retrying", key)
        self.model  # apply what others published first  # noqa: B018
        self._apply(GridDelta.decode(replies[0]))

    def observe(self, cells: list[tuple[int, int, bool]]) -> None:
        if cells:
            self._update(self.keys.map_observe,
                         Observation(cells=tuple(cells), source="sonar").encode())

    def tick(self, count: int = 1) -> None:
        self._update(self.keys.map_tick, ForgetTick(count=count).encode())


class NavigationRole:
    def __init__(self, bus: Bus, keys: Keys, spec: MapSpec, params: NavParams,
                 heading: Heading = Heading.N, wait_s: float = 30.0,
                 result_path: str | None = None,
                 wait_for: tuple[str, ...] = ("mapping", "robot")) -> None:
        self.bus, self.keys, self.spec, self.params = bus, keys, spec, params
        self.heading = heading
        self.result_path = result_path
        self.result: NavResult | None = None
        self._token = bus.liveliness_token(keys.alive("navigation"))
        self._wait_for_roles(wait_s, list(wait_for))
        self.robot = ZenohRobotLink(bus, keys)
        self.grid = ZenohMapLink(bus, keys)
        self.navigator = Navigator(self.robot, self.grid, spec.start, spec.goal, heading,
                                   spec.unknown_map, params, on_status=self._on_status)
        self.error: str | None = None

    def _wait_for_roles(self, wait_s: float, missing: list[str]) -> None:
        deadline = time.monotonic() + wait_s
        while missing:
            missing = [r for r in missing if not self.bus.alive(self.keys.alive(r), 0.5)]
            if missing and time.monotonic() > deadline:
                raise BusError(f"no {' and no '.join(missing)} role answered within {wait_s} s "
                               f"(namespace {self.keys.ns or 'none'})")

    def _status(self, nav: Navigator, state: str, outcome: str | None = None,
                detail: str | None = None) -> NavStatus:
        planned = nav.planned_path() if outcome is None else []
        return NavStatus(state=state, cell=nav.cell, heading=nav.heading.value,
                         t_s=round(nav.sim_time_s, 4), path=tuple(planned), moves=nav.moves,
                         scans=nav.scans, replans=nav.model.replans, outcome=outcome,
                         visited=tuple(nav.path) if outcome else (), start=nav.start,
                         goal=nav.goal, strategy=self.params.strategy.value, detail=detail)

    def _on_status(self, nav: Navigator, state: str) -> None:
        if state in EXIT_CODES:
            return  # the final status goes out from run(), with the outcome
        self.bus.put(self.keys.nav_status, self._status(nav, state).encode())

    def run(self, stop: threading.Event) -> int:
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
                    self.robot.command({"op": "stop"})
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
        self.bus.put(self.keys.nav_status, final.encode())
        self._write_result(final)
        logger.info("mission %s: %d moves, %d scans, %d replans, %.1f s simulated%s", outcome,
                    nav.moves, nav.scans, nav.model.replans, nav.sim_time_s,
                    f" ({detail})" if detail else "")
        if outcome == "error":
            return 1
        return EXIT_CODES[outcome]

    def _write_result(self, final: NavStatus) -> None:
        if not self.result_path:
            return
        body = {"outcome": final.outcome, "detail": final.detail, "start": list(final.start),
                "goal": list(final.goal), "moves": final.moves, "scans": final.scans,
                "replans": final.replans, "sim_time_s": final.t_s,
                "path": [list(c) for c in final.visited], "strategy": final.strategy,
                "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}
        Path(self.result_path).write_text(json.dumps(body))

    def close(self) -> None:
        self.bus.close()
