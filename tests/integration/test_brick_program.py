"""The brick program downloaded and run through nxt-python, as a host does with a real brick.

The virtual brick is served on loopback from this process; nxt-python's
socket backend talks to it telegram by telegram (file commands, START_PROGRAM,
mailboxes), and the edges it returns are checked against the world's truth.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from pathlib import Path
from typing import Iterator

import nxt.error
import nxt.motor
import nxt.sensor
import pytest

from common import brick_program
from common.brick_program import Edge, StopOn, Watch
from common.cells import Heading
from common.mapfile import load_map, parse_map
from common.procs import wait_for
from common.robot_config import RobotConfig
from common.simworld import SimParams, Simulator
from common.simworld.firmware import RunState
from services.robot.drive import run
from services.robot.hardware import LineEdge
from services.robot.nxt_backend import SLOW_LINK_S, NxtHardware, socket_connector
from services.robot import primitives
from services.robot.line_squaring import heading_error
from services.robot.primitives import Motion, wrap_rad
from services.virtual_brick.brick_world import BrickWorld
from services.virtual_brick.local import LocalBrick

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def served() -> Iterator[LocalBrick]:
    world = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=3),
                       RobotConfig())
    b = LocalBrick(world=world)
    yield b
    b.close()


def test_downloaded_started_and_read_through_nxt_python(served: LocalBrick) -> None:
    brick = socket_connector(served.address)()
    world = served.world
    data = brick_program.EXECUTABLE.read_bytes()
    with brick.open_file(brick_program.NAME, "wb", len(data)) as f:
        f.write(data)
    with pytest.raises(nxt.error.FileExistsError):
        brick.file_open_write(brick_program.NAME, len(data))
    with brick.open_file(brick_program.NAME, "rb") as f:
        assert f.read() == data  # downloaded in the link's 60-byte writes, whole
    brick.start_program(brick_program.NAME)
    assert brick.get_current_program_name() == brick_program.NAME
    with pytest.raises(nxt.error.EmptyMailboxError):
        brick.message_read(brick_program.EDGE_MAILBOX, 0, True)

    brick.set_input_mode(nxt.sensor.Port(world.config.light - 1),
                         nxt.sensor.Type.LIGHT_ACTIVE, nxt.sensor.Mode.RAW)
    watch = Watch(world.config.light - 1, 480, StopOn.WHITE, (world.left, world.right))
    brick.message_write(brick_program.COMMAND_INBOX, watch.message())
    for port in (world.left, world.right):
        brick.set_output_state(nxt.motor.Port(port), 40,
                               nxt.motor.Mode.ON | nxt.motor.Mode.REGULATED,
                               nxt.motor.RegulationMode.SPEED, 0, nxt.motor.RunState.RUNNING, 0)
    got: list[Edge] = []

    def reported() -> bool:
        try:
            got.append(Edge.decode(brick.message_read(brick_program.EDGE_MAILBOX, 0, True)[1]))
        except nxt.error.EmptyMailboxError:
            return False
        return True

    wait_for(reported, 20.0, interval_s=0.0, what="a crossing reported")
    edge = got[0]
    assert edge.white

    def at_rest() -> bool:
        with world.lock:
            return abs(world.raw_speed(world.left)) + abs(world.raw_speed(world.right)) < 0.1

    wait_for(at_rest, 5.0, what="the program to stop the wheels on the line")
    with world.lock:
        truth_on_white = world.sim.light_level() > 50
    assert truth_on_white
    # The host's read of the counts agrees with what the program noted, the brake's run on.
    left = brick.get_output_state(nxt.motor.Port(world.left))[-1]
    assert 0 <= left - edge.rotation_deg[world.left] < 25

    brick.stop_program()
    with pytest.raises(nxt.error.NoActiveProgramError):
        brick.get_current_program_name()
    brick.file_delete(brick_program.NAME)
    with pytest.raises(nxt.error.FileNotFoundError):
        brick.file_open_read(brick_program.NAME)


@pytest.mark.parametrize("link, runs", [("bluetooth", True), ("usb", False), ("ideal", False)])
def test_the_stock_config_runs_the_program_over_a_slow_link_only(link: str, runs: bool) -> None:
    """``brick.edge_program: auto`` (the stock config): the program is downloaded and run
    where the link's round trips are Bluetooth's, and not over USB, where it gains nothing."""
    world = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=1),
                       RobotConfig())
    served = LocalBrick(world=world, link=link)
    hw = NxtHardware(socket_connector(served.address), RobotConfig())
    try:
        hw.open(threading.Event())
        assert hw.edges_noted() is runs
        with world.lock:
            assert (brick_program.NAME in world.flash.files) is runs
            assert (world.program is not None) is runs
    finally:
        hw.close()
        served.close()


def test_a_brick_with_no_room_for_the_program_is_driven_without_it() -> None:
    """A brick whose flash is full of the user's own programs answers the download "no
    space": the backend drives it by the light's readings alone, and the robot still finds
    its line over Bluetooth (the true cell, ahead of the start)."""
    spec = load_map(REPO / "config/mappa.yaml")
    world = BrickWorld(Simulator(spec, SimParams().quiet(), seed=1), RobotConfig())
    world.flash.files["mine.rxe"] = bytes(world.flash.free_bytes() - 100)
    served = LocalBrick(world=world, link="bluetooth")
    hw = NxtHardware(socket_connector(served.address), RobotConfig())
    try:
        hw.open(threading.Event())
        assert not hw.edges_noted() and brick_program.NAME not in world.flash.files
        motion = Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                        primitives.MotionParams())
        ahead = (spec.start[0] + Heading.N.dx, spec.start[1] + Heading.N.dy)
        assert run(motion, motion.advance()).ok
        with world.lock:
            assert world.sim.true_cell() == ahead
    finally:
        hw.close()
        served.close()


def test_a_program_stopped_on_the_brick_is_started_again() -> None:
    """The brick's grey button ends the program (its counts reset): the next read of its
    mailbox fails, the backend connects again and starts it again, the wheels' tachos carried
    on from where they were, and the program's crossings come in again."""
    spec = load_map(REPO / "config/mappa.yaml")
    world = BrickWorld(Simulator(spec, SimParams().quiet(), seed=1), RobotConfig())
    served = LocalBrick(world=world, link="bluetooth")
    hw = NxtHardware(socket_connector(served.address), RobotConfig())
    try:
        hw.open(threading.Event())
        assert hw.edges_noted() and hw.connects == 1
        hw.watch_lines(47.0)
        hw.move_wheels(200, 200, 40)
        wait_for(lambda: not hw.wheels_moving() and hw.wheel_tachos_deg()[0] > 150, 20.0,
                 what="the first move's end")
        before = hw.wheel_tachos_deg()
        with world.lock:
            world._end_program()  # as the brick's own button does
        wait_for(lambda: hw.line_edges_in(hw.now()) or hw.connects > 1, 20.0,
                 what="the backend to find the program gone")
        wait_for(lambda: hw.edges_noted() and hw.connects == 2, 20.0, what="the program again")
        with world.lock:
            assert world.program is not None
        assert all(abs(a - b) <= 1 for a, b in zip(hw.wheel_tachos_deg(), before)), (
            hw.wheel_tachos_deg(), before)
        t0 = hw.now()
        hw.drive_synced(40)
        wait_for(lambda: len(hw.line_edges_since(t0)) >= 2, 30.0, what="crossings again")
        hw.stop_all()
    finally:
        hw.close()
        served.close()


