"""The operator page's server-side checks: nothing bad reaches the bus."""

from __future__ import annotations

from common.grid_model import GridModel
from common.keys import Keys
from common.messages import CmdVel, NavGoal, NavGoalReply, SimTruth
from common.rates import Latest
from services.viewer.controls import Controls
from tests.support.memory_bus import MemoryBus


def _controls(robots: tuple[str, ...] = ()) -> tuple[Controls, list[bytes], list[NavGoal]]:
    net = MemoryBus()
    keys = Keys("unit")
    bus, other = net.attach(), net.attach()
    twists: list[bytes] = []
    goals: list[NavGoal] = []
    for k in ([keys.of(r) for r in robots] or [keys]):
        other.subscribe(k.cmd_vel, lambda _k, p: twists.append(p))

        def answer(req, goals=goals) -> None:
            goals.append(NavGoal.decode(req.payload))
            req.reply(NavGoalReply(accepted=True, goal=goals[-1].to).encode())
            req.finish()
        other.queryable(k.nav_goal, answer)
    model = GridModel(3, 4, (0, 0), (3, 2))
    return Controls(bus, keys, robots, lambda: model, lambda: {"": (0, 0)},
                    lambda: set()), twists, goals


def test_bad_requests_are_refused_with_a_reason_and_send_nothing() -> None:
    c, twists, goals = _controls()
    cases = [("goal", {"robot": "zed", "x": 1, "y": 1}, "no_robot"),
             ("goal", {"robot": "", "x": 4, "y": 0}, "outside"),
             ("goal", {"robot": "", "x": -1, "y": 0}, "outside"),
             ("goal", {"robot": "", "x": 1.5, "y": 0}, "bad_request"),
             ("goal", {"robot": "", "x": True, "y": 0}, "bad_request"),
             ("goal", [1, 2], "bad_request"),
             ("teleop", {"robot": "", "v": 1.5, "w": 0}, "beyond_limits"),
             ("teleop", {"robot": "", "v": float("nan")}, "bad_request"),
             ("cone", {"x": 0, "y": 0}, "robot_there"),
             ("launch", {}, "bad_request")]
    for action, body, reason in cases:
        answer = c.handle(action, body)
        assert not answer["accepted"] and answer["reason"] == reason, (action, body, answer)
    assert twists == [] and goals == []
    assert c.handle("goal", {"robot": "", "x": 2, "y": 1})["accepted"]
    assert goals[-1].to == (2, 1) and goals[-1].source == "page"
    assert c.handle("teleop", {"robot": "", "v": 0.1, "w": -1.0})["accepted"]
    assert CmdVel.decode(twists[-1]) == CmdVel(linear_mps=0.1, angular_radps=-1.0)


def test_a_flood_of_clicks_is_cut_to_the_rate() -> None:
    c, _, goals = _controls(("ada", "bob"))
    answers = [c.handle("goal", {"robot": "bob", "x": 1, "y": 1}) for _ in range(40)]
    taken = [a for a in answers if a["accepted"]]
    assert 1 <= len(taken) <= 12 and len(goals) == len(taken)
    assert all(a["reason"] == "too_often" for a in answers if not a["accepted"])


def test_latest_decodes_only_the_newest() -> None:
    calls: list[bytes] = []

    def decode(p: bytes) -> SimTruth:
        calls.append(p)
        return SimTruth.decode(p)
    latest = Latest(decode)
    for i in range(5):
        latest.post(SimTruth(t_s=float(i), x_m=0, y_m=0, yaw_rad=0).encode())
    latest.post(b"garbage")
    latest.post(SimTruth(t_s=9.0, x_m=0, y_m=0, yaw_rad=0).encode())
    assert latest.value.t_s == 9.0 and len(calls) == 1
    latest.post(b"garbage")
    assert latest.value.t_s == 9.0  # a bad one: the last good value stands
