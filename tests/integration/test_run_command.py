"""``gridnav run`` starts the roles as processes, plans over Zenoh and stops them all."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from common.procs import gridnav_command

REPO = Path(__file__).resolve().parents[2]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(gridnav_command("run", *args), cwd=REPO, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})


def _children_of(pid: int) -> list[int]:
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


def test_known_map_route_is_optimal_and_exit_0(ns):
    res = _run("config/maps/known.yaml", "--ns", ns)
    assert res.returncode == 0, res.stderr
    assert "route from (5, 2) to (8, 2): 9 moves" in res.stdout
    assert _children_of(os.getpid()) == []  # nothing left running


def test_unreachable_goal_exits_3(ns):
    res = _run("config/maps/unreachable.yaml", "--ns", ns)
    assert res.returncode == 3, res.stderr
    assert "goal (8, 3) is unreachable from (0, 0)" in res.stdout


def test_bad_map_exits_2(tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [5, 5]\n")
    res = _run(str(bad))
    assert res.returncode == 2
    assert "goal: (5, 5) is outside the map" in res.stderr and "Traceback" not in res.stderr
