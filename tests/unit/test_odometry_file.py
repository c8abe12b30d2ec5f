"""A robot's odometry calibration kept between sessions: the state, its file, and what it buys."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import pytest

from common.cells import Heading
from common.mapfile import load_map
from common.simworld import SimParams
from services.robot import odometry_file
from services.robot.drive import run
from services.robot.motion_params import MotionParams
from services.robot.odometry import RESTORE_MIN_SD, RESTORE_WIDEN, OdometryCalibration
from services.robot.primitives import Motion
from services.robot.sim_backend import SimBackend

ROOT = Path(__file__).resolve().parents[2]
SEED_MAP = load_map(ROOT / "config" / "mappa.yaml")


def learnt() -> OdometryCalibration:
    """A calibration that has learnt a track 2.5 % wide and wheels curving -0.08 rad/m."""
    cal = OdometryCalibration(0.12)
    turn = dist = 0.0
    for i in range(12):
        step_turn, step_dist = (math.pi / 2 if i % 2 else 0.0), 0.3
        cal.moved(step_turn, step_dist)
        turn, dist = turn + step_turn, dist + step_dist
        cal.fix(step_turn * (0.025 - cal.a) + step_dist * (-0.08 - cal.b), (turn, dist))
    return cal


def test_a_calibration_restored_starts_where_the_last_left_off_its_spread_widened() -> None:
    old = learnt()
    new = OdometryCalibration(0.12)
    fresh = new.drift_sd_rad(0.3)
    new.restore(json.loads(json.dumps(old.state())))
    assert (new.a, new.b) == (old.a, old.b)
    # Widened (the robot may have changed), and no narrower than the floor.
    for i in range(2):
        assert math.sqrt(new._p[i][i]) == pytest.approx(
            max(RESTORE_WIDEN * math.sqrt(old._p[i][i]), RESTORE_MIN_SD[i]))
    assert old.drift_sd_rad(0.3) < new.drift_sd_rad(0.3) < 0.5 * fresh
    # Another robot's geometry, or not a calibration at all: refused, nothing changed.
    other = OdometryCalibration(0.13)
    with pytest.raises(ValueError, match="axle track"):
        other.restore(old.state())
    for bad in ({**old.state(), "covariance": [[1.0, 0.0], [0.0, -1.0]]},
                {**old.state(), "covariance": [[1.0, 0.0]]},
                {**old.state(), "track_error": float("nan")}):
        with pytest.raises(ValueError):
            other = OdometryCalibration(0.12)
            other.restore(bad)
        assert (other.a, other.b) == (0.0, 0.0)


def motion(seed: int = 3) -> tuple[SimBackend, Motion]:
    sim = SimBackend(SEED_MAP, SimParams(), seed=seed)
    m = Motion(sim, SEED_MAP.rows, SEED_MAP.cols, SEED_MAP.cell_size_m, SEED_MAP.start,
               Heading.N, MotionParams())
    return sim, m


def tour(sim: SimBackend, m: Motion) -> int:
    """Round a free loop of the seed's map and back, turning at each corner; the squarings."""
    for heading, to in ((Heading.E, (6, 2)), (Heading.S, (6, 1)), (Heading.E, (7, 1)),
                        (Heading.W, (5, 1)), (Heading.N, (5, 2))):
        assert run(m, m.rotate(heading)).ok
        assert run(m, m.advance(to)).ok and m.cell == to == sim.true_cell()
        assert math.hypot(*sim.offset_in_cell_m()) < 0.035
    return m.squares


def test_a_robot_that_remembers_its_calibration_squares_less_and_ends_as_well(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The same robot (the same seed's world) twice: the second session starts from what the
    first learnt, and need not square after each of its first turns to learn the track again."""
    path = tmp_path / "robot" / "odometry.json"
    sim, first = motion()
    assert not odometry_file.restore(first, path)  # nothing saved yet
    cold = tour(sim, first)
    odometry_file.save(first, path)
    sim, second = motion()
    assert odometry_file.restore(second, path)
    assert second.est.axle_track_m == pytest.approx(0.12 * (1 + first.calibration.a))
    warm = tour(sim, second)
    assert warm < cold, (warm, cold)
    # A file that is not one: ignored with a warning, the robot learns from scratch.
    path.write_text("{not json")
    sim, third = motion()
    with caplog.at_level(logging.WARNING):
        assert not odometry_file.restore(third, path)
    assert "ignoring the odometry calibration" in caplog.text
    assert third.calibration.a == 0.0


def test_nothing_is_written_before_a_fix(tmp_path: Path) -> None:
    _, m = motion()
    odometry_file.save(m, tmp_path / "odometry.json")
    assert not (tmp_path / "odometry.json").exists()
