"""One role and a router on a free loopback port, for the benchmarks."""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path
from typing import Iterator

from common.bus import SessionOptions, ZenohBus, open_bus
from common.keys import Keys
from common.procs import free_port, gridnav_command, spawn, stop, wait_for


@contextlib.contextmanager
def one_role(role: str, *args: str, wait_s: float = 60.0
             ) -> Iterator[tuple[object, ZenohBus, Keys]]:
    """A router and ``gridnav ROLE ARGS`` under namespace ``bench``; yields (process, bus, keys)."""
    tmp = Path(tempfile.mkdtemp(prefix="gridnav-bench-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys("bench")
    router = spawn(gridnav_command("router", "--listen", endpoint), tmp / "router.log")
    proc = None
    bus = None
    try:
        # Both sessions keep trying the router until it listens: no fixed sleep.
        proc = spawn(gridnav_command(role, *args, "--connect", endpoint, "--ns", keys.ns),
                     tmp / f"{role}.log")
        bus = open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=20))
        wait_for(lambda: bool(bus.alive(keys.alive(role), 1.0)), wait_s, 0.2, role)
        yield proc, bus, keys
    finally:
        if bus is not None:
            bus.close()
        if proc is not None:
            stop(proc)
        stop(router)
