"""The fleet's planner (LaCAM over PIBT steps) and its execution by cell hand-overs."""

from __future__ import annotations

import random

import numpy as np
import pytest

from common.cells import Cell
from common.wavefront import distance_field, distance_fields
from services.fleet.handover import Handover
from services.fleet.mapf import GridMapf, NoPlan, Plan, conflicts


def _check(plan: Plan, starts: list[Cell], goals: list[Cell]) -> None:
    assert conflicts(plan.paths) == []
    assert [p[0] for p in plan.paths] == starts and [p[-1] for p in plan.paths] == goals


def test_the_checker_sees_each_conflict() -> None:
    """The check the other tests rely on refuses each kind of bad step (else they prove nothing)."""
    assert conflicts([[(0, 0), (1, 0)], [(1, 0), (0, 0)]]) == ["agents 0 and 1 swap at step 1"]
    assert conflicts([[(0, 0), (1, 0)], [(2, 0), (1, 0)]]) == ["two agents in one cell at step 1"]
    assert conflicts([[(0, 0), (2, 0)]]) == ["agent 0 jumps at step 0"]
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    assert conflicts([[square[i], square[(i + 1) % 4]] for i in range(4)]) == \
        ["agents rotate at step 1"]
    assert conflicts([[(0, 0), (1, 0)], [(1, 0), (2, 0)]]) == []  # following is fine


def _random_instance(seed: int, side: int, agents: int, density: float = 0.2):
    rng = np.random.default_rng(seed)
    blocked = rng.random((side, side)) < density
    free = [(x, y) for y in range(side) for x in range(side) if not blocked[y, x]]
    reach = distance_field(blocked, free[0])
    cells = [c for c in free if reach[c[1], c[0]] < side * side]
    starts = [cells[i] for i in rng.permutation(len(cells))[:agents]]
    goals = [cells[i] for i in rng.permutation(len(cells))[:agents]]
    return blocked, starts, goals


@pytest.mark.parametrize("seed", range(6))
def test_random_fleets_get_plans_robots_can_drive(seed: int) -> None:
    blocked, starts, goals = _random_instance(seed, 16, 10 + 8 * seed)
    mapf = GridMapf(blocked, seed=seed)
    plan = mapf.plan(starts, goals)
    _check(plan, starts, goals)
    assert plan.sum_of_costs() >= mapf.lower_bound(starts, goals)


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_step_plans_as_the_plain_one_does(seed: int) -> None:
    """Hundreds of agents get PIBT's step compiled by numba: the same kernels, so the same
    plan as in plain Python, and one robots can drive."""
    blocked, starts, goals = _random_instance(seed, 16, 40 + 20 * seed)
    plans = [GridMapf(blocked, seed=seed, backend=b).plan(starts, goals)
             for b in ("python", "jit")]
    assert plans[0].paths == plans[1].paths
    _check(plans[1], starts, goals)


def test_a_plan_is_the_same_for_its_seed() -> None:
    blocked, starts, goals = _random_instance(3, 16, 30)
    assert GridMapf(blocked, seed=4).plan(starts, goals).paths == \
        GridMapf(blocked, seed=4).plan(starts, goals).paths


def _grid(picture: str) -> np.ndarray:
    """A picture, north row first, '#' blocked, as blocked[y, x]."""
    rows = [line.strip() for line in picture.strip().splitlines()]
    return np.array([[c == "#" for c in row] for row in reversed(rows)])


def test_two_robots_swap_the_ends_of_a_corridor_through_its_bay() -> None:
    blocked = _grid("""
        ###.###
        .......
    """)
    starts, goals = [(0, 0), (6, 0)], [(6, 0), (0, 0)]
    plan = GridMapf(blocked).plan(starts, goals)
    _check(plan, starts, goals)
    assert any((3, 1) in p for p in plan.paths)  # one waited in the bay


