"""The shape every role shares: build, run until a stop event, close.

- The constructor declares: subscriptions, queryables, publishers. It does
  no network waits, starts no threads and opens no servers, so a role can be
  built, inspected and closed in a test without anything happening.
- ``run(stop)`` does the work: it opens what it serves (a brick, a socket,
  a web page), waits for the roles it needs, declares its liveliness token
  once it is ready to act on what it subscribed to, and loops until ``stop``.
- ``close()`` releases what it holds, in ``finally``: motors stopped,
  servers shut, the session closed.

:func:`run_role` is the one runner: SIGINT and SIGTERM set the stop event;
project errors become one line on stderr and their exit code.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time
from typing import Callable, Protocol

from common.bus import Bus
from common.errors import BusError, GridnavError
from common.keys import Keys
from common.procs import PARENT_ENV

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
    _stop_with_parent()


PR_SET_PDEATHSIG = 1


def _stop_with_parent() -> None:
    """A process :func:`common.procs.spawn` started gets SIGTERM when the one that started it
    dies (Linux's PR_SET_PDEATHSIG), and stops as it would on any SIGTERM: a ``gridnav run``
    killed outright (SIGKILL, after it took over 5 s to stop on a loaded machine) had left
    its roles running for good, a robot role among them."""
    parent = os.environ.pop(PARENT_ENV, None)  # its own children get their own
    if parent is None or not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # it died before the request took hold
        os.kill(os.getpid(), signal.SIGTERM)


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


def wait_for_roles(bus: Bus, keys: Keys, roles: tuple[str, ...], timeout_s: float,
                   stop: threading.Event | None = None) -> bool:
    """Wait until every role in ``roles`` shows its liveliness token (``alive/<role>``).

    Returns False if ``stop`` was set first; raises :class:`BusError` naming
    the roles still missing after ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    missing = list(roles)
    while missing:
        if stop is not None and stop.is_set():
            return False
        missing = [r for r in missing if not bus.alive(keys.alive(r), 0.5)]
        if missing and time.monotonic() > deadline:
            where = f" (namespace {keys.ns})" if keys.ns else ""
            raise BusError(f"no {' and no '.join(missing)} role answered within {timeout_s:g} s"
                           f"{where}: are they under the same --ns?")
    return True
