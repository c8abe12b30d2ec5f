"""The viewer as a process: map.png and the video of a real run, and the live page in Chromium."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest

from common.procs import free_port, gridnav_command, stop, wait_for
from services.viewer import render as R
from services.viewer.render import cell_center_px

REPO = Path(__file__).resolve().parents[2]


def test_run_leaves_a_map_png_with_the_path_and_a_video(ns: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = subprocess.run(gridnav_command("run", "config/mappa.yaml", "--ns", ns, "--out", str(out),
                                         "--report", str(tmp_path / "r.json")),
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert f"map: {out / 'map.png'}" in res.stdout
    report = json.loads((tmp_path / "r.json").read_text())
    img = cv2.imread(str(out / "map.png"))
    px = R.cell_px(5, 10)
    assert img is not None and img.shape[:2] == (5 * px + R.PANEL_PX, 10 * px)
    # The whole path: the travelled colour half-way between every two cells visited.
    path = [tuple(c) for c in report["path"]]
    for a, b in zip(path, path[1:]):
        (xa, ya), (xb, yb) = cell_center_px(a, 5, px), cell_center_px(b, 5, px)
        mid = img[(ya + yb) // 2, (xa + xb) // 2].astype(int)
        assert np.abs(mid - np.array(R.TRAVELLED)).max() <= 60, (a, b, mid)
    # The cones found are drawn as cones (fading as they are forgotten), not as floor.
    for x, y in report["known_obstacles"]:
        cx, cy = cell_center_px((x, y), 5, px)
        pixel = img[cy - px // 3, cx - px // 3].astype(int)
        assert np.abs(pixel - np.array(R.GREEN)).max() > 40
    cap = cv2.VideoCapture(str(out / "run.mp4"))
    frames = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames += 1
    assert frames >= report["sim_time_s"] * 2 - 2  # 2 frames a simulated second


def _get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=5) as r:
        return r.read()


def _screenshot(url: str, path: Path, profile: Path) -> np.ndarray:
    chromium = shutil.which("chromium")
    for attempt in range(2):
        try:
            res = subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu",
                                  "--disable-quic", "--no-first-run",
                                  "--disable-background-networking", "--disable-component-update",
                                  "--disable-sync", f"--user-data-dir={profile}-{attempt}",
                                  "--window-size=700,480", "--virtual-time-budget=1500",
                                  f"--screenshot={path}", url],
                                 capture_output=True, timeout=60, check=False)
            break
        except subprocess.TimeoutExpired:
            # Once in the suite's CI, on a loaded machine, a headless chromium never ended its
            # virtual time budget (killed after 60 s); a second one, with a fresh profile.
            if attempt:
                raise
    img = cv2.imread(str(path))
    assert img is not None, f"chromium wrote no screenshot: {res.returncode} {res.stderr[-2000:]}"
    return img


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium "
                    "(make test installs it)")
def test_the_live_page_changes_in_a_real_browser(ns: str, tmp_path: Path) -> None:
    port = free_port()
    # At --speed 1 the mission outlasts the two screenshots on a loaded machine (at 3 it
    # ended within ~6 s, and the page with it, while chromium was still starting).
    proc = subprocess.Popen(gridnav_command("run", "config/mappa.yaml", "--ns", ns, "--speed", "1",
                                            "--serve", str(port), "--out", str(tmp_path / "out")),
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    url = f"http://127.0.0.1:{port}/"
    try:
        def moves() -> int:
            try:
                return json.loads(_get(url + "status"))["moves"]
            except OSError:
                return -1

        wait_for(lambda: moves() >= 1, 60, 0.2, what="the live page and a first move")
        assert b"<img" in _get(url) and _get(url + "frame.jpg")[:2] == b"\xff\xd8"
        first = _screenshot(url, tmp_path / "a.png", tmp_path / "profile-a")
        seen = moves()
        wait_for(lambda: moves() >= seen + 2, 60, 0.2, what="two more moves")
        second = _screenshot(url, tmp_path / "b.png", tmp_path / "profile-b")
        greenish = np.all(np.abs(first.astype(int) - np.array(R.GREEN)) <= 30, axis=2)
        assert greenish.mean() > 0.05, "the page shows no map"
        assert first.shape == second.shape
        assert np.abs(first.astype(int) - second.astype(int)).max() > 50, "the picture did not change"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        finally:
            stop(proc)
