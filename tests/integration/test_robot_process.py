"""``gridnav router`` and ``gridnav robot`` as processes; a client drives nav/cmd over loopback."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from common.bus import Inbox, SessionOptions, open_bus
from common.keys import Keys
from common.messages import NavReply, Odom, RobotStatus, SimClock, SimTruth
from common.procs import gridnav_command, spawn, stop, wait_for
from tests.support.nav import letters, nav_payload

REPO = Path(__file__).resolve().parents[2]
CELL_M = 0.30


def test_nav_cmd_against_sim_truth(router, ns, tmp_path):
    keys = Keys(ns)
    log = tmp_path / "robot.log"
    proc = spawn(gridnav_command("robot", "--map", "config/mappa.yaml", "--connect", router,
                                 "--ns", ns, "--seed", "11"), log)
    bus = open_bus(SessionOptions(connect=(router,)))
    truths = Inbox()
    odoms = Inbox()
    try:
        bus.subscribe(keys.sim_truth, lambda _k, p: truths.post("truth", SimTruth.decode(p)))
        bus.subscribe(keys.odom, lambda _k, p: odoms.post("odom", Odom.decode(p)))
        wait_for(lambda: bus.alive(keys.alive("robot"), 0.5) == [keys.alive("robot")], 30,
                 what="the robot's liveliness token")

        def cmd(**request) -> NavReply:
            replies = bus.get(keys.nav_cmd, payload=nav_payload(**request), timeout_s=60)
            assert len(replies) == 1, log.read_text()
            return NavReply.decode(replies[0])

        def truth_cell(at_s: float) -> tuple[int, int]:
            """The cell in the sim/truth the role published with its reply at ``at_s``."""
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                item = truths.get(0.5)
                if item is not None and item[1].t_s >= at_s - 1e-3:
                    return (int(item[1].x_m // CELL_M), int(item[1].y_m // CELL_M))
            raise AssertionError(f"no sim/truth at {at_s} s")

        scan = cmd(op="scan")
        assert scan.ok and letters(scan.blocked) == {"S": False, "E": False, "N": True, "W": False}
        assert cmd(op="rotate", heading="E").ok
        moved = cmd(op="advance")
        assert moved.ok and moved.cell == (6, 2)
        assert truth_cell(moved.t_s) == (6, 2)
        again = cmd(op="scan")
        assert letters(again.blocked) == {"S": False, "E": True, "N": False, "W": False}
        assert again.t_s > scan.t_s + 12  # simulated seconds: 4 x (2 s + 1 s) each
        assert odoms.get(10) is not None
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0, log.read_text()
        assert "Traceback" not in log.read_text()
    finally:
        bus.close()
        stop(proc)


def test_python_dash_m_and_bad_flags(tmp_path):
    res = subprocess.run(gridnav_command("robot", "--map", "config/mappa.yaml", "--speed", "-1",
                                         "--connect", "tcp/127.0.0.1:1"),
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "--speed" in res.stderr
    res = subprocess.run([*gridnav_command("robot")[:2], "services.robot", "--map", "nope.yaml"],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "nope.yaml: no such file" in res.stderr


def test_killing_navigation_halts_the_robot(router, ns, tmp_path):
    """kill -9 the navigation role mid-mission: the robot halts within 0.5 s and stays still."""
    keys = Keys(ns)
    common = ["--connect", router, "--ns", ns]
    procs = [spawn(gridnav_command("mapping", "--map", "config/mappa.yaml", *common),
                   tmp_path / "mapping.log"),
             spawn(gridnav_command("robot", "--map", "config/mappa.yaml", "--realtime", *common),
                   tmp_path / "robot.log")]
    bus = open_bus(SessionOptions(connect=(router,)))
    clock, truths, status = Inbox(), Inbox(), Inbox()
    try:
        bus.subscribe(keys.sim_clock, lambda _k, p: clock.post("t", SimClock.decode(p).t_s))
        bus.subscribe(keys.sim_truth, lambda _k, p: truths.post("truth", SimTruth.decode(p)))
        bus.subscribe(keys.robot_status, lambda _k, p: status.post("s", RobotStatus.decode(p)))
        nav = spawn(gridnav_command("navigation", "--map", "config/mappa.yaml", "--strategy",
                                    "seed", *common), tmp_path / "navigation.log")
        procs.append(nav)
        last = {"s": None}

        def state() -> str | None:
            for _, st in status.drain():
                last["s"] = st
            return last["s"].state if last["s"] else None

        wait_for(lambda: state() == "busy", 60, what="the mission to start")
        newest = [t for _, t in clock.drain()]
        t_kill = newest[-1] if newest else 0.0
        os.kill(nav.pid, signal.SIGKILL)
        wait_for(lambda: state() == "idle", 10, what="the robot to halt")
        assert last["s"].t_s - t_kill <= 0.5 + 0.1  # half a second, plus the clock's spacing
        for _, _ in truths.drain():
            pass
        first = truths.get(5)[1]
        newest = {"truth": first}

        def a_second_later() -> bool:
            for _, truth in truths.drain():
                newest["truth"] = truth
            return newest["truth"].t_s > first.t_s + 1.0

        wait_for(a_second_later, 10, what="a second of simulated time")
        later = newest["truth"]
        assert later.t_s > first.t_s + 1.0
        assert abs(later.x_m - first.x_m) < 1e-3 and abs(later.yaw_rad - first.yaw_rad) < 1e-3
    finally:
        bus.close()
        for proc in procs:
            stop(proc)
