"""Multi-agent paths on the grid: LaCAM's search over configurations, PIBT's steps inside it.

References: Okumura et al., "Priority inheritance with backtracking for
iterative multi-agent path finding" (PIBT, AIJ 2022) and "LaCAM: search-based
algorithm for quick multi-agent pathfinding" (AAAI 2023). Written here from
the papers' descriptions.

The problem: agents on the free cells of a 4-connected grid, each from its
start to its goal, one time step at a time; at each step an agent stays or
moves to a neighbour. A step is valid when no two agents end in one cell, no
two swap along an edge, and no agents rotate around a cycle (each moving into
the cell the next one leaves). Plain MAPF allows rotations; robots cannot do
them, as each waits for the cell ahead to be empty (they would stand in a
circle forever), so they are ruled out here.

- PIBT makes one step: agents in priority order each take their best
  neighbour by distance to their goal; one that takes a cell another agent
  stands on first lets that agent move on (it inherits the priority), and
  picks again if that agent cannot. Priorities grow for agents away from
  their goal, so an agent sitting on another's way steps aside and comes back.
- LaCAM searches configurations (where every agent is) depth-first, each new
  one made by a PIBT step. When a configuration comes round again (PIBT
  going in circles), LaCAM goes back to it with a constraint more (agent i to
  cell v), enumerating, lazily, every successor; so it finds a solution when
  one exists (it is complete), usually after few detours.

Pure code: numpy arrays in, lists of cells out.
"""

from __future__ import annotations

import heapq
import random
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common.cells import Cell
from common.wavefront import distance_fields

NONE = -1
PRIORITISED_MAX_AGENTS = 16  # prioritised planning is tried for fleets up to this size


class NoPlan(Exception):
    """No plan within the limits."""


class NoPlanExists(NoPlan):
    """None exists: a goal cut off from its start, or every configuration was tried."""


@dataclass
class _Constraint:
    """LaCAM's low-level node: agents ``who`` must go to cells ``where`` (in order)."""

    who: tuple[int, ...] = ()
    where: tuple[int, ...] = ()

    def child(self, agent: int, cell: int) -> "_Constraint":
        return _Constraint(self.who + (agent,), self.where + (cell,))


@dataclass
class _Node:
    """LaCAM's high-level node: a configuration, its parent, its agents' order."""

    config: tuple[int, ...]
    parent: "_Node | None"
    priorities: list[float]
    order: list[int]
    tree: deque = field(default_factory=lambda: deque([_Constraint()]))


@dataclass(frozen=True)
class Plan:
    """Each agent's cell at every time step, from its start (step 0) to the makespan."""

    paths: list[list[Cell]]
    nodes: int            # high-level configurations generated
    time_s: float

    @property
    def makespan(self) -> int:
        return len(self.paths[0]) - 1 if self.paths else 0

    def costs(self) -> list[int]:
        """Per agent, the steps until it stays at its goal for good."""
        out = []
        for path in self.paths:
            t = len(path) - 1
            while t > 0 and path[t - 1] == path[-1]:
                t -= 1
            out.append(t)
        return out

    def sum_of_costs(self) -> int:
        return sum(self.costs())

    def moves(self) -> int:
        """Moves, waits not counted: what robots spend driving."""
        return sum(sum(a != b for a, b in zip(p, p[1:])) for p in self.paths)


