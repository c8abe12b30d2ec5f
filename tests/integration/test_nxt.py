"""The real-NXT code path without hardware: nxt-python's own classes against the virtual brick.

The brick is emulated at the byte level behind nxt-python's socket backend
(pinned, config files off); nothing inside nxt-python or our backend is
mocked.
"""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import statistics
import subprocess
import threading
from dataclasses import replace
from pathlib import Path
from typing import Callable, Iterator

import pytest

from common.bus import Inbox, SessionOptions, open_bus
from common.cells import Heading
from common.keys import Keys
from common.mapfile import MapSpec, load_map, parse_map
from common.messages import NavError, NavReply, Odom, RobotStatus
from common.procs import free_port, gridnav_command, spawn, stop, wait_for
from common.robot_config import RobotConfig, load_robot_config
from common.simworld import SimParams, Simulator
from services.robot.drive import run
from services.robot.hardware import Reading
from services.robot.motion_params import MotionParams
from services.robot.nxt_backend import BrickLost, NxtHardware, socket_connector
from services.robot.primitives import Motion, wrap_rad
from services.virtual_brick.brick_world import BrickWorld
from services.virtual_brick.links import LINKS, LinkProfile
from services.virtual_brick.local import LocalBrick
from tests.support.nav import letters, nav_payload

REPO = Path(__file__).resolve().parents[2]
SEED_MAP = load_map(REPO / "config/mappa.yaml")
CORRIDOR = parse_map("size: {rows: 2, cols: 8}\nstart: [0, 0]\ngoal: [7, 0]\n")


def _brick(port: int = 0, seed: int = 1, left_running: int = 0, spec: MapSpec = SEED_MAP,
           params: SimParams = SimParams()) -> LocalBrick:
    """A virtual brick in this process, on a free port."""
    world = BrickWorld(Simulator(spec, params, seed=seed), RobotConfig())
    if left_running:  # a brick whose left motor still runs from before
        world.firmware.set_output_state(1, left_running, 0x01, 0, 0, 0x20, 0, 0.0)
    return LocalBrick(world=world, port=port)


@pytest.fixture
def brick() -> Iterator[LocalBrick]:
    b = _brick()
    yield b
    b.close()


def _echoes(read: Callable[[], int], n: int = 5, every_s: float = 0.01) -> list[int]:
    """Read the sonar until ``n`` echoes came back; the world drops about 2 % of them (255).

    Returns the echoes; fails if the misses outnumber them, as one bad reading
    is normal for an NXT ultrasonic sensor but a run of them is not.
    """
    readings: list[int] = []

    def enough() -> bool:
        readings.append(read())
        return sum(r < 255 for r in readings) >= n

    wait_for(enough, 10, every_s, what=f"{n} sonar echoes")
    echoes = [r for r in readings if r < 255]
    assert len(readings) - len(echoes) < len(echoes), readings
    return echoes


def _told_to_stop(world: BrickWorld) -> bool:
    """Every motor port set to no power (braking or floating), as the firmware holds it."""
    return all(o.power == 0 or not o.driven for o in world.firmware.outputs)


def _still(world: BrickWorld) -> bool:
    """Told to stop, and the wheels and the mount have come to rest."""
    s = world.sim.state
    return _told_to_stop(world) and max(map(abs, s.wheel_radps)) < 0.05 and \
        abs(s.mount_motor_radps) < 0.05


def _telegrams(world: BrickWorld) -> list[bytes]:
    """Every telegram ``world`` runs from now on, in order (a list that grows)."""
    seen: list[bytes] = []
    execute = world.execute

    def recorded(telegram: bytes, at_s: float | None = None) -> bytes:
        seen.append(telegram)
        return execute(telegram, at_s)

    world.execute = recorded  # type: ignore[method-assign]
    return seen


def _fresh(hw: NxtHardware, read: Callable, since_s: float) -> Reading:
    """A reading asked for at ``since_s`` or later, as a primitive waits for one."""
    box: list[Reading] = []

    def came() -> bool:
        reading = read(since_s)
        if reading is not None:
            box.append(reading)
        return bool(box)

    wait_for(came, 10, 0.005, what="a fresh reading")
    return box[0]


def _find(port: int):
    import nxt.locator

    return nxt.locator.find(backends=["socket"], config=None, server_host="127.0.0.1",
                            server_port=port, name="gridnav-vnxt")


def test_plain_nxt_python_reads_the_virtual_world(brick: LocalBrick) -> None:
    import nxt.motor
    import nxt.sensor
    import nxt.sensor.generic

    b = _find(brick.port)  # the name filter makes nxt-python ask for the device info
    try:
        assert b.get_firmware_version() == ((1, 124), (1, 31))
        assert b.keep_alive() > 0
        us = nxt.sensor.generic.Ultrasonic(b, nxt.sensor.Port.S4)
        assert us.get_sensor_info().product_id == "LEGO"
        assert us.get_measurement_units() == "10E-2m"  # overlapping registers, read apart
        # facing north at (5, 2): the cone at (5, 3)
        assert all(21 <= cm <= 29 for cm in _echoes(us.get_distance))
        light = nxt.sensor.generic.Light(b, nxt.sensor.Port.S3)  # invalid at first: retried
        assert 300 <= light.get_lightness() <= 420  # green, ~35 %
        left = b.get_motor(nxt.motor.Port.B)
        start = left.get_tacho().tacho_count
        left.run(60)
        wait_for(lambda: left.get_tacho().tacho_count > start + 90, 10, what="the tacho to move")
        left.brake()
        assert brick.world.sim.state.tacho_deg[0] > 90  # it was the world's left wheel
        left.reset_position(relative=True)
        assert abs(left.get_tacho().block_tacho_count) < 5
        # A new goal (a tacho limit) restarts the internal count, as the firmware does; the
        # rotation count runs on from the start.
        wait_for(lambda: _still(brick.world), 5, what="the wheel at rest")
        before = left.get_tacho()
        b.set_output_state(nxt.motor.Port.B, 40, nxt.motor.Mode.ON | nxt.motor.Mode.BRAKE |
                           nxt.motor.Mode.REGULATED, nxt.motor.RegulationMode.SPEED, 0,
                           nxt.motor.RunState.RUNNING, 90)
        wait_for(lambda: _still(brick.world) and
                 left.get_tacho().rotation_count >= before.rotation_count + 90, 10,
                 what="the tacho-limited move done")
        after = left.get_tacho()
        turned = after.rotation_count - before.rotation_count
        assert 90 <= turned < 130 and abs(after.tacho_count - turned) <= 1
        assert abs(after.rotation_count - brick.world.sim.state.tacho_deg[0]) <= 1
    finally:
        b.close()


