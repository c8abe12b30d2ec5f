"""Turns in place, and when batched reads are placed, per link: the simulator against the virtual brick.

    python bench/turns.py [--turns 30] [--links ideal usb bluetooth]

Rotations: the seed's short map (``config/maps/short.yaml``), the simulator's
noise on (seed 1), ``--turns`` rotations in place to a random other heading,
each timed in robot time; after each, at rest, the true heading against the
one asked for (the estimate is then set to the truth, so errors do not pile
up across turns: what a turn costs, not where a walk drifts). On the sim
backend, then through nxt-python and the virtual brick on each link (in this
process, in real time).

Placement: on each link, a drive at power 40 for 2 s with the owner woken
alternately after 18 and 1 ms (every new wheel power wakes it); each tacho
read the backend placed against the time the brick ran it, from the world's
own record: how late (positive) or early the placed read was.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[0] = str(ROOT)  # not this directory: its nxt.py would stand in for nxt-python

from common.cells import Heading  # noqa: E402
from common.mapfile import load_map, parse_map  # noqa: E402
from common.robot_config import RobotConfig  # noqa: E402
from common.simworld import SimParams, Simulator  # noqa: E402
from services.robot.drive import run  # noqa: E402
from services.robot.nxt_backend import NxtHardware, socket_connector  # noqa: E402
from services.robot.odometry import wrap_rad  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402
from services.virtual_brick.local import LocalBrick  # noqa: E402

from bench.walk import _Brick, _Sim  # noqa: E402

LINKS = ["ideal", "usb", "bluetooth"]
CORRIDOR = "size: {rows: 2, cols: 12}\nstart: [0, 0]\ngoal: [11, 0]\n"


def turns(backend: str, link: str, n: int) -> tuple[list[float], list[float]]:
    """Each turn's robot time [s] and true heading error [deg]."""
    spec = load_map(ROOT / "config" / "maps" / "short.yaml")
    robot = _Sim(spec, 1) if backend == "sim" else _Brick(spec, 1, link)
    rng = random.Random(1)
    times, errors = [], []
    with robot:
        m = Motion(robot.hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
        for _ in range(n):
            heading = rng.choice([h for h in Heading if h is not m.heading])
            t0 = robot.hw.now()
            run(m, m.rotate(heading))
            times.append(robot.hw.now() - t0)
            yaw = robot.truth()[2]
            errors.append(abs(math.degrees(wrap_rad(heading.yaw_rad - yaw))))
            m._correct(yaw_rad=yaw)
    return times, errors


def placement(link: str) -> list[float]:
    """How late each placed tacho read was against the brick's read of it [ms] (also the
    suite's check of the placement, over the ideal link). RuntimeError if the reads are not
    batched: it measures batches."""
    brick = LocalBrick(Simulator(parse_map(CORRIDOR), SimParams().quiet(), seed=1,
                                 start_heading_rad=0.0), link=link)
    world = brick.world
    ran: list[tuple[float, int]] = []
    execute = world.execute

    def recorded(telegram: bytes, at_s: float | None = None) -> bytes:
        reply = execute(telegram, at_s)
        if telegram[1] == 0x06 and telegram[2] == world.left:  # GET_OUTPUT_STATE
            with world.lock:
                ran.append((time.monotonic(), int(world.raw_tacho(world.left))))
        return reply

    world.execute = recorded  # type: ignore[method-assign]
    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10)
    placed: list[tuple[float, int]] = []
    try:
        hw.open()
        if not hw.pipelined:
            raise RuntimeError(f"{link}: the brick's reads are not batched")
        start = hw.now()
        while hw.now() < start + 2.5:
            for wait_s in (0.018, 0.001):
                hw.set_wheel_power(40, 40)
                hw.tick(wait_s)
                t = hw.tacho_time_s()
                if hw.now() > start + 0.5 and (not placed or t > placed[-1][0]):
                    placed.append((t, hw._raw[0]))
        t0 = time.monotonic() - hw.now()
    finally:
        hw.close()
        brick.close()
    # Each placed read against the brick's read of the same count nearest it (at speed a
    # count is read once, or by two reads a millisecond apart).
    return [min((abs(t + t0 - when), 1000 * (t + t0 - when)) for when, c in ran if c == raw)[1]
            for t, raw in placed if any(c == raw for _, c in ran)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turns", type=int, default=30)
    parser.add_argument("--links", nargs="+", default=LINKS, choices=LINKS)
    args = parser.parse_args()
    print(f"{'backend':<10} {'link':<10} {'turn s mean':>11} {'max':>6} "
          f"{'true err deg mean':>18} {'max':>6}")
    for backend, link in [("sim", "-")] + [("nxt", k) for k in args.links]:
        times, errors = turns(backend, link, args.turns)
        print(f"{backend:<10} {link:<10} {sum(times) / len(times):>11.2f} {max(times):>6.2f} "
              f"{sum(errors) / len(errors):>18.2f} {max(errors):>6.2f}", flush=True)
    print(f"\n{'link':<10} {'reads':>6} {'placed late ms: median':>23} {'p90':>6} {'max':>6}")
    for link in args.links:
        late = sorted(placement(link))
        print(f"{link:<10} {len(late):>6} {late[len(late) // 2]:>23.1f} "
              f"{late[9 * len(late) // 10]:>6.1f} {max(late, key=abs):>6.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
