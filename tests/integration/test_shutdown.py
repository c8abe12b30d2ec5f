"""SIGINT or SIGTERM to any role: motors stopped, session closed, exit 0, no traceback."""

from __future__ import annotations

import os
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


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry.name))
    return out


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie may wait for a reaper that is slow)."""
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_run_killed_outright_takes_its_roles_with_it(ns: str, tmp_path: Path) -> None:
    """``gridnav run`` killed by SIGKILL (as a test's stop does after 5 s, when a run writing its
    video on a loaded machine takes longer): its roles, each in a session of its own, had run
    on for good, a robot role among them. Each gets SIGTERM when the run dies, and stops."""
    run = spawn(gridnav_command("run", "config/maps/short.yaml", "--stay", "--ns", ns,
                                "--out", str(tmp_path / "out")), tmp_path / "run.log")
    roles: list[int] = []
    try:
        wait_for(lambda: len(_children(run.pid)) >= 4, 60, what="the run's roles")
        roles = _children(run.pid)
        run.kill()
        run.wait(10)
        wait_for(lambda: not any(_running(p) for p in roles), 30,
                 what="the roles to stop once the run is gone")
    finally:
        stop(run)
        for pid in roles:
            if _running(pid):
                os.kill(pid, signal.SIGKILL)


def test_a_stopped_navigation_role_whose_robot_is_out_of_reach_ends(ns: str,
                                                                    tmp_path: Path) -> None:
    """Its router gone (a test's, once the test ended), a navigation role told to stop waited
    for the robot's reply to its last stop as for any command, 15 minutes, and ran on after
    its run was gone. The stop on the way out is waited for 5 s."""
    port = free_port()
    router = f"tcp/127.0.0.1:{port}"
    common = ["--connect", router, "--ns", ns]
    procs = [spawn(gridnav_command("router", "--listen", router), tmp_path / "router.log")]
    try:
        wait_for(lambda: _listening(port), 30, what="the router to listen")
        procs.append(spawn(gridnav_command("mapping", "--map", "config/maps/short.yaml", *common),
                           tmp_path / "mapping.log"))
        procs.append(spawn(gridnav_command("robot", "--map", "config/maps/short.yaml", *common),
                           tmp_path / "robot.log"))
        nav = spawn(gridnav_command("navigation", "--map", "config/maps/short.yaml", "--stay",
                                    *common), tmp_path / "navigation.log")
        procs.append(nav)
        log = tmp_path / "navigation.log"
        wait_for(lambda: "waiting for the next goal" in log.read_text(), 60,
                 what="the first goal reached")
        for proc in procs[:3]:  # the router and the others gone: the robot out of reach
            stop(proc)
        nav.send_signal(signal.SIGINT)
        wait_for(lambda: nav.poll() is not None, 30, what="the navigation role to end")
    finally:
        for proc in reversed(procs):
            stop(proc)