class GridMapf:
    """The free cells of a grid as a graph, and plans on it."""

    def __init__(self, blocked: np.ndarray, seed: int = 0) -> None:
        self.blocked = np.asarray(blocked, dtype=bool)
        self.rows, self.cols = self.blocked.shape
        self._rng = random.Random(seed)
        self._fields_of: tuple[tuple[Cell, ...], list[list[int]]] = ((), [])
        cols = self.cols
        free = ~self.blocked
        self.neighbours: list[list[int]] = [[] for _ in range(self.rows * cols)]
        for y, x in zip(*np.nonzero(free)):
            v = int(y) * cols + int(x)
            for nx, ny in ((x, y + 1), (x + 1, y), (x, y - 1), (x - 1, y)):
                if 0 <= nx < cols and 0 <= ny < self.rows and free[ny, nx]:
                    self.neighbours[v].append(int(ny) * cols + int(nx))

    def cell(self, v: int) -> Cell:
        return (v % self.cols, v // self.cols)

    def index(self, cell: Cell) -> int:
        return cell[1] * self.cols + cell[0]

    def _fields(self, goals: list[Cell]) -> list[list[int]]:
        """Each goal's distance field, flat (computed once for the same goals: a best plan's
        tries all use them)."""
        key = tuple(goals)
        if self._fields_of[0] != key:
            size = self.rows * self.cols
            self._fields_of = (key, distance_fields(self.blocked, goals).reshape(-1, size)
                               .tolist())
        return self._fields_of[1]

    def lower_bound(self, starts: list[Cell], goals: list[Cell]) -> int:
        """The sum of each agent's own shortest path (the usual lower bound on sum of costs)."""
        fields = self._fields(goals)
        return int(sum(fields[i][self.index(s)] for i, s in enumerate(starts)))

    def best_plan(self, starts: list[Cell], goals: list[Cell], tries: int = 32,
                  budget_s: float = 1.0, time_limit_s: float = 10.0) -> Plan:
        """The plan with the fewest moves (then the shortest) of up to ``tries`` LaCAM
        searches, each with other tie-breaks, and, for a small fleet, as many prioritised
        plans (robots one after the other, each by a time-expanded A* round those before
        it, in other orders), within ``budget_s`` after the first. LaCAM stops at its first
        solution, which PIBT's pushing makes long (a robot at its goal pushed round and
        back); prioritised planning is often near the lower bound where it succeeds, and it
        fails where a robot must step aside for one planned after it."""
        t0 = time.perf_counter()
        best: Plan | None = None
        failed = NoPlan("no plan found")
        seed = self._rng.random()
        fields = self._fields(goals)
        longest_first = sorted(range(len(starts)), key=lambda i: -fields[i][self.index(starts[i])])
        for k in range(tries):
            if best is not None and time.perf_counter() - t0 > budget_s:
                break
            self._rng.seed(f"{seed}-{k}")
            found = []
            try:
                found.append(self.plan(starts, goals, time_limit_s=time_limit_s))
            except NoPlanExists:
                raise
            except NoPlan as exc:
                failed = exc  # out of time: a prioritised plan may still do
            if len(starts) <= PRIORITISED_MAX_AGENTS:
                order = longest_first if k == 0 else \
                    self._rng.sample(range(len(starts)), len(starts))
                paths = self.prioritised(starts, goals, order)
                if paths is not None and not conflicts(paths):
                    found.append(Plan(paths, 0, 0.0))
            for plan in found:
                if best is None or (plan.moves(), plan.makespan) < (best.moves(), best.makespan):
                    best = plan
            if best is None and not found and time.perf_counter() - t0 > budget_s:
                raise failed
        if best is None:
            raise failed
        return Plan(best.paths, best.nodes, time.perf_counter() - t0)

    def prioritised(self, starts: list[Cell], goals: list[Cell],
                    order: list[int]) -> list[list[Cell]] | None:
        """Robots in ``order``, each on the quickest path that keeps clear of those before it
        (no shared cell, swap or rotation; once at its goal it stays); None if one finds none."""
        n = len(starts)
        fields = self._fields(goals)
        planned: dict[int, list[int]] = {}
        for i in order:
            path = self._space_time_astar(self.index(starts[i]), self.index(goals[i]), fields[i],
                                          list(planned.values()))
            if path is None:
                return None
            planned[i] = path
        steps = max(len(p) for p in planned.values())
        return [[self.cell(planned[i][min(t, len(planned[i]) - 1)]) for t in range(steps)]
                for i in range(n)]

    def _space_time_astar(self, start: int, goal: int, dist: list[int],
                          others: list[list[int]]) -> list[int] | None:
        def at(path: list[int], t: int) -> int:
            return path[min(t, len(path) - 1)]

        horizon = max([len(p) for p in others] + [0]) + 2 * (self.rows + self.cols) + 8
        # The last step another path is in each cell (for good: at its goal, past the horizon).
        last: dict[int, int] = {}
        for p in others:
            for t, v in enumerate(p):
                last[v] = max(last.get(v, -1), t)
        for p in others:
            last[p[-1]] = horizon + 1
        occupied = [{at(p, t): k for k, p in enumerate(others)} for t in range(horizon + 2)]
        if start in occupied[0]:
            return None
        frontier = [(dist[start], 0, start)]
        came: dict[tuple[int, int], tuple[int, int] | None] = {(start, 0): None}
        while frontier:
            _, t, v = heapq.heappop(frontier)
            if v == goal and t > last.get(goal, -1):  # it may stay there for good
                out = [v]
                key: tuple[int, int] | None = came[(v, t)]
                while key is not None:
                    out.append(key[0])
                    key = came[key]
                return out[::-1]
            if t >= horizon:
                continue
            now, nxt = occupied[t], occupied[t + 1]
            for w in self.neighbours[v] + [v]:
                if w in nxt or (w, t + 1) in came:
                    continue
                j = now.get(w)
                if j is not None and j != NONE and at(others[j], t + 1) == v:
                    continue  # a swap
                if w != v and _follows_into_cycle(v, w, t, others, now, at):
                    continue
                came[(w, t + 1)] = (v, t)
                heapq.heappush(frontier, (t + 1 + dist[w], t + 1, w))
        return None

    def plan(self, starts: list[Cell], goals: list[Cell], time_limit_s: float = 10.0,
             max_nodes: int = 200_000) -> Plan:
        """A plan from ``starts`` to ``goals`` (distinct free cells); :class:`NoPlan` if none."""
        t0 = time.perf_counter()
        n = len(starts)
        if len(goals) != n or len(set(starts)) != n or len(set(goals)) != n:
            raise ValueError("starts and goals must be as many, and each distinct")
        for c in list(starts) + list(goals):
            if not (0 <= c[0] < self.cols and 0 <= c[1] < self.rows) or self.blocked[c[1], c[0]]:
                raise ValueError(f"{c} is not a free cell of the grid")
        size = self.rows * self.cols
        self._dist = self._fields(goals)
        for i, s in enumerate(starts):
            if self._dist[i][self.index(s)] >= size:
                raise NoPlanExists(f"agent {i}'s goal {goals[i]} cannot be reached from {s}")
        self._goal = [self.index(g) for g in goals]
        start = tuple(self.index(s) for s in starts)
        goal = tuple(self._goal)
        # Ties in the first priorities: the agent with further to go first.
        first = [self._dist[i][start[i]] / size for i in range(n)]
        root = _Node(start, None, first, _ranked(first))
        explored: dict[tuple[int, ...], _Node] = {start: root}
        stack = [root]
        self._occ_from = [NONE] * size
        self._occ_to = [NONE] * size
        while stack:
            if time.perf_counter() - t0 > time_limit_s or len(explored) > max_nodes:
                raise NoPlan(f"no plan within {time_limit_s:g} s and {max_nodes} "
                             f"configurations ({len(explored)} tried)")
            node = stack[-1]
            if node.config == goal:
                return Plan(self._backtrack(node), len(explored), time.perf_counter() - t0)
            if not node.tree:
                stack.pop()
                continue
            low = node.tree.popleft()
            depth = len(low.who)
            if depth < n:
                agent = node.order[depth]
                here = node.config[agent]
                options = [here] + self.neighbours[here]
                self._rng.shuffle(options)
                node.tree.extend(low.child(agent, v) for v in options)
            nxt = self._step(node, low)
            if nxt is None:
                continue
            seen = explored.get(nxt)
            if seen is not None:
                stack.append(seen)  # round again: search on from there, with its constraints
                continue
            child = _Node(nxt, node, *self._priorities(node, nxt))
            explored[nxt] = child
            stack.append(child)
        raise NoPlanExists("no plan exists: every configuration reachable was tried")

    # --- the search's parts ---------------------------------------------------------------

    def _priorities(self, parent: _Node, config: tuple[int, ...]) -> tuple[list[float], list[int]]:
        # Away from its goal an agent's priority grows by one a step; at it, it drops back
        # to its fraction (the first tie-break), so agents still on their way go first.
        out = [p + 1.0 if config[i] != self._goal[i] else p - int(p)
               for i, p in enumerate(parent.priorities)]
        return out, _ranked(out)

    def _backtrack(self, node: _Node) -> list[list[Cell]]:
        configs = []
        at: _Node | None = node
        while at is not None:
            configs.append(at.config)
            at = at.parent
        configs.reverse()
        return [[self.cell(c[i]) for c in configs] for i in range(len(node.config))]

    def _step(self, node: _Node, low: _Constraint) -> tuple[int, ...] | None:
        """One PIBT step from ``node`` under ``low``'s constraints; None if none fits them."""
        config = node.config
        n = len(config)
        occ_from, occ_to = self._occ_from, self._occ_to
        to = [NONE] * n
        # This step's tie-break between cells equally near: one draw per cell (a shuffle of
        # each agent's options cost ~40 % of a step).
        rnd = self._rng.random
        self._tie = [rnd() for _ in range(self.rows * self.cols)]
        for i, v in enumerate(config):
            occ_from[v] = i
        try:
            for i, v in zip(low.who, low.where):
                if occ_to[v] != NONE:
                    return None
                j = occ_from[v]
                if j != NONE and j != i and to[j] == config[i]:
                    return None  # a swap
                to[i] = v
                occ_to[v] = i
            for i in node.order:
                if to[i] == NONE:
                    self._pibt(i, NONE, config, to)  # moved, or stays where it is
            if len(set(to)) < n or _rotates(config, to, occ_from):
                return None  # one stayed where a constraint sent another
            return tuple(to)
        finally:
            for v in config:
                occ_from[v] = NONE
            for v in to:
                if v != NONE:
                    occ_to[v] = NONE

    def _pibt(self, i: int, pusher: int, config: tuple[int, ...], to: list[int]) -> bool:
        """PIBT's call for agent ``i`` (``pusher`` wants its cell); False if it must stay."""
        occ_from, occ_to = self._occ_from, self._occ_to
        here = config[i]
        dist = self._dist[i]
        tie = self._tie
        # Nearer the goal first; among equals a cell nobody stands on (no one to push), then
        # this step's draw.
        options = sorted(self.neighbours[here] + [here],
                         key=lambda v: 4 * dist[v] + 2 * (occ_from[v] != NONE) + tie[v])
        # Head to head in a corridor with an agent that must get past: pushing it back
        # only shuttles the two; going back first, and pulling it along to where the
        # corridor branches, lets them pass (LaCAM2's swap).
        puller = self._swap_partner(i, options[0], config, to)
        if puller != NONE:
            options.reverse()
        for v in options:
            if occ_to[v] != NONE:
                continue
            j = occ_from[v]
            if j != NONE and j != i and to[j] == here:
                continue  # a swap
            if j != NONE and j != i and to[j] != NONE and _closes_cycle(i, j, config, to, occ_from):
                continue
            to[i] = v
            occ_to[v] = i
            if j != NONE and j != i and to[j] == NONE and not self._pibt(j, i, config, to):
                continue  # j stays where it is, in v (it took v over): try the next cell
            if puller != NONE and v != here and to[puller] == NONE and occ_to[here] == NONE:
                to[puller] = here
                occ_to[here] = puller
            return True
        to[i] = here
        owner = occ_to[here]
        if owner not in (NONE, i, pusher):
            return False
        occ_to[here] = i
        return False


    def _swap_partner(self, i: int, best: int, config: tuple[int, ...], to: list[int]) -> int:
        """The agent on ``i``'s best cell if the two must pass each other in a corridor
        (it wants ``i``'s cell, and behind it the corridor ends) and can (behind ``i`` it
        branches); else NONE."""
        j = self._occ_from[best]
        if j == NONE or j == i or to[j] != NONE:
            return NONE
        here = config[i]
        if self._dist[j][here] >= self._dist[j][best]:
            return NONE  # j does not need i's cell
        if self._branches(best, here) or not self._branches(here, best):
            return NONE
        return j

    def _branches(self, v: int, came_from: int) -> bool:
        """Does the way on from ``v`` (away from ``came_from``) reach a fork before a dead end?"""
        for _ in range(len(self.neighbours)):
            ahead = [u for u in self.neighbours[v] if u != came_from]
            if len(ahead) != 1:
                return len(ahead) > 1
            came_from, v = v, ahead[0]
        return False  # round a loop of corridor: as good as no fork


def _follows_into_cycle(v: int, w: int, t: int, others: list[list[int]], now: dict[int, int],
                        at) -> bool:
    """Moving v -> w at step t: does the chain of robots leaving the cells ahead come back
    into v at the same step (a rotation)?"""
    cell = w
    for _ in range(len(others) + 1):
        j = now.get(cell)
        if j is None:
            return False
        ahead = at(others[j], t + 1)
        if ahead == cell:
            return False  # it stays: a plain vertex conflict, checked elsewhere
        if ahead == v:
            return True
        cell = ahead
    return True


def _ranked(priorities: list[float]) -> list[int]:
    return sorted(range(len(priorities)), key=lambda i: -priorities[i])


def _closes_cycle(i: int, j: int, config: tuple[int, ...], to: list[int],
                  occ_from: list[int]) -> bool:
    """Would ``i`` moving into ``j``'s cell close a rotation (j's chain of moves ending
    in the cell ``i`` leaves)?"""
    here = config[i]
    seen = 0
    while j != NONE and to[j] != NONE and to[j] != config[j]:
        if to[j] == here:
            return True
        j = occ_from[to[j]]
        seen += 1
        if seen > len(to):
            return True
    return False


def _rotates(config: tuple[int, ...], to: list[int], occ_from: list[int]) -> bool:
    """Does the step move some agents around a cycle, each into the cell the next leaves?"""
    state = [0] * len(config)  # 0 unvisited, 1 on the current walk, 2 done
    for start in range(len(config)):
        walk = []
        i = start
        while i != NONE and state[i] == 0 and to[i] != config[i]:
            state[i] = 1
            walk.append(i)
            i = occ_from[to[i]]
        if i != NONE and state[i] == 1:
            return True
        for k in walk:
            state[k] = 2
    return False


def conflicts(paths: list[list[Cell]]) -> list[str]:
    """Everything that makes a plan unfit for robots: jumps, shared cells, swaps, rotations."""
    bad = []
    steps = len(paths[0])
    if any(len(p) != steps for p in paths):
        return ["paths of different lengths"]
    for i, p in enumerate(paths):
        for t, (a, b) in enumerate(zip(p, p[1:])):
            if abs(a[0] - b[0]) + abs(a[1] - b[1]) > 1:
                bad.append(f"agent {i} jumps at step {t}")
    for t in range(steps):
        cells = [p[t] for p in paths]
        if len(set(cells)) < len(cells):
            bad.append(f"two agents in one cell at step {t}")
        if t == 0:
            continue
        before = {p[t - 1]: i for i, p in enumerate(paths)}
        # Each mover's successor: the agent that stood in the cell it enters.
        succ = {i: before.get(p[t]) for i, p in enumerate(paths) if p[t] != p[t - 1]}
        for i, j in succ.items():
            if j is not None and i < j and paths[j][t] == paths[i][t - 1]:
                bad.append(f"agents {i} and {j} swap at step {t}")
        for i in succ:
            seen, j = set(), i
            while j in succ and j not in seen:
                seen.add(j)
                j = succ[j]
            if j == i and len(seen) > 2:
                bad.append(f"agents rotate at step {t}")
                break
    return bad
