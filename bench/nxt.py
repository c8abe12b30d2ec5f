"""The hardware path's benchmark: missions through nxt-python and the virtual brick, on each link.

    python bench/nxt.py                        # the maps below, on ideal, usb and bluetooth
    python bench/nxt.py --links usb --maps config/maps/known.yaml
    python bench/nxt.py --links bluetooth --warm  # and again, from what each run learnt
    python bench/nxt.py --links bluetooth --edge-program off  # no program on the brick

Each row is one ``gridnav run MAP --backend virtual-nxt --link L`` as a user
runs it, in real time, beside the same map on the sim backend (as fast as
possible). Columns: the outcome, simulated (robot) time, moves, the time
against the sim backend's, and what the simulated world says happened
(the true final cell against the goal, collisions), not what the robot
believes. A run that did not reach the goal gives its reason.

With ``--warm`` each run is made twice on the same robot (the same seed's
world): the first with ``--odometry FILE`` writes the odometry calibration it
learnt, the second starts from it (a robot that remembers its track and
wheels); the second row, ``warm``, is set against the sim backend's own
second run. With ``--edge-program on|off`` the virtual-nxt runs get a robot
config with ``brick.edge_program`` so (the stock one, ``auto``, otherwise: the
program runs over bluetooth, not over usb or ideal).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.walk import program_flag  # noqa: E402
from common.mapfile import load_map  # noqa: E402
from common.procs import gridnav_command  # noqa: E402
from services.virtual_brick.links import LINKS as VIRTUAL_LINKS  # noqa: E402

MAPS = ["config/maps/short.yaml", "config/maps/known.yaml", "config/mappa.yaml"]
LINKS = list(VIRTUAL_LINKS)  # the virtual brick's link profiles


def mission(map_path: str, *flags: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        res = subprocess.run(gridnav_command("run", map_path, "--no-draw", "--report", str(report),
                                             "--out", tmp, *flags),
                             cwd=ROOT, capture_output=True, text=True, timeout=1800)
        if report.exists():
            return json.loads(report.read_text())
        # No report: how far it got (the last progress line) and why it stopped (navigation's log).
        progress = [line for line in res.stdout.splitlines() if line.startswith("sim ")]
        nav_log = Path(tmp) / "logs" / "navigation.log"
        ended = [line for line in nav_log.read_text().splitlines() if "mission " in line] \
            if nav_log.exists() else []
        why = ended[-1].split("(", 1)[-1].rstrip(")") if ended else f"exit {res.returncode}"
        return {"reason": "error", "detail": (progress[-1].split("  replans")[0].strip() + ": "
                                              if progress else "") + why}


def row(name: str, link: str, r: dict, sim_s: float | None, goal: list[int]) -> str:
    if r.get("reason") == "error":
        return f"{name:<10} {link:<14} error at {r.get('detail', '')[:100]}"
    ratio = f"{r['sim_time_s'] / sim_s:5.2f}x" if sim_s else "     -"
    truth = "-" if r.get("true_cell") is None else (
        "goal" if r["true_cell"] == goal else f"{tuple(r['true_cell'])}")
    return (f"{name:<10} {link:<14} {r['reason']:<11} {r['sim_time_s']:7.1f} {r['moves']:>5} "
            f"{ratio:>7} {truth:>8} {r['collisions']:>10}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", nargs="+", default=MAPS)
    parser.add_argument("--links", nargs="+", default=LINKS, choices=LINKS)
    parser.add_argument("--warm", action="store_true",
                        help="each run again, started from the odometry calibration it learnt")
    program_flag(parser)
    args = parser.parse_args()
    print(f"{'map':<10} {'backend':<14} {'outcome':<11} {'sim s':>7} {'moves':>5} "
          f"{'vs sim':>7} {'true end':>8} {'collisions':>10}")
    with tempfile.TemporaryDirectory() as kept:
        config: list[str] = []
        if args.edge_program != "auto":
            robot = Path(kept) / "robot.yaml"
            yaml = {"on": "true", "off": "false"}[args.edge_program]
            robot.write_text((ROOT / "config/robot.yaml").read_text().replace(
                "edge_program: auto", f"edge_program: {yaml}"))
            config = ["--config", str(robot)]
        for map_path in args.maps:
            name = Path(map_path).stem
            goal = list(load_map(ROOT / map_path).goal)
            sim_s: dict[bool, float | None] = {}
            for link in ["sim", *args.links]:
                backend = [] if link == "sim" else \
                    ["--backend", "virtual-nxt", "--link", link, *config]
                odometry = ["--odometry", str(Path(kept) / f"{name}-{link}.json")] \
                    if args.warm else []
                for warm in (False, True) if args.warm else (False,):
                    r = mission(map_path, "--strategy", "fast", *backend, *odometry)
                    if link == "sim":
                        sim_s[warm] = r.get("sim_time_s")
                    label = link + (" warm" if warm else "")
                    print(row(name, label, r, None if link == "sim" else sim_s[warm], goal),
                          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
