"""The mission: scan, observe, replan, step. Pure logic over two small links.

The seed's navigation (sections 2.2 and 3): at each cell the robot steps to
the neighbour with the lowest distance to the goal. With the map known it
plans first and follows the field; with the map unknown (TerzoPunto: 1) it
scans its neighbours with the sonar at each cell, reports what it saw, and
replans. Blocked cells are forgotten after some moves (the mapping role's
counters, one tick per move and per re-scan while shut in), so dead ends get
retried; a robot with no way to the goal keeps re-scanning and moving within
the area it can reach until a way opens or time runs out.

Two scan strategies:

- ``seed``: all four directions at every cell, in the seed's order and with
  its timings (2 s to settle, 1 s of samples);
- ``fast``: the sonar stays pointed ahead; at each cell the robot looks only
  where it is about to drive (the cell must be seen free since the robot last
  moved), waiting per direction only as long as the robot's model of the
  sonar mount says its head still rings past ``fast_settle_deg``, and marks
  free every cell along the sonar's ray before the echo, so several cells are
  learnt per look. It drives the plan's straight stretches in one run, as far
  as the cells are known free (on an unknown map: seen free by that look),
  and advances with the guard on, so a cone that appears mid-run stops it.
  Where the plan turns into a cell not yet seen, the robot looks aside with
  the mount as it drives into the turn's cell, without turning; if the plan
  would drive on straight were that cell blocked, the run goes on past the
  turn: a free cell ends it there, a cone lets it drive on, so a guess that
  turns out wrong costs no stop, no turn and no turn back.

The robot never drives into a cell it has not seen free since it last moved,
on an unknown map.

In a fleet (a ``fleet`` link) the coordinator decides the steps: the robot
asks for its next cell, says where it is each time (its arrival), drives to
the cell it is given (a straight run of one or more) and waits when it is
given none (the plan and its hand-overs: ``services/fleet``).
"""

from __future__ import annotations

import enum
import logging
import random
from dataclasses import dataclass, field
from typing import Callable, Protocol

from common.cells import SEED_SCAN_ORDER, STEP_ORDER, Cell, Heading, in_bounds
from common.grid_model import GridModel
from common.messages import FleetGrant, NavError, NavOp, NavReply, NavRequest
from common.wavefront import distance_field, follow, next_step

FLEET_WAIT_S = 0.2  # robot time between two asks while a robot ahead clears its cell
SHUT_IN_WAIT_S = 2.0  # ... and while shut in: about a move's time (each ask ages the map by one)

logger = logging.getLogger(__name__)


class Strategy(enum.Enum):
    SEED = "seed"
    FAST = "fast"


@dataclass(frozen=True)
class NavParams:
    strategy: Strategy = Strategy.FAST
    max_sim_time_s: float = 3600.0
    cone_distance_cm: int = 40           # a reading below this: the next cell holds a cone
    cell_size_m: float = 0.30
    cone_radius_m: float = 0.05
    ray_cells: int = 3                   # fast: cells a clear sonar ray marks free
    fast_settle_deg: float = 6.0         # fast: sample once the head rings within this (why 6: docs)
    fast_window_s: float = 0.15          # fast: at least three readings at the 50 ms sample
    shut_in_rescan_moves: int = 3        # shut in: re-scan after this many moves
    max_run_cells: int = 8               # fast: a straight run crosses at most this many cells
    seed: int = 0


class RobotLink(Protocol):
    def command(self, request: NavRequest) -> NavReply:
        """Send a nav/cmd request; the robot's reply once the command has finished."""


class MapLink(Protocol):
    model: GridModel

    def observe(self, cells: list[tuple[int, int, bool]]) -> None:
        """Report cells to the mapping role; return once the replica has the result."""

    def tick(self, count: int = 1) -> None:
        """Moves completed: blocked cells age (the seed's forget counters)."""


class FleetLink(Protocol):
    def step(self, cell: Cell, blocked: Cell | None = None) -> FleetGrant:
        """Tell the coordinator the robot is in ``cell`` (and, with ``blocked``, that the cell
        it was handed holds a cone); where it may drive next."""


class NavigationError(Exception):
    """The robot failed a command in a way the mission cannot go on from."""


class CommandInterrupted(Exception):
    """The robot's command was stopped before its end (``reply`` says where the robot is)."""

    def __init__(self, reply: NavReply) -> None:
        super().__init__(type(self).__name__)
        self.reply = reply


class Cancelled(CommandInterrupted):
    """The goal was cancelled."""


