"""The virtual brick's truth: ``sim/truth`` and ``sim/clock`` from its world, as the sim backend sends them.

With it, a mission on ``--backend virtual-nxt`` reports the collisions and the
final cell the world saw, not only what the robot believed, and the viewer
draws the true pose. A new fault, or a cell entered, goes out at once,
lossless; the rest at the sim backend's rates (``common.rates.TruthPacer``).
"""

from __future__ import annotations

from common.bus import Bus
from common.keys import Keys
from common.messages import SimClock
from common.rates import Throttle, TruthPacer
from common.simworld import Simulator


class TruthPublisher:
    """Called by the world's thread after each physics step, under the world's lock."""

    def __init__(self, bus: Bus, keys: Keys) -> None:
        self.bus, self.keys = bus, keys
        self._clock = Throttle(0.05, 0.02)
        self._truth = TruthPacer()

    def __call__(self, sim: Simulator) -> None:
        t = sim.t_s
        if self._clock.due(t):
            self.bus.put(self.keys.sim_clock, SimClock(t_s=t).encode())
        send, lossless = self._truth.due(len(sim.fault_log), sim.cell_entered(), t)
        if send:
            self.bus.put(self.keys.sim_truth, sim.truth().encode(), lossless=lossless)
