"""Mission benchmark: every scenario map, strategy seed against fast, through ``gridnav run``.

    python bench/mission.py

Each row is one ``gridnav run MAP --no-draw --strategy S`` as a user runs
it: a router and the mapping, robot and navigation roles as processes, the
simulator as fast as possible. Columns: simulated time; wall time by the
report (from the start of the roles to the outcome: the router's and roles'
process start included, ``gridnav run``'s own start and its final clean-up
not); wall time of the whole command as a user waits for it; the real-time
factor over the whole command; moves against the optimal path on the known
map; and the largest peak RSS of the roles. Below the table:
fast / seed simulated time and the average moves ratio over the unknown
maps, each distinct mission counted once (``unknown.yaml`` is the seed's
``mappa.yaml`` in the English schema: its rows are shown, not counted
again), and the same over 10 random 10 x 14 fields run in-process
(simulator, primitives and navigator in one loop), the targets' other half.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.cells import Heading  # noqa: E402
from common.mapfile import MapSpec, load_map, parse_map  # noqa: E402
from common.procs import gridnav_command  # noqa: E402
from common.simworld import SimParams  # noqa: E402
from services.robot.sim_backend import SimBackend  # noqa: E402
from common.wavefront import distance_field  # noqa: E402
from services.navigation.navigator import Strategy  # noqa: E402
from services.robot.primitives import Motion  # noqa: E402
from tests.support.grids import random_grid  # noqa: E402
from tests.support.inprocess import local_navigator  # noqa: E402

MAPS = ["config/mappa.yaml", "config/maps/free.yaml", "config/maps/known.yaml",
        "config/maps/unknown.yaml", "config/maps/maze.yaml", "config/maps/maze_known.yaml",
        "config/maps/field.yaml", "config/maps/corridor.yaml", "config/maps/moving.yaml"]


def mission_of(spec: MapSpec) -> tuple:
    """What the robot meets: two files that give the same tuple are the same mission."""
    return (spec.rows, spec.cols, spec.start, spec.goal, tuple(sorted(spec.cones())),
            spec.unknown_map, spec.events, spec.cell_size_m, spec.forget_after_moves, spec.seed)


def optimal(spec: MapSpec) -> int | None:
    d = int(distance_field(spec.blocked_mask(), spec.goal)[spec.start[1], spec.start[0]])
    return d if d < spec.rows * spec.cols else None


def run(map_path: str, strategy: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        t0 = time.perf_counter()
        subprocess.run(gridnav_command("run", map_path, "--no-draw", "--strategy", strategy,
                                       "--report", str(report), "--out", tmp),
                       cwd=ROOT, capture_output=True, check=False, timeout=600)
        command_s = time.perf_counter() - t0
        return json.loads(report.read_text()) | {"command_s": command_s}


def demo(times: int = 3) -> tuple[float, float, float]:
    """``make demo``'s mission (the seed's map, the viewer on): simulated s, report wall s, command s."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(times):
            report = Path(tmp) / f"report{i}.json"
            t0 = time.perf_counter()
            subprocess.run(gridnav_command("run", "config/mappa.yaml", "--report", str(report),
                                           "--out", str(Path(tmp) / str(i))),
                           cwd=ROOT, capture_output=True, check=True, timeout=600)
            body = json.loads(report.read_text())
            runs.append((body["sim_time_s"], body["wall_time_s"], time.perf_counter() - t0))
    return tuple(statistics.median(r[k] for r in runs) for k in range(3))  # type: ignore[return-value]


def random_fields(n: int) -> list[MapSpec]:
    out, seed = [], 100
    while len(out) < n:
        seed += 1
        b = random_grid(10, 14, 0.22, seed)
        b[0, 0] = b[9, 13] = False
        if distance_field(b, (13, 9))[0, 0] < b.size:
            pic = "\n".join("  " + "".join("#" if c else "." for c in row) for row in b[::-1])
            out.append(parse_map("size: {rows: 10, cols: 14}\nstart: [0, 0]\ngoal: [13, 9]\n"
                                 f"unknown_map: true\ngrid: |\n{pic}\n", f"field-{seed}"))
    return out


def in_process(spec: MapSpec, strategy: str) -> tuple[float, int, int]:
    sim = SimBackend(spec, SimParams(), seed=1)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    result = local_navigator(motion, spec, Strategy(strategy), unknown=True).run()
    return result.sim_time_s, result.moves, len(sim.faults())


def main() -> int:
    header = (f"{'map':<22} {'strategy':<8} {'outcome':<11} {'sim s':>7} {'wall s':>7} "
              f"{'cmd s':>6} {'x real':>7} {'moves':>5} {'optimal':>7} {'ratio':>6} {'rss MB':>7}")
    print(header)
    print("-" * len(header))
    sim_ratio, move_ratio = [], []
    counted: dict[tuple, str] = {}
    for map_path in MAPS:
        spec = load_map(ROOT / map_path)
        best = optimal(spec)
        twin = counted.setdefault(mission_of(spec), Path(map_path).stem)
        rows = {}
        for strategy in ("seed", "fast"):
            r = run(map_path, strategy)
            rows[strategy] = r
            ratio = r["moves"] / best if best else None
            rss = max(v for v in r["peak_rss_mb"].values() if v is not None)
            rtf = r["sim_time_s"] / r["command_s"]
            print(f"{Path(map_path).stem:<22} {strategy:<8} {r['reason']:<11} "
                  f"{r['sim_time_s']:>7.1f} {r['wall_time_s']:>7.2f} {r['command_s']:>6.2f} "
                  f"{rtf:>6.0f}x "
                  f"{r['moves']:>5} {best if best is not None else '-':>7} "
                  f"{format(ratio, '.2f') if ratio else '-':>6} {rss:>7.0f}", flush=True)
        if twin != Path(map_path).stem:
            print(f"{'':<22} (the same mission as {twin}: not counted again below)")
        elif spec.unknown_map and rows["seed"]["sim_time_s"] > 0:
            sim_ratio.append(rows["fast"]["sim_time_s"] / rows["seed"]["sim_time_s"])
            if best:
                move_ratio.append(rows["fast"]["moves"] / best)
    print()
    print(f"{len(sim_ratio)} distinct unknown-map missions, fast / seed simulated time: mean "
          f"{statistics.mean(sim_ratio):.2f}, max {max(sim_ratio):.2f} (target <= 0.5)")
    print(f"{len(move_ratio)} of them with a known optimum, fast moves / optimal: mean "
          f"{statistics.mean(move_ratio):.2f}, max {max(move_ratio):.2f} (target: mean <= 1.3)")
    sim_s, report_s, command_s = demo()
    print(f"the demo (gridnav run config/mappa.yaml, the viewer on), median of 3: {sim_s:.1f} s "
          f"simulated, {report_s:.2f} s wall by the report, {command_s:.2f} s for the whole "
          f"command ({sim_s / command_s:.0f}x real time)")
    fields = random_fields(10)
    times, moves, faults = {"seed": [], "fast": []}, [], 0
    for spec in fields:
        best = optimal(spec)
        for strategy in ("seed", "fast"):
            t, m, f = in_process(spec, strategy)
            times[strategy].append(t)
            faults += f
            if strategy == "fast":
                moves.append(m / best)
    per_field = [f / s for f, s in zip(times["fast"], times["seed"])]
    print(f"10 random 10 x 14 fields (22% cones), in-process: fast / seed simulated time mean "
          f"{statistics.mean(per_field):.2f}, max {max(per_field):.2f}; fast moves / optimal "
          f"mean {statistics.mean(moves):.2f}, max {max(moves):.2f}; faults {faults}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
