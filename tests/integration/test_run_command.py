"""``gridnav run``: every role in its own process, the mission end to end, and a clean stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

import pytest

from common.mapfile import load_map
from common.procs import gridnav_command, stop, wait_for
from common.wavefront import distance_field

REPO = Path(__file__).resolve().parents[2]
REPORT_KEYS = {"reached", "reason", "start", "goal", "moves", "path", "scans", "replans",
               "collisions", "sim_time_s", "wall_time_s", "strategy", "known_obstacles"}


def _processes_with(marker: str) -> list[int]:
    """PIDs whose command line contains ``marker`` (the test's own namespace)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) != os.getpid():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if marker in cmdline:
                out.append(int(entry.name))
    return out


def _run(ns: str, tmp_path: Path, map_path: str, *flags: str) -> tuple[int, dict, str]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    report = tmp_path / "report.json"
    res = subprocess.run(gridnav_command("run", map_path, "--ns", ns, "--no-draw", "--report",
                                         str(report), "--out", str(tmp_path / "out"), *flags),
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert _processes_with(ns) == [], "a role outlived gridnav run"
    body = json.loads(report.read_text()) if report.exists() else {}
    return res.returncode, body, res.stdout + res.stderr


def _check(report: dict, map_path: str) -> None:
    spec = load_map(REPO / map_path)
    assert REPORT_KEYS <= set(report)
    path = [tuple(c) for c in report["path"]]
    assert path[0] == spec.start and report["moves"] == len(path) - 1
    for a, b in zip(path, path[1:]):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
    assert all(0 <= x < spec.cols and 0 <= y < spec.rows for x, y in path)
    fixed = set(spec.cones()) - {e.cell for e in spec.events}
    assert not set(path) & fixed and report["collisions"] == 0
    if not spec.unknown_map and report["reached"]:
        assert report["moves"] == distance_field(spec.blocked_mask(), spec.goal)[
            spec.start[1], spec.start[0]]


@pytest.mark.parametrize("map_path,strategy", [
    ("config/mappa.yaml", "fast"), ("config/mappa.yaml", "seed"),
    ("config/maps/free.yaml", "fast"), ("config/maps/known.yaml", "fast"),
    ("config/maps/maze.yaml", "fast"), ("config/maps/maze_known.yaml", "seed"),
    ("config/maps/moving.yaml", "fast"), ("config/maps/corridor.yaml", "fast"),
    ("config/maps/start_is_goal.yaml", "fast"), ("config/maps/field.yaml", "fast"),
])
def test_missions_reach_the_goal(map_path: str, strategy: str, ns: str, tmp_path: Path) -> None:
    code, report, output = _run(ns, tmp_path, map_path, "--strategy", strategy)
    assert code == 0, output
    assert report["reached"] and report["reason"] == "reached" and report["strategy"] == strategy
    _check(report, map_path)
    assert "goal reached" in output
    assert all(v is None or v < 100 for v in report["peak_rss_mb"].values())


def test_unreachable_exits_3_without_moving(ns: str, tmp_path: Path) -> None:
    code, report, output = _run(ns, tmp_path, "config/maps/unreachable.yaml")
    assert code == 3, output
    assert report["reason"] == "unreachable" and report["moves"] == 0 and not report["reached"]


def test_timeout_exits_3(ns: str, tmp_path: Path) -> None:
    code, report, output = _run(ns, tmp_path, "config/maps/moving.yaml", "--max-sim-time", "60")
    assert code == 3, output
    assert report["reason"] == "timeout" and 60 <= report["sim_time_s"] < 120


def test_bad_map_and_flags_exit_2(ns: str, tmp_path: Path) -> None:
    bad = tmp_path / "m.yaml"
    bad.write_text("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [5, 5]\n")
    code, _, output = _run(ns, tmp_path, str(bad))
    assert code == 2 and "goal: (5, 5) is outside the map" in output and "Traceback" not in output
    code, _, output = _run(ns, tmp_path, "config/mappa.yaml", "--speed", "-2")
    assert code == 2 and "--speed" in output


def _start_run(ns: str, tmp_path: Path, *flags: str) -> subprocess.Popen:
    return subprocess.Popen(gridnav_command("run", "config/maps/maze.yaml", "--ns", ns,
                                            "--no-draw", "--out", str(tmp_path / "out"), *flags),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


def test_ctrl_c_stops_every_role(ns: str, tmp_path: Path) -> None:
    proc = _start_run(ns, tmp_path, "--realtime")  # real time: the mission takes minutes
    try:
        assert proc.stdout is not None
        wait_for(lambda: "moves" in proc.stdout.readline(), 60, what="the first progress line")
        assert len(_processes_with(ns)) >= 4  # router, mapping, robot, navigation
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 1
        assert "interrupted" in proc.stdout.read()
        assert _processes_with(ns) == []
    finally:
        stop(proc)


def test_a_crashed_role_ends_the_run_with_exit_1(ns: str, tmp_path: Path) -> None:
    proc = _start_run(ns, tmp_path, "--realtime")
    try:
        assert proc.stdout is not None
        wait_for(lambda: "moves" in proc.stdout.readline(), 60, what="the first progress line")
        robots = [p for p in _processes_with(ns) if b"robot" in
                  Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")[3:5]]
        assert len(robots) == 1
        os.kill(robots[0], signal.SIGKILL)
        assert proc.wait(60) == 1
        out = proc.stdout.read()
        assert "the robot role exited early" in out or "navigation role ended" in out, out
        assert _processes_with(ns) == []
    finally:
        stop(proc)


def test_a_mission_is_reproducible_for_its_seed(ns: str, tmp_path: Path) -> None:
    runs = []
    for i in range(2):
        code, report, output = _run(ns, tmp_path / str(i), "config/maps/field.yaml",
                                    "--seed", "5")
        assert code == 0, output
        runs.append(report)
    assert runs[0]["path"] == runs[1]["path"] and runs[0]["sim_time_s"] == runs[1]["sim_time_s"]


def test_a_killed_mapping_role_is_restarted_and_recovers_the_map(ns: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(gridnav_command("run", "config/maps/field.yaml", "--ns", ns,
                                            "--no-draw", "--out", str(out),
                                            "--report", str(tmp_path / "r.json")),
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert proc.stdout is not None
        # By the third move the mapping role holds cones seen so far.
        wait_for(lambda: "moves 3" in proc.stdout.readline(), 120, what="three moves")
        state = out / "logs" / "mapping-state.bin"
        from common.messages import GridState
        from common.grid_model import GridModel

        saved = GridModel.from_state(GridState.decode(state.read_bytes()))
        assert saved.blocked_cells()  # cones seen before the kill
        mapping = [p for p in _processes_with(ns) if b"mapping" in
                   Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")[3:5]]
        assert len(mapping) == 1
        os.kill(mapping[0], signal.SIGKILL)
        rest = proc.communicate(timeout=600)[0]
    finally:
        stop(proc)
    assert proc.returncode == 0, rest
    assert "the mapping role exited (code -9): restarting it (1 of 2)" in rest
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["reached"] and report["collisions"] == 0
    # The restarted role took the grid up where the killed one left it (a fresh
    # one would start at revision 1 with nothing blocked).
    import re

    restored = re.search(r"restored the grid from \S+ \(revision (\d+), (\d+) blocked\)",
                         (out / "logs" / "mapping.log").read_text())
    assert restored and int(restored.group(1)) >= saved.rev and int(restored.group(2)) > 0
