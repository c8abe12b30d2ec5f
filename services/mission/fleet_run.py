"""``gridnav run FLEET.yaml``: a fleet's mission, every role its own process.

Starts a router (unless ``--connect`` names one), one mapping role for the
arena, the fleet's coordinator, and per robot a robot role and a navigation
role whose keys sit under the robot's name (``ada/nxt/odom``). Follows every
robot's ``nav/status`` and its simulator's truth, and stops everything it
started, by PID. Exit codes: 0 every robot reached its goal, 3 one did not
(its navigation role died, say: the others go on without it), 2 a bad file
or flags, 1 anything else.

One simulated arena holds every robot (``gridnav robot --arena``: one
process, one clock; ``services/robot/arena_host.py``): each robot's sonar
sees the others' bodies as it sees cones, and the world records every
contact between two bodies (16 cm across each), which the report counts.
The timeline is the world's truth: a cell is entered when the body is in it
(3 cm clear of its borders), on the arena's clock. At ``--speed 0`` (the
default) the arena's time passes only while every robot runs a command, so
a run is the same for the same seed. With ``--backend virtual-nxt`` each
robot's bridge drives its own virtual brick through nxt-python, in real time
over the emulated ``--link``, and the bricks share one arena
(``gridnav virtual-brick --arena``). ``makespan_s`` counts from the first
robot's first status to the last arrival.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from common.bus import Inbox, ZenohBus
from common.errors import ConfigError, GridnavError, MessageError
from common.keys import VIEWER_READY, Keys
from common.mapfile import MapSpec
from common.messages import NavStatus, SimTruth
from common.simworld.world import cell_entered
from common.procs import free_port, gridnav_command, memory_mb, reap, spawn, stop
from common.wavefront import distance_fields
from services.mission.mission_run import STAY_STOP_S, connect_to_router, router_endpoint

ROLE_ORDER = ("navigation", "viewer", "robot", "virtual-brick", "fleet", "mapping", "router")
CONTACT_PREFIX = "touched robot "  # the world's fault for a contact between two bodies
FINAL_STATUS_S = 10.0


class FleetRun:
    """One ``gridnav run`` of a fleet file: ``args`` its flags, ``spec`` the arena."""

    def __init__(self, args: argparse.Namespace, spec: MapSpec) -> None:
        if args.backend not in ("sim", "virtual-nxt"):
            raise ConfigError(f"--backend {args.backend}: a fleet runs on the sim backend or "
                              "on virtual bricks for now (docs/fleet.md)")
        if getattr(args, "odometry", None):
            raise ConfigError("--odometry is one robot's file: not for a fleet")
        self.args, self.spec = args, spec
        self.speed = args.speed if args.backend == "sim" else 1.0  # a brick's own pace
        self.keys = Keys()  # the session is under --ns (zenoh's namespace)
        self.names = [r.name for r in spec.fleet]
        self.out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="gridnav-fleet-"))
        self.logs = self.out / "logs"
        self.draw = (spec.draw_map or args.draw or args.serve is not None) and not args.no_draw
        self.procs: dict[str, subprocess.Popen] = {}
        self.bus: ZenohBus | None = None
        self.inbox = Inbox()
        self.final: dict[str, NavStatus] = {}
        self.last: dict[str, NavStatus] = {}
        self.timeline: dict[str, list[list[float]]] = {r.name: [] for r in spec.fleet}
        self.truth: dict[str, SimTruth] = {}
        self.contacts: list[dict[str, Any]] = []
        self.first_status_s: float | None = None  # the missions' start, on the shared clock
        self.ended_s: dict[str, float] = {}  # when each navigation role exited (shared clock)
        self.peak_mb: dict[str, float | None] = {}  # the exited roles' peak RSS
        self._lock = threading.Lock()
        self.t0 = time.monotonic()

    def clock_s(self) -> float:
        """The arena's clock, as its truth last told it."""
        with self._lock:
            return max((t.t_s for t in self.truth.values()), default=0.0)

    def run(self, stop_event: threading.Event) -> int:
        self._start()
        codes = self._watch(stop_event)
        wall_s = time.monotonic() - self.t0
        lost = [n for n in self.names if codes.get(n) not in (0, 3) or n not in self.final]
        if len(lost) == len(self.names):
            raise GridnavError(f"every robot's navigation role ended without an outcome; "
                               f"see {self.logs}")
        for name in lost:  # the others went on without it
            print(f"gridnav run: {name}'s navigation role ended with code {codes.get(name)}; "
                  f"see {self.logs / f'navigation-{name}.log'}", file=sys.stderr)
            self.final[name] = self._lost(name, codes.get(name))
        report = self.report(wall_s)
        if self.args.report:
            Path(self.args.report).write_text(json.dumps(report, indent=2) + "\n")
        if "viewer" in self.procs:
            stop(self.procs["viewer"], timeout_s=30)  # it writes map.png and closes the video
        _print_summary(report, self.logs, self.out if self.draw else None)
        return 0 if all(r["reached"] for r in report["robots"].values()) else 3

    # --- the roles ---------------------------------------------------------------------

    def _start(self) -> None:
        args = self.args
        endpoint = router_endpoint(args, self.procs, self.logs)
        self.bus = connect_to_router(endpoint, self.procs.get("router"), self.logs, ns=self.args.ns)
        for name in self.names:
            own = self.keys.of(name)
            self.bus.subscribe(own.nav_status, lambda _k, p, n=name: self.inbox.post(n, p))
            self.bus.subscribe(own.sim_truth, lambda _k, p, n=name: self._on_truth(n, p))
        common = ["--connect", endpoint] + (["--ns", args.ns] if args.ns else [])
        self._spawn("mapping", gridnav_command("mapping", "--map", str(args.map), *common))
        self._spawn("fleet", gridnav_command("fleet", "--map", str(args.map), *common))
        seed = ["--seed", str(args.seed)] if args.seed is not None else []
        if args.backend == "sim":
            self._spawn("robot", gridnav_command("robot", "--map", str(args.map), "--arena",
                                                 "--speed", str(self.speed), *seed, *common))
        else:
            # One virtual brick per robot, all in one arena (connected: the world's truth);
            # each robot's bridge drives its own brick through nxt-python, in real time.
            ports = [free_port() for _ in self.names]
            config = ["--config", args.config] if args.config else []
            self._spawn("virtual-brick", gridnav_command(
                "virtual-brick", "--map", str(args.map), "--arena", "--ports",
                ",".join(map(str, ports)), "--link", args.link, *seed, *config, *common))
            for name, port in zip(self.names, ports):
                self._spawn(f"robot-{name}", gridnav_command(
                    "robot", "--map", str(args.map), "--name", name, "--backend", "nxt",
                    *config, "--nxt-server", f"127.0.0.1:{port}", *common))
        wait_for = "mapping,robot"
        if self.draw:
            viewer = ["--out", str(self.out), "--cell-size-m", str(self.spec.cell_size_m),
                      "--robots", ",".join(self.names)]
            viewer += ["--serve", str(args.serve)] if args.serve is not None else []
            viewer += ["--snapshots"] if args.snapshots else []
            viewer += ["--control"] if args.control else []
            self._spawn("viewer", gridnav_command("viewer", *viewer, *common))
            wait_for += f",{VIEWER_READY}"
        for name in self.names:
            self._spawn(f"navigation-{name}", gridnav_command(
                "navigation", "--map", str(args.map), "--name", name, "--strategy", args.strategy,
                "--max-sim-time", str(args.max_sim_time), "--wait-for", wait_for,
                *(["--stay"] if args.stay else []), *common))

    def _lost(self, name: str, code: int | None) -> NavStatus:
        """The outcome of a robot whose navigation role died: where it was last heard of."""
        last = self.last.get(name)
        robot = next(r for r in self.spec.fleet if r.name == name)
        cells = [tuple(e[1:]) for e in self.timeline[name]] or [robot.start]
        truth = self.truth.get(name)
        if truth is not None:  # where its body is (it may have driven on after its last status)
            c = self.spec.cell_size_m
            here = (int(truth.x_m // c), int(truth.y_m // c))
            if here != cells[-1]:
                cells.append(here)
        return NavStatus(state="lost", cell=cells[-1], heading=last.heading if last else "N",
                         t_s=last.t_s if last else 0.0, moves=len(cells) - 1,
                         scans=last.scans if last else 0, outcome="lost", visited=tuple(cells),
                         start=robot.start, goal=robot.goal,
                         detail=f"its navigation role ended with code {code}")

    def _spawn(self, name: str, cmd: list[str]) -> None:
        self.procs[name] = spawn(cmd, self.logs / f"{name}.log")

    def _watch(self, stop_event: threading.Event) -> dict[str, int]:
        """Follow the robots until every navigation role has exited; their exit codes."""
        codes: dict[str, int] = {}
        stopping: float | None = None  # --stay: when the navigation roles were told to stop
        while len(codes) < len(self.names):
            self._take_statuses(0.05)
            if stop_event.is_set():
                if not self.args.stay or (stopping is not None and
                                          time.monotonic() - stopping > STAY_STOP_S):
                    print("gridnav run: interrupted; stopping the roles", file=sys.stderr)
                    raise GridnavError("interrupted")
                if stopping is None:  # --stay runs until stopped: that is its end
                    stopping = time.monotonic()
                    print("gridnav run: stopping; the robots stay where they are", flush=True)
                    for name in self.names:
                        proc = self.procs[f"navigation-{name}"]
                        if proc.poll() is None:
                            proc.send_signal(signal.SIGINT)
            for name in self.names:
                if name in codes:
                    continue
                ended = reap(self.procs[f"navigation-{name}"])
                if ended is not None:
                    codes[name] = ended[0]
                    self.ended_s[name] = round(self.clock_s(), 2)
                    self.peak_mb[f"navigation-{name}"] = ended[1]
            for role, proc in self.procs.items():
                if not role.startswith("navigation-") and proc.poll() is not None:
                    raise GridnavError(f"the {role} role exited early (code {proc.returncode}); "
                                       f"see {self.logs / (role + '.log')}")
        deadline = time.monotonic() + FINAL_STATUS_S
        while len(self.final) < len(self.names) and time.monotonic() < deadline:
            self._take_statuses(0.1)
        return codes

    def _take_statuses(self, wait_s: float) -> None:
        item = self.inbox.get(wait_s)
        while item is not None:
            name, payload = item
            try:
                st = NavStatus.decode(payload)
            except MessageError:
                st = None
            if st is not None:
                if self.first_status_s is None:
                    self.first_status_s = self.clock_s()
                before = self.last.get(name)
                if name not in self.truth and (before is None or tuple(before.cell) !=
                                               tuple(st.cell) or not self.timeline[name]):
                    # No world's truth (a real robot): the cells as navigation reports them.
                    self.timeline[name].append([round(self.clock_s(), 2), *st.cell])
                if before is None or before.state != st.state:
                    print(f"{name:<10} {self.clock_s():7.1f} s  cell {tuple(st.cell)}  "
                          f"moves {st.moves:<3} {st.state}", flush=True)
                self.last[name] = st
                if st.outcome is not None:
                    self.final[name] = st
            item = self.inbox.get(0)

    def _on_truth(self, name: str, payload: bytes) -> None:
        try:
            truth = SimTruth.decode(payload)
        except MessageError:
            return
        with self._lock:
            before = self.truth.get(name)
            self.truth[name] = truth
            self._enter(name, truth)
            # A contact the world recorded since this body's last truth: once per pair (both
            # bodies record it when both move).
            for fault in truth.faults[len(before.faults) if before else 0:]:
                if fault.startswith(CONTACT_PREFIX):
                    pair = sorted((name, fault.removeprefix(CONTACT_PREFIX)))
                    if not any(c["robots"] == pair and abs(c["t_s"] - truth.t_s) < 1.0
                               for c in self.contacts):
                        self.contacts.append({"robots": pair, "t_s": round(truth.t_s, 2)})

    def _enter(self, name: str, truth: SimTruth) -> None:
        """The timeline from the world's truth: a cell is entered when the body is in it,
        clear of its borders (``common.simworld.world.cell_entered``)."""
        line = self.timeline[name]
        last = tuple(line[-1][1:]) if line else None
        cell = cell_entered(truth.x_m, truth.y_m, self.spec.cell_size_m, last)
        if cell != last:
            line.append([round(truth.t_s, 2), *cell])

    # --- the report --------------------------------------------------------------------

    def report(self, wall_s: float) -> dict[str, Any]:
        spec = self.spec
        robots: dict[str, Any] = {}
        for robot in spec.fleet:
            st = self.final[robot.name]
            truth = self.truth.get(robot.name)
            faults = list(truth.faults) if truth is not None else []
            robots[robot.name] = {
                "reached": st.outcome == "reached", "reason": st.outcome,
                # The last goal set (nav/goal), else the file's.
                "start": list(robot.start), "goal": list(st.goal), "moves": st.moves,
                "path": [list(c) for c in st.visited], "timeline": self.timeline[robot.name],
                "scans": st.scans, "collisions": sum(1 for f in faults if "cone" in f),
                "sim_time_s": st.t_s,
            }
            if st.outcome == "lost":
                robots[robot.name]["lost_at_s"] = self.ended_s.get(robot.name)
        lower = _lower_bounds(spec)
        # From the first robot's first status (the roles' start left out) to the last arrival.
        begin = self.first_status_s or 0.0
        ends = [r["timeline"][-1][0] - begin for r in robots.values()
                if r["reached"] and r["timeline"]]
        return {
            "robots": robots,
            "robot_collisions": len(self.contacts),
            "contacts": self.contacts,
            "makespan_s": round(max(ends), 2) if ends else None,
            "sum_of_moves": sum(r["moves"] for r in robots.values()),
            "lower_bound_moves": sum(lower),
            "sim_time_s": max(r["sim_time_s"] for r in robots.values()),
            "wall_time_s": round(wall_s, 3),
            "speed": self.speed,
            "peak_rss_mb": {role: _round(self.peak_mb[role] if role in self.peak_mb
                                         else memory_mb(p.pid, "VmHWM"))
                            for role, p in self.procs.items()},
            "map": spec.path,
        }

    def close(self) -> None:
        if self.bus is not None:
            self.bus.close()
        for kind in ROLE_ORDER:
            for role, proc in self.procs.items():
                if role == kind or role.startswith(kind + "-"):
                    stop(proc)


def _lower_bounds(spec: MapSpec) -> list[int]:
    """Each robot's own shortest path on the true map: the map at the start, or, where a
    robot's goal is walled off then, once the events have added and taken away their cones."""
    at_start = spec.blocked_mask()
    goals = [r.goal for r in spec.fleet]
    fields = distance_fields(at_start, goals)
    after = at_start.copy()
    for event in spec.events:
        after[event.cell[1], event.cell[0]] = event.add
    later = distance_fields(after, goals)
    return [int(f[r.start[1], r.start[0]] if f[r.start[1], r.start[0]] < at_start.size
                else g[r.start[1], r.start[0]])
            for f, g, r in zip(fields, later, spec.fleet)]


def _round(mb: float | None) -> float | None:
    return None if mb is None else round(mb, 1)


def _print_summary(report: dict[str, Any], logs: Path, drawn: Path | None) -> None:
    robots = report["robots"]
    reached = sum(r["reached"] for r in robots.values())
    print(f"{reached} of {len(robots)} robots reached their goals: {report['sum_of_moves']} moves "
          f"(lower bound {report['lower_bound_moves']}), makespan {report['makespan_s']} s, "
          f"robot-robot contacts {report['robot_collisions']}, cone collisions "
          f"{sum(r['collisions'] for r in robots.values())}")
    for name, r in robots.items():
        print(f"  {name:<10} {r['reason']:<11} {r['moves']:>3} moves  path "
              + " ".join(f"({x},{y})" for x, y in r["path"]))
    if drawn is not None:
        print(f"map: {drawn / 'map.png'}  video: {drawn / 'run.mp4'}")
    print(f"logs: {logs}")
