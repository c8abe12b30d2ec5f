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

A robot whose navigation role goes away before its route has ended is dead
to the fleet: the cells it holds become obstacles, and every robot still on
its way is planned again from where it is (one driving on: from the cell it
drives to, holding the cells it drives over until it arrives), robots that
have finished standing still where they are. Robots
that cannot reach their goals then are told so (done, with the reason).

A robot may be given a new goal while the fleet runs (goals as a service: its
navigation role takes it on ``nav/goal`` and asks here, on ``fleet/goal``):
it is planned again with every robot still on its way, one that had finished
included; a goal no plan reaches is refused (``unreachable``) and the old one
kept, as is a goal another robot has or stands on (``taken``).

Inputs: queries on ``fleet/step`` (FleetStep: a robot, the cell it is in),
answered with a FleetGrant (drive into this cell, wait, or done); queries on
``fleet/goal`` (FleetGoal), answered with a NavGoalReply; on ``fleet/hold``
(FleetHold: an operator's stop, then go), while held no robot is handed a
cell (each ends the one it drives to and waits); the grid from the
mapping role (``map/grid``); each robot's ``NAME/alive/navigation``.
Output: liveliness token ``alive/fleet``. Bad queries get a refusal with a
reason and change nothing.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time

from common.bus import Bus, Inbox, Request, answer
from common.errors import MessageError
from common.grid_model import GridModel
from common.grid_replica import GridReplica
from common.keys import Keys
from common.lifecycle import wait_for_roles
from common.logs import RateLimitedWarning
from common.mapfile import MapSpec
from common.messages import (ControlReply, FleetGoal, FleetGrant, FleetHold, FleetStatus,
                             FleetStep, ForgetTick, NavGoalReply, control_reply)
from common.wavefront import distance_fields
from services.fleet.handover import Handover
from services.fleet.mapf import GridMapf, NoPlan

logger = logging.getLogger(__name__)

MAX_RUN_CELLS = 8  # a grant's straight run crosses at most this many cells (as fast's runs)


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
        self.no_plan: dict[str, str] = {}      # robot -> why it has no route
        # On an unknown map: robots with no way to their goal as the map is known now; they
        # wait where they are, and every robot is planned again once the map has changed.
        self.shut_in: dict[str, str] = {}      # robot -> why
        self._shut_rev = -1                    # the map's revision when they were shut in
        self.dead: dict[str, tuple] = {}       # robot -> the cells it held when it went
        self.finished: set[str] = set()        # robots told their route has ended
        self.where = {name: r.start for name, r in self.robots.items()}  # as last heard
        self._token: object | None = None
        self._published: FleetStatus | None = None
        self._moves = 0  # robots' moves not yet counted as a tick of the map's forgetting
        bus.queryable(keys.fleet_step, lambda req: self.inbox.post("step", req))
        bus.queryable(keys.fleet_goal, lambda req: self.inbox.post("goal", req))
        bus.queryable(keys.fleet_hold, lambda req: self.inbox.post("hold", req))
        self.hold = False  # an operator's stop: no robot is handed a cell until let go
        for name in self.robots:
            bus.watch_alive(keys.of(name).alive("navigation"),
                            lambda _k, up, n=name: self.inbox.post("alive", (n, up)))

    def _start_of(self, name: str, staying: tuple[str, ...]) -> tuple:
        """Where a robot's new route starts: the cell it drives to, if it is driving."""
        run = self.handover
        if name in staying or run is None or name not in run.routes:
            return self.where[name]  # (its start, before the first plan)
        return run.routes[name][run.moving.get(name, run.at[name])]

    def plan(self, extra_cone: tuple | None = None, staying: tuple[str, ...] = (),
             model: GridModel | None = None) -> None:
        """Plan every robot still on its way, from where it is, on the map as known now
        (``model``, if just fetched; and ``extra_cone``, just seen); the dead robots' cells and
        the finished ones' are obstacles. On an unknown map the cells not seen yet count as
        free."""
        model = self._map() if model is None else model
        blocked = model.wavefront.blocked.astype(bool).copy()
        if extra_cone is not None:
            blocked[extra_cone[1], extra_cone[0]] = True
        run = self.handover
        starts: dict[str, tuple] = {}
        for name, robot in self.robots.items():
            if name in self.dead:
                cells = self.dead[name]
            elif name in self.finished or name in self.no_plan or name in self.shut_in:
                cells = (self.where[name],)  # it stays where it is
            else:
                starts[name] = self._start_of(name, staying)
                continue
            for x, y in cells:
                blocked[y, x] = True
        # Robots on their way keep what they hold: the new plan starts them where they drive.
        driving = {} if run is None else \
            {n: cells for n, cells in run.held().items() if n in run.moving and n in starts}
        for name, cell in starts.items():
            if blocked[cell[1], cell[0]]:
                # Handed a cell the map now knows holds a cone (its own scan got to the map
                # first): it is not going there.
                driving.pop(name, None)
                starts[name] = self.where[name]
        names = [n for n in starts if not blocked[self.robots[n].goal[1], self.robots[n].goal[0]]]
        for name in set(starts) - set(names):
            self.no_plan[name] = f"its goal {self.robots[name].goal} is held by a stopped robot"
        t0 = time.perf_counter()
        try:
            plan = GridMapf(blocked, seed=self.spec.seed).best_plan(
                [starts[n] for n in names], [self.robots[n].goal for n in names],
                time_limit_s=self.plan_limit_s)
        except NoPlan as exc:
            if self.spec.unknown_map:
                self._shut(names, blocked, starts, str(exc), model)
                return
            for name in names:
                self.no_plan[name] = str(exc)
            logger.warning("no plan for the fleet: %s", exc)
            self.handover = Handover({})
            return
        self.handover = Handover(dict(zip(names, plan.paths)),
                                 {n: c for n, c in driving.items() if n in names})
        logger.info("planned %d robots in %.0f ms: %d moves, makespan %d steps, sum of costs %d",
                    len(names), 1000 * (time.perf_counter() - t0), plan.moves(), plan.makespan,
                    plan.sum_of_costs())

    def _shut(self, names: list[str], blocked, starts: dict[str, tuple], why: str,
              model: GridModel) -> None:
        """No plan on an unknown map: the robots with no way to their goal wait (shut in), and
        the others are planned round them; if that fails too, every one waits. They are
        planned again once the map has changed (a cone forgotten, or seen gone)."""
        fields = distance_fields(blocked, [self.robots[n].goal for n in names])
        unreached = blocked.size
        stuck = [n for n, f in zip(names, fields)
                 if f[starts[n][1], starts[n][0]] >= unreached]
        if not stuck or len(stuck) == len(names):
            stuck = names
        for name in stuck:
            self.shut_in[name] = why
            self.where[name] = starts[name]
        self._shut_rev = model.rev
        self.warn.warn("shut", "shut in (%s): %s; waiting for a way to open", why,
                       ", ".join(stuck))
        if len(stuck) < len(names):
            self.plan(model=model)
        else:
            self.handover = Handover({})

    def _check_shut_in(self, name: str) -> None:
        """A shut-in robot asked again: that counts as a move for the map's ageing (a robot
        alone shut in looks round and moves on), and once the map has changed every robot
        is planned again."""
        self._aged(1)
        model = self._map()
        if model.rev != self._shut_rev:
            logger.debug("the map changed while %s was shut in: planning again",
                         ", ".join(self.shut_in))
            self.shut_in.clear()
            self.plan(model=model)

    def _map(self) -> GridModel:
        """The map as the mapping role has it now: asked for, not as far as its deltas have
        come (a robot's scan is in the map before its next command; so, at ``--speed 0`` on
        one arena, the plan is the same whatever the timing)."""
        self.replica.update(lambda exc: self.warn.warn("grid", "dropped a bad map/grid: %s", exc))
        if not self.replica.fetch(min(2.0, self.wait_s)):
            self.warn.warn("fetch", "the mapping role did not answer: planning on the map as "
                                    "its deltas have come")
        return self.replica.sync(self.wait_s)

    def _aged(self, moves: int) -> None:
        """The map's blocked cells age one tick per robot's move of one robot alone: so a
        fleet ages them by its moves over its size (else eight robots would forget a cone
        eight times as fast, and walk into the dead ends they had just left)."""
        self._moves += moves
        size = max(1, len(self.robots) - len(self.dead))
        if self._moves >= size:
            ticks, self._moves = divmod(self._moves, size)
            # A query: the tick is in the map when the next robot asks.
            self.bus.get(self.keys.map_tick, ForgetTick(count=ticks, source="fleet").encode(),
                         timeout_s=min(2.0, self.wait_s))

    def on_cone(self, name: str, here: tuple, cone: tuple) -> None:
        """``name``, in ``here``, saw a cone in the cell it was handed: it stayed, and every
        robot is planned again round the cone (the map's replica may not have it yet)."""
        run = self.handover
        if run is not None and name in run.moving:
            run.cancel(name)
        self.where[name] = here
        logger.info("%s saw a cone in %s: planning again", name, cone)
        self.plan(extra_cone=cone, staying=(name,))

    def on_alive(self, name: str, up: bool) -> None:
        """A robot's navigation came or went; gone before its route ended, it is dead."""
        run = self.handover
        if up or run is None or name in self.finished or name in self.dead:
            return
        if name not in run.routes:
            return
        self.dead[name] = run.held()[name]
        logger.warning("%s is gone in %s: an obstacle to the others; planning again", name,
                       self.dead[name])
        self.plan()

    def run(self, stop: threading.Event) -> int:
        self._token = self.bus.liveliness_token(self.keys.alive("fleet"))
        if not wait_for_roles(self.bus, self.keys, ("mapping",), self.wait_s, stop):
            return 0
        self.plan()
        self.publish()
        while not stop.is_set():
            item = self.inbox.get(0.1)
            if item is None:
                continue
            if item[0] == "alive":
                self.on_alive(*item[1])
            elif item[0] == "goal":
                self.on_goal_query(item[1])
            elif item[0] == "hold":
                self.on_hold_query(item[1])
            else:
                self.on_step(item[1])
            self.publish()
        return 0

    def publish(self) -> None:
        """``fleet/status`` when what the robots hold has changed (for the viewers)."""
        run = self.handover
        held = dict(run.held()) if run is not None else {}
        for name in self.robots:
            if name not in held:  # finished, dead, or without a route: where it stands
                held[name] = self.dead.get(name) or (self.where[name],)
        status = FleetStatus(held=held, gone=tuple(sorted(self.dead)))
        if status != self._published:
            self._published = status
            self.bus.put(self.keys.fleet_status, status.encode(), lossless=True)

    def on_step(self, req: Request) -> None:
        # Finished at once: the asker's get returns only once the query is (a query left to
        # the garbage collector kept each robot waiting until the next one came, or 0.1 s).
        try:
            req.reply(self._grant_for(req.payload).encode())
        finally:
            req.finish()

    def on_goal_query(self, req: Request) -> None:
        answer(req, lambda p: control_reply(p, FleetGoal, self.set_goal, NavGoalReply))

    def on_hold_query(self, req: Request) -> None:
        answer(req, lambda p: control_reply(p, FleetHold, self.set_hold))

    def set_hold(self, msg: FleetHold) -> ControlReply:
        """Hold the fleet (each robot ends the cell it drives to and waits) or let it go on."""
        self.hold = msg.hold
        logger.info("the fleet %s (by %s)", "is held" if msg.hold else "goes on",
                    msg.source or "?")
        return ControlReply(accepted=True)

    def set_goal(self, goal: FleetGoal) -> NavGoalReply:
        """A new goal for one robot: the fleet planned again, or a refusal (the old goal kept)."""
        name, cell = goal.robot, (int(goal.to[0]), int(goal.to[1]))

        def refuse(reason: str, detail: str) -> NavGoalReply:
            self.warn.warn(f"goal_{reason}", "refused goal %s for %s: %s", cell, name, detail)
            return NavGoalReply(accepted=False, goal=cell, reason=reason, detail=detail)

        if name not in self.robots:
            return refuse("bad_request", f"no robot {name!r} in this fleet")
        if name in self.dead:
            return refuse("bad_request", f"{name} was given up for gone")
        model = self._map()
        if not (0 <= cell[0] < model.cols and 0 <= cell[1] < model.rows):
            return refuse("outside", f"the map is {model.cols} x {model.rows}")
        if model.wavefront.blocked[cell[1], cell[0]]:
            return refuse("on_cone", "a cone is known there")
        for other, robot in self.robots.items():
            if other == name:
                continue
            stands = other in self.dead or other in self.finished or other in self.no_plan
            if robot.goal == cell or (stands and cell in (self.dead.get(other) or
                                                          (self.where[other],))):
                return refuse("taken", f"{other} has that cell as its goal or stands there")
        old = self.robots[name]
        self.robots[name] = dataclasses.replace(old, goal=cell)
        was_finished = name in self.finished
        self.finished.discard(name)
        self.no_plan.pop(name, None)
        self.plan(model=model)
        if name in self.no_plan or self.handover is None or name not in self.handover.routes:
            why = self.no_plan.pop(name, "no plan reaches it")
            self.robots[name] = old
            if was_finished:
                self.finished.add(name)
            self.plan(model=model)
            return refuse("unreachable", why)
        logger.info("new goal %s for %s (from %s): the fleet planned again", cell, name,
                    goal.source or "?")
        return NavGoalReply(accepted=True, goal=cell)

    def _grant_for(self, payload: bytes | None) -> FleetGrant:
        try:
            step = FleetStep.decode(payload or b"")
        except MessageError as exc:
            self.warn.warn("bad", "refused a bad fleet/step query: %s", exc)
            return FleetGrant(done=True, detail=f"bad request: {exc}")
        return self.grant(step)

    def grant(self, step: FleetStep) -> FleetGrant:
        """The answer to ``step``; what it changes in the hand-overs."""
        if step.robot not in self.robots:
            return FleetGrant(done=True, detail=f"no robot {step.robot!r} in this fleet")
        name = step.robot
        self.where[name] = tuple(step.cell)
        if self.handover is None:
            return FleetGrant()  # not planned yet: wait
        if step.blocked is not None and name not in self.no_plan and name not in self.dead:
            self.on_cone(name, tuple(step.cell), tuple(step.blocked))
        if name in self.shut_in:
            self._check_shut_in(name)
            if name in self.shut_in:
                return FleetGrant(shut_in=True, detail=self.shut_in[name])
        if name in self.no_plan:
            return FleetGrant(done=True, detail=f"no plan: {self.no_plan[name]}")
        if name in self.dead:
            return FleetGrant(done=True, detail="it was given up for gone")
        run = self.handover
        if name in run.moving:
            target = run.routes[name][run.moving[name]]
            if tuple(step.cell) == run.position(name):
                return FleetGrant(cell=target)  # a query asked again: the same grant
            if tuple(step.cell) != target:
                return FleetGrant(done=True, detail=f"{name} is in {step.cell}, on its way "
                                                    f"from {run.position(name)} to {target}")
            moved = run.moving[name] - run.at[name]
            run.arrived(name)
            self._aged(moved)
        if tuple(step.cell) != run.position(name):
            return FleetGrant(done=True, detail=f"{name} is in {step.cell}, its route has it in "
                                                f"{run.position(name)}")
        if run.next_cell(name) is None:
            self.finished.add(name)
            return FleetGrant(done=True)
        if self.hold:
            return FleetGrant()  # held by an operator: wait where it is
        if run.may_go(name):
            # On an unknown map a robot looks into each cell before it drives in: one at a time.
            runs = 1 if self.spec.unknown_map else MAX_RUN_CELLS
            return FleetGrant(cell=run.go(name, max_cells=runs))
        return FleetGrant()

    def close(self) -> None:
        self.bus.close()
