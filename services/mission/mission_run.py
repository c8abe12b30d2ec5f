"""``gridnav run MAP``: the whole mission, every role in its own process.

Starts a Zenoh router (unless ``--connect`` names one), then the mapping,
robot and navigation roles (and the viewer, when the map asks to be drawn),
follows ``nav/status`` for the progress and the outcome, and stops
everything it started, by PID: at the end, on Ctrl-C or SIGTERM, and when a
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
import threading
import time
from pathlib import Path

from common.bus import Inbox, SessionOptions, ZenohBus, open_bus
from common.errors import GridnavError, MessageError
from common.grid_replica import GridReplica
from common.keys import VIEWER_READY, Keys
from common.mapfile import MapSpec
from common.rates import Latest
from common.messages import NavStatus, RobotStatus, SimTruth
from common.procs import free_port, gridnav_command, memory_mb, reap, spawn, stop
from services.mission.progress import Progress
from services.mission.report import mission_report, print_summary

logger = logging.getLogger(__name__)

# Stop order: the viewer right after navigation, while the others still answer.
ROLE_ORDER = ("navigation", "viewer", "robot", "mapping", "virtual-brick", "router")

# Roles gridnav run brings back after a crash, at most MAX_RESTARTS times each:
# the mapping role picks its grid up from its state file, the viewer from the
# network. The robot and navigation roles hold the mission itself (where the
# robot is, what it is doing), so their crash ends the run.
RESTARTABLE = ("mapping", "viewer")
MAX_RESTARTS = 2
# The navigation role puts its final status, then exits: how long to wait for
# that status to arrive once the process is gone [s].
FINAL_STATUS_S = 10.0


STAY_STOP_S = 30.0  # --stay: how long the navigation role has to end once stopped


class Interrupted(Exception):
    """A stop (Ctrl-C, SIGTERM) came while the mission ran."""


class MissionRun:
    """One ``gridnav run``: ``args`` are its flags, ``spec`` the map they name."""

    def __init__(self, args: argparse.Namespace, spec: MapSpec) -> None:
        self.args, self.spec = args, spec
        self.keys = Keys()  # the session is under --ns (zenoh's namespace)
        self.out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="gridnav-run-"))
        self.logs = self.out / "logs"
        self.draw = (spec.draw_map or args.draw or args.serve is not None) and not args.no_draw
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, list[str]] = {}
        self.bus: ZenohBus | None = None
        self.progress = Progress(sys.stdout)
        self.statuses = Inbox()
        self.robot_status: RobotStatus | None = None
        self._truth = Latest(SimTruth.decode)  # the world's newest truth, decoded when used
        self.final: NavStatus | None = None
        self.navigation_peak_mb: float | None = None
        self._stay_ended: float | None = None  # --stay: when the navigation role was told to stop

    # --- the run ---------------------------------------------------------------------

    def run(self, stop_event: threading.Event) -> int:
        wall0 = time.monotonic()
        try:
            self._start(stop_event)
            code = self._watch(stop_event)
        except Interrupted:
            self.progress.done()
            print("gridnav run: interrupted; stopping the roles", file=sys.stderr)
            return 1
        self.progress.done()
        if code not in (0, 3) or self.final is None:
            raise GridnavError(f"the navigation role ended with code {code}; "
                               f"see {self.logs / 'navigation.log'}")
        report = mission_report(self.final, self.spec, self.robot_status, self._truth.value,
                                self._known_cones(), time.monotonic() - wall0)
        report["peak_rss_mb"] = {
            "navigation": _round(self.navigation_peak_mb),
            **{name: _round(memory_mb(p.pid, "VmHWM")) for name, p in self.procs.items()
               if name != "navigation"}}
        if self.args.report:
            Path(self.args.report).write_text(json.dumps(report, indent=2) + "\n")
        if "viewer" in self.procs:
            stop(self.procs["viewer"], timeout_s=30)  # it writes map.png and closes the video
        print_summary(report, self.logs, self.out if "viewer" in self.procs else None)
        return 0 if report["reached"] else 3

    def _start(self, stop_event: threading.Event) -> None:
        args, logs = self.args, self.logs
        endpoint = router_endpoint(args, self.procs, logs)
        self.bus = self._connect(endpoint, stop_event)
        self.bus.subscribe(self.keys.nav_status, lambda _k, p: self.statuses.post("nav", p))
        self.bus.subscribe(self.keys.robot_status, lambda _k, p: self._keep_robot_status(p))
        self.bus.subscribe(self.keys.sim_truth, lambda _k, p: self._truth.post(p))
        common = ["--connect", endpoint] + (["--ns", args.ns] if args.ns else [])
        state = logs / "mapping-state.bin"
        state.unlink(missing_ok=True)
        self.commands["mapping"] = gridnav_command("mapping", "--map", str(args.map), "--state",
                                                   str(state), *common)
        self._spawn("mapping")
        self.commands["robot"] = gridnav_command("robot", "--map", str(args.map),
                                                 *self._robot_backend_args(common), *common)
        self._spawn("robot")
        if self.draw:
            viewer = ["--out", str(self.out), "--cell-size-m", str(self.spec.cell_size_m)]
            viewer += ["--serve", str(args.serve)] if args.serve is not None else []
            viewer += ["--snapshots"] if args.snapshots else []
            viewer += ["--control"] if args.control else []
            self.commands["viewer"] = gridnav_command("viewer", *viewer, *common)
            self._spawn("viewer")
        wait_for = "mapping,robot" + (f",{VIEWER_READY}" if self.draw else "")
        self.commands["navigation"] = gridnav_command(
            "navigation", "--map", str(args.map), "--strategy", args.strategy,
            "--max-sim-time", str(args.max_sim_time), "--wait-for", wait_for,
            *(["--stay"] if args.stay else []), *common)
        self._spawn("navigation")

    def _spawn(self, name: str) -> None:
        self.procs[name] = spawn(self.commands[name], self.logs / f"{name}.log")

    def _robot_backend_args(self, common: list[str]) -> list[str]:
        """The robot role's flags for ``--backend``; starts a virtual brick for virtual-nxt."""
        args = self.args
        seed = ["--seed", str(args.seed)] if args.seed is not None else []
        odometry = ["--odometry", args.odometry] if args.odometry else []
        if args.backend == "sim":
            return ["--speed", str(args.speed)] + seed + odometry
        config = ["--config", args.config] if args.config else []
        if args.backend == "virtual-nxt":
            port = free_port()
            # Connected: it publishes the world's truth, for the report and the viewer.
            self.commands["virtual-brick"] = gridnav_command(
                "virtual-brick", "--map", str(args.map), "--port", str(port), "--link",
                args.link, *seed, *config, *common)
            self._spawn("virtual-brick")
            return ["--backend", "nxt", *config, "--nxt-server", f"127.0.0.1:{port}", *odometry]
        brick = list(config)
        for flag in ("nxt_name", "nxt_host", "nxt_backends", "nxt_devfile", "nxt_server"):
            value = getattr(args, flag, None)
            if value:
                brick += ["--" + flag.replace("_", "-"), str(value)]
        return ["--backend", "nxt", *brick, *odometry]

    def _connect(self, endpoint: str, stop_event: threading.Event) -> ZenohBus:
        return connect_to_router(endpoint, self.procs.get("router"), self.logs, stop_event,
                                 self.args.ns)

    def _keep_robot_status(self, payload: bytes) -> None:
        try:
            self.robot_status = RobotStatus.decode(payload)
        except MessageError:
            pass

    def _show_statuses(self, first_wait_s: float) -> None:
        """Show what navigation reported; keep its final status (the one with the outcome)."""
        item = self.statuses.get(first_wait_s)
        while item is not None:
            try:
                st = NavStatus.decode(item[1])
            except MessageError:
                st = None
            if st is not None:
                self.progress.show(st)
                if st.outcome is not None:
                    self.final = st
            item = self.statuses.get(0)

    def _watch(self, stop_event: threading.Event) -> int:
        """Follow the mission until navigation exits; restart what may be restarted."""
        nav = self.procs["navigation"]
        restarts: dict[str, int] = {}
        while True:
            self._show_statuses(0.05)
            if stop_event.is_set():
                if not self.args.stay:
                    raise Interrupted()
                # --stay runs until stopped: that is its end, with the last goal's outcome.
                if self._stay_ended is None:
                    self._stay_ended = time.monotonic()
                    self.progress.note("stopping: the robot stays where it is")
                    nav.send_signal(signal.SIGINT)
                elif time.monotonic() - self._stay_ended > STAY_STOP_S:
                    raise Interrupted()
            ended = reap(nav)
            if ended is not None:
                code, self.navigation_peak_mb = ended
                deadline = time.monotonic() + FINAL_STATUS_S
                while self.final is None and code in (0, 3) and time.monotonic() < deadline:
                    self._show_statuses(0.1)
                return code
            for name, proc in list(self.procs.items()):
                if name == "navigation" or proc.poll() is None:
                    continue
                log = self.logs / f"{name}.log"
                if name in RESTARTABLE and restarts.get(name, 0) < MAX_RESTARTS:
                    restarts[name] = restarts.get(name, 0) + 1
                    self.progress.note(f"the {name} role exited (code {proc.returncode}): "
                                       f"restarting it ({restarts[name]} of {MAX_RESTARTS})")
                    self._spawn(name)
                    continue
                tried = f" after {restarts[name]} restarts" if restarts.get(name) else ""
                raise GridnavError(f"the {name} role exited early (code {proc.returncode})"
                                   f"{tried}; see {log}")

    def _known_cones(self) -> list[list[int]]:
        assert self.bus is not None
        grid = GridReplica(self.bus, self.keys)
        if not grid.fetch(5.0) or grid.model is None:
            return []
        return [list(c) for c in grid.model.blocked_cells()]

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
        for name in ROLE_ORDER:
            if name in self.procs:
                stop(self.procs[name])


