"""``gridnav``: one command for every role, the router, the mission and the map checker.

Every error a user can cause ends in one line on stderr and an exit code:
0 done, 2 bad map file or flags, 3 goal not reached, 1 anything else.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from pathlib import Path
from typing import Sequence

from common.bus import SessionOptions, add_session_flags
from common.errors import ConfigError, GridnavError
from common.keys import Keys, check_namespace

logger = logging.getLogger("gridnav")

class _Parser(argparse.ArgumentParser):
    """argparse that exits 2 with one line, as every other bad input does."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message}\n")


def _brick_flags(p: argparse.ArgumentParser, config: bool = True) -> None:
    g = p.add_argument_group("NXT brick (--backend nxt)")
    if config:
        g.add_argument("--config", metavar="ROBOT.yaml",
                       help="robot config: ports, geometry, gears, thresholds (default: built in)")
    g.add_argument("--nxt-server", metavar="HOST:PORT",
                   help="reach the brick through nxt-python's socket backend (an nxt-server, "
                        "or gridnav virtual-brick)")
    g.add_argument("--nxt-name", metavar="NAME", help="the brick's name, to pick one of several")
    g.add_argument("--nxt-host", metavar="BTADDR", help="the brick's Bluetooth address")
    g.add_argument("--nxt-backends", metavar="LIST",
                   help="nxt-python backends to try, e.g. usb,bluetooth (default: its own)")
    g.add_argument("--nxt-devfile", metavar="PATH",
                   help="a paired brick's serial device, e.g. /dev/rfcomm0 (devfile backend)")
    g.add_argument("--connect-brick-s", type=float, default=30.0, metavar="S",
                   help="how long to wait for the brick at start (default 30)")


def _connector(args: argparse.Namespace):
    from services.robot.nxt_backend import locator_connector, socket_connector

    if args.nxt_server:
        return socket_connector(args.nxt_server)
    backends = [b.strip() for b in args.nxt_backends.split(",")] if args.nxt_backends else None
    if args.nxt_devfile and backends is None:
        backends = ["devfile"]
    return locator_connector(args.nxt_name, args.nxt_host, backends, args.nxt_devfile)


