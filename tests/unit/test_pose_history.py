"""Where the robot was when a reading was taken: poses by their tachos' time."""

from __future__ import annotations

import math

import pytest

from services.robot.odometry import wrap_rad
from services.robot.pose_history import AHEAD_S, Pose, PoseHistory


def test_between_poses_it_interpolates_and_after_the_newest_it_carries_on() -> None:
    h = PoseHistory()
    h.add(Pose(1.0, 0.0, 0.0, 0.0))
    h.add(Pose(1.4, 0.04, 0.0, 0.1))  # 0.1 m/s, turning 0.25 rad/s
    mid = h.at(1.2)
    assert (mid.x_m, mid.yaw_rad) == pytest.approx((0.02, 0.05))
    # A reading taken 0.2 s after the newest tachos (a Bluetooth cycle): the robot went on.
    later = h.at(1.6)
    assert (later.x_m, later.yaw_rad) == pytest.approx((0.06, 0.15))
    # Not without end: a pose long after is held at AHEAD_S past the newest.
    far = h.at(1.4 + 10 * AHEAD_S)
    assert far.x_m == pytest.approx(0.04 + 0.1 * AHEAD_S)
    assert h.at(0.5).x_m == 0.0  # before what is kept: the oldest


def test_a_lone_pose_and_the_same_tachos_again() -> None:
    h = PoseHistory()
    with pytest.raises(LookupError):
        h.at(0.0)
    h.add(Pose(2.0, 1.0, 2.0, math.pi))
    assert h.at(5.0).x_m == 1.0  # nothing to carry on from
    h.add(Pose(2.0, 1.1, 2.0, math.pi))  # the same tachos' time: the pose is replaced
    assert h.at(2.0).x_m == 1.1 and h.at(3.0).x_m == 1.1


def test_turning_through_the_wrap() -> None:
    h = PoseHistory()
    h.add(Pose(0.0, 0.0, 0.0, math.pi - 0.1))
    h.add(Pose(1.0, 0.0, 0.0, -math.pi + 0.1))  # turned +0.2 rad through pi
    assert abs(wrap_rad(h.at(0.5).yaw_rad - math.pi)) < 1e-9
    assert abs(wrap_rad(h.at(1.25).yaw_rad - (-math.pi + 0.15))) < 1e-9


def test_a_fix_moves_the_poses_kept_before_it_not_those_after() -> None:
    h = PoseHistory()
    h.add(Pose(0.0, 0.0, 0.0, 0.0))
    h.add(Pose(1.0, 0.1, 0.0, 0.0))
    h.shift(dx_m=0.05, dyaw_rad=0.02)
    assert (h.at(0.5).x_m, h.at(0.5).yaw_rad) == pytest.approx((0.10, 0.02))
    h.add(Pose(2.0, 0.25, 0.0, 0.02))  # after the fix: as it came
    assert h.at(2.0).x_m == pytest.approx(0.25) and h.at(1.5).x_m == pytest.approx(0.2)


def test_the_widest_turn_between_two_poses_in_a_span() -> None:
    """How coarsely the tachos show a turn: the most the heading moved between two poses
    kept one after the other, the ones on either side of the span counted, across the
    wrap too."""
    h = PoseHistory()
    for t, deg in ((0.0, 170.0), (0.2, 178.0), (0.4, -170.0), (0.6, -168.0), (0.8, -140.0)):
        h.add(Pose(t, 0.0, 0.0, math.radians(deg)))
    assert math.degrees(h.widest_turn_rad(0.3, 0.5)) == pytest.approx(12.0)  # 178 to -170
    assert math.degrees(h.widest_turn_rad(0.45, 0.55)) == pytest.approx(2.0)
    assert math.degrees(h.widest_turn_rad(0.0, 0.8)) == pytest.approx(28.0)
    assert h.widest_turn_rad(2.0, 3.0) == 0.0
