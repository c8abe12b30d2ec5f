"""Wavefront planner: the seed's BFS distance-to-goal field, full and incremental.

Reference: the seed, section 2.1 ("Mappa"): every cell starts at rows*cols,
the goal gets 0 and goes in a queue; cells are popped in FIFO order and each
free neighbour whose distance is strictly greater than the popped cell's + 1
gets that value and is queued. Blocked cells are skipped. O(rows*cols).
Section 2.2: the robot steps to the neighbour with the lowest distance.

Incremental updates (one cell blocked or freed) touch only the cells whose
distance changes:

- freeing a cell can only shorten paths, so a BFS from it relaxes exactly the
  cells that get closer;
- blocking a cell invalidates the cells whose every shortest path ran through
  it. They are found level by level (a cell is invalid when none of its
  neighbours one step closer to the goal is still valid), reset, and refilled
  from their valid border with a two-queue Dijkstra (sorted seeds merged with
  a FIFO; unit weights keep the FIFO sorted). When that set grows past a
  fraction of the grid the update gives up and recomputes in full, so it is
  never much slower than a full recompute.

The kernels are written in the Python subset numba compiles. On small grids
they run as plain Python (the lab mat needs microseconds, and importing numba
costs a quarter of a second and ~60 MB); on large grids they are JIT-compiled
with ``cache=True``, so the compile cost is paid once per machine (``make``
warms the cache at install time) and not at a mission's start.

Internally arrays are flat and padded (see the kernels); ``blocked`` is uint8
(1 = blocked), distances int32.
"""

from __future__ import annotations

import logging
import threading
from typing import Callable, Sequence

import numpy as np

from common.cells import STEP_ORDER, Cell, Heading, in_bounds

logger = logging.getLogger(__name__)

# Grids up to this many cells use the plain-Python kernels.
SMALL_GRID_CELLS = 4096
# An incremental block gives up past this fraction of the grid and recomputes
# in full. Measured (bench/planner.py): a repair costs ~50-80 ns per changed
# cell and breaks even with a full BFS near 20% of the grid. At 1/64 a repair
# that completes stays under ~1 ms on 1000 x 1000, and one that gives up has
# wasted only a few percent of a full BFS on the cells it visited.
INCREMENTAL_LIMIT_FRACTION = 1 / 64


# --- kernels (numba subset; also valid plain Python) -------------------------
# Kernels see the grid padded with a blocked border one cell wide: ``w`` is
# the padded width, and the neighbours of ``u`` are u + w, u + 1, u - w, u - 1
# with no bounds checks; border cells of ``dist`` are never read.

def _k_bfs(blocked, w, dist, queue, tail):
    """Relax outwards from the ``tail`` cells already queued; return the cells queued.

    The seeds must carry their distances in ``dist``. This is the seed's
    BFS: a free neighbour gets d + 1 only when it holds more.
    """
    head = 0
    # The hot loop of the planner, unrolled by hand over the four neighbours.
    while head < tail:
        u = queue[head]
        head += 1
        nd = dist[u] + 1
        v = u + w
        if blocked[v] == 0 and dist[v] > nd:
            dist[v] = nd
            queue[tail] = v
            tail += 1
        v = u + 1
        if blocked[v] == 0 and dist[v] > nd:
            dist[v] = nd
            queue[tail] = v
            tail += 1
        v = u - w
        if blocked[v] == 0 and dist[v] > nd:
            dist[v] = nd
            queue[tail] = v
            tail += 1
        v = u - 1
        if blocked[v] == 0 and dist[v] > nd:
            dist[v] = nd
            queue[tail] = v
            tail += 1
    return tail


def _k_block_collect(blocked, w, unreachable, idx, dist, mark, stamp, order, limit):
    """``idx`` was just blocked: mark the cells whose distance must grow.

    A cell one step farther than a marked cell is marked too unless another
    unmarked free neighbour is one step closer to the goal (it still has a
    shortest path). FIFO order visits the cells level by level, so every
    marked cell of a level is known before the next level is judged.
    Returns how many (``idx`` included, first in ``order``), or -1 past ``limit``.
    """
    if dist[idx] >= unreachable:
        return 0
    mark[idx] = stamp
    order[0] = idx
    head = 0
    tail = 1
    while head < tail:
        u = order[head]
        head += 1
        du = dist[u]
        for k in range(4):
            v = u + w if k == 0 else (u + 1 if k == 1 else (u - w if k == 2 else u - 1))
            if blocked[v] != 0 or mark[v] == stamp or dist[v] != du + 1:
                continue
            supported = False
            for j in range(4):
                s = v + w if j == 0 else (v + 1 if j == 1 else (v - w if j == 2 else v - 1))
                if blocked[s] == 0 and mark[s] != stamp and dist[s] == du:
                    supported = True
                    break
            if supported:
                continue
            mark[v] = stamp
            order[tail] = v
            tail += 1
            if tail > limit:
                return -1
    return tail


