"""The viewer: pixels at known cells on synthetic scenes, and the role's outputs."""

from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.support.memory_bus import MemoryBus
from common.keys import Keys
from common.mapfile import load_map
from common.messages import FleetStatus, NavStatus, Odom, SimTruth
from common.procs import wait_for
from services.mapping.mapping_role import MappingRole
from services.viewer import render as R
from services.viewer.render import Scene, cell_center_px, render
from services.viewer.viewer_role import ViewerRole

REPO = Path(__file__).resolve().parents[2]


def close_to(pixel: np.ndarray, colour: tuple[int, int, int], tol: int = 12) -> bool:
    return bool(np.all(np.abs(pixel.astype(int) - np.array(colour)) <= tol))


def cell_colour(img: np.ndarray, cell: tuple[int, int], rows: int, px: int) -> np.ndarray:
    """A pixel inside ``cell`` away from its middle, where paths, markers and text go."""
    x, y = cell_center_px(cell, rows, px)
    return img[y - px // 3, x - px // 3]


@pytest.fixture
def scene() -> Scene:
    blocked = np.zeros((5, 10), dtype=bool)
    blocked[3, 5] = True  # the cone at (5, 3)
    return Scene(rows=5, cols=10, start=(0, 0), goal=(8, 2), blocked=blocked,
                 true_cones={(5, 3), (2, 1)}, odom=(1.95, 0.75, 0.0),
                 counters={(7, 4): 10}, forget_after=20,
                 planned=[(6, 2), (7, 2), (8, 2)], travelled=[(3, 2), (4, 2), (5, 2), (6, 2)])


def test_cells_are_where_the_map_says(scene: Scene) -> None:
    img = render(scene, px=40)
    at = lambda cell: cell_colour(img, cell, 5, 40)  # noqa: E731
    assert img.shape == (5 * 40 + R.PANEL_PX, 10 * 40, 3)
    assert close_to(at((8, 2)), R.GOAL)
    assert close_to(at((5, 3)), R.CONE)          # a cone the map knows
    assert close_to(at((2, 1)), R.CONE_UNSEEN)    # one the robot has not found
    assert close_to(at((1, 3)), R.GREEN)          # an empty cell
    assert close_to(at((0, 0)), R.START)
    # North is up: (0, 4) is the top-left cell, (0, 0) the bottom-left.
    assert cell_center_px((0, 4), 5, 40) == (20, 20)
    assert close_to(img[5 * 40 - 20, 20], R.START)
    # Grid lines between cells.
    assert close_to(img[100, 40], R.LINE)
    # A cell being forgotten is between cone and floor.
    aging = at((7, 4))
    assert not close_to(aging, R.CONE) and not close_to(aging, R.GREEN)


def test_robot_and_paths(scene: Scene) -> None:
    img = render(scene, px=40)
    # The robot at (1.95, 0.75) m: the middle of cell (6, 2).
    x, y = cell_center_px((6, 2), 5, 40)
    assert close_to(img[y, x - 6], R.ROBOT)
    # The travelled path crosses (4, 2); the planned one runs through (7, 2).
    x4, y4 = cell_center_px((4, 2), 5, 40)
    assert close_to(img[y4, x4], R.TRAVELLED, 40)
    x7, y7 = cell_center_px((7, 2), 5, 40)
    assert close_to(img[y7, x7], R.PLANNED, 40)
    # Without a robot, nothing robot-coloured.
    scene.odom = None
    bare = render(scene, px=40)
    assert not close_to(bare[y, x - 6], R.ROBOT)


def test_large_grids_render_small_cells() -> None:
    img = render(Scene(rows=200, cols=200, goal=(199, 199)))
    assert img.shape[0] == 200 * R.cell_px(200, 200) + R.PANEL_PX and img.shape[1] <= R.MAX_IMAGE_PX


def _mapping_and_viewer(net: MemoryBus, keys: Keys, map_path: str, **viewer_args):
    """A mapping role and a viewer on ``net``, each on its thread: the viewer, its stop, its
    thread, and the mapping role's stop."""
    mapping = MappingRole(net.attach(), keys, load_map(REPO / map_path))
    map_stop = threading.Event()
    threading.Thread(target=mapping.run, args=(map_stop,), daemon=True).start()
    viewer = ViewerRole(net.attach(), keys, max_fps=1000, **viewer_args)
    stop = threading.Event()
    thread = threading.Thread(target=viewer.run, args=(stop,), daemon=True)
    thread.start()
    return viewer, stop, thread, map_stop


def _stop_and_read(viewer: ViewerRole, stop: threading.Event, thread: threading.Thread,
                   map_stop: threading.Event, out: Path) -> np.ndarray:
    """Stop the viewer (it writes its last frame) and the mapping role; that frame."""
    stop.set()
    thread.join(10)
    viewer.close()
    map_stop.set()
    return cv2.imread(str(out / "map.png"))


def test_viewer_role_writes_map_png_and_a_video(tmp_path: Path) -> None:
    net, keys = MemoryBus(), Keys("unit")
    # It joins late: it fetches the grid with a query.
    viewer, stop, thread, map_stop = _mapping_and_viewer(
        net, keys, "config/mappa.yaml", out=tmp_path, video_rate=2.0, snapshots=True)
    pub = net.attach()
    for i, cell in enumerate([(5, 2), (6, 2), (6, 3)]):
        t = 5.0 * i
        pub.put(keys.odom, Odom(t_s=t, x_m=(cell[0] + .5) * .3, y_m=(cell[1] + .5) * .3,
                                yaw_rad=0.0, v_mps=0.0, w_radps=0.0).encode())
        pub.put(keys.sim_truth, SimTruth(t_s=t, x_m=(cell[0] + .5) * .3, y_m=(cell[1] + .5) * .3,
                                         yaw_rad=0.0, cones=((7, 2),)).encode())
        pub.put(keys.nav_status, NavStatus(state="moving", cell=cell, heading="E", t_s=t,
                                           moves=i).encode())
        wait_for(lambda: viewer.frames_rendered > i, 10, what="a frame")
    from common.messages import Observation

    pub.put(keys.map_observe, Observation(cells=((7, 2, True),)).encode())
    wait_for(lambda: viewer.grid.model is not None and
             viewer.grid.model.blocked_cells() == [(7, 2)], 10, what="the delta to reach the viewer")
    img = _stop_and_read(viewer, stop, thread, map_stop, tmp_path)
    px = R.cell_px(5, 10)
    assert close_to(cell_colour(img, (7, 2), 5, px), R.CONE)  # the cone found
    cap = cv2.VideoCapture(str(tmp_path / "run.mp4"))
    frames = 0
    while cap.read()[0]:
        frames += 1
    assert frames >= 20  # 10 s of simulated time at 2 frames a second
    assert frames == viewer.video_frames
    assert list((tmp_path / "snapshots").glob("*.png"))


def test_viewer_follows_the_sim_clock_and_is_ready_after_its_first_frame(tmp_path: Path) -> None:
    from common.keys import VIEWER_READY
    from common.messages import SimClock

    net = MemoryBus()
    keys = Keys("unit")
    viewer = ViewerRole(net.attach(), keys, out=tmp_path, video_rate=2.0, max_fps=1000)
    stop = threading.Event()
    thread = threading.Thread(target=viewer.run, args=(stop,), daemon=True)
    thread.start()
    watcher = net.attach()
    map_stop = threading.Event()
    try:
        wait_for(lambda: bool(watcher.alive(keys.alive("viewer"), 0.1)), 10,
                 what="the viewer to run")  # up, listening
        assert not watcher.alive(keys.alive(VIEWER_READY), 0.1)  # no map yet: nothing drawn
        mapping = MappingRole(net.attach(), keys, load_map(REPO / "config/mappa.yaml"))
        threading.Thread(target=mapping.run, args=(map_stop,), daemon=True).start()
        wait_for(lambda: bool(watcher.alive(keys.alive(VIEWER_READY), 0.1)), 10,
                 what="the viewer to be ready")
        assert viewer.frames_rendered >= 1
        for t in (0.0, 1.0, 2.0, 3.0, 4.0):  # only the clock moves: the video still runs
            watcher.put(keys.sim_clock, SimClock(t_s=t).encode())
        watcher.put(keys.sim_clock, b"\x01garbage")  # dropped with a warning
        wait_for(lambda: viewer.video_frames >= 9, 10, what="a frame every half second")
        assert viewer.clock.now() == 4.0
    finally:
        stop.set()
        thread.join(10)
        viewer.close()
        map_stop.set()
    assert viewer.video_frames == 9  # slots at 0, 0.5, ... 4.0 s


def test_a_fleet_each_robot_in_its_colour_with_its_held_cells(tmp_path: Path) -> None:
    """The viewer of a fleet: each robot's keys under its name, the coordinator's
    fleet/status; every robot drawn in its colour, its goal flagged, its held cells outlined."""
    net, keys = MemoryBus(), Keys("unit")
    viewer, stop, thread, map_stop = _mapping_and_viewer(
        net, keys, "config/maps/fleet_corridor.yaml", out=tmp_path, robots=("ada", "bob"))
    pub = net.attach()
    for name, cell, goal in (("ada", (1, 0), (6, 0)), ("bob", (5, 0), (0, 0))):
        own = keys.of(name)
        xy = ((cell[0] + .5) * .3, (cell[1] + .5) * .3)
        pub.put(own.odom, Odom(t_s=1.0, x_m=xy[0], y_m=xy[1], yaw_rad=0.0, v_mps=0.0,
                               w_radps=0.0).encode())
        pub.put(own.nav_status, NavStatus(state="moving", cell=cell, heading="E", t_s=1.0,
                                          goal=goal, outcome="reached").encode())
    pub.put(keys.fleet_status,
            FleetStatus(held={"ada": ((1, 0), (2, 0)), "bob": ((5, 0),)}).encode())
    wait_for(lambda: viewer.finished and viewer.held is not None and viewer.frames_rendered > 0,
             10, what="both robots and the hand-overs")
    img = _stop_and_read(viewer, stop, thread, map_stop, tmp_path)
    px = R.cell_px(2, 7)
    ada, bob = R.ROBOT_COLOURS[0], R.ROBOT_COLOURS[1]

    def corner(cell, dx, dy):  # a pixel of a cell, from its top left corner
        x, y = cell[0] * px + dx, (2 - 1 - cell[1]) * px + dy
        return img[y, x]

    below = px // 2 + px // 8  # under the middle: on the disc, off its heading stroke
    assert close_to(corner((1, 0), px // 2, below), ada)   # Ada's disc
    assert close_to(corner((5, 0), px // 2, below), bob)   # Bob's

    edge = max(1, px // 20)
    assert close_to(corner((2, 0), px // 2, edge), ada)          # the cell she drives to
    assert close_to(corner((6, 0), 2 * edge + 2, 2 * edge + 2), ada)  # her goal's flag
    assert close_to(corner((0, 0), 2 * edge + 2, 2 * edge + 2), bob)
    assert not close_to(corner((3, 0), px // 2, edge), ada)      # no one holds (3, 0)
    assert viewer.status_json()["robots"]["ada"]["held"] == [[1, 0], [2, 0]]
