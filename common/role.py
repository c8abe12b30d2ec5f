"""The lifecycle every role shares: build, run until a stop event, close.

SIGINT and SIGTERM set the stop event; the role's ``close()`` runs in
``finally``; project errors become one line on stderr and their exit code.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from typing import Callable, Protocol

from common.errors import GridnavError

logger = logging.getLogger(__name__)


class Role(Protocol):
    def run(self, stop: threading.Event) -> int | None: ...

    def close(self) -> None: ...


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (a second SIGINT still interrupts)."""

    def handler(signum: int, _frame: object) -> None:
        if stop.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        logger.info("got %s, stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run_role(build: Callable[[], Role], name: str) -> int:
    """Build a role, run it until stopped, close it; return the process exit code."""
    stop = threading.Event()
    install_stop_handlers(stop)
    role: Role | None = None
    try:
        role = build()
        code = role.run(stop)
        return int(code or 0)
    except GridnavError as exc:
        print(f"gridnav {name}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 0
    finally:
        if role is not None:
            role.close()
