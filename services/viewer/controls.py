"""What the operator's page may do (``gridnav viewer --serve PORT --control``), each request
checked here, on the server, before anything moves.

- ``goal`` {robot, x, y}: a ``nav/goal`` request for that robot; the reply as it came
  (accepted, or the reason it was refused).
- ``cone`` {x, y}: a cone put in the simulated arena's cell, or taken out if one is there
  (``sim/cone`` on a simulated robot; a real brick's robot role refuses it). On a map the
  robots know in advance the mapping role is told too (a known map's robot does not look).
- ``teleop`` {robot, v, w}: one ``nxt/cmd_vel`` (the robot's teleop override; the page sends
  them while a key or a button is held).
- ``stop``: every robot at once: a lone robot's goal cancelled, a fleet held (each robot
  ends the cell it drives to and waits); ``go`` lets a held fleet go on.

Refused with a reason, nothing sent: a robot that is not in the run, a cell outside the map,
a twist beyond the teleop limits or not finite, a body that is not JSON of the right shape,
and more requests than ``RATE_PER_S`` (a flood of clicks; teleop has its own, higher, rate).
In the secured mode the router's ACL decides the rest: the page asks the navigation role
(``nav/goal`` ``check``) whether it answers this page's identity, and is read-only while it
does not (a viewer's credentials; no navigation role up).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Callable

from common.bus import Bus
from common.grid_model import GridModel
from common.keys import Keys
from common.logs import RateLimitedWarning
from common.messages import (MAX_ANGULAR_RADPS, MAX_LINEAR_MPS, CmdVel, ControlReply, FleetHold,
                             NavGoal, NavGoalReply, Observation, SimCone)

logger = logging.getLogger(__name__)

RATE_PER_S = 10.0        # goals, cones, stops: a click every 0.1 s on average
CHECK_EVERY_S = 2.0      # how often the page asks again whether it may command
TELEOP_RATE_PER_S = 60.0  # a held key repeats ~30 times a second
QUERY_S = 5.0


class Refused(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.detail = reason, detail


class _Bucket:
    """A token bucket: ``rate`` requests a second on average, bursts of as many."""

    def __init__(self, rate: float) -> None:
        self.rate, self.tokens, self.t = rate, rate, time.monotonic()
        self.lock = threading.Lock()

    def take(self) -> bool:
        with self.lock:
            now = time.monotonic()
            self.tokens = min(self.rate, self.tokens + (now - self.t) * self.rate)
            self.t = now
            if self.tokens < 1.0:
                return False
            self.tokens -= 1.0
            return True


class Controls:
    """The page's controls over ``bus``; ``grid`` and ``truth_cells`` read the viewer's state."""

    def __init__(self, bus: Bus, keys: Keys, robots: tuple[str, ...],
                 grid: Callable[[], GridModel | None],
                 truth_cells: Callable[[], dict[str, tuple[int, int]]],
                 true_cones: Callable[[], set[tuple[int, int]] | None]) -> None:
        self.bus, self.keys, self.robots = bus, keys, robots
        self.grid, self.truth_cells, self.true_cones = grid, truth_cells, true_cones
        self.warn = RateLimitedWarning(logger)
        self._buckets = {"teleop": _Bucket(TELEOP_RATE_PER_S), "other": _Bucket(RATE_PER_S)}
        self._may: tuple[float, bool] = (-float("inf"), False)
        self._may_lock = threading.Lock()

    def may_command(self) -> bool:
        """Does the navigation role answer this page (asked at most every ``CHECK_EVERY_S``)?
        In the secured mode a viewer identity's queries never reach it (the ACL), and then
        the page is read-only; so it is while no navigation role is up."""
        with self._may_lock:
            t, may = self._may
            if time.monotonic() - t < CHECK_EVERY_S:
                return may
            target = self.keys.of(self.robots[0]) if self.robots else self.keys
            may = bool(self.bus.get(target.nav_goal, timeout_s=1.0,
                                    payload=NavGoal(op="check", source="page").encode()))
            self._may = (time.monotonic(), may)
            return may

    # --- the door -------------------------------------------------------------------

    def handle(self, action: str, body: Any) -> dict[str, Any]:
        """Do ``action`` with ``body`` (parsed JSON); the answer for the page, never raises."""
        try:
            if action not in ("goal", "cone", "teleop", "stop", "go"):
                raise Refused("bad_request", f"no action {action!r}")
            if not self._buckets["teleop" if action == "teleop" else "other"].take():
                raise Refused("too_often", "too many requests: slow down")
            if not isinstance(body, dict):
                raise Refused("bad_request", "the body is not a JSON object")
            answer = getattr(self, f"_{action}")(body)
        except Refused as r:
            self.warn.warn(f"page_{r.reason}", "the page's %s refused: %s (%s)", action,
                           r.reason, r.detail)
            return {"accepted": False, "reason": r.reason, "detail": r.detail}
        except Exception as exc:  # the page must get an answer, the viewer must live on
            logger.exception("the page's %s failed", action)
            return {"accepted": False, "reason": "error", "detail": f"{type(exc).__name__}"}
        return answer

    # --- checks ---------------------------------------------------------------------

    def _robot(self, body: dict[str, Any]) -> str:
        name = body.get("robot", "")
        if not isinstance(name, str) or name not in (self.robots or ("",)):
            raise Refused("no_robot", f"no robot {name!r} in this run (robots: "
                                      f"{', '.join(self.robots) or 'one, unnamed'})")
        return name

    def _cell(self, body: dict[str, Any]) -> tuple[int, int]:
        x, y = body.get("x"), body.get("y")
        if isinstance(x, bool) or isinstance(y, bool) or not isinstance(x, int) \
                or not isinstance(y, int):
            raise Refused("bad_request", "x and y must be integers")
        model = self.grid()
        if model is None:
            raise Refused("no_map", "no map yet")
        if not (0 <= x < model.cols and 0 <= y < model.rows):
            raise Refused("outside", f"({x}, {y}) is outside the {model.cols} x {model.rows} map")
        return x, y

    def _number(self, body: dict[str, Any], key: str, limit: float) -> float:
        v = body.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise Refused("bad_request", f"{key} must be a number")
        if abs(v) > limit:
            raise Refused("beyond_limits", f"{key} {v} is beyond the teleop limit {limit}")
        return float(v)

    def _query(self, key: str, payload: bytes) -> bytes:
        replies = self.bus.get(key, payload=payload, timeout_s=QUERY_S)
        if not replies:
            raise Refused("no_answer", f"nothing answered on {key}: the role is not up, or "
                                       "this page's identity may not command (secured mode)")
        return replies[0]

    # --- the actions ------------------------------------------------------------------

    def _goal(self, body: dict[str, Any]) -> dict[str, Any]:
        name, cell = self._robot(body), self._cell(body)
        reply = NavGoalReply.decode(self._query(
            self.keys.of(name).nav_goal, NavGoal(op="go", to=cell, source="page").encode()))
        return {"accepted": reply.accepted, "reason": reply.reason, "detail": reply.detail,
                "goal": list(cell)}

    def _cone(self, body: dict[str, Any]) -> dict[str, Any]:
        cell = self._cell(body)
        if cell in self.truth_cells().values():
            raise Refused("robot_there", f"a robot is in {cell}")
        cones = self.true_cones()
        if cones is None:
            raise Refused("real_hardware", "no simulated arena: a real arena's cones are "
                                           "placed by hand")
        present = cell not in cones
        target = self.keys.of(self.robots[0]) if self.robots else self.keys
        reply = ControlReply.decode(self._query(target.sim_cone, SimCone(
            cell=cell, present=present, source="page").encode()))
        model = self.grid()
        if reply.accepted and model is not None and not model.unknown_map:
            # The robots know this map in advance and do not look: tell the map too.
            self._query(self.keys.map_observe, Observation(cells=((cell[0], cell[1], present),),
                                                           source="operator").encode())
        return {"accepted": reply.accepted, "reason": reply.reason, "detail": reply.detail,
                "cone": present}

    def _teleop(self, body: dict[str, Any]) -> dict[str, Any]:
        name = self._robot(body)
        v = self._number(body, "v", MAX_LINEAR_MPS)
        w = self._number(body, "w", MAX_ANGULAR_RADPS)
        self.bus.put(self.keys.of(name).cmd_vel, CmdVel(linear_mps=v, angular_radps=w).encode())
        return {"accepted": True}

    def _stop(self, body: dict[str, Any]) -> dict[str, Any]:
        if self.robots:
            reply = ControlReply.decode(self._query(
                self.keys.fleet_hold, FleetHold(hold=True, source="page").encode()))
            return {"accepted": reply.accepted, "reason": reply.reason, "detail": reply.detail}
        r = NavGoalReply.decode(self._query(self.keys.nav_goal,
                                            NavGoal(op="cancel", source="page").encode()))
        return {"accepted": r.accepted, "reason": r.reason, "detail": r.detail}

    def _go(self, body: dict[str, Any]) -> dict[str, Any]:
        if not self.robots:
            raise Refused("not_held", "a lone robot is not held: give it a goal")
        reply = ControlReply.decode(self._query(
            self.keys.fleet_hold, FleetHold(hold=False, source="page").encode()))
        return {"accepted": reply.accepted, "reason": reply.reason, "detail": reply.detail}