def _common(p: argparse.ArgumentParser, session: bool = True) -> None:
    p.add_argument("--ns", default="", metavar="NAME",
                   help="key namespace, so several robots or runs share one network")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    if session:
        add_session_flags(p)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gridnav", description="Drive a LEGO NXT across a grid arena over Zenoh.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("check", help="validate a map file and print a one-line summary")
    p.add_argument("map", metavar="MAP.yaml")

    p = sub.add_parser("router", help="run a Zenoh router")
    _common(p)

    p = sub.add_parser("mapping", help="run the mapping role")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--planner", choices=("auto", "python", "jit"), default="auto",
                   help="planner kernels: plain Python, numba JIT, or by grid size (default)")
    p.add_argument("--state", metavar="FILE",
                   help="save the grid here on every change, and start from it if it exists")
    _common(p)

    p = sub.add_parser("robot", help="run the robot role: simulator or NXT, primitives, nav/cmd")
    p.add_argument("--map", required=True, metavar="MAP.yaml", help="the arena (and the start cell)")
    p.add_argument("--backend", choices=("sim", "nxt"), default="sim")
    p.add_argument("--speed", type=float, default=0.0, metavar="X",
                   help="simulated time per wall second; 0 = as fast as possible (default)")
    p.add_argument("--realtime", action="store_const", const=1.0, dest="speed",
                   help="the same as --speed 1")
    p.add_argument("--seed", type=int, default=None,
                   help="simulator seed (default: the map's seed)")
    _brick_flags(p)
    p.add_argument("--start-heading", choices=("N", "E", "S", "W"), default="N",
                   help="where the robot faces at the start cell (the seed: N)")
    p.add_argument("--no-noise", action="store_true",
                   help="simulate a perfect robot: no slip, no mismatch, no sensor noise")
    p.add_argument("--no-square", action="store_true",
                   help="do not fix the heading on the lines while advancing")
    _common(p)

    p = sub.add_parser("virtual-brick", help="serve the simulator as an NXT brick (nxt-server)")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=2727, help="TCP port (default 2727, nxt-server's)")
    p.add_argument("--config", metavar="ROBOT.yaml", help="robot config: ports, gears, signs")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--start-heading", choices=("N", "E", "S", "W"), default="N")
    p.add_argument("--no-noise", action="store_true")
    p.add_argument("-v", "--verbose", action="store_true")

    p = sub.add_parser("calibrate", help="measure green, white and a cone; write the thresholds")
    p.add_argument("--config", required=True, metavar="ROBOT.yaml",
                   help="the robot config to update (created from the defaults if missing)")
    p.add_argument("--dry-run", action="store_true", help="measure and print, write nothing")
    _brick_flags(p, config=False)
    p.add_argument("-v", "--verbose", action="store_true")

    p = sub.add_parser("viewer", help="run the viewer role: the live map as images, video, a page")
    p.add_argument("--out", metavar="DIR", help="write map.png, run.mp4 (and snapshots) here")
    p.add_argument("--serve", type=int, metavar="PORT", help="serve a live page on this port")
    p.add_argument("--serve-host", default="127.0.0.1",
                   help="address for the live page (default 127.0.0.1)")
    p.add_argument("--snapshots", action="store_true", help="a PNG whenever the map changes")
    p.add_argument("--video-rate", type=float, default=2.0, metavar="HZ",
                   help="video frames per simulated second (default 2)")
    p.add_argument("--video-fps", type=int, default=20, help="video playback rate (default 20)")
    p.add_argument("--cell-size-m", type=float, default=0.30)
    _common(p)

    p = sub.add_parser("record", help="record everything the roles publish into an MCAP file")
    p.add_argument("--out", required=True, metavar="RUN.mcap")
    _common(p)

    p = sub.add_parser("replay", help="publish a recorded MCAP file again")
    p.add_argument("file", metavar="RUN.mcap")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="replay pace: 1 as recorded (default), 0 as fast as possible")
    p.add_argument("--wait-for", default="", metavar="ROLES",
                   help="roles to wait for before replaying, e.g. viewer")
    _common(p)

    p = sub.add_parser("secure", help="make credentials and configs for a secured network")
    p.add_argument("action", choices=("init",))
    p.add_argument("dir", metavar="DIR", help="a new directory for the credentials and configs")
    p.add_argument("--auth", choices=("usrpwd", "tls"), default="usrpwd",
                   help="how sessions prove who they are: user and password (default), or "
                        "TLS client certificates from a CA made for DIR (needs openssl)")
    p.add_argument("--listen", default=None, help="the router's endpoint (default "
                   "tcp/127.0.0.1:7447, or tls/127.0.0.1:7447 with --auth tls)")
    p.add_argument("--connect", default=None, help="what the clients connect to "
                   "(default: the --listen endpoint)")
    p.add_argument("--host", action="append", default=[], metavar="NAME",
                   help="with --auth tls: another name or address the router's certificate "
                        "is valid for (repeatable)")

    p = sub.add_parser("navigation", help="run the navigation role: the mission")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--strategy", choices=("seed", "fast"), default="fast",
                   help="seed: scan all four ways at every cell, the seed's timings; "
                        "fast: look only where needed (default)")
    p.add_argument("--max-sim-time", type=float, default=3600.0, metavar="S",
                   help="give up after this much simulated (robot) time (default 3600)")
    p.add_argument("--start-heading", choices=("N", "E", "S", "W"), default="N")
    p.add_argument("--wait-s", type=float, default=30.0,
                   help="how long to wait for the mapping and robot roles (default 30)")
    p.add_argument("--result", metavar="FILE", help="write the outcome as JSON here too")
    p.add_argument("--wait-for", default="mapping,robot", metavar="ROLES",
                   help="liveliness tokens to wait for before starting (default "
                        "mapping,robot; add viewer/ready to have the video start with the run)")
    _common(p)

    p = sub.add_parser("run", help="run a mission: start the roles, drive to the goal, stop")
    p.add_argument("map", metavar="MAP.yaml")
    p.add_argument("--report", metavar="FILE", help="write a JSON report of the run")
    p.add_argument("--out", metavar="DIR", help="logs (and, with the viewer, images and video)")
    p.add_argument("--strategy", choices=("seed", "fast"), default="fast")
    p.add_argument("--speed", type=float, default=0.0, metavar="X",
                   help="simulated time per wall second; 0 = as fast as possible (default)")
    p.add_argument("--realtime", action="store_const", const=1.0, dest="speed",
                   help="the same as --speed 1")
    p.add_argument("--max-sim-time", type=float, default=3600.0, metavar="S")
    p.add_argument("--backend", choices=("sim", "nxt", "virtual-nxt"), default="sim",
                   help="sim (default); nxt: a real brick (see the robot's brick flags, "
                        "passed on); virtual-nxt: a virtual brick driven through nxt-python")
    p.add_argument("--seed", type=int, default=None, help="simulator seed (default: the map's)")
    _brick_flags(p)
    p.add_argument("--no-draw", action="store_true", help="do not start the viewer")
    p.add_argument("--draw", action="store_true",
                   help="start the viewer even if the map does not ask for it (DrawMap: 0)")
    p.add_argument("--serve", type=int, metavar="PORT",
                   help="the viewer's live page on 127.0.0.1:PORT (starts the viewer)")
    p.add_argument("--snapshots", action="store_true", help="the viewer's PNG per map change")
    p.add_argument("--ns", default="", metavar="NAME")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="use this router instead of starting one")
    p.add_argument("-v", "--verbose", action="store_true")

    return parser


