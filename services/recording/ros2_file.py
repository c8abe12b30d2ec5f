"""ROS 2-profile MCAP: what Foxglove, Lichtblick, Rerun and ``ros2 bag`` open.

The header's profile is ``ros2``; each schema is a ROS 2 type's ``.msg`` text
with its dependencies (encoding ``ros2msg``), each channel a topic in CDR
(encoding ``cdr``) whose metadata carries ``offered_qos_profiles`` as rosbag2
writes it. Next to the ROS topics (:mod:`common.ros2.view`) the file keeps
every gridnav message as it went over Zenoh, on ``/gridnav/<key>`` of type
``gridnav_msgs/msg/Envelope`` (its definition is in the file, so a ROS tool
can still read it), which is what ``gridnav replay`` publishes again.
"""

from __future__ import annotations

from typing import Any, BinaryIO, Iterator

from common.ros2 import types as rt

PROFILE = "ros2"
GRIDNAV_PREFIX = "/gridnav/"


def qos_yaml(latched: bool) -> str:
    """``offered_qos_profiles`` for one publisher: reliable, keep last, transient local if latched."""
    from io import StringIO

    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    from rosbags.rosbag2.metadata import dump_qos_v9
    from ruamel.yaml import YAML

    never = QosTime(0, 0)
    qos = Qos(QosHistory.KEEP_LAST, 1 if latched else 10, QosReliability.RELIABLE,
              QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
              never, never, QosLiveliness.AUTOMATIC, never, False)
    stream = StringIO()
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    yaml.dump(dump_qos_v9([qos]), stream)
    return stream.getvalue().strip()


def envelope_topic(key: str) -> str:
    """The topic a gridnav key is kept on (ROS names take no '-')."""
    return GRIDNAV_PREFIX + key.replace("-", "_")


class Ros2Writer:
    """Writes ROS 2 messages into a ROS 2-profile MCAP file, one channel a topic."""

    def __init__(self, out: BinaryIO) -> None:
        from mcap.writer import Writer

        self.writer = Writer(out)
        self.writer.start(profile=PROFILE, library="nxt-gridnav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0

    def _channel(self, topic: str, typename: str, latched: bool) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            schema = self._schemas.get(typename)
            if schema is None:
                schema = self.writer.register_schema(typename, "ros2msg",
                                                     rt.msgdef(typename).encode())
                self._schemas[typename] = schema
            channel = self.writer.register_channel(
                topic, "cdr", schema, {"offered_qos_profiles": qos_yaml(latched)})
            self._channels[topic] = channel
        return channel

    def write(self, topic: str, typename: str, msg: Any, log_ns: int,
              latched: bool = False) -> None:
        self._sequence += 1
        self.writer.add_message(self._channel(topic, typename, latched), log_time=log_ns,
                                data=rt.serialize(msg, typename), publish_time=log_ns,
                                sequence=self._sequence)

    def write_envelope(self, key: str, schema: str, payload: bytes, log_ns: int) -> None:
        self.write(envelope_topic(key), rt.ENVELOPE,
                   rt.build(rt.ENVELOPE, {"key": key, "schema": schema, "data": payload}), log_ns)

    @property
    def channels(self) -> int:
        return len(self._channels)

    def finish(self) -> None:
        self.writer.finish()


def envelopes(reader: Any) -> Iterator[tuple[int, str, bytes]]:
    """(log time, key, payload) of the gridnav messages a ROS 2 recording keeps, in time order."""
    for schema, channel, message in reader.iter_messages(log_time_order=True):
        if schema is None or schema.name != rt.ENVELOPE:
            continue
        try:
            env = rt.deserialize(message.data, rt.ENVELOPE)
        except ValueError:
            continue
        yield message.log_time, str(env.key), bytes(env.data)
