"""The emulated links' round trips, through nxt-python and through the robot's backend.

    python bench/roundtrips.py                      # ideal, usb and bluetooth
    python bench/roundtrips.py --links bluetooth --reads 40

Per link, against an in-process virtual brick of the seed's map (the robot
at its start, facing north, a cone in the next cell): nxt-python's own
calls, one after the other, as a user's script makes them: a motor's tacho
(``get_tacho``, one round trip: median, 95th percentile and worst, in ms)
and the ultrasonic's distance (``get_distance``: LS_WRITE, LS_GET_STATUS
until the I2C bus is done, LS_READ; median); then the robot's backend
(``NxtHardware``, as the primitives use it): the time from one sonar reading
to the next when each is asked for after the last one's ask, as a look takes
its readings (median), and whether every one matched the world's distance.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Not this directory: its nxt.py (the hardware bench) would stand in for nxt-python.
sys.path[0] = str(ROOT)

from common.mapfile import load_map  # noqa: E402
from common.robot_config import RobotConfig  # noqa: E402
from common.simworld import SimParams, Simulator  # noqa: E402
from services.robot.nxt_backend import NxtHardware, socket_connector  # noqa: E402
from services.virtual_brick.local import LocalBrick  # noqa: E402
from services.virtual_brick.links import LINKS  # noqa: E402

SEED_MAP = ROOT / "config" / "mappa.yaml"


def _brick(link: str) -> LocalBrick:
    config = RobotConfig()
    return LocalBrick(Simulator(load_map(SEED_MAP), SimParams().quiet(), seed=1), link=link,
                      config=config)


def plain(link: str, reads: int) -> tuple[list[float], list[float]]:
    """nxt-python's tacho and sonar reads [s each]."""
    import nxt.locator
    import nxt.motor
    import nxt.sensor
    import nxt.sensor.generic

    brick = _brick(link)
    b = nxt.locator.find(backends=["socket"], config=None, server_host="127.0.0.1",
                         server_port=brick.port)
    try:
        motor = b.get_motor(nxt.motor.Port[RobotConfig().left_wheel])
        us = nxt.sensor.generic.Ultrasonic(b, nxt.sensor.Port(RobotConfig().ultrasonic - 1))
        tacho, sonar = [], []
        for _ in range(reads):
            t = time.monotonic()
            motor.get_tacho()
            tacho.append(time.monotonic() - t)
        for _ in range(max(5, reads // 2)):
            t = time.monotonic()
            us.get_distance()
            sonar.append(time.monotonic() - t)
        return tacho, sonar
    finally:
        b.close()
        brick.close()


def backend(link: str, reads: int) -> tuple[list[float], bool]:
    """The backend's sonar readings, each asked for after the last one's ask: the time from
    one to the next [s]; all of them the world's distance?"""
    brick = _brick(link)
    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10)
    try:
        hw.open()
        gaps, right = [], True
        since = last = hw.now()
        for _ in range(reads):
            deadline = hw.now() + 10
            reading = None
            while reading is None:
                if hw.now() > deadline:
                    raise RuntimeError("no sonar reading in 10 s")
                reading = hw.sonar_since(since)
                hw.tick(0.002)
            with brick.world.lock:
                right = right and reading.value == brick.world.sim.sonar_cm()
            gaps.append(hw.now() - last)
            last, since = hw.now(), reading.asked_s + 1e-9
        return gaps[1:], right  # the first waited for the owner's cycle to come round
    finally:
        hw.close()
        brick.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--links", nargs="+", default=list(LINKS), choices=list(LINKS))
    parser.add_argument("--reads", type=int, default=30)
    args = parser.parse_args()
    print(f"{'link':<10} {'tacho ms (median, p95, max)':>28} {'nxt-python sonar ms':>20} "
          f"{'backend sonar ms':>17} {'right':>6}")
    for link in args.links:
        tacho, sonar = plain(link, args.reads)
        gaps, right = backend(link, args.reads)
        ms = sorted(1e3 * t for t in tacho)
        p95 = ms[min(len(ms) - 1, int(0.95 * len(ms)))]
        print(f"{link:<10} {statistics.median(ms):>12.1f} {p95:>7.1f} {ms[-1]:>7.1f} "
              f"{1e3 * statistics.median(sonar):>20.1f} {1e3 * statistics.median(gaps):>17.1f} "
              f"{'yes' if right else 'NO':>6}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
