"""``gridnav run MAP``: the whole mission, every role in its own process.

Starts a Zenoh router (unless ``--connect`` names one), then the mapping,
robot and navigation roles, waits for the navigation role to finish, and
stops everything it started, by PID, also on Ctrl-C, on SIGTERM and when a
role crashes. Exit codes: 0 goal reached; 3 goal not reached (unreachable,
or ``--max-sim-time`` passed); 2 bad map file or flags; 1 anything else.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, TextIO

from common.bus import Inbox, SessionOptions, open_bus
from common.errors import ConfigError, GridnavError
from common.keys import VIEWER_READY, Keys
from common.mapfile import MapSpec, load_map
from common.messages import GridState, NavStatus, RobotStatus
from common.procs import free_port, gridnav_command, memory_mb, spawn, stop
from services.mapping.grid import GridModel

logger = logging.getLogger(__name__)

# Stop order: the viewer right after navigation, while the others still answer.
ROLE_ORDER = ("navigation", "viewer", "robot", "mapping", "virtual-brick", "router")


# Roles gridnav run brings back after a crash, at most MAX_RESTARTS times each:
# the mapping role picks its grid up from its state file, the viewer from the
# network. The robot and navigation roles hold the mission itself (where the
# robot is, what it is doing), so their crash ends the run.
RESTARTABLE = ("mapping", "viewer")
MAX_RESTARTS = 2


class _Terminated(Exception):
    """SIGTERM arrived: clean up as on Ctrl-C."""


def _raise_terminated(_signum: int, _frame: object) -> None:
    raise _Terminated()


class Progress:
    """One live line on a terminal; a plain line per move elsewhere."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.tty = out.isatty()
        self._last_moves = -1
        self._shown = False

    def show(self, st: NavStatus) -> None:
        line = (f"sim {st.t_s:7.1f} s  cell ({st.cell[0]}, {st.cell[1]})  moves {st.moves}  "
                f"scans {st.scans}  replans {st.replans}  {st.state}")
        if self.tty:
            self.out.write("\r" + line.ljust(78)[:78])
            self.out.flush()
            self._shown = True
        elif st.moves != self._last_moves:
            self.out.write(line + "\n")
            self.out.flush()
        self._last_moves = st.moves

    def note(self, text: str) -> None:
        """A line of its own, between progress updates."""
        if self.tty and self._shown:
            self.out.write("\n")
            self._shown = False
        self.out.write(text + "\n")
        self.out.flush()

    def done(self) -> None:
        if self.tty and self._shown:
            self.out.write("\n")
            self.out.flush()


def _check_flags(args: argparse.Namespace) -> None:
    if args.speed < 0:
        raise ConfigError(f"--speed: must be 0 (as fast as possible) or more, got {args.speed}")
    if args.max_sim_time <= 0:
        raise ConfigError(f"--max-sim-time: must be positive, got {args.max_sim_time}")
    if args.backend != "sim" and args.speed not in (0.0, 1.0):
        raise ConfigError(f"--speed: a {args.backend} brick runs in real time; drop --speed")


