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

import copy
import heapq
import random
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from common.cells import Cell
from common.wavefront import distance_fields
from services.fleet.pibt_kernels import _k_step, jit_step

NONE = -1
PRIORITISED_MAX_AGENTS = 16  # prioritised planning is tried for fleets up to this size
POCKET_MAX = 16  # cells: a part of the grid this small behind one cell is a pocket
SOLO_STEPS = 2000  # PIBT steps one search takes alone before a second joins it (plan)
SLICE_STEPS = 250  # then each takes this many in turn
JIT_MIN_AGENTS = 65  # from this many agents (more than a fleet file has) PIBT steps are compiled


class _Cuts:
    """The cells that cut a graph (Tarjan's depth-first search, iterative): for each cell, the
    pockets behind it, small parts of the graph that only it leads into."""

    def __init__(self, neighbours: list[list[int]]) -> None:
        size = len(neighbours)
        self.neighbours = neighbours
        self.pre, self.low = [NONE] * size, [0] * size
        self.count, self.parent = [0] * size, [NONE] * size
        self.part = [0] * size  # the size of the cell's connected part
        self.cell_at: list[int] = []  # by preorder: a subtree's cells are a run of it
        # Roots as well connected as can be, so that a root is rarely inside a pocket.
        for root in sorted(range(size), key=lambda v: -len(neighbours[v])):
            if self.pre[root] != NONE or not neighbours[root]:
                continue
            first = len(self.cell_at)
            self._search(root)
            for v in self.cell_at[first:]:
                self.part[v] = len(self.cell_at) - first

    def _search(self, root: int) -> None:
        pre, low, count, parent = self.pre, self.low, self.count, self.parent
        pre[root] = low[root] = len(self.cell_at)
        self.cell_at.append(root)
        stack = [(root, 0)]
        while stack:
            v, k = stack[-1]
            if k < len(self.neighbours[v]):
                stack[-1] = (v, k + 1)
                u = self.neighbours[v][k]
                if pre[u] == NONE:
                    parent[u] = v
                    pre[u] = low[u] = len(self.cell_at)
                    self.cell_at.append(u)
                    stack.append((u, 0))
                elif u != parent[v]:
                    low[v] = min(low[v], pre[u])
                continue
            stack.pop()
            count[v] += 1
            if parent[v] != NONE:
                low[parent[v]] = min(low[parent[v]], low[v])
                count[parent[v]] += count[v]

    def _pocket(self, child: int) -> bool:
        """Is ``child``'s subtree a pocket behind its parent?"""
        p = self.parent[child]
        return p != NONE and self.low[child] >= self.pre[p] and \
            self.count[child] <= POCKET_MAX and 2 * self.count[child] < self.part[child]

    def _subtree(self, child: int) -> list[int]:
        return self.cell_at[self.pre[child]:self.pre[child] + self.count[child]]

    def behind(self, v: int) -> list[int]:
        """The cells of the pockets behind ``v``."""
        return [u for c in self.neighbours[v] if self.parent[c] == v and self._pocket(c)
                for u in self._subtree(c)]

    def pocket_of(self, v: int) -> tuple[int, frozenset[int]]:
        """The largest pocket that holds ``v`` and what lies behind it: the cell that leads
        into it, and its cells (``v`` itself and the cells behind it, if none)."""
        mouth, inside = v, frozenset(self.behind(v)) | {v}
        cur = v
        while self.parent[cur] != NONE and self.count[cur] <= POCKET_MAX:
            if self._pocket(cur):
                mouth, inside = self.parent[cur], frozenset(self._subtree(cur))
            cur = self.parent[cur]
        return mouth, inside


class NoPlan(Exception):
    """No plan within the limits."""


class NoPlanExists(NoPlan):
    """None exists: a goal cut off from its start, or every configuration was tried."""


@dataclass(frozen=True)
class _Constraint:
    """LaCAM's low-level node: agents must go to cells, in order; held as a chain (this
    one's agent and cell after its parent's), as most are made and never tried."""

    parent: "_Constraint | None" = None
    agent: int = NONE
    cell: int = NONE
    depth: int = 0

    def child(self, agent: int, cell: int) -> "_Constraint":
        return _Constraint(self, agent, cell, self.depth + 1)

    def pairs(self) -> tuple[list[int], list[int]]:
        """The agents, and the cells each must go to, in the order they were fixed."""
        who, where = [], []
        at: _Constraint | None = self
        while at is not None and at.parent is not None:
            who.append(at.agent)
            where.append(at.cell)
            at = at.parent
        return who[::-1], where[::-1]


