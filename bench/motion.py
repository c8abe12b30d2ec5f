"""Motion targets on the sim backend: missions against their kinematic floor, unknown against known.

    python bench/motion.py [--seeds 5]

In-process (simulator, primitives, grid and navigator in one loop, the
``fast`` strategy, the simulator's noise and imperfections on), each mission
once per seed (each seed a new robot: its own motors, wheels and track, its
odometry calibration learnt from nothing):

- the kinematic floor of a path: its length at the motors' top speed plus
  its turns (from the start heading, N, on) at the top turn rate, both
  wheels at top speed opposite ways; no acceleration, no stops, no scans;
- known maps: simulated time and its ratio to the floor of the path driven
  (target: the seed's known map at most 3x);
- the shipped scenarios that have a known twin (``config/mappa.yaml`` and
  ``maps/known.yaml``, ``maps/maze.yaml`` and ``maps/maze_known.yaml``):
  unknown over known simulated time, mean over the seeds (target: the mean
  over the pairs at most 1.2).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.cells import Heading  # noqa: E402
from common.mapfile import MapSpec, load_map  # noqa: E402
from common.simworld import SimParams  # noqa: E402
from services.navigation.navigator import NavResult  # noqa: E402
from services.robot.motion_params import MotionParams  # noqa: E402
from services.robot.primitives import MOTOR_TOP_RADPS, Motion  # noqa: E402
from services.robot.sim_backend import SimBackend  # noqa: E402
from tests.support.inprocess import local_navigator  # noqa: E402

PAIRS = [("config/mappa.yaml", "config/maps/known.yaml"),
         ("config/maps/maze.yaml", "config/maps/maze_known.yaml")]
KNOWN = ["config/maps/known.yaml", "config/maps/free.yaml", "config/maps/maze_known.yaml"]


def mission(spec: MapSpec, seed: int) -> tuple[NavResult, int]:
    sim = SimBackend(spec, SimParams(), seed=seed)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    result = local_navigator(motion, spec).run()
    return result, len(sim.faults())


def floor_s(path: list[tuple[int, int]], cell_m: float, start: Heading = Heading.N) -> float:
    """The path at top speed, its turns at the top turn rate."""
    p = MotionParams()
    top_mps = MOTOR_TOP_RADPS * p.wheel_radius_m
    top_radps = 2.0 * top_mps / p.axle_track_m
    heading, turns = start.yaw_rad, 0.0
    for a, b in zip(path, path[1:]):
        yaw = math.atan2(b[1] - a[1], b[0] - a[0])
        turns += abs(math.remainder(yaw - heading, 2 * math.pi))
        heading = yaw
    return (len(path) - 1) * cell_m / top_mps + turns / top_radps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    args = parser.parse_args()
    seeds = range(1, args.seeds + 1)
    times: dict[str, list[float]] = {}
    print(f"{'map':<16} {'reached':>7} {'moves':>5} {'sim s':>14} {'floor s':>7} {'x floor':>7} "
          f"{'faults':>6}")
    for map_path in sorted({m for pair in PAIRS for m in pair} | set(KNOWN)):
        spec = load_map(ROOT / map_path)
        runs = [mission(spec, seed) for seed in seeds]
        times[map_path] = [r.sim_time_s for r, _ in runs]
        reached = sum(r.reached for r, _ in runs)
        moves = statistics.mean(r.moves for r, _ in runs)
        mean_s = statistics.mean(times[map_path])
        spread = f"{mean_s:.1f} ({min(times[map_path]):.1f}-{max(times[map_path]):.1f})"
        floor = statistics.mean(floor_s(r.path, spec.cell_size_m) for r, _ in runs)
        ratio = f"{mean_s / floor:.2f}" if not spec.unknown_map else "-"
        print(f"{Path(map_path).stem:<16} {reached:>4}/{len(runs):<2} {moves:>5.1f} {spread:>14} "
              f"{floor:>7.2f} {ratio:>7} {sum(f for _, f in runs):>6}", flush=True)
    print()
    ratios = []
    for unknown, known in PAIRS:
        ratio = statistics.mean(times[unknown]) / statistics.mean(times[known])
        ratios.append(ratio)
        print(f"{Path(unknown).stem} / {Path(known).stem}: {ratio:.2f}")
    print(f"unknown over known, mean over {len(PAIRS)} pairs: {statistics.mean(ratios):.2f} "
          f"(target 1.2); the seed's known map: "
          f"{statistics.mean(times['config/maps/known.yaml']):.1f} s simulated, mean of "
          f"{len(seeds)} robots (target: 3x its floor)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
