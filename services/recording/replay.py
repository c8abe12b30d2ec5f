"""``gridnav replay``: publish a recorded MCAP file again.

Either format ``gridnav record`` writes: a ROS 2 recording's gridnav
envelopes (its ROS topics follow from them), or a gridnav one's channels.

The messages go out again, in order, under any namespace, at their recorded
pace times ``--speed`` (0: as fast as possible), each put lossless: a replay
is only worth what it keeps. It also answers ``map/grid`` queries with the
grid as replayed so far, so a viewer can join a replay as it joins a live run.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Iterator

from common.bus import Bus, Inbox, Request
from common.errors import ConfigError, MessageError
from common.grid_replica import GridReplica
from common.keys import Keys
from common.lifecycle import wait_for_roles
from services.recording.ros2_file import PROFILE, envelopes

logger = logging.getLogger(__name__)

FLUSH_S = 120.0  # the longest the last messages may take to get through (see run)


class Replayer:
    """Publishes the recording at ``path`` under ``keys``, after the roles in ``wait_for`` are up."""

    def __init__(self, bus: Bus, keys: Keys, path: Path, speed: float = 1.0,
                 wait_for: tuple[str, ...] = (), wait_s: float = 30.0) -> None:
        from mcap.reader import make_reader

        if not path.is_file():
            raise ConfigError(f"{path}: no such file")
        self.bus, self.keys, self.speed = bus, keys, speed
        self.wait_for, self.wait_s = wait_for, wait_s
        self._file = open(path, "rb")
        try:
            self.reader = make_reader(self._file)
            self.profile = self.reader.get_header().profile
        except Exception as exc:
            self._file.close()
            raise ConfigError(f"{path}: not an MCAP file ({exc})") from None
        # The grid as replayed so far, fed from the recording (never fetched).
        self.grid = GridReplica(bus, keys)
        self.published = 0
        self.inbox = Inbox()
        bus.queryable(keys.map_grid, lambda req: self.inbox.post("query", req))

    def _answer(self, req: Request) -> None:
        try:
            if self.grid.model is not None:
                req.reply(self.grid.model.to_state().encode())
        finally:
            req.finish()

    def run(self, stop: threading.Event) -> int:
        if not wait_for_roles(self.bus, self.keys, self.wait_for, self.wait_s, stop):
            return 0
        first_log: int | None = None
        wall0 = time.monotonic()
        for log_time, key, data in self._messages():
            if stop.is_set():
                break
            for kind, item in self.inbox.drain():
                self._answer(item)
            if first_log is None:
                first_log = log_time
            if self.speed > 0:
                due = wall0 + (log_time - first_log) / 1e9 / self.speed
                while time.monotonic() < due and not stop.is_set():
                    self._serve_for(min(0.05, due - time.monotonic()))
            if key == "map/grid":
                try:
                    self.grid.feed(data)
                except MessageError:
                    pass  # recorded as it was seen: replayed as it was, not followed
            self.bus.put(self.keys.key(key), data, lossless=True)
            self.published += 1
        # Every message out before the session closes. A slow subscriber holds the router
        # up (the puts are lossless), and the router the query behind them: give it time.
        self.bus.flush(timeout_s=FLUSH_S)
        logger.info("replayed %d messages", self.published)
        return 0

    def _messages(self) -> Iterator[tuple[int, str, bytes]]:
        """(log time, key, payload) of the recorded gridnav messages, in time order."""
        if self.profile == PROFILE:
            yield from envelopes(self.reader)
            return
        for _, channel, message in self.reader.iter_messages(log_time_order=True):
            yield message.log_time, channel.topic, message.data

    def _serve_for(self, seconds: float) -> None:
        item = self.inbox.get(max(0.0, seconds))
        if item is not None:
            self._answer(item[1])

    def close(self) -> None:
        self._file.close()
        self.bus.close()