@dataclass(eq=False)
class _Node:
    """LaCAM's high-level node: a configuration, its parent, its agents' order."""

    config: tuple[int, ...]
    parent: "_Node | None"
    priorities: np.ndarray
    order: "list[int] | np.ndarray"  # an array for the compiled step kernel
    focus: list[int] = field(default_factory=list)  # the agents constraints fix, in order (_focus)
    tree: deque = field(default_factory=lambda: deque([_Constraint()]))
    arr: np.ndarray | None = None     # the configuration as an array, for the compiled kernel
    row: "list[int] | np.ndarray | None" = None  # each agent's distance field (see _rows)
    g: int = 0                        # the cost of the cheapest way known from the start
    # The configurations reached from this one, each with the step's cost (_cost).
    nexts: dict = field(default_factory=dict)
    off: np.ndarray | None = None     # the agents not at their goals (the compiled kernel's case)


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


class _Search:
    """One LaCAM search of a plan (:meth:`GridMapf.plan`), run a number of PIBT steps at a time.

    ``patient``: an agent held out of its pocket (see :meth:`GridMapf._pocket_holds`) gains
    no priority while it waits, as if at its goal. Otherwise its priority grows as any
    agent's away from its goal, and where several wait round one mouth, they come to
    outrank the agents that must first come out of it, and stand in their way; but where
    a held agent must get past others to reach its place outside, a patient one is pushed
    about and never does."""

    def __init__(self, mapf: "GridMapf", start: tuple[int, ...], priorities: np.ndarray,
                 patient: bool) -> None:
        self.mapf, self.patient = mapf, patient
        # The first search draws from the plan's generators; a second from copies of them as
        # they are when it starts, so the first goes on as it would alone.
        self.rng, self.ties = mapf._rng, mapf._np_rng
        if patient:
            self.rng, self.ties = random.Random(), copy.deepcopy(mapf._np_rng)
            self.rng.setstate(mapf._rng.getstate())
        self.goal = tuple(mapf._goal)
        root = mapf._node(start, None, priorities.copy(), patient)
        self.explored: dict[tuple[int, ...], _Node] = {start: root}
        self.stack = [root]
        self.steps = 0          # PIBT steps taken
        self.exhausted = False  # every configuration reachable tried: no plan exists

    def run(self, steps: int, deadline: float) -> _Node | None:
        """Search on for up to ``steps`` PIBT steps (and not past ``deadline``, the
        perf_counter's); the goal configuration's node, if reached."""
        m, stack, explored = self.mapf, self.stack, self.explored
        n = len(self.goal)
        until = self.steps + steps
        while self.steps < until and time.perf_counter() <= deadline:
            if not stack:
                self.exhausted = True
                return None
            node = stack[-1]
            if node.config == self.goal:
                return node
            if not node.tree:
                stack.pop()
                continue
            low = node.tree.popleft()
            depth = low.depth
            if depth < n:
                if depth >= len(node.focus):
                    node.focus = m._focus(node)
                agent = node.focus[depth]
                here = node.config[agent]
                options = [here] + m.neighbours[here]
                self.rng.shuffle(options)
                node.tree.extend(low.child(agent, v) for v in options)
            self.steps += 1
            nxt = m._step(node, low, self.ties)
            if nxt is None:
                continue
            seen = explored.get(nxt)
            if seen is not None:
                if seen not in node.nexts:
                    node.nexts[seen] = m._cost(node, seen)
                m._rewire(node, seen)
                stack.append(seen)  # round again: search on from there, with its constraints
                continue
            child = m._node(nxt, node, patient=self.patient)
            node.nexts[child] = cost = m._cost(node, child)
            child.g = node.g + cost
            explored[nxt] = child
            stack.append(child)
        node = stack[-1] if stack else None
        return node if node is not None and node.config == self.goal else None


