"""A multi-agent plan executed by cell hand-overs: robots whose moves take uneven time.

Reference: Hönig et al., "Persistent and Robust Execution of MAPF Schedules in
Warehouses" (RA-L 2019): the action dependency graph. Written here from its
description, in the form a grid of cells needs.

A plan says where each robot is at every time step. Real robots do not keep
time steps: one drives a cell in 2 s, another on a slow link in 10 s, a third
stalls. What must hold is only the order in which the plan sends robots
through each cell. So each robot gets its plan's cells with the waits left out,
and each cell the list of its visits in plan order; a robot may drive into
its next cell when its visit is that cell's next one and the visitor before it
has arrived in the cell after (it is out, not on its way out). A robot on its
way holds every cell from the one it left to the one it drives to; it may be
given a straight run of several cells at once, each of them enterable now
(it then asks for nothing until it arrives at the run's end, so its grant
waits on no one and the waits still cannot go round in a circle).

That ordering is the plan's, and the plan has no two robots in one cell at
one step, no swaps and no rotations (:mod:`services.fleet.mapf`), so the
waits never go round in a circle: delays cost time, never a collision or a
deadlock, whatever the robots' speeds (the paper's result).

Pure code: the coordinator feeds it arrivals and asks it who may go.
"""

from __future__ import annotations

from dataclasses import dataclass

from common.cells import Cell


@dataclass(frozen=True)
class Visit:
    """A robot's ``index``-th cell on its route."""

    robot: str
    index: int


class Handover:
    """Routes and the per-cell order of visits; each robot's progress along its route."""

    def __init__(self, paths: dict[str, list[Cell]],
                 driving: dict[str, tuple[Cell, ...]] | None = None) -> None:
        """``paths``: the plan. ``driving``: robots on their way when it was made (planned
        from the cell they drive to): the cells they hold, that one last; their routes begin
        with those cells, held until they arrive, and so before every other visit."""
        driving = driving or {}
        self.routes: dict[str, list[Cell]] = {}
        timed: dict[Cell, list[tuple[int, int, Visit]]] = {}
        for rank, (robot, path) in enumerate(paths.items()):
            held = list(driving.get(robot, ()))[:-1]
            route: list[Cell] = []
            for t, cell in [(k - len(held), c) for k, c in enumerate(held)] + list(enumerate(path)):
                if route and route[-1] == cell:
                    continue  # a wait: the robot stays
                timed.setdefault(cell, []).append((t, rank, Visit(robot, len(route))))
                route.append(cell)
            self.routes[robot] = route
        # Plan order per cell (the plan never has two robots enter one cell at one step).
        self._visits = {cell: [v for _, _, v in sorted(vs, key=lambda e: (e[0], e[1]))]
                        for cell, vs in timed.items()}
        # The next visit to let in, per cell; each start's first visit is the robot there.
        self._turn = {cell: 0 for cell in self._visits}
        self.at = {robot: 0 for robot in self.routes}     # each robot's index on its route
        self.moving: dict[str, int] = {}                  # robot -> the index it drives to
        for robot, route in self.routes.items():
            self._turn[route[0]] = 1
            cells = len(driving.get(robot, ())) - 1
            if cells > 0:  # on its way already: the cells up to where it drives are its
                for cell in route[1:cells + 1]:
                    self._turn[cell] += 1
                self.moving[robot] = cells

    def next_cell(self, robot: str) -> Cell | None:
        """Where the robot goes next; None at the end of its route."""
        route, k = self.routes[robot], self.at[robot]
        return route[k + 1] if k + 1 < len(route) else None

    def may_go(self, robot: str) -> bool:
        """May the robot drive into its next cell now?"""
        if robot in self.moving:
            return False
        cell = self.next_cell(robot)
        if cell is None:
            return False
        # Its visit is the cell's next, and every visit before it has left the cell.
        return self._enterable(cell, Visit(robot, self.at[robot] + 1))

    def _left(self, cell: Cell, turn: int) -> bool:
        if turn == 0:
            return True
        before = self._visits[cell][turn - 1]
        return self.at[before.robot] > before.index

    def go(self, robot: str, max_cells: int = 1) -> Cell:
        """The robot starts into its next cell (only when :meth:`may_go`), and on along a
        straight line while each next cell of its route may be entered too, up to
        ``max_cells``: the last cell of that run. It holds them all until it arrives."""
        if not self.may_go(robot):
            raise ValueError(f"{robot} may not go now")
        route, k = self.routes[robot], self.at[robot]
        end = k + 1
        while end - k < max_cells and end + 1 < len(route) and \
                _in_line(route[end - 1], route[end], route[end + 1]) and \
                self._enterable(route[end + 1], Visit(robot, end + 1)):
            end += 1
        for i in range(k + 1, end + 1):
            self._turn[route[i]] += 1
        self.moving[robot] = end
        return route[end]

    def _enterable(self, cell: Cell, visit: Visit) -> bool:
        order, turn = self._visits[cell], self._turn[cell]
        return turn < len(order) and order[turn] == visit and self._left(cell, turn)

    def cancel(self, robot: str) -> None:
        """The robot did not go after all (a cone in the way): what it was handed is free."""
        route, end = self.routes[robot], self.moving.pop(robot)
        for i in range(self.at[robot] + 1, end + 1):
            self._turn[route[i]] -= 1

    def arrived(self, robot: str) -> None:
        """The robot is in the cell it drove to: the one it left is free for the next."""
        self.at[robot] = self.moving.pop(robot)

    def done(self) -> bool:
        return not self.moving and all(self.next_cell(r) is None for r in self.routes)

    def ready(self) -> list[str]:
        """Every robot that may go now, in the plan's order of robots."""
        return [r for r in self.routes if self.may_go(r)]

    def position(self, robot: str) -> Cell:
        """The cell the robot is in (on its way: the one it left, still held)."""
        return self.routes[robot][self.at[robot]]

    def held(self) -> dict[str, tuple[Cell, ...]]:
        """The cells each robot holds: where it is, and those it drives over and to."""
        return {robot: tuple(route[self.at[robot]:self.moving.get(robot, self.at[robot]) + 1])
                for robot, route in self.routes.items()}


def _in_line(a: Cell, b: Cell, c: Cell) -> bool:
    """Is c one more step from b the way a went to b?"""
    return (c[0] - b[0], c[1] - b[1]) == (b[0] - a[0], b[1] - a[1])
