"""ROS 2 benchmark: what the conversion to ROS 2 costs, and the bridge's latency.

    python bench/ros2.py

1. In-process: microseconds per gridnav message turned into its ROS 2 samples
   and serialized to CDR (common/ros2/view.py, rosbags), per kind; /map for
   the seed's 5 x 10 grid and for a 200 x 200 one (bytes and time).
2. Through processes: a router, ``gridnav ros2``, a gridnav session putting
   ``nxt/odom`` at 50 Hz for 10 s and a ROS 2 peer (tests/support/ros_peer.py)
   subscribed to ``/odom``: the latency from the put to the peer's callback
   (the sample's own send time rides in ``Odom.t_s``, so the stamp), and how
   many of those sent arrived.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.bus import SessionOptions, open_bus  # noqa: E402
from common.grid_model import GridModel  # noqa: E402
from common.keys import Keys  # noqa: E402
from common.messages import NavStatus, Odom, Sonar  # noqa: E402
from common.procs import free_port, gridnav_command, spawn, stop, wait_for  # noqa: E402
from common.ros2 import types as rt  # noqa: E402
from common.ros2.view import RosView  # noqa: E402
from tests.support.grids import random_grid  # noqa: E402
from tests.support.ros_peer import RosPeer  # noqa: E402


def per_message_us(view: RosView, key: str, payloads: list[bytes]) -> tuple[float, int]:
    """Mean microseconds to convert and serialize one payload; the CDR bytes of the last."""
    size = 0
    t0 = time.perf_counter()
    for p in payloads:
        for s in view.feed(key, p):
            size = len(rt.serialize(s.msg, s.typename))
    return (time.perf_counter() - t0) / len(payloads) * 1e6, size


def in_process() -> None:
    print(f"{'message':<28} {'us/msg':>8} {'CDR bytes':>10}")
    view = RosView()
    view.feed("map/grid", GridModel(5, 10, (0, 0), (9, 4)).to_state().encode())
    odom = [Odom(t_s=i * 0.05, x_m=0.1 + i * 1e-3, y_m=0.2, yaw_rad=0.1, v_mps=0.1, w_radps=0,
                 est=(0.1, 0.2, 0.1)).encode() for i in range(2000)]
    sonar = [Sonar(t_s=i * 0.1, range_cm=40 + i % 50, mount_rad=0.0).encode() for i in range(2000)]
    status = [NavStatus(state="moving", cell=(i % 10, (i // 10) % 5), heading="N",
                        path=((1, 1), (2, 1), (3, 1)), t_s=float(i)).encode() for i in range(500)]
    for name, key, payloads in (("nxt/odom (+ /tf)", "nxt/odom", odom),
                                ("nxt/sonar (+ /tf)", "nxt/sonar", sonar),
                                ("nav/status (/path, /plan)", "nav/status", status)):
        us, size = per_message_us(view, key, payloads)
        print(f"{name:<28} {us:>8.0f} {size:>10}")
    for rows, cols in ((5, 10), (200, 200)):
        # Each a change (a fresh view): an unchanged grid sends neither /map nor /cones.
        m = GridModel(rows, cols, (0, 0), (cols - 1, rows - 1), random_grid(rows, cols, 0.2, 1))
        state = m.to_state().encode()
        n, size, t0 = 20, 0, time.perf_counter()
        for _ in range(n):
            size = sum(len(rt.serialize(s.msg, s.typename)) for s in RosView().feed("map/grid", state))
        us = (time.perf_counter() - t0) / n * 1e6
        print(f"{f'map/grid {rows}x{cols} (/map, /cones)':<28} {us:>8.0f} {size:>10}")


def through_bridge(seconds: float = 10.0, rate_hz: float = 50.0) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        ns = "benchros2"
        procs = [spawn(gridnav_command("router", "--listen", endpoint), Path(tmp) / "router.log")]
        bus = peer = None
        sent, t_first = 0, float("inf")

        def timed() -> list[tuple[tuple[Any, bytes], float]]:
            return []
        try:
            bus = open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=10, namespace=ns))
            procs.append(spawn(gridnav_command("ros2", "--domain", "7", "--connect", endpoint,
                                               "--ns", ns), Path(tmp) / "ros2.log"))
            wait_for(lambda: bool(bus.alive(Keys().alive("ros2"), 0.5)), 30, what="the bridge")
            peer = RosPeer(endpoint)
            peer.subscribe("/odom", "nav_msgs/msg/Odometry")
            keys = Keys()

            def odom(t: float) -> bytes:
                return Odom(t_s=t, x_m=0.0, y_m=0.0, yaw_rad=0.0, v_mps=0.0, w_radps=0.0).encode()
            # The bridge declares its /odom publisher at the first sample: warm it up.
            wait_for(lambda: (bus.put(keys.odom, odom(time.time())), bool(peer.got("/odom")))[1],
                     30, interval_s=0.1, what="the first /odom")
            t_first = time.time()
            sent = 0
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                bus.put(keys.odom, odom(time.time()))
                sent += 1
                time.sleep(1.0 / rate_hz)  # the robot's publishing rate
            def timed() -> list[tuple[tuple[Any, bytes], float]]:
                return [(m, t) for m, t in zip(peer.got("/odom"), peer.arrivals.get("/odom", []))
                        if m[0].header.stamp.sec + m[0].header.stamp.nanosec * 1e-9 >= t_first]
            wait_for(lambda: len(timed()) >= sent, 5, what="the last samples")
        except TimeoutError:
            pass
        finally:
            got = timed() if peer is not None else []
            if peer is not None:
                peer.close()
            if bus is not None:
                bus.close()
            for p in reversed(procs):
                stop(p)
        arrivals = [t - (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9)
                    for (m, _), t in got]
        lat = sorted(a * 1e3 for a in arrivals)
        print(f"\nthrough gridnav ros2: {len(got)} of {sent} /odom samples arrived "
              f"({rate_hz:g} Hz for {seconds:g} s); put -> ROS 2 peer latency median "
              f"{statistics.median(lat):.1f} ms, p95 {lat[int(0.95 * (len(lat) - 1))]:.1f} ms, "
              f"max {lat[-1]:.1f} ms")


def main() -> int:
    in_process()
    through_bridge()
    return 0


if __name__ == "__main__":
    sys.exit(main())
