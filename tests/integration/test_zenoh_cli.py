"""zenoh-cli's ``zenoh`` command, with our msgpack decoder, reads a running robot's traffic."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import msgpack
import pytest

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.procs import gridnav_command, spawn, stop, wait_for
from tests.support.nav import nav_payload

REPO = Path(__file__).resolve().parents[2]
ZENOH = shutil.which("zenoh", path=str(Path(sys.executable).parent))


def _zenoh(router: str, *args: str) -> list[str]:
    return [ZENOH, "--mode", "client", "--connect", router,
            "--cfg", "scouting/multicast/enabled:false", *args]


@pytest.mark.skipif(ZENOH is None, reason="zenoh-cli is not installed")
def test_zenoh_subscribe_prints_decoded_odometry(router: str, ns: str, tmp_path: Path) -> None:
    keys = Keys(ns)
    robot = spawn(gridnav_command("robot", "--map", "config/mappa.yaml", "--connect", router,
                                  "--ns", ns, "--realtime"), tmp_path / "robot.log")
    sub = subprocess.Popen(_zenoh(router, "subscribe", "-k", f"{ns}/nxt/**", "--decoder", "msgpack"),
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(sub.stdout.readline, "")),
                              daemon=True)
    reader.start()
    bus = open_bus(SessionOptions(connect=(router,)))
    try:
        wait_for(lambda: bool(bus.alive(keys.alive("robot"), 0.5)), 30, what="the robot")
        done = bus.get(keys.nav_cmd, payload=nav_payload(op="rotate", heading="E"), timeout_s=60)
        assert done and msgpack.unpackb(done[0])["ok"]
        wait_for(lambda: any('"gridnav.Odom"' in line for line in lines), 30,
                 what="a decoded nxt/odom line")
        odom = json.loads(next(line for line in lines if '"gridnav.Odom"' in line))
        assert odom["_s"] == "gridnav.Odom" and isinstance(odom["x_m"], float)
        assert abs(odom["x_m"] - 1.65) < 0.05  # the start cell's middle, (5 + 0.5) * 0.30 m
        # The encoder too: a nav/cmd from the command line, the reply decoded.
        res = subprocess.run(_zenoh(router, "get", "-s", keys.nav_cmd, "--value",
                                    '{"_s": "gridnav.NavRequest", "_v": 1, "op": "scan", '
                                    '"directions": ["N"], "settle_s": 0.2, "window_s": 0.2}',
                                    "--encoder", "msgpack", "--decoder", "msgpack"),
                             capture_output=True, text=True, timeout=60)
        reply = json.loads(res.stdout.strip().splitlines()[-1])
        assert reply["ok"] and reply["blocked"] == {"N": True}
    finally:
        bus.close()
        sub.terminate()
        stop(sub)
        stop(robot)
