"""A robot's nav/status and truth as a client of the bus sees them (integration tests)."""

from __future__ import annotations

from typing import Any

from common.keys import Keys
from common.messages import NavStatus, SimTruth


class Watch:
    """Every ``nav/status`` of robot ``keys``, and its newest ``sim/truth``."""

    def __init__(self, bus: Any, keys: Keys, cell_m: float = 0.30) -> None:
        self.statuses: list[NavStatus] = []
        self.truth: SimTruth | None = None
        self.cell_m = cell_m
        bus.subscribe(keys.nav_status, lambda _k, p: self.statuses.append(NavStatus.decode(p)))
        bus.subscribe(keys.sim_truth, lambda _k, p: setattr(self, "truth", SimTruth.decode(p)))

    @property
    def st(self) -> list[NavStatus]:
        return self.statuses

    def idle_at(self, cell: tuple[int, int]) -> bool:
        """Waiting for a goal (``--stay``) in ``cell``."""
        return bool(self.statuses) and self.statuses[-1].state == "idle" and \
            tuple(self.statuses[-1].cell) == cell

    def true_cell(self) -> tuple[int, int] | None:
        t = self.truth
        return None if t is None else (int(t.x_m // self.cell_m), int(t.y_m // self.cell_m))