def test_the_backend_runs_the_program_and_places_its_crossings() -> None:
    """NxtHardware downloads and starts the program as it connects; the crossings it reports
    over Bluetooth have the wheels' tachos and the time of the world's own crossings (its
    readings, ~0.13 s apart, would place a line within ~2 cm at this speed)."""
    config = dataclasses.replace(RobotConfig(), edge_program="on")
    world = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=4),
                       config)
    truth: list[tuple[float, int, float, float]] = []  # after each step: time, light, tachos
    world.on_step = lambda sim: truth.append((sim.t_s, world.light_sampled,
                                              *sim.state.tacho_deg))
    served = LocalBrick(world=world, link="bluetooth")
    hw = NxtHardware(socket_connector(served.address), config)
    try:
        hw.open(threading.Event())
        assert hw.edges_noted()
        threshold_pct = 47.0
        hw.watch_lines(threshold_pct)
        t0 = hw.now()
        hw.drive_synced(40)
        got: list[LineEdge] = []

        def three() -> bool:
            got[:] = hw.line_edges_since(t0)
            return len(got) >= 3

        wait_for(three, 30.0, what="three crossings reported")
        hw.stop_all()
        with world.lock:
            steps = list(truth)
        level = round(threshold_pct * 1023 / 100)
        crossed = [(t, left, right, light > level) for (t, light, left, right), (_, before, _, _)
                   in zip(steps[1:], steps) if (light > level) != (before > level)]
        for edge in got:
            # The world's crossing nearest in time (the program's hysteresis moves each by
            # well under a degree of the wheels).
            t, left, right, white = min(
                crossed, key=lambda c: abs(world.sim_time_at(hw._t0 + edge.t_s) - c[0]))
            assert abs(world.sim_time_at(hw._t0 + edge.t_s) - t) < 0.03
            assert abs(edge.left_deg - left) < 3.0 and abs(edge.right_deg - right) < 3.0
            assert edge.white == white
    finally:
        hw.close()
        served.close()


