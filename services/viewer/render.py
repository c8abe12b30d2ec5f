"""Drawing the map as the seed did with OpenCV: pure code, a scene in, a BGR image out.

What is drawn: the grid on a green floor with its white lines, start and
goal, the cones the map knows (solid), the cones the simulator has that the
robot has not found yet (faint), blocked cells being forgotten (lighter as
their counter runs down, with the counter when cells are big enough), the
planned path, the path travelled, the robot by odometry (filled, with its
heading) and its true pose when known (a ring), a legend and a status line.
A fleet: every robot in its own colour, with its goal (a flag in the cell's
corner), the path it travelled, the cells the coordinator has handed it
(outlined: where it is and where it drives to), its pose by odometry and its
true pose; the status line lists the robots.

Rendering is vectorised so a 200 x 200 grid keeps well over 30 frames/s:
cell colours are one small image scaled up with nearest-neighbour, the grid
lines are array slices, each path is one polyline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from common.cells import Cell

# BGR colours
GREEN = (60, 140, 40)
LINE = (235, 235, 235)
CONE = (0, 120, 255)
CONE_UNSEEN = (120, 170, 210)
START = (255, 160, 0)
GOAL = (40, 40, 230)
PLANNED = (255, 255, 0)
TRAVELLED = (0, 230, 255)
ROBOT = (200, 60, 20)
TRUTH = (255, 255, 255)
PANEL = (30, 30, 30)
TEXT = (230, 230, 230)

MAX_IMAGE_PX = 900
PANEL_PX = 64
# A fleet's robots, in turn (BGR): distinct hues, none of them the map's own colours.
ROBOT_COLOURS = ((255, 80, 200), (0, 200, 255), (255, 255, 255), (80, 80, 255),
                 (255, 200, 120), (160, 255, 120), (200, 120, 255), (40, 40, 40))


@dataclass
class RobotView:
    """One robot of a fleet, as a frame shows it."""

    name: str
    colour: tuple[int, int, int]
    goal: Cell
    travelled: list[Cell] = field(default_factory=list)
    held: tuple[Cell, ...] = ()
    odom: tuple[float, float, float] | None = None
    truth: tuple[float, float, float] | None = None
    state: str = ""
    moves: int = 0


@dataclass
class Scene:
    """Everything one frame shows. Cells are (x, y); poses are metres and radians."""

    rows: int
    cols: int
    cell_size_m: float = 0.30
    start: Cell = (0, 0)
    goal: Cell = (0, 0)
    blocked: np.ndarray | None = None          # bool [y, x]: the map's blocked cells
    counters: dict[Cell, int] = field(default_factory=dict)  # aging cells: moves left
    forget_after: int = 0
    true_cones: set[Cell] = field(default_factory=set)       # the simulator's, when known
    planned: list[Cell] = field(default_factory=list)
    travelled: list[Cell] = field(default_factory=list)
    odom: tuple[float, float, float] | None = None
    truth: tuple[float, float, float] | None = None
    moves: int = 0
    scans: int = 0
    replans: int = 0
    t_s: float = 0.0
    state: str = ""
    outcome: str | None = None
    robots: list[RobotView] = field(default_factory=list)  # a fleet's (then start/goal unused)


def cell_px(rows: int, cols: int) -> int:
    """Pixels per cell: as big as fits MAX_IMAGE_PX (at most 60), at least 1."""
    return max(1, min(60, MAX_IMAGE_PX // max(rows, cols)))


def render(scene: Scene, px: int | None = None) -> np.ndarray:
    """The frame for ``scene``, BGR uint8, north at the top, the status panel below."""
    rows, cols = scene.rows, scene.cols
    px = px or cell_px(rows, cols)
    # One colour per cell, then scaled up: no per-cell Python loop.
    cells = np.empty((rows, cols, 3), dtype=np.uint8)
    cells[:] = GREEN
    if scene.true_cones:
        tc = np.array(sorted(scene.true_cones), dtype=np.int64).reshape(-1, 2)
        cells[tc[:, 1], tc[:, 0]] = CONE_UNSEEN
    if scene.blocked is not None:
        cells[scene.blocked] = CONE
    if scene.counters and scene.forget_after > 0:
        for (x, y), left in scene.counters.items():
            fade = max(0.0, min(1.0, left / scene.forget_after))
            cells[y, x] = [int(g + (c - g) * (0.35 + 0.65 * fade)) for g, c in zip(GREEN, CONE)]
    ends = () if scene.robots else ((scene.start, START), (scene.goal, GOAL))
    for (x, y), colour in ends:
        if 0 <= x < cols and 0 <= y < rows and not (scene.blocked is not None and scene.blocked[y, x]):
            cells[y, x] = colour
    grid = cv2.resize(cells[::-1], (cols * px, rows * px), interpolation=cv2.INTER_NEAREST)
    if px >= 4:
        width = max(1, px // 15)
        for k in range(width):
            grid[k::px, :] = LINE
            grid[:, k::px] = LINE
        grid[-width:, :] = LINE
        grid[:, -width:] = LINE
    if px >= 24 and scene.counters:
        for (x, y), left in scene.counters.items():
            org = (x * px + px // 3, (rows - 1 - y) * px + 2 * px // 3)
            cv2.putText(grid, str(left), org, cv2.FONT_HERSHEY_SIMPLEX, px / 60, TEXT, 1,
                        cv2.LINE_AA)
    thickness = max(1, px // 10)
    for path, colour in ((scene.travelled, TRAVELLED), (scene.planned, PLANNED)):
        if len(path) >= 2:
            pts = np.array([[x * px + px // 2, (rows - 1 - y) * px + px // 2] for x, y in path],
                           dtype=np.int32)
            cv2.polylines(grid, [pts], False, colour, thickness, cv2.LINE_AA)
    scale = px / scene.cell_size_m
    radius = max(2, int(0.3 * px))
    if scene.truth is not None:
        cx, cy = _to_px(scene.truth, scale, rows * px)
        cv2.circle(grid, (cx, cy), radius + 2, TRUTH, max(1, px // 20), cv2.LINE_AA)
    if scene.odom is not None:
        _robot(grid, scene.odom, ROBOT, scale, rows * px, radius, px)
    for robot in scene.robots:
        _fleet_robot(grid, robot, rows, px, scale, radius)
    return np.vstack([grid, _panel(scene, grid.shape[1])])


def _robot(grid: np.ndarray, pose: tuple[float, float, float], colour: tuple[int, int, int],
           scale: float, height: int, radius: int, px: int) -> None:
    """A robot by odometry: a disc with a stroke along its heading."""
    cx, cy = _to_px(pose, scale, height)
    cv2.circle(grid, (cx, cy), radius, colour, -1, cv2.LINE_AA)
    tip = (int(cx + 1.6 * radius * math.cos(pose[2])), int(cy - 1.6 * radius * math.sin(pose[2])))
    cv2.line(grid, (cx, cy), tip, TEXT, max(1, px // 20), cv2.LINE_AA)


def _fleet_robot(grid: np.ndarray, robot: RobotView, rows: int, px: int, scale: float,
                 radius: int) -> None:
    inset, width = max(1, px // 20), max(1, px // 30)
    for x, y in robot.held:  # outlined
        x0, y0 = x * px + inset, (rows - 1 - y) * px + inset
        cv2.rectangle(grid, (x0, y0), (x0 + px - 1 - 2 * inset, y0 + px - 1 - 2 * inset),
                      robot.colour, width)
    # The goal: a flag in the cell's top left corner.
    gx, gy = robot.goal[0] * px + 2 * inset, (rows - 1 - robot.goal[1]) * px + 2 * inset
    side = max(2, px // 5)
    cv2.rectangle(grid, (gx, gy), (gx + side, gy + side), robot.colour, -1)
    if len(robot.travelled) >= 2:
        pts = np.array([[x * px + px // 2, (rows - 1 - y) * px + px // 2]
                        for x, y in robot.travelled], dtype=np.int32)
        cv2.polylines(grid, [pts], False, robot.colour, max(1, px // 15), cv2.LINE_AA)
    if robot.truth is not None:
        cx, cy = _to_px(robot.truth, scale, rows * px)
        cv2.circle(grid, (cx, cy), radius + 2, TRUTH, max(1, px // 20), cv2.LINE_AA)
    if robot.odom is not None:
        _robot(grid, robot.odom, robot.colour, scale, rows * px, radius, px)


def _to_px(pose: tuple[float, float, float], scale: float, height: int) -> tuple[int, int]:
    return int(round(pose[0] * scale)), int(round(height - pose[1] * scale))


def _panel(scene: Scene, width: int) -> np.ndarray:
    panel = np.empty((PANEL_PX, max(width, 600), 3), dtype=np.uint8)
    panel[:] = PANEL
    outcome = f"  outcome: {scene.outcome}" if scene.outcome else f"  {scene.state}"
    status = (f"t {scene.t_s:7.1f} s  moves {scene.moves}  scans {scene.scans}  "
              f"replans {scene.replans}{outcome}")
    legend: tuple[tuple[str, tuple[int, int, int]], ...] = (
        ("start", START), ("goal", GOAL), ("cone", CONE), ("not found", CONE_UNSEEN),
        ("planned", PLANNED), ("travelled", TRAVELLED), ("odometry", ROBOT), ("true pose", TRUTH))
    if scene.robots:
        status = f"t {scene.t_s:7.1f} s  " + "  ".join(
            f"{r.name} {r.state} {r.moves}" for r in scene.robots)
        legend = tuple((r.name, r.colour) for r in scene.robots) + (
            ("cone", CONE), ("not found", CONE_UNSEEN), ("true pose", TRUTH))
    cv2.putText(panel, status, (6, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT, 1, cv2.LINE_AA)
    x = 6
    for label, colour in legend:
        cv2.rectangle(panel, (x, 38), (x + 12, 50), colour, -1)
        cv2.putText(panel, label, (x + 16, 49), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT, 1,
                    cv2.LINE_AA)
        x += 22 + 7 * len(label)
    return panel[:, :width] if width >= 600 else cv2.resize(panel, (width, PANEL_PX))


def cell_center_px(cell: Cell, rows: int, px: int) -> tuple[int, int]:
    """Where the middle of ``cell`` is in a frame (column, row), for tests."""
    return cell[0] * px + px // 2, (rows - 1 - cell[1]) * px + px // 2
