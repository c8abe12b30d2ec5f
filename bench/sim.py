"""Simulator benchmark: real-time factor with the primitives running and noise on.

    python bench/sim.py [--moves N]

- in-process: the simulator and the primitives in one loop, a random walk on
  the seed's map where every move is a seed-style scan (4 directions, 2 s
  settle + 1 s window each), a rotation and an advance;
- gridnav robot: the same walk, driven over Zenoh through ``nav/cmd`` by a
  client in this process, against a real ``gridnav robot`` process and
  router (``--speed 0``); and the robot process's RSS afterwards.

The real-time factor is simulated seconds per wall second.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.cells import Heading, in_bounds  # noqa: E402
from common.mapfile import load_map  # noqa: E402
from common.messages import NavOp, NavReply, NavRequest  # noqa: E402
from common.simworld import SimParams  # noqa: E402
from services.robot.sim_backend import SimBackend  # noqa: E402
from services.robot.drive import run  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402

SEED_MAP = ROOT / "config" / "mappa.yaml"


def in_process(moves: int, seed: int = 1) -> tuple[float, float, int]:
    spec = load_map(SEED_MAP)
    sim = SimBackend(spec, SimParams(), seed=seed)
    m = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    rng = random.Random(seed)
    t0 = time.perf_counter()
    for _ in range(moves):
        scan = run(m, m.scan())
        free = [h for h in Heading if in_bounds(h.step(m.cell), spec.rows, spec.cols)
                and not scan.blocked[h]]
        heading = rng.choice(free)
        run(m, m.rotate(heading))
        run(m, m.advance())
    wall = time.perf_counter() - t0
    return sim.t_s, wall, len(sim.faults())


def over_zenoh(moves: int, seed: int = 1) -> tuple[float, float, float]:
    from bench.harness import one_role
    from common.procs import memory_mb

    with one_role("robot", "--map", str(SEED_MAP), "--seed", str(seed)) as (robot, bus, keys):
        spec = load_map(SEED_MAP)
        rng = random.Random(seed)

        def cmd(request: NavRequest) -> NavReply:
            return NavReply.decode(bus.get(keys.nav_cmd, payload=request.encode(),
                                           timeout_s=120)[0])

        first = cmd(NavRequest(op=NavOp.STOP))
        t_start, wall_start = first.t_s, time.perf_counter()
        cell = first.cell
        last = first
        for _ in range(moves):
            scan = cmd(NavRequest(op=NavOp.SCAN))
            assert scan.blocked is not None
            free = [h for h in Heading if in_bounds(h.step(cell), spec.rows, spec.cols)
                    and not scan.blocked[h]]
            cmd(NavRequest(op=NavOp.ROTATE, heading=rng.choice(free)))
            last = cmd(NavRequest(op=NavOp.ADVANCE))
            cell = last.cell
        wall = time.perf_counter() - wall_start
        return last.t_s - t_start, wall, memory_mb(robot.pid) or 0.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=40)
    args = parser.parse_args()
    sim_s, wall_s, faults = in_process(args.moves)
    print(f"in-process:    {args.moves} moves (scan, rotate, advance), {sim_s:7.1f} s simulated "
          f"in {wall_s:5.2f} s wall: {sim_s / wall_s:6.0f}x real time, {faults} faults")
    sim_s, wall_s, rss = over_zenoh(args.moves)
    print(f"gridnav robot: {args.moves} moves over nav/cmd,          {sim_s:7.1f} s simulated "
          f"in {wall_s:5.2f} s wall: {sim_s / wall_s:6.0f}x real time; robot RSS {rss:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
