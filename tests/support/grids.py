"""Occupancy grids for tests and benchmarks: random fields, perfect mazes, Moving AI maps.

Moving AI format: N. Sturtevant, "Benchmarks for Grid-Based Pathfinding",
IEEE TCIAIG 4(2), 2012. A header (``type octile`` / ``height H`` /
``width W`` / ``map``, or the short ``height``/``width``/``free``/``obstacle``
form), then H rows of W characters, the first row at the top (north);
``.`` and ``G`` are passable, anything else is blocked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.cells import Cell

PASSABLE = frozenset(".GS")


def random_grid(rows: int, cols: int, density: float, seed: int) -> np.ndarray:
    """A bool grid, indexed [y, x], with each cell blocked with probability ``density``."""
    rng = np.random.default_rng(seed)
    return rng.random((rows, cols)) < density


def perfect_maze(rows: int, cols: int, seed: int) -> np.ndarray:
    """A perfect maze (one path between any two free cells), corridors one cell wide.

    Free cells sit at even (y, x); walls between them are knocked down by a
    randomised depth-first search, so corridors are long and winding: the
    worst case for frontier-at-a-time BFS tricks.
    """
    rng = np.random.default_rng(seed)
    blocked = np.ones((rows, cols), dtype=bool)
    cy, cx = (rows + 1) // 2, (cols + 1) // 2
    visited = np.zeros((cy, cx), dtype=bool)
    stack = [(0, 0)]
    visited[0, 0] = True
    blocked[0, 0] = False
    steps = ((0, 1), (1, 0), (0, -1), (-1, 0))
    while stack:
        y, x = stack[-1]
        options = [(y + dy, x + dx) for dy, dx in steps
                   if 0 <= y + dy < cy and 0 <= x + dx < cx and not visited[y + dy, x + dx]]
        if not options:
            stack.pop()
            continue
        ny, nx = options[int(rng.integers(len(options)))]
        visited[ny, nx] = True
        blocked[2 * ny, 2 * nx] = False
        blocked[y + ny, x + nx] = False  # the wall between (2y, 2x) and (2ny, 2nx)
        stack.append((ny, nx))
    return blocked


def read_movingai(path: str | Path) -> np.ndarray:
    """A Moving AI ``.map`` file as a bool grid indexed [y, x], y = 0 at the south."""
    lines = Path(path).read_text().splitlines()
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].split(" ", 1)[0] in ("type", "height", "width", "map",
                                                             "free", "obstacle"):
        parts = lines[i].split(maxsplit=1)
        header[parts[0]] = parts[1] if len(parts) > 1 else ""
        i += 1
        if parts[0] == "map":
            break
    height, width = int(header["height"]), int(header["width"])
    rows = lines[i:i + height]
    if len(rows) != height or any(len(r) < width for r in rows):
        raise ValueError(f"{path}: expected {height} rows of {width} characters")
    grid = np.array([[ch not in PASSABLE for ch in r[:width]] for r in rows], dtype=bool)
    return grid[::-1].copy()  # file rows run north to south; ours south to north


def far_free_cells(blocked: np.ndarray, seed: int) -> tuple[Cell, Cell]:
    """A goal and a start on free cells, the start far from the goal if possible."""
    free = np.argwhere(~blocked)
    if len(free) == 0:
        raise ValueError("the grid has no free cell")
    rng = np.random.default_rng(seed)
    gy, gx = free[int(rng.integers(len(free)))]
    far = free[np.argmax(np.abs(free[:, 0] - gy) + np.abs(free[:, 1] - gx))]
    return (int(gx), int(gy)), (int(far[1]), int(far[0]))
