"""Goals as a service: ``gridnav run --stay``, ``nav/goal`` accepted or refused with a reason,
cancel, a flood of goals, a goal from a ROS 2 peer (rviz2's 2D Goal Pose) through the bridge."""

from __future__ import annotations

import json
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.messages import NavGoal, NavGoalReply
from common.procs import gridnav_command, spawn, stop, wait_for
from tests.support.ros_peer import RosPeer, goal_pose
from tests.support.watch import Watch

REPO = Path(__file__).resolve().parents[2]
# 6 x 4, start (0, 0), goal (2, 0); (5, 3) is walled in by the cones at (4, 3) and (5, 2).
POCKET = """%YAML:1.0
Dimensione:
   altezza: 4
   lunghezza: 6
Inizio:
   x: 0
   y: 0
Arrivo:
   x: 2
   y: 0
Ostacoli:
   numero_ostacoli: 3
   x: [4, 5, 1]
   y: [3, 2, 2]
DrawMap: 0
TerzoPunto: 0
"""


def _ask(bus: Any, keys: Keys, op: str = "go", to: tuple[int, int] | None = None) -> NavGoalReply:
    replies = bus.get(keys.nav_goal, payload=NavGoal(op=op, to=to, source="test").encode(),
                      timeout_s=5.0)
    assert replies, "no reply on nav/goal"
    return NavGoalReply.decode(replies[0])


def test_goals_while_it_runs_refusals_cancel_flood_and_a_ros2_goal_pose(
        router: str, ns: str, tmp_path: Path) -> None:
    keys = Keys(ns)
    mapfile = tmp_path / "pocket.yaml"
    mapfile.write_text(POCKET)
    bus = open_bus(SessionOptions(connect=(router,)))
    watch = Watch(bus, keys)
    run = spawn(gridnav_command("run", str(mapfile), "--stay", "--speed", "3", "--connect",
                                router, "--ns", ns, "--out", str(tmp_path / "run"),
                                "--report", str(tmp_path / "report.json")), tmp_path / "run.log")
    bridge = spawn(gridnav_command("ros2", "--domain", "7", "--connect", router, "--ns", ns),
                   tmp_path / "ros2.log")
    peer = RosPeer(router)
    try:
        wait_for(lambda: watch.idle_at((2, 0)), 60, what="the first goal reached, then idle")
        assert watch.statuses[-1].distance == 0
        # Refused, with a reason; nothing moves.
        for to, reason in (((6, 0), "outside"), ((-1, 0), "outside"), ((4, 3), "on_cone"),
                           ((5, 3), "unreachable")):
            r = _ask(bus, keys, to=to)
            assert not r.accepted and r.reason == reason, (to, r)
        r = _ask(bus, keys, op="cancel")
        assert not r.accepted and r.reason == "no_goal"
        bad = bus.get(keys.nav_goal, payload=b"\x93garbage", timeout_s=5.0)
        assert not NavGoalReply.decode(bad[0]).accepted
        assert watch.idle_at((2, 0))
        # Accepted: the robot drives there, the world agreeing.
        r = _ask(bus, keys, to=(0, 3))
        assert r.accepted and tuple(r.goal) == (0, 3), r
        wait_for(lambda: watch.idle_at((0, 3)), 60, what="the robot at (0, 3)")
        wait_for(lambda: watch.true_cell() == (0, 3), 10, what="the truth at (0, 3)")
        # A flood of 12 goals at once: one per 0.25 s taken, the rest refused as too often.
        t0 = time.monotonic()
        with ThreadPoolExecutor(12) as pool:
            replies = list(pool.map(lambda x: _ask(bus, keys, to=(x % 4, 0)), range(12)))
        elapsed = time.monotonic() - t0
        taken = [r for r in replies if r.accepted]
        assert 1 <= len(taken) <= 1 + elapsed / 0.25, (elapsed, replies)
        assert all(r.reason == "too_often" for r in replies if not r.accepted), replies
        wait_for(lambda: watch.statuses[-1].goal == tuple(taken[-1].goal), 10,
                 what="the last goal taken in the status")
        goal = tuple(watch.statuses[-1].goal)
        wait_for(lambda: watch.idle_at(goal), 60, what=f"the robot at {goal}")
        # Cancel while it drives: it stops short, and waits.
        n = len(watch.statuses)
        r = _ask(bus, keys, to=(5, 0))
        assert r.accepted
        wait_for(lambda: any(s.state == "moving" for s in watch.statuses[n:]), 20,
                 what="the robot to drive off")
        r = _ask(bus, keys, op="cancel")
        assert r.accepted, r
        wait_for(lambda: any(s.state == "cancelled" for s in watch.statuses[n:]), 20,
                 what="the cancelled goal")
        wait_for(lambda: watch.statuses[-1].state == "idle", 20, what="idle after the cancel")
        stopped = tuple(watch.statuses[-1].cell)
        assert stopped != (5, 0)
        # rviz2's "2D Goal Pose" through the bridge: a PoseStamped in the middle of (3, 1).
        # A goal pose is a message, not a request: within 0.25 s of the cancel it is refused
        # as too often, and, as a user clicks again, it is sent again until it is taken.
        def ros_goal_taken() -> bool:
            goal = watch.statuses[-1].goal
            if goal is not None and tuple(goal) == (3, 1):
                return True
            peer.publish("/goal_pose", "geometry_msgs/msg/PoseStamped",
                         goal_pose(peer.ts, 3.5 * 0.30, 1.5 * 0.30))
            return False

        wait_for(ros_goal_taken, 20, interval_s=0.5, what="the ROS 2 goal (3, 1) taken")
        wait_for(lambda: watch.idle_at((3, 1)), 60, what="the robot at the ROS 2 goal (3, 1)")
        wait_for(lambda: watch.true_cell() == (3, 1), 10, what="the truth at (3, 1)")
        # Stopping a --stay run ends it with the last goal's outcome.
        run.send_signal(signal.SIGINT)
        assert run.wait(60) == 0, (tmp_path / "run.log").read_text()[-2000:]
        report = json.loads((tmp_path / "report.json").read_text())
        assert report["reached"] and report["goal"] == [3, 1] and report["true_cell"] == [3, 1]
        assert report["collisions"] == 0
    finally:
        peer.close()
        bus.close()
        stop(run)
        stop(bridge)


