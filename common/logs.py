"""Logging set-up and a rate-limited warning for bad input on the wire."""

from __future__ import annotations

import logging
import os
import sys
import threading
import time


class _StderrHandler(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is when a record comes, not as it was at set-up."""

    @property  # type: ignore[override]
    def stream(self):  # noqa: ANN201 - the StreamHandler attribute
        return sys.stderr

    @stream.setter
    def stream(self, _value: object) -> None:
        pass


def setup_logging(role: str, verbose: bool = False) -> None:
    """One line per record on stderr: time, role, level, logger, message."""
    level = logging.DEBUG if verbose else getattr(logging, os.environ.get("GRIDNAV_LOG", "INFO"),
                                                  logging.INFO)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter(f"%(asctime)s {role} %(levelname)s %(name)s: %(message)s",
                                           "%H:%M:%S"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


class RateLimitedWarning:
    """Log at most one warning per ``interval_s`` per topic; count what was suppressed."""

    def __init__(self, logger: logging.Logger, interval_s: float = 5.0) -> None:
        self._logger = logger
        self._interval_s = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self._lock = threading.Lock()
        self.total = 0

    def warn(self, topic: str, msg: str, *args: object) -> bool:
        """Log ``msg % args`` unless ``topic`` warned recently; True if it was logged."""
        now = time.monotonic()
        with self._lock:
            self.total += 1
            last = self._last.get(topic)
            if last is not None and now - last < self._interval_s:
                self._suppressed[topic] = self._suppressed.get(topic, 0) + 1
                return False
            dropped = self._suppressed.pop(topic, 0)
            self._last[topic] = now
        suffix = f" ({dropped} more since the last warning)" if dropped else ""
        self._logger.warning(msg + suffix, *args)
        return True
