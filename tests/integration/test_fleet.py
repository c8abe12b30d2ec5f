"""A fleet on one arena: ``gridnav run FLEET.yaml``, every robot its own roles, the coordinator.

``gridnav run`` simulates every robot in one arena (one process, one clock, as fast as
possible); the tests of slowed and stopped robots start each robot's role by hand, as robots
beside their own bricks run, each on its own pace.
"""

from __future__ import annotations

import ast
import json
import os
import re
import signal
import subprocess
from pathlib import Path

import cv2
import pytest

from common.mapfile import load_map
from common.procs import free_port, gridnav_command, spawn, stop, wait_for
from services.viewer.render import ROBOT_COLOURS, cell_px
from tests.integration.test_run_command import _processes_with, _run

REPO = Path(__file__).resolve().parents[2]
ROBOT_KEYS = {"reached", "reason", "start", "goal", "moves", "path", "timeline", "scans",
              "collisions"}
FLEET_KEYS = {"robots", "robot_collisions", "makespan_s", "sum_of_moves", "lower_bound_moves",
              "sim_time_s", "wall_time_s"}


def _check_fleet(report: dict, map_path: str) -> None:
    spec = load_map(REPO / map_path)
    assert FLEET_KEYS <= set(report)
    assert set(report["robots"]) == {r.name for r in spec.fleet}
    cones = set(spec.cones())
    for robot in spec.fleet:
        r = report["robots"][robot.name]
        assert ROBOT_KEYS <= set(r)
        assert r["reached"] and r["collisions"] == 0
        path = [tuple(c) for c in r["path"]]
        assert path[0] == robot.start and path[-1] == robot.goal
        assert r["moves"] == len(path) - 1 and not set(path) & cones
        for a, b in zip(path, path[1:]):
            assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
        # Every cell entered is on the timeline, in order, on the shared clock.
        assert [tuple(e[1:]) for e in r["timeline"]] == path
        times = [e[0] for e in r["timeline"]]
        assert times == sorted(times)
    # The world's truth: no two bodies ever touched.
    assert report["robot_collisions"] == 0, report["contacts"]
    assert report["sum_of_moves"] >= report["lower_bound_moves"]


@pytest.mark.parametrize("map_path", ["config/maps/fleet_corridor.yaml",
                                      "config/maps/fleet_goal_on_path.yaml",
                                      "config/maps/fleet_cross.yaml",
                                      "config/maps/fleet_cone_appears.yaml"])
def test_fleet_scenarios_reach_without_contact(map_path: str, ns: str, tmp_path: Path) -> None:
    code, report, out = _run(ns, tmp_path, map_path)
    assert code == 0, out
    _check_fleet(report, map_path)


def test_a_fleet_run_at_speed_0_is_the_same_for_its_seed(ns: str, tmp_path: Path) -> None:
    """Four robots crossing, twice with one seed and once with another: the same report
    (wall time and memory aside), every cell entered at the same moment; another seed's
    robots drive differently."""
    runs = []
    for k, seed in enumerate(("3", "3", "4")):
        code, report, out = _run(f"{ns}{k}", tmp_path / str(k), "config/maps/fleet_cross.yaml",
                                 "--seed", seed)
        assert code == 0, out
        for volatile in ("wall_time_s", "peak_rss_mb"):
            report.pop(volatile)
        runs.append(report)
    assert runs[0] == runs[1]
    timelines = [{n: r["timeline"] for n, r in run["robots"].items()} for run in runs]
    assert timelines[2] != timelines[0]