class TeleopTookOver(CommandInterrupted):
    """Teleop took the robot over: the mission waits, then goes on from where it is left."""


@dataclass
class NavResult:
    reached: bool
    reason: str                          # reached, unreachable, timeout
    path: list[Cell]
    moves: int
    scans: int
    replans: int
    sim_time_s: float
    start: Cell
    goal: Cell
    blocked_moves: int = 0               # advances the guard stopped


@dataclass
class Navigator:
    robot: RobotLink
    grid: MapLink
    start: Cell
    goal: Cell
    heading: Heading
    unknown_map: bool
    params: NavParams = field(default_factory=NavParams)
    on_status: Callable[["Navigator", str], None] | None = None
    fleet: FleetLink | None = None

    def __post_init__(self) -> None:
        self.cell = self.start
        self.path: list[Cell] = [self.start]
        self.moves = 0
        self.scans = 0
        self.blocked_moves = 0
        self.t0: float | None = None
        self.t = 0.0
        self.state = "starting"
        self._seen_free: set[Cell] = set()    # seen free since the robot last moved
        self._rng = random.Random(self.params.seed)
        self._visits: dict[Cell, int] = {self.start: 1}
        self._shut_in_moves = 0
        self._cancel = False
        self._goal_t0: float | None = None  # robot time when the current goal was set

    # --- goals as a service -----------------------------------------------------------

    def set_goal(self, goal: Cell) -> None:
        """Head for ``goal`` from now on (the map's field already points to it); its
        ``max_sim_time_s`` counts from now."""
        self.goal = goal
        self._cancel = False
        self._goal_t0 = self.t

    def _goal_time_s(self) -> float:
        """Robot time spent on the current goal (the mission's, for the map's goal)."""
        return self.sim_time_s if self._goal_t0 is None else self.t - self._goal_t0

    def cancel(self) -> None:
        """Give up the current goal; the caller stops the robot's running command."""
        self._cancel = True

    # --- helpers -----------------------------------------------------------------

    @property
    def model(self) -> GridModel:
        return self.grid.model

    @property
    def sim_time_s(self) -> float:
        return 0.0 if self.t0 is None else self.t - self.t0

    def _cmd(self, request: NavRequest) -> NavReply:
        reply = self.robot.command(request)
        while reply.error is NavError.NAVIGATION_GONE:
            # The robot lost sight of us (a broken link) and halted; it is back:
            # the same command again (it first returns to its cell's middle).
            logger.info("the robot halted while out of reach: %s again", request.op.value)
            reply = self.robot.command(request)
        if self.t0 is None:
            self.t0 = reply.t_s
        self.t = max(self.t, reply.t_s)
        if self._cancel and not reply.ok and reply.error is NavError.STOPPED:
            raise Cancelled(reply)
        if reply.error is NavError.TELEOP and self.fleet is None:
            raise TeleopTookOver(reply)
        if not reply.ok and reply.error is not NavError.BLOCKED:
            raise NavigationError(f"{request.op.value} failed: "
                                  f"{reply.error.value if reply.error else 'error'} ({reply.detail})")
        return reply

    def _status(self, state: str) -> None:
        self.state = state
        if self.on_status is not None:
            self.on_status(self, state)

    def planned_path(self) -> list[Cell]:
        return follow(self.model.field, self.cell, max_len=self.model.rows * self.model.cols,
                      prefer=self.heading)

    def _result(self, reason: str) -> NavResult:
        self._status(reason)
        return NavResult(reached=reason == "reached", reason=reason, path=list(self.path),
                         moves=self.moves, scans=self.scans, replans=self.model.replans,
                         sim_time_s=self.sim_time_s, start=self.start, goal=self.goal,
                         blocked_moves=self.blocked_moves)

    # --- the mission -------------------------------------------------------------------

    def run(self, stop: Callable[[], bool] = lambda: False) -> NavResult:
        """Drive to the goal; the result once it is reached, or cannot be, or was cancelled."""
        try:
            return self._run(stop)
        except Cancelled as c:
            self.heading = c.reply.heading
            return self._result("cancelled")

    def _run(self, stop: Callable[[], bool]) -> NavResult:
        self._cmd(NavRequest(op=NavOp.STOP))  # a round trip: the robot is there and still
        self._status("planning")
        if self.cell == self.goal:
            return self._result("reached")
        if self.fleet is not None:
            return self._run_fleet(stop)
        if not self.unknown_map and next_step(self.model.field, self.cell) is None:
            logger.info("the goal %s is unreachable from %s on the known map", self.goal,
                        self.cell)
            return self._result("unreachable")
        while not stop():
            if self._cancel:
                return self._result("cancelled")
            if self.cell == self.goal:
                return self._result("reached")
            if self._goal_time_s() > self.params.max_sim_time_s:
                return self._result("timeout")
            try:
                if not self._step_once():
                    return self._result("unreachable")
            except TeleopTookOver:
                self._after_teleop()
        return self._result("stopped")

    def _step_once(self) -> bool:
        """One step of the seed's rule (scan, replan, move); False if the goal is unreachable."""
        if self.unknown_map and self.params.strategy is Strategy.SEED:
            self._scan(list(SEED_SCAN_ORDER))
        step = next_step(self.model.field, self.cell, prefer=self.heading)
        if step is None:
            if not self.unknown_map:
                return False
            self._shut_in()
            return True
        self._shut_in_moves = 0
        if self.unknown_map and not self._looked_free(step):
            return True  # it was blocked: the map knows now, replan
        end, looks = self._look_on_the_way(step, self._run_end(step))
        self._move(step, end, looks)
        return True

    def _after_teleop(self) -> None:
        """Teleop drives: wait for it to end (the robot holds this STOP until then and
        re-localises), then go on from the cell and heading it reports."""
        logger.info("teleop took the robot over: the mission waits")
        self._status("teleop")
        reply = self.robot.command(NavRequest(op=NavOp.STOP))
        if reply.t_s:
            self.t = max(self.t, reply.t_s)
        cell = (int(reply.cell[0]), int(reply.cell[1]))
        if cell != self.cell:
            logger.info("teleop left the robot in %s (it was in %s)", cell, self.cell)
            self.cell = cell
            self.path.append(cell)
            self._visits[cell] = self._visits.get(cell, 0) + 1
        self.heading = reply.heading
        self._seen_free.clear()  # what it saw before no longer tells about the cells around it

    def _run_fleet(self, stop: Callable[[], bool]) -> NavResult:
        """The coordinator's cells, one at a time, until it says the route has ended."""
        assert self.fleet is not None
        blocked: Cell | None = None
        while not stop():
            if self._goal_time_s() > self.params.max_sim_time_s:
                return self._result("timeout")
            grant = self.fleet.step(self.cell, blocked)
            blocked = None
            if grant.done:
                if self.cell == self.goal:
                    return self._result("reached")
                logger.warning("the coordinator ended this robot's route in %s: %s", self.cell,
                               grant.detail)
                return self._result("unreachable")
            if grant.cell is None:
                state = "shut_in" if grant.shut_in else "waiting"
                if self.state != state:
                    if grant.shut_in:
                        logger.info("shut in: %s; waiting for a way to open", grant.detail)
                    self._status(state)
                # Robot time, as the robot's command: on one simulated clock with other
                # robots, the time a robot waits is time that passes for them.
                self._cmd(NavRequest(op=NavOp.WAIT,
                                     settle_s=SHUT_IN_WAIT_S if grant.shut_in else FLEET_WAIT_S))
                continue
            heading = Heading.toward(self.cell, grant.cell)
            if heading is None:
                raise NavigationError(f"the coordinator sent {grant.cell}, not straight ahead "
                                      f"of {self.cell}")
            target = heading.step(self.cell)
            # Look before driving in (the coordinator hands one cell at a time here): a cone
            # is reported and the robot stays. No other robot can be what the sonar sees
            # there: the cell is handed over only once the robot before is out.
            if self.unknown_map and not self._looked_free(heading):
                blocked = target
                continue
            before = self.cell
            self._move(heading, tuple(grant.cell))
            if self.cell == before:  # the guard saw a cone come in
                blocked = target
        return self._result("stopped")

    def _looked_free(self, step: Heading) -> bool:
        """Is the next cell along ``step`` free? Seen so since the robot last moved, or now:
        ``fast`` turns to face it and looks, ``seed`` looks with the mount."""
        if step.step(self.cell) not in self._seen_free:
            if self.params.strategy is Strategy.FAST:
                self._rotate(step)
            self._scan([step])
        return step.step(self.cell) in self._seen_free

    def _run_end(self, step: Heading) -> Cell:
        """Where to drive along ``step`` without stopping: the plan's straight stretch ahead.

        With ``fast``, the cells the planned path crosses in a straight line,
        up to ``max_run_cells``; on an unknown map only as far as the sonar has
        seen them free since the robot last moved. ``seed`` goes cell by cell.
        """
        target = step.step(self.cell)
        if self.params.strategy is not Strategy.FAST:
            return target
        path = follow(self.model.field, self.cell, max_len=self.params.max_run_cells + 1,
                      prefer=step)
        end = target
        for a, b in zip(path[1:], path[2:]):
            if step.step(a) != b or (self.unknown_map and b not in self._seen_free):
                break
            end = b
        return end

    def _look_on_the_way(self, step: Heading,
                         end: Cell) -> tuple[Cell, list[tuple[Cell, Heading]]]:
        """Where a ``fast`` run on an unknown map looks aside, and the end it drives on to.

        When the plan turns at the run's ``end`` into a cell not seen yet, the
        robot looks that way with the mount as it drives into ``end`` (so it
        neither turns to look nor turns back when a cone is there); and if,
        with that cell blocked, the plan would go on straight over cells seen
        free, the run goes on to there unless the look finds the cell free,
        and so on. Returns the run's end and its looks (cell, side), in order."""
        looks: list[tuple[Cell, Heading]] = []
        if not (self.unknown_map and self.params.strategy is Strategy.FAST):
            return end, looks
        size = self.model.rows * self.model.cols
        field = self.model.field
        blocked = self.model.wavefront.blocked
        while True:
            path = follow(field, self.cell if not looks else end, max_len=size, prefer=step)
            if end not in path[:-1]:
                return end, looks
            aside = path[path.index(end) + 1]
            side = Heading.toward(end, aside)
            if side.dx * step.dx + side.dy * step.dy != 0 or aside in self._seen_free:
                return end, looks
            looks.append((end, side))
            # Were that cell blocked: how far the plan goes on straight over cells seen free.
            blocked[aside[1], aside[0]] = True
            field = distance_field(blocked, self.goal)
            run = abs(end[0] - self.cell[0]) + abs(end[1] - self.cell[1])
            further = end
            other = follow(field, end, max_len=self.params.max_run_cells - run + 1, prefer=step)
            for a, b in zip(other, other[1:]):
                if step.step(a) != b or b not in self._seen_free:
                    break
                further = b
            if further == end:
                return end, looks
            end = further

    def _rotate(self, heading: Heading) -> None:
        if heading is not self.heading:
            self.heading = self._cmd(NavRequest(op=NavOp.ROTATE, heading=heading)).heading

    def _move(self, heading: Heading, to: Cell | None = None,
              looks: list[tuple[Cell, Heading]] | None = None) -> None:
        """Drive along ``heading`` to ``to`` (default: the next cell); the cells passed are
        moves. With ``looks``: looks aside on the way (see :meth:`_look_on_the_way`)."""
        self._rotate(heading)
        self._status("moving")
        guard = self.unknown_map and self.params.strategy is Strategy.FAST
        start = self.cell
        target = heading.step(start)
        cancelled: CommandInterrupted | None = None
        looking = {}
        if looks:
            looking = dict(look_at=tuple(c for c, _ in looks),
                           directions=tuple(d for _, d in looks),
                           settle_deg=self.params.fast_settle_deg,
                           window_s=self.params.fast_window_s)
        try:
            reply = self._cmd(NavRequest(op=NavOp.ADVANCE, guard=guard,
                                         to=None if to in (None, target) else to,
                                         final=(to or target) == self.goal, **looking))
        except CommandInterrupted as c:  # stopped on its way: the cells it did pass count
            cancelled, reply = c, c.reply
        passed: list[Cell] = []
        while self.cell != reply.cell and len(passed) < self.model.rows + self.model.cols:
            self.cell = heading.step(self.cell)
            passed.append(self.cell)
        if self.cell != reply.cell:
            raise NavigationError(f"the robot is at {reply.cell}, not on its way from {start} "
                                  f"facing {heading.value}")
        for cell in passed:
            logger.info("moved to %s", cell)
            self.path.append(cell)
            self.moves += 1
            self._visits[cell] = self._visits.get(cell, 0) + 1
        if passed:
            self._seen_free.clear()
            if self.fleet is None:  # a fleet's coordinator ages the map for all its robots
                self.grid.tick(len(passed))
        self._saw_aside(looks or [], passed, reply)
        if cancelled is not None:
            raise cancelled
        if not reply.ok:  # blocked: the guard saw a cone appear ahead
            self.blocked_moves += 1
            ahead = heading.step(self.cell)
            self._seen_free.discard(ahead)
            self.grid.observe([(ahead[0], ahead[1], True)])

    def _saw_aside(self, looks: list[tuple[Cell, Heading]], passed: list[Cell],
                   reply: NavReply) -> None:
        """What the looks aside of a run saw: a cone beside each cell the robot drove on
        from, and the reply's reading where it stopped."""
        cells: list[tuple[int, int, bool]] = []
        for cell, side in looks:
            if cell in passed[:-1]:  # it drove on: a cone there
                cells.extend(self._ray(side, True, 0, origin=cell))
            elif cell == self.cell and reply.blocked and reply.range_cm and \
                    side in reply.blocked and side in reply.range_cm:
                seen = self._ray(side, reply.blocked[side], reply.range_cm[side], origin=cell)
                self._seen_free.update((x, y) for x, y, blocked in seen if not blocked)
                cells.extend(seen)
            else:
                continue
            self.scans += 1
        if cells:
            self.grid.observe(cells)

    def _scan(self, directions: list[Heading]) -> None:
        """Look in ``directions`` (absolute); report free and blocked cells to the map."""
        dirs = [d for d in directions if in_bounds(d.step(self.cell), self.model.rows,
                                                   self.model.cols)]
        if not dirs:
            return
        self._status("scanning")
        settle_deg = window_s = None  # seed: its 2 s settle and 1 s window
        if self.params.strategy is Strategy.FAST:
            settle_deg, window_s = self.params.fast_settle_deg, self.params.fast_window_s
        reply = self._cmd(NavRequest(op=NavOp.SCAN, directions=tuple(dirs), settle_deg=settle_deg,
                                     window_s=window_s))
        if reply.blocked is None or reply.range_cm is None or \
                not all(d in reply.blocked and d in reply.range_cm for d in dirs):
            raise NavigationError(f"the robot's scan reply lacks some of {[d.value for d in dirs]}")
        self.scans += 1
        cells: list[tuple[int, int, bool]] = []
        for d in dirs:
            cells.extend(self._ray(d, reply.blocked[d], reply.range_cm[d]))
        for d in dirs:
            nxt = d.step(self.cell)
            if reply.blocked[d]:
                self._seen_free.discard(nxt)
        # Free as the sonar saw them now: the next cell, and with ``fast`` those on its ray.
        self._seen_free.update((x, y) for x, y, blocked in cells if not blocked)
        self.grid.observe(cells)

    def _ray(self, d: Heading, blocked: bool, range_cm: int,
             origin: Cell | None = None) -> list[tuple[int, int, bool]]:
        """Cells a reading along ``d`` from ``origin`` (default: here) tells about: the next
        one always; more with ``fast``."""
        first = d.step(self.cell if origin is None else origin)
        if blocked:
            return [(first[0], first[1], True)]
        if self.params.strategy is Strategy.SEED:
            return [(first[0], first[1], False)]
        # The reading is the surface of the nearest cone in the beam: the cells
        # before it are free. Which cell holds that cone is not sure past the next
        # one: the beam (+-15 degrees) widens to the next column's cones a few cells
        # ahead, so a far echo marks nothing blocked.
        p = self.params
        out: list[tuple[int, int, bool]] = []
        cell = first
        for k in range(1, p.ray_cells + 1):
            if not in_bounds(cell, self.model.rows, self.model.cols):
                break
            centre_cm = 100.0 * (k * p.cell_size_m - p.cone_radius_m)
            if range_cm < 255 and range_cm < centre_cm + 100.0 * p.cell_size_m / 2.0:
                break
            out.append((cell[0], cell[1], False))
            cell = d.step(cell)
        return out

    def _shut_in(self) -> None:
        """No way to the goal: re-scan from time to time, move within the reachable area."""
        self._status("shut_in")
        if self._shut_in_moves % self.params.shut_in_rescan_moves == 0:
            self.grid.tick(1)  # a re-scan while shut in ages the blocked cells too
            self._scan(list(SEED_SCAN_ORDER))
            if next_step(self.model.field, self.cell, prefer=self.heading) is not None:
                return
        options = [h for h in STEP_ORDER if h.step(self.cell) in self._seen_free]
        if not options:
            # Nowhere seen free: look around once more (the forget ticks run on).
            self.grid.tick(1)
            self._scan(list(SEED_SCAN_ORDER))
            options = [h for h in STEP_ORDER if h.step(self.cell) in self._seen_free]
            if not options:
                return
        least = min(self._visits.get(h.step(self.cell), 0) for h in options)
        heading = self._rng.choice([h for h in options
                                    if self._visits.get(h.step(self.cell), 0) == least])
        self._shut_in_moves += 1
        self._move(heading)