def test_over_bluetooth_the_program_starts_a_turns_two_wheels_together() -> None:
    """A tacho-limited turn on the spot over Bluetooth goes to the program, one message: both
    wheels run from the same step of the world (two SET_OUTPUT_STATEs arrive ~30 ms apart),
    each stops at its limit, and the backend sees the move end."""
    config = dataclasses.replace(RobotConfig(), edge_program="on")
    world = BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=5),
                       config)
    began: dict[int, float] = {}

    def note(sim) -> None:  # a limited run (the brakes at connecting run at no power)
        for port in (world.left, world.right):
            o = world.firmware.outputs[port]
            if port not in began and o.run_state is not RunState.IDLE and o.tacho_limit:
                began[port] = sim.t_s
    world.on_step = note
    served = LocalBrick(world=world, link="bluetooth")
    hw = NxtHardware(socket_connector(served.address), config)
    try:
        hw.open(threading.Event())
        wait_for(lambda: hw.tacho_interval_s() > SLOW_LINK_S, 10.0, what="the link's pace measured")
        before = hw.wheel_tachos_deg()
        hw.move_wheels(-120.0, 120.0, 30)
        wait_for(lambda: not hw.wheels_moving(), 10.0, what="the turn to end")
        with world.lock:
            assert set(began) == {world.left, world.right}
            assert began[world.left] == began[world.right]
        after = hw.wheel_tachos_deg()
        assert after[0] - before[0] <= -120.0 and after[1] - before[1] >= 120.0
    finally:
        hw.close()
        served.close()


@contextlib.contextmanager
def _robot_over_bluetooth(start: tuple[int, int], seed: int, quiet: bool = False
                          ) -> Iterator[tuple[BrickWorld, NxtHardware, Motion]]:
    """A robot in an open 5 x 5 arena at ``start``, facing N, through NxtHardware running the
    program over the virtual brick's Bluetooth link (``quiet``: a world without noise or
    imperfections); both stopped after."""
    config = dataclasses.replace(RobotConfig(), edge_program="on")
    spec = parse_map(f"size: {{rows: 5, cols: 5}}\nstart: {list(start)}\ngoal: [2, 4]\n")
    params = SimParams().quiet() if quiet else SimParams()
    world = BrickWorld(Simulator(spec, params, seed=seed), config)
    served = LocalBrick(world=world, link="bluetooth")
    hw = NxtHardware(socket_connector(served.address), config, connect_timeout_s=10)
    try:
        hw.open(threading.Event())
        yield world, hw, Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N)
    finally:
        hw.close()
        served.close()


def test_over_bluetooth_the_lines_a_run_crosses_are_fixed_by_the_programs_crossings() -> None:
    """With the program running, the lines of a run over Bluetooth are crossed at a run's
    full power and fixed by the crossings the brick noted (not by light readings, which
    would have the run slow near each line); a squared advance and a run of two cells end
    in their cells' middles along the run: the world's truth within 2 cm. The brick stops
    the wheels on the line to square on itself, the sensor on it as the sweep begins (no
    move back onto it). (Across the run
    and the heading are the squaring's and the steering's, not the crossings': only gross
    errors are checked here. Over 8 runs unloaded the robot ended within 2.0 cm across
    and 2.1 deg of its heading; while the odometry's calibration learnt the first fix's
    error as a curvature alone (the robot taken as put down exactly), up to 6.5 cm and
    5.9 deg, the unsquared run veering. The walk's 3.5 cm and 3 deg are the bench's,
    bench/walk.py --edge-program.)"""
    noted: list[float] = []
    moved: list[str] = []  # the moves the host sent after a crossing: onto a line, a straight
    light_at_sweep: list[float] = []  # the world's light under the sensor as a sweep began
    with _robot_over_bluetooth((2, 0), seed=2) as (world, hw, motion):
        cross, sweep = motion._cross_noted, motion._firmware_sweep

        def counted(*args, **kwargs):
            noted.append(hw.now())
            return (yield from cross(*args, **kwargs))

        def swept(*args, **kwargs):
            with world.lock:
                light_at_sweep.append(world.sim.light_level())
            return (yield from sweep(*args, **kwargs))

        motion._cross_noted = counted  # type: ignore[method-assign]
        motion._firmware_sweep = swept  # type: ignore[method-assign]
        for name in ("_onto_line", "_firmware_straight"):
            def logged(*args, _name=name, _was=getattr(motion, name), **kwargs):
                moved.append(_name)
                return (yield from _was(*args, **kwargs))
            setattr(motion, name, logged)
        for target, square in (((2, 1), True), ((2, 3), False)):
            moved.clear()
            outcome = run(motion, motion.advance(target, square=square))
            assert outcome.ok, outcome.detail
            if square:
                # Stopped on the line by the brick, swept from there; then a straight to the
                # middle.
                assert motion.stops_on_line == 1 and moved == ["_firmware_straight"]
                assert len(light_at_sweep) == 1 and light_at_sweep[0] > motion.params.line_threshold
            with world.lock:
                cell, offset_m, yaw = world.sim.true_cell(), world.sim.offset_in_cell_m(), \
                    world.sim.state.yaw_rad
            assert tuple(cell) == target
            across_m, along_m = offset_m  # the run is along y
            assert abs(along_m) < 0.02  # where the crossings put it
            assert abs(across_m) < 0.06  # the heading's, as below
            assert abs(math.degrees(wrap_rad(yaw - Heading.N.yaw_rad))) < 8.0
        assert len(noted) == 3  # the squaring's line, and the run's two