def run_mission(args: argparse.Namespace) -> int:
    spec = load_map(args.map)  # a bad map fails here, before any process starts
    _check_flags(args)
    keys = Keys(args.ns)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="gridnav-run-"))
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    result_file = logs / "navigation-result.json"
    result_file.unlink(missing_ok=True)
    procs: dict[str, subprocess.Popen] = {}
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    wall0 = time.monotonic()
    bus = None
    progress = Progress(sys.stdout)
    try:
        if args.connect:
            endpoint = args.connect[0]
        else:
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            procs["router"] = spawn(gridnav_command("router", "--listen", endpoint),
                                    logs / "router.log")
        bus = _connect(endpoint, procs, logs)
        statuses: Inbox = Inbox()
        robot_status: dict[str, RobotStatus] = {}
        bus.subscribe(keys.nav_status, lambda _k, p: statuses.post("nav", p))
        bus.subscribe(keys.robot_status, lambda _k, p: _keep(robot_status, p))
        common = ["--connect", endpoint] + (["--ns", args.ns] if args.ns else [])
        robot_args = ["--map", str(args.map)] + _robot_backend_args(args, procs, logs)
        commands: dict[str, list[str]] = {
            "mapping": gridnav_command("mapping", "--map", str(args.map), "--state",
                                       str(logs / "mapping-state.bin"), *common)}
        (logs / "mapping-state.bin").unlink(missing_ok=True)
        procs["mapping"] = spawn(commands["mapping"], logs / "mapping.log")
        procs["robot"] = spawn(gridnav_command("robot", *robot_args, *common), logs / "robot.log")
        draw = (spec.draw_map or args.draw or args.serve is not None) and not args.no_draw
        if draw:
            viewer = ["--out", str(out), "--cell-size-m", str(spec.cell_size_m)]
            viewer += ["--serve", str(args.serve)] if args.serve is not None else []
            viewer += ["--snapshots"] if args.snapshots else []
            commands["viewer"] = gridnav_command("viewer", *viewer, *common)
            procs["viewer"] = spawn(commands["viewer"], logs / "viewer.log")
        procs["navigation"] = spawn(gridnav_command(
            "navigation", "--map", str(args.map), "--strategy", args.strategy,
            "--max-sim-time", str(args.max_sim_time), "--result", str(result_file),
            "--wait-for", "mapping,robot" + (f",{VIEWER_READY}" if draw else ""), *common),
            logs / "navigation.log")
        code = _watch(procs, commands, statuses, progress, logs)
        progress.done()
        if code not in (0, 3) or not result_file.exists():
            raise GridnavError(f"the navigation role ended with code {code}; "
                               f"see {logs / 'navigation.log'}")
        result = json.loads(result_file.read_text())
        report = _report(result, spec, robot_status.get("s"), _known_cones(bus, keys),
                         time.monotonic() - wall0)
        report["peak_rss_mb"] = {"navigation": result.get("peak_rss_mb"),
                                 **{name: _round(memory_mb(p.pid, "VmHWM")) for name, p in procs.items()
                                    if name != "navigation"}}
        if args.report:
            Path(args.report).write_text(json.dumps(report, indent=2) + "\n")
        if "viewer" in procs:
            stop(procs["viewer"], timeout_s=30)  # it writes map.png and closes the video
        _summary(report, logs, out if "viewer" in procs else None)
        return 0 if report["reached"] else 3
    except (KeyboardInterrupt, _Terminated):
        progress.done()
        print("gridnav run: interrupted; stopping the roles", file=sys.stderr)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        if bus is not None:
            bus.close()
        for name in ROLE_ORDER:
            if name in procs:
                stop(procs[name])


def _round(mb: float | None) -> float | None:
    return None if mb is None else round(mb, 1)


def _robot_backend_args(args: argparse.Namespace, procs: dict[str, subprocess.Popen],
                        logs: Path) -> list[str]:
    """The robot role's flags for ``--backend``; starts a virtual brick for virtual-nxt."""
    seed = ["--seed", str(args.seed)] if args.seed is not None else []
    if args.backend == "sim":
        return ["--speed", str(args.speed)] + seed
    brick = []
    for flag in ("config", "nxt_name", "nxt_host", "nxt_backends", "nxt_devfile"):
        value = getattr(args, flag, None)
        if value:
            brick += ["--" + flag.replace("_", "-"), str(value)]
    if args.backend == "virtual-nxt":
        port = free_port()
        procs["virtual-brick"] = spawn(gridnav_command(
            "virtual-brick", "--map", str(args.map), "--port", str(port), *seed,
            *(["--config", args.config] if args.config else [])), logs / "virtual-brick.log")
        brick = (["--config", args.config] if args.config else []) + [
            "--nxt-server", f"127.0.0.1:{port}"]
    elif args.nxt_server:
        brick += ["--nxt-server", args.nxt_server]
    return ["--backend", "nxt", *brick]