def test_a_fleet_robot_gets_a_new_goal_and_the_fleet_is_planned_again(
        router: str, ns: str, tmp_path: Path) -> None:
    # fleet_open: ada (0,0)->(5,3), bob (5,0)->(0,3), cy (0,3)->(5,0); a cone at (2, 2).
    keys = Keys(ns)
    bus = open_bus(SessionOptions(connect=(router,)))
    watches = {n: Watch(bus, keys.of(n)) for n in ("ada", "bob", "cy")}
    run = spawn(gridnav_command("run", "config/maps/fleet_open.yaml", "--stay", "--connect",
                                router, "--ns", ns, "--no-draw", "--out", str(tmp_path / "run"),
                                "--report", str(tmp_path / "report.json")), tmp_path / "run.log")
    try:
        for name, goal in (("ada", (5, 3)), ("bob", (0, 3)), ("cy", (5, 0))):
            wait_for(lambda w=watches[name], g=goal: w.idle_at(g), 90,
                     what=f"{name} at its goal {goal}, idle")
        ada = keys.of("ada")
        for to, reason in (((0, 3), "taken"), ((2, 2), "on_cone"), ((9, 9), "outside")):
            r = _ask(bus, ada, to=to)
            assert not r.accepted and r.reason == reason, (to, r)
        r = _ask(bus, ada, op="cancel")
        assert not r.accepted and r.reason == "fleet"
        r = _ask(bus, ada, to=(2, 0))
        assert r.accepted, r
        wait_for(lambda: watches["ada"].idle_at((2, 0)), 90, what="ada at her new goal")
        wait_for(lambda: watches["ada"].true_cell() == (2, 0), 10, what="ada's truth at (2, 0)")
        assert watches["bob"].true_cell() == (0, 3) and watches["cy"].true_cell() == (5, 0)
        run.send_signal(signal.SIGINT)
        assert run.wait(60) == 0, (tmp_path / "run.log").read_text()[-2000:]
        report = json.loads((tmp_path / "report.json").read_text())
        assert report["robots"]["ada"]["goal"] == [2, 0] and report["robots"]["ada"]["reached"]
        assert all(r["reached"] for r in report["robots"].values())
        assert report["robot_collisions"] == 0
    finally:
        bus.close()
        stop(run)
