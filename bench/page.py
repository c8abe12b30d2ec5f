"""The operator's page: frames a second a browser gets, on a 200 x 200 arena.

    python bench/page.py [--seconds 10]

Writes a 200 x 200 map (20 % cones, known, start and goal in opposite corners, the
cells round them clear), runs ``gridnav run MAP --serve PORT --control --speed 1`` and opens
the page in headless Chromium (Playwright); counts the frames the page shows (its own
counter of pictures loaded) over ``--seconds`` while the robot drives. Target: 10 a second.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common.procs import free_port, gridnav_command, spawn, stop, wait_for  # noqa: E402
from tests.support.grids import random_grid  # noqa: E402


def write_map(path: Path, n: int = 200) -> None:
    blocked = random_grid(n, n, 0.2, 7)
    blocked[:3, :3] = blocked[-3:, -3:] = False
    rows = "\n".join("  " + "".join("#" if blocked[y, x] else "." for x in range(n))
                     for y in reversed(range(n)))
    path.write_text(f"size: {{rows: {n}, cols: {n}}}\nstart: [0, 0]\ngoal: [{n - 1}, {n - 1}]\n"
                    f"unknown_map: false\ngrid: |\n{rows}\n")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        print("needs chromium")
        return 1
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        mapfile = Path(tmp) / "big.yaml"
        write_map(mapfile)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        run = spawn(gridnav_command("run", str(mapfile), "--serve", str(port), "--control",
                                    "--speed", "1", "--stay", "--out", str(Path(tmp) / "out")),
                    Path(tmp) / "run.log")
        try:
            def rows() -> int:
                try:
                    with urllib.request.urlopen(url + "/layout", timeout=2) as r:
                        return int(json.loads(r.read())["rows"])
                except OSError:
                    return 0
            wait_for(lambda: rows() == 200, 120, 0.5, what="the page with the 200 x 200 map")
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, headless=True,
                                            args=["--no-sandbox"])
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.goto(url + "/")
                page.wait_for_function("frames > 5", timeout=60_000)
                f0, t0 = page.evaluate("frames"), time.monotonic()
                page.wait_for_timeout(args.seconds * 1000)  # the span measured
                f1, t1 = page.evaluate("frames"), time.monotonic()
                size = page.evaluate("[document.getElementById('map').naturalWidth, "
                                     "document.getElementById('map').naturalHeight]")
                browser.close()
        finally:
            stop(run)
    fps = (f1 - f0) / (t1 - t0)
    print(f"operator page, 200 x 200 arena ({size[0]} x {size[1]} px picture): {f1 - f0} frames "
          f"in {t1 - t0:.1f} s = {fps:.1f} frames/s in the browser (target 10)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
