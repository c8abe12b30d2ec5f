"""The fleet's coordinator role: one plan for every robot of the arena, handed out cell by cell.

Why this design (docs/fleet.md has the long form): robots of one arena have
moves of uneven length in time (a Bluetooth robot is five times slower than
a USB one; a motor stalls), so a plan in time steps cannot be followed by the
clock. The coordinator plans once for all (:mod:`services.fleet.mapf`, on the
shared map, robots not counted as cones) and then only keeps the order in
which the plan sends robots through each cell (:mod:`services.fleet.handover`):
a robot asks for its next cell and gets it when the robot before it in that
cell is out. That keeps the plan's guarantees (no two robots in a cell, no
swaps, no deadlock) whatever the timing.

Inputs: queries on ``fleet/step`` (FleetStep: a robot, the cell it is in),
answered with a FleetGrant (drive into this cell, wait, or done); the grid
from the mapping role (``map/grid``). Output: liveliness token ``alive/fleet``.
Bad queries get a refusal with a reason and change nothing.
"""

from __future__ import annotations

import logging
import threading
import time

from common.bus import Bus, Inbox, Request
from common.errors import MessageError
from common.grid_replica import GridReplica
from common.keys import Keys
from common.lifecycle import wait_for_roles
from common.logs import RateLimitedWarning
from common.mapfile import MapSpec
from common.messages import FleetGrant, FleetStep
from services.fleet.handover import Handover
from services.fleet.mapf import GridMapf, NoPlan

logger = logging.getLogger(__name__)


class FleetCoordinator:
    """Plans for ``spec``'s robots on the shared map and hands their cells over in plan order."""

    def __init__(self, bus: Bus, keys: Keys, spec: MapSpec, wait_s: float = 30.0,
                 plan_limit_s: float = 20.0) -> None:
        self.bus, self.keys, self.spec = bus, keys, spec
        self.wait_s, self.plan_limit_s = wait_s, plan_limit_s
        self.robots = {r.name: r for r in spec.fleet}
        self.replica = GridReplica(bus, keys)
        self.replica.follow()
        self.inbox = Inbox()
        self.warn = RateLimitedWarning(logger)
        self.handover: Handover | None = None
        self.no_plan: str | None = None
        self._token: object | None = None
        bus.queryable(keys.fleet_step, lambda req: self.inbox.post("step", req))

    def plan(self) -> None:
        """Plan every robot from its start on the map as known now."""
        blocked = self.replica.sync(self.wait_s).wavefront.blocked.astype(bool)
        robots = list(self.robots.values())
        t0 = time.perf_counter()
        try:
            plan = GridMapf(blocked, seed=self.spec.seed).best_plan(
                [r.start for r in robots], [r.goal for r in robots],
                time_limit_s=self.plan_limit_s)
        except NoPlan as exc:
            self.no_plan = str(exc)
            logger.warning("no plan for the fleet: %s", exc)
            return
        self.handover = Handover({r.name: path for r, path in zip(robots, plan.paths)})
        logger.info("planned %d robots in %.0f ms: %d moves, makespan %d steps, sum of costs %d",
                    len(robots), 1000 * (time.perf_counter() - t0), plan.moves(), plan.makespan,
                    plan.sum_of_costs())

    def run(self, stop: threading.Event) -> int:
        self._token = self.bus.liveliness_token(self.keys.alive("fleet"))
        if not wait_for_roles(self.bus, self.keys, ("mapping",), self.wait_s, stop):
            return 0
        self.plan()
        while not stop.is_set():
            item = self.inbox.get(0.1)
            if item is not None:
                self.on_step(item[1])
        return 0

    def on_step(self, req: Request) -> None:
        try:
            step = FleetStep.decode(req.payload or b"")
        except MessageError as exc:
            self.warn.warn("bad", "refused a bad fleet/step query: %s", exc)
            req.reply(FleetGrant(done=True, detail=f"bad request: {exc}").encode())
            return
        req.reply(self.grant(step).encode())

    def grant(self, step: FleetStep) -> FleetGrant:
        """The answer to ``step``; what it changes in the hand-overs."""
        if step.robot not in self.robots:
            return FleetGrant(done=True, detail=f"no robot {step.robot!r} in this fleet")
        if self.no_plan is not None:
            return FleetGrant(done=True, detail=f"no plan for the fleet: {self.no_plan}")
        run = self.handover
        if run is None:
            return FleetGrant()  # not planned yet: wait
        name = step.robot
        if name in run.moving:
            target = run.routes[name][run.moving[name]]
            if tuple(step.cell) == run.position(name):
                return FleetGrant(cell=target)  # a query asked again: the same grant
            if tuple(step.cell) != target:
                return FleetGrant(done=True, detail=f"{name} is in {step.cell}, on its way "
                                                    f"from {run.position(name)} to {target}")
            run.arrived(name)
        if tuple(step.cell) != run.position(name):
            return FleetGrant(done=True, detail=f"{name} is in {step.cell}, its route has it in "
                                                f"{run.position(name)}")
        if run.next_cell(name) is None:
            return FleetGrant(done=True)
        if run.may_go(name):
            return FleetGrant(cell=run.go(name))
        return FleetGrant()

    def close(self) -> None:
        self.bus.close()
