"""``gridnav run``'s report: the mission's outcome, from its final ``nav/status``, as JSON and a summary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from common.mapfile import MapSpec
from common.messages import NavStatus, RobotStatus, SimTruth


def mission_report(final: NavStatus, spec: MapSpec, robot: RobotStatus | None,
                   truth: SimTruth | None, known: list[list[int]], wall_s: float) -> dict[str, Any]:
    """The report of a finished mission: ``final`` is navigation's last status (its outcome set).

    Collisions and the true final cell come from the simulated world's truth
    when there is one (the sim backend, the virtual brick), not from what the
    robot believes; a real brick has no truth to tell.
    """
    if truth is not None:
        faults = list(truth.faults)
        c = spec.cell_size_m
        true_cell: list[int] | None = [int(truth.x_m // c), int(truth.y_m // c)]
    else:
        faults = list(robot.faults) if robot is not None else []
        true_cell = None
    return {
        "reached": final.outcome == "reached",
        "reason": final.outcome,
        "start": list(spec.start),
        "goal": list(final.goal),  # the last goal set (nav/goal), else the map's
        "moves": final.moves,
        "path": [list(c) for c in final.visited],
        "scans": final.scans,
        "replans": final.replans,
        "collisions": sum(1 for f in faults if "cone" in f),
        "faults": faults,
        "true_cell": true_cell,
        "sim_time_s": final.t_s,
        "wall_time_s": round(wall_s, 3),
        "strategy": final.strategy,
        "known_obstacles": known,
        "map": spec.path,
    }


def print_summary(report: dict[str, Any], logs: Path, drawn: Path | None) -> None:
    verdict = "goal reached" if report["reached"] else f"goal not reached ({report['reason']})"
    print(f"{verdict}: {report['moves']} moves, {report['scans']} scans, "
          f"{report['replans']} replans, {report['sim_time_s']:.1f} s simulated in "
          f"{report['wall_time_s']:.2f} s; collisions {report['collisions']}")
    path = report["path"]
    if report["true_cell"] is not None and path and report["true_cell"] != path[-1]:
        print(f"the robot believes it is in {tuple(path[-1])}; the world has it in "
              f"{tuple(report['true_cell'])}")
    if report["path"]:
        print("path: " + " ".join(f"({x},{y})" for x, y in report["path"]))
    if drawn is not None:
        print(f"map: {drawn / 'map.png'}  video: {drawn / 'run.mp4'}")
    print(f"logs: {logs}")
