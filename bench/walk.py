"""Never lost: the random walk of the primitives with noise, over many seeds, on simulated time.

    python bench/walk.py [--moves 200] [--seeds 12]
    python bench/walk.py --backend virtual-nxt --link bluetooth --runs --moves 30 --seeds 4 \
        [--edge-program [auto|on|off]]

Per seed, on the seed's map (``config/mappa.yaml``) with the simulator's
noise and imperfections on (each seed draws its own motors, wheels and
track): a random walk of rotate + advance to a free neighbour. After every
advance, at rest, the simulator's truth is compared with what the robot
believes: the cell, the distance of the axle from the cell's middle, the
heading error. A seed is ``lost`` when the true cell ever differs. Also:
the mean simulated time per move, the squarings done (and the fixes doubted:
far from the belief, not confirmed, not taken), and their own error
(``fix sd``: the heading a squaring set against the truth at the time of
the tachos the estimate stands at, root mean square; the odometry
calibration counts a fix's spread as 0.5 deg, 0.7 over a slow link); and
where lines were counted unseen (between two light readings: over a slow link),
how far those fixes left the estimate off the truth on the line's axis, against
what the span's middle alone, or no fix, would have left (the truth looked up
at the time of the tachos the estimate stands at). The heading is given
twice: over every move, and from the third move on: a new robot's first two
moves come before its odometry calibration has fixes of its turning and of
its driving, and the ~0.2 m it drives from its first fix to the cell's
middle drifts by whatever its wheels differ (up to ~4 deg).

``--runs`` makes each move a straight run of one to three cells (as
``fast`` drives a plan's straight stretches), and ``--backend virtual-nxt
--link usb|bluetooth`` walks through nxt-python and the virtual brick (in
this process, on its own thread) in real time, the truth read from the
brick's world: use fewer moves there, e.g. ``--backend virtual-nxt --link
bluetooth --runs --moves 30 --seeds 3``.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import math
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Not this directory: its nxt.py (the hardware bench) would stand in for nxt-python.
sys.path[0] = str(ROOT)

from common.cells import Heading, in_bounds  # noqa: E402
from common.mapfile import load_map  # noqa: E402
from common.robot_config import EDGE_PROGRAM  # noqa: E402
from common.simworld import SimParams  # noqa: E402
from services.robot.drive import run  # noqa: E402
from services.robot.odometry import wrap_rad  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402
from services.robot.sim_backend import SimBackend  # noqa: E402

SEED_MAP = ROOT / "config" / "mappa.yaml"


class _Sim:
    """The walk's robot on the sim backend, on simulated time."""

    def __init__(self, spec, seed: int) -> None:
        self.hw = self.world = SimBackend(spec, SimParams(), seed=seed)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def truth(self):
        """The true cell, the axle's offset from its middle, the true yaw."""
        w = self.world
        return w.true_cell(), w.offset_in_cell_m(), w.state.yaw_rad

    def truth_at(self, t_s: float) -> tuple[float, float, float]:
        """The axle's true place [m] and yaw [rad] at the backend's time ``t_s`` (the
        simulator's tachos are read as it steps: now)."""
        s = self.world.state
        return s.x_m, s.y_m, s.yaw_rad

    def faults(self) -> int:
        return len(self.world.faults())


def program_flag(parser: argparse.ArgumentParser) -> None:
    """``--edge-program [auto|on|off]``: the robot config's ``brick.edge_program`` for the
    virtual brick (auto, its default: the program runs over a slow link; bare: on)."""
    parser.add_argument("--edge-program", nargs="?", choices=EDGE_PROGRAM, default="auto",
                        const="on", help="virtual-nxt: whether the brick runs the program "
                        "that notes the crossings (default auto: over a slow link)")