def _keep(box: dict[str, RobotStatus], payload: bytes) -> None:
    try:
        box["s"] = RobotStatus.decode(payload)
    except GridnavError:
        pass


def _connect(endpoint: str, procs: dict[str, subprocess.Popen], logs: Path):
    deadline = time.monotonic() + 20.0
    while True:
        try:
            return open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=0.5))
        except GridnavError:
            router = procs.get("router")
            if router is not None and router.poll() is not None:
                raise GridnavError(f"the router exited (code {router.returncode}); "
                                   f"see {logs / 'router.log'}") from None
            if time.monotonic() > deadline:
                raise


def _watch(procs: dict[str, subprocess.Popen], commands: dict[str, list[str]], statuses: Inbox,
           progress: Progress, logs: Path) -> int:
    nav = procs["navigation"]
    restarts: dict[str, int] = {}
    while True:
        item = statuses.get(0.05)
        if item is not None:
            try:
                progress.show(NavStatus.decode(item[1]))
            except GridnavError:
                pass
        code = nav.poll()
        if code is not None:
            for _, payload in statuses.drain():
                try:
                    progress.show(NavStatus.decode(payload))
                except GridnavError:
                    pass
            return code
        for name, proc in list(procs.items()):
            if name == "navigation" or proc.poll() is None:
                continue
            log = logs / (name + ".log")
            if name in RESTARTABLE and restarts.get(name, 0) < MAX_RESTARTS:
                restarts[name] = restarts.get(name, 0) + 1
                progress.note(f"the {name} role exited (code {proc.returncode}): restarting it "
                              f"({restarts[name]} of {MAX_RESTARTS})")
                procs[name] = spawn(commands[name], log)
                continue
            tried = f" after {restarts[name]} restarts" if restarts.get(name) else ""
            raise GridnavError(f"the {name} role exited early (code {proc.returncode}){tried}; "
                               f"see {log}")


def _known_cones(bus, keys: Keys) -> list[list[int]]:
    replies = bus.get(keys.map_grid, timeout_s=5.0)
    if not replies:
        return []
    model = GridModel.from_state(GridState.decode(replies[0]))
    return [list(c) for c in model.blocked_cells()]


def _report(result: dict[str, Any], spec: MapSpec, robot: RobotStatus | None,
            known: list[list[int]], wall_s: float) -> dict[str, Any]:
    faults = list(robot.faults) if robot is not None else []
    outcome = result["outcome"]
    return {
        "reached": outcome == "reached",
        "reason": outcome,
        "start": list(spec.start),
        "goal": list(spec.goal),
        "moves": result["moves"],
        "path": result["path"],
        "scans": result["scans"],
        "replans": result["replans"],
        "collisions": sum(1 for f in faults if "cone" in f),
        "faults": faults,
        "sim_time_s": result["sim_time_s"],
        "wall_time_s": round(wall_s, 3),
        "strategy": result["strategy"],
        "known_obstacles": known,
        "map": spec.path,
    }


def _summary(report: dict[str, Any], logs: Path, drawn: Path | None) -> None:
    verdict = "goal reached" if report["reached"] else f"goal not reached ({report['reason']})"
    print(f"{verdict}: {report['moves']} moves, {report['scans']} scans, "
          f"{report['replans']} replans, {report['sim_time_s']:.1f} s simulated in "
          f"{report['wall_time_s']:.2f} s; collisions {report['collisions']}")
    if report["path"]:
        print("path: " + " ".join(f"({x},{y})" for x, y in report["path"]))
    if drawn is not None:
        print(f"map: {drawn / 'map.png'}  video: {drawn / 'run.mp4'}")
    print(f"logs: {logs}")