def _k_block_seeds(blocked, w, unreachable, dist, order, count, seed_cell, seed_dist):
    """Reset the marked cells and list their border seeds; return how many seeds."""
    for i in range(count):
        dist[order[i]] = unreachable
    ns = 0
    for i in range(1, count):
        c = order[i]
        best = unreachable
        for k in range(4):
            v = c + w if k == 0 else (c + 1 if k == 1 else (c - w if k == 2 else c - 1))
            if blocked[v] == 0 and dist[v] + 1 < best:
                best = dist[v] + 1
        if best < unreachable:
            seed_cell[ns] = c
            seed_dist[ns] = best
            ns += 1
    return ns


def _k_block_refill(blocked, w, dist, mark, stamp, seed_cell, seed_dist, ns, queue, queue_dist):
    """Refill the marked region from sorted seeds (two-queue Dijkstra)."""
    si = 0
    head = 0
    tail = 0
    while si < ns or head < tail:
        if si < ns and (head == tail or seed_dist[si] <= queue_dist[head]):
            u = seed_cell[si]
            du = seed_dist[si]
            si += 1
            if du >= dist[u]:
                continue
            dist[u] = du
        else:
            u = queue[head]
            du = queue_dist[head]
            head += 1
            if du != dist[u]:
                continue
        nd = du + 1
        for k in range(4):
            v = u + w if k == 0 else (u + 1 if k == 1 else (u - w if k == 2 else u - 1))
            if mark[v] == stamp and blocked[v] == 0 and dist[v] > nd:
                dist[v] = nd
                queue[tail] = v
                queue_dist[tail] = nd
                tail += 1
    return tail


_PY_KERNELS = {
    "bfs": _k_bfs, "collect": _k_block_collect,
    "seeds": _k_block_seeds, "refill": _k_block_refill,
}
_jit_kernels: dict[str, Callable] | None = None
_jit_lock = threading.RLock()


def jit_kernels() -> dict[str, Callable]:
    """The numba-compiled kernels, loaded from the on-disk cache (compiled if absent).

    Every kernel is run once here so that all are loaded up front, and then
    the pages of LLVM's own code are handed back to the kernel (see
    :func:`_release_compiler_pages`): they are needed to load the kernels,
    not to run them.
    """
    global _jit_kernels
    with _jit_lock:
        if _jit_kernels is None:
            import numba  # deferred: ~0.25 s and ~60 MB, only for large grids

            # Importing numba touches ~40 MB of LLVM that loading kernels does
            # not need again: give it back now, to keep the peak down too.
            _release_compiler_pages()
            opts = {"cache": True, "nogil": True, "boundscheck": False}
            _jit_kernels = {name: numba.njit(**opts)(fn) for name, fn in _PY_KERNELS.items()}
            warm_up()
            _release_compiler_pages()
        return _jit_kernels


def warm_up() -> None:
    """Compile (or load from cache) every JIT kernel by running it once."""
    wf = Wavefront(np.zeros((80, 80), dtype=bool), (0, 0), backend="jit")
    # Blocking (1, 0) next to the goal invalidates (2, 0) and refills it from
    # (2, 1): every kernel runs, and so every signature is compiled.
    wf.set_blocked((1, 0), True)
    wf.set_blocked((1, 0), False)


def _release_compiler_pages() -> None:
    """Give back the resident pages of libllvmlite's code (``madvise(MADV_PAGEOUT)``).

    Loading cached kernels runs LLVM, which touches ~70 MB of the shared
    library's code; once loaded, the kernels are plain machine code and LLVM
    is idle. Those pages are clean and file-backed, so the kernel can drop
    them and fault them back in if a new signature is ever compiled. Linux
    5.4 or newer; elsewhere this does nothing.
    """
    import ctypes

    madv_pageout = 21
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        madvise = libc.madvise
        madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
        with open("/proc/self/maps") as maps:
            regions = [line.split() for line in maps if "libllvmlite" in line]
    except (OSError, AttributeError):
        return
    for parts in regions:
        start, end = (int(v, 16) for v in parts[0].split("-"))
        madvise(start, end - start, madv_pageout)


# --- public API ---------------------------------------------------------------

