"""``gridnav record``: keep a run in an MCAP file.

Recording subscribes to everything under the namespace. Two formats:

- ``ros2`` (the default): a ROS 2-profile MCAP (:mod:`.ros2_file`): the
  run as ROS 2 topics (``/map``, ``/odom``, ``/tf``, ...; see
  :mod:`common.ros2.view`) in CDR, which Foxglove and ``ros2 bag`` open, and
  every gridnav message as it was, in ``/gridnav/<key>`` envelopes;
- ``gridnav``: one MCAP channel per key and message schema (``map/grid``
  carries two: GridState and GridDelta), each schema stored with a JSON
  description of its fields, messages in their msgpack bytes (message
  encoding ``msgpack``).

Messages are stamped (MCAP log time) with the wall time they arrived; ROS
headers carry robot time. ``gridnav replay`` publishes either format again.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO

from common.bus import Bus, Inbox
from common.errors import MessageError
from common.keys import Keys
from common.grid_replica import fetch_state
from common.messages import SCHEMAS, unpack
from common.ros2.view import RosView, feed_quietly

logger = logging.getLogger(__name__)

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "gridnav-fields+json"
_BY_NAME = {cls.SCHEMA: cls for cls in SCHEMAS}


def schema_description(name: str) -> bytes:
    """The fields of a schema, as JSON (for MCAP readers that know nothing of gridnav)."""
    cls = _BY_NAME.get(name)
    if cls is None:
        return json.dumps({"schema": name, "fields": None}).encode()
    fields = {f.name: str(f.type) for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    return json.dumps({"schema": name, "version": cls.VERSION, "fields": fields}).encode()


FORMATS = ("ros2", "gridnav")


def schema_of(payload: bytes) -> str:
    """A gridnav payload's schema name, 'raw' for what is not one."""
    try:
        body = unpack(payload)
        schema = body.get("_s") if isinstance(body, dict) else None
    except MessageError:
        schema = None
    return schema if isinstance(schema, str) else "raw"


class Recorder:
    """Writes everything published under the namespace into the MCAP file ``out``."""

    def __init__(self, bus: Bus, keys: Keys, out: Path, fmt: str = "ros2") -> None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown recording format {fmt!r}")
        self.bus, self.keys = bus, keys
        self.out = out
        self.format = fmt
        self.ros: Any = None    # the ROS 2 writer (format ros2)
        self.view: RosView | None = None
        self._file: BinaryIO | None = None
        self.writer: Any = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence = 0
        self.inbox = Inbox(maxsize=1_000_000)
        self.messages = 0
        self._token: object | None = None  # alive/recorder, once the file is open
        bus.subscribe(keys.all_keys, lambda k, p: self.inbox.post(k, (time.time_ns(), p)))

    def _channel(self, key: str, payload: bytes) -> int:
        name = schema_of(payload)
        channel = self._channels.get((key, name))
        if channel is None:
            schema_id = self._schemas.get(name)
            if schema_id is None:
                schema_id = self.writer.register_schema(name, SCHEMA_ENCODING,
                                                        schema_description(name))
                self._schemas[name] = schema_id
            channel = self.writer.register_channel(key, MESSAGE_ENCODING, schema_id,
                                                   {"schema": name})
            self._channels[(key, name)] = channel
        return channel

    def write(self, full_key: str, stamp_ns: int, payload: bytes) -> None:
        key = self.keys.relative(full_key)
        if key.startswith("alive/"):
            return
        if self.ros is not None:
            self.ros.write_envelope(key, schema_of(payload), payload, stamp_ns)
            assert self.view is not None
            for sample in feed_quietly(self.view, key, payload):
                self.ros.write(sample.topic, sample.typename, sample.msg, stamp_ns,
                               sample.latched)
            self.messages += 1
            return
        self._sequence += 1
        self.writer.add_message(self._channel(key, payload), log_time=stamp_ns, data=payload,
                                publish_time=stamp_ns, sequence=self._sequence)
        self.messages += 1

    def run(self, stop: threading.Event) -> int:
        from mcap.writer import Writer

        from services.recording.ros2_file import Ros2Writer

        self._file = open(self.out, "wb")
        if self.format == "ros2":
            self.ros = self.writer = Ros2Writer(self._file)
            # A recording that joined late, or missed a delta, asks for the full grid.
            self.view = RosView(fetch_grid=lambda: fetch_state(self.bus, self.keys, 1.0))
        else:
            self.writer = Writer(self._file)
            self.writer.start(profile="", library="nxt-gridnav")
        self._token = self.bus.liveliness_token(self.keys.alive("recorder"))
        logger.info("recording %s into %s", self.keys.all_keys, self.out)
        while not stop.is_set():
            item = self.inbox.get(0.1)
            if item is not None:
                self.write(item[0], *item[1])
        return 0

    def close(self) -> None:
        try:
            if self.writer is not None:
                for key, (stamp, payload) in self.inbox.drain():
                    self.write(key, stamp, payload)
                self.writer.finish()
                logger.info("recorded %d messages on %d channels", self.messages,
                            self.ros.channels if self.ros is not None else len(self._channels))
        finally:
            if self._file is not None:
                self._file.close()
            self.bus.close()


def channels_of(path: Path) -> dict[str, Any]:
    """Topic -> message count and schema names, from an MCAP file's summary (for tests, tools)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        out: dict[str, Any] = {}
        for cid, ch in summary.channels.items():
            entry = out.setdefault(ch.topic, {"messages": 0, "schemas": []})
            entry["messages"] += summary.statistics.channel_message_counts.get(cid, 0)
            entry["schemas"].append(summary.schemas[ch.schema_id].name)
        return out


def messages_of(path: Path, topic: str) -> list[bytes]:
    """The gridnav payloads recorded on key ``topic`` (without its namespace), in recorded
    order, from a recording in either format."""
    from mcap.reader import make_reader

    from services.recording.ros2_file import PROFILE, envelopes

    with open(path, "rb") as f:
        reader = make_reader(f)
        if reader.get_header().profile == PROFILE:
            return [data for _, key, data in envelopes(reader) if key == topic]
        return [message.data for _, _, message in
                reader.iter_messages(topics=[topic], log_time_order=True)]
