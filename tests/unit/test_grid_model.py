"""The mapping role's grid: observations, the seed's forget counters, state and deltas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from common.mapfile import load_map
from common.messages import GridDelta, GridState
from common.grid_model import PERMANENT, GridModel
from tests.support.grids import random_grid
from common.wavefront import reference_distance_field

REPO = Path(__file__).resolve().parents[2]


def test_known_map_starts_with_its_cones_unknown_map_with_none() -> None:
    known = GridModel.from_spec(load_map(REPO / "config/maps/known.yaml"))
    assert len(known.blocked_cells()) == 15
    assert known.counter((5, 3)) == PERMANENT
    assert known.wavefront.distance((5, 2)) == 9
    unknown = GridModel.from_spec(load_map(REPO / "config/mappa.yaml"))
    assert unknown.blocked_cells() == []
    assert unknown.wavefront.distance((5, 2)) == 3


def test_observations_block_free_and_count_replans() -> None:
    m = GridModel(3, 5, (0, 1), (4, 1), forget_after_moves=3, unknown_map=True)
    rev = m.rev
    changes = m.observe([(2, 1, True), (2, 0, False)])  # (2, 0) was already free
    assert changes == [(2, 1, True, 3)]
    assert m.rev == rev + 1 and m.replans == 1
    assert m.wavefront.distance((0, 1)) == 6
    assert m.observe([(2, 1, True)]) == []  # same counter: nothing to say
    assert m.observe([(2, 1, False)]) == [(2, 1, False, 0)]
    assert m.wavefront.distance((0, 1)) == 4 and m.replans == 2
    with pytest.raises(ValueError):
        m.observe([(1, 1, True), (9, 9, True)])
    assert not m.wavefront.is_blocked((1, 1))  # nothing applied from a bad batch


def test_forget_counters_free_cells_after_moves() -> None:
    m = GridModel(3, 5, (0, 1), (4, 1), forget_after_moves=3, unknown_map=True)
    m.observe([(2, 1, True)])
    m.tick()
    assert m.counter((2, 1)) == 2
    m.observe([(2, 1, True)])  # seen again: the count starts over
    assert m.counter((2, 1)) == 3
    assert m.tick(2) == []
    assert m.tick() == [(2, 1)]
    assert not m.wavefront.is_blocked((2, 1)) and m.counter((2, 1)) == 0
    np.testing.assert_array_equal(m.field, reference_distance_field(np.zeros((3, 5), bool), (4, 1)))


def test_zero_forget_means_permanent_and_known_cones_never_age() -> None:
    m = GridModel(2, 2, (0, 0), (1, 1), forget_after_moves=0)
    m.observe([(1, 0, True)])
    assert m.counter((1, 0)) == PERMANENT
    m.tick(100)
    assert m.wavefront.is_blocked((1, 0))


def _random_ops(m: GridModel, rng: np.random.Generator, n: int):
    for _ in range(n):
        if rng.random() < 0.3:
            count = int(rng.integers(1, 3))
            base = m.rev
            m.tick(count)
            if m.rev != base:
                yield m.delta(base, count, [])
        else:
            cells = [(int(rng.integers(m.cols)), int(rng.integers(m.rows)), bool(rng.random() < 0.6))
                     for _ in range(int(rng.integers(1, 4)))]
            base = m.rev
            changes = m.observe(cells)
            if changes:
                yield m.delta(base, 0, changes)


@pytest.mark.parametrize("backend", ["python", "jit"])
def test_replica_follows_owner_through_deltas(backend: str) -> None:
    rng = np.random.default_rng(7)
    owner = GridModel(30, 40, (0, 0), (39, 29), forget_after_moves=4, unknown_map=True,
                      backend=backend)
    replica = GridModel.from_state(GridState.decode(owner.to_state().encode()), backend=backend)
    for delta in _random_ops(owner, rng, 300):
        assert replica.apply_delta(GridDelta.decode(delta.encode()))
        np.testing.assert_array_equal(replica.field, owner.field)
        assert replica.counters() == owner.counters() and replica.rev == owner.rev
    np.testing.assert_array_equal(owner.field,
                                  reference_distance_field(owner.wavefront.blocked, owner.goal))
    late = GridModel.from_state(GridState.decode(owner.to_state().encode()))
    np.testing.assert_array_equal(late.field, owner.field)
    assert late.counters() == owner.counters() and late.replans == owner.replans
    np.testing.assert_array_equal(GridState.decode(owner.to_state().encode()).distance_field(),
                                  owner.field)


def test_out_of_order_delta_is_refused() -> None:
    owner = GridModel(3, 3, (0, 0), (2, 2), forget_after_moves=5)
    replica = GridModel.from_state(owner.to_state())
    base = owner.rev
    first = owner.delta(base, 0, owner.observe([(1, 1, True)]))
    base = owner.rev
    second = owner.delta(base, 0, owner.observe([(1, 0, True)]))
    assert not replica.apply_delta(second)
    assert replica.apply_delta(first) and replica.apply_delta(second)


def test_wire_sizes_on_a_million_cells() -> None:
    blocked = random_grid(1000, 1000, 0.2, 1)
    blocked[0, 0] = blocked[999, 999] = False
    m = GridModel(1000, 1000, (0, 0), (999, 999), permanent=blocked, forget_after_moves=20)
    full = m.to_state().encode()
    assert len(full) < 4 << 20  # "a few MB"
    base = m.rev
    one = m.delta(base, 0, m.observe([(500, 500, not blocked[500, 500])])).encode()
    assert len(one) <= 1024


def test_a_new_goal_gives_a_field_towards_it_and_a_state_that_carries_it() -> None:
    m = GridModel(3, 5, (0, 1), (4, 1), forget_after_moves=3, cell_size_m=0.25)
    m.observe([(2, 1, True)])
    rev = m.rev
    m.set_goal((0, 0))
    assert m.goal == (0, 0) and m.field[0, 0] == 0 and m.field[1, 1] == 2 and m.rev > rev
    assert m.wavefront.blocked[1, 2]  # the cones stay
    copy = GridModel.from_state(m.to_state())
    assert copy.goal == (0, 0) and copy.cell_size_m == 0.25
    assert (copy.field == m.field).all()
    with pytest.raises(ValueError):
        m.set_goal((5, 0))
