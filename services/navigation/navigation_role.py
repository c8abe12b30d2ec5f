"""The navigation role: the mission, over Zenoh.

Waits for the mapping and robot roles (their liveliness tokens), fetches
the grid and keeps a replica of it (:class:`common.grid_replica.GridReplica`),
then runs the :class:`Navigator`: motion commands as queries on ``nav/cmd``,
observations and forget ticks as queries on ``map/observe`` and ``map/tick``
(answered with the resulting ``GridDelta``, applied to the replica before the
next replan). Deltas published on ``map/grid`` by others are applied too; a
gap in revisions fetches the full state again.

Goals as a service: ``nav/goal`` (a queryable, NavGoal -> NavGoalReply)
takes a new goal while the mission runs (it replaces the current one from the
end of the move under way) or cancels the current one (the robot's command is
stopped at once). A goal is refused, with a reason, when it is outside the
map, on a known cone, unreachable on the map as known, or within ``GOAL_MIN_INTERVAL_S`` of the last accepted one (a
flood). The mapping role computes the field towards an accepted goal
(``map/goal``); for a robot of a fleet the coordinator plans the fleet again
(``fleet/goal``), which may refuse it too (no plan, or another robot's goal),
and a fleet's robot cannot cancel (it holds cells the others wait for). With ``--stay`` the role waits
for the next goal after reaching one (state ``idle``) until it is stopped.

Outputs: ``nav/status`` (NavStatus) on every change of state, and the final
one with the outcome and the cells visited; liveliness token
``alive/navigation`` while it runs. Exit code 0 when the goal was reached (or
the role was told to stop), 3 when not (unreachable, cancelled, or
``--max-sim-time`` passed), 1 on anything else.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
import threading
import time
from typing import Any

from common.bus import Bus, Inbox, Request
from common.cells import Heading, in_bounds
from common.errors import GridnavError, MessageError
from common.grid_model import GridModel
from common.grid_replica import GridReplica
from common.keys import Keys
from common.lifecycle import wait_for_roles
from common.logs import RateLimitedWarning
from common.mapfile import MapSpec
from common.messages import FleetGoal, FleetGrant, FleetStep, ForgetTick, GridDelta, GridState, \
    NavGoal, NavGoalReply, NavOp, NavReply, NavRequest, NavStatus, Observation
from common.wavefront import Wavefront
from services.navigation.navigator import NavigationError, Navigator, NavParams, NavResult

logger = logging.getLogger(__name__)

# On the way out, the robot's reply to a stop is waited for this long, not the link's 15
# minutes: with its router gone (a test's, after the test) a stopped role had run on for good.
EXIT_STOP_S = 5.0
EXIT_CODES = {"reached": 0, "stopped": 0, "unreachable": 3, "timeout": 3, "cancelled": 3}
GOAL_MIN_INTERVAL_S = 0.25  # a goal sooner than this after the last accepted one is refused
IDLE_WAIT_S = 0.5  # a fleet's idle robot waits this much robot time a command


class RequestIds:
    """Ids unique to this process and session, for requests a retry may repeat (the
    receiver answers a repeated id as it did the first time). ``next()`` is atomic: the
    mission and a cancel may both send."""

    def __init__(self) -> None:
        self._prefix = f"{os.getpid()}-{time.monotonic_ns()}"
        self._count = itertools.count(1)

    def next(self) -> str:
        return f"{self._prefix}-{next(self._count)}"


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
        self._ids = RequestIds()
        self.warn = RateLimitedWarning(logger)

    def command(self, request: NavRequest, timeout_s: float | None = None) -> NavReply:
        """The robot's reply; NavigationError after ``timeout_s`` (default: the link's)."""
        op = request.op.value
        payload = dataclasses.replace(request, id=self._ids.next()).encode()
        began = time.monotonic()
        deadline = began + (self.timeout_s if timeout_s is None else timeout_s)
        while True:
            sent = time.monotonic()
            replies = self.bus.get(self.keys.nav_cmd, payload=payload,
                                   timeout_s=max(0.05, min(self.retry_s, deadline - sent)))
            if replies:
                break
            waited = time.monotonic() - began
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
        self._ids = RequestIds()  # a retried update is answered, not applied, again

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
                         Observation(cells=tuple(cells), source="sonar",
                                     id=self._ids.next()).encode())

    def tick(self, count: int = 1) -> None:
        self._update(self.keys.map_tick, ForgetTick(count=count, id=self._ids.next()).encode())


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
                 wait_for: tuple[str, ...] = ("mapping", "robot"), fleet: bool = False,
                 stay: bool = False) -> None:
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
        self.fleet, self.stay = fleet, stay
        self.warn = RateLimitedWarning(logger)
        self.goals = Inbox(maxsize=1000)
        self._last_goal = -float("inf")  # monotonic time of the last accepted goal
        self._idle = threading.Event()   # set while a --stay robot waits for a goal
        self._wake = threading.Event()   # a goal for the waiting robot
        bus.queryable(keys.nav_goal, lambda req: self.goals.post("goal", req))

    # --- goals as a service -----------------------------------------------------------

    def _answer_goal(self, req: Request, reply: NavGoalReply) -> None:
        try:
            req.reply(reply.encode())
        finally:
            req.finish()

    def _refuse(self, req: Request, reason: str, detail: str,
                goal: tuple[int, int] | None = None) -> None:
        self.warn.warn(f"goal_{reason}", "refused a goal %s: %s (%s)", goal, reason, detail)
        self._answer_goal(req, NavGoalReply(accepted=False, goal=goal, reason=reason,
                                            detail=detail))

    def on_goal(self, req: Request) -> None:
        """One nav/goal request: accepted (and sent to the mapping role) or refused."""
        try:
            goal = NavGoal.decode(req.payload or b"")
        except MessageError as exc:
            self._refuse(req, "bad_request", str(exc))
            return
        nav = self.navigator
        if goal.op == "check":  # may this asker set goals? (the router's ACL let it ask)
            self._answer_goal(req, NavGoalReply(accepted=True, goal=nav.goal, reason="check"))
            return
        if goal.op == "cancel" and self.fleet:
            self._refuse(req, "fleet", "a robot of a fleet holds cells the others wait for: "
                                       "give it a goal where it is instead")
            return
        if goal.op == "cancel":
            if self._idle.is_set():
                self._refuse(req, "no_goal", "the robot is waiting for a goal")
                return
            nav.cancel()
            try:
                self.robot.command(NavRequest(op=NavOp.STOP))  # the running command ends now
            except NavigationError as exc:
                logger.warning("cancel: could not stop the robot: %s", exc)
            logger.info("goal %s cancelled (by %s)", nav.goal, goal.source or "?")
            self._answer_goal(req, NavGoalReply(accepted=True, goal=nav.goal))
            return
        if goal.op != "go" or goal.to is None:
            self._refuse(req, "bad_request", f"op {goal.op!r}: go with a cell, or cancel")
            return
        cell = (int(goal.to[0]), int(goal.to[1]))
        if time.monotonic() - self._last_goal < GOAL_MIN_INTERVAL_S:
            self._refuse(req, "too_often", f"at most one goal per {GOAL_MIN_INTERVAL_S:g} s", cell)
            return
        model = self.replica.model
        if model is None:
            self._refuse(req, "busy", "no map yet", cell)
            return
        if not in_bounds(cell, model.rows, model.cols):
            self._refuse(req, "outside", f"the map is {model.cols} x {model.rows}", cell)
            return
        blocked = model.wavefront.blocked
        if blocked[cell[1], cell[0]]:
            self._refuse(req, "on_cone", "a cone is known there", cell)
            return
        field = Wavefront(blocked, cell).field
        if int(field[nav.cell[1], nav.cell[0]]) >= model.rows * model.cols:
            self._refuse(req, "unreachable", f"no way from {nav.cell} on the map as known", cell)
            return
        if self.fleet:
            self._fleet_goal(req, cell, goal.source)
            return
        replies = self.bus.get(self.keys.map_goal, timeout_s=5.0,
                               payload=NavGoal(op="go", to=cell, source=goal.source).encode())
        try:
            self.replica.apply(GridState.decode(replies[0]), replace=True)
        except (IndexError, MessageError) as exc:
            self._refuse(req, "busy", f"the mapping role did not take the goal ({exc})", cell)
            return
        self._take_goal(cell, goal.source)
        self._answer_goal(req, NavGoalReply(accepted=True, goal=cell))

    def _take_goal(self, cell: tuple[int, int], source: str) -> None:
        """The goal accepted (the map's field, or the fleet's plan, points to it now)."""
        self.navigator.set_goal(cell)
        self._last_goal = time.monotonic()
        logger.info("new goal %s (from %s)", cell, source or "?")
        self._wake.set()

    def _fleet_goal(self, req: Request, cell: tuple[int, int], source: str) -> None:
        """A fleet's robot: the coordinator plans the fleet again with the new goal, or says
        why not."""
        replies = self.bus.get(self.keys.fleet_goal, timeout_s=30.0, payload=FleetGoal(
            robot=self.keys.robot, to=cell, source=source).encode())
        try:
            reply = NavGoalReply.decode(replies[0])
        except (IndexError, MessageError) as exc:
            self._refuse(req, "busy", f"the fleet's coordinator did not answer ({exc})", cell)
            return
        if reply.accepted:
            self._take_goal(cell, source)
        else:
            self.warn.warn(f"goal_{reply.reason}", "the coordinator refused goal %s: %s (%s)",
                           cell, reply.reason, reply.detail)
        self._answer_goal(req, reply)

    def _serve_goals(self) -> None:
        for _, req in self.goals.drain():
            try:
                self.on_goal(req)
            except Exception:  # a bad request must not take the mission down
                logger.exception("a nav/goal request failed")

    def _status(self, nav: Navigator, state: str, outcome: str | None = None,
                detail: str | None = None) -> NavStatus:
        planned = nav.planned_path() if outcome is None else []
        grid = self.replica.model  # as last known: a status never waits for the mapping role
        distance = -1
        if grid is not None and grid.goal == nav.goal:
            d = int(grid.field[nav.cell[1], nav.cell[0]])
            distance = d if d < grid.rows * grid.cols else -1
        return NavStatus(distance=distance, state=state, cell=nav.cell, heading=nav.heading.value,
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
                while True:
                    box.pop("result", None)
                    self._wake.clear()  # a goal from now on wakes the wait after this run
                    box["result"] = result = self.navigator.run(stop.is_set)
                    if not self.stay or stop.is_set():
                        break
                    self._wait_for_goal(result.reason, stop)
                    if stop.is_set():
                        break
            except (NavigationError, GridnavError) as exc:
                box["error"] = str(exc)
            except Exception as exc:  # reported, then the role ends with exit 1
                logger.exception("the mission failed")
                box["error"] = f"{type(exc).__name__}: {exc}"

        worker = threading.Thread(target=mission, name="mission", daemon=True)
        worker.start()
        while worker.is_alive():
            self._serve_goals()
            if stop.wait(0.05):
                # Cancel what the robot is doing now: the mission's pending
                # command then returns with 'stopped'.
                try:
                    self.robot.command(NavRequest(op=NavOp.STOP), timeout_s=EXIT_STOP_S)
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

    def _wait_for_goal(self, reason: str, stop: threading.Event) -> None:
        """--stay: the goal's end in nav/status, then idle until a new goal or a stop."""
        nav = self.navigator
        logger.info("goal %s: %s; waiting for the next goal", nav.goal, reason)
        self._idle.set()
        self.bus.put(self.keys.nav_status, self._status(nav, reason).encode(), lossless=True)
        self.bus.put(self.keys.nav_status, self._status(nav, "idle").encode(), lossless=True)
        while not self._wake.wait(0.05 if self.fleet else 0.1):
            if stop.is_set():
                break
            if self.fleet:
                # Robot time passes by the robot's commands: on a fleet's one clock, a robot
                # waiting in wall time only would hold the others' time up (speed 0).
                try:
                    self.robot.command(NavRequest(op=NavOp.WAIT, settle_s=IDLE_WAIT_S))
                except NavigationError:
                    pass
        self._idle.clear()

    def close(self) -> None:
        self.bus.close()
