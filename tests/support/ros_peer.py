"""A minimal ROS 2 peer written from rmw_zenoh's documented protocol only (tests).

It uses none of the bridge's code: its keys, attachment layout and liveliness
tokens follow ``../shared/ROS2-FACTS.md`` (rmw_zenoh's design notes); type
hashes and CDR come from rosbags' Jazzy type store, computed from the message
definitions.
"""

from __future__ import annotations

import struct
import threading
import time
from typing import Any

DOMAIN = 7


def store() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def data_key(topic: str, typename: str) -> str:
    pkg, kind, name = typename.split("/")
    return (f"{DOMAIN}/{topic.lstrip('/')}/{pkg}::{kind}::dds_::{name}_/"
            f"{store().hash_rihs01(typename)}")


class RosPeer:
    """A minimal rmw_zenoh peer: subscribes, publishes with attachments, reads the graph."""

    def __init__(self, endpoint: str) -> None:
        import zenoh

        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(conf)
        self.ts = store()
        self.samples: dict[str, list[tuple[Any, bytes]]] = {}
        self.arrivals: dict[str, list[float]] = {}  # wall time of each sample's callback
        self.lock = threading.Lock()
        self.gid = bytes(range(16))
        self.seq = 0
        self._subs: list[Any] = []

    def subscribe(self, topic: str, typename: str, late: bool = False) -> None:
        import zenoh.ext

        def on_sample(sample: Any) -> None:
            msg = self.ts.deserialize_cdr(sample.payload.to_bytes(), typename)
            att = sample.attachment.to_bytes() if sample.attachment is not None else b""
            with self.lock:
                self.samples.setdefault(topic, []).append((msg, att))
                self.arrivals.setdefault(topic, []).append(time.time())

        key = data_key(topic, typename)
        if late:  # TRANSIENT_LOCAL, as rmw_zenoh subscribes: ask publishers for their cache
            self._subs.append(zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True)))
        else:
            self._subs.append(self.session.declare_subscriber(key, on_sample))

    def got(self, topic: str) -> list[tuple[Any, bytes]]:
        with self.lock:
            return list(self.samples.get(topic, []))

    def publish(self, topic: str, typename: str, msg: Any) -> None:
        self.seq += 1
        att = struct.pack("<qqB", self.seq, time.time_ns(), 16) + self.gid
        self.session.put(data_key(topic, typename), bytes(self.ts.serialize_cdr(msg, typename)),
                         attachment=att)

    def graph(self) -> list[str]:
        return [str(r.ok.key_expr) for r in
                self.session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=2.0)
                if r.ok is not None]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()



def twist(ts: Any, v: float, w: float) -> Any:
    T, V = ts.types["geometry_msgs/msg/Twist"], ts.types["geometry_msgs/msg/Vector3"]
    return T(linear=V(v, 0.0, 0.0), angular=V(0.0, 0.0, w))


def goal_pose(ts: Any, x: float, y: float) -> Any:
    t = ts.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](0, 0), frame_id="map")
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x, y, 0.0),
                                       orientation=t["geometry_msgs/msg/Quaternion"](0, 0, 0, 1))
    return t["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
