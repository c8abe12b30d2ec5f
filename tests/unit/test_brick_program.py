"""The program the host runs on the brick, run by the virtual brick's bytecode interpreter.

The executables are compiled by Debian's nbc, as a user builds them: the
interpreter is checked against the compiler's output, not against itself.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
from pathlib import Path

import pytest

from common import brick_program
from common.brick_program import Edge, Move, StopOn, Watch
from common.mapfile import load_map
from common.robot_config import RobotConfig
from common.simworld import SimParams, Simulator
from common.simworld.firmware import MODE_ON, MODE_REGULATED, Regulation, RunState
from services.virtual_brick.brick_world import BrickWorld
from services.virtual_brick.lego_vm import (MESSAGES_PER_QUEUE, STAT_MSG_EMPTY_MAILBOX,
                                            Executable, Mailboxes, VmError)

REPO = Path(__file__).resolve().parents[2]
NBC = shutil.which("nbc")
needs_nbc = pytest.mark.skipif(NBC is None, reason="nbc is not installed (make .sysdeps)")
STEP_S = 0.005


def world(seed: int = 1) -> BrickWorld:
    return BrickWorld(Simulator(load_map(REPO / "config/mappa.yaml"), SimParams(), seed=seed),
                      RobotConfig())


def compile_nbc(tmp_path: Path, source: str) -> bytes:
    src, out = tmp_path / "p.nbc", tmp_path / "p.rxe"
    src.write_text(source)
    subprocess.run([NBC, f"-O={out}", str(src)], check=True, capture_output=True, timeout=60)
    return out.read_bytes()


def started(w: BrickWorld, program: bytes, name: str = "p.rxe") -> None:
    w.flash.files[name] = program
    w.start_program(name)
    assert w.program_name == name, "the program did not load"


def step(w: BrickWorld, seconds: float) -> None:
    for _ in range(int(round(seconds / STEP_S))):
        w.drive(STEP_S)
        w.sim.tick(STEP_S)


def edges(w: BrickWorld) -> list[Edge]:
    out = []
    while True:
        status, message = w.mailboxes.read(brick_program.EDGE_MAILBOX, remove=True)
        if status == STAT_MSG_EMPTY_MAILBOX:
            return out
        out.append(Edge.decode(message))


def forward(w: BrickWorld, power: int = 40) -> None:
    for port in (w.left, w.right):
        w.set_output(port, power, MODE_ON | MODE_REGULATED, int(Regulation.SPEED), 0,
                     int(RunState.RUNNING), 0)


def watch(w: BrickWorld, stop_on: StopOn = StopOn.NOTHING, threshold: int = 480,
          run_on_deg: int = 0) -> bytes:
    """The host's part: the light sensor's mode set (SET_INPUT_MODE: light, active, raw), and
    the program told where it is (MESSAGE_WRITE's message, its null ending it)."""
    port = w.config.light - 1
    w.execute(bytes((0x80, 0x05, port, 0x05, 0x00)))
    return Watch(port, threshold, stop_on, (w.left, w.right), run_on_deg).message() + b"\0"


@needs_nbc
def test_the_shipped_program_is_what_its_source_compiles_to(tmp_path: Path) -> None:
    compiled = compile_nbc(tmp_path, brick_program.SOURCE.read_text())
    assert compiled == brick_program.EXECUTABLE.read_bytes(), \
        "edges.rxe is stale: run `make brick-program` and commit it"


def test_the_program_notes_each_crossing_with_the_counts_as_it_was_seen() -> None:
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    w.mailboxes.write(brick_program.COMMAND_INBOX, watch(w))
    forward(w)
    # Each step: what the firmware sampled, and the counts the program could read then.
    seen: list[tuple[int, int, tuple[int, int]]] = []
    got: list[Edge] = []
    for _ in range(int(4.0 / STEP_S)):
        w.drive(STEP_S)
        seen.append((round(1e3 * w.sim.t_s), w.light_sampled,
                     (w.counts(w.left)[2], w.counts(w.right)[2])))
        w.sim.tick(STEP_S)
        got += edges(w)  # read as it comes, as the host does: a mailbox holds five
    # White from the threshold plus the program's hysteresis, green from less it.
    crossings, white = [], seen[0][1] > 480
    for t, level, counts in seen:
        now = level > 480 + brick_program.HYSTERESIS if not white else \
            level >= 480 - brick_program.HYSTERESIS
        if now != white and t > 100:
            crossings.append((t, now, counts))
        white = now
    assert len(crossings) >= 4, "the robot crossed fewer lines than this test needs"
    assert [e.seq for e in got] == list(range(1, len(got) + 1))
    assert [(e.white, (e.rotation_deg[w.left], e.rotation_deg[w.right])) for e in got] == \
        [(white, counts) for _, white, counts in crossings]
    for e, (t, _, _) in zip(got, crossings):
        assert t <= e.tick_ms < t + 1e3 * STEP_S  # noted within the step it was seen in


def test_a_new_watch_clears_the_crossings_not_read_yet() -> None:
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    w.mailboxes.write(brick_program.EDGE_MAILBOX, bytes(18) + b"\0")  # from before
    w.mailboxes.write(brick_program.COMMAND_INBOX, watch(w))
    step(w, 0.1)
    assert edges(w) == []


def test_told_to_stop_on_white_it_brakes_with_the_sensor_on_the_line() -> None:
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    w.mailboxes.write(brick_program.COMMAND_INBOX, watch(w, StopOn.WHITE))
    forward(w)
    step(w, 4.0)
    first = edges(w)[0]
    assert first.white
    at_rest = w.counts(w.left)[2], w.counts(w.right)[2]
    assert abs(w.raw_speed(w.left)) + abs(w.raw_speed(w.right)) < 0.1, "still moving"
    # Braked from ~0.17 m/s: ~10 wheel degrees on, a line is 2 cm (~40 degrees) wide.
    assert 0 <= at_rest[0] - first.rotation_deg[w.left] < 25
    assert w.sim.light_level() > 50, "the sensor is not on the line"


def test_told_to_run_on_from_white_the_wheels_go_that_far_on_from_the_crossing() -> None:
    """A synced run (the host's, steering by a turn ratio) told to run 200 degrees on from
    the next white: at the crossing each wheel's limit is set from where it is, the run's
    power, regulation and turn ratio kept, and each brakes at its end; nothing stops it at
    the line."""
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    w.mailboxes.write(brick_program.COMMAND_INBOX, watch(w, StopOn.WHITE, run_on_deg=200))
    for port in (w.left, w.right):
        w.set_output(port, 60, MODE_ON | MODE_REGULATED, int(Regulation.SYNC), 2,
                     int(RunState.RUNNING), 0)
    slowest = None  # the wheels' slowest speed between the crossing and the limit's end
    first: Edge | None = None
    for _ in range(int(4.0 / STEP_S)):
        step(w, STEP_S)
        noted = edges(w)
        first = first or next((e for e in noted if e.white), None)
        if first is not None and w.firmware.outputs[w.left].run_state is not RunState.IDLE:
            speed = min(abs(w.raw_speed(w.left)), abs(w.raw_speed(w.right)))
            slowest = speed if slowest is None else min(slowest, speed)
    assert first is not None, "no line crossed"
    assert abs(w.raw_speed(w.left)) + abs(w.raw_speed(w.right)) < 0.1, "still moving"
    for port in (w.left, w.right):
        o = w.firmware.outputs[port]
        assert (o.power, o.regulation, o.turn_ratio, o.tacho_limit) == \
            (60, Regulation.SYNC, 2, 200)
        on = w.counts(port)[2] - first.rotation_deg[port]
        assert 200 <= on < 200 + 40, on  # the limit, and the brake's overshoot at speed
    assert slowest is not None and slowest > 3.0, "the run slowed at the line"


def test_a_watch_message_is_checked() -> None:
    with pytest.raises(ValueError):
        Watch(0, 480, StopOn.WHITE, (1, 2), 70000).message()
    assert Watch(2, 480, StopOn.WHITE, (1, 2), 300).message() == bytes(
        (2, 480 & 0xFF, 480 >> 8, 2, 1, 2, 300 & 0xFF, 300 >> 8))


def test_a_move_starts_both_wheels_in_the_same_step_and_the_firmware_ends_each() -> None:
    """A turn on the spot told in one message: both wheels run from the same physics step,
    the right forward and the left back, SPEED regulated, and each stops at its limit."""
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    w.mailboxes.write(brick_program.MOVE_INBOX, Move(
        (w.left, w.right), (-30, 30), (90, 90), int(Regulation.SPEED)).message() + b"\0")
    began: dict[int, float] = {}
    for _ in range(400):
        step(w, STEP_S)
        for port in (w.left, w.right):
            if port not in began and w.firmware.outputs[port].run_state is not RunState.IDLE:
                began[port] = w.sim.t_s
    assert set(began) == {w.left, w.right}
    assert began[w.left] == began[w.right]
    for port, way in ((w.left, -1), (w.right, 1)):
        o = w.firmware.outputs[port]
        assert o.run_state is RunState.IDLE and o.regulation is Regulation.SPEED
        turned = w.counts(port)[2] * way
        assert 90 <= turned < 110  # the limit, and what the brake lets it coast on


def test_a_synced_move_resets_the_block_counts_first() -> None:
    """A straight in SYNC after a turn: the pair's block counts start level (else the
    firmware makes up the turn's difference, and the robot turns back)."""
    w = world()
    started(w, brick_program.EXECUTABLE.read_bytes())
    for port, power in ((w.left, -30), (w.right, 30)):
        w.set_output(port, power, MODE_ON | MODE_REGULATED, int(Regulation.SPEED), 0,
                     int(RunState.RUNNING), 60)
    step(w, 1.0)
    yaw = w.sim.state.yaw_rad
    before = [w.counts(p)[2] for p in (w.left, w.right)]
    w.mailboxes.write(brick_program.MOVE_INBOX, Move(
        (w.left, w.right), (40, 40), (300, 300), int(Regulation.SYNC)).message() + b"\0")
    step(w, 2.0)
    assert abs(w.sim.state.yaw_rad - yaw) < 0.05
    for port, was in zip((w.left, w.right), before):
        assert 300 <= w.counts(port)[2] - was < 330


def test_a_move_message_is_checked() -> None:
    with pytest.raises(ValueError):
        Move((1, 2), (30, 30), (70000, 5), 1).message()
    assert Move((1, 2), (-30, 130), (300, 5), 2).message() == bytes(
        (1, 2, 256 - 30, 100, 300 & 0xFF, 300 >> 8, 5, 0, 2, 0x27))


@needs_nbc
def test_the_interpreter_does_the_firmwares_arithmetic(tmp_path: Path) -> None:
    source = """
#include "NBCCommon.h"
dseg segment
  TOut struct
    q sdword
    r sdword
    z sdword
    m sdword
    lt byte
    slt byte
    big sword
  TOut ends
  TWrite struct
    Result sbyte
    QueueID byte
    Message byte[]
  TWrite ends
  a sdword -7
  b sdword 2
  zero sdword 0
  u dword 4000000000
  o TOut
  w TWrite
dseg ends
thread main
  div o.q, a, b
  mod o.r, a, b
  div o.z, a, zero
  mod o.m, a, zero
  cmp LT, o.lt, a, u
  cmp LT, o.slt, a, b
  mul o.big, 300, 300
  flatten w.Message, o
  set w.QueueID, 10
  syscall MessageWrite, w
  exit -1, -1
endt
"""
    w = world()
    started(w, compile_nbc(tmp_path, source))
    step(w, 0.05)
    status, message = w.mailboxes.read(10, remove=True)
    assert status == 0
    q, r, z, m, lt, slt, big = struct.unpack("<iiiiBBh", message[:20])
    assert (q, r) == (-3, -1)       # C's division truncates toward zero
    assert (z, m) == (0, -7)        # x / 0 = 0 and x % 0 = x, the firmware's rule
    assert (lt, slt) == (0, 1)      # -7 against an unsigned: compared as 0xFFFFFFF9
    assert big == 90000 - 65536 * 1  # a word keeps the low 16 bits
    assert w.program is None, "a program that ran to its end is still running"


@needs_nbc
def test_a_program_using_what_is_not_interpreted_stops(tmp_path: Path) -> None:
    source = """
dseg segment
  n sdword 12
  s byte[]
dseg ends
thread main
  numtostr s, n
  exit -1, -1
endt
"""
    w = world()
    started(w, compile_nbc(tmp_path, source))
    step(w, 0.05)
    assert w.program is None and w.program_name == ""


def test_a_file_that_is_not_an_executable_is_refused() -> None:
    with pytest.raises(VmError):
        Executable.parse(b"MindstormsNXT\0\x00\x07" + bytes(30))
    w = world()
    w.flash.files["junk.rxe"] = b"not a program"
    w.start_program("junk.rxe")
    assert w.program is None


def test_a_full_mailbox_drops_its_oldest_message() -> None:
    boxes = Mailboxes()
    for k in range(MESSAGES_PER_QUEUE + 1):
        boxes.write(10, bytes((k, 0)))
    got = [boxes.read(10, remove=True)[1][0] for _ in range(MESSAGES_PER_QUEUE)]
    assert got == list(range(1, MESSAGES_PER_QUEUE + 1))
    assert boxes.read(10, remove=True)[0] == STAT_MSG_EMPTY_MAILBOX


def test_starting_a_program_resets_the_devices_as_the_firmware_does() -> None:
    w = world()
    forward(w)
    step(w, 0.5)
    assert w.counts(w.left)[2] > 50
    started(w, brick_program.EXECUTABLE.read_bytes())
    assert w.counts(w.left)[2] == 0
    assert not w.firmware.outputs[w.left].driven
