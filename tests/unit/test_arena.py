"""One simulated arena for a fleet: the bodies see and touch each other; one clock steps them all."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import pytest

from common.keys import Keys
from common.mapfile import load_map
from common.messages import NavReply, NavRequest, NavOp
from common.procs import wait_for
from common.simworld import SimParams
from common.simworld.arena import Arena
from services.robot.arena_host import ArenaHost
from services.robot.motion_params import MotionParams
from services.robot.primitives import Motion
from services.robot.robot_role import RobotRole
from services.robot.sim_backend import SimBackend
from tests.support.memory_bus import MemoryBus
from tests.support.nav import nav_payload

REPO = Path(__file__).resolve().parents[2]
CORRIDOR = REPO / "config/maps/fleet_corridor.yaml"  # ada in (0, 0) facing E, bob in (6, 0)


def _arena(**kw) -> Arena:
    return Arena(load_map(CORRIDOR), SimParams().quiet(), **kw)


def test_the_sonar_sees_another_robot_as_it_sees_a_cone() -> None:
    arena = _arena()
    ada, bob = arena.bodies["ada"], arena.bodies["bob"]
    x, y = ada.state.x_m, ada.state.y_m
    far = ada.sonar_true_cm(x, y, math.pi)  # west: the arena's wall, nothing to see
    bob.state.x_m = x + 0.60                # two cells east of ada, on her row
    assert ada.sonar_true_cm(x, y, 0.0) == pytest.approx(100 * (0.60 - 0.08))
    assert ada.sonar_true_cm(x, y, math.pi) == far == 255
    # And bob sees ada the same way.
    assert bob.sonar_true_cm(bob.state.x_m, y, math.pi) == pytest.approx(100 * (0.60 - 0.08))


def test_bodies_that_meet_record_the_contact_once_a_touch() -> None:
    arena = _arena()
    ada, bob = arena.bodies["ada"], arena.bodies["bob"]
    bob.state.x_m = ada.state.x_m + 0.30  # the next cell: 14 cm between the bodies
    ada.set_wheel_power(40, 40)
    while arena.gap_m("ada", "bob") > -0.01:
        arena.tick(0.02)
    ada.set_wheel_power(-40, -40)
    while arena.gap_m("ada", "bob") < 0.05:
        arena.tick(0.02)
    ada.set_wheel_power(40, 40)           # and once more
    while arena.gap_m("ada", "bob") > -0.01:
        arena.tick(0.02)
    assert [(a, b) for _, a, b in arena.contacts()] == [("ada", "bob"), ("ada", "bob")]
    assert ada.faults() == ("touched robot bob", "touched robot bob")
    assert bob.faults() == ()  # bob stood still: ada ran into him


def test_one_floor_every_body_sees_the_cones_an_event_adds() -> None:
    spec = load_map(CORRIDOR)
    from dataclasses import replace

    from common.mapfile import MapEvent
    arena = Arena(replace(spec, events=(MapEvent(0.5, (3, 0), True),)), SimParams().quiet())
    ada, bob = arena.bodies["ada"], arena.bodies["bob"]
    assert (3, 0) not in ada.cones
    arena.tick(0.6)
    assert (3, 0) in ada.cones and ada.cones is bob.cones
    # Each sees it where it stands: ada 90 cm west of its middle, bob 90 cm east.
    for body, beam in ((ada, 0.0), (bob, math.pi)):
        assert body.sonar_true_cm(body.state.x_m, body.state.y_m, beam) == \
            pytest.approx(100 * (0.90 - 0.05))


def test_each_body_is_its_own_robot_and_the_arena_repeats_for_its_seed() -> None:
    def run(seed: int) -> list[tuple[float, float, float]]:
        arena = Arena(load_map(CORRIDOR), SimParams(), seed=seed)
        for body in arena.bodies.values():
            body.set_wheel_power(50, 50)
        for _ in range(50):
            arena.tick(0.02)
        return [(b.state.x_m, b.state.y_m, b.state.yaw_rad) for b in arena.bodies.values()]

    arena = Arena(load_map(CORRIDOR), SimParams(), seed=4)
    assert arena.bodies["ada"].motor_gain != arena.bodies["bob"].motor_gain
    assert run(4) == run(4) != run(5)


@pytest.fixture
def host():
    """Ada and Bob on one arena at speed 0, served by an ArenaHost on the in-memory bus."""
    spec = load_map(CORRIDOR)
    arena = Arena(spec, SimParams().quiet(), make=SimBackend)
    net = MemoryBus()
    bus = net.attach()
    roles = {r.name: RobotRole(bus, Keys("unit", robot=r.name), arena.bodies[r.name],
                               Motion(arena.bodies[r.name], spec.rows, spec.cols,
                                      spec.cell_size_m, r.start, r.heading, MotionParams()),
                               speed=0.0, simulator=arena.bodies[r.name])
             for r in spec.fleet}
    arena_host = ArenaHost(list(roles.values()), speed=0.0)
    stop = threading.Event()
    thread = threading.Thread(target=arena_host.run, args=(stop,), daemon=True)
    thread.start()
    yield arena, arena_host, roles, net.attach()
    stop.set()
    thread.join(10)
    assert not thread.is_alive()


def _send(client, robot: str, got: list, **request) -> threading.Thread:
    """``request`` to ``robot`` from a thread of its own; (robot, reply) lands in ``got``."""
    def ask() -> None:
        replies = client.get(Keys("unit", robot=robot).nav_cmd, payload=nav_payload(**request),
                             timeout_s=30)
        got.append((robot, NavReply.decode(replies[0])))
    thread = threading.Thread(target=ask, daemon=True)
    thread.start()
    return thread


def test_the_clock_starts_once_every_robot_s_navigation_is_up(host) -> None:
    arena, arena_host, roles, client = host
    ada = client.liveliness_token(Keys("unit", robot="ada").alive("navigation"))
    got: list = []
    _send(client, "ada", got, op="wait", settle_s=0.5)
    wait_for(lambda: roles["ada"].active(), 10, what="ada's wait to start")
    looks = arena_host.looks
    wait_for(lambda: arena_host.looks >= looks + 5, 10, what="the host to look again")
    assert arena.bodies["ada"].t_s == 0.0 and got == []  # bob's navigation is not up yet
    client.liveliness_token(Keys("unit", robot="bob").alive("navigation"))
    _send(client, "bob", got, op="wait", settle_s=0.5)
    wait_for(lambda: len(got) == 1, 20, what="ada's reply")
    ada.undeclare()  # her navigation is done: bob's reply need not wait for her next command
    wait_for(lambda: len(got) == 2, 20, what="bob's reply")
    assert {robot: reply.t_s for robot, reply in got} == {"ada": pytest.approx(0.5),
                                                          "bob": pytest.approx(0.5)}


def test_replies_of_one_period_go_out_in_the_file_s_order_each_after_the_next_command(
        host) -> None:
    """Ada and Bob end a wait in the same period: Bob hears of his only once Ada has asked for
    her next command, so whatever Ada told the fleet in between, Bob knows of it."""
    arena, arena_host, roles, client = host
    tokens = {name: client.liveliness_token(Keys("unit", robot=name).alive("navigation"))
              for name in ("ada", "bob")}
    got: list = []
    bob = _send(client, "bob", got, op="wait", settle_s=0.3)
    wait_for(lambda: roles["bob"].active(), 10, what="bob's wait to start")
    _send(client, "ada", got, op="wait", settle_s=0.3)
    wait_for(lambda: got, 20, what="the first reply")
    looks = arena_host.looks
    wait_for(lambda: arena_host.looks >= looks + 5, 10, what="the host to look again")
    assert [robot for robot, _ in got] == ["ada"]  # bob's waits for ada's next command
    _send(client, "ada", got, op="wait", settle_s=0.3)
    bob.join(20)
    tokens["bob"].undeclare()  # bob's navigation is done: the clock no longer waits for it
    wait_for(lambda: len(got) == 3, 20, what="ada's second reply")
    assert [robot for robot, _ in got] == ["ada", "bob", "ada"]
    assert got[0][1].t_s == got[1][1].t_s == pytest.approx(0.3)
    assert 0.6 <= got[2][1].t_s <= 0.6 + 0.021  # and a period of the step it ended in


def test_a_wait_needs_its_seconds() -> None:
    with pytest.raises(ValueError, match="wait needs settle_s"):
        NavRequest(op=NavOp.WAIT)
    assert NavRequest(op=NavOp.WAIT, settle_s=0.2).settle_s == 0.2
