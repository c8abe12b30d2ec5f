"""The virtual brick's firmware model: tacho limits, braking and coasting, regulation, sync, ramps,
the I2C bus's time."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from common.mapfile import load_map
from common.procs import wait_for
from common.robot_config import RobotConfig
from common.simworld import SimParams, Simulator
from common.simworld.firmware import MODE_BRAKE, MODE_ON, MODE_REGULATED, Regulation, RunState
from services.virtual_brick.brick_world import STATUS_PENDING, BrickWorld, i2c_transaction_s

REPO = Path(__file__).resolve().parents[2]
LEFT, RIGHT = 1, 2        # ports B and C, the robot config's wheels
RUNNING = int(RunState.RUNNING)


def world(seed: int = 2) -> BrickWorld:
    # Seed 2's motors differ by 12 %: what regulation and sync are for.
    return BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=seed),
                      RobotConfig())


def run_for(w: BrickWorld, seconds: float) -> None:
    for _ in range(int(round(seconds / 0.005))):
        w.drive(0.005)
        w.sim.tick(0.005)


@pytest.mark.parametrize("brake,most_deg", [(True, 30), (False, 120)])
def test_a_tacho_limit_stops_the_motor_by_itself(brake: bool, most_deg: float) -> None:
    w = world()
    mode = MODE_ON | MODE_REGULATED | (MODE_BRAKE if brake else 0)
    w.firmware.set_output_state(LEFT, 40, mode, Regulation.SPEED, 0, RUNNING, 360, 0.0)
    run_for(w, 3.0)
    assert w.firmware.outputs[LEFT].run_state is RunState.IDLE  # done: reported idle
    over = w.raw_tacho(LEFT) - 360
    assert 0 <= over < most_deg  # it overshoots by what it still carries; braking, less
    assert abs(w.sim.state.wheel_radps[0]) < 0.01


def test_speed_regulation_holds_the_speed_against_a_weak_motor() -> None:
    unregulated, regulated = world(), world()
    for port in (LEFT, RIGHT):
        unregulated.firmware.set_output_state(port, 50, MODE_ON, Regulation.IDLE, 0, RUNNING, 0, 0)
        regulated.firmware.set_output_state(port, 50, MODE_ON | MODE_REGULATED,
                                            Regulation.SPEED, 0, RUNNING, 0, 0)
    run_for(unregulated, 2.0)
    run_for(regulated, 2.0)
    fast, slow = sorted(map(abs, unregulated.sim.state.wheel_radps), reverse=True)
    assert fast / slow > 1.1  # a duty cycle: the weak motor lags
    a, b = regulated.sim.state.wheel_radps
    assert abs(a - b) / a < 0.02  # regulated: the same speed


@pytest.mark.parametrize("turn,left_sign,right_sign", [(0, 1, 1), (100, 1, -1), (-100, -1, 1)])
def test_sync_keeps_the_wheels_in_step_by_the_turn_ratio(turn: int, left_sign: int,
                                                         right_sign: int) -> None:
    w = world()
    for port in (LEFT, RIGHT):
        w.firmware.set_output_state(port, 50, MODE_ON | MODE_BRAKE | MODE_REGULATED,
                                    Regulation.SYNC, turn, RUNNING, 720, 0.0)
    yaw0 = w.sim.state.yaw_rad
    run_for(w, 4.0)
    left, right = w.raw_tacho(LEFT), w.raw_tacho(RIGHT)
    assert left * left_sign > 700 and right * right_sign > 700
    assert abs(abs(left) - abs(right)) < 4  # in step, though one motor is 12 % weaker
    if turn == 0:
        assert abs(w.sim.state.yaw_rad - yaw0) < 0.02  # straight


@pytest.mark.parametrize("reset", [True, False])
def test_sync_keeps_step_by_the_block_counts_which_only_a_relative_reset_zeroes(
        reset: bool) -> None:
    """LEGO's firmware keeps a SYNC pair in step by the two motors' block counts, which a
    SET_OUTPUT_STATE leaves as they are: after a turn on the spot (the wheels 360 degrees
    apart), a synced straight of 360 makes up that difference unless both block counts were
    reset first (a relative RESET_MOTOR_POSITION, as the NXT backend sends)."""
    w = world()
    for port, deg in ((LEFT, -180), (RIGHT, 180)):  # a turn on the spot, speed-regulated
        w.firmware.set_output_state(port, 40 if deg > 0 else -40,
                                    MODE_ON | MODE_BRAKE | MODE_REGULATED, Regulation.SPEED, 0,
                                    RUNNING, abs(deg), w.raw_tacho(port))
    run_for(w, 2.0)
    if reset:
        for port in (LEFT, RIGHT):
            w.firmware.reset_block(port, w.raw_tacho(port))
    start = {port: w.raw_tacho(port) for port in (LEFT, RIGHT)}
    for port in (LEFT, RIGHT):
        w.firmware.set_output_state(port, 40, MODE_ON | MODE_BRAKE | MODE_REGULATED,
                                    Regulation.SYNC, 0, RUNNING, 360, w.raw_tacho(port))
    run_for(w, 3.0)
    moved = [w.raw_tacho(port) - start[port] for port in (LEFT, RIGHT)]
    if reset:
        assert all(o.run_state is RunState.IDLE for o in (w.firmware.outputs[p] for p in (LEFT, RIGHT)))
        assert abs(moved[0] - moved[1]) < 6 and min(moved) > 340, moved  # straight
    else:
        assert moved[0] - moved[1] > 100, moved  # the left made up the turn's difference


def test_ramp_up_starts_slow() -> None:
    w = world()
    w.firmware.set_output_state(LEFT, 80, MODE_ON | MODE_BRAKE, Regulation.IDLE, 0,
                                int(RunState.RAMP_UP), 720, 0.0)
    speeds = []
    while w.firmware.outputs[LEFT].run_state is not RunState.IDLE:
        run_for(w, 0.05)
        speeds.append((w.raw_tacho(LEFT), w.sim.state.wheel_radps[0]))
    early = next(v for t, v in speeds if t > 100)
    late = next(v for t, v in speeds if t > 600)
    assert early < 0.6 * late  # the power climbs over the limit


def test_the_sim_backend_drives_synced_straight_where_plain_power_curves() -> None:
    """drive_synced: the firmware keeps both wheels in step (SYNC), without a steering loop."""
    import math

    from common.mapfile import parse_map
    from common.simworld import SimParams
    from services.robot.sim_backend import SimBackend

    spec = parse_map("size: {rows: 9, cols: 3}\nstart: [1, 0]\ngoal: [1, 8]\n")
    params = SimParams(motor_gain_sd=0.0, wheel_radius_sd=0.0, slip_sd=0.0)  # only the gains differ

    def drive(synced: bool) -> tuple[float, float, SimBackend]:
        sim = SimBackend(spec, params, seed=3)
        sim.motor_gain = [1.06, 0.94]  # the left motor 12 % stronger than the right
        yaw0, tachos0 = sim.state.yaw_rad, sim.wheel_tachos_deg()
        if synced:
            sim.drive_synced(50)
        else:
            sim.set_wheel_power(50, 50)
        for _ in range(300):
            sim.tick(0.005)
        left, right = (t - t0 for t, t0 in zip(sim.wheel_tachos_deg(), tachos0))
        return math.degrees(sim.state.yaw_rad - yaw0), float(left - right), sim

    plain_deg, _, _ = drive(False)
    synced_deg, out_of_step, sim = drive(True)
    assert abs(plain_deg) > 10.0  # plain power: the stronger motor turns the robot
    assert abs(synced_deg) < 2.0 and abs(out_of_step) <= 6  # synced: in step, straight
    sim.set_wheel_power(0, 0)  # a plain command takes the wheels back from the firmware
    for _ in range(100):
        sim.tick(0.005)
    assert max(map(abs, sim.state.wheel_radps)) < 0.05


def test_an_i2c_read_asked_for_before_its_transaction_is_over_is_pending() -> None:
    """The firmware's I2C bus takes its time (the ultrasonic's distance ~7 ms): an LS_READ or
    LS_GET_STATUS that comes sooner gets "pending" (0x20), as on a real brick, so a client
    that sends its LS_READ right behind its LS_WRITE finds out; once it is over, the data."""
    w = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams().quiet(), seed=2),
                   RobotConfig())
    us = RobotConfig().ultrasonic - 1
    status = lambda reply: reply[2]  # noqa: E731
    w.execute(bytes((0x00, 0x05, us, 0x0B, 0x00)))  # SET_INPUT_MODE: low-speed 9V, raw
    asked = time.monotonic()
    assert status(w.execute(bytes((0x00, 0x0F, us, 2, 1, 0x02, 0x42)))) == 0  # LS_WRITE
    early = [w.execute(bytes((0x00, op, us))) for op in (0x0E, 0x10)]  # LS_GET_STATUS, LS_READ
    if time.monotonic() - asked < i2c_transaction_s(2, 1):  # the test itself was not held up
        assert [status(r) for r in early] == [STATUS_PENDING, STATUS_PENDING]
        # A second transaction while the first is on the bus is refused.
        assert status(w.execute(bytes((0x00, 0x0F, us, 2, 1, 0x02, 0x42)))) == STATUS_PENDING
    wait_for(lambda: status(w.execute(bytes((0x00, 0x0E, us)))) == 0, 2, 0.001,
             what="the transaction over")
    reply = w.execute(bytes((0x00, 0x10, us)))
    assert status(reply) == 0 and reply[3] == 1 and reply[4] == w.sim.sonar_cm()
    assert i2c_transaction_s(2, 1) == pytest.approx(0.007)


def test_a_telegram_is_run_with_the_world_as_it_was_when_it_arrived() -> None:
    """The world's thread waits at a telegram's arrival for it: run late (a loaded host's
    thread), it still reads the motors where they were then. Read at whatever time the
    thread got to them, a synced pair read one Bluetooth telegram apart differed by 17
    degrees on a loaded machine (twice the link's spacing)."""
    w = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams().quiet(), seed=2),
                   RobotConfig())
    step = w.sim.p.physics_step_s
    w.start()
    try:
        for port in (LEFT, RIGHT):
            w.execute(bytes((0x00, 0x04, port, 40, MODE_ON | MODE_REGULATED, int(Regulation.SPEED),
                             0, RUNNING, 0, 0, 0, 0)))
        first = time.monotonic() + 0.3  # at speed by then
        second = first + 0.03  # a Bluetooth telegram later
        t_first = w.sim_time_at(first)
        w.expect(first)
        w.expect(second)
        wait_for(lambda: time.monotonic() > second + 0.3, 5, 0.01, what="the runner 0.3 s late")
        tachos = []
        for port, at_s in ((LEFT, first), (RIGHT, second)):
            reply = w.execute(bytes((0x00, 0x06, port)), at_s)
            if port == LEFT:
                assert t_first - step <= w.sim.t_s <= t_first + step  # not 0.3 s on
            tachos.append(int.from_bytes(reply[13:17], "little", signed=True))
        assert tachos[0] > 20 and abs(tachos[1] - tachos[0]) < 15, tachos
        # Both run, the world goes on by itself.
        wait_for(lambda: w.sim.t_s > t_first + 0.5, 5, 0.01, what="the world on again")
    finally:
        w.stop()