def test_a_goal_on_the_other_robots_only_way() -> None:
    """Ada's goal is in the corridor Bob must cross: one of them steps into the bay."""
    blocked = _grid("""
        ##.####
        .......
    """)
    starts, goals = [(1, 0), (0, 0)], [(3, 0), (6, 0)]
    plan = GridMapf(blocked).plan(starts, goals)
    _check(plan, starts, goals)
    assert any((2, 1) in p for p in plan.paths)  # the bay: the only way for one to pass


@pytest.mark.parametrize("seed", range(6))
def test_two_robots_beside_each_others_goals_in_a_crowd_pass_at_once(seed: int) -> None:
    """Ada and Bob each stand beside the other's goal, two robots at their goals around them.
    Bob steps aside, Ada takes her goal; then Bob, on his way back, pushes her: into the cell
    she left (his goal, the one free cell) they were as they began, and traded places so
    for as long as the draws allowed (21 steps of cost on one seed, hundreds on random
    grids). Pushed, she steps out of his way instead."""
    blocked = _grid("""
        #..
        ...
        ...
    """)
    starts, goals = [(0, 1), (1, 1), (1, 0), (2, 1)], [(1, 1), (0, 1), (1, 0), (2, 1)]
    plan = GridMapf(blocked, seed=seed, backend="python").plan(starts, goals)
    _check(plan, starts, goals)
    assert plan.sum_of_costs() <= 9, plan.paths  # 6-21 as the draws fell, before


def test_no_way_past_in_a_corridor_without_a_bay() -> None:
    blocked = _grid(".......")
    with pytest.raises(NoPlan, match="no plan exists"):
        GridMapf(blocked).plan([(0, 0), (3, 0)], [(6, 0), (2, 0)])


def test_robots_never_rotate() -> None:
    """Four robots on a 2 x 2 square, each to the next corner: a single step of plain
    MAPF (a rotation), which robots cannot drive; with no cell free there is no plan."""
    square = [(0, 0), (1, 0), (1, 1), (0, 1)]
    with pytest.raises(NoPlan, match="no plan exists"):
        GridMapf(np.zeros((2, 2), dtype=bool)).plan(square, square[1:] + square[:1])
    # With two cells more to shuffle through, they get there.
    plan = GridMapf(np.zeros((2, 3), dtype=bool)).plan(square, square[1:] + square[:1])
    _check(plan, square, square[1:] + square[:1])


def test_goals_in_a_dead_end_fill_from_the_deepest() -> None:
    """Two goals one behind the other in a dead end, the agent of the outer one starting
    on the inner one: it must leave and let the other in first (once at the mouth, nothing
    passes it), so its goal field keeps it outside until the other is in."""
    blocked = _grid("""
        .......
        .......
        ###.###
        ###.###
    """)
    inner, outer = (3, 0), (3, 1)
    starts, goals = [(0, 3), inner, (6, 3), (6, 2)], [inner, outer, (0, 2), (5, 3)]
    mapf = GridMapf(blocked)
    plan = mapf.plan(starts, goals)
    _check(plan, starts, goals)
    # Outside while the inner goal's agent is not there; its own goal once it is.
    assert mapf._rows(tuple(mapf.index(c) for c in starts))[1] != 1
    assert mapf._rows(tuple(mapf.index(c) for c in goals))[1] == 1


TREE_POCKET = _grid("""
    #######
    .......
    ....#.#
    ....###
""")  # a pocket behind (4, 2): a hub (5, 2) with two stubs, (6, 2) and (5, 1)


@pytest.mark.parametrize("starts", [
    [(3, 2), (2, 2), (1, 2), (0, 2)], [(3, 2), (3, 1), (3, 0), (2, 1)],
    [(0, 0), (3, 2), (2, 2), (1, 1)], [(3, 2), (0, 0), (1, 0), (2, 0)]])