class GridMapf:
    """The free cells of a grid as a graph, and plans on it."""

    def __init__(self, blocked: np.ndarray, seed: int = 0, backend: str = "auto") -> None:
        if backend not in ("auto", "python", "jit"):
            raise ValueError(f"backend: auto, python or jit, not {backend!r}")
        self.backend = backend
        self.blocked = np.asarray(blocked, dtype=bool)
        self.rows, self.cols = self.blocked.shape
        self._rng = random.Random(seed)
        # The goals' distance fields (see _fields), per agent and flat, for the last goals.
        self._fields_of: tuple[tuple[Cell, ...], list[list[int]], np.ndarray] = \
            ((), [], np.zeros(0, dtype=np.int64))
        cols = self.cols
        free = ~self.blocked
        self.neighbours: list[list[int]] = [[] for _ in range(self.rows * cols)]
        for y, x in zip(*np.nonzero(free)):
            v = int(y) * cols + int(x)
            for nx, ny in ((x, y + 1), (x + 1, y), (x, y - 1), (x - 1, y)):
                if 0 <= nx < cols and 0 <= ny < self.rows and free[ny, nx]:
                    self.neighbours[v].append(int(ny) * cols + int(nx))
        # The same graph as the step kernels take it (services.fleet.pibt_kernels).
        self._nbr = [NONE] * (4 * self.rows * cols)
        for v, around in enumerate(self.neighbours):
            self._nbr[4 * v:4 * v + len(around)] = around
        self._ncount = [len(around) for around in self.neighbours]
        self._cut_cache: _Cuts | None = None  # the graph's cut cells, once a plan needs them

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
            fields = distance_fields(self.blocked, goals).reshape(-1, size)
            self._fields_of = (key, fields.tolist(), fields.ravel().astype(np.int64))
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
                # Every other try without the pocket holds: a few robots' LaCAM gets out of
                # a pocket by itself, and a robot held outside until the deeper ones are in
                # can cost moves.
                found.append(self.plan(starts, goals, time_limit_s=time_limit_s,
                                       holds=k % 2 == 0))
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
             max_nodes: int = 200_000, holds: bool = True) -> Plan:
        """A plan from ``starts`` to ``goals`` (distinct free cells); :class:`NoPlan` if none.
        ``holds``: goals in a pocket fill from the deepest (see :meth:`_pocket_holds`).

        The first plan found, along the cheapest way the search knows to it (LaCAM*'s
        rewiring: a configuration reached again more cheaply takes the cheaper way).

        With holds, a search that has not found it within SOLO_STEPS PIBT steps is joined
        by a second, whose held agents gain no priority while they wait (see
        :class:`_Search`); the two take turns of SLICE_STEPS steps, and the first plan
        either finds is the plan. Each unties knots the other does not: over 160
        400-agent instances, one had no plan within 10 s with the held agents' priority
        growing, another without; each took well under a second the other way."""
        n = len(starts)
        if self._jit_for(n):
            jit_step()  # compiled once a process, before the clock starts: not the search's time
        t0 = time.perf_counter()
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
        self._kernel_args(n, holds)
        start = tuple(self.index(s) for s in starts)
        self._goal_arr = np.asarray(self._goal, dtype=np.int64)
        # Ties in the first priorities: the agent with further to go first.
        first = np.array([self._dist[i][start[i]] / size for i in range(n)])
        searches = [_Search(self, start, first, patient=False)]
        deadline = t0 + time_limit_s
        turn = 0
        while True:
            tried = sum(len(x.explored) for x in searches)
            if time.perf_counter() > deadline or tried > max_nodes:
                raise NoPlan(f"no plan within {time_limit_s:g} s and {max_nodes} "
                             f"configurations ({tried} tried)")
            if len(searches) == 1 and self._holds and searches[0].steps >= SOLO_STEPS:
                searches.append(_Search(self, start, first, patient=True))
            search = searches[turn % len(searches)]
            turn += 1
            found = search.run(SLICE_STEPS, deadline)
            if found is not None:
                return Plan(self._backtrack(found), sum(len(x.explored) for x in searches),
                            time.perf_counter() - t0)
            if search.exhausted:
                raise NoPlanExists("no plan exists: every configuration reachable was tried")

    # --- the search's parts ---------------------------------------------------------------

    def _node(self, config: tuple[int, ...], parent: _Node | None,
              priorities: np.ndarray | None = None, patient: bool = False) -> _Node:
        """A configuration's node: its agents' priorities (from its parent's, or given) and
        their order, highest first (ties: the lower index). ``patient``: an agent held out
        of its pocket counts as at its goal."""
        arr = np.asarray(config, dtype=np.int64)
        row = self._rows(config)
        if priorities is None:
            assert parent is not None
            # Away from its goal an agent's priority grows by one a step; at it, it drops back
            # to its fraction (the first tie-break), so agents still on their way go first.
            p = parent.priorities
            going = arr != self._goal_arr
            if patient:
                going &= np.asarray(row) == np.arange(len(config))
            priorities = np.where(going, p + 1.0, p - np.floor(p))
        order = np.argsort(-priorities, kind="stable")
        return _Node(config, parent, priorities, order if self._jit else order.tolist(),
                     focus=[int(order[0])], arr=arr if self._jit else None,
                     off=arr != self._goal_arr if self._jit else None,
                     row=np.asarray(row, dtype=np.int64) if self._jit else row)

    def _focus(self, node: _Node) -> list[int]:
        """The agents the constraints fix, in order: those near the first in order first
        (the one longest off its goal): a knot of agents holds it up, and PIBT's own order
        reaches those agents (at their goals, so last) only after every combination of the
        others' moves. Made when a constraint needs more than the first (most
        configurations are left before then)."""
        arr = np.asarray(node.config, dtype=np.int64)
        top = int(node.order[0])
        xs, ys = arr % self.cols, arr // self.cols
        near = np.abs(xs - xs[top]) + np.abs(ys - ys[top])
        return np.lexsort((-node.priorities, near)).tolist()

    def _rows(self, config: tuple[int, ...]) -> list[int]:
        """Each agent's distance field in ``config``: its goal's, but one that keeps it out
        of its pocket while an agent whose goal lies behind its own is not yet in."""
        row = list(range(len(config)))
        for agent, deeper, inside, field_row in self._holds:
            if any(config[a] not in inside for a in deeper):
                row[agent] = field_row
        return row

    def _pocket_holds(self, n: int) -> tuple[
            list[tuple[int, tuple[int, ...], frozenset[int], int]], list[list[int]]]:
        """Goals one behind another in a pocket (a part of the grid that only one cell leads
        into: a dead end, or a tree of them): the agent whose goal lies behind another's
        must get there first (once an agent stands on the way in, nothing passes it; PIBT
        would shuttle the two in and out for ever). Per agent whose goal has goals behind
        it: those goals' agents, the cells behind its goal (once they are all there, it may
        go in), and the row of the field it heads by meanwhile (to the cells just outside
        the pocket, a bay beside its mouth if there is one: off everybody's way; none
        another's goal, where there are others); the fields."""
        cuts = self._cuts()
        goal_of = {v: i for i, v in enumerate(self._goal)}
        holds: list[tuple[int, tuple[int, ...], frozenset[int], int]] = []
        fields: list[list[int]] = []
        rows: dict[tuple[int, ...], int] = {}  # a field's targets: its row
        for agent, g in enumerate(self._goal):
            behind = cuts.behind(g)
            first = tuple(goal_of[v] for v in behind if v in goal_of)
            if not first:
                continue
            mouth, inside = cuts.pocket_of(g)
            outside = [u for u in self.neighbours[mouth] if u not in inside]
            outside = [u for u in outside if len(self.neighbours[u]) == 1] or outside
            # Not on another's goal: waiting there, it held that one up too.
            outside = [u for u in outside if u not in goal_of] or outside
            key = tuple(sorted(outside))
            if key not in rows:
                rows[key] = n + len(fields)
                fields.append(self._field_to(outside))
            holds.append((agent, first, frozenset(behind), rows[key]))
        return holds, fields

    def _cuts(self) -> _Cuts:
        """The grid's cut cells and pockets (computed once per grid)."""
        if self._cut_cache is None:
            self._cut_cache = _Cuts(self.neighbours)
        return self._cut_cache

    def _field_to(self, targets: list[int]) -> list[int]:
        """Steps from every free cell to the nearest of ``targets`` (unreachable: the size)."""
        size = self.rows * self.cols
        out = [size] * size
        queue = deque(targets)
        for t in targets:
            out[t] = 0
        while queue:
            v = queue.popleft()
            for u in self.neighbours[v]:
                if out[u] == size:
                    out[u] = out[v] + 1
                    queue.append(u)
        return out

    def _cost(self, a: _Node, b: _Node) -> int:
        """A step's cost: the agents not at their goals before and after it (what the sum
        of costs counts)."""
        if self._jit:
            return int(np.count_nonzero(a.off | b.off))
        goal = self._goal
        return sum(1 for i, (u, v) in enumerate(zip(a.config, b.config))
                   if u != goal[i] or v != goal[i])

    def _rewire(self, node: _Node, seen: _Node) -> None:
        """LaCAM*'s rewiring: reached again more cheaply through ``node``, ``seen`` and what
        was reached from it take the cheaper way (so the plan backtracked is the cheapest
        the search knows)."""
        cost = node.g + node.nexts[seen]
        if cost >= seen.g:
            return
        seen.g, seen.parent = cost, node
        queue = [seen]
        while queue:
            at = queue.pop()
            for nxt, step in at.nexts.items():
                cost = at.g + step
                if cost < nxt.g:
                    nxt.g, nxt.parent = cost, at
                    queue.append(nxt)

    def _backtrack(self, node: _Node) -> list[list[Cell]]:
        configs = []
        at: _Node | None = node
        while at is not None:
            configs.append(at.config)
            at = at.parent
        steps = np.array(configs[::-1], dtype=np.int64)  # [t, agent]
        xs, ys = (steps % self.cols).T.tolist(), (steps // self.cols).T.tolist()
        return [list(zip(x, y)) for x, y in zip(xs, ys)]

    def _kernel_args(self, n: int, holds: bool = True) -> None:
        """The step kernel, and what it takes, for ``n`` agents: lists for the plain one,
        arrays for the compiled one."""
        size = self.rows * self.cols
        jit = self._jit_for(n)
        flat = self._fields_of[2]  # the goals' fields, as _fields computed them for this plan
        self._holds, extra = self._pocket_holds(n) if holds else ([], [])
        if extra:
            flat = np.concatenate([flat, np.asarray(extra, dtype=np.int64).ravel()])
        self._np_rng = np.random.default_rng(self._rng.getrandbits(64))
        if jit:
            self._kernel = jit_step()
            self._args = [np.asarray(self._nbr, dtype=np.int64),
                          np.asarray(self._ncount, dtype=np.int64), flat]
            self._scratch = [np.full(size, NONE, dtype=np.int64),
                             np.full(size, NONE, dtype=np.int64),
                             np.full(n, NONE, dtype=np.int64), np.zeros(n, dtype=np.int64),
                             np.zeros(5 * (n + 1), dtype=np.int64),
                             np.zeros(5 * (n + 1), dtype=np.float64)]
        else:
            self._kernel = _k_step
            self._args = [self._nbr, self._ncount, flat.tolist()]
            self._scratch = [[NONE] * size, [NONE] * size, [NONE] * n, [0] * n,
                             [0] * (5 * (n + 1)), [0.0] * (5 * (n + 1))]
        self._jit = jit

    def _jit_for(self, n: int) -> bool:
        """PIBT's step compiled for ``n`` agents (or plain Python)?"""
        return self.backend == "jit" or (self.backend == "auto" and n >= JIT_MIN_AGENTS)

    def _step(self, node: _Node, low: _Constraint,
              ties: np.random.Generator) -> tuple[int, ...] | None:
        """One PIBT step from ``node`` under ``low``'s constraints; None if none fits them."""
        size = self.rows * self.cols
        # This step's tie-break between cells equally near: one draw per cell (from ``ties``).
        tie = ties.random(size)
        nbr, ncount, dist = self._args
        occ_from, occ_to, to, state, opts, keys = self._scratch
        who, where = low.pairs()
        if self._jit:
            config, order = node.arr, node.order
            who, where = np.asarray(who, dtype=np.int64), np.asarray(where, dtype=np.int64)
        else:
            config, order, tie = node.config, node.order, tie.tolist()
        ok = self._kernel(config, order, who, where, low.depth, nbr, ncount, dist, node.row, tie,
                          occ_from, occ_to, to, state, opts, keys, size)
        if not ok:
            return None
        return tuple(to.tolist()) if self._jit else tuple(to)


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
