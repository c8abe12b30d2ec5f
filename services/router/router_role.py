"""The router role: a Zenoh router (zenoh-python in router mode) that the other roles connect to."""

from __future__ import annotations

import logging
import threading

from common.bus import SessionOptions, ZenohBus

logger = logging.getLogger(__name__)


class RouterRole:
    """Routes between the roles' sessions on the endpoints of ``opts`` until stopped."""

    def __init__(self, opts: SessionOptions) -> None:
        self.opts = SessionOptions(mode="router", connect=opts.connect, listen=opts.listen,
                                   config_file=opts.config_file)
        self._session: ZenohBus | None = None

    def run(self, stop: threading.Event) -> int:
        self._session = ZenohBus(self.opts)
        where = ", ".join(self.opts.listen) or (
            f"the endpoints in {self.opts.config_file}" if self.opts.config_file
            else "tcp/127.0.0.1:7447")
        logger.info("router listening on %s", where)
        stop.wait()
        return 0

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