class _Brick(_Sim):
    """The walk's robot through nxt-python and a virtual brick on ``link``, in real time."""

    def __init__(self, spec, seed: int, link: str, edge_program: str = "auto") -> None:
        from dataclasses import replace

        from common.robot_config import RobotConfig
        from common.simworld import Simulator
        from services.robot.nxt_backend import NxtHardware, socket_connector
        from services.virtual_brick.local import LocalBrick

        config = replace(RobotConfig(), edge_program=edge_program)
        self.world = Simulator(spec, replace(SimParams(), **config.geometry()), seed=seed)
        self.brick = LocalBrick(self.world, link=link, config=config)
        self.hw = NxtHardware(socket_connector(self.brick.address), config, connect_timeout_s=10)
        # The world's poses as it steps (its thread, under its lock), to look the truth up at
        # a past moment: the tachos a fix corrects are a batch old.
        self._trail: collections.deque[tuple[float, float, float, float]] = \
            collections.deque(maxlen=4000)
        self.brick.world.on_step = lambda sim: self._trail.append(
            (sim.t_s, sim.state.x_m, sim.state.y_m, sim.state.yaw_rad))

    def __enter__(self):
        self.hw.open()
        self._mono0 = time.monotonic() - self.hw.now()  # the backend's clock on the world's
        return self

    def truth_at(self, t_s: float) -> tuple[float, float, float]:
        world = self.brick.world
        with world.lock:
            at = world.sim_time_at(t_s + self._mono0)
            trail = list(self._trail)
        i = min(max(1, bisect.bisect_left([p[0] for p in trail], at)), len(trail) - 1)
        (t0, *a), (t1, *b) = trail[i - 1], trail[i]
        f = 0.0 if t1 <= t0 else min(1.0, max(0.0, (at - t0) / (t1 - t0)))
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]),
                a[2] + f * wrap_rad(b[2] - a[2]))

    def __exit__(self, *exc) -> None:
        self.hw.close()
        self.brick.close()

    def truth(self):
        with self.brick.world.lock:
            return super().truth()


def _run_to(m: Motion, spec, cones, rng: random.Random, runs: bool):
    """A heading to a free neighbour, and the cell to drive to (up to three cells on with runs)."""
    def free(c) -> bool:
        return in_bounds(c, spec.rows, spec.cols) and c not in cones

    heading = rng.choice([h for h in Heading if free(h.step(m.cell))])
    ahead = [heading.step(m.cell)]
    while runs and len(ahead) < 3 and free(heading.step(ahead[-1])):
        ahead.append(heading.step(ahead[-1]))
    return heading, rng.choice(ahead) if runs else ahead[0]


def walk(seed: int, moves: int, backend: str = "sim", link: str = "ideal",
         runs: bool = False, verbose: bool = False, edge_program: str = "auto") -> dict:
    spec = load_map(SEED_MAP)
    robot = _Sim(spec, seed) if backend == "sim" else _Brick(spec, seed, link, edge_program)
    rng = random.Random(seed)
    worst_cm = worst_deg = later_deg = 0.0
    lost_at = why = None
    cells = 0
    fixes: list[float] = []  # each squaring's own heading error [deg], the moment it fixed
    with robot:
        # The truth at the time of the tachos the estimate stands at: over a slow link they
        # are a batch old, and the robot may still be coming to rest.
        m = Motion(robot.hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                   on_fix=lambda yaw: fixes.append(math.degrees(
                       wrap_rad(yaw - robot.truth_at(m.est.t_s)[2]))))
        # Each line counted unseen: the estimate's true error on its axis before the fix, and
        # the error the fix took it to have, weighed and as the span's middle alone [m].
        counted: list[tuple[float, float, float]] = []
        m.on_counted = lambda axis, weighed, middle: counted.append(
            ((m.est.x_m, m.est.y_m)[axis] - robot.truth_at(m.est.t_s)[axis], weighed, middle))
        t0 = robot.hw.now()
        for move in range(moves):
            heading, to = _run_to(m, spec, robot.world.cones, rng, runs)
            fixed = len(fixes)
            cells += abs(to[0] - m.cell[0]) + abs(to[1] - m.cell[1])
            turned = run(m, m.rotate(heading))
            moved = run(m, m.advance(to)) if turned.ok else turned
            cell, (dx, dy), yaw = robot.truth()
            if not moved.ok or cell != m.cell or m.cell != to:
                lost_at = move
                why = moved.detail if not moved.ok else f"in {cell}, believed {m.cell}, meant {to}"
                break
            worst_cm = max(worst_cm, 100.0 * math.hypot(dx, dy))
            yaw_deg = abs(math.degrees(wrap_rad(yaw - heading.yaw_rad)))
            if verbose:
                along, cross = (dx, dy) if heading.dx else (dy, dx)
                along *= heading.dx or heading.dy
                middle = m.cell_center(m.cell)
                believed = (m.est.y_m - middle[1]) if heading.dx else (m.est.x_m - middle[0])
                print(f"     move {move:>3} to {to} facing {heading.value}: "
                      f"{100 * along:+5.1f} cm ahead, {100 * cross:+5.1f} across "
                      f"(believed {100 * believed:+4.1f}), "
                      f"{yaw_deg:4.1f} deg off "
                      f"(belief {math.degrees(wrap_rad(m.est.yaw_rad - yaw)):+4.1f}), "
                      f"t {robot.hw.now() - t0:6.1f} s"
                      + "".join(f", fixed {e:+.1f} deg off" for e in fixes[fixed:]),
                      flush=True)
            worst_deg = max(worst_deg, yaw_deg)
            if move >= 2:
                later_deg = max(later_deg, yaw_deg)
        elapsed = robot.hw.now() - t0
        return {"seed": seed, "lost_at": lost_at, "worst_cm": worst_cm, "worst_deg": worst_deg,
                "later_deg": later_deg, "cells": cells, "why": why,
                "s_per_move": elapsed / max(1, move + 1), "squares": m.squares,
                "doubted": m.fixes_doubted,
                "fixes": fixes, "counted": counted, "faults": robot.faults()}