def test_stream_splitting_and_unknown_opcodes(brick: LocalBrick) -> None:
    with socket.create_connection(("127.0.0.1", brick.port), timeout=5) as s:
        s.sendall(b"\x98")
        assert s.recv(16) == b"usb"
        # A no-reply SET_OUTPUT_STATE and a GET_OUTPUT_STATE in one segment.
        set_b = struct.pack("<BBBbBBbBI", 0x80, 0x04, 1, 40, 1, 0, 0, 0x20, 0)
        s.sendall(set_b + bytes((0x00, 0x06, 1)))
        reply = s.recv(64)
        assert reply[:3] == bytes((0x02, 0x06, 0x00)) and struct.unpack("<b", reply[4:5])[0] == 40
        s.sendall(bytes((0x00, 0x77)))
        assert s.recv(16) == bytes((0x02, 0x77, 0xBE))
        s.sendall(bytes((0x00, 0x06, 9)))  # no port 9
        assert s.recv(16)[:3] == bytes((0x02, 0x06, 0xC0))
        s.sendall(b"\x99")


def test_backend_through_nxt_python(brick: LocalBrick) -> None:
    hw = NxtHardware(socket_connector(f"127.0.0.1:{brick.port}"), RobotConfig(),
                     connect_timeout_s=10)
    try:
        hw.open()
        assert hw.link == "connected"
        sim = brick.world.sim
        asked = hw.now()
        light = _fresh(hw, hw.light_since, asked)
        assert light.asked_s >= asked and light.t_s >= light.asked_s  # asked for, then taken
        assert abs(light.value - sim.light_level()) <= 4
        true_cm = round(sim.sonar_true_cm(sim.state.x_m, sim.state.y_m, sim.state.yaw_rad))
        assert all(abs(cm - true_cm) <= 4
                   for cm in _echoes(lambda: _fresh(hw, hw.sonar_since, hw.now()).value))
        hw.set_wheel_power(50, 50)
        wait_for(lambda: min(hw.wheel_tachos_deg()) > 120, 10, what="the wheels to turn")
        hw.stop_all()
        wait_for(lambda: _still(brick.world), 5, what="the motors to stop")
        assert sim.state.y_m > 0.75 + 0.02  # power reached the world: it drove north
        hw.set_mount_power(40)
        wait_for(lambda: hw.mount_tacho_deg() > 30, 10, what="the mount to turn")
    finally:
        hw.close()
    sim = brick.world.sim  # closing stops every motor (the telegrams may still be in flight)
    wait_for(lambda: _still(brick.world), 5, what="all motors off")


def _motion_on_a_brick(spec: MapSpec) -> tuple[LocalBrick, NxtHardware, Motion]:
    """The primitives on NxtHardware, driving an in-process virtual brick of ``spec`` (noise off)."""
    brick = _brick(spec=spec, params=SimParams().quiet())
    hw = NxtHardware(socket_connector(f"127.0.0.1:{brick.port}"), RobotConfig(),
                     connect_timeout_s=10)
    hw.open()
    motion = Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                    MotionParams())
    return brick, hw, motion


def _over_bluetooth(spec: MapSpec, config: RobotConfig | None = None,
                    link: LinkProfile = LINKS["bluetooth"],
                    **world: float) -> tuple[LocalBrick, NxtHardware]:
    """NxtHardware connected over the emulated Bluetooth link (or ``link``) to an in-process
    virtual brick of ``spec`` (noise off; ``config``: the robot's, default the stock one
    without the brick program, the host's own reads and commands, as a brick that cannot
    hold the program is driven: test_brick_program.py runs the program; ``world``: the
    Simulator's start pose)."""
    config = config or replace(RobotConfig(), edge_program="off")
    brick = LocalBrick(Simulator(spec, SimParams().quiet(), seed=1, **world), link=link,
                       config=config)
    hw = NxtHardware(socket_connector(brick.address), config, connect_timeout_s=10)
    try:
        hw.open()
    except BaseException:
        brick.close()
        raise
    return brick, hw


def _at_speed(hw: NxtHardware, power: int, sample: Callable[[], float]) -> list[float]:
    """A synced drive at ``power`` for 2.5 s: ``sample()`` each time new tachos come in after
    the first 0.5 s (at speed)."""
    hw.drive_synced(power)
    start = hw.now()
    samples: list[float] = []
    seen = hw.tacho_time_s()
    while hw.now() < start + 2.5:
        hw.tick(0.02)
        if hw.tacho_time_s() > seen and hw.now() > start + 0.5:
            seen = hw.tacho_time_s()
            samples.append(sample())
    return samples


def test_a_scan_reads_each_direction_afresh() -> None:
    """The mount passes north, where the only cone is, on its way from W to S: S is free.

    With the sonar's value cached while nobody asked, a second S, E, N, W scan
    reported S blocked at ~26 cm: the cone it had passed on the way.
    """
    spec = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [0, 0]\n"
                     "obstacles: [[2, 3]]\n")
    brick, hw, motion = _motion_on_a_brick(spec)
    try:
        for _ in range(2):
            scan = run(motion, motion.scan(settle_s=0.6, window_s=0.3))
            assert scan.ok and letters(scan.blocked) == {"S": False, "E": False, "N": True,
                                                         "W": False}, scan.range_cm
    finally:
        hw.close()
        brick.close()


@pytest.mark.parametrize("late_p", [LINKS["bluetooth"].late_p, 0.2])
def test_over_bluetooth_the_two_wheels_are_read_together(late_p: float) -> None:
    """The firmware keeps a synced pair in step; the tachos must show it while they turn.

    Read one after the other's reply (a Bluetooth round trip, ~0.12 s), the
    pair differed by ~35 degrees at 0.15 m/s: turns that were not there. And
    with the second's reply a quarter of a second late (one in fifty on
    Bluetooth, here one in five), placed by its arrival, by ~32 degrees.
    """
    brick, hw = _over_bluetooth(CORRIDOR, link=replace(LINKS["bluetooth"], late_p=late_p),
                                start_heading_rad=0.0)
    try:
        def gap() -> float:
            left, right = hw.wheel_tachos_deg()
            return right - left

        gaps = _at_speed(hw, 30, gap)
        assert len(gaps) >= 5 and hw.wheel_tachos_deg()[0] > 200, gaps  # it drove
        assert max(abs(g) for g in gaps) < 15, gaps
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_straight_run_shows_no_turn_that_is_not_there() -> None:
    """The two wheels' replies come one telegram apart (~30 ms): taken as read at one
    time, a synced pair at power 60 looked ~15 wheel degrees apart, a ~3.5 deg turn the
    robot's steering then made good (the Bluetooth walk ended runs up to 6 cm aside). Each
    is now carried to the pair's mean time; the gap the backend shows is the world's."""
    brick, hw = _over_bluetooth(CORRIDOR, start_heading_rad=0.0)
    world, cfg = brick.world, hw.cfg

    def error() -> float:
        left, right = hw.wheel_tachos_deg()
        with world.lock:  # synced: the true gap hardly changes within a read's age
            true = (world.raw_tacho(world.right) * cfg.right_sign -
                    world.raw_tacho(world.left) * cfg.left_sign) / cfg.wheel_ratio
        return (right - left) - true

    try:
        errors = _at_speed(hw, 60, error)
        assert len(errors) >= 5 and hw.wheel_tachos_deg()[0] > 400, errors  # it drove
        assert abs(sum(errors) / len(errors)) < 4.0, errors
    finally:
        hw.close()
        brick.close()


