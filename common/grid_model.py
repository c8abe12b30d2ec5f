"""The mission's grid: blocked cells, the seed's forget counters, the distance field.

Pure code: the mapping role owns one :class:`GridModel` and publishes what it
returns; other roles keep a replica with :meth:`GridModel.apply_delta`.

Forgetting (the seed, section 2.2): an observed cone gets a counter of
``forget_after_moves``; every completed move (and every re-scan while no
path exists) is one tick that lowers every counter by one, and at zero the
cell is free again, so dead ends get retried and moved cones are noticed.
Cones from a known map are permanent (counter -1), and so are observed
cones when ``forget_after_moves`` is 0.
"""

from __future__ import annotations

import zlib
from typing import Iterable

import numpy as np

from common.errors import MessageError
from common.cells import Cell, in_bounds
from common.mapfile import DEFAULT_CELL_SIZE_M, MapSpec
from common.messages import GridDelta, GridState
from common.wavefront import Wavefront

PERMANENT = -1

Change = tuple[int, int, bool, int]  # x, y, blocked, counter


class GridModel:
    """Blocked cells with forget counters, and their distance-to-goal field."""

    def __init__(self, rows: int, cols: int, start: Cell, goal: Cell,
                 permanent: np.ndarray | None = None, forget_after_moves: int = 0,
                 unknown_map: bool = False, backend: str = "auto",
                 cell_size_m: float = DEFAULT_CELL_SIZE_M) -> None:
        self.rows, self.cols = rows, cols
        self.cell_size_m = cell_size_m
        self.start, self.goal = start, goal
        self.forget_after_moves = forget_after_moves
        self.unknown_map = unknown_map
        mask = np.zeros((rows, cols), dtype=bool) if permanent is None else permanent.astype(bool)
        self.wavefront = Wavefront(mask, goal, backend=backend)
        self._permanent = mask.copy()
        self._aging: dict[int, int] = {}  # flat index y*cols+x -> moves left
        self.rev = 1
        self.replans = 0

    @classmethod
    def from_spec(cls, spec: MapSpec, backend: str = "auto") -> "GridModel":
        """The grid a mission starts with: the map's cones, or none if they are unknown."""
        known = None if spec.unknown_map else spec.blocked_mask()
        return cls(spec.rows, spec.cols, spec.start, spec.goal, known,
                   spec.forget_after_moves, spec.unknown_map, backend, spec.cell_size_m)

    # --- queries -----------------------------------------------------------------

    @property
    def field(self) -> np.ndarray:
        return self.wavefront.field

    @property
    def unreachable(self) -> int:
        return self.wavefront.unreachable

    def blocked_count(self) -> int:
        return int(np.count_nonzero(self.wavefront.blocked))

    def blocked_cells(self) -> list[Cell]:
        ys, xs = np.nonzero(self.wavefront.blocked)
        return [(int(x), int(y)) for y, x in zip(ys, xs)]

    def counter(self, cell: Cell) -> int:
        """Moves left before ``cell`` is forgotten; -1 permanent; 0 free."""
        idx = cell[1] * self.cols + cell[0]
        if self._permanent[cell[1], cell[0]]:
            return PERMANENT
        return self._aging.get(idx, 0)

    def counters(self) -> dict[Cell, int]:
        """Every aging cell and its counter."""
        return {(i % self.cols, i // self.cols): c for i, c in self._aging.items()}

    # --- updates -------------------------------------------------------------------

    def observe(self, cells: Iterable[tuple[int, int, bool]]) -> list[Change]:
        """Apply observed cells (x, y, blocked); return the changes, in order.

        A blocked observation (re)starts the cell's counter; a free one clears
        the cell. Raises ValueError for a cell outside the grid, before
        anything changes.
        """
        items = [(int(x), int(y), bool(b)) for x, y, b in cells]
        for x, y, _ in items:
            if not in_bounds((x, y), self.rows, self.cols):
                raise ValueError(f"cell ({x}, {y}) is outside the {self.cols} x {self.rows} grid")
        changes: list[Change] = []
        field_changed = False
        for x, y, blocked in items:
            idx = y * self.cols + x
            if blocked:
                if self._permanent[y, x]:
                    continue
                counter = PERMANENT if self.forget_after_moves == 0 else self.forget_after_moves
                if counter == PERMANENT:
                    self._permanent[y, x] = True
                    self._aging.pop(idx, None)
                elif self._aging.get(idx) == counter:
                    continue
                else:
                    self._aging[idx] = counter
                field_changed |= self.wavefront.set_blocked((x, y), True)
                changes.append((x, y, True, counter))
            else:
                was = self._permanent[y, x] or idx in self._aging
                if not was:
                    continue
                self._permanent[y, x] = False
                self._aging.pop(idx, None)
                field_changed |= self.wavefront.set_blocked((x, y), False)
                changes.append((x, y, False, 0))
        if changes:
            self.rev += 1
        if field_changed:
            self.replans += 1
        return changes

    def set_goal(self, goal: Cell) -> None:
        """A new goal (goals as a service): the distance field is computed again towards it."""
        if not in_bounds(goal, self.rows, self.cols):
            raise ValueError(f"goal {goal} is outside the {self.cols} x {self.rows} grid")
        self.goal = goal
        self.wavefront = Wavefront(self.wavefront.blocked.copy(), goal,
                                   backend=self.wavefront.backend)
        self.rev += 1
        self.replans += 1

    def tick(self, count: int = 1) -> list[Cell]:
        """``count`` forget ticks; return the cells that became free."""
        if count <= 0:
            return []
        freed: list[Cell] = []
        for idx in list(self._aging):
            left = self._aging[idx] - count
            if left <= 0:
                del self._aging[idx]
                cell = (idx % self.cols, idx // self.cols)
                self.wavefront.set_blocked(cell, False)
                freed.append(cell)
            else:
                self._aging[idx] = left
        had_aging = bool(freed) or bool(self._aging)
        if had_aging:
            self.rev += 1
        if freed:
            self.replans += 1
        return freed

    # --- wire forms --------------------------------------------------------------------

    def delta(self, base_rev: int, ticks: int, changes: list[Change]) -> GridDelta:
        return GridDelta(rev=self.rev, base_rev=base_rev, ticks=ticks, cells=tuple(changes),
                         replans=self.replans)

    def to_state(self) -> GridState:
        blocked = self.wavefront.blocked
        flat = np.flatnonzero(blocked.reshape(-1))
        per_cell = np.where(self._permanent.reshape(-1), PERMANENT, 0).astype("<i4")
        if self._aging:
            per_cell[np.fromiter(self._aging.keys(), dtype=np.int64, count=len(self._aging))] = \
                np.fromiter(self._aging.values(), dtype=np.int32, count=len(self._aging))
        field = np.ascontiguousarray(self.field, dtype="<i4").tobytes()
        return GridState(rev=self.rev, rows=self.rows, cols=self.cols, start=self.start,
                         goal=self.goal, blocked=GridState.pack_mask(blocked),
                         counters=per_cell[flat].tobytes(), field=zlib.compress(field, 1),
                         replans=self.replans, unknown_map=self.unknown_map,
                         forget_after_moves=self.forget_after_moves,
                         cell_size_m=self.cell_size_m)

    @classmethod
    def from_state(cls, state: GridState, backend: str = "auto") -> "GridModel":
        """A replica from a full state; MessageError if the state is inconsistent."""
        for name, cell in (("start", state.start), ("goal", state.goal)):
            if not in_bounds(cell, state.rows, state.cols):
                raise MessageError(f"GridState.{name} {cell} is outside the grid")
        blocked = state.blocked_mask()
        flat = np.flatnonzero(blocked.reshape(-1))
        counters = state.counter_values(flat.size)
        permanent = np.zeros_like(blocked)
        permanent.flat[flat[counters == PERMANENT]] = True
        model = cls(state.rows, state.cols, state.start, state.goal, permanent,
                    state.forget_after_moves, state.unknown_map, backend, state.cell_size_m)
        for i, c in zip(flat[counters > 0], counters[counters > 0]):
            model._aging[int(i)] = int(c)
            model.wavefront.set_blocked((int(i) % state.cols, int(i) // state.cols), True)
        model.rev = state.rev
        model.replans = state.replans
        return model

    def apply_delta(self, delta: GridDelta) -> bool:
        """Apply a delta from the owner; False (nothing applied) if it does not follow ours.

        A delta this replica already has (``rev`` not newer) is a no-op that
        counts as applied.
        """
        if delta.rev <= self.rev and delta.base_rev <= self.rev:
            return True
        if delta.base_rev != self.rev:
            return False
        for x, y, _, _ in delta.cells:
            if not in_bounds((x, y), self.rows, self.cols):
                raise MessageError(f"GridDelta cell ({x}, {y}) is outside the grid")
        self.tick(delta.ticks)
        for x, y, blocked, counter in delta.cells:
            idx = y * self.cols + x
            self._aging.pop(idx, None)
            self._permanent[y, x] = blocked and counter == PERMANENT
            if blocked and counter > 0:
                self._aging[idx] = counter
            self.wavefront.set_blocked((x, y), blocked)
        self.rev = delta.rev
        self.replans = delta.replans
        return True