def test_goals_in_a_pocket_that_branches_fill_from_the_inside_out(starts: list[Cell]) -> None:
    """The way into a pocket, its hub and the hub's two stubs are four agents' goals: the
    stubs' agents go in first, then the hub's, and the entrance's last. Holds for dead ends
    in a line (the code before) left the entrance's agent home first, and the four went in
    and out: sums of costs 49-73 and makespans 17-24 on three of these four, 30-41 and
    11-14 now."""
    goals = [(4, 2), (5, 2), (6, 2), (5, 1)]
    mapf = GridMapf(TREE_POCKET)
    plan = mapf.plan(starts, goals, max_nodes=1000)
    _check(plan, starts, goals)
    assert plan.sum_of_costs() <= 42 and plan.makespan <= 14, (plan.sum_of_costs(), plan.makespan)
    # Outside while the hub's and the stubs' agents are not all in; its own goal once they are.
    assert mapf._rows(tuple(mapf.index(c) for c in starts))[0] != 0
    assert mapf._rows(tuple(mapf.index(c) for c in goals)) == [0, 1, 2, 3]


def test_a_robot_held_outside_a_pocket_waits_off_the_others_goals() -> None:
    """Of the cells outside the way into a pocket, the held robot heads for one that is
    nobody's goal: parked on another's goal beside the mouth, it held that robot up as
    well (a knot of three held robots round one mouth on two goals, with robots inside
    to come out: one 400-agent grid of the bench's took 7 s, or found no plan within 10 s;
    0.34 s now)."""
    blocked = _grid("""
        ###.###
        ###.###
        .......
        .......
    """)  # a dead end of two cells above its mouth, (3, 1)
    inner, outer, beside = (3, 3), (3, 2), (2, 1)
    starts, goals = [(0, 1), (6, 1), (5, 1)], [inner, outer, beside]
    mapf = GridMapf(blocked)
    mapf._goal = [mapf.index(c) for c in goals]
    holds, fields = mapf._pocket_holds(len(goals))
    assert [(agent, first) for agent, first, _, _ in holds] == [(1, (0,))]
    field = fields[holds[0][3] - len(goals)]
    assert {mapf.cell(v) for v, d in enumerate(field) if d == 0} == {(4, 1), (3, 0)}
    _check(mapf.plan(starts, goals), starts, goals)


@pytest.mark.parametrize("agents, seed", [(100, 4), (100, 6), (200, 1), (200, 2), (200, 9)])
def test_crowds_at_dead_ends_get_plans_quickly(agents: int, seed: int) -> None:
    """Random 32 x 32 grids (20 % blocked) where agents shuttled in and out of dead ends and
    corridors for ever (no plan within 3000 configurations before the dead-end holds and
    the corridor swap of LaCAM3; now a few hundred at most)."""
    blocked, starts, goals = _random_instance(seed, 32, agents)
    plan = GridMapf(blocked, seed=seed).plan(starts, goals, max_nodes=3000)
    _check(plan, starts, goals)


@pytest.mark.parametrize("seed", [1, 2, 6])
def test_four_hundred_agents_near_their_goals_get_out_of_each_others_way(seed: int) -> None:
    """Half the free cells taken: pushed on ahead of the robot pushing it, a robot went on
    into the corridor whose end was the other's goal, and the two went in and out (1,250 to
    4,400 configurations on these with the pushed robot out of the pusher's way only as a
    tie-break; 800 to 3,000 with no such rule; 110 to 240 now)."""
    blocked, starts, goals = _random_instance(seed, 32, 400)
    plan = GridMapf(blocked, seed=seed).plan(starts, goals, max_nodes=1000)
    _check(plan, starts, goals)


