"""``gridnav record`` and ``gridnav replay``: keep a run in an MCAP file, publish it again.

Recording subscribes to everything under the namespace and writes one MCAP
channel per key and message schema (``map/grid`` carries two: GridState and
GridDelta). Each schema is stored with a JSON description of its fields;
messages keep their msgpack bytes (message encoding ``msgpack``), stamped
with the wall time they arrived.

Replaying publishes the messages again, in order, under any namespace, at
their recorded pace times ``--speed`` (0: as fast as possible). It also
answers ``map/grid`` queries with the grid as replayed so far, so a viewer
can join a replay as it joins a live run.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from pathlib import Path
from typing import Any

from common.bus import Bus, Inbox, Request
from common.errors import ConfigError, GridnavError, MessageError
from common.keys import Keys
from common.messages import SCHEMAS, GridDelta, GridState, unpack
from services.mapping.grid import GridModel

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


class Recorder:
    def __init__(self, bus: Bus, keys: Keys, out: Path) -> None:
        from mcap.writer import Writer

        self.bus, self.keys = bus, keys
        self.out = out
        self._file = open(out, "wb")
        self.writer = Writer(self._file)
        self.writer.start(profile="", library="nxt-gridnav")
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._sequence = 0
        self.inbox = Inbox(maxsize=1_000_000)
        self.messages = 0
        bus.subscribe(keys.all_keys, lambda k, p: self.inbox.post(k, (time.time_ns(), p)))
        self._token = bus.liveliness_token(keys.alive("recorder"))
        logger.info("recording %s into %s", keys.all_keys, out)

    def _channel(self, key: str, payload: bytes) -> int:
        try:
            body = unpack(payload)
            schema = body.get("_s") if isinstance(body, dict) else None
        except MessageError:
            schema = None
        name = schema if isinstance(schema, str) else "raw"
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
        self._sequence += 1
        self.writer.add_message(self._channel(key, payload), log_time=stamp_ns, data=payload,
                                publish_time=stamp_ns, sequence=self._sequence)
        self.messages += 1

    def run(self, stop: threading.Event) -> int:
        while not stop.is_set():
            item = self.inbox.get(0.1)
            if item is not None:
                self.write(item[0], *item[1])
        return 0

    def close(self) -> None:
        for key, (stamp, payload) in self.inbox.drain():
            self.write(key, stamp, payload)
        self.writer.finish()
        self._file.close()
        logger.info("recorded %d messages on %d channels", self.messages, len(self._channels))
        self.bus.close()


class Replayer:
    def __init__(self, bus: Bus, keys: Keys, path: Path, speed: float = 1.0,
                 wait_for: tuple[str, ...] = (), wait_s: float = 30.0) -> None:
        from mcap.reader import make_reader

        if not path.is_file():
            raise ConfigError(f"{path}: no such file")
        self.bus, self.keys, self.speed = bus, keys, speed
        self._file = open(path, "rb")
        try:
            self.reader = make_reader(self._file)
            self.reader.get_header()
        except Exception as exc:
            raise ConfigError(f"{path}: not an MCAP file ({exc})") from None
        self.model: GridModel | None = None
        self.published = 0
        self._lock = threading.Lock()
        self.inbox = Inbox()
        bus.queryable(keys.map_grid, lambda req: self.inbox.post("query", req))
        deadline = time.monotonic() + wait_s
        for role in wait_for:
            while not bus.alive(keys.alive(role), 0.5):
                if time.monotonic() > deadline:
                    raise GridnavError(f"no {role} role came within {wait_s} s")

    def _follow_grid(self, payload: bytes) -> None:
        try:
            body = unpack(payload)
            name = body.get("_s") if isinstance(body, dict) else None
            with self._lock:
                if name == GridState.SCHEMA:
                    self.model = GridModel.from_state(GridState.from_wire(body))
                elif name == GridDelta.SCHEMA and self.model is not None:
                    self.model.apply_delta(GridDelta.from_wire(body))
        except MessageError:
            pass

    def _answer(self, req: Request) -> None:
        try:
            with self._lock:
                if self.model is not None:
                    req.reply(self.model.to_state().encode())
        finally:
            req.finish()

    def run(self, stop: threading.Event) -> int:
        first_log: int | None = None
        wall0 = time.monotonic()
        for schema, channel, message in self.reader.iter_messages(log_time_order=True):
            if stop.is_set():
                break
            for kind, item in self.inbox.drain():
                self._answer(item)
            if first_log is None:
                first_log = message.log_time
            if self.speed > 0:
                due = wall0 + (message.log_time - first_log) / 1e9 / self.speed
                while time.monotonic() < due and not stop.is_set():
                    self._serve_for(min(0.05, due - time.monotonic()))
            if channel.topic == "map/grid":
                self._follow_grid(message.data)
            self.bus.put(self.keys.key(channel.topic), message.data)
            self.published += 1
        logger.info("replayed %d messages", self.published)
        return 0

    def _serve_for(self, seconds: float) -> None:
        item = self.inbox.get(max(0.0, seconds))
        if item is not None:
            self._answer(item[1])

    def close(self) -> None:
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