@pytest.mark.parametrize("pipelined", [False, True], ids=["one at a time", "batched"])
def test_a_tacho_read_held_up_after_its_reply_came_shows_no_turn(
        monkeypatch: pytest.MonkeyPatch, pipelined: bool) -> None:
    """The owner thread held up after a reply came in (a loaded machine: the suite's CI saw a
    wheel's odometry 27 deg back after a reconnect): the read was placed half the stall later
    than the brick made it, and the wheel, carried on to its pair's time, showed a turn that
    was not there (~15 deg with every third left read held 60 ms). A read is placed no later
    than the quickest round trip's share allows; over USB asked one request at a time, and
    in batches (a reply held up as it is taken off the link)."""
    import nxt.brick
    import nxt.motor

    brick = LocalBrick(Simulator(CORRIDOR, SimParams().quiet(), seed=1, start_heading_rad=0.0))
    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10,
                     pipelined=pipelined)
    world, cfg = brick.world, hw.cfg
    left = nxt.motor.Port[cfg.left_wheel]
    reads = [0]
    plain, more = nxt.brick.Brick.get_output_state, NxtHardware._more

    def held_up(self, port):
        state = plain(self, port)
        if port == left:
            reads[0] += 1
            if reads[0] % 3 == 0:
                threading.Event().wait(0.06)  # the owner descheduled: the fault, not a wait
        return state

    def taken_late(self, sock):
        more(self, sock)
        reads[0] += 1
        if reads[0] % 3 == 0:
            threading.Event().wait(0.06)

    if pipelined:
        monkeypatch.setattr(NxtHardware, "_more", taken_late)
    else:
        monkeypatch.setattr(nxt.brick.Brick, "get_output_state", held_up)

    def error() -> float:
        l, r = hw.wheel_tachos_deg()
        with world.lock:  # both at one speed: the true gap hardly changes within a read's age
            true = (world.raw_tacho(world.right) * cfg.right_sign -
                    world.raw_tacho(world.left) * cfg.left_sign) / cfg.wheel_ratio
        return (r - l) - true

    try:
        hw.open()
        assert hw.pipelined is pipelined
        errors = _at_speed(hw, 40, error)
        assert len(errors) >= 10 and reads[0] >= 30, (len(errors), reads)
        # 4-5 deg with the holds; 12-15 before reads were placed no later than their share of
        # the quickest round trip. A loaded CI machine's own hold-ups added one of 8.0 once.
        assert max(map(abs, errors)) < 10.0, errors
    finally:
        hw.close()
        brick.close()


def test_batched_tachos_are_placed_when_the_brick_read_them() -> None:
    """A batch left on its way is read a cycle after it went out; over a quick link its
    replies are long in by then. Placed by when they were taken off the link, a batch
    looked read as late as the owner came back to it: ~18 ms after a cycle of its own,
    ~1 ms after one woken early (every new wheel power wakes it). Two reads ~20 ms apart
    looked 1-3 ms apart, odometry's rate was thousands of deg/s for a moment, and a turn
    that took it for its coasting stopped 30-110 deg short. With cycles alternately long
    and short, at speed, reads are placed within 5 ms of when the brick ran them (the
    measure `bench/turns.py` prints: the world's own record of each read): 1.1-1.7 ms at
    worst on a quiet machine. Under two CPU burners a few of ~200 were 5-5.3 ms off, a
    thread held up on either side of the measure; placed by when they were taken off the
    link, half of them were over 5 ms off, up to 20 ms."""
    from bench.turns import placement

    errors = [round(e, 1) for e in placement("ideal")]
    assert len(errors) >= 50, len(errors)
    off = [e for e in errors if abs(e) >= 5.0]
    assert len(off) <= 0.05 * len(errors), (len(off), len(errors), sorted(errors, key=abs)[-10:])
    assert statistics.median(map(abs, errors)) < 1.0, sorted(errors, key=abs)[-10:]