class Wavefront:
    """A distance-to-goal field that follows blocks and frees incrementally.

    ``blocked`` is a bool array of shape (rows, cols), indexed [y, x]; ``goal``
    is (x, y). ``backend`` is ``"auto"`` (plain Python up to
    ``SMALL_GRID_CELLS`` cells, JIT above), ``"python"`` or ``"jit"``.
    """

    def __init__(self, blocked: np.ndarray, goal: Cell, backend: str = "auto") -> None:
        if blocked.ndim != 2 or blocked.shape[0] < 1 or blocked.shape[1] < 1:
            raise ValueError("blocked must be a non-empty 2-D array")
        self.rows, self.cols = (int(s) for s in blocked.shape)
        self.n = self.rows * self.cols
        if backend == "auto":
            backend = "python" if self.n <= SMALL_GRID_CELLS else "jit"
        if backend not in ("python", "jit"):
            raise ValueError(f"unknown backend {backend!r}")
        self.backend = backend
        self._k = _PY_KERNELS if backend == "python" else jit_kernels()
        self._w = self.cols + 2
        padded = np.ones((self.rows + 2, self._w), dtype=np.uint8)
        padded[1:-1, 1:-1] = blocked
        self._blocked = padded.reshape(-1)
        self._dist_2d = np.full((self.rows + 2, self._w), self.n, dtype=np.int32)
        self._dist = self._dist_2d.reshape(-1)
        size = padded.size
        self._limit = max(64, int(self.n * INCREMENTAL_LIMIT_FRACTION))
        self._queue = np.empty(size, dtype=np.int32)
        # A repair's FIFO holds each marked cell at most once: limit entries.
        self._queue_dist = np.empty(self._limit + 1, dtype=np.int32)
        self._mark = np.zeros(size, dtype=np.int32)
        self._stamp = 0
        self.full_recomputes = 0
        self._goal = self._index(goal)
        self.recompute()

    def _index(self, cell: Cell) -> int:
        if not in_bounds(cell, self.rows, self.cols):
            raise ValueError(f"cell {cell} is outside the {self.cols} x {self.rows} grid")
        return (cell[1] + 1) * self._w + cell[0] + 1

    @property
    def goal(self) -> Cell:
        return (self._goal % self._w - 1, self._goal // self._w - 1)

    @property
    def unreachable(self) -> int:
        """The value of unreachable and blocked cells: rows*cols."""
        return self.n

    @property
    def field(self) -> np.ndarray:
        """The distance field, shape (rows, cols), a read-only view."""
        view = self._dist_2d[1:-1, 1:-1].view()
        view.flags.writeable = False
        return view

    @property
    def blocked(self) -> np.ndarray:
        """The blocked mask, shape (rows, cols), a bool copy."""
        return self._blocked.reshape(self.rows + 2, self._w)[1:-1, 1:-1].astype(bool)

    def is_blocked(self, cell: Cell) -> bool:
        return bool(self._blocked[self._index(cell)])

    def distance(self, cell: Cell) -> int:
        return int(self._dist[self._index(cell)])

    def recompute(self) -> None:
        """Full BFS from the goal."""
        self._dist.fill(self.n)
        self.full_recomputes += 1
        if not self._blocked[self._goal]:
            self._relax_from(self._goal, 0)

    def _relax_from(self, idx: int, distance: int) -> None:
        self._dist[idx] = distance
        self._queue[0] = idx
        self._k["bfs"](self._blocked, self._w, self._dist, self._queue, 1)

    def set_blocked(self, cell: Cell, blocked: bool) -> bool:
        """Block or free one cell and update the field; True if the cell changed."""
        idx = self._index(cell)
        if bool(self._blocked[idx]) == blocked:
            return False
        self._blocked[idx] = 1 if blocked else 0
        if not blocked:
            # Freeing only shortens paths: relax from the cell, if it is reachable.
            best = 0 if idx == self._goal else min(
                (int(self._dist[v]) + 1 for v in (idx + self._w, idx + 1, idx - self._w, idx - 1)
                 if not self._blocked[v]), default=self.n)
            if best < self.n:
                self._relax_from(idx, best)
            return True
        self._next_stamp()
        count = self._k["collect"](self._blocked, self._w, self.n, idx, self._dist,
                                   self._mark, self._stamp, self._queue, self._limit)
        if count < 0:
            self.recompute()
            return True
        if count == 0:
            self._dist[idx] = self.n
            return True
        seed_cell = np.empty(count, dtype=np.int32)
        seed_dist = np.empty(count, dtype=np.int32)
        ns = self._k["seeds"](self._blocked, self._w, self.n, self._dist, self._queue, count,
                              seed_cell, seed_dist)
        if ns:
            order = np.argsort(seed_dist[:ns], kind="stable")
            self._k["refill"](self._blocked, self._w, self._dist, self._mark, self._stamp,
                              seed_cell[:ns][order], seed_dist[:ns][order], ns,
                              self._queue, self._queue_dist)
        return True

    def _next_stamp(self) -> None:
        self._stamp += 1
        if self._stamp >= 2**31 - 1:
            self._mark[:] = 0
            self._stamp = 1


def distance_field(blocked: np.ndarray, goal: Cell) -> np.ndarray:
    """BFS distance to ``goal`` (x, y) for a bool ``blocked`` array indexed [y, x].

    Returns an int32 array of the same shape; unreachable and blocked cells
    hold rows*cols.
    """
    return np.array(Wavefront(blocked, goal).field)


def distance_fields(blocked: np.ndarray, goals: Sequence[Cell]) -> np.ndarray:
    """:func:`distance_field` for many goals at once: int32 of shape (len(goals), rows, cols).

    One breadth-first front per goal, all grown together a ring at a time with
    array operations: for a fleet's hundreds of goals on a small grid this is
    ~10x quicker than hundreds of single fields.
    """
    rows, cols = blocked.shape
    n = rows * cols
    dist = np.full((len(goals), rows, cols), n, dtype=np.int32)
    if not goals:
        return dist
    free = ~np.asarray(blocked, dtype=bool)
    front = np.zeros(dist.shape, dtype=bool)
    index = np.arange(len(goals))
    xs = np.array([g[0] for g in goals])
    ys = np.array([g[1] for g in goals])
    front[index, ys, xs] = free[ys, xs]
    seen = front.copy()
    level = 0
    while front.any():
        dist[front] = level
        grown = np.zeros_like(front)
        grown[:, 1:, :] |= front[:, :-1, :]
        grown[:, :-1, :] |= front[:, 1:, :]
        grown[:, :, 1:] |= front[:, :, :-1]
        grown[:, :, :-1] |= front[:, :, 1:]
        front = grown & free & ~seen
        seen |= front
        level += 1
    return dist


def next_step(field: np.ndarray, cell: Cell, prefer: Heading | None = None,
              order: Sequence[Heading] = STEP_ORDER) -> Heading | None:
    """The seed's step rule: the in-bounds neighbour with the lowest distance.

    Only a neighbour strictly closer than ``cell`` counts, so at the goal, or
    where no path exists, the answer is None. Ties go to ``prefer`` (the
    current heading, which saves a rotation), then to ``order`` (N, E, S, W).
    """
    rows, cols = field.shape
    here = int(field[cell[1], cell[0]])
    best: Heading | None = None
    best_d = here
    candidates = list(order)
    if prefer is not None:
        candidates.remove(prefer)
        candidates.insert(0, prefer)
    for heading in candidates:
        x, y = heading.step(cell)
        if 0 <= x < cols and 0 <= y < rows:
            d = int(field[y, x])
            if d < best_d:
                best, best_d = heading, d
    return best


def follow(field: np.ndarray, start: Cell, max_len: int | None = None,
           prefer: Heading | None = None) -> list[Cell]:
    """Cells visited by repeated steps from ``start`` (start first).

    The last cell is the goal when one is reachable; just ``[start]`` when not.
    With ``prefer`` the current heading carries through the steps.
    """
    path = [start]
    cell = start
    limit = field.size if max_len is None else max_len
    heading = prefer
    while len(path) <= limit:
        step = next_step(field, cell, heading)
        if step is None:
            break
        heading = step
        cell = step.step(cell)
        path.append(cell)
    return path


def reference_distance_field(blocked: np.ndarray, goal: Cell) -> np.ndarray:
    """A plain-Python deque BFS with the seed's semantics, for tests and benches."""
    from collections import deque

    rows, cols = blocked.shape
    n = rows * cols
    dist = [[n] * cols for _ in range(rows)]
    gx, gy = goal
    if not blocked[gy, gx]:
        dist[gy][gx] = 0
        queue = deque([(gx, gy)])
        grid = blocked.tolist()
        while queue:
            x, y = queue.popleft()
            nd = dist[y][x] + 1
            for nx, ny in ((x, y + 1), (x + 1, y), (x, y - 1), (x - 1, y)):
                if 0 <= nx < cols and 0 <= ny < rows and not grid[ny][nx] and dist[ny][nx] > nd:
                    dist[ny][nx] = nd
                    queue.append((nx, ny))
    return np.array(dist, dtype=np.int32)
