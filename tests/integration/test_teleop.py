"""Teleop overrides the mission without losing it: ``gridnav teleop`` in tmux, keys sent to it
while the robot drives a mission; the mission pauses, the robot turns, then it re-localises and
reaches the goal (the simulated world agreeing)."""

from __future__ import annotations

import json
import math
import os
import signal
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.messages import NavStatus, Odom
from common.procs import gridnav_command, spawn, stop, wait_for

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux (make test installs it)")
def test_keys_in_a_terminal_take_over_then_the_mission_resumes(router: str, ns: str,
                                                                tmp_path: Path) -> None:
    keys = Keys(ns)
    bus = open_bus(SessionOptions(connect=(router,)))
    states: list[str] = []
    yaws: list[float] = []
    bus.subscribe(keys.nav_status, lambda _k, p: states.append(NavStatus.decode(p).state))
    bus.subscribe(keys.odom, lambda _k, p: yaws.append(Odom.decode(p).yaw_rad))
    run = spawn(gridnav_command("run", "config/maps/free.yaml", "--speed", "2", "--connect",
                                router, "--ns", ns, "--out", str(tmp_path / "run"),
                                "--report", str(tmp_path / "report.json")), tmp_path / "run.log")
    sock = f"gridnav-{ns}"
    tmux = ["tmux", "-L", sock]
    pids: list[int] = []
    try:
        wait_for(lambda: "moving" in states, 60, what="the mission to drive")
        teleop = " ".join(gridnav_command("teleop", "--connect", router, "--ns", ns))
        subprocess.run(tmux + ["new-session", "-d", "-s", "t", "-x", "100", "-y", "20",
                               f"cd {REPO} && {teleop} 2> {tmp_path / 'teleop.err'}"],
                       check=True, timeout=10)
        pids = [int(subprocess.run(tmux + ["display", "-p", "-t", "t", fmt], check=True,
                                   capture_output=True, text=True).stdout)
                for fmt in ("#{pid}", "#{pane_pid}")]

        def screen() -> str:
            return subprocess.run(tmux + ["capture-pane", "-p", "-t", "t"], capture_output=True,
                                  text=True).stdout
        wait_for(lambda: "arrows or WASD" in screen(), 30, what="gridnav teleop's prompt")
        yaw0 = yaws[-1]
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:  # a key held down: the terminal repeats it
            subprocess.run(tmux + ["send-keys", "-t", "t", "Left"], check=True, timeout=5)
            time.sleep(0.08)  # the keyboard's repeat rate, not a wait for a condition
        assert "drive: +0.00 m/s +1.50 rad/s" in screen()
        wait_for(lambda: "teleop" in states, 20, what="the mission to pause for teleop")
        assert any(abs(math.remainder(y - yaw0, 2 * math.pi)) > 0.5 for y in yaws), \
            "the robot did not turn on the keys"
        subprocess.run(tmux + ["send-keys", "-t", "t", "q"], check=True, timeout=5)
        assert run.wait(120) == 0, (tmp_path / "run.log").read_text()[-2000:]
    finally:
        subprocess.run(tmux + ["kill-server"], capture_output=True, timeout=10)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        bus.close()
        stop(run)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["reached"] and report["true_cell"] == report["goal"], report
    assert report["collisions"] == 0
    after = states[states.index("teleop"):]
    assert "moving" in after, "the mission did not resume after teleop"
