"""SIGINT or SIGTERM to any role: motors stopped, session closed, exit 0, no traceback."""

from __future__ import annotations

import signal
import socket
from pathlib import Path

import msgpack
import pytest

from common.bus import Inbox, SessionOptions, open_bus
from common.keys import VIEWER_READY, Keys
from common.messages import RobotStatus
from common.procs import free_port, gridnav_command, spawn, stop, wait_for

ROLES = ["router", "mapping", "robot", "navigation", "viewer", "virtual-brick"]


def _listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        return True
    except OSError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("role", ROLES)
def test_each_role_stops_cleanly(role: str, sig: signal.Signals, router: str, ns: str,
                                 tmp_path: Path) -> None:
    keys = Keys(ns)
    common = ["--connect", router, "--ns", ns]
    helpers = []
    bus = open_bus(SessionOptions(connect=(router,)))
    status = Inbox()
    try:
        if role in ("navigation", "viewer"):
            helpers.append(spawn(gridnav_command("mapping", "--map", "config/mappa.yaml", *common),
                                 tmp_path / "mapping.log"))
        if role == "navigation":
            helpers.append(spawn(gridnav_command("robot", "--map", "config/mappa.yaml",
                                                 "--realtime", *common), tmp_path / "robot.log"))
            bus.subscribe(keys.robot_status, lambda _k, p: status.post("s", RobotStatus.decode(p)))
        port = free_port()
        args = {
            "router": ["router", "--listen", f"tcp/127.0.0.1:{port}"],
            "mapping": ["mapping", "--map", "config/mappa.yaml", *common],
            "robot": ["robot", "--map", "config/mappa.yaml", "--realtime", *common],
            "navigation": ["navigation", "--map", "config/mappa.yaml", "--strategy", "seed",
                           *common],
            "viewer": ["viewer", "--out", str(tmp_path / "out"), "--serve", str(port), *common],
            "virtual-brick": ["virtual-brick", "--map", "config/mappa.yaml", "--port", str(port)],
        }[role]
        log = tmp_path / f"{role}.log"
        proc = spawn(gridnav_command(*args), log)
        helpers.append(proc)
        if role in ("router", "virtual-brick", "viewer"):
            wait_for(lambda: _listening(port), 30, what=f"the {role} to listen")
        else:
            wait_for(lambda: bool(bus.alive(keys.alive(role), 0.5)), 30, what=f"the {role}")
        if role == "viewer":  # it has the map and drew it: there is a map.png to write
            wait_for(lambda: bool(bus.alive(keys.alive(VIEWER_READY), 0.5)), 30,
                     what="the viewer's first frame")
        if role == "robot":  # something moving when the signal comes
            bus.put(keys.cmd_vel, msgpack.packb({"_s": "gridnav.CmdVel", "_v": 1,
                                                 "linear_mps": 0.05, "angular_radps": 0.0}))
        if role == "navigation":
            last: dict[str, RobotStatus] = {}

            def robot_state() -> str | None:
                for _, st in status.drain():
                    last["s"] = st
                return last["s"].state if last else None

            wait_for(lambda: robot_state() == "busy", 30, what="the mission to start")
        proc.send_signal(sig)
        assert proc.wait(15) == 0, log.read_text()
        text = log.read_text()
        assert "Traceback" not in text, text
        if role not in ("router", "virtual-brick"):
            wait_for(lambda: not bus.alive(keys.alive(role), 0.5), 10, what="the token to go")
        if role == "navigation":  # it told the robot to stop on its way out
            wait_for(lambda: robot_state() == "idle", 10, what="the robot to stop")
        if role == "viewer":
            assert (tmp_path / "out" / "map.png").exists()
    finally:
        bus.close()
        for p in reversed(helpers):
            stop(p)
