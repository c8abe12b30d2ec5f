"""Fleets: the shipped scenarios through gridnav run, and the coordinator alone on a random grid.

    python bench/fleet.py [--instances 5] [--agents 50 100 200 400] [--limit-s 10]
                          [--skip-scenarios]

The shipped fleet scenarios (``config/maps/fleet_*.yaml``), each through
``gridnav run`` as a user runs it (the sim backend: one arena, as fast as
possible), and each of its robots alone (a fleet file of that one robot):
every robot reached, robot-robot contacts and cone collisions (the world's
truth), sum of moves over its lower bound (each robot's own shortest path),
the makespan (on the arena's clock) beside the slowest robot's time alone,
and the run's wall time. Then two of them on virtual bricks
(``--backend virtual-nxt``, USB-like links, real time): the same columns,
the makespan beside the sim backend's. Then 16 robots on a 12 x 12 field
through one router: the mission, and each kind of role's peak RSS (the
robot role is one process for the 16).

Then the coordinator alone.
The MAPF benchmark's ``random-32-32-20`` kind: a 32 x 32 grid with 20 % of
its cells blocked at random (here drawn per instance from its seed; the
agents live on the largest connected part), and agents on random distinct
starts and distinct goals. Per instance, :meth:`GridMapf.plan` (LaCAM over
PIBT steps, no rotations) from a fresh process state; printed: solved within
the limit, the median time to a conflict-free plan, sum of costs over its
lower bound (each agent's own shortest path), makespan over its lower bound
(the longest of those paths), and configurations generated. Every plan is
checked for conflicts before it counts.

Published anchor (LaCAM*, C++, its README): 400 agents on random-32-32-20 in
31 ms, sum of costs 3.41x and makespan 1.94x the lower bound. Goal here: 400
agents in at most 1 s, sum of costs at most 3.4x.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.mapfile import load_map  # noqa: E402
from common.procs import gridnav_command  # noqa: E402
from common.wavefront import distance_field, distance_fields  # noqa: E402
from services.fleet.mapf import JIT_MIN_AGENTS, GridMapf, NoPlan, conflicts  # noqa: E402


def instance(seed: int, agents: int, side: int = 32, density: float = 0.2):
    rng = np.random.default_rng(seed)
    blocked = rng.random((side, side)) < density
    free = [(x, y) for y in range(side) for x in range(side) if not blocked[y, x]]
    # The largest connected part: from each free cell not yet reached, its component.
    best: list = []
    left = set(free)
    while left:
        seed_cell = next(iter(left))
        reach = distance_field(blocked, seed_cell)
        part = [c for c in left if reach[c[1], c[0]] < side * side]
        left -= set(part)
        best = max(best, part, key=len)
    best.sort()
    starts = [best[i] for i in rng.permutation(len(best))[:agents]]
    goals = [best[i] for i in rng.permutation(len(best))[:agents]]
    return blocked, starts, goals


def _run(map_path: Path, out: Path, *flags: str) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.json"
    subprocess.run(gridnav_command("run", str(map_path), "--report", str(report),
                                   "--out", str(out / "run"), *flags), cwd=ROOT,
                   capture_output=True, text=True, timeout=900)
    return json.loads(report.read_text()) if report.exists() else {}


def _alone(map_path: Path, robot) -> str:
    """The same file (cones, events, unknown or not) with only ``robot`` in it."""
    doc = yaml.safe_load(map_path.read_text())
    doc["robots"] = [{"name": robot.name, "start": list(robot.start), "goal": list(robot.goal),
                      "heading": robot.heading.value}]
    return yaml.safe_dump(doc)


HEAD = (f"{'scenario':<22} {'robots':>6} {'reached':>7} {'contacts':>8} {'cones':>5} "
        f"{'moves':>5} {'lb':>4} {'ratio':>5} {'makespan s':>10}")


def _row(name: str, fleet: dict) -> str:
    robots = fleet["robots"].values()
    return (f"{name:<22} {len(robots):>6} {sum(r['reached'] for r in robots):>7} "
            f"{fleet['robot_collisions']:>8} {sum(r['collisions'] for r in robots):>5} "
            f"{fleet['sum_of_moves']:>5} {fleet['lower_bound_moves']:>4} "
            f"{fleet['sum_of_moves'] / fleet['lower_bound_moves']:>5.2f} "
            f"{fleet['makespan_s']:>10.1f}")


def scenarios() -> dict[str, dict]:
    print(f"{HEAD} {'slowest alone s':>15} {'wall s':>6}")
    ratios = []
    runs: dict[str, dict] = {}
    for map_path in sorted((ROOT / "config" / "maps").glob("fleet_*.yaml")):
        spec = load_map(map_path)
        with tempfile.TemporaryDirectory() as tmp:
            fleet = _run(map_path, Path(tmp))
            alone = []
            for robot in spec.fleet:
                solo = Path(tmp) / f"{robot.name}.yaml"
                solo.write_text(_alone(map_path, robot))
                alone.append(_run(solo, Path(tmp) / robot.name).get("sim_time_s", math.nan))
        if not fleet:
            print(f"{map_path.stem:<22} failed")
            continue
        runs[map_path.stem] = fleet
        ratios.append(fleet["sum_of_moves"] / fleet["lower_bound_moves"])
        print(f"{_row(map_path.stem, fleet)} {max(alone):>15.1f} {fleet['wall_time_s']:>6.1f}",
              flush=True)
    if ratios:
        print(f"sum of moves over the lower bound, mean over {len(ratios)} scenarios: "
              f"{statistics.mean(ratios):.2f} (target 1.3)")
    print()
    return runs


def bricks(sim: dict[str, dict]) -> None:
    """Fleets of virtual bricks in one arena, each robot's bridge over a USB-like link."""
    print(f"{HEAD} {'vs sim':>6}   (--backend virtual-nxt --link usb, real time)")
    for name in ("fleet_corridor", "fleet_cross"):
        with tempfile.TemporaryDirectory() as tmp:
            fleet = _run(ROOT / "config" / "maps" / f"{name}.yaml", Path(tmp), "--backend",
                         "virtual-nxt", "--link", "usb")
        if not fleet:
            print(f"{name:<22} failed")
            continue
        ratio = fleet["makespan_s"] / sim[name]["makespan_s"] if name in sim else math.nan
        print(f"{_row(name, fleet)} {ratio:>5.2f}x", flush=True)
    print()