def _sd(errors_deg: list[float]) -> str:
    """Root mean square (the spread about the truth, a bias included), or '-' for none."""
    if not errors_deg:
        return "-"
    return f"{math.sqrt(sum(e * e for e in errors_deg) / len(errors_deg)):.2f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=200)
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--runs", action="store_true",
                        help="each move a straight run of one to three cells")
    parser.add_argument("--backend", choices=("sim", "virtual-nxt"), default="sim")
    parser.add_argument("--link", choices=("ideal", "usb", "bluetooth"), default="bluetooth",
                        help="virtual-nxt's link (default bluetooth)")
    parser.add_argument("--verbose", action="store_true", help="a line per move")
    program_flag(parser)
    args = parser.parse_args()
    print(f"{'seed':>4} {'outcome':<12} {'worst cm':>8} {'worst deg':>9} {'from 3rd':>8} "
          f"{'s/move':>7} {'squares':>7} {'doubted':>7} {'fix sd':>6} {'faults':>6}")
    rows = []
    for seed in range(args.seeds):
        r = walk(seed, args.moves, args.backend, args.link, args.runs, args.verbose,
                 args.edge_program)
        rows.append(r)
        outcome = "ok" if r["lost_at"] is None else f"lost at {r['lost_at']}"
        if r["why"]:
            print(f"     seed {seed}, move {r['lost_at']}: {r['why']}")
        print(f"{seed:>4} {outcome:<12} {r['worst_cm']:>8.2f} {r['worst_deg']:>9.2f} "
              f"{r['later_deg']:>8.2f} "
              f"{r['s_per_move']:>7.2f} {r['squares']:>7} {r['doubted']:>7} {_sd(r['fixes']):>6} "
              f"{r['faults']:>6}", flush=True)
    lost = sum(r["lost_at"] is not None for r in rows)
    print(f"{args.seeds} seeds x {args.moves} moves: {lost} lost; worst {max(r['worst_cm'] for r in rows):.2f} cm "
          f"from the cell's middle (target 3.5), worst heading error "
          f"{max(r['worst_deg'] for r in rows):.2f} deg, from the third move on "
          f"{max(r['later_deg'] for r in rows):.2f} deg (target 3); mean "
          f"{sum(r['s_per_move'] for r in rows) / len(rows):.2f} s robot time per move, "
          f"{sum(r['cells'] for r in rows) / sum(args.moves for r in rows):.2f} cells per move")
    counted = [c for r in rows for c in r["counted"]]
    if counted:
        def left(i: int) -> str:  # what the estimate's error on the axis became [cm]
            cm = [100.0 * (c[0] - (c[i] if i else 0.0)) for c in counted]
            return f"{_sd(cm)} cm rms (worst {max(map(abs, cm)):.2f})"
        print(f"lines counted unseen: {len(counted)}; after their fixes the estimate was "
              f"{left(1)} off the truth on the line's axis; the span's middle alone would "
              f"have left {left(2)}, no fix {left(0)}")
    fixes = [e for r in rows for e in r["fixes"]]
    if fixes:
        print(f"the squarings' own heading error, against the truth the moment each fixed the "
              f"estimate: {len(fixes)} fixes, sd {_sd(fixes)} deg, worst "
              f"{max(map(abs, fixes)):.2f} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
