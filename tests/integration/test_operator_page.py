"""The operator's page in headless Chromium, driven with real input events (Playwright):
a click sends the robot to a cell, a shift-click puts a cone on its way and it replans, a
key drives it, the stop button halts it; and the server's own checks refuse what is bad."""

from __future__ import annotations

import json
import math
import shutil
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, Iterator

import pytest

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.procs import free_port, gridnav_command, spawn, stop, wait_for
from tests.support.watch import Watch

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs chromium (make test installs it)")


def _post(url: str, body: Any) -> tuple[int, dict[str, Any]]:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


@pytest.fixture
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


def test_the_operator_page_drives_a_mission_with_real_input(router: str, ns: str, tmp_path: Path,
                                                            browser: Any) -> None:
    keys = Keys(ns)
    bus = open_bus(SessionOptions(connect=(router,)))
    watch = Watch(bus, keys)
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    run = spawn(gridnav_command("run", "config/maps/known.yaml", "--stay", "--speed", "3",
                                "--serve", str(port), "--control", "--connect", router,
                                "--ns", ns, "--out", str(tmp_path / "out")), tmp_path / "run.log")
    try:
        wait_for(lambda: watch.idle_at((8, 2)), 90, what="the map's goal reached, then idle")
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(url + "/")
        page.wait_for_selector("#controls", state="visible", timeout=30_000)
        img = page.locator("#map")
        wait_for(lambda: img.evaluate("e => e.naturalWidth") > 0, 20, what="the first frame")

        def click(cell: tuple[int, int], shift: bool = False) -> str:
            box = img.bounding_box()
            k = box["width"] / img.evaluate("e => e.naturalWidth")
            px = 60 * k  # 5 x 10 cells of 60 px (services.viewer.render.cell_px)
            x, y = box["x"] + (cell[0] + 0.5) * px, box["y"] + (5 - 1 - cell[1] + 0.5) * px
            if shift:
                page.keyboard.down("Shift")
            page.mouse.click(x, y)
            if shift:
                page.keyboard.up("Shift")
            page.wait_for_function("document.getElementById('reply').textContent !== ''")
            text = page.locator("#reply").text_content()
            page.evaluate("document.getElementById('reply').textContent = ''")
            return text

        # 1. A click on a cell: the robot goes there (the world agreeing).
        assert click((6, 1)) == "accepted"
        wait_for(lambda: watch.idle_at((6, 1)), 60, what="the robot at the clicked cell")
        wait_for(lambda: watch.true_cell() == (6, 1), 10, what="the truth at (6, 1)")
        assert click((7, 2)).startswith("refused: on_cone")  # and the server says why not
        # 2. A cone put on its way (shift-click) while it drives: it replans round it.
        n = len(watch.st)
        assert click((0, 1)) == "accepted"
        wait_for(lambda: any(s.state == "moving" for s in watch.st[n:]), 20, what="it drives")
        # Five cells on: at --speed 3 a loaded machine's click landed when the robot was one
        # cell from the third, already on its way into it (it touched the cone).
        ahead = tuple(watch.st[-1].path[5])
        replans = watch.st[-1].replans
        assert click(ahead, shift=True) == "accepted"
        wait_for(lambda: watch.idle_at((0, 1)), 90, what="the robot round the cone, at (0, 1)")
        final = watch.st[-1]
        assert final.replans > replans
        cells = [tuple(s.cell) for s in watch.st[n:]]
        assert ahead not in cells, f"it drove through the cone at {ahead}"
        assert watch.truth is not None and ahead in {tuple(c) for c in watch.truth.cones}
        assert not [f for f in watch.truth.faults if "cone" in f]
        # 3. A key held down drives it (teleop over the mission), then it re-localises.
        yaw0 = watch.truth.yaw_rad
        page.locator("body").focus()
        # Held until the robot has turned (a loaded host's 1.5 s hold once turned it too
        # little: the page's repeats came late), then let go.
        page.keyboard.down("ArrowLeft")
        try:
            wait_for(lambda: watch.truth is not None and
                     abs(math.remainder(watch.truth.yaw_rad - yaw0, 2 * math.pi)) > 0.5, 20,
                     what="the robot to turn on the key")
        finally:
            page.keyboard.up("ArrowLeft")
        # 4. The stop button halts it short of its goal.
        n = len(watch.st)
        assert click((9, 4)) == "accepted"
        wait_for(lambda: any(s.state == "moving" for s in watch.st[n:]), 30, what="it drives")
        page.click("#stop")
        wait_for(lambda: page.locator("#reply").text_content() == "accepted", 10,
                 what="the stop accepted")
        wait_for(lambda: any(s.state == "cancelled" for s in watch.st[n:]), 20,
                 what="the mission halted")
        wait_for(lambda: watch.st[-1].state == "idle", 20, what="idle after the stop")
        assert tuple(watch.st[-1].cell) != (9, 4)
        page.screenshot(path=str(tmp_path / "operator-page.png"))
        # 5. The server checks every request itself, whatever a page sends.
        for body, reason in (({"robot": "zed", "x": 1, "y": 1}, "no_robot"),
                             ({"robot": "", "x": 10, "y": 0}, "outside"),
                             ({"robot": "", "x": "1", "y": 0}, "bad_request")):
            assert _post(url + "/api/goal", body)[1]["reason"] == reason
        assert _post(url + "/api/teleop", {"robot": "", "v": 3.0})[1]["reason"] == "beyond_limits"
        assert _post(url + "/api/nuke", {})[1]["reason"] == "bad_request"
        flood = [_post(url + "/api/goal", {"robot": "", "x": 99, "y": 0})[1]["reason"]
                 for _ in range(30)]
        assert "too_often" in flood
        assert run.poll() is None
    finally:
        bus.close()
        stop(run)