def sixteen(out: Path) -> None:
    """16 robots on a 12 x 12 field (10 % cones) through one router: the mission, and the
    largest peak RSS of each kind of role."""
    rng = np.random.default_rng(16)
    blocked = rng.random((12, 12)) < 0.10
    cells = [(x, y) for y in range(12) for x in range(12) if not blocked[y, x]]
    reach = distance_field(blocked, cells[0])
    cells = [c for c in cells if reach[c[1], c[0]] < 144]
    starts = [cells[i] for i in rng.permutation(len(cells))[:16]]
    goals = [cells[i] for i in rng.permutation(len(cells))[:16]]
    rows = ["".join("#" if blocked[y, x] else "." for x in range(12)) for y in range(11, -1, -1)]
    text = "size: {rows: 12, cols: 12}\ngrid: |\n" + "".join(f"  {r}\n" for r in rows) + \
        "robots:\n" + "".join(f"  - {{name: r{k}, start: {list(s)}, goal: {list(g)}}}\n"
                               for k, (s, g) in enumerate(zip(starts, goals)))
    path = out / "sixteen.yaml"
    path.write_text(text)
    report = _run(path, out / "sixteen")
    if not report:
        print("16 robots through one router: the run failed")
        return
    robots = report["robots"].values()
    kinds: dict[str, float] = {}
    for role, mb in report["peak_rss_mb"].items():
        kind = role.split("-")[0]
        if mb is not None:
            kinds[kind] = max(kinds.get(kind, 0.0), mb)
    print(f"16 robots through one router on a 12 x 12 field: {sum(r['reached'] for r in robots)}"
          f"/16 reached, contacts {report['robot_collisions']}, moves {report['sum_of_moves']} "
          f"(lower bound {report['lower_bound_moves']}), makespan {report['makespan_s']} s, "
          f"{report['wall_time_s']:.0f} s wall; largest peak RSS per role: "
          + ", ".join(f"{k} {v:.0f} MB" for k, v in sorted(kinds.items())) + " (target 100)")
    print()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=5)
    parser.add_argument("--agents", type=int, nargs="+", default=[50, 100, 200, 400])
    parser.add_argument("--limit-s", type=float, default=10.0)
    parser.add_argument("--skip-scenarios", action="store_true",
                        help="only the coordinator alone")
    args = parser.parse_args()
    if not args.skip_scenarios:
        bricks(scenarios())
        with tempfile.TemporaryDirectory() as tmp:
            sixteen(Path(tmp))
    t0 = time.perf_counter()
    blocked, starts, goals = instance(0, JIT_MIN_AGENTS)
    GridMapf(blocked).plan(starts, goals)  # compiles the step kernel, once a process
    print(f"(PIBT's step compiled for {JIT_MIN_AGENTS} agents and more: "
          f"{time.perf_counter() - t0:.1f} s, before the timings)")
    print(f"{'agents':>6} {'solved':>7} {'median ms':>10} {'max ms':>8} {'soc/lb':>7} "
          f"{'mks/lb':>7} {'configs':>8}")
    for n in args.agents:
        times, soc, mks, nodes, slow = [], [], [], [], []
        for k in range(args.instances):
            blocked, starts, goals = instance(1000 * n + k, n)
            mapf = GridMapf(blocked, seed=k)
            try:
                plan = mapf.plan(starts, goals, time_limit_s=args.limit_s)
            except NoPlan:
                continue
            bad = conflicts(plan.paths)
            if bad:
                print(f"  instance {k}: not a plan robots can drive: {bad[0]}")
                continue
            fields = distance_fields(blocked, goals)
            own = [int(fields[i, s[1], s[0]]) for i, s in enumerate(starts)]
            times.append(1000 * plan.time_s)
            slow.append((1000 * plan.time_s, k))
            soc.append(plan.sum_of_costs() / sum(own))
            mks.append(plan.makespan / max(own))
            nodes.append(plan.nodes)
        solved = f"{len(times)}/{args.instances}"
        if times:
            print(f"{n:>6} {solved:>7} {statistics.median(times):>10.0f} {max(times):>8.0f} "
                  f"{statistics.mean(soc):>7.2f} {statistics.mean(mks):>7.2f} "
                  f"{statistics.median(nodes):>8.0f}", flush=True)
            print("        slowest: " + ", ".join(f"{k} {t:.0f} ms" for t, k in
                                                sorted(slow, reverse=True)[:3]))
        else:
            print(f"{n:>6} {solved:>7} {'-':>10} {'-':>8} {'-':>7} {'-':>7} {'-':>8}", flush=True)
    print(f"(unsolved: no plan within {args.limit_s:g} s; goal: 400 agents within 1 s, "
          f"sum of costs at most 3.4x the lower bound)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