def test_over_a_link_a_turns_fine_phase_is_one_move_the_brick_stops() -> None:
    """Tachos 20 ms apart (a batch's round trip at the owner's 50 Hz, on any link): a fine
    turn steered by them moved ~4 deg a try against its 0.8 deg threshold, and went from
    side to side, up to eight tries. The fine phase is a tacho-limited move instead: each
    turn's left wheel changes direction at most twice, and ends where it was sent."""
    brick, hw, motion = _motion_on_a_brick(CORRIDOR)
    telegrams = _telegrams(brick.world)
    left = brick.world.left
    try:
        wait_for(lambda: hw.tacho_interval_s() > 0.015, 5, 0.01, what="the link's pace")
        for heading in (Heading.E, Heading.S, Heading.W, Heading.N, Heading.W, Heading.E) * 2:
            first = len(telegrams)
            assert run(motion, motion.rotate(heading)).ok
            powers = [struct.unpack("<b", t[3:4])[0] for t in telegrams[first:]
                      if t[1] == 0x04 and t[2] in (left, 0xFF)]  # SET_OUTPUT_STATE
            signs = [p > 0 for p in powers if p]
            changes = sum(a != b for a, b in zip(signs, signs[1:]))
            assert changes <= 2, (heading, powers)
            with brick.world.lock:
                yaw = brick.world.sim.state.yaw_rad
            assert abs(math.degrees(wrap_rad(heading.yaw_rad - yaw))) < 2.5, (heading, yaw)
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_the_axles_swing_in_a_turn_on_the_spot_is_seen() -> None:
    """The brick is told to move each wheel one telegram (~30 ms) after the other, so in a
    turn on the spot one wheel starts and stops before the other and the axle swings. Read
    in the same order, the counts as read looked alike: each half turn moved the axle
    ~0.75 cm that the estimate never saw (-0.1 cm), and runs up and down a column drifted
    3-4 cm across it. The counts are now carried to one time in turns too."""
    spec = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n")
    brick, hw = _over_bluetooth(spec)
    world = brick.world
    try:
        m = Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                   MotionParams())

        def axle() -> tuple[float, float]:
            with world.lock:
                return world.sim.state.x_m, world.sim.state.y_m

        w0, e0 = axle(), (m.est.x_m, m.est.y_m)
        for heading in (Heading.S, Heading.N):
            assert run(m, m.rotate(heading)).ok
        assert run(m, m.hold(0.5)).ok
        w1, e1 = axle(), (m.est.x_m, m.est.y_m)
        swung = math.hypot(w1[0] - w0[0], w1[1] - w0[1])
        assert swung > 0.005, swung  # what the brick's timing does (each half turn ~0.75 cm)
        unseen = math.hypot((w1[0] - w0[0]) - (e1[0] - e0[0]), (w1[1] - w0[1]) - (e1[1] - e0[1]))
        assert unseen < 0.4 * swung, (swung, unseen)
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_synced_drive_with_one_motor_mounted_the_other_way_drives() -> None:
    """With ``right_sign: -1`` the firmware's SYNC would keep two counts that run opposite
    together: the robot crept ~30 wheel degrees in 2.5 s at power 60. Each wheel's speed is
    regulated instead, and it drives straight."""
    brick, hw = _over_bluetooth(CORRIDOR, replace(RobotConfig(), right_sign=-1),
                                start_heading_rad=0.0)
    world = brick.world.sim
    try:
        hw.drive_synced(60)
        start = hw.now()
        while hw.now() < start + 2.0:
            hw.tick(0.02)
        left, right = hw.wheel_tachos_deg()
        assert left > 400 and right > 400, (left, right)
        with brick.world.lock:
            assert abs(math.degrees(world.state.yaw_rad)) < 5.0, world.state.yaw_rad
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_run_begun_again_at_once_is_sent_anew() -> None:
    """The brick braked a synced run by itself (as the program does at a line), and the host,
    told to stop and then to run again before its next cycle, had the same command as sent
    last: it sent nothing, and the robot stood still. A run begun anew goes out."""
    from common.simworld.firmware import MODE_BRAKE, MODE_ON, RunState

    brick, hw = _over_bluetooth(CORRIDOR, start_heading_rad=0.0)
    world = brick.world
    try:
        hw.drive_synced(60)
        wait_for(lambda: hw.wheel_tachos_deg()[0] > 100, 5.0, what="the run under way")
        with world.lock:  # what the program does at a crossing: both wheels braked
            for port in (world.left, world.right):
                world.set_output(port, 0, MODE_ON | MODE_BRAKE, 0, 0, int(RunState.RUNNING), 0)
        wait_for(lambda: abs(world.raw_speed(world.left)) < 0.1, 5.0, what="the wheels braked")
        hw.set_wheel_power(0, 0)
        hw.drive_synced(60)  # no cycle of the owner in between
        braked = hw.wheel_tachos_deg()[0]
        wait_for(lambda: hw.wheel_tachos_deg()[0] > braked + 100, 5.0,
                 what="the wheels running again")
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_light_search_asks_again_before_the_replies_are_in() -> None:
    """A Bluetooth telegram holds the link ~30 ms, a round trip is ~4 of them: a search that
    asked only once the last replies were in got a reading every round trip (a light and two
    tachos, at least 0.16 s; a light alone every other time, 0.15 s on average). With the
    next batch on its way meanwhile they come faster, each still asked for after the one
    before and read after it was asked for."""
    brick, hw = _over_bluetooth(parse_map("size: {rows: 3, cols: 3}\nstart: [1, 1]\n"
                                          "goal: [2, 2]\n"))
    ahead: list[int] = []
    batch = hw._batch

    def watched(*args, **kwargs):
        answered = batch(*args, **kwargs)
        ahead.append(len(hw._inflight))
        return answered

    hw._batch = watched  # type: ignore[method-assign]
    try:
        readings: list[Reading] = []
        start = asked = hw.now()

        def three_seconds_of_readings() -> bool:
            nonlocal asked
            reading = hw.light_since(asked)
            if reading is not None:
                readings.append(reading)
                asked = reading.asked_s + 1e-9
            return hw.now() > start + 3.0

        wait_for(three_seconds_of_readings, 10, 0.02, what="a search's readings")
        assert max(ahead) >= 1  # a batch was left on its way while the last was read
        assert all(b.asked_s > a.asked_s for a, b in zip(readings, readings[1:]))
        assert all(r.asked_s <= r.t_s <= hw.now() for r in readings)
        # Now and then a Bluetooth reply comes a quarter of a second late, and three of them
        # in three seconds cost as many readings as the overlap gains: the gaps that waited
        # for none (without the overlap 0.15 s on average, with it 0.09).
        gaps = [b.asked_s - a.asked_s for a, b in zip(readings, readings[1:])]
        prompt = [g for g in gaps if g <= 0.2]
        assert len(prompt) >= 15 and sum(prompt) / len(prompt) < 0.12, gaps
    finally:
        hw.close()
        brick.close()


def test_a_brick_that_answers_requests_sent_together_out_of_turn_is_asked_one_at_a_time() -> None:
    """As the brick connects the backend sends every motor's state request at once: a brick
    that answers them out of turn (here: its first two replies swapped) is reconnected and
    asked one request at a time from then on, and its tachos still come; one that answers
    in turn (the virtual brick over USB) has its reads batched."""
    brick = LocalBrick(Simulator(CORRIDOR, SimParams().quiet(), seed=1, start_heading_rad=0.0),
                       link="usb")
    plain = socket_connector(brick.address)
    calls = [0]

    def swapping() -> object:
        b = plain()
        calls[0] += 1
        if calls[0] == 1:
            send, recv, burst = b._sock.send, b._sock.recv, [0]

            def counted(data: bytes) -> None:
                burst[0] += data[:2] == bytes((0x00, 0x06))  # GET_OUTPUT_STATE
                send(data)

            def swapped() -> bytes:  # the first two replies to requests sent together
                if burst[0] < 2:
                    burst[0] = 0
                    return recv()
                held = b""
                while len(held) < 50:  # two GET_OUTPUT_STATE replies
                    held += recv()
                b._sock.send, b._sock.recv = send, recv
                return held[25:50] + held[:25] + held[50:]
            b._sock.send, b._sock.recv = counted, swapped
        return b

    hw = NxtHardware(swapping, RobotConfig(), connect_timeout_s=10)
    batched = NxtHardware(plain, RobotConfig(), connect_timeout_s=10)
    try:
        hw.open()
        assert calls[0] == 2 and hw.pipelined is False and hw.connects == 1
        hw.set_wheel_power(40, 40)
        wait_for(lambda: min(hw.wheel_tachos_deg()) > 90, 10, what="the wheels' tachos")
        hw.close()
        batched.open()
        assert batched.pipelined is True
    finally:
        hw.close()
        batched.close()
        brick.close()


