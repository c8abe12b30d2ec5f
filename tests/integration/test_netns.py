"""Roles on separate hosts: three network namespaces joined by veth links.

Host A runs the router and the mapping role, host B the robot, host C the
navigation role; B and C reach the router only over their own veth link to
A. Every address lives inside the namespaces this test makes, and the
namespaces (with their links) are removed afterwards.
"""

from __future__ import annotations

import os
import re
import signal
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest

from common.messages import NavStatus
from common.procs import gridnav_command, spawn, stop, wait_for
from services.recording.record import messages_of

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.netns


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


def _recorder(on, tmp_path: Path, ns: str):
    """``gridnav record`` beside the router on host A, once it records."""
    log = tmp_path / "record.log"
    proc = spawn(on("a", "record", "--out", str(tmp_path / "run.mcap"), "--ns", ns,
                    "--connect", "tcp/10.231.1.1:7447"), log)
    wait_for(lambda: "recording" in log.read_text(), 60, 0.1, what="the recorder")
    return proc


def _outcome(recorder, tmp_path: Path) -> NavStatus:
    """The mission's final nav/status, as the recorder on host A kept it."""
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(15) == 0
    finals = [NavStatus.decode(data) for data in messages_of(tmp_path / "run.mcap", "nav/status")]
    finals = [st for st in finals if st.outcome is not None]
    assert len(finals) == 1, finals
    return finals[0]


@pytest.fixture
def hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 (ip netns) to make test hosts")
    tag = uuid.uuid4().hex[:6]
    names = {h: f"gridnav-{tag}-{h}" for h in "abc"}
    try:
        _ip("netns", "add", names["a"])
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"ip netns is not permitted here: {exc.stderr.decode().strip()}")
    try:
        for h in "bc":
            _ip("netns", "add", names[h])
        # Links a-b on 10.231.1.0/24 and a-c on 10.231.2.0/24, only inside the namespaces.
        for net, other in ((1, "b"), (2, "c")):
            left, right = f"gv{tag}{other}0", f"gv{tag}{other}1"
            _ip("link", "add", left, "type", "veth", "peer", "name", right)
            _ip("link", "set", left, "netns", names["a"])
            _ip("link", "set", right, "netns", names[other])
            _ip("-n", names["a"], "addr", "add", f"10.231.{net}.1/24", "dev", left)
            _ip("-n", names[other], "addr", "add", f"10.231.{net}.2/24", "dev", right)
            _ip("-n", names["a"], "link", "set", left, "up")
            _ip("-n", names[other], "link", "set", right, "up")
        for name in names.values():
            _ip("-n", name, "link", "set", "lo", "up")
        yield names
    finally:
        for name in names.values():
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
        left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        assert tag not in left, "a test namespace was left behind"


def test_mission_across_three_hosts(hosts, ns, tmp_path):
    def on(host: str, *args: str) -> list[str]:
        return ["ip", "netns", "exec", hosts[host], *gridnav_command(*args)]

    procs = []
    try:
        procs.append(spawn(on("a", "router", "--listen", "tcp/10.231.1.1:7447",
                              "--listen", "tcp/10.231.2.1:7447"), tmp_path / "router.log"))
        procs.append(recorder := _recorder(on, tmp_path, ns))
        procs.append(spawn(on("a", "mapping", "--map", "config/mappa.yaml", "--ns", ns,
                              "--connect", "tcp/10.231.1.1:7447"), tmp_path / "mapping.log"))
        procs.append(spawn(on("b", "robot", "--map", "config/mappa.yaml", "--ns", ns,
                              "--connect", "tcp/10.231.1.1:7447"), tmp_path / "robot.log"))
        nav = spawn(on("c", "navigation", "--map", "config/mappa.yaml", "--ns", ns,
                       "--connect", "tcp/10.231.2.1:7447"), tmp_path / "navigation.log")
        procs.append(nav)
        code = nav.wait(120)
        logs = {p.name: p.read_text() for p in tmp_path.glob("*.log")}
        assert code == 0, logs
        final = _outcome(recorder, tmp_path)
        assert final.outcome == "reached" and final.visited[-1] == (8, 2)
        assert final.moves == len(final.visited) - 1
        # The robot, in its own namespace, cannot reach the navigation host directly:
        unreachable = subprocess.run(["ip", "netns", "exec", hosts["b"], "ip", "route", "get",
                                      "10.231.2.2"], capture_output=True, text=True)
        assert unreachable.returncode != 0
    finally:
        for proc in reversed(procs):
            stop(proc)


def test_a_cut_link_halts_the_robot_and_the_mission_resumes(hosts, ns, tmp_path):
    """Pull the robot's link down mid-mission, put it back: the robot halted, then it goes on."""
    def on(host: str, *args: str) -> list[str]:
        return ["ip", "netns", "exec", hosts[host], *gridnav_command(*args)]

    common = ["--ns", ns, "--map", "config/mappa.yaml"]
    procs = []
    try:
        procs.append(spawn(on("a", "router", "--listen", "tcp/10.231.1.1:7447",
                              "--listen", "tcp/10.231.2.1:7447"), tmp_path / "router.log"))
        procs.append(recorder := _recorder(on, tmp_path, ns))
        procs.append(spawn(on("a", "mapping", *common, "--connect", "tcp/10.231.1.1:7447"),
                           tmp_path / "mapping.log"))
        procs.append(spawn(on("b", "robot", *common, "--speed", "2", "--connect",
                              "tcp/10.231.1.1:7447", "--connect-timeout-s", "60"),
                           tmp_path / "robot.log"))
        nav = spawn(on("c", "navigation", *common, "--strategy", "seed", "--connect",
                       "tcp/10.231.2.1:7447"), tmp_path / "navigation.log")
        procs.append(nav)
        nav_log, robot_log = tmp_path / "navigation.log", tmp_path / "robot.log"
        link = f"gv{list(hosts.values())[0].split('-')[1]}b1"
        gone = "the navigation role is gone"
        # The link goes down right after a move, while the robot scans (a seed scan lasts
        # ~4 s here, the lease 3 s). On a loaded machine the loss may be noticed only after
        # the scan ended ("the robot was idle"): then the link comes back and the next move
        # is cut, until one cut stopped a command (a scan, or an advance if the move was
        # seen late).
        for _ in range(3):
            moves = nav_log.read_text().count("moved to")
            wait_for(lambda: nav_log.read_text().count("moved to") > moves, 60, 0.1,
                     what=f"move {moves + 1}")
            seen = robot_log.read_text().count(gone)
            _ip("-n", hosts["b"], "link", "set", link, "down")
            wait_for(lambda: robot_log.read_text().count(gone) > seen, 30, 0.2,
                     what="the robot to notice it lost its link")
            _ip("-n", hosts["b"], "link", "set", link, "up")
            if re.search(rf"{gone}: \w+ stopped", robot_log.read_text()):
                break
            assert f"{gone} (the robot was idle)" in robot_log.read_text(), robot_log.read_text()
        else:
            pytest.fail("no cut of the link came while the robot ran a command")
        code = nav.wait(180)
        logs = {p.name: p.read_text()[-3000:] for p in tmp_path.glob("*.log")}
        assert code == 0, logs
        final = _outcome(recorder, tmp_path)
        assert final.outcome == "reached" and final.visited[-1] == (8, 2)
        path = list(final.visited)
        for a, b in zip(path, path[1:]):
            assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
        assert "touched" not in robot_log.read_text() and "left the arena" not in robot_log.read_text()
    finally:
        for proc in reversed(procs):
            stop(proc)
