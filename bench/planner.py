"""Planner benchmark: full recompute, incremental update near the robot, reference BFS.

    python bench/planner.py            # the table below, then the memory figure
    python bench/planner.py --quick    # fewer repeats, no memory figure

Grids: 1000 x 1000 random fields with 20% cones, 1000 x 1000 perfect mazes,
and the five Moving AI maps in ../shared/bench-maps (when present). For each:

- full: median wall time of ``Wavefront.recompute()`` (JIT kernels);
- incr: one cell blocked then freed "near the robot": the robot stands at
  points along its shortest path and the next cell on the path gets a cone,
  which then goes away. Median, 95th percentile and max over all updates
  (blocks and frees alike), how many of the blocks fell back to a full
  recompute (the invalidated region grew past 1/64 of the grid; a free never
  does), and what such a block cost against a full recompute (median);
- ref: a plain-Python deque BFS (common.wavefront.
  reference_distance_field) timed in the same run, and ref / full.

Memory: RSS of a real ``gridnav mapping`` process holding a 1000 x 1000 map
with 20% cones, after it answered a full-state query.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.support.grids import far_free_cells, perfect_maze, random_grid, read_movingai  # noqa: E402
from common.wavefront import (Wavefront, follow, jit_kernels,  # noqa: E402
                                        reference_distance_field)

BENCH_MAPS = ROOT.parent / "shared" / "bench-maps"


def grids() -> list[tuple[str, str, np.ndarray]]:
    out = [("random-1000", "random 20%", random_grid(1000, 1000, 0.2, 1)),
           ("random-1000b", "random 20%", random_grid(1000, 1000, 0.2, 2)),
           ("maze-1000", "perfect maze", perfect_maze(1000, 1000, 1)),
           ("maze-1000b", "perfect maze", perfect_maze(1000, 1000, 2))]
    if BENCH_MAPS.is_dir():
        for path in sorted(BENCH_MAPS.glob("*.map")):
            out.append((path.stem, "Moving AI", read_movingai(path)))
    return out


def largest_component_cells(blocked: np.ndarray, seed: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """Goal and a far start in one connected region (maps have islands)."""
    goal, _ = far_free_cells(blocked, seed)
    field = reference_distance_field(blocked, goal) if blocked.size <= 4096 else \
        Wavefront(blocked, goal, backend="jit").field
    reach = np.argwhere(field < blocked.size)
    if len(reach) < blocked.size // 50:  # a small island: start again from its far side
        goal, _ = far_free_cells(blocked, seed + 1)
        field = Wavefront(blocked, goal, backend="jit").field
        reach = np.argwhere(field < blocked.size)
    far = reach[np.argmax(field[reach[:, 0], reach[:, 1]])]
    return goal, (int(far[1]), int(far[0]))


def time_it(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_grid(blocked: np.ndarray, repeat: int, updates: int) -> dict:
    goal, start = largest_component_cells(blocked, 1)
    wf = Wavefront(blocked, goal, backend="jit")
    full = time_it(wf.recompute, repeat)
    path = follow(wf.field, start)
    picks = np.linspace(0, max(0, len(path) - 3), num=min(updates, max(1, len(path) - 2))).astype(int)
    incr: list[float] = []
    fell_back: list[float] = []
    fallbacks = 0
    for i in picks:
        ahead = path[i + 1]
        before = wf.full_recomputes
        t0 = time.perf_counter()
        wf.set_blocked(ahead, True)
        t1 = time.perf_counter()
        wf.set_blocked(ahead, False)
        t2 = time.perf_counter()
        if wf.full_recomputes > before:
            fallbacks += 1
            fell_back.append(t1 - t0)
        incr += [t1 - t0, t2 - t1]
    t0 = time.perf_counter()
    ref = reference_distance_field(blocked, goal)
    ref_s = time.perf_counter() - t0
    assert (ref == wf.field).all(), "planner disagrees with the reference BFS"
    return {"full_ms": statistics.median(full) * 1e3,
            "incr_med_ms": statistics.median(incr) * 1e3,
            "incr_p95_ms": float(np.percentile(incr, 95)) * 1e3,
            "incr_max_ms": max(incr) * 1e3, "blocks": len(picks), "fallbacks": fallbacks,
            "fb_ratio": (statistics.median(fell_back) / statistics.median(full)) if fell_back else None,
            "ref_ms": ref_s * 1e3, "path": len(path) - 1}


def mapping_rss_mb() -> tuple[float, float]:
    """RSS now and at its peak of a ``gridnav mapping`` process holding 1000 x 1000, 20% cones."""
    from bench.harness import one_role
    from common.procs import memory_mb

    blocked = random_grid(1000, 1000, 0.2, 1)
    blocked[0, 0] = blocked[999, 999] = False
    tmp = Path(tempfile.mkdtemp(prefix="gridnav-bench-"))
    big = tmp / "big.yaml"
    picture = "\n".join("  " + "".join("#" if c else "." for c in row) for row in blocked[::-1])
    big.write_text("size: {rows: 1000, cols: 1000}\nstart: [0, 0]\ngoal: [999, 999]\n"
                   "grid: |\n" + picture + "\n")
    with one_role("mapping", "--map", str(big), wait_s=120) as (mapping, bus, keys):
        replies = bus.get(keys.map_grid, timeout_s=30)
        print(f"full GridState for 1000 x 1000: {len(replies[0]) / 1e6:.2f} MB on the wire")
        return memory_mb(mapping.pid) or 0.0, memory_mb(mapping.pid, "VmHWM") or 0.0


def jit_start_cost_s() -> float:
    """Wall time, in a fresh process, to import numba and load the cached kernels."""
    code = ("import time; t = time.perf_counter(); "
            "from common.wavefront import jit_kernels; jit_kernels(); "
            "print(time.perf_counter() - t)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    repeat, updates = (3, 20) if args.quick else (15, 100)
    jit_kernels()
    print("numba import + JIT kernels loaded from the on-disk cache, fresh process: "
          f"{jit_start_cost_s() * 1e3:.0f} ms")
    print()
    header = (f"{'grid':<16} {'size':>9} {'topology':<13} {'path':>6} {'full ms':>8} "
              f"{'incr med':>9} {'p95':>7} {'max':>7} {'blk fb':>7} {'fb/full':>7} {'ref ms':>8} "
              f"{'ref/full':>8}")
    print(header)
    print("-" * len(header))
    for name, topology, blocked in grids():
        r = bench_grid(blocked, repeat, updates)
        size = f"{blocked.shape[1]}x{blocked.shape[0]}"
        print(f"{name:<16} {size:>9} {topology:<13} {r['path']:>6} {r['full_ms']:>8.2f} "
              f"{r['incr_med_ms']:>9.3f} {r['incr_p95_ms']:>7.3f} {r['incr_max_ms']:>7.2f} "
              f"{r['fallbacks']:>3}/{r['blocks']:<3} "
              f"{(format(r['fb_ratio'], '.2f') + 'x') if r['fb_ratio'] else '-':>7} {r['ref_ms']:>8.0f} "
              f"{r['ref_ms'] / r['full_ms']:>7.0f}x", flush=True)
    if not args.quick:
        print()
        now, peak = mapping_rss_mb()
        print(f"gridnav mapping holding 1000 x 1000 (20% cones): RSS {now:.0f} MB "
              f"(peak {peak:.0f} MB, while numba loads its kernels)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