def test_the_corridor_is_passed_through_its_bay_and_drawn(ns: str, tmp_path: Path) -> None:
    report = tmp_path / "report.json"
    res = subprocess.run(gridnav_command("run", "config/maps/fleet_corridor.yaml", "--ns", ns,
                                         "--draw", "--report", str(report), "--out",
                                         str(tmp_path / "out")),
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert _processes_with(ns) == [], "a role outlived gridnav run"
    assert res.returncode == 0, res.stdout + res.stderr
    body = json.loads(report.read_text())
    paths = [r["path"] for r in body["robots"].values()]
    assert any([3, 1] in p for p in paths)  # the bay, north of the corridor's middle
    frame = cv2.imread(str(tmp_path / "out" / "map.png"))
    assert frame is not None and (tmp_path / "out" / "run.mp4").stat().st_size > 0
    # Each robot's goal flagged in its colour (in the cell's top left corner).
    px = cell_px(2, 7)
    flag = 2 * max(1, px // 20) + 2
    for k, name in enumerate(("ada", "bob")):
        x, y = body["robots"][name]["goal"]
        pixel = frame[(1 - y) * px + flag, x * px + flag].astype(int)
        assert (abs(pixel - ROBOT_COLOURS[k]) <= 40).all(), (name, pixel)


def _by_hand(ns: str, tmp_path: Path, map_path: str, speeds: dict[str, str],
             procs: dict[str, subprocess.Popen]) -> None:
    """A fleet's roles started one by one, each robot its own simulator at its own speed."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--connect", endpoint, "--ns", ns]
    procs["router"] = spawn(gridnav_command("router", "--listen", endpoint),
                            tmp_path / "router.log")
    procs["mapping"] = spawn(gridnav_command("mapping", "--map", map_path, *common),
                             tmp_path / "mapping.log")
    procs["fleet"] = spawn(gridnav_command("fleet", "--map", map_path, *common),
                           tmp_path / "fleet.log")
    for name, speed in speeds.items():
        procs[f"robot-{name}"] = spawn(gridnav_command(
            "robot", "--map", map_path, "--name", name, "--speed", speed, *common),
            tmp_path / f"robot-{name}.log")
        procs[f"nav-{name}"] = spawn(gridnav_command(
            "navigation", "--map", map_path, "--name", name, *common),
            tmp_path / f"nav-{name}.log")


def _all_reach_untouched(tmp_path: Path, names: list[str],
                         procs: dict[str, subprocess.Popen]) -> None:
    for name in names:
        assert procs[f"nav-{name}"].wait(240) == 0, (tmp_path / f"nav-{name}.log").read_text()
        assert "mission reached" in (tmp_path / f"nav-{name}.log").read_text()
        assert "touched" not in (tmp_path / f"robot-{name}.log").read_text()


def test_a_robot_ten_times_slower_holds_the_others_up_but_never_meets_them(
        ns: str, tmp_path: Path) -> None:
    """Ada's simulator runs at a tenth of Bob's pace."""
    procs: dict[str, subprocess.Popen] = {}
    try:
        _by_hand(ns, tmp_path, "config/maps/fleet_corridor.yaml", {"ada": "1", "bob": "10"},
                 procs)
        _all_reach_untouched(tmp_path, ["ada", "bob"], procs)
    finally:
        for proc in reversed(list(procs.values())):
            stop(proc)


def test_a_fleet_of_virtual_bricks_shares_one_arena(ns: str, tmp_path: Path) -> None:
    """Each robot's bridge drives its own virtual brick through nxt-python over USB-like
    links, in real time; the bricks' bodies are in one world, whose truth the report is."""
    fleet = tmp_path / "crossing.yaml"  # two robots whose shortest paths cross in the middle
    fleet.write_text("size: {rows: 3, cols: 3}\nrobots:\n"
                     "  - {name: ada, start: [0, 1], goal: [2, 1], heading: E}\n"
                     "  - {name: bob, start: [1, 0], goal: [1, 2], heading: N}\n")
    map_path = str(fleet)
    code, report, out = _run(ns, tmp_path, map_path, "--backend", "virtual-nxt")
    assert code == 0, out
    _check_fleet(report, map_path)
    logs = tmp_path / "out" / "logs"
    assert (logs / "virtual-brick.log").read_text().count("virtual brick on") == 2
    for name in ("ada", "bob"):
        assert "nxt backend" in (logs / f"robot-{name}.log").read_text()
    code, _, out = _run(ns, tmp_path / "nxt", map_path, "--backend", "nxt")
    assert code == 2 and "virtual bricks" in out


def test_on_an_unknown_field_the_cones_seen_are_everyone_s(ns: str, tmp_path: Path) -> None:
    """Eight robots, cones unknown: the map learns them from every robot's sonar, the
    coordinator plans all again when one is seen, and no robot is recorded as a cone."""
    map_path = "config/maps/fleet_unknown_field.yaml"
    code, report, out = _run(ns, tmp_path, map_path)
    assert code == 0, out
    _check_fleet(report, map_path)
    spec = load_map(REPO / map_path)
    log = (tmp_path / "out" / "logs" / "fleet.log").read_text()
    seen = {ast.literal_eval(m) for m in re.findall(r"saw a cone in (\(\d+, \d+\))", log)}
    assert seen and seen <= set(spec.cones())  # every cone reported is a real one
    assert len({line.split()[4] for line in log.splitlines() if "saw a cone" in line}) > 1


def test_a_robot_whose_navigation_is_killed_is_an_obstacle_the_others_pass(
        ns: str, tmp_path: Path) -> None:
    """Cy's navigation role is killed after its first move: its robot halts where it is, the
    coordinator plans Ada and Bob again round it, and they reach their goals."""
    out, report = tmp_path / "out", tmp_path / "report.json"
    proc = _open_field_until_cy_moved(ns, out, report)
    try:
        os.kill(_role_of(ns, "navigation", "cy"), signal.SIGKILL)
        output = proc.communicate(timeout=240)[0]
    finally:
        stop(proc)
    assert proc.returncode == 3, output
    body = json.loads(report.read_text())
    assert body["robots"]["cy"]["reason"] == "lost"
    assert body["robots"]["ada"]["reached"] and body["robots"]["bob"]["reached"]
    assert body["robot_collisions"] == 0, body["contacts"]
    fleet_log = (out / "logs" / "fleet.log").read_text()
    gone = re.search(r"cy is gone in (\(.*\)): an obstacle to the others; planning again",
                     fleet_log)
    assert gone, fleet_log
    held = {tuple(c) for c in ast.literal_eval(gone.group(1))}
    assert tuple(body["robots"]["cy"]["path"][-1]) in held  # where its body stopped
    lost_at = body["robots"]["cy"]["lost_at_s"]
    for name in ("ada", "bob"):
        # Once cy was gone, nobody entered the cells it held.
        entered = {tuple(e[1:]) for e in body["robots"][name]["timeline"] if e[0] > lost_at}
        assert not entered & held, f"{name} drove into a cell cy held"
    assert _processes_with(ns) == []


def _open_field_until_cy_moved(ns: str, out: Path, report: Path) -> subprocess.Popen:
    """``gridnav run`` of the open field's three robots, once Cy has made its first move."""
    proc = subprocess.Popen(gridnav_command("run", "config/maps/fleet_open.yaml", "--ns", ns,
                                            "--report", str(report), "--out", str(out)),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = out / "logs" / "navigation-cy.log"
    try:
        wait_for(lambda: log.exists() and "moved to" in log.read_text(), 120, 0.05,
                 what="cy's first move")
    except BaseException:
        stop(proc)
        raise
    return proc


def _role_of(ns: str, role: str, robot: str) -> int:
    """The PID of ``robot``'s ``role`` process (its command line names both)."""
    pids = [pid for pid in _processes_with(ns) if f"--name {robot}" in _cmdline(pid)
            and f" {role} " in _cmdline(pid)]
    assert len(pids) == 1, pids
    return pids[0]


def _cmdline(pid: int) -> str:
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def test_a_robot_stopped_for_a_while_mid_run_holds_no_one_up_it_need_not(
        ns: str, tmp_path: Path) -> None:
    """Cy's robot role is frozen (SIGSTOP) after its first move, as a stalled motor or a
    dead link would stop it: Ada goes on meanwhile; Cy is let go again and every robot
    reaches its goal, no two bodies ever touching."""
    procs: dict[str, subprocess.Popen] = {}
    frozen = None
    try:
        _by_hand(ns, tmp_path, "config/maps/fleet_open.yaml",
                 {"ada": "4", "bob": "4", "cy": "4"}, procs)
        cy, ada = tmp_path / "nav-cy.log", tmp_path / "nav-ada.log"
        wait_for(lambda: cy.exists() and "moved to" in cy.read_text(), 120, 0.05,
                 what="cy's first move")
        frozen = procs["robot-cy"].pid
        os.kill(frozen, signal.SIGSTOP)
        moved = ada.read_text().count("moved to")
        cy_moves = cy.read_text().count("moved to")
        wait_for(lambda: ada.read_text().count("moved to") >= moved + 3 or
                 "mission reached" in ada.read_text(), 120, 0.1, what="Ada to go on")
        assert cy.read_text().count("moved to") == cy_moves  # Cy stood still meanwhile
        os.kill(frozen, signal.SIGCONT)
        frozen = None
        _all_reach_untouched(tmp_path, ["ada", "bob", "cy"], procs)
    finally:
        if frozen is not None:
            os.kill(frozen, signal.SIGCONT)
        for proc in reversed(list(procs.values())):
            stop(proc)


def test_a_robot_shut_in_waits_and_goes_once_a_way_opens(ns: str, tmp_path: Path) -> None:
    """Ada's goal is beyond a wall whose one gap holds a cone until t = 40 s: shut in, she
    waits, looks again as the cones she saw are forgotten, and goes through once the gap is
    open; Bob reaches his goal meanwhile."""
    code, report, out = _run(ns, tmp_path, "config/maps/fleet_shut_in.yaml")
    assert code == 0, out
    ada, bob = report["robots"]["ada"], report["robots"]["bob"]
    assert ada["reached"] and bob["reached"] and report["robot_collisions"] == 0
    assert ada["collisions"] == bob["collisions"] == 0
    through = [t for t, x, y in ada["timeline"] if (x, y) == (3, 0)]
    assert through and through[0] > 40.0  # the gap, once its cone had gone
    assert bob["timeline"][-1][0] < 40.0  # bob was not held up by her
    logs = tmp_path / "out" / "logs"
    assert "shut in" in (logs / "navigation-ada.log").read_text()
    assert "shut in" in (logs / "fleet.log").read_text()
