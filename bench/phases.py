"""Where a mission's time goes, phase by phase: the sim backend against the virtual brick per link.

    python bench/phases.py [--map config/maps/known.yaml] [--links bluetooth] [--seed 1]
                           [--edge-program [auto|on|off]] [--strategy fast|seed]

In-process, the ``fast`` strategy's navigator (or ``seed``'s) over the primitives (as
``bench/motion.py`` runs it), once on the sim backend and once through
nxt-python and the virtual brick on each link (in real time). Each of the
primitives' phases below is timed in robot time wherever it runs, and the
table gives, per phase, how often it ran and its total time. A phase inside
another counts in both (a squaring's turn back is also in "square on a
line"), so the rows do not add up to the mission; the first row is the whole
mission. The run ends at the goal, and the world's true cell is checked. The
last rows count the heading fixes taken, those doubted (not taken), and,
with the program, the lines to square on that the brick stopped the wheels
on itself and the runs it drove on from their last line to the cell's middle.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path
from typing import Any, Callable

ROOT = Path(__file__).resolve().parent.parent
sys.path[0] = str(ROOT)  # not this directory: its nxt.py would stand in for nxt-python

from common.cells import Heading  # noqa: E402
from common.mapfile import load_map  # noqa: E402
from services.navigation.navigator import Strategy  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402
from services.virtual_brick.links import LINKS  # noqa: E402
from tests.support.inprocess import local_navigator  # noqa: E402

from bench.walk import _Brick, _Sim, program_flag  # noqa: E402
# The primitives' phases, each with the name the table gives it.
PHASES = {
    "rotate": "rotate (a command)",
    "advance": "advance (a command)",
    "scan": "scan (a command)",
    "_turn_in_two_phases": "turn to a heading",
    "_cross_line": "cross a line",
    "_back_to_line": "back to a line crossed unseen",
    "_onto_line": "back onto a line to square on",
    "_square_on_line": "square on a line",
    "_to_middle": "drive to a cell's middle",
    "_reaim": "  re-aim (a firmware turn)",
    "_firmware_straight": "  a firmware straight",
    "_firmware_sweep": "  a sweep's firmware passes",
    "_brake": "brake",
    "_at_rest": "wait for rest",
}


# What the robot counts, beside the phases' times.
COUNTS = {
    "squares": "heading fixes taken",
    "fixes_doubted": "fixes doubted, not taken",
    "stops_on_line": "lines the brick stopped on",
    "runs_on": "runs the brick drove on",
}


def _timed(totals: dict[str, list[float]], name: str, method: Callable[..., Any]) -> Callable[..., Any]:
    def timed(self: Motion, *args: Any, **kwargs: Any) -> Any:
        t0 = self.hw.now()
        try:
            return (yield from method(self, *args, **kwargs))
        finally:
            totals[name].append(self.hw.now() - t0)
    return timed


def phases(map_path: str, backend: str, link: str, seed: int, edge_program: str = "auto",
           strategy: Strategy = Strategy.FAST
           ) -> tuple[dict[str, list[float]], float, bool, dict[str, int]]:
    """Each phase's durations [s], the mission's robot time, whether it truly ended at its
    goal, and the robot's counts (COUNTS)."""
    spec = load_map(ROOT / map_path)
    totals: dict[str, list[float]] = collections.defaultdict(list)
    saved = {name: getattr(Motion, name) for name in PHASES}
    for name, method in saved.items():
        setattr(Motion, name, _timed(totals, name, method))
    try:
        robot = _Sim(spec, seed) if backend == "sim" else _Brick(spec, seed, link, edge_program)
        with robot:
            motion = Motion(robot.hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
            nav = local_navigator(motion, spec, strategy)
            t0 = robot.hw.now()
            result = nav.run()
            took = robot.hw.now() - t0
            true_cell = robot.truth()[0]
            counts = {name: getattr(motion, name) for name in COUNTS}
    finally:
        for name, method in saved.items():
            setattr(Motion, name, method)
    return totals, took, result.reached and tuple(true_cell) == tuple(spec.goal), counts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="config/maps/known.yaml")
    parser.add_argument("--links", nargs="+", default=["bluetooth"], choices=list(LINKS))
    parser.add_argument("--seed", type=int, default=1)
    program_flag(parser)
    parser.add_argument("--strategy", choices=[s.value for s in Strategy], default="fast")
    args = parser.parse_args()
    runs = [("sim", "-")] + [("nxt", link) for link in args.links]
    measured = [phases(args.map, backend, link, args.seed, args.edge_program,
                       Strategy(args.strategy))
                for backend, link in runs]
    heads = [f"{backend if link == '-' else link:>16}" for backend, link in runs]
    print(f"{Path(args.map).stem + ': n, s':<32}" + "".join(heads))
    print(f"{'the mission':<32}" + "".join(
        f"{('' if ok else 'NOT AT GOAL ') + f'{took:.1f}':>16}" for _, took, ok, _ in measured))
    for name, label in PHASES.items():
        cells = [f"{len(t[name]):>5} {sum(t[name]):>10.1f}" for t, _, _, _ in measured]
        if any(t[name] for t, _, _, _ in measured):
            print(f"{label:<32}" + "".join(f"{c:>16}" for c in cells))
    for name, label in COUNTS.items():
        print(f"{label:<32}" + "".join(f"{counts[name]:>5}{'':>11}" for _, _, _, counts in measured))
    return 0 if all(ok for _, _, ok, _ in measured) else 1


if __name__ == "__main__":
    sys.exit(main())
