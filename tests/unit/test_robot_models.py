"""The simulator's kinematics and sensor models, and odometry from tachos."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from common.mapfile import load_map, parse_map
from services.robot.odometry import Odometry, wrap_rad
from common.simworld import SimParams, Simulator

REPO = Path(__file__).resolve().parents[2]
OPEN = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n")


def quiet(spec=OPEN, heading=math.pi / 2) -> Simulator:
    return Simulator(spec, SimParams().quiet(), seed=1, start_heading_rad=heading)


def test_odometry_straight_and_turn() -> None:
    odo = Odometry(0.028, 0.12)
    odo.update(0.0, 0, 0)
    odo.update(1.0, 360, 360)  # one wheel turn each: 2 pi r forward
    assert odo.x_m == pytest.approx(2 * math.pi * 0.028) and odo.y_m == pytest.approx(0.0)
    assert odo.v_mps == pytest.approx(2 * math.pi * 0.028)
    # Opposite wheel arcs of pi/2 * track/2 turn it by pi/2, counter-clockwise.
    deg = math.degrees((math.pi / 2) * 0.06 / 0.028)
    odo.update(2.0, 360 - round(deg), 360 + round(deg))
    assert odo.yaw_rad == pytest.approx(math.pi / 2, abs=0.01)
    assert wrap_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)


def test_odometry_takes_speeds_over_ten_ms_at_least() -> None:
    """Two reads a millisecond apart: one tacho degree is not a speed of 1000 deg/s (a turn
    that took such a rate for its coasting stopped tens of degrees short); the speed waits
    for the next read, and is taken over both."""
    odo = Odometry(0.028, 0.12)
    odo.update(0.0, 0, 0)
    odo.update(0.02, -4, 4)  # turning at 200 wheel deg/s
    turning = odo.w_radps
    assert turning > 0
    odo.update(0.021, -5, 5)
    assert odo.w_radps == turning
    odo.update(0.04, -8, 8)
    assert odo.w_radps == pytest.approx(turning)
    assert odo.yaw_rad == pytest.approx(2 * math.radians(8) * 0.028 / 0.12)


def test_motor_response_and_top_speed() -> None:
    sim = quiet()
    sim.set_wheel_power(100, 100)
    sim.tick(0.02)
    early = sim.state.wheel_radps[0]
    sim.tick(1.0)
    p = sim.p
    assert 0 < early < 0.5 * p.motor_max_radps  # a first-order response, not a jump
    assert sim.state.wheel_radps[0] == pytest.approx(p.motor_max_radps, rel=1e-3)
    left, right = sim.wheel_tachos_deg()
    assert isinstance(left, int) and left == right > 900  # ~170 rpm for ~1 s
    assert sim.state.x_m == pytest.approx(0.75) and sim.state.y_m > 0.75 + 0.4


def test_spin_in_place_keeps_the_axle_still_when_perfect() -> None:
    sim = quiet()
    sim.set_wheel_power(-30, 30)
    sim.tick(1.0)
    assert math.hypot(sim.state.x_m - 0.75, sim.state.y_m - 0.75) < 1e-9
    assert sim.state.yaw_rad != pytest.approx(math.pi / 2)


def test_light_sees_lines_and_green() -> None:
    sim = quiet()
    assert sim.light_level() == 35  # at a cell centre the sensor is 7 cm out: green
    sim.state.y_m = 0.9 - sim.p.light_offset_m  # sensor on the border line y = 0.9
    assert sim.light_level() == 60
    sim.state.y_m = 0.9 - sim.p.light_offset_m - 0.0115  # the spot half on the edge
    assert 35 < sim.light_level() < 60
    sim.state.y_m = 0.9 - sim.p.light_offset_m - 0.0145  # the spot all off the line
    assert sim.light_level() == 35
    sim.state.y_m = 5 - sim.p.light_offset_m  # sensor beyond the arena
    assert sim.light_level() == 35


def test_sonar_beam_and_range() -> None:
    spec = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [0, 0]\nobstacles: [[2, 3]]\n")
    sim = quiet(spec)
    assert sim.sonar_cm() == 25  # the next cell's cone: 30 cm less its 5 cm radius
    sim.state.head_rad = math.radians(-90)  # looking east: nothing
    assert sim.sonar_cm() == 255
    for off_deg, seen in ((10, True), (20, True), (30, False)):
        # (the cone's own angular radius, ~10 degrees, widens the 15-degree beam)
        sim.state.head_rad = math.radians(off_deg)
        assert (sim.sonar_cm() < 255) is seen, off_deg
    noisy = Simulator(spec, SimParams(), seed=3)
    readings = [noisy.sonar_cm() for _ in range(400)]
    assert 255 in readings  # the odd missing echo
    echoes = [r for r in readings if r < 255]
    assert all(21 <= r <= 29 for r in echoes) and len(set(echoes)) > 2


def test_mount_overshoots_and_settles() -> None:
    sim = quiet()
    sim.set_mount_power(60)
    while sim.state.mount_motor_rad < math.pi / 2:
        sim.tick(0.005)
    sim.set_mount_power(0)
    swings = []
    for _ in range(60):  # 3 s in 50 ms steps
        sim.tick(0.05)
        swings.append(abs(sim.state.head_rad - sim.state.mount_motor_rad))
    assert max(swings[:10]) > math.radians(3)  # it rings in the first half second
    assert max(swings[40:]) < math.radians(1)  # and is still after 2 s


def test_faults_cone_touch_and_leaving_the_arena() -> None:
    spec = parse_map("size: {rows: 3, cols: 3}\nstart: [1, 0]\ngoal: [0, 0]\nobstacles: [[1, 1]]\n")
    sim = quiet(spec)
    sim.set_wheel_power(60, 60)
    sim.tick(1.0)
    assert any("touched the cone at (1, 1)" in f for f in sim.faults())
    sim2 = quiet(spec, heading=-math.pi / 2)
    sim2.set_wheel_power(60, 60)
    sim2.tick(1.0)
    assert any("left the arena" in f for f in sim2.faults())


def test_events_add_and_remove_cones_in_time() -> None:
    spec = load_map(REPO / "config/maps/moving.yaml")
    sim = quiet(spec)
    assert (3, 1) in sim.cones
    sim.tick(119.0)
    assert (3, 1) in sim.cones
    sim.tick(1.5)
    assert (3, 1) not in sim.cones and (6, 3) not in sim.cones
    sim.tick(80.0)
    assert (6, 3) in sim.cones


def test_deterministic_for_a_seed() -> None:
    def trace(seed: int) -> tuple:
        sim = Simulator(OPEN, SimParams(), seed=seed)
        sim.set_wheel_power(50, 45)
        sim.tick(2.0)
        return (sim.state.x_m, sim.state.y_m, sim.wheel_tachos_deg(), sim.sonar_cm())

    assert trace(7) == trace(7)
    assert trace(7) != trace(8)
    with pytest.raises(ValueError):
        Simulator(OPEN, SimParams(physics_step_s=0.02))


def test_a_first_fix_is_weighed_against_how_the_robot_was_put_down() -> None:
    """A robot put down 2 deg off its heading, fixed 0.3 m on: taken as a curvature's alone,
    the fix teaches nearly all of it as one (an unsquared run of two cells then ended 4-6
    deg off over Bluetooth); weighed against the placement's 2 deg, about half (the prior
    spread of a new robot's curvature over 0.3 m is as wide)."""
    from services.robot.odometry import OdometryCalibration

    placed_sd, error = math.radians(2.0), math.radians(2.0)
    weighed = OdometryCalibration(0.12, placed_sd_rad=placed_sd)
    alone = OdometryCalibration(0.12)
    for cal in (weighed, alone):
        cal.moved(0.0, 0.3)
        cal.fix(error, (0.0, 0.3), math.radians(0.7))
    assert alone.b * 0.3 > 0.85 * error
    assert 0.4 * error < weighed.b * 0.3 < 0.6 * error
    # A segment begun at a fix (one taken, not learnt from: restart) owes nothing to it.
    begun = OdometryCalibration(0.12, placed_sd_rad=placed_sd)
    begun.restart((0.0, 0.0))
    begun.moved(0.0, 0.3)
    begun.fix(error, (0.0, 0.3), math.radians(0.7))
    assert begun.b == pytest.approx(alone.b)


