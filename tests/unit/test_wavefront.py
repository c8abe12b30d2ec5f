"""The planner against a plain reference BFS, cell for cell, full and incremental."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.cells import Heading
from tests.support.grids import perfect_maze, random_grid
from common.wavefront import (Wavefront, distance_field, follow, next_step,
                                        reference_distance_field)

BACKENDS = ("python", "jit")


@st.composite
def grids(draw: st.DrawFn, max_side: int = 24) -> tuple[np.ndarray, tuple[int, int]]:
    rows = draw(st.integers(1, max_side))
    cols = draw(st.integers(1, max_side))
    kind = draw(st.sampled_from(["random", "maze"]))
    seed = draw(st.integers(0, 2**31))
    if kind == "maze":
        blocked = perfect_maze(rows, cols, seed)
    else:
        blocked = random_grid(rows, cols, draw(st.floats(0.0, 0.6)), seed)
    goal = (draw(st.integers(0, cols - 1)), draw(st.integers(0, rows - 1)))
    return blocked, goal


def test_seed_semantics_by_hand() -> None:
    # 3 x 4, a wall with one gap; goal at the south-west corner.
    blocked = np.array([[0, 1, 0, 0],
                        [0, 1, 0, 0],
                        [0, 0, 0, 1]], dtype=bool)  # row 0 is y = 0 (south)
    field = distance_field(blocked, (0, 0))
    n = 12
    expected = np.array([[0, n, 6, 7],
                         [1, n, 5, 6],
                         [2, 3, 4, n]], dtype=np.int32)
    assert field.dtype == np.int32
    np.testing.assert_array_equal(field, expected)


def test_blocked_goal_makes_everything_unreachable() -> None:
    blocked = np.zeros((4, 5), dtype=bool)
    blocked[2, 3] = True
    field = distance_field(blocked, (3, 2))
    assert (field == 20).all()


def test_enclosed_region_is_unreachable() -> None:
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[1:4, 1] = blocked[1:4, 3] = True
    blocked[1, 2] = blocked[3, 2] = True
    field = distance_field(blocked, (0, 0))
    assert field[2, 2] == 25
    assert field[4, 4] == 8


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=60, deadline=None)
@given(case=grids())
def test_full_field_matches_reference(backend: str, case) -> None:
    blocked, goal = case
    wf = Wavefront(blocked, goal, backend=backend)
    np.testing.assert_array_equal(wf.field, reference_distance_field(blocked, goal))


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=40, deadline=None)
@given(case=grids(), data=st.data())
def test_incremental_sequences_match_reference(backend: str, case, data) -> None:
    blocked, goal = case
    rows, cols = blocked.shape
    wf = Wavefront(blocked, goal, backend=backend)
    ops = data.draw(st.lists(st.tuples(st.integers(0, cols - 1), st.integers(0, rows - 1),
                                       st.booleans()), max_size=40))
    for x, y, value in ops:
        wf.set_blocked((x, y), value)
        blocked[y, x] = value
        np.testing.assert_array_equal(wf.field, reference_distance_field(blocked, goal),
                                      err_msg=f"after setting ({x}, {y}) to {value}")


@pytest.mark.parametrize("kind", ["random", "maze"])
def test_jit_incremental_on_a_large_grid_with_fallbacks(kind: str) -> None:
    # 150 x 150: blocks on maze corridors invalidate large subtrees, which
    # exercises the fall-back to a full recompute as well as the local repair.
    blocked = perfect_maze(150, 150, 3) if kind == "maze" else random_grid(150, 150, 0.25, 3)
    goal = (0, 0)
    blocked[0, 0] = False
    wf = Wavefront(blocked, goal, backend="jit")
    rng = np.random.default_rng(4)
    free = np.argwhere(~blocked)
    blocks = 0
    for _ in range(60):
        y, x = free[rng.integers(len(free))]
        value = bool(rng.random() < 0.6)
        blocks += wf.set_blocked((int(x), int(y)), value) and value
        blocked[y, x] = value
        np.testing.assert_array_equal(wf.field, reference_distance_field(blocked, goal))
    fallbacks = wf.full_recomputes - 1  # the construction is one
    if kind == "maze":
        assert fallbacks > 0  # some blocks cut off a subtree too large to repair
    assert fallbacks < blocks / 2  # most were repaired in place


def test_set_blocked_reports_change_and_checks_bounds() -> None:
    wf = Wavefront(np.zeros((3, 3), dtype=bool), (0, 0))
    assert wf.set_blocked((1, 1), True) is True
    assert wf.set_blocked((1, 1), True) is False
    with pytest.raises(ValueError):
        wf.set_blocked((3, 0), True)
    with pytest.raises(ValueError):
        Wavefront(np.zeros((3, 3), dtype=bool), (0, 3))


def test_step_rule_ties_and_preference() -> None:
    field = distance_field(np.zeros((3, 3), dtype=bool), (2, 2))
    # From (0, 0) both N and E lead one step closer; N wins the fixed order.
    assert next_step(field, (0, 0)) is Heading.N
    # The current heading wins a tie: it saves a rotation.
    assert next_step(field, (0, 0), prefer=Heading.E) is Heading.E
    # A preferred heading that is not closer does not win.
    assert next_step(field, (0, 0), prefer=Heading.S) is Heading.N
    assert next_step(field, (2, 2)) is None  # at the goal


def test_step_rule_stops_where_no_path() -> None:
    blocked = np.zeros((1, 5), dtype=bool)
    blocked[0, 2] = True
    field = distance_field(blocked, (4, 0))
    assert next_step(field, (0, 0)) is None
    assert follow(field, (0, 0)) == [(0, 0)]


@settings(max_examples=50, deadline=None)
@given(case=grids(16), data=st.data())
def test_follow_gives_a_shortest_4_connected_path(case, data) -> None:
    blocked, goal = case
    rows, cols = blocked.shape
    start = (data.draw(st.integers(0, cols - 1)), data.draw(st.integers(0, rows - 1)))
    blocked[start[1], start[0]] = False  # the robot stands on a free cell
    field = distance_field(blocked, goal)
    path = follow(field, start)
    if field[start[1], start[0]] >= rows * cols:
        assert path == [start]
        return
    assert path[-1] == goal
    assert len(path) - 1 == field[start[1], start[0]]
    for a, b in zip(path, path[1:]):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
        assert not blocked[b[1], b[0]]