@pytest.mark.parametrize("k", [138, 179])
def test_a_knot_one_priority_rule_ties_the_other_unties(k: int) -> None:
    """Instances 138 and 179 of `bench/fleet.py`'s 400-agent ones (of 320) had no plan
    within 10 s (13,018 and 12,809 configurations tried): robots held outside a dead end,
    their priorities grown while they waited, stood in the way of those that had to come
    out of it. A second search, whose held robots gain no priority while they wait, joins
    the first after 2,000 PIBT steps, and finds one (1,707 and 776 configurations in all)."""
    from bench.fleet import instance

    blocked, starts, goals = instance(1000 * 400 + k, 400)
    plan = GridMapf(blocked, seed=k).plan(starts, goals, max_nodes=4000)
    _check(plan, starts, goals)


def test_an_unreachable_goal_is_no_plan() -> None:
    blocked = _grid("...#.")
    with pytest.raises(NoPlan, match="cannot be reached"):
        GridMapf(blocked).plan([(0, 0)], [(4, 0)])


def test_many_goals_at_once_match_one_at_a_time() -> None:
    blocked, _, goals = _random_instance(7, 20, 40, density=0.3)
    fields = distance_fields(blocked, goals)
    for field, goal in zip(fields, goals):
        assert (field == distance_field(blocked, goal)).all()


# --- execution by hand-overs ---------------------------------------------------------------

def _execute(paths: dict[str, list[Cell]], rng: random.Random, slow: dict[str, float],
             runs: bool = False) -> tuple[int, list[str]]:
    """Drive the plan with uneven move times (``slow``: a robot's time factor); the cells
    held checked at every event. Returns the events taken and the problems seen."""
    run = Handover(paths)
    now = 0.0
    ends: dict[str, float] = {}  # robot -> when its move ends
    problems: list[str] = []
    events = 0
    while not run.done():
        for robot in run.ready():
            before = run.at[robot]
            run.go(robot, max_cells=rng.randint(1, 4) if runs else 1)
            cells = run.moving[robot] - before
            ends[robot] = now + rng.uniform(1.0, 3.0) * cells * slow.get(robot, 1.0)
        held = [c for cells in run.held().values() for c in cells]
        if len(set(held)) < len(held):
            problems.append(f"two robots hold one cell at t={now:.1f}")
        if not ends:
            problems.append("deadlock: nobody moves and the plan is not done")
            break
        robot = min(ends, key=ends.__getitem__)
        now = ends.pop(robot)
        events += run.moving[robot] - run.at[robot]
        run.arrived(robot)
    return events, problems


@pytest.mark.parametrize("runs", [False, True], ids=["cell by cell", "straight runs"])
@pytest.mark.parametrize("seed", range(5))
def test_hand_overs_hold_whatever_the_robots_speeds(seed: int, runs: bool) -> None:
    blocked, starts, goals = _random_instance(seed, 12, 20, density=0.15)
    plan = GridMapf(blocked, seed=seed).plan(starts, goals)
    paths = {f"r{i}": p for i, p in enumerate(plan.paths)}
    rng = random.Random(seed)
    slow = {"r0": 10.0, "r3": 5.0}  # one robot ten times slower, another five
    events, problems = _execute(paths, rng, slow, runs)
    assert problems == []
    moves = sum(sum(a != b for a, b in zip(p, p[1:])) for p in plan.paths)
    assert events == moves


def test_a_robot_waits_until_the_one_before_it_is_out() -> None:
    """Bob follows Ada down a row. By the plan's clock he would start into her cell as she
    starts out of it; by hand-overs he starts once she has arrived in the next one."""
    paths = {"ada": [(1, 0), (2, 0), (3, 0)], "bob": [(0, 0), (1, 0), (2, 0)]}
    assert conflicts(list(paths.values())) == []
    run = Handover(paths)
    assert run.ready() == ["ada"]
    run.go("ada")
    assert not run.may_go("bob")  # she is on her way: (1, 0) is still hers
    assert run.held() == {"ada": ((1, 0), (2, 0)), "bob": ((0, 0),)}
    run.arrived("ada")
    assert run.ready() == ["ada", "bob"]
    run.go("ada")
    run.go("bob")
    run.arrived("bob")  # Bob is quick, Ada slow: he is in (1, 0), she still leaves (2, 0)
    assert not run.may_go("bob")
    run.arrived("ada")
    assert run.ready() == ["bob"]
    with pytest.raises(ValueError):
        run.go("ada")  # at the end of her route
    run.go("bob")
    run.arrived("bob")
    assert run.done() and run.position("bob") == (2, 0)