def test_without_control_the_page_is_read_only(ns: str, tmp_path: Path) -> None:
    port = free_port()
    run = spawn(gridnav_command("run", "config/maps/short.yaml", "--stay", "--serve", str(port),
                                "--ns", ns, "--out", str(tmp_path / "out")), tmp_path / "run.log")
    url = f"http://127.0.0.1:{port}"
    try:
        def layout() -> dict[str, Any] | None:
            try:
                with urllib.request.urlopen(url + "/layout", timeout=2) as r:
                    return json.loads(r.read())
            except OSError:
                return None
        wait_for(lambda: layout() is not None, 60, 0.2, what="the page")
        assert layout()["control"] is False
        code, answer = _post(url + "/api/goal", {"robot": "", "x": 0, "y": 0})
        assert code == 403 and answer["reason"] == "read_only"
    finally:
        stop(run)


def test_the_stop_button_holds_a_fleet_and_go_lets_it_on(router: str, ns: str, tmp_path: Path,
                                                         browser: Any) -> None:
    # fleet_open: ada (0,0)->(5,3), bob (5,0)->(0,3), cy (0,3)->(5,0); a cone at (2, 2).
    keys = Keys(ns)
    bus = open_bus(SessionOptions(connect=(router,)))
    watch = {n: Watch(bus, keys.of(n)) for n in ("ada", "bob", "cy")}
    port = free_port()
    run = spawn(gridnav_command("run", "config/maps/fleet_open.yaml", "--stay", "--speed", "2",
                                "--serve", str(port), "--control", "--connect", router,
                                "--ns", ns, "--out", str(tmp_path / "out")), tmp_path / "run.log")
    try:
        for name, goal in (("ada", (5, 3)), ("bob", (0, 3)), ("cy", (5, 0))):
            wait_for(lambda w=watch[name], g=goal: w.idle_at(g), 120, what=f"{name} at {goal}")
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_selector("#controls", state="visible", timeout=30_000)
        page.wait_for_selector("tr[data-robot=bob]", timeout=30_000)
        page.click("tr[data-robot=bob]")  # select bob
        img = page.locator("#map")
        box = img.bounding_box()
        k = box["width"] / img.evaluate("e => e.naturalWidth")
        px = 60 * k  # 4 x 6 cells of 60 px
        n = len(watch["bob"].st)
        page.mouse.click(box["x"] + 5.5 * px, box["y"] + (4 - 1 - 1 + 0.5) * px)  # cell (5, 1)
        wait_for(lambda: page.locator("#reply").text_content() == "accepted", 20,
                 what="bob's goal accepted")
        wait_for(lambda: watch["bob"].st[-1].moves >= watch["bob"].st[n - 1].moves + 1, 60,
                 what="bob on his way")
        page.click("#stop")
        wait_for(lambda: page.locator("#reply").text_content() == "accepted", 10,
                 what="the hold accepted")
        # Held: bob ends the cell he drives to and waits there.
        wait_for(lambda: watch["bob"].st[-1].state == "waiting", 30, what="bob waiting")
        held_at = watch["bob"].true_cell()
        moves = watch["bob"].st[-1].moves
        t0 = watch["bob"].truth.t_s
        # Four seconds of robot time: a free robot would have driven a cell or two on.
        wait_for(lambda: watch["bob"].truth.t_s > t0 + 4.0, 30, what="robot time to pass")
        assert watch["bob"].st[-1].moves == moves and watch["bob"].true_cell() == held_at
        assert held_at != (5, 1)
        page.click("#go")
        wait_for(lambda: watch["bob"].idle_at((5, 1)), 60, what="bob at (5, 1) once let go")
        wait_for(lambda: watch["bob"].true_cell() == (5, 1), 10, what="bob's truth at (5, 1)")
    finally:
        bus.close()
        stop(run)
