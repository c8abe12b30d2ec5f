"""Record a mission into MCAP (both formats), read the ROS 2 one back with Foxglove's reader,
replay each into a fresh viewer: the same final map."""

from __future__ import annotations

import json
import math
import signal
import subprocess
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from common.bus import SessionOptions, open_bus
from common.keys import Keys
from common.mapfile import load_map
from common.procs import gridnav_command, spawn, stop, wait_for
from common.messages import NavStatus
from services.recording.record import channels_of, messages_of

REPO = Path(__file__).resolve().parents[2]
ROS_TOPICS = {"/map": "nav_msgs/msg/OccupancyGrid", "/odom": "nav_msgs/msg/Odometry",
              "/tf": "tf2_msgs/msg/TFMessage", "/sonar": "sensor_msgs/msg/Range",
              "/plan": "nav_msgs/msg/Path", "/path": "nav_msgs/msg/Path",
              "/cones": "visualization_msgs/msg/MarkerArray",
              "/ground_truth": "nav_msgs/msg/Odometry"}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, module_router: str) -> dict[str, Any]:
    """One mission on the seed's map, recorded in both formats at once."""
    router = module_router
    tmp = tmp_path_factory.mktemp("recorded")
    live = Keys(f"rec{tmp.name.replace('-', '')}")
    files = {"ros2": tmp / "run-ros2.mcap", "gridnav": tmp / "run-gridnav.mcap"}
    bus = open_bus(SessionOptions(connect=(router,)))
    recorders = [spawn(gridnav_command("record", "--out", str(path), "--format", fmt,
                                       "--connect", router, "--ns", live.ns), tmp / f"{fmt}.log")
                 for fmt, path in files.items()]
    try:
        # Each recorder opens its file, then declares its token (one key for both).
        wait_for(lambda: all(p.exists() for p in files.values())
                 and bool(bus.alive(live.alive("recorder"), 0.5)), 30, what="the recorders")
        res = subprocess.run(gridnav_command("run", "config/mappa.yaml", "--connect", router,
                                             "--ns", live.ns, "--out", str(tmp / "live"),
                                             "--report", str(tmp / "report.json")),
                             cwd=REPO, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr
        for r in recorders:
            r.send_signal(signal.SIGINT)
        for r in recorders:
            assert r.wait(15) == 0
    finally:
        bus.close()
        for r in recorders:
            stop(r)
    return {"files": files, "tmp": tmp,
            "report": json.loads((tmp / "report.json").read_text())}


def _ros_messages(path: Path) -> dict[str, list[Any]]:
    """Topic -> decoded messages, by Foxglove's own ROS 2 decoder (mcap-ros2-support)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[Any]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(decoded)
    return out


def test_ros2_recording_opens_in_foxglove_reader_with_the_runs_values(
        recorded: dict[str, Any]) -> None:
    from mcap.reader import make_reader

    path, report = recorded["files"]["ros2"], recorded["report"]
    spec = load_map(REPO / "config/mappa.yaml")
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    types = {summary.channels[c].topic: summary.schemas[summary.channels[c].schema_id]
             for c in summary.channels}
    for topic, typename in ROS_TOPICS.items():
        assert topic in types, f"no {topic} in {sorted(types)}"
        assert types[topic].name == typename and types[topic].encoding == "ros2msg"
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "reliable"
        assert qos[0]["durability"] == ("transient_local" if ch.topic == "/map" else "volatile")

    msgs = _ros_messages(path)
    c = spec.cell_size_m
    # The map: the arena's size, cones where the robot found them, unseen cells unknown.
    grid = msgs["/map"][-1]
    assert (grid.info.width, grid.info.height) == (spec.cols, spec.rows)
    assert math.isclose(grid.info.resolution, c, rel_tol=1e-6)
    assert (grid.info.origin.position.x, grid.info.origin.position.y) == (0.0, 0.0)
    data = np.array(grid.data, dtype=np.int8).reshape(spec.rows, spec.cols)
    cones = set(spec.cones())
    found = {(int(x), int(y)) for y, x in zip(*np.nonzero(data == 100))}
    assert found and found <= cones, f"cones on /map {found} not all real {cones}"
    for x, y in report["path"]:
        assert data[y, x] == 0, f"visited cell {(x, y)} is {data[y, x]} on /map"
    assert (data == -1).any(), "an unknown map shows no unseen cell"
    markers = msgs["/cones"][-1].markers
    assert {(round(p.x / c - 0.5), round(p.y / c - 0.5))
            for m in markers if m.action == 0 for p in m.points} == found
    # The robot's way: /path is the cells visited, odometry and truth end in the goal cell
    # (odometry goes out at a fixed rate: its last sample may be before the last stop).
    path = msgs["/path"][-1]
    assert [[round(p.pose.position.x / c - 0.5), round(p.pose.position.y / c - 0.5)]
            for p in path.poses] == report["path"]
    gx, gy = report["goal"]
    for topic in ("/odom", "/ground_truth"):
        last = msgs[topic][-1]
        pos = last.pose.pose.position
        assert (int(pos.x // c), int(pos.y // c)) == (gx, gy), (topic, pos)
    odom = msgs["/odom"][-1]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert msgs["/ground_truth"][-1].header.frame_id == "map"
    # Stamps are robot time: the last odometry is the mission's simulated time.
    stamp = odom.header.stamp.sec + odom.header.stamp.nanosec * 1e-9
    assert abs(stamp - report["sim_time_s"]) < 2.0, (stamp, report["sim_time_s"])
    frames = {(t.header.frame_id, t.child_frame_id) for m in msgs["/tf"]
              for t in m.transforms}
    assert {("map", "odom"), ("odom", "base_link"), ("base_link", "sonar_link")} <= frames
    ranges = [m.range for m in msgs["/sonar"]]
    assert any(r < 0.5 for r in ranges), "the sonar never saw a cone"
    assert all(r == math.inf or 0 <= r <= 2.55 for r in ranges)


@pytest.mark.parametrize("fmt", ["ros2", "gridnav"])
def test_replay_into_a_fresh_viewer(recorded: dict[str, Any], module_router: str, ns: str,
                                    fmt: str) -> None:
    router = module_router
    tmp: Path = recorded["tmp"]
    mcap_file = recorded["files"][fmt]
    if fmt == "gridnav":
        channels = channels_of(mcap_file)
        assert {"nxt/odom", "map/grid", "nav/status", "sim/truth"} <= set(channels)
        assert set(channels["map/grid"]["schemas"]) == {"gridnav.GridState", "gridnav.GridDelta"}
        assert channels["nxt/odom"]["schemas"] == ["gridnav.Odom"]
    # The gridnav messages are in either file as they went over Zenoh.
    outcomes = [st.outcome for st in map(NavStatus.decode, messages_of(mcap_file, "nav/status"))
                if st.outcome is not None]
    assert outcomes == ["reached"]
    replayed = Keys(ns + fmt)
    out = tmp / f"replayed-{fmt}"
    viewer = spawn(gridnav_command("viewer", "--out", str(out), "--connect", router,
                                   "--ns", replayed.ns), tmp / f"viewer-{fmt}.log")
    try:
        rep = subprocess.run(gridnav_command("replay", str(mcap_file), "--speed", "0",
                                             "--wait-for", "viewer", "--connect", router,
                                             "--ns", replayed.ns),
                             cwd=REPO, capture_output=True, text=True, timeout=120)
        assert rep.returncode == 0, rep.stderr
        # The outcome reached the viewer (it draws map.png then), so the run is in.
        wait_for(lambda: (out / "map.png").exists(), 30,
                 what="the replayed outcome to reach the viewer")
        viewer.send_signal(signal.SIGTERM)
        assert viewer.wait(30) == 0
    finally:
        stop(viewer)
    a = cv2.imread(str(tmp / "live" / "map.png"))
    b = cv2.imread(str(out / "map.png"))
    assert a is not None and b is not None and a.shape == b.shape
    assert np.array_equal(a, b), f"{int((a != b).any(axis=2).sum())} pixels differ"
