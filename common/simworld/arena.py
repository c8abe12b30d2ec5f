"""One simulated arena for a whole fleet: every robot's body on one floor, with one set of cones.

Each robot is its own :class:`Simulator` (its own motors, wheels, sensor
noise and seed), and all of them share the arena: the cones (and the map's
events, which every body applies at the same simulated time, so each sees
the same floor), and each other. A robot's sonar sees the other robots'
bodies, circles of ``body_radius_m`` (about 16 cm across), as it sees the
cones; a body that comes within two radii of another records the contact as
a fault (``touched robot bob``), as it records touching a cone.

The bodies step on one clock: whoever drives them ticks every body by the
same period, in the same order, so a run is deterministic for its seed. Pure
code, as the simulator is.
"""

from __future__ import annotations

import math
from typing import Callable, TypeVar

from common.mapfile import MapSpec
from common.simworld.params import SimParams
from common.simworld.world import Simulator

S = TypeVar("S", bound=Simulator)


class Arena:
    """Every robot of ``spec`` (a fleet file, or a single robot's) as a body of ``make``'s kind.

    Robot ``k`` of the file gets the seed ``seed + k`` (default: the map's
    seed), its start cell and its heading.
    """

    def __init__(self, spec: MapSpec, params: SimParams | None = None, seed: int | None = None,
                 make: Callable[..., S] = Simulator) -> None:
        self.spec = spec
        base = spec.seed if seed is None else seed
        self.bodies: dict[str, S] = {}
        cones: set | None = None  # the first body's, its events at 0 s applied
        for k, robot in enumerate(spec.fleet):
            body = make(spec.for_robot(robot.name), params, seed=base + k,
                        start_heading_rad=robot.heading.yaw_rad)
            body.name = robot.name
            if cones is None:
                cones = body.cones
            body.cones = cones  # one floor: a cone an event adds is there for every robot
            body.others = self._others_of(robot.name)
            self.bodies[robot.name] = body

    def _others_of(self, name: str) -> Callable[[], list[tuple[str, float, float]]]:
        def others() -> list[tuple[str, float, float]]:
            return [(n, b.state.x_m, b.state.y_m) for n, b in self.bodies.items() if n != name]
        return others

    def tick(self, dt_s: float) -> None:
        """Every body ``dt_s`` on, in the file's order."""
        for body in self.bodies.values():
            body.tick(dt_s)

    def contacts(self) -> list[tuple[float, str, str]]:
        """Every robot-robot contact the bodies recorded: (t_s, a, b), a before b by name."""
        seen: set[tuple[float, str, str]] = set()
        for name, body in self.bodies.items():
            for t_s, what in body.fault_log:
                if what.startswith("touched robot "):
                    other = what.removeprefix("touched robot ")
                    a, b = sorted((name, other))
                    seen.add((round(t_s, 3), a, b))
        return sorted(seen)

    def gap_m(self, a: str, b: str) -> float:
        """How far apart two bodies' surfaces are [m] (negative: they overlap)."""
        p, q = self.bodies[a].state, self.bodies[b].state
        return math.hypot(p.x_m - q.x_m, p.y_m - q.y_m) - 2.0 * self.bodies[a].p.body_radius_m
