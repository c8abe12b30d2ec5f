"""Whole missions in one process (simulator, primitives, grid, navigator) on simulated time."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.cells import Heading
from common.grid_model import GridModel
from common.mapfile import MapSpec, load_map, parse_map
from common.messages import NavOp, NavReply, NavRequest
from common.simworld import SimParams, Simulator
from services.robot.sim_backend import SimBackend
from common.wavefront import distance_field
from services.navigation.navigator import Navigator, NavParams, NavResult, Strategy
from services.robot.primitives import Motion
from tests.support.inprocess import LocalMap, LocalRobot

REPO = Path(__file__).resolve().parents[2]
MAPS = REPO / "config" / "maps"


class RecordingRobot(LocalRobot):
    """Checks, for every advance, that each cell it drives into was seen free since the last move.

    Seen free: a scan found no cone in the next cell, or read a range that
    reaches past a cone standing in a cell further along the same ray (its
    surface would be 5 cm before the cell's middle; 255 is no echo at all).
    """

    def __init__(self, motion: Motion) -> None:
        super().__init__(motion)
        self.seen_free: set[tuple[int, int]] = set()
        self.unseen_advances: list[tuple[int, int]] = []
        self.runs: list[int] = []  # cells per advance asked for
        self.finals: list[bool] = []  # per advance: sent as the goal's last move
        self.rotations = 0
        self.looks_aside = 0  # advances that stopped where they looked aside

    def command(self, request: NavRequest) -> NavReply:
        if request.op is NavOp.ADVANCE:
            m = self.motion
            cells = [m.heading.step(m.cell)]
            while request.to is not None and cells[-1] != request.to and len(cells) < 50:
                cells.append(m.heading.step(cells[-1]))
            self.runs.append(len(cells))
            self.finals.append(request.final)
            self.unseen_advances.extend(c for c in cells if c not in self.seen_free)
        reply = super().command(request)
        if request.op is NavOp.SCAN and reply.blocked is not None and reply.range_cm is not None:
            for d, blocked in reply.blocked.items():
                self._saw(d, blocked, reply.range_cm[d])
        if request.op is NavOp.ADVANCE:
            self.seen_free.clear()
            if request.look_at and reply.blocked and reply.range_cm and \
                    tuple(reply.cell) in request.look_at:
                # It stopped where it looked aside: that look is what it saw there.
                d = request.directions[request.look_at.index(tuple(reply.cell))]
                self.looks_aside += 1
                self._saw(d, reply.blocked[d], reply.range_cm[d])
        if request.op is NavOp.ROTATE and reply.heading is not None:
            self.rotations += 1
        return reply

    def _saw(self, d: Heading, blocked: bool, range_cm: int) -> None:
        cell_cm = 100 * self.motion.cell_m
        cell = d.step(self.motion.cell)
        if not blocked:
            self.seen_free.add(cell)
        k = 2
        while not blocked and range_cm >= k * cell_cm and k <= 4:
            cell = d.step(cell)
            self.seen_free.add(cell)
            k += 1


def mission(spec: MapSpec, strategy: str, seed: int = 1, max_sim_time_s: float = 3600.0
            ) -> tuple[NavResult, Simulator, RecordingRobot]:
    sim = SimBackend(spec, SimParams(), seed=seed)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    robot = RecordingRobot(motion)
    nav = Navigator(robot, LocalMap(GridModel.from_spec(spec)), spec.start, spec.goal, Heading.N,
                    spec.unknown_map, NavParams(strategy=Strategy(strategy),
                                                max_sim_time_s=max_sim_time_s))
    return nav.run(), sim, robot


def check_path(result: NavResult, spec: MapSpec, sim: Simulator) -> None:
    path = result.path
    assert path[0] == spec.start
    for a, b in zip(path, path[1:]):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1, f"{a} -> {b} is not a 4-step"
    for x, y in path:
        assert 0 <= x < spec.cols and 0 <= y < spec.rows
    fixed = set(spec.cones()) - {e.cell for e in spec.events}  # cones that never move
    assert not set(path) & fixed, "the path enters a cone"
    assert sim.faults() == (), sim.faults()
    assert result.moves == len(path) - 1


def optimal(spec: MapSpec) -> int:
    return int(distance_field(spec.blocked_mask(), spec.goal)[spec.start[1], spec.start[0]])


@pytest.mark.parametrize("strategy", ["seed", "fast"])
@pytest.mark.parametrize("name", ["free", "known", "maze_known"])
def test_known_maps_follow_the_shortest_path(name: str, strategy: str) -> None:
    spec = load_map(MAPS / f"{name}.yaml")
    result, sim, robot = mission(spec, strategy)
    assert result.reached and result.reason == "reached"
    check_path(result, spec, sim)
    assert result.moves == optimal(spec)
    assert result.scans == 0  # planned, then followed
    # The run into the goal, and only that one, is its last move: nothing follows it.
    assert robot.finals[-1] and not any(robot.finals[:-1]), robot.finals


@pytest.mark.parametrize("strategy", ["seed", "fast"])
@pytest.mark.parametrize("name", ["unknown", "maze", "field"])
def test_unknown_maps_scan_and_reach_the_goal(name: str, strategy: str) -> None:
    spec = load_map(MAPS / f"{name}.yaml")
    result, sim, robot = mission(spec, strategy)
    assert result.reached, result.reason
    check_path(result, spec, sim)
    assert robot.unseen_advances == []  # never into a cell not seen free since it moved
    assert result.replans >= 1 and result.moves >= optimal(spec)
    if strategy == "seed":
        assert result.scans >= result.moves and max(robot.runs) == 1  # cell by cell
    else:
        assert result.scans >= len(robot.runs) and max(robot.runs) > 1  # straight runs


def test_fast_looks_aside_on_its_way_and_turns_only_where_it_goes() -> None:
    """On the seed's map the plan turns twice into a cell with a cone: ``fast`` looks there
    with the mount as it drives in and drives on, so it turns only where the robot that
    knows the cones turns (it used to turn to look, and back: 9 turns against 5), and it
    never drives into a cell it has not seen free."""
    unknown = load_map(REPO / "config/mappa.yaml")
    known = load_map(MAPS / "known.yaml")
    result, sim, robot = mission(unknown, "fast")
    twin, _, twin_robot = mission(known, "fast")
    assert result.reached and twin.reached
    check_path(result, unknown, sim)
    assert robot.unseen_advances == []
    assert result.path == twin.path
    assert robot.rotations == twin_robot.rotations == 5
    assert robot.looks_aside >= 1


def test_seed_strategy_scans_four_ways_and_fast_is_quicker() -> None:
    spec = load_map(REPO / "config/mappa.yaml")
    seed, _, _ = mission(spec, "seed")
    fast, _, _ = mission(spec, "fast")
    assert seed.reached and fast.reached
    assert seed.scans == seed.moves  # one four-way scan per cell it stood in before the goal
    assert fast.sim_time_s < 0.5 * seed.sim_time_s


def test_unreachable_goal_ends_without_moving() -> None:
    spec = load_map(MAPS / "unreachable.yaml")
    result, sim, _ = mission(spec, "fast")
    assert not result.reached and result.reason == "unreachable"
    assert result.moves == 0 and result.path == [spec.start]
    assert sim.wheel_tachos_deg() == (0, 0)


def test_start_equal_to_goal() -> None:
    result, _, _ = mission(load_map(MAPS / "start_is_goal.yaml"), "fast")
    assert result.reached and result.moves == 0 and result.scans == 0


@pytest.mark.parametrize("strategy", ["seed", "fast"])
def test_shut_in_a_pocket_that_opens_later(strategy: str) -> None:
    spec = load_map(MAPS / "moving.yaml")  # the pocket opens at t = 120 s
    result, sim, robot = mission(spec, strategy)
    assert result.reached
    check_path(result, spec, sim)
    assert result.sim_time_s > 120.0
    pocket = {(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)}
    assert sum(1 for c in result.path if c in pocket) > 2  # it kept moving while shut in
    assert robot.unseen_advances == []


def test_shut_in_for_good_times_out() -> None:
    spec = parse_map("size: {rows: 3, cols: 6}\nstart: [0, 0]\ngoal: [5, 2]\nunknown_map: true\n"
                     "forget_after_moves: 4\nobstacles: [[2, 0], [2, 1], [2, 2]]\n")
    result, sim, _ = mission(spec, "fast", max_sim_time_s=300.0)
    assert not result.reached and result.reason == "timeout"
    assert 300.0 <= result.sim_time_s < 400.0
    assert sim.faults() == () and all(c[0] < 2 for c in result.path)


@pytest.mark.parametrize("strategy", ["seed", "fast"])
def test_a_cone_put_on_the_corridor_ahead(strategy: str) -> None:
    spec = load_map(MAPS / "corridor.yaml")  # (5, 1) gets a cone at t = 7 s
    result, sim, robot = mission(spec, strategy)
    assert result.reached
    check_path(result, spec, sim)
    assert (5, 1) not in result.path and result.moves > 9


def test_guarded_advance_catches_a_cone_appearing_mid_move() -> None:
    # The cone lands in the next cell while the robot is driving into it.
    spec = parse_map("size: {rows: 3, cols: 6}\nstart: [0, 1]\ngoal: [5, 1]\nunknown_map: true\n"
                     "events: [{t: 1.3, add: [1, 1]}]\n")  # mid-move (1.1-1.5 s)
    result, sim, _ = mission(spec, "fast")
    assert result.reached and sim.faults() == ()
    assert result.blocked_moves == 1  # the guard, not a scan, saw it
    assert (1, 1) not in result.path


class GoalChangingRobot(RecordingRobot):
    """After ``after`` advances, calls ``hook`` (a goal set or a cancel while it runs)."""

    def __init__(self, motion: Motion, after: int, hook: object) -> None:
        super().__init__(motion)
        self.after, self.hook, self.advances = after, hook, 0

    def command(self, request: NavRequest) -> NavReply:
        reply = super().command(request)
        if request.op is NavOp.ADVANCE:
            self.advances += 1
            if self.advances == self.after:
                self.hook()  # type: ignore[operator]
        return reply


def _navigator(spec: MapSpec, robot_for: object) -> tuple[Navigator, LocalMap, Simulator]:
    sim = SimBackend(spec, SimParams(), seed=1)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    grid = LocalMap(GridModel.from_spec(spec))
    robot = robot_for(motion)  # type: ignore[operator]
    nav = Navigator(robot, grid, spec.start, spec.goal, Heading.N, spec.unknown_map,
                    NavParams(strategy=Strategy.SEED))
    return nav, grid, sim


def test_a_goal_set_while_it_runs_is_where_the_robot_ends() -> None:
    spec = load_map(MAPS / "free.yaml")  # (0, 0) -> (9, 4), no cones
    box: dict[str, Navigator] = {}

    def new_goal() -> None:
        box["nav"].grid.model.set_goal((0, 4))
        box["nav"].set_goal((0, 4))

    nav, grid, sim = _navigator(spec, lambda m: GoalChangingRobot(m, 2, new_goal))
    box["nav"] = nav
    result = nav.run()
    assert result.reached and nav.cell == (0, 4) and result.goal == (0, 4)
    assert sim.faults() == ()


def test_cancel_stops_the_mission_where_it_is() -> None:
    spec = load_map(MAPS / "free.yaml")
    box: dict[str, Navigator] = {}
    nav, grid, sim = _navigator(spec, lambda m: GoalChangingRobot(m, 3, lambda: box["nav"].cancel()))
    box["nav"] = nav
    result = nav.run()
    assert not result.reached and result.reason == "cancelled"
    assert result.moves == 3 and nav.cell != spec.goal
    nav.set_goal((2, 0))  # a new goal after a cancel: it goes on from where it stopped
    grid.model.set_goal((2, 0))
    again = nav.run()
    assert again.reached and nav.cell == (2, 0)
