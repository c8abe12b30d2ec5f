"""Turns in place, and when batched reads are placed, per link: the simulator against the virtual brick.

    python bench/turns.py [--turns 30] [--links ideal usb bluetooth] [--only squares] [--edge-program [auto|on|off]]

Rotations: the seed's short map (``config/maps/short.yaml``), the simulator's
noise on (seed 1), ``--turns`` rotations in place to a random other heading,
each timed in robot time; after each, at rest, the true heading against the
one asked for (the estimate is then set to the truth, so errors do not pile
up across turns: what a turn costs, not where a walk drifts). On the sim
backend, then through nxt-python and the virtual brick on each link (in this
process, in real time).

Squarings: ``--seeds`` new robots (noise on, each its own seed), each
``--squares`` one-cell advances in an open 5 x 5 arena, north and back, squared on
their line; each one's robot time and the estimate's heading error against
the truth at its end (at rest), and as its squaring ended, before the drive
to the cell's middle (against the truth when the tachos the estimate stands at
were read: a slow link's last pass is not waited out before a straight): how
good a squaring's fix is, on the sim backend and through the virtual brick on
each link.

Placement: on each link, a drive at power 40 for 2 s with the owner woken
alternately after 18 and 1 ms (every new wheel power wakes it); the time the
backend gave each pair of wheel tachos (the mean of its two reads' places)
against the mean of the times the brick ran those two reads, from the
world's own record: how late (positive) or early the placed pair was; and
how much later the second read of each pair was placed than the first,
against the brick's own (the median and the spread: at speed, what the
pair's heading is off by).
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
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
from services.virtual_brick.links import LINKS, LinkProfile  # noqa: E402
from services.virtual_brick.local import LocalBrick  # noqa: E402

from bench.walk import _Brick, _Sim, program_flag  # noqa: E402

CORRIDOR = "size: {rows: 2, cols: 12}\nstart: [0, 0]\ngoal: [11, 0]\n"
OPEN = "size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n"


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


def squarings(backend: str, link: str, n: int, seed: int, edge_program: str = "auto"
              ) -> tuple[list[float], list[float], list[float]]:
    """Advances of one cell in an open 5 x 5 arena, north and back, each squared on its line
    (``square=True``): each one's robot time [s], and the estimate's heading error against
    the truth at its end, at rest [deg] (the squaring's own error, and what the ~0.2 m to
    the cell's middle added), and as its squaring ended [deg] (the squaring's own; against
    the truth when the tachos the estimate stands at were read: before a straight a slow
    link's last pass is not waited out). The first two are left out: a new robot's
    calibration has no fix yet."""
    spec = parse_map(OPEN)
    robot = _Sim(spec, seed) if backend == "sim" else _Brick(spec, seed, link, edge_program)
    times, errors, squared = [], [], []
    with robot:
        m = Motion(robot.hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
        square = m._square_on_line
        ended: list[float] = []

        def timed_square(heading: Heading, *args, **kwargs):
            try:
                return (yield from square(heading, *args, **kwargs))
            finally:
                ended.append(math.degrees(wrap_rad(m.est.yaw_rad - robot.truth_at(m.est.t_s)[2])))

        m._square_on_line = timed_square  # type: ignore[method-assign]
        for i in range(n + 2):
            heading = Heading.N if i % 2 == 0 else Heading.S
            run(m, m.rotate(heading))
            t0 = robot.hw.now()
            moved = run(m, m.advance(heading.step(m.cell), square=True))
            if not moved.ok:
                raise RuntimeError(f"{backend} {link}: {moved.detail}")
            if i >= 2:
                times.append(robot.hw.now() - t0)
                errors.append(math.degrees(wrap_rad(m.est.yaw_rad - robot.truth()[2])))
                squared += ended
            ended.clear()
    return times, errors, squared


def placement(link: str | LinkProfile, apart: list[float] | None = None) -> list[float]:
    """How late each placed pair of wheel reads was against the brick's reads of them [ms]
    (also the suite's check of the placement, over the ideal link): the time the backend
    gave the pair's tachos (its two reads' mean) against the mean of the times the brick
    read those two counts. Into ``apart``, per pair: how much later the backend placed its
    second read than the brick ran it, less the same of its first [ms] (what the pair's
    heading is off by at speed). RuntimeError if the reads are not batched: it measures
    batches."""
    brick = LocalBrick(Simulator(parse_map(CORRIDOR), SimParams().quiet(), seed=1,
                                 start_heading_rad=0.0), link=link)
    world = brick.world
    ran: dict[int, list[tuple[float, int]]] = {world.left: [], world.right: []}
    execute = world.execute

    def recorded(telegram: bytes, at_s: float | None = None) -> bytes:
        reply = execute(telegram, at_s)
        if telegram[1] == 0x06 and telegram[2] in ran:  # GET_OUTPUT_STATE of a wheel
            with world.lock:
                ran[telegram[2]].append((time.monotonic(), int(world.raw_tacho(telegram[2]))))
        return reply

    world.execute = recorded  # type: ignore[method-assign]
    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10)
    placed: list[tuple[float, int, int]] = []
    each: list[tuple[float, int, float, int]] = []  # a pair's reads: each one's place, count
    take_states = hw._take_states

    def taken(done, pace: bool) -> None:
        reads = dict(zip(done.ports, done.states))
        if 0 in reads and 1 in reads:
            each.append((reads[0][2], reads[0][1], reads[1][2], reads[1][1]))
        take_states(done, pace)

    hw._take_states = taken  # type: ignore[method-assign]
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
                    placed.append((t, hw._raw[0], hw._raw[1]))
        t0 = time.monotonic() - hw.now()
    finally:
        hw.close()
        brick.close()

    def when(port: int, count: int, near: float) -> float | None:
        # The brick's read of ``count`` nearest ``near`` (at speed a count is read once, or by
        # two reads a millisecond apart).
        times = [at for at, c in ran[port] if c == count]
        return min(times, key=lambda at: abs(at - near)) if times else None

    late = []
    for t, left, right in placed:
        a, b = when(world.left, left, t + t0), when(world.right, right, t + t0)
        if a is not None and b is not None:
            late.append(1000 * (t + t0 - 0.5 * (a + b)))
    for at_left, left, at_right, right in each:
        if at_left < start + 0.5 or apart is None:
            continue
        a, b = when(world.left, left, at_left + t0), when(world.right, right, at_right + t0)
        if a is not None and b is not None:
            apart.append(1000 * ((at_right + t0 - b) - (at_left + t0 - a)))
    return late


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turns", type=int, default=30)
    parser.add_argument("--links", nargs="+", default=list(LINKS), choices=list(LINKS))
    parser.add_argument("--squares", type=int, default=14, help="squared advances a seed")
    parser.add_argument("--seeds", type=int, default=2, help="for the squared advances")
    parser.add_argument("--only", choices=("turns", "squares", "placement"),
                        help="one of the three measures")
    program_flag(parser)
    args = parser.parse_args()
    backends = [("sim", "-")] + [("nxt", k) for k in args.links]
    if args.only in (None, "turns"):
        print(f"{'backend':<10} {'link':<10} {'turn s mean':>11} {'max':>6} "
              f"{'true err deg mean':>18} {'max':>6}")
        for backend, link in backends:
            times, errors = turns(backend, link, args.turns)
            print(f"{backend:<10} {link:<10} {sum(times) / len(times):>11.2f} {max(times):>6.2f} "
                  f"{sum(errors) / len(errors):>18.2f} {max(errors):>6.2f}", flush=True)
    if args.only in (None, "squares"):
        print(f"\n{'backend':<10} {'link':<10} {'squared':>7} {'s mean':>7} "
              f"{'estimate err deg rms':>21} {'max':>6} {'as it squared: rms':>19} {'max':>6}")

        def rms(errors: list[float]) -> float:
            return math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else math.nan

        for backend, link in backends:
            times, errors, squared = [], [], []
            for seed in range(args.seeds):
                t, e, q = squarings(backend, link, args.squares, seed, args.edge_program)
                times, errors, squared = times + t, errors + e, squared + q
            print(f"{backend:<10} {link:<10} {len(errors):>7} {sum(times) / len(times):>7.2f} "
                  f"{rms(errors):>21.2f} {max(map(abs, errors)):>6.2f} "
                  f"{rms(squared):>19.2f} {max(map(abs, squared), default=math.nan):>6.2f}",
                  flush=True)
    if args.only not in (None, "placement"):
        return 0
    print(f"\n{'link':<10} {'reads':>6} {'placed late ms: median':>23} {'p90':>6} {'max':>6}"
          f" {'second less first: median':>26} {'sd':>5}")
    for link in args.links:
        apart: list[float] = []
        late = sorted(placement(link, apart))
        print(f"{link:<10} {len(late):>6} {late[len(late) // 2]:>23.1f} "
              f"{late[9 * len(late) // 10]:>6.1f} {max(late, key=abs):>6.1f} "
              f"{statistics.median(apart):>26.1f} {statistics.pstdev(apart):>5.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