def cmd_check(args: argparse.Namespace) -> int:
    from common.mapfile import load_map
    from services.mapping.grid import GridModel

    spec = load_map(args.map)
    model = GridModel.from_spec(spec)
    length = model.wavefront.distance(spec.start)
    plan = (f"shortest path {length} moves" if length < model.unreachable
            else "goal unreachable on the known map")
    if spec.unknown_map:
        plan = f"cones unknown to the robot, {spec.cone_count()} in the arena"
    print(f"{args.map}: ok: {spec.summary()}; {plan}")
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    from common.bus import run_router
    from common.role import install_stop_handlers

    opts = SessionOptions.from_args(args)
    stop = threading.Event()
    install_stop_handlers(stop)
    where = ", ".join(opts.listen) or (f"the endpoints in {opts.config_file}" if opts.config_file
                                       else "tcp/127.0.0.1:7447")
    logger.info("router listening on %s", where)
    run_router(opts, stop)
    return 0


def cmd_mapping(args: argparse.Namespace) -> int:
    from common.bus import open_bus
    from common.mapfile import load_map
    from common.role import run_role
    from services.mapping.service import MappingRole

    from common.memory import trim_heap

    spec = load_map(args.map)
    trim_heap()  # the YAML parse of a large map leaves freed heap behind
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    state = Path(args.state) if args.state else None
    return run_role(lambda: MappingRole(open_bus(opts), keys, spec, backend=args.planner,
                                        state_path=state), "mapping")


def cmd_robot(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from common.bus import open_bus
    from common.grid import Heading
    from common.mapfile import load_map
    from common.role import run_role
    from services.robot.primitives import Motion, MotionParams
    from services.robot.service import RobotRole
    from services.robot.sim import SimParams, Simulator

    spec = load_map(args.map)
    if args.backend == "nxt":
        return _robot_nxt(args, spec)
    if args.speed < 0:
        raise ConfigError(f"--speed: must be 0 (as fast as possible) or more, got {args.speed}")
    heading = Heading[args.start_heading]
    params = SimParams().quiet() if args.no_noise else SimParams()
    sim = Simulator(spec, params, seed=args.seed, start_heading_rad=heading.yaw_rad)
    motion_params = MotionParams()
    if args.no_square:
        motion_params = replace(motion_params, square_on_lines=False)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, heading,
                    motion_params)
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    return run_role(lambda: RobotRole(open_bus(opts), keys, sim, motion, speed=args.speed,
                                      simulator=sim), "robot")


def cmd_navigation(args: argparse.Namespace) -> int:
    from common.bus import open_bus
    from common.grid import Heading
    from common.mapfile import load_map
    from common.role import run_role
    from services.navigation.navigator import NavParams, Strategy
    from services.navigation.service import NavigationRole

    spec = load_map(args.map)
    if args.max_sim_time <= 0:
        raise ConfigError(f"--max-sim-time: must be positive, got {args.max_sim_time}")
    params = NavParams(strategy=Strategy(args.strategy), max_sim_time_s=args.max_sim_time,
                       cell_size_m=spec.cell_size_m, seed=spec.seed)
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    return run_role(lambda: NavigationRole(open_bus(opts), keys, spec, params,
                                           Heading[args.start_heading], args.wait_s,
                                           args.result,
                                           tuple(r for r in args.wait_for.split(",") if r)),
                    "navigation")


def _robot_nxt(args: argparse.Namespace, spec) -> int:
    from dataclasses import replace

    from common.bus import open_bus
    from common.grid import Heading
    from common.role import run_role
    from services.robot.config import load_robot_config
    from services.robot.nxt_backend import NxtHardware
    from services.robot.primitives import Motion, MotionParams
    from services.robot.service import RobotRole

    config = load_robot_config(args.config)
    connect = _connector(args)
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    heading = Heading[args.start_heading]
    params = replace(MotionParams(), wheel_radius_m=config.wheel_radius_m,
                     axle_track_m=config.axle_track_m, light_offset_m=config.light_offset_m,
                     line_threshold=config.line_level, cone_distance_cm=config.cone_distance_cm,
                     square_on_lines=not args.no_square)

    def build() -> RobotRole:
        hw = NxtHardware(connect, config)
        if not hw.wait_connected(args.connect_brick_s):
            hw.close()
            raise GridnavError(f"no NXT brick within {args.connect_brick_s} s: {hw.last_error}")
        motion = Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, heading, params)
        role = RobotRole(open_bus(opts), keys, hw, motion, speed=1.0, backend="nxt")
        role.on_close = hw.close
        return role

    return run_role(build, "robot")