def test_a_batched_read_that_times_out_turns_batching_off(monkeypatch: pytest.MonkeyPatch) -> None:
    """A brick that passed the check but then leaves a reply to requests sent together
    unanswered (over USB pyusb's read times out after a second): the link is lost once, and
    from the reconnect on the brick is asked one request at a time, its tachos still coming."""
    import usb.core

    brick = LocalBrick(Simulator(CORRIDOR, SimParams().quiet(), seed=1, start_heading_rad=0.0),
                       link="usb")
    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10)
    more, calls = NxtHardware._more, [0]

    def dropped(self, sock) -> None:
        calls[0] += 1
        if calls[0] == 50:
            raise usb.core.USBTimeoutError("Operation timed out")
        more(self, sock)

    monkeypatch.setattr(NxtHardware, "_more", dropped)
    try:
        hw.open()
        assert hw.pipelined is True
        wait_for(lambda: hw.connects == 2, 10, what="the reconnect after the timeout")
        assert hw.pipelined is False
        hw.set_wheel_power(40, 40)
        wait_for(lambda: min(hw.wheel_tachos_deg()) > 90, 10, what="the wheels' tachos")
    finally:
        hw.close()
        brick.close()


@pytest.mark.parametrize("link", ["usb", "bluetooth"])
def test_the_wheels_odometry_runs_on_across_firmware_moves(link: str) -> None:
    """The firmware restarts a motor's internal tacho count at each new goal (a tacho limit):
    odometry counts on across firmware moves, as the world's wheels turned (read by the
    internal count, it lost each move before the last)."""
    brick, hw = _over_bluetooth(CORRIDOR, link=LINKS[link], start_heading_rad=0.0)
    sim = brick.world.sim
    try:
        for left, right in ((360, 360), (-90, 90), (180, 180)):
            hw.move_wheels(left, right, 40)
            wait_for(lambda: not hw.wheels_moving(), 10, 0.005, what="the move done")
        wait_for(lambda: _still(brick.world), 5, what="the wheels at rest")
        with brick.world.lock:
            true = list(sim.state.tacho_deg)
        wait_for(lambda: all(abs(a - b) <= 2 for a, b in zip(hw.wheel_tachos_deg(), true)), 5,
                 0.005, what=f"the odometry's tachos {hw.wheel_tachos_deg()} at the world's {true}")
        assert true[0] > 360 + 180 - 90
    finally:
        hw.close()
        brick.close()