def test_the_calibration_learns_a_robots_errors_and_trusts_its_odometry_more() -> None:
    """Fixes after turns and after straight driving pin down the track's and the wheels' errors;
    the heading's expected drift (what decides when to square) shrinks as they do."""
    from services.robot.odometry import OdometryCalibration

    cal = OdometryCalibration(0.12)
    a_true, b_true = 0.025, -0.08  # the track 2.5 % wider; curving 0.08 rad per metre
    fresh = cal.drift_sd_rad(0.3)
    assert math.radians(2.0) < fresh  # a new robot: a cell may drift it by degrees
    turn = dist = 0.0
    for i in range(12):
        step_turn, step_dist = (math.pi / 2 if i % 2 else 0.0), 0.3
        cal.moved(step_turn, step_dist)
        turn, dist = turn + step_turn, dist + step_dist
        error = step_turn * (a_true - cal.a) + step_dist * (b_true - cal.b)
        cal.fix(error, (turn, dist))
    assert cal.a == pytest.approx(a_true, abs=0.004) and cal.b == pytest.approx(b_true, abs=0.02)
    learnt = cal.drift_sd_rad(0.3)
    assert learnt < 0.3 * fresh
    assert cal.drift_sd_rad(1.2) > learnt  # driving on, it may drift more
    before = cal.drift_sd_rad()
    cal.moved(math.pi, 0.0)
    assert cal.drift_sd_rad() > before  # and turning too
