"""Viewer benchmark: frames per second of the OpenCV renderer.

    python bench/viewer.py

Scenes: the seed's 5 x 10 map, a 200 x 200 random field (20% cones, 4000 of
them aging with counters) with long planned and travelled paths, and a 1000 x
1000 one; each rendered alone and with the JPEG encoding the live page needs.
Target: 200 x 200 at 30 frames/s or more.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.support.grids import random_grid  # noqa: E402
from services.viewer.render import Scene, render  # noqa: E402


def scene(rows: int, cols: int) -> Scene:
    blocked = random_grid(rows, cols, 0.2, 1)
    ys, xs = np.nonzero(blocked)
    aging = {(int(x), int(y)): int(i % 20) + 1 for i, (y, x) in enumerate(zip(ys, xs)) if i % 10 == 0}
    diag = [(i * cols // max(rows, cols), i * rows // max(rows, cols)) for i in range(max(rows, cols))]
    return Scene(rows=rows, cols=cols, start=(0, 0), goal=(cols - 1, rows - 1), blocked=blocked,
                 counters=aging, forget_after=20, true_cones={(int(x), int(y)) for y, x in zip(ys, xs)},
                 planned=diag, travelled=[(x, 0) for x in range(cols)],
                 odom=(0.3 * cols / 2, 0.15, 0.5), truth=(0.3 * cols / 2, 0.16, 0.5),
                 moves=123, scans=200, replans=50, t_s=321.0, state="moving")


def fps(s: Scene, jpeg: bool, seconds: float = 2.0) -> float:
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        frame = render(s)
        if jpeg:
            cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 80])
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> int:
    print(f"{'grid':<12} {'image':>11} {'render fps':>11} {'+ jpeg fps':>11}")
    for rows, cols in ((5, 10), (200, 200), (1000, 1000)):
        s = scene(rows, cols)
        h, w = render(s).shape[:2]
        print(f"{rows}x{cols:<8} {w:>5}x{h:<5} {fps(s, False):>11.0f} {fps(s, True):>11.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
