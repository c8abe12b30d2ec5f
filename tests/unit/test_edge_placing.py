"""The brick program's crossings placed in time by each wheel's own reads
(``services.robot.nxt_backend._time_at``), or, where none bracket them, at the reads nearest.
"""

from __future__ import annotations

import math

import pytest

from services.robot.nxt_backend import _nearest_read_s, _time_at


def _reads(count_at, times: list[float]) -> list[tuple[float, int]]:
    return [(t, round(count_at(t))) for t in times]


def test_a_run_read_a_telegram_apart_per_wheel_is_placed_by_both_wheels() -> None:
    """Over Bluetooth the two wheels of a batch are read ~30 ms apart and the batches come
    ~0.1 s apart; one wheel a little faster (a run's steering). Carried to one time, such
    reads had shown the pair 28 deg apart on a loaded host and no pair bracketed the
    crossing; each wheel's reads place it."""
    left = lambda t: 700.0 * t  # noqa: E731  [deg]
    right = lambda t: 720.0 * t  # noqa: E731
    batches = [0.1 * k + 0.013 * math.sin(k) for k in range(30)]  # uneven, as a link is
    logs = [_reads(left, batches), _reads(right, [t + 0.03 for t in batches])]
    for t in (0.55, 1.234, 2.01):
        placed = _time_at(logs, (round(left(t)), round(right(t))))
        assert placed == pytest.approx(t, abs=0.003)


def test_a_count_a_sweep_passes_twice_is_placed_at_its_newest_pass() -> None:
    """A spin on the spot, out and back: each wheel passes the crossing's counts twice."""
    out_back = lambda t: 300.0 * t if t < 1.0 else 600.0 - 300.0 * t  # noqa: E731
    times = [0.07 * k for k in range(28)]
    logs = [_reads(out_back, times), _reads(lambda t: -out_back(t), times)]
    placed = _time_at(logs, (150, -150))
    assert placed == pytest.approx(1.5, abs=0.01)


def test_the_wheels_at_two_moments_of_their_way_are_not_one_crossing() -> None:
    """The right wheel's newest pass over its count is older than the left's by more than
    PLACE_AGREE_S (0.1 s): that pair is not a moment; the older one both share is."""
    times = [0.05 * k for k in range(40)]
    left = lambda t: 300.0 * t if t < 1.0 else 600.0 - 300.0 * t  # noqa: E731  back at 1 s
    right = lambda t: 300.0 * t if t < 1.5 else 900.0 - 300.0 * t  # noqa: E731  at 1.5 s
    logs = [_reads(left, times), _reads(right, times)]
    # Left passes 240 at 0.8 s and 1.2 s, right at 0.8 s and 2.2 s: only 0.8 s is both.
    assert _time_at(logs, (240, 240)) == pytest.approx(0.8, abs=0.01)


def test_a_crossing_no_reads_bracket_yet_or_at_rest_is_not_placed() -> None:
    times = [0.1 * k for k in range(10)]
    moving = _reads(lambda t: 500.0 * t, times)
    assert _time_at([moving, moving], (600, 600)) is None  # beyond the newest read
    still = [(t, 42) for t in times]
    assert _time_at([still, still], (42, 42)) is None  # at rest: when, no read says
    # One wheel still (a pivot on it): placed by the one that moved.
    assert _time_at([still, moving], (42, 250)) == pytest.approx(0.5, abs=0.001)


def test_a_crossing_at_a_spins_turn_back_goes_at_the_reads_nearest_in_counts() -> None:
    """A pass that turned back between two reads: its crossing's counts lie past both, so no
    two place it in time; it is passed on at the pair of reads nearest it (the primitives
    place it by its counts)."""
    out_back = lambda t: 300.0 * t if t < 0.5 else 300.0 - 300.0 * t  # noqa: E731  [deg]
    times = [0.12 * k for k in range(8)]  # reads at 0.48 s (144 deg) and 0.60 s (120 deg)
    logs = [_reads(lambda t: -out_back(t), times), _reads(out_back, times)]
    assert _time_at(logs, (-148, 148)) is None
    assert _nearest_read_s(logs, (-148, 148)) == pytest.approx(0.48)
    assert _nearest_read_s([[], []], (0, 0)) is None


def test_a_sweeps_crossings_are_carried_from_its_start_by_their_own_counts() -> None:
    """The brick takes both wheels' counts at a crossing in one instant; the kept poses came
    from two reads a telegram apart, which, while a spin speeds up or slows down, show an
    axle creep that is not there. A sweep's crossings are placed from the pose at rest it
    began from, one after the other, by their counts: the kept poses' creep does not enter."""
    from common.cells import Heading
    from common.mapfile import parse_map
    from common.simworld import SimParams
    from services.robot.hardware import LineEdge
    from services.robot.pose_history import Pose, along
    from services.robot.primitives import Motion
    from services.robot.sim_backend import SimBackend

    spec = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n")
    m = Motion(SimBackend(spec, SimParams().quiet(), seed=1), spec.rows, spec.cols,
               spec.cell_size_m, spec.start, Heading.N)
    x0, y0, yaw0 = m.est.x_m, m.est.y_m, m.est.yaw_rad
    m._sweep_from = Pose(0.0, x0, y0, yaw0, tachos_deg=(0.0, 0.0))
    # Kept poses of a spin out and back whose axle crept 2 mm forward, unseen by the counts.
    for k, (left, right) in enumerate([(-60, 60), (-120, 120), (-60, 60), (0, 0)], start=1):
        _, d_yaw = m.est.step_of(left, right)
        m.history.add(Pose(0.1 * k, x0, y0 + 0.002 * (k != 4), yaw0 + d_yaw,
                           tachos_deg=(left, right)))
    # The crossings: out at (-50, 52), back at (-55, 54) and (-10, 8): the wheels unequal.
    seen = [LineEdge(False, -50, 52, 0.09), LineEdge(True, -55, 54, 0.26),
            LineEdge(False, -10, 8, 0.37)]
    path = m._noted_path(seen)
    y, yaw, last = y0, yaw0, (0.0, 0.0)
    for edge, pose in zip(seen, path):
        d, d_yaw = m.est.step_of(edge.left_deg - last[0], edge.right_deg - last[1])
        y += d * math.sin(yaw + 0.5 * d_yaw)
        yaw += d_yaw
        last = (edge.left_deg, edge.right_deg)
        assert along(pose, 1) == pytest.approx(y, abs=1e-9)
        assert pose.yaw_rad == pytest.approx(yaw)
    # By the kept poses, the first would have been placed ~1.2 mm on.
    assert along(m._pose_at(seen[0]), 1) - along(path[0], 1) > 0.001
