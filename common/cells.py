"""Cells and headings: the grid's geometry, shared by every role.

Coordinates follow the seed's map file: x = column (east), y = row (north),
(0, 0) is the south-west cell. Arrays are indexed ``[y, x]``.
"""

from __future__ import annotations

import enum

Cell = tuple[int, int]


class Heading(enum.Enum):
    """The four absolute directions the robot may face or move in."""

    N = "N"
    E = "E"
    S = "S"
    W = "W"

    @classmethod
    def _missing_(cls, value: object) -> "Heading | None":
        # "n" reads as N: people type headings on the command line.
        if isinstance(value, str) and value.upper() in cls.__members__:
            return cls[value.upper()]
        return None

    @property
    def dx(self) -> int:
        return _DELTA[self][0]

    @property
    def dy(self) -> int:
        return _DELTA[self][1]

    @property
    def yaw_rad(self) -> float:
        """Yaw in the odometry frame: 0 = east, counter-clockwise positive [rad]."""
        return _YAW[self]

    @classmethod
    def nearest(cls, yaw_rad: float) -> "Heading":
        """The heading closest to ``yaw_rad`` (0 = east, counter-clockwise)."""
        import math

        def off(h: "Heading") -> float:
            return abs(math.remainder(yaw_rad - _YAW[h], 2 * math.pi))
        return min(cls, key=off)

    def step(self, cell: Cell) -> Cell:
        """The cell one move from ``cell`` in this direction."""
        return (cell[0] + self.dx, cell[1] + self.dy)

    @classmethod
    def toward(cls, origin: Cell, cell: Cell) -> "Heading | None":
        """The heading from ``origin`` straight to ``cell`` (in its row or column, any
        distance on); None for ``origin`` itself or a cell off its row and column."""
        dx, dy = cell[0] - origin[0], cell[1] - origin[1]
        if (dx == 0) == (dy == 0):
            return None
        return next(h for h in cls if h.dx * dx > 0 or h.dy * dy > 0)


_DELTA = {Heading.N: (0, 1), Heading.E: (1, 0), Heading.S: (0, -1), Heading.W: (-1, 0)}
_YAW = {Heading.E: 0.0, Heading.N: 1.5707963267948966, Heading.W: 3.141592653589793,
        Heading.S: -1.5707963267948966}

# The seed's scan order (findCones returns S, E, N, W).
SEED_SCAN_ORDER: tuple[Heading, ...] = (Heading.S, Heading.E, Heading.N, Heading.W)
# Tie-break order of the step rule when the current heading does not decide.
STEP_ORDER: tuple[Heading, ...] = (Heading.N, Heading.E, Heading.S, Heading.W)


def in_bounds(cell: Cell, rows: int, cols: int) -> bool:
    return 0 <= cell[0] < cols and 0 <= cell[1] < rows