def test_a_straight_run_holds_its_cells_until_its_end() -> None:
    paths = {"ada": [(0, 0), (1, 0), (2, 0), (3, 0), (3, 1)],
             "bob": [(0, 1), (0, 1), (0, 0), (1, 0), (2, 0)]}
    assert conflicts(list(paths.values())) == []
    run = Handover(paths)
    assert run.go("ada", max_cells=8) == (3, 0)  # the run ends where the route turns
    assert run.held()["ada"] == ((0, 0), (1, 0), (2, 0), (3, 0))
    assert not run.may_go("bob")                 # (0, 0) is still Ada's
    run.arrived("ada")
    assert run.position("ada") == (3, 0) and run.may_go("bob")
    assert run.go("bob", max_cells=8) == (0, 0)  # it turns there


@pytest.mark.parametrize("seed", range(4))
def test_prioritised_plans_are_fit_for_robots_or_none(seed: int) -> None:
    blocked, starts, goals = _random_instance(seed, 10, 8, density=0.15)
    mapf = GridMapf(blocked, seed=seed)
    paths = mapf.prioritised(starts, goals, list(range(len(starts))))
    if paths is not None:
        assert conflicts(paths) == []
        assert [p[0] for p in paths] == starts and [p[-1] for p in paths] == goals
    try:
        best = mapf.best_plan(starts, goals)
    except NoPlan:
        assert paths is None  # LaCAM tried every configuration: there is none to find
        return
    _check(best, starts, goals)


def test_the_best_plan_of_four_crossing_robots_is_near_the_bound() -> None:
    """The seed's arena, four robots crossing it: prioritised planning finds 48 moves
    against the bound's 38, where LaCAM's first plan makes 56 (a robot pushed round)."""
    blocked = _grid("""
        .....#....
        .###.#.##.
        ...#...#..
        ..##....#.
        #....##...
    """)
    starts, goals = [(0, 2), (9, 2), (4, 4), (4, 0)], [(9, 2), (0, 2), (4, 0), (4, 4)]
    mapf = GridMapf(blocked)
    best = mapf.best_plan(starts, goals)
    _check(best, starts, goals)
    assert best.moves() <= 1.3 * mapf.lower_bound(starts, goals)


def test_no_prioritised_plan_where_one_must_step_aside_for_a_later_one() -> None:
    blocked = _grid("""
        ###.###
        .......
    """)
    starts, goals = [(0, 0), (6, 0)], [(6, 0), (0, 0)]
    assert GridMapf(blocked).prioritised(starts, goals, [0, 1]) is None
    _check(GridMapf(blocked).best_plan(starts, goals), starts, goals)  # LaCAM's, then


def test_a_plan_made_again_keeps_what_a_driving_robot_holds() -> None:
    """Planned again while Ada drives from (1, 0) to (2, 0): her new route starts at (2, 0),
    but (1, 0) stays hers until she arrives, so Bob, planned through it, waits."""
    paths = {"ada": [(2, 0), (3, 0)], "bob": [(0, 0), (1, 0), (2, 0)]}
    run = Handover(paths, driving={"ada": ((1, 0), (2, 0))})
    assert run.held()["ada"] == ((1, 0), (2, 0)) and run.moving == {"ada": 1}
    assert not run.may_go("bob")
    run.arrived("ada")
    assert run.position("ada") == (2, 0) and run.may_go("bob")
    run.go("ada")
    run.go("bob")
    run.arrived("bob")
    assert not run.may_go("bob")  # (2, 0): Ada still holds it on her way to (3, 0)
    run.arrived("ada")
    assert run.may_go("bob")
