"""``gridnav ros2`` seen by a ROS 2 peer written from rmw_zenoh's documented protocol only.

The peer below uses none of the bridge's code: its keys, attachment layout and
liveliness tokens follow ``../shared/ROS2-FACTS.md`` (rmw_zenoh's design notes);
type hashes and CDR come from rosbags' Jazzy type store, computed from the
message definitions.
"""

from __future__ import annotations

import math
import struct
import subprocess
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

from common.mapfile import load_map
from common.procs import gridnav_command, spawn, stop, wait_for
from tests.conftest import running_router
from tests.support.ros_peer import DOMAIN, RosPeer, data_key, store, twist

REPO = Path(__file__).resolve().parents[2]
MAP = REPO / "config/maps/known.yaml"


@pytest.fixture
def ros_router(tmp_path: Path) -> Iterator[str]:
    """The ROS 2 side's own router (as rmw_zenohd would be)."""
    (tmp_path / "ros").mkdir()
    with running_router(tmp_path / "ros") as endpoint:
        yield endpoint


@pytest.fixture
def roles(router: str, ros_router: str, ns: str, tmp_path: Path) -> Iterator[dict[str, Any]]:
    common = ["--connect", router, "--ns", ns]
    procs = {}
    try:
        # The bridge joins both networks: gridnav's and the ROS 2 one.
        procs["bridge"] = spawn(gridnav_command("ros2", "--domain", str(DOMAIN),
                                                "--ros-connect", ros_router, *common),
                                tmp_path / "ros2.log")
        procs["mapping"] = spawn(gridnav_command("mapping", "--map", str(MAP), *common),
                                 tmp_path / "mapping.log")
        procs["robot"] = spawn(gridnav_command("robot", "--map", str(MAP), "--speed", "4",
                                               *common), tmp_path / "robot.log")
        yield {"procs": procs, "common": common, "tmp": tmp_path}
    finally:
        for p in procs.values():
            stop(p)


def test_ros2_peer_sees_the_graph_odom_map_and_drives_with_a_twist(
        ros_router: str, roles: dict[str, Any]) -> None:
    spec = load_map(MAP)
    c = spec.cell_size_m
    peer = RosPeer(ros_router)
    try:
        peer.subscribe("/odom", "nav_msgs/msg/Odometry")
        peer.subscribe("/path", "nav_msgs/msg/Path")

        # The graph: the node, its publishers and subscriptions, as rmw_zenoh names them.
        def graph_ready() -> bool:
            g = peer.graph()
            return any("/MP/" in t and "/%odom/" in t for t in g) and \
                any("/NN/" in t for t in g)
        wait_for(graph_ready, 30, what="the bridge's node and /odom publisher in the graph")
        graph = peer.graph()
        node = [t for t in graph if "/NN/" in t]
        assert len(node) == 1 and node[0].endswith("/NN/%/%/gridnav_bridge"), node
        zid = node[0].split("/")[2]
        odom_hash = store().hash_rihs01("nav_msgs/msg/Odometry")
        assert any(t.startswith(f"@ros2_lv/{DOMAIN}/{zid}/0/") and
                   f"/MP/%/%/gridnav_bridge/%odom/nav_msgs::msg::dds_::Odometry_/{odom_hash}/"
                   in t for t in graph), graph
        for topic, typename in (("cmd_vel", "geometry_msgs::msg::dds_::Twist_"),
                                ("goal_pose", "geometry_msgs::msg::dds_::PoseStamped_")):
            assert any(f"/MS/%/%/gridnav_bridge/%{topic}/{typename}/" in t for t in graph), topic

        # A mission: /odom follows the robot along its path.
        res = subprocess.run(gridnav_command("navigation", "--map", str(MAP), *roles["common"]),
                             cwd=REPO, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]
        wait_for(lambda: bool(peer.got("/path")) and
                 len(peer.got("/path")[-1][0].poses) == 10, 20, what="/path of the whole way")
        cells = [(round(p.pose.position.x / c - 0.5), round(p.pose.position.y / c - 0.5))
                 for p in peer.got("/path")[-1][0].poses]
        assert cells[0] == spec.start and cells[-1] == spec.goal
        odom = peer.got("/odom")
        seen = []
        for msg, _ in odom:
            pos = msg.pose.pose.position
            cell = (int(pos.x // c), int(pos.y // c))
            if not seen or seen[-1] != cell:
                seen.append(cell)
        # The robot's belief: on the path, or beside it where odometry drifted by a few cm
        # over a cell's edge (the robot squares itself on the lines it crosses).
        assert all(min(abs(x - a) + abs(y - b) for a, b in cells) <= 1 for x, y in seen), seen
        end = odom[-1][0].pose.pose.position
        assert math.hypot(end.x - (spec.goal[0] + 0.5) * c, end.y - (spec.goal[1] + 0.5) * c) < 0.2
        assert len(seen) >= len(cells) // 2, "odometry skipped most of the way"
        # Every sample carries rmw_zenoh's attachment: sequence, source time, GID.
        seqs = []
        for _, att in odom:
            assert len(att) == 8 + 8 + 1 + 16, att
            seq, src_ns, n = struct.unpack_from("<qqB", att)
            assert n == 16 and abs(src_ns - time.time_ns()) < 300e9
            seqs.append(seq)
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)

        # /map is transient local: a subscriber that joins now still gets it, and it is the map.
        peer.subscribe("/map", "nav_msgs/msg/OccupancyGrid", late=True)
        wait_for(lambda: bool(peer.got("/map")), 20, what="/map for a late subscriber")
        grid = peer.got("/map")[-1][0]
        assert (grid.info.width, grid.info.height) == (spec.cols, spec.rows)
        assert math.isclose(grid.info.resolution, c, rel_tol=1e-6)
        data = np.asarray(grid.data).reshape(spec.rows, spec.cols)
        assert {(int(x), int(y)) for y, x in zip(*np.nonzero(data == 100))} == set(spec.cones())
        assert (data != -1).all(), "a known map has no unknown cell"

        # Teleop: a Twist from the peer drives the robot (the mission is over, it is idle).
        before = peer.got("/odom")[-1][0].pose.pose.position
        yaw0 = 0.0
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            peer.publish("/cmd_vel", "geometry_msgs/msg/Twist", twist(peer.ts, 0.0, 1.0))
            time.sleep(0.05)  # a teleop's publishing rate, not a wait for a condition

        def turned() -> bool:
            q = peer.got("/odom")[-1][0].pose.pose.orientation
            return abs(math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) - yaw0) > 0.3
        wait_for(turned, 10, what="the robot to turn on /cmd_vel")
        after = peer.got("/odom")[-1][0].pose.pose.position
        assert math.hypot(after.x - before.x, after.y - before.y) < 0.1  # turned in place
        # A Twist beyond the limits moves nothing, and the bridge lives on.
        n = len(peer.got("/odom"))
        peer.publish("/cmd_vel", "geometry_msgs/msg/Twist", twist(peer.ts, 50.0, 0.0))
        peer.session.put(data_key("/cmd_vel", "geometry_msgs/msg/Twist"), b"\x00\x01\x00\x00junk")
        wait_for(lambda: len(peer.got("/odom")) > n + 10, 10, what="odometry after bad twists")
        last = peer.got("/odom")[-1][0]
        assert abs(last.twist.twist.linear.x) < 0.05
        assert roles["procs"]["bridge"].poll() is None
        log = (roles["tmp"] / "ros2.log").read_text()
        assert "beyond the teleop limits" in log and "not a Twist" in log
    finally:
        peer.close()