def cmd_virtual_brick(args: argparse.Namespace) -> int:
    from common.grid import Heading
    from common.mapfile import load_map
    from common.role import install_stop_handlers
    from services.robot.config import load_robot_config
    from services.robot.sim import SimParams, Simulator
    from services.robot.virtual_brick import BrickWorld, VirtualBrick

    spec = load_map(args.map)
    config = load_robot_config(args.config)
    params = SimParams().quiet() if args.no_noise else SimParams()
    params = SimParams(**{**params.__dict__, "wheel_radius_m": config.wheel_radius_m,
                          "axle_track_m": config.axle_track_m,
                          "light_offset_m": config.light_offset_m})
    sim = Simulator(spec, params, seed=args.seed,
                    start_heading_rad=Heading[args.start_heading].yaw_rad)
    try:
        brick = VirtualBrick(BrickWorld(sim, config), host=args.host, port=args.port)
    except OSError as exc:
        raise ConfigError(f"--port {args.port}: cannot listen on {args.host}: {exc.strerror}") \
            from None
    stop = threading.Event()
    install_stop_handlers(stop)
    brick.serve(stop)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from services.robot.calibrate import calibrate
    from services.robot.config import load_robot_config, write_thresholds
    from services.robot.nxt_backend import NxtHardware

    config_path = Path(args.config)
    config = load_robot_config(config_path if config_path.exists() else None)
    hw = NxtHardware(_connector(args), config)
    try:
        if not hw.wait_connected(args.connect_brick_s):
            raise GridnavError(f"no NXT brick within {args.connect_brick_s} s: {hw.last_error}")
        result = calibrate(hw, config)
    finally:
        hw.close()
    print(f"green {result.green:.1f} %, white {result.white:.1f} %, cone one cell away "
          f"{result.cone_cm} cm -> line_level {result.line_level}, "
          f"cone_distance_cm {result.cone_distance_cm}")
    if not args.dry_run:
        write_thresholds(config_path, result.line_level, result.cone_distance_cm)
        print(f"wrote {config_path}")
    return 0


def cmd_viewer(args: argparse.Namespace) -> int:
    from common.bus import open_bus
    from common.role import run_role
    from services.viewer.service import ViewerRole

    if args.video_rate <= 0 or args.video_fps <= 0:
        raise ConfigError("--video-rate and --video-fps must be positive")
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    out = Path(args.out) if args.out else None
    return run_role(lambda: ViewerRole(open_bus(opts), keys, out, args.serve, args.serve_host,
                                       args.video_rate, args.video_fps, args.snapshots,
                                       cell_size_m=args.cell_size_m),
                    "viewer")


def cmd_record(args: argparse.Namespace) -> int:
    from common.bus import open_bus
    from common.role import run_role
    from services.recorder import Recorder

    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    return run_role(lambda: Recorder(open_bus(opts), keys, Path(args.out)), "record")


def cmd_replay(args: argparse.Namespace) -> int:
    from common.bus import open_bus
    from common.role import run_role
    from services.recorder import Replayer

    if args.speed < 0:
        raise ConfigError(f"--speed: must be 0 (as fast as possible) or more, got {args.speed}")
    keys = Keys(args.ns)
    opts = SessionOptions.from_args(args)
    wait = tuple(r for r in args.wait_for.split(",") if r)
    return run_role(lambda: Replayer(open_bus(opts), keys, Path(args.file), args.speed, wait),
                    "replay")


def cmd_secure(args: argparse.Namespace) -> int:
    from services.secure import default_endpoint, init

    out = Path(args.dir)
    listen = args.listen or default_endpoint(args.auth)
    users = init(out, listen, args.connect or listen, args.auth, tuple(args.host))
    what = "a CA (ca.pem, ca.key)" if args.auth == "tls" else "users.txt"
    carry = " carrying its certificate" if args.auth == "tls" else ""
    print(f"wrote {out}: router.json5, {what} and a client config per user{carry} "
          f"({', '.join(users)}); keep the directory private")
    print(f"router: gridnav router --zenoh-config {out / 'router.json5'}")
    print(f"a role: gridnav navigation ... --zenoh-config {out / 'navigation.json5'}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from services.mission import run_mission

    return run_mission(args)


def main(argv: Sequence[str] | None = None) -> int:
    from common.logs import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging(args.command, getattr(args, "verbose", False))
    try:
        if hasattr(args, "ns"):
            check_namespace(args.ns)
        handler = {"check": cmd_check, "router": cmd_router, "mapping": cmd_mapping,
                   "robot": cmd_robot, "navigation": cmd_navigation,
                   "virtual-brick": cmd_virtual_brick, "calibrate": cmd_calibrate,
                   "viewer": cmd_viewer, "record": cmd_record, "replay": cmd_replay,
                   "secure": cmd_secure,
                   "run": cmd_run}[args.command]
        return handler(args)
    except GridnavError as exc:
        print(f"gridnav {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
