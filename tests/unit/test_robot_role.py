"""The robot role on the in-memory bus: nav/cmd, busy and stop, teleop's watchdog, bad input."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import msgpack
import pytest

from common.cells import Heading
from common.keys import Keys
from common.mapfile import load_map
from common.messages import Angle, CmdVel, NavError, NavReply
from common.procs import wait_for
from common.simworld import SimParams
from services.robot import drive
from services.robot.motion_params import MotionParams
from services.robot.primitives import Motion
from services.robot.robot_role import RobotRole
from services.robot.sim_backend import SimBackend
from tests.support.memory_bus import MemoryBus
from tests.support.nav import letters, nav_payload

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def robot(request):
    speed = getattr(request, "param", 0.0)
    spec = load_map(REPO / "config/mappa.yaml")
    sim = SimBackend(spec, SimParams(), seed=3)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                    MotionParams())
    net = MemoryBus()
    keys = Keys("unit")
    role = RobotRole(net.attach(), keys, sim, motion, speed=speed, simulator=sim)
    stop = threading.Event()
    thread = threading.Thread(target=role.run, args=(stop,), daemon=True)
    thread.start()
    client = net.attach()

    def cmd(**request) -> NavReply:
        replies = client.get(keys.nav_cmd, payload=nav_payload(**request), timeout_s=60)
        assert len(replies) == 1
        return NavReply.decode(replies[0])

    yield role, sim, client, keys, cmd
    stop.set()
    thread.join(10)
    assert not thread.is_alive()


def test_the_issue_scenario_over_nav_cmd(robot) -> None:
    role, sim, client, keys, cmd = robot
    first = cmd(op="scan", id=7)
    assert first.ok and first.id == 7 and first.cell == (5, 2) and first.heading is Heading.N
    assert letters(first.blocked) == {"S": False, "E": False, "N": True, "W": False}
    assert set(letters(first.range_cm)) == {"S", "E", "N", "W"}
    assert cmd(op="rotate", heading="E").heading is Heading.E
    moved = cmd(op="advance")
    assert moved.ok and moved.cell == (6, 2) and sim.true_cell() == (6, 2)
    assert letters(cmd(op="scan").blocked) == {"S": False, "E": True, "N": False, "W": False}
    assert cmd(op="center").ok and sim.true_cell() == (6, 2)


@pytest.mark.parametrize("robot", [1.0], indirect=True)  # real time: the scan takes 15 s
def test_busy_then_stop_cancels_at_once(robot) -> None:
    role, sim, client, keys, cmd = robot
    replies: list[NavReply] = []
    scan = threading.Thread(target=lambda: replies.append(cmd(op="scan")))
    scan.start()
    wait_for(lambda: role._running is not None, 10, what="the scan to start")
    busy = cmd(op="advance")
    assert not busy.ok and busy.error is NavError.BUSY
    stopped = cmd(op="stop")
    assert stopped.ok
    scan.join(10)
    assert replies and replies[0].error is NavError.STOPPED and not replies[0].ok
    assert replies[0].t_s < 5.0  # cancelled at once, not after the scan's 15 s
    assert role._running is None


def test_bad_requests_get_bad_request_and_nothing_moves(robot) -> None:
    role, sim, client, keys, cmd = robot
    before = sim.wheel_tachos_deg()
    for request in (b"", b"\xff\x00", msgpack.packb([1, 2]), nav_payload(op="fly"),
                    nav_payload(op="rotate", heading="NE"), nav_payload(op="rotate"),
                    nav_payload(op="scan", directions="NESW"),
                    nav_payload(op="scan", settle_s=float("nan")),
                    nav_payload(op="scan", settle_s=31.0), nav_payload(op="advance", guard="yes"),
                    msgpack.packb({"op": "scan"}),  # no schema: not a request
                    msgpack.packb({"_s": "gridnav.NavRequest", "_v": 2, "op": "scan"})):
        reply = NavReply.decode(client.get(keys.nav_cmd, payload=request, timeout_s=10)[0])
        assert not reply.ok and reply.error is NavError.BAD_REQUEST and reply.detail
    for junk in (b"", b"\x93\x01", msgpack.packb({"_s": "gridnav.CmdVel", "_v": 1,
                                                  "linear_mps": float("nan"), "angular_radps": 0})):
        client.put(keys.cmd_vel, junk)
        client.put(keys.angle, junk)
    cmd(op="stop")  # a round trip: everything above has been handled
    assert sim.wheel_tachos_deg() == before and role.bad_messages >= 18


def test_cmd_vel_drives_and_the_watchdog_stops_it(robot) -> None:
    role, sim, client, keys, cmd = robot
    y0 = sim.state.y_m
    t0 = sim.t_s
    client.put(keys.cmd_vel, CmdVel(linear_mps=0.1, angular_radps=0.0).encode())
    wait_for(lambda: not role._teleop and sim.t_s > t0, 10, what="the watchdog")
    stopped_at = sim.t_s
    assert 0.45 <= stopped_at - t0 <= 0.7
    assert sim._power == [0, 0]
    assert 0.02 < sim.state.y_m - y0 < 0.1  # ~0.1 m/s for ~0.5 s


def test_angle_turns_the_sonar_mount(robot) -> None:
    role, sim, client, keys, cmd = robot
    client.put(keys.angle, Angle(target_rad=1.2).encode())
    wait_for(lambda: abs(math.radians(sim.mount_tacho_deg()) - 1.2) < 0.05, 10,
             what="the mount to turn")


@pytest.mark.parametrize("robot", [1.0], indirect=True)
def test_the_robot_halts_when_navigation_goes(robot) -> None:
    role, sim, client, keys, cmd = robot
    token = client.liveliness_token(keys.alive("navigation"))
    replies: list[NavReply] = []
    advance = threading.Thread(target=lambda: replies.append(cmd(op="rotate", heading="S")))
    advance.start()
    wait_for(lambda: role._running is not None and abs(sim.state.wheel_radps[0]) > 1, 10,
             what="the robot to turn")
    t_gone = sim.t_s
    token.undeclare()  # as when the navigation process dies
    advance.join(10)
    # A code the navigation role acts on (it asks again once it is back), not a sentence.
    assert replies and replies[0].error is NavError.NAVIGATION_GONE
    assert replies[0].t_s - t_gone <= 0.5  # halted within half a second of robot time
    wait_for(lambda: sim.t_s > replies[0].t_s + 0.3, 5, what="the coast to end")
    yaw = sim.state.yaw_rad
    wait_for(lambda: sim.t_s > replies[0].t_s + 1.3, 5, what="another second of robot time")
    assert sim._power == [0, 0]  # and it stays still
    assert abs(sim.state.yaw_rad - yaw) < 0.01


def test_out_of_range_teleop_is_refused(robot) -> None:
    role, sim, client, keys, cmd = robot
    before = role.bad_messages
    client.put(keys.cmd_vel, CmdVel(linear_mps=50.0, angular_radps=0.0).encode())
    client.put(keys.angle, Angle(target_rad=100.0).encode())
    cmd(op="stop")  # a round trip: both were handled
    assert role.bad_messages == before + 2
    assert not role._teleop and sim._power == [0, 0] and sim.mount_tacho_deg() == 0


@pytest.mark.parametrize("robot", [1.0], indirect=True)
def test_teleop_overrides_a_command_and_the_next_waits_then_relocalises(robot) -> None:
    role, sim, client, keys, cmd = robot
    replies: list[NavReply] = []
    run = threading.Thread(target=lambda: replies.append(cmd(op="rotate", heading="S")))
    run.start()
    wait_for(lambda: role._running is not None, 10, what="the rotation to start")
    client.put(keys.cmd_vel, CmdVel(linear_mps=0.0, angular_radps=1.0).encode())
    run.join(10)
    assert replies and replies[0].error is NavError.TELEOP  # stopped at once, said why
    # A command sent while teleop drives waits for its end, then the robot re-localises
    # (back in its cell's middle, squared on the lines) before the command runs.
    later: list[NavReply] = []
    nxt = threading.Thread(target=lambda: later.append(cmd(op="rotate", heading="E")))
    nxt.start()
    wait_for(lambda: len(role._teleop_held) == 1, 10, what="the command to be held")
    assert role._teleop and not later
    nxt.join(60)
    assert later and later[0].ok and later[0].heading is Heading.E
    assert role.motion.squares > 0
    x, y = role.motion.cell_center(later[0].cell)
    assert math.hypot(sim.state.x_m - x, sim.state.y_m - y) < 0.04


def test_at_speed_0_the_mount_turns_back_ahead_within_the_next_command(robot) -> None:
    """A look aside ends with the mount still turning back ahead. At speed 0 that takes no
    time between commands (time stands still until the next one comes, which it turns in):
    how far it got had hung on how soon the next command came, and a mission run twice for
    its seed on a loaded machine took 88.3 and 89.0 s."""
    role, sim, client, keys, cmd = robot
    assert cmd(op="rotate", heading="W").ok and cmd(op="advance").cell == (4, 2)
    assert cmd(op="rotate", heading="E").ok
    # Back to (5, 2) looking north, where the cone is: seen, the look is over at once.
    moved = cmd(op="advance", look_at=[[5, 2]], directions=["N"])
    assert moved.ok and moved.cell == (5, 2) and letters(moved.blocked) == {"N": True}
    m = role.motion
    assert abs(m.mount_target_rad - m.mount_rad) > m.params.mount_tol_rad  # still turning
    assert not role.active()  # so the clock stands still
    assert cmd(op="center").ok
    assert abs(m.mount_target_rad - m.mount_rad) <= m.params.mount_tol_rad  # back ahead


def test_a_robot_role_with_an_odometry_file_starts_from_it_and_writes_it_back(
        tmp_path: Path) -> None:
    """``--odometry FILE``: the calibration an earlier session learnt is where the role starts;
    what this one learnt is written back when it closes."""
    spec = load_map(REPO / "config/mappa.yaml")
    path = tmp_path / "odometry.json"

    def role() -> RobotRole:
        sim = SimBackend(spec, SimParams(), seed=3)
        motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N,
                        MotionParams())
        return RobotRole(MemoryBus().attach(), Keys("unit"), sim, motion, simulator=sim,
                         odometry_path=path)

    first = role()
    assert first.motion.calibration.fixes == 0  # no file yet
    for heading in (Heading.E, Heading.W):
        assert drive.run(first.motion, first.motion.rotate(heading)).ok
        assert drive.run(first.motion, first.motion.advance()).ok
    assert first.motion.calibration.fixes > 0
    first.close()
    saved = json.loads(path.read_text())
    assert saved["track_error"] == first.motion.calibration.a
    second = role()
    assert second.motion.calibration.a == first.motion.calibration.a
    assert second.motion.est.axle_track_m == pytest.approx(first.motion.est.axle_track_m)
    second.close()
