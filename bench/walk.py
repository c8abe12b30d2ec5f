"""Never lost: the random walk of the primitives with noise, over many seeds, on simulated time.

    python bench/walk.py [--moves 200] [--seeds 12]

Per seed, on the seed's map (``config/mappa.yaml``) with the simulator's
noise and imperfections on (each seed draws its own motors, wheels and
track): a random walk of rotate + advance to a free neighbour. After every
advance, at rest, the simulator's truth is compared with what the robot
believes: the cell, the distance of the axle from the cell's middle, the
heading error. A seed is ``lost`` when the true cell ever differs. Also:
the mean simulated time per move, and squarings done. The heading is given
twice: over every move, and from the third move on: a new robot's first two
moves come before its odometry calibration has fixes of its turning and of
its driving, and the ~0.2 m it drives from its first fix to the cell's
middle drifts by whatever its wheels differ (up to ~4 deg).
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.cells import Heading, in_bounds  # noqa: E402
from common.mapfile import load_map  # noqa: E402
from common.simworld import SimParams  # noqa: E402
from services.robot.drive import run  # noqa: E402
from services.robot.odometry import wrap_rad  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402
from services.robot.sim_backend import SimBackend  # noqa: E402

SEED_MAP = ROOT / "config" / "mappa.yaml"


def walk(seed: int, moves: int) -> dict:
    spec = load_map(SEED_MAP)
    sim = SimBackend(spec, SimParams(), seed=seed)
    m = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    rng = random.Random(seed)
    worst_cm = worst_deg = later_deg = 0.0
    lost_at = None
    for move in range(moves):
        options = [h for h in Heading if in_bounds(h.step(m.cell), spec.rows, spec.cols)
                   and h.step(m.cell) not in sim.cones]
        heading = rng.choice(options)
        ok = run(m, m.rotate(heading)).ok and run(m, m.advance()).ok
        if not ok or sim.true_cell() != m.cell:
            lost_at = move
            break
        dx, dy = sim.offset_in_cell_m()
        worst_cm = max(worst_cm, 100.0 * math.hypot(dx, dy))
        yaw_deg = abs(math.degrees(wrap_rad(sim.state.yaw_rad - heading.yaw_rad)))
        worst_deg = max(worst_deg, yaw_deg)
        if move >= 2:
            later_deg = max(later_deg, yaw_deg)
    return {"seed": seed, "lost_at": lost_at, "worst_cm": worst_cm, "worst_deg": worst_deg,
            "later_deg": later_deg,
            "s_per_move": sim.t_s / moves, "squares": m.squares, "faults": len(sim.faults())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=200)
    parser.add_argument("--seeds", type=int, default=12)
    args = parser.parse_args()
    print(f"{'seed':>4} {'outcome':<12} {'worst cm':>8} {'worst deg':>9} {'from 3rd':>8} "
          f"{'s/move':>7} {'squares':>7} {'faults':>6}")
    rows = []
    for seed in range(args.seeds):
        r = walk(seed, args.moves)
        rows.append(r)
        outcome = "ok" if r["lost_at"] is None else f"lost at {r['lost_at']}"
        print(f"{seed:>4} {outcome:<12} {r['worst_cm']:>8.2f} {r['worst_deg']:>9.2f} "
              f"{r['later_deg']:>8.2f} "
              f"{r['s_per_move']:>7.2f} {r['squares']:>7} {r['faults']:>6}", flush=True)
    lost = sum(r["lost_at"] is not None for r in rows)
    print(f"{args.seeds} seeds x {args.moves} moves: {lost} lost; worst {max(r['worst_cm'] for r in rows):.2f} cm "
          f"from the cell's middle (target 3.5), worst heading error "
          f"{max(r['worst_deg'] for r in rows):.2f} deg, from the third move on "
          f"{max(r['later_deg'] for r in rows):.2f} deg (target 3); mean "
          f"{sum(r['s_per_move'] for r in rows) / len(rows):.2f} s simulated per move")
    return 0


if __name__ == "__main__":
    sys.exit(main())