def test_the_firmware_counts_the_lights_changes_by_itself() -> None:
    """A light sensor in EDGE mode: the brick counts each change between dark and bright
    (its own 45 % threshold, sampled every step), whatever the host reads meanwhile; a
    change within 0.1 s of the last one counted is not counted (a line crossed at speed
    counts once); RESET_INPUT_SCALED_VALUE sets the count to 0; BOOL mode says dark."""
    w = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams().quiet(), seed=2),
                   RobotConfig())
    light = RobotConfig().light - 1
    scaled = lambda: int.from_bytes(w.execute(bytes((0x00, 0x07, light)))[12:14],  # noqa: E731
                                    "little", signed=True)
    w.execute(bytes((0x80, 0x05, light, 0x05, 0x40)))  # SET_INPUT_MODE: light active, EDGE
    run_for(w, 0.05)
    assert scaled() == 1  # the first sample: dark, after the firmware's bright at start
    w.execute(bytes((0x80, 0x08, light)))  # RESET_INPUT_SCALED_VALUE
    assert scaled() == 0

    def drive(power: int, seconds: float) -> None:
        for port in (LEFT, RIGHT):
            w.firmware.set_output_state(port, power, MODE_ON | MODE_REGULATED,
                                        Regulation.SPEED, 0, RUNNING, 0, w.raw_tacho(port))
        run_for(w, seconds)

    y0 = w.sim.state.y_m
    drive(40, 1.0)  # ~0.17 m/s: over the line ahead (8 cm) in ~0.13 s, and on to green
    assert 0.12 < w.sim.state.y_m - y0 < 0.25 and w.sim.light_level() < 40
    assert scaled() == 2  # on, and off again
    drive(100, 0.9)  # ~0.4 m/s: over the next line in ~0.05 s, its far edge within 0.1 s
    assert w.sim.state.y_m - y0 > 0.40 and w.sim.light_level() < 40
    assert scaled() == 3
    w.execute(bytes((0x80, 0x05, light, 0x05, 0x20)))  # BOOL
    assert scaled() == 1  # dark: green
