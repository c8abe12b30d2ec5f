"""``gridnav run MAP``: start the roles as separate processes, run the mission, stop them.

The robot and navigation roles do not exist yet (issues 3 and 4), so for now
the mission is what the mapping role can do alone: it loads the map, the
wavefront field is computed in its own process and fetched over Zenoh, and
the route the step rule would follow is printed. Every process started here
is stopped here, by PID, also on Ctrl-C and on errors.
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from common.bus import SessionOptions, open_bus
from common.errors import GridnavError
from common.keys import Keys
from common.mapfile import load_map
from common.messages import GridState
from common.procs import free_port, gridnav_command, spawn, stop
from services.mapping.grid import GridModel
from services.mapping.wavefront import follow

logger = logging.getLogger(__name__)


def render_ascii(model: GridModel, path: list[tuple[int, int]]) -> str:
    """The grid as text, north at the top: S start, G goal, # cone, * route, . free."""
    on_path = set(path)
    blocked = model.wavefront.blocked
    lines = []
    for y in range(model.rows - 1, -1, -1):
        row = []
        for x in range(model.cols):
            if (x, y) == model.start:
                row.append("S")
            elif (x, y) == model.goal:
                row.append("G")
            elif blocked[y, x]:
                row.append("#")
            elif (x, y) in on_path:
                row.append("*")
            else:
                row.append(".")
        lines.append(f"{y:3d} " + " ".join(row))
    lines.append("    " + " ".join(str(x % 10) for x in range(model.cols)))
    return "\n".join(lines)


def run_mission(args: argparse.Namespace) -> int:
    spec = load_map(args.map)  # a bad map fails here, before any process starts
    keys = Keys(args.ns)
    logs = Path(tempfile.mkdtemp(prefix="gridnav-run-"))
    procs = []
    try:
        if args.connect:
            endpoint = args.connect[0]
        else:
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            procs.append(spawn(gridnav_command("router", "--listen", endpoint),
                               logs / "router.log"))
        common = ["--connect", endpoint] + (["--ns", args.ns] if args.ns else [])
        procs.append(spawn(gridnav_command("mapping", "--map", str(args.map), *common),
                           logs / "mapping.log"))
        bus = open_bus(SessionOptions(connect=(endpoint,)))
        try:
            state = _fetch_state(bus, keys, args.timeout_s, procs, logs)
        finally:
            bus.close()
        model = GridModel.from_state(state)
        path = follow(model.field, spec.start)
        print(render_ascii(model, path))
        if spec.unknown_map:
            print("cones are unknown to the robot (TerzoPunto: 1); the route is planned on an "
                  "empty map. Scanning and driving need the robot and navigation roles "
                  "(issues 3 and 4).")
        if path[-1] != spec.goal:
            print(f"goal {spec.goal} is unreachable from {spec.start}")
            return 3
        print(f"route from {spec.start} to {spec.goal}: {len(path) - 1} moves: "
              + " ".join(f"({x},{y})" for x, y in path))
        print(f"role logs: {logs}")
        return 0
    finally:
        for proc in reversed(procs):
            stop(proc)


def _fetch_state(bus, keys: Keys, timeout_s: float, procs, logs: Path) -> GridState:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for proc in procs:
            if proc.poll() is not None:
                raise GridnavError(f"a role exited early (code {proc.returncode}); "
                                   f"see the logs in {logs}")
        replies = bus.get(keys.map_grid, timeout_s=1.0)
        if replies:
            return GridState.decode(replies[0])
        time.sleep(0.05)
    raise GridnavError(f"the mapping role did not answer within {timeout_s} s; see {logs}")