@pytest.mark.parametrize("reset", [True, False])
def test_over_bluetooth_a_synced_straight_after_a_turn_goes_straight(
        reset: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """The firmware keeps a SYNC pair in step by their block counts, which only a relative
    RESET_MOTOR_POSITION zeroes: the backend resets both before a synced move or run, and a
    straight after a turn on the spot goes straight. Without the reset the brick made up the
    turn's difference first: the robot turned back, and the move never ended."""
    import services.robot.nxt_backend as backend

    if not reset:
        monkeypatch.setattr(backend, "_reset_blocks", lambda brick, ports: None)
    brick, hw = _over_bluetooth(CORRIDOR, start_heading_rad=0.0)
    sim = brick.world.sim
    try:
        hw.move_wheels(-180, 180, 40)
        wait_for(lambda: not hw.wheels_moving(), 10, 0.005, what="the turn done")
        wait_for(lambda: _still(brick.world), 5, what="the wheels at rest")
        with brick.world.lock:
            yaw0, tachos0 = sim.state.yaw_rad, list(sim.state.tacho_deg)
        hw.move_wheels(360, 360, 40)
        try:
            wait_for(lambda: not hw.wheels_moving(), 5, 0.005, what="the straight done")
            done = True
        except TimeoutError:
            if reset:
                raise
            done = False
        with brick.world.lock:
            turned = math.degrees(sim.state.yaw_rad - yaw0)
            moved = [a - b for a, b in zip(sim.state.tacho_deg, tachos0)]
        if reset:
            assert abs(turned) < 3.0 and abs(moved[0] - moved[1]) < 8, (turned, moved)
        else:
            assert not done or abs(turned) > 10.0, (turned, moved)
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_move_is_done_when_a_state_asked_after_it_says_so() -> None:
    """Motor states asked for before a move's telegrams and read after them (a batch on its
    way) show the wheels idle: that is not the move done."""
    brick, hw = _over_bluetooth(CORRIDOR, start_heading_rad=0.0)
    sim = brick.world.sim
    try:
        for _ in range(2):  # after the first, the brick says idle (its limit reached)
            wait_for(lambda: hw._inflight, 5, 0.005, what="a batch on its way")
            with brick.world.lock:
                x0 = sim.state.x_m
            hw.move_wheels(360, 360, 40)
            wait_for(lambda: not hw.wheels_moving(), 10, 0.005, what="the move done")
            with brick.world.lock:
                driven = sim.state.x_m - x0
            # One wheel turn (2 pi r) less what the firmware's stop may leave, not a start.
            assert driven > 0.8 * 2 * math.pi * MotionParams().wheel_radius_m, driven
    finally:
        hw.close()
        brick.close()


def test_over_bluetooth_a_stop_goes_out_before_a_sonar_reading() -> None:
    """A sonar reading holds a Bluetooth link for a round trip (nxt-python's way, three,
    ~0.35 s): a stop asked for while a cycle reads the tachos went out only after it, and a
    robot stopping on a line to square on it drove off the line meanwhile."""
    brick, hw = _over_bluetooth(CORRIDOR, start_heading_rad=0.0)
    order: list[tuple[int, int, int]] = []  # opcode, port, power, from the stop on
    armed = threading.Event()
    execute = brick.world.execute

    def recorded(telegram: bytes, at_s: float | None = None) -> bytes:
        if len(telegram) >= 4 and armed.is_set():
            order.append((telegram[1], telegram[2], struct.unpack("b", telegram[3:4])[0]))
        return execute(telegram, at_s)

    brick.world.execute = recorded  # type: ignore[method-assign]
    batch = hw._batch
    asked: list[float] = []

    def mid_cycle(*args, **kwargs):
        answered = batch(*args, **kwargs)
        if armed.is_set() and not asked:  # as a primitive would: stop, and ask the sonar
            hw.set_wheel_power(0, 0)
            asked.append(hw.now())
            hw.sonar_since(asked[0])
        return answered

    hw._batch = mid_cycle  # type: ignore[method-assign]
    try:
        hw.set_wheel_power(30, 30)
        wait_for(lambda: max(map(abs, hw.wheel_tachos_deg())) > 90, 10, 0.005, what="driving")
        armed.set()
        wait_for(lambda: asked, 10, 0.005, what="the stop and the sonar asked for mid-cycle")
        _fresh(hw, hw.sonar_since, asked[0])
        wheels = {"ABC".index(RobotConfig().left_wheel), "ABC".index(RobotConfig().right_wheel)}
        sonar = next(i for i, (op, _, _) in enumerate(order) if op == 0x0F)  # its LS_WRITE
        stopped = {port for op, port, power in order[:sonar] if op == 0x04 and power == 0}
        assert stopped >= wheels, order
    finally:
        hw.close()
        brick.close()


CONE_AHEAD = parse_map("size: {rows: 1, cols: 4}\nstart: [0, 0]\ngoal: [3, 0]\n"
                       "obstacles: [[2, 0]]\n")


def _sonar_over_bluetooth(n: int) -> tuple[list[Reading], list[int], list[int]]:
    """``n`` sonar readings over Bluetooth, facing a cone, each asked for after the last one's
    ask (as a look takes them); the world's own distance at the end; every telegram's opcode."""
    brick, hw = _over_bluetooth(CONE_AHEAD, start_heading_rad=0.0)
    sent = _telegrams(brick.world)
    readings: list[Reading] = []
    try:
        since = hw.now()
        for _ in range(n):
            readings.append(_fresh(hw, hw.sonar_since, since))
            since = readings[-1].asked_s + 1e-9
        with brick.world.lock:
            truth = [brick.world.sim.sonar_cm() for _ in range(3)]
    finally:
        hw.close()
        brick.close()
    return readings, truth, [t[1] for t in sent]


def test_over_bluetooth_a_sonar_reading_is_one_round_trip() -> None:
    """nxt-python reads the sonar in three round trips (LS_WRITE, LS_GET_STATUS, LS_READ), over
    Bluetooth ~0.4 s, while the tachos wait: a scan's three readings a direction took ~1.3 s.
    The LS_WRITE and the LS_READ ride in one batch instead, the bus done between them; each
    reading is the world's distance, and each was asked for before it was taken."""
    readings, truth, opcodes = _sonar_over_bluetooth(6)
    assert all(r.value in truth for r in readings), (readings, truth)
    assert all(r.asked_s <= r.t_s for r in readings)
    assert 0x0E not in opcodes  # no LS_GET_STATUS: the LS_READ came after the bus was done
    writes, reads = opcodes.count(0x0F), opcodes.count(0x10)
    assert 6 <= writes == reads <= 12, (writes, reads)  # one each a reading (a few on their way)


def test_over_bluetooth_a_sonar_read_that_comes_before_the_bus_is_done_waits_for_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A bus slower than the link (here 0.3 s a transaction): the batch's LS_READ is told
    "pending", and the backend asks the brick until the transaction is over, then reads it."""
    monkeypatch.setattr("services.virtual_brick.brick_world.I2C_SETUP_S", 0.3)
    readings, truth, opcodes = _sonar_over_bluetooth(3)
    assert all(r.value in truth for r in readings), (readings, truth)
    assert opcodes.count(0x0E) >= 3  # it waited for each,
    assert opcodes.count(0x10) == 2 * opcodes.count(0x0F)  # and read each again once over


def test_over_bluetooth_the_sonar_read_at_rest_keeps_reading_a_turning_mount() -> None:
    """At rest the sonar's batches leave the wheels' tachos out (two telegrams each way),
    but not a mount that turns (its firmware move's end, and where the sonar points)."""
    brick, hw = _over_bluetooth(CONE_AHEAD, start_heading_rad=0.0)
    mount = "ABC".index(hw.cfg.sonar_mount)
    sent = _telegrams(brick.world)
    try:
        since = hw.now()
        for _ in range(3):  # at rest: the wheels read, still, and then left out
            since = _fresh(hw, hw.sonar_since, since).asked_s + 1e-9
        start = len(sent)
        read_at = hw.tacho_time_s()
        hw.move_mount(-360.0, 20)
        wait_for(lambda: hw.mount_moving(), 5, 0.005, what="the mount's move under way")
        times = []
        while hw.mount_moving():
            since = _fresh(hw, hw.sonar_since, since).asked_s + 1e-9
            times.append(hw.tacho_time_s())
        during = sent[start:]
        # A batch of the mount alone leaves the wheels' read time as it was (it had set it
        # to 0: a pose history at the clock's start, odometry's time going back).
        assert min(times) >= read_at, (read_at, min(times))
        writes = sum(1 for t in during if t[1] == 0x0F)
        mount_reads = sum(1 for t in during if t[1] == 0x06 and t[2] == mount)
        # Every batch but one already on its way when the move was asked for.
        assert writes >= 3 and mount_reads >= writes - 1, (writes, mount_reads)
    finally:
        hw.close()
        brick.close()


def test_over_usb_a_mount_the_primitives_turn_is_read_every_other_cycle() -> None:
    """The mount's tacho is a third request of a cycle, over USB a third round trip: while the
    primitives' loop turned the mount to its next look, the wheels' tachos came half as often
    again, and a turn or a run then was judged by that pace. The wheels are read every
    cycle, the mount every other one; a firmware move of the mount every cycle (its end)."""
    brick = LocalBrick(Simulator(CORRIDOR, SimParams().quiet(), seed=1), link="usb")
    sent = _telegrams(brick.world)

    def reads() -> list[int]:  # the port of each GET_OUTPUT_STATE
        return [t[2] for t in sent if t[1] == 0x06]

    hw = NxtHardware(socket_connector(brick.address), RobotConfig(), connect_timeout_s=10)
    left, mount = "ABC".index(hw.cfg.left_wheel), "ABC".index(hw.cfg.sonar_mount)
    try:
        hw.open()

        def counted(move: Callable[[], None]) -> tuple[int, int]:
            move()
            start = len(reads())
            wait_for(lambda: reads()[start:].count(left) >= 40, 20, 0.005, what="40 wheel reads")
            taken = reads()[start:]
            return taken.count(left), taken.count(mount)

        wheel, turning = counted(lambda: hw.set_mount_power(15))
        assert 0.35 * wheel <= turning <= 0.65 * wheel, (wheel, turning)
        assert hw.mount_tacho_deg() != 0  # and it follows the mount
        hw.set_mount_power(0)
        wheel, moving = counted(lambda: hw.move_mount(-720.0, 10))
        assert moving >= 0.9 * wheel, (wheel, moving)
    finally:
        hw.close()
        brick.close()


def test_a_reading_is_taken_after_it_is_asked_for() -> None:
    """After a pause, the light reads the floor under it now, not the line it last saw.

    With the value cached while nobody asked, an advance after a pause began
    with the white of the line it had stopped on, and ended ~7 cm short.
    """
    spec = parse_map("size: {rows: 3, cols: 3}\nstart: [1, 1]\ngoal: [2, 2]\n")
    brick, hw, motion = _motion_on_a_brick(spec)
    sim = brick.world.sim
    try:
        with brick.world.lock:  # the sensor (7 cm ahead of the axle) on the line y = 0.6 m
            sim.state.y_m = 0.6 - sim.p.light_offset_m
        white = _fresh(hw, hw.light_since, hw.now())
        assert white.value >= 55
        paused = hw.now()
        wait_for(lambda: hw.now() > paused + 1.0, 5, what="a second nobody asks")
        with brick.world.lock:  # then the robot moves: green under the sensor
            sim.state.y_m = 0.45
        asked = hw.now()
        green = _fresh(hw, hw.light_since, asked)
        assert green.asked_s >= asked and green.value <= 40, green
    finally:
        hw.close()
        brick.close()


def test_a_lost_brick_stops_the_command_and_a_restarted_one_is_picked_up() -> None:
    first = _brick()
    port = first.port
    hw = NxtHardware(socket_connector(f"127.0.0.1:{port}"), RobotConfig(), connect_timeout_s=10)
    second = None
    try:
        hw.open()
        hw.set_wheel_power(40, 40)
        wait_for(lambda: min(hw.wheel_tachos_deg()) > 60, 10, what="the wheels to turn")
        before = hw.wheel_tachos_deg()
        first.close()  # the brick dies mid-move
        wait_for(lambda: hw.link == "lost", 10, what="the loss to be noticed")
        with pytest.raises(BrickLost):
            hw.tick(0.02)
        second = _brick(port=port, left_running=70)  # back on the same port, still driving
        wait_for(lambda: hw.link == "connected", 15, what="the reconnect")
        wait_for(lambda: _told_to_stop(second.world), 5,
                 what="the motors stopped on reconnect")
        assert hw.connects == 2
        for _ in range(15):  # several owner cycles later: nothing from before is resumed
            hw.tick(0.02)
        assert _still(second.world)
        after = hw.wheel_tachos_deg()
        assert min(a - b for a, b in zip(after, before)) > -5  # odometry went on, no jump back
        hw.tick(0.02)  # no BrickLost any more
    finally:
        hw.close()
        if second is not None:
            second.close()


def test_robot_role_over_nxt_reconnects(router: str, ns: str, tmp_path: Path) -> None:
    port = free_port()
    vb_cmd = gridnav_command("virtual-brick", "--map", "config/mappa.yaml", "--port", str(port))
    vb = spawn(vb_cmd, tmp_path / "vb1.log")
    robot = spawn(gridnav_command("robot", "--map", "config/mappa.yaml", "--backend", "nxt",
                                  "--nxt-server", f"127.0.0.1:{port}", "--connect", router,
                                  "--ns", ns), tmp_path / "robot.log")
    bus = open_bus(SessionOptions(connect=(router,)))
    keys = Keys(ns)
    status = Inbox()
    vb2 = None
    try:
        bus.subscribe(keys.robot_status, lambda _k, p: status.post("s", RobotStatus.decode(p)))
        wait_for(lambda: bool(bus.alive(keys.alive("robot"), 0.5)), 40, what="the robot")

        def cmd(**request) -> NavReply:
            return NavReply.decode(bus.get(keys.nav_cmd, payload=nav_payload(**request),
                                           timeout_s=60)[0])

        scan = cmd(op="scan", directions=["N"], settle_s=0.5, window_s=0.3)
        assert scan.ok and letters(scan.blocked) == {"N": True}
        replies: list[NavReply] = []
        yaws: list[float] = []
        bus.subscribe(keys.odom, lambda _k, p: yaws.append(Odom.decode(p).yaw_rad))
        wait_for(lambda: bool(yaws), 20, what="odometry")
        yaw0 = yaws[-1]
        moving = threading.Thread(target=lambda: replies.append(cmd(op="rotate", heading="S")))
        moving.start()
        # Killed as soon as the body turns (odometry, 20 Hz; the status comes at 2 Hz): the
        # restarted brick's world faces north again, and the robot's belief is off by what
        # it turned, so the later scan north must find the cone within its beam.
        wait_for(lambda: abs(yaws[-1] - yaw0) > 0.02, 20, what="the rotation to start")
        os.kill(vb.pid, 9)  # the brick dies mid-move
        moving.join(20)
        assert replies and not replies[0].ok and replies[0].error is NavError.FAULT
        assert "brick" in (replies[0].detail or "")
        # The link reported down first: a status from before the loss, still the newest one
        # here, must not pass for the reconnect below.
        wait_for(lambda: _latest(status, "link") != "connected", 20, what="the link down")
        vb2 = spawn(vb_cmd, tmp_path / "vb2.log")
        wait_for(lambda: _latest(status, "link") == "connected", 30, what="the reconnect")
        again = cmd(op="scan", directions=["N"], settle_s=0.5, window_s=0.3)
        assert again.ok and letters(again.blocked) == {"N": True}  # a fresh world, a fresh robot
        robot.send_signal(2)
        assert robot.wait(15) == 0
    finally:
        bus.close()
        for proc in (robot, vb, vb2):
            if proc is not None:
                stop(proc)


_last: dict[str, RobotStatus] = {}


def _latest(inbox: Inbox, field: str = "state") -> str | None:
    for _, st in inbox.drain():
        _last["s"] = st
    return getattr(_last["s"], field) if "s" in _last else None


def _virtual_nxt_mission(map_path: str, link: str, ns: str, out: Path, timeout_s: float,
                         *flags: str) -> dict:
    """``gridnav run MAP --backend virtual-nxt --link LINK``, in real time; its report."""
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.json"
    res = subprocess.run(gridnav_command("run", map_path, "--backend", "virtual-nxt", "--link",
                                         link, "--ns", ns, "--report", str(report), "--out",
                                         str(out), *flags),
                         cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    assert res.returncode == 0, res.stdout + res.stderr
    body = json.loads(report.read_text())
    assert body["wall_time_s"] >= body["sim_time_s"]  # real time: the brick keeps the clock
    return body


def test_the_seeds_known_map_over_usb(ns: str, tmp_path: Path) -> None:
    """Through nxt-python and an emulated USB link; checked against the world's truth. The
    robot's odometry calibration is written where ``--odometry`` says, as the role stops."""
    spec = load_map(REPO / "config/maps/known.yaml")
    odometry = tmp_path / "robot-odometry.json"
    body = _virtual_nxt_mission("config/maps/known.yaml", "usb", ns, tmp_path, 240,
                                "--odometry", str(odometry))
    assert body["reached"] and len(body["path"]) == 10 and body["scans"] == 0  # planned, followed
    assert not {tuple(c) for c in body["path"]} & set(spec.cones())
    assert body["true_cell"] == list(spec.goal) and body["collisions"] == 0  # the world agrees
    learnt = json.loads(odometry.read_text())
    assert learnt["fixes"] > 0 and learnt["axle_track_m"] == RobotConfig().axle_track_m


def test_the_seeds_unknown_map_with_fast_over_bluetooth(ns: str, tmp_path: Path) -> None:
    """The seed's mission over an emulated Bluetooth link (100-140 ms a round trip, now and
    then a reply a quarter of a second late), in real time (~1 min, the brick program running as
    the stock config has it over Bluetooth; ~2.5 min without it); checked against the
    world's truth: the goal reached where the world has the robot, no collision, and every
    cone the map learnt is a real one."""
    spec = load_map(REPO / "config/mappa.yaml")
    body = _virtual_nxt_mission("config/mappa.yaml", "bluetooth", ns, tmp_path, 480,
                                "--strategy", "fast")
    assert body["reached"] and body["scans"] > 0
    assert body["true_cell"] == list(spec.goal) and body["collisions"] == 0  # the world agrees
    assert "the brick program runs" in (tmp_path / "logs" / "robot.log").read_text()
    found = {tuple(c) for c in body["known_obstacles"]}
    assert found and found <= set(spec.cones()), found
    assert not {tuple(c) for c in body["path"]} & set(spec.cones())


def test_a_virtual_brick_mission_reports_the_worlds_collisions(ns: str, tmp_path: Path) -> None:
    """A cone lands on the planned path after the start: the robot drives into it unaware.

    A real brick feels no touch, so the robot's own status says no collision; the
    virtual brick's world saw it, and the report says what the world saw.
    """
    surprise = tmp_path / "surprise.yaml"
    surprise.write_text("size: {rows: 2, cols: 4}\nstart: [0, 0]\ngoal: [3, 1]\n"
                        "obstacles: [[1, 0], [2, 0]]\nevents: [{t: 2.0, add: [2, 1]}]\n")
    report = tmp_path / "report.json"
    res = subprocess.run(gridnav_command("run", str(surprise), "--backend", "virtual-nxt",
                                         "--link", "usb", "--ns", ns, "--report", str(report),
                                         "--out", str(tmp_path / "out")),
                         cwd=REPO, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    body = json.loads(report.read_text())
    assert body["path"] == [[0, 0], [0, 1], [1, 1], [2, 1], [3, 1]]
    assert body["collisions"] >= 1 and any("touched the cone at (2, 1)" in f
                                           for f in body["faults"]), body["faults"]
    assert body["true_cell"] == [3, 1]  # where the world has it, not only where it believes


def test_calibrate_against_the_virtual_brick(tmp_path: Path) -> None:
    port = free_port()
    vb = spawn(gridnav_command("virtual-brick", "--map", "config/mappa.yaml", "--port", str(port)),
               tmp_path / "vb.log")
    config = tmp_path / "robot.yaml"
    config.write_text("thresholds:\n  line_level: 80\n  cone_distance_cm: 100\n"
                      "  line_count: false\n")
    try:
        res = subprocess.run(gridnav_command("calibrate", "--config", str(config), "--nxt-server",
                                             f"127.0.0.1:{port}"),
                             cwd=REPO, capture_output=True, text=True, timeout=90)
        assert res.returncode == 0, res.stderr
    finally:
        stop(vb)
    c = load_robot_config(config)
    assert 44 <= c.line_level <= 52  # half-way between green (~35) and white (~60)
    assert 35 <= c.cone_distance_cm <= 45  # the cone at ~25 cm, plus half a cell
    assert c.line_count and "line_count true" in res.stdout  # 35 < 45 % < 60: the firmware counts


@pytest.mark.parametrize("link, trip_ms, kind, program", [
    ("usb", (8, 40), "USB-like", "not run (round trip"),  # 10-20 ms and some jitter
    ("bluetooth", (95, 200), "Bluetooth-like", "will run (downloaded as the robot connects")])
def test_nxt_info_describes_the_brick(link: str, trip_ms: tuple[float, float], kind: str,
                                      program: str, tmp_path: Path) -> None:
    port = free_port()
    vb = spawn(gridnav_command("virtual-brick", "--map", "config/mappa.yaml", "--port", str(port),
                               "--link", link), tmp_path / "vb.log")
    try:
        wait_for(lambda: "virtual brick on" in (tmp_path / "vb.log").read_text(), 30, 0.1,
                 what="the virtual brick to listen")
        res = subprocess.run(gridnav_command("nxt-info", "--nxt-server", f"127.0.0.1:{port}"),
                             cwd=REPO, capture_output=True, text=True, timeout=60)
    finally:
        stop(vb)
    out = res.stdout
    assert res.returncode == 0, res.stdout + res.stderr
    assert "brick 'gridnav-vnxt'" in out and "firmware 1.31" in out and "8.10 V" in out
    assert "sensor 4: ultrasonic (LEGO Sonar V1.0)" in out
    light = [line for line in out.splitlines() if line.strip().startswith("sensor 3:")][0]
    assert "light sensor, reads" in light and 30 <= int(light.split("reads ")[1].split()[0]) <= 40
    median_ms = float(out.split("round trip: median ")[1].split()[0])
    assert trip_ms[0] <= median_ms <= trip_ms[1] and kind in out
    assert "requests sent together: answered in turn" in out  # the robot batches its reads
    assert f"brick program: {program}" in out  # brick.edge_program auto, by the round trip
    assert "Traceback" not in res.stderr


@pytest.mark.hardware
def test_a_real_brick_answers() -> None:
    """Run with --hardware and an NXT on USB or Bluetooth."""
    import nxt.locator

    b = nxt.locator.find()
    try:
        prot, _fw = b.get_firmware_version()
        assert prot[0] == 1
        assert math.isfinite(b.get_battery_level())
    finally:
        b.close()


def test_plain_nxt_python_against_the_virtual_brick_command(tmp_path: Path) -> None:
    import nxt.locator
    import nxt.motor
    import nxt.sensor
    import nxt.sensor.generic

    port = free_port()
    vb = spawn(gridnav_command("virtual-brick", "--map", "config/mappa.yaml", "--port", str(port)),
               tmp_path / "vb.log")
    brick = None
    try:
        def connected() -> bool:
            nonlocal brick
            try:
                brick = _find(port)
                return True
            except nxt.locator.BrickNotFoundError:
                return False

        wait_for(connected, 30, 0.1, what="gridnav virtual-brick to listen")
        us = nxt.sensor.generic.Ultrasonic(brick, nxt.sensor.Port.S4)
        assert all(21 <= cm <= 29 for cm in _echoes(us.get_distance))
        assert 300 <= nxt.sensor.generic.Light(brick, nxt.sensor.Port.S3).get_lightness() <= 420
        mount = brick.get_motor(nxt.motor.Port.A)
        start = mount.get_tacho().tacho_count
        mount.run(30)
        wait_for(lambda: mount.get_tacho().tacho_count > start + 20, 10, what="moving tachos")
        mount.brake()
    finally:
        if brick is not None:
            brick.close()
        stop(vb)
