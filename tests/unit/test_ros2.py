"""gridnav as ROS 2: the topics a view makes of the messages, rmw_zenoh's keys and tokens."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.grid_model import GridModel
from common.messages import NavStatus, Observation, Odom, Sonar
from common.ros2 import types as rt
from common.ros2.view import RosView, topic_of
from services.ros2 import rmw


def _unknown_state() -> bytes:
    return GridModel(3, 4, (0, 0), (3, 2), unknown_map=True, cell_size_m=0.5).to_state().encode()


def test_an_unknown_map_is_unknown_until_seen() -> None:
    view = RosView()
    first = view.feed("map/grid", _unknown_state())
    assert [s.topic for s in first] == ["/map", "/cones"] and first[0].latched
    grid = first[0].msg
    assert (grid.info.width, grid.info.height, grid.info.resolution) == (4, 3, 0.5)
    data = np.asarray(grid.data).reshape(3, 4)
    assert data[0, 0] == 0 and (data.reshape(-1)[1:] == -1).all()
    seen = view.feed("map/observe", Observation(cells=((1, 0, False), (0, 1, True))).encode())
    data = np.asarray(seen[0].msg.data).reshape(3, 4)
    assert data[0, 1] == 0 and data[1, 0] == -1  # a cone is 100 once the mapping role says so
    assert view.feed("map/observe", Observation(cells=((1, 0, False),)).encode()) == []
    moved = view.feed("nav/status", NavStatus(state="moving", cell=(2, 2), heading="N").encode())
    assert {s.name for s in moved} >= {"path", "map"}
    grid = next(s.msg for s in moved if s.name == "map")
    assert np.asarray(grid.data).reshape(3, 4)[2, 2] == 0


def test_a_fleet_robot_gets_its_namespace_and_frames() -> None:
    view = RosView("/lab")
    out = view.feed("ada-2/nxt/odom", Odom(t_s=2.5, x_m=1.0, y_m=0.5, yaw_rad=math.pi / 2,
                                            v_mps=0.1, w_radps=0.0).encode())
    odom, tf = out
    assert odom.topic == "/lab/ada_2/odom" and tf.topic == "/lab/ada_2/tf"
    assert (odom.msg.header.frame_id, odom.msg.child_frame_id) == ("ada_2/odom", "ada_2/base_link")
    assert odom.msg.header.stamp.sec == 2 and odom.msg.header.stamp.nanosec == 500_000_000
    assert math.isclose(rt.quaternion_yaw(odom.msg.pose.pose.orientation), math.pi / 2)
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.msg.transforms] == \
        [("map", "ada_2/odom"), ("ada_2/odom", "ada_2/base_link")]
    assert topic_of("map", "", "/lab") == "/lab/map"


def test_no_echo_is_an_infinite_range() -> None:
    view = RosView()
    far, _ = view.feed("nxt/sonar", Sonar(t_s=1.0, range_cm=255, mount_rad=0.0).encode())
    near, tf = view.feed("nxt/sonar", Sonar(t_s=1.1, range_cm=24, mount_rad=1.0).encode())
    assert far.msg.range == math.inf and math.isclose(near.msg.range, 0.24, rel_tol=1e-6)
    assert math.isclose(rt.quaternion_yaw(tf.msg.transforms[0].transform.rotation), 1.0)


def test_every_sample_serializes_and_reads_back() -> None:
    view = RosView()
    samples = view.feed("map/grid", _unknown_state())
    samples += view.feed("nxt/odom", Odom(t_s=1, x_m=0, y_m=0, yaw_rad=0, v_mps=0,
                                          w_radps=0).encode())
    for s in samples:
        back = rt.deserialize(rt.serialize(s.msg, s.typename), s.typename)
        assert type(back).__name__ == type(s.msg).__name__
    with pytest.raises(ValueError):
        rt.deserialize(b"\x00\x01\x00\x00\x01", "nav_msgs/msg/Odometry")


def test_rmw_zenoh_names_as_its_design_notes_write_them() -> None:
    # The examples of rmw_zenoh's docs/design.md (../shared/ROS2-FACTS.md).
    assert rmw.data_key(0, "/chatter", "std_msgs/msg/String") == (
        "0/chatter/std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    assert rmw.qos_text(depth=7) == "::,7:,:,:,,"
    assert rmw.qos_text() == "::,:,:,:,,"
    node = rmw.Node(2, "8b20917502ee955ac4476e0266340d5c", "", "talker")
    assert node.endpoint_token(10, "MP", "/chatter", "std_msgs/msg/String", "::,7:,:,:,,") == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        "std_msgs::msg::dds_::String_/"
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,")
    assert rmw.Node(0, "z", "/lab", "n").token() == "@ros2_lv/0/z/0/0/NN/%/%lab/n"
    gid = bytes(range(16))
    assert rmw.parse_attachment(rmw.attachment(5, 123, gid)) == (5, 123, gid)
    with pytest.raises(ValueError):
        rmw.parse_attachment(b"\x00" * 10)
    for bad in ("lab", "/lab/", "/9lab", "/la-b"):
        with pytest.raises(ValueError):
            rmw.check_ros_namespace(bad)