def test_over_bluetooth_the_brick_drives_a_run_on_from_its_last_line_to_the_middle(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With the program running, a run over Bluetooth is not stopped at its last line and
    driven to its cell's middle by a firmware straight from rest: at that line's crossing
    the brick sets both wheels' tacho limits to the middle itself (the watch's run on), the
    brake's overshoot taken off as learnt (from the brick's stop on the line the first
    advance squares on; a new robot's prior left its first run on 1.1 cm long). The world's
    truth: the robot in the run's last cell, within 1 cm of its middle along the run, and
    it never stood still on the way. (Whether a run is driven on is judged by where it
    would end across its row, by a heading that mid-run is a few degrees off either way
    over Bluetooth: the bound is set wide here, so that the run is driven on.)"""
    monkeypatch.setattr(primitives, "RUN_ON_ACROSS_M", 0.05)
    with _robot_over_bluetooth((2, 0), seed=1, quiet=True) as (world, hw, motion):
        outcome = run(motion, motion.advance((2, 1), square=True))
        assert outcome.ok and motion.stops_on_line == 1, outcome.detail
        moved: list[str] = []  # in order: the stops and moves, and the brick's end of the run
        for name in ("_onto_line", "_firmware_straight", "_at_rest", "_stopped_on_line"):
            def logged(*args, _name=name, _was=getattr(motion, name), **kwargs):
                moved.append(_name)
                return (yield from _was(*args, **kwargs))
            setattr(motion, name, logged)
        outcome = run(motion, motion.advance((2, 3), square=False))
        assert outcome.ok, outcome.detail
        with world.lock:
            cell, (_, along_m) = world.sim.true_cell(), world.sim.offset_in_cell_m()
        assert tuple(cell) == (2, 3) and abs(along_m) < 0.01, (cell, along_m)
        assert motion.runs_on == 1 and "_firmware_straight" not in moved, moved
        # No stop on the way: the run's one wait for rest is the brick's brake at its end
        # (a re-aim after it may wait again).
        assert moved[0] == "_stopped_on_line", moved


def test_over_bluetooth_a_squaring_sweeps_by_the_programs_crossings(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """With the program running, a squaring over Bluetooth reads no light: its passes turn
    at NOTED_SWEEP_POWER, not at the pace a reading each few degrees needs, and its edges
    are the crossings the brick noted, placed on the robot's path by the wheels' counts
    then: the near edge's two, each way round. The fix is taken, and the robot's heading, at
    rest after the advance, is the world's within 5 deg: gross errors only (with the move
    back onto the line chained into the first pass, its own crossing counted as the
    sweep's, and here the heading ended 5.2 and 5.8 deg off; the bench's squarings are
    0.43 deg rms, bench/turns.py --only squares --edge-program; one run in three here
    ended 3.7 deg off, the straight after the sweep adding to it)."""
    read_in_sweep: list[float] = []
    with _robot_over_bluetooth((2, 2), seed=3) as (world, hw, motion):
        sweep, light_since = motion._firmware_sweep, hw.light_since
        sweeping = [False]

        def swept(*args, **kwargs):
            sweeping[0] = True
            try:
                return (yield from sweep(*args, **kwargs))
            finally:
                sweeping[0] = False

        def light(t_s: float, placed: bool = False):
            if sweeping[0]:
                read_in_sweep.append(t_s)
            return light_since(t_s, placed)

        motion._firmware_sweep = swept  # type: ignore[method-assign]
        hw.light_since = light  # type: ignore[method-assign]
        edges: list[list] = []

        def fixed(found, *args, **kwargs):
            edges.append(list(found))
            return heading_error(found, *args, **kwargs)
        monkeypatch.setattr(primitives, "heading_error", fixed)
        outcome = run(motion, motion.advance((2, 3), square=True))
        assert outcome.ok, outcome.detail
        assert motion.squares == 1 and not read_in_sweep
        assert [len(found) for found in edges] == [4]
        with world.lock:
            yaw = world.sim.state.yaw_rad
        assert abs(math.degrees(wrap_rad(motion.est.yaw_rad - yaw))) < 5.0