def router_endpoint(args: argparse.Namespace, procs: dict[str, subprocess.Popen],
                    logs: Path) -> str:
    """The router a run uses: ``--connect``'s, or one it starts (into ``procs``) on a free port."""
    logs.mkdir(parents=True, exist_ok=True)
    if args.connect:
        return args.connect[0]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs["router"] = spawn(gridnav_command("router", "--listen", endpoint), logs / "router.log")
    return endpoint


def connect_to_router(endpoint: str, router: subprocess.Popen | None, logs: Path,
                      stop_event: threading.Event | None = None, ns: str = "") -> ZenohBus:
    """A session on the router at ``endpoint`` under namespace ``ns`` (``router``: its process,
    if this run started it), tried for 20 s; :class:`Interrupted` if a stop comes first."""
    deadline = time.monotonic() + 20.0
    while True:
        try:
            return open_bus(SessionOptions(connect=(endpoint,), connect_timeout_s=0.5,
                                           namespace=ns))
        except GridnavError:
            if router is not None and router.poll() is not None:
                raise GridnavError(f"the router exited (code {router.returncode}); "
                                   f"see {logs / 'router.log'}") from None
            if stop_event is not None and stop_event.is_set():
                raise Interrupted() from None
            if time.monotonic() > deadline:
                raise


def _round(mb: float | None) -> float | None:
    return None if mb is None else round(mb, 1)
