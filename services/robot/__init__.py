"""The robot role: the bridge beside the robot (``gridnav robot``), and ``gridnav calibrate``.

It owns the hardware (the simulator, or a real NXT through nxt-python), runs
the seed's motion primitives next to it and serves them on ``nav/cmd``.
"""

from __future__ import annotations

import argparse
from typing import Any, Callable

from common import flags
from common.flags import Parents

HEADINGS = ("N", "E", "S", "W")


def brick_flags(config: bool = True, odometry: bool = False) -> argparse.ArgumentParser:
    """How to reach a brick: a parent parser for ``robot``, ``calibrate`` and ``run``; with
    ``odometry``, ``--odometry`` too (the robot role's, which ``run`` passes on)."""
    p = argparse.ArgumentParser(add_help=False)
    if odometry:
        odometry_flag(p)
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
    g.add_argument("--connect-brick-s", type=flags.positive_seconds, default=30.0, metavar="S",
                   help="how long to wait for the brick at start (default 30)")
    return p


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("robot", parents=[parents.session, brick_flags(odometry=True)],
                       help="run the robot role: simulator or NXT, primitives, nav/cmd")
    p.add_argument("--map", required=True, metavar="MAP.yaml", help="the arena (and the start cell)")
    p.add_argument("--backend", choices=("sim", "nxt"), default="sim")
    p.add_argument("--speed", type=flags.speed, default=0.0, metavar="X",
                   help="simulated time per wall second; 0 = as fast as possible (default)")
    p.add_argument("--realtime", action="store_const", const=1.0, dest="speed",
                   help="the same as --speed 1")
    p.add_argument("--seed", type=int, default=None,
                   help="simulator seed (default: the map's seed)")
    p.add_argument("--start-heading", choices=HEADINGS, default=None,
                   help="where the robot faces at the start cell (default: the map's, else N "
                        "as in the seed)")
    p.add_argument("--no-noise", action="store_true",
                   help="simulate a perfect robot: no slip, no mismatch, no sensor noise")
    flags.robot_name(p)
    p.add_argument("--arena", action="store_true",
                   help="simulate every robot of the fleet file in one arena, in this one "
                        "process on one clock (each robot's keys under its name; its sonar "
                        "sees the others)")
    p.add_argument("--no-square", action="store_true",
                   help="do not fix the heading on the lines while advancing")
    p.set_defaults(func=robot)

    p = sub.add_parser("calibrate", parents=[parents.verbose, brick_flags(config=False)],
                       help="measure green, white and a cone; write the thresholds")
    p.add_argument("--config", required=True, metavar="ROBOT.yaml",
                   help="the robot config to update (created from the defaults if missing)")
    p.add_argument("--dry-run", action="store_true", help="measure and print, write nothing")
    p.set_defaults(func=calibrate)

    p = sub.add_parser("nxt-info", parents=[parents.verbose, brick_flags()],
                       help="find NXT bricks: name, firmware, battery, ports, round trip; "
                            "a hint for each way finding one fails")
    p.set_defaults(func=nxt_info)


def odometry_flag(p: argparse.ArgumentParser) -> None:
    """``--odometry FILE``: for ``robot``, and ``run`` passes it on."""
    p.add_argument("--odometry", metavar="FILE",
                   help="the robot's odometry calibration (its track and wheels, learnt from "
                        "the line fixes): started from if the file is there, written when the "
                        "robot role stops; one file per robot")


def brick_connector(args: argparse.Namespace) -> Callable[[], Any]:
    """How to reach the brick the flags name (``--nxt-server``, or nxt-python's locator)."""
    from services.robot.nxt_backend import locator_connector, socket_connector

    if args.nxt_server:
        return socket_connector(args.nxt_server)
    backends = [b.strip() for b in args.nxt_backends.split(",")] if args.nxt_backends else None
    if args.nxt_devfile and backends is None:
        backends = ["devfile"]
    return locator_connector(args.nxt_name, args.nxt_host, backends, args.nxt_devfile)


def robot(args: argparse.Namespace) -> int:
    import dataclasses
    from pathlib import Path

    from common.bus import SHORT_LEASE_S, SessionOptions, open_bus
    from common.cells import Heading
    from common.errors import ConfigError
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from common.robot_config import load_robot_config
    from services.robot.motion_params import MotionParams
    from services.robot.nxt_backend import NxtHardware
    from services.robot.primitives import Motion
    from services.robot.robot_role import RobotRole
    from services.robot.sim_backend import SimBackend

    # A short lease: the robot halts ~3 s after it loses sight of the navigation role.
    opts = dataclasses.replace(SessionOptions.from_args(args), lease_s=SHORT_LEASE_S)
    spec = load_map(args.map)
    if args.arena:
        if args.backend != "sim" or args.name or args.start_heading or args.odometry:
            raise ConfigError("--arena simulates the file's robots as it lists them: not with "
                              "--backend nxt, --name, --start-heading or --odometry")
        return run_role(lambda: _arena(args, spec, opts), "robot")
    spec = spec.for_robot(args.name) if args.name else spec
    heading = Heading(args.start_heading) if args.start_heading else spec.start_heading
    keys = Keys(robot=args.name or "")
    odometry = Path(args.odometry) if args.odometry else None

    def motion(hw: Any, params: MotionParams) -> Motion:
        return Motion(hw, spec.rows, spec.cols, spec.cell_size_m, spec.start, heading, params)

    if args.backend == "nxt":
        config = load_robot_config(args.config)
        connect = brick_connector(args)

        def build() -> RobotRole:
            hw = NxtHardware(connect, config, args.connect_brick_s)
            params = MotionParams.for_robot(config, square_on_lines=not args.no_square)
            return RobotRole(open_bus(opts), keys, hw, motion(hw, params), speed=1.0,
                             backend="nxt", odometry_path=odometry)
    else:
        def build() -> RobotRole:
            sim = SimBackend(spec, sim_params(args), seed=args.seed,
                             start_heading_rad=heading.yaw_rad)
            params = MotionParams(square_on_lines=not args.no_square)
            return RobotRole(open_bus(opts), keys, sim, motion(sim, params), speed=args.speed,
                             simulator=sim, odometry_path=odometry)

    return run_role(build, "robot")


def sim_params(args: argparse.Namespace) -> Any:
    from common.simworld import SimParams

    return SimParams().quiet() if args.no_noise else SimParams()


def _arena(args: argparse.Namespace, spec: Any, opts: Any) -> Any:
    """Every robot of ``spec`` on one simulated arena, one role each, one bus, one clock."""
    from common.bus import open_bus
    from common.keys import Keys
    from common.simworld.arena import Arena
    from services.robot.arena_host import ArenaHost
    from services.robot.motion_params import MotionParams
    from services.robot.primitives import Motion
    from services.robot.robot_role import RobotRole
    from services.robot.sim_backend import SimBackend

    arena = Arena(spec, sim_params(args), seed=args.seed, make=SimBackend)
    bus = open_bus(opts)
    roles = []
    for robot in spec.fleet:
        body = arena.bodies[robot.name]
        motion = Motion(body, spec.rows, spec.cols, spec.cell_size_m, robot.start, robot.heading,
                        MotionParams(square_on_lines=not args.no_square))
        roles.append(RobotRole(bus, Keys(robot=robot.name), body, motion,
                               speed=args.speed, simulator=body))
    return ArenaHost(roles, args.speed)


def calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from common.robot_config import load_robot_config, write_thresholds
    from services.robot.calibrate import calibrate as measure
    from services.robot.nxt_backend import NxtHardware

    config_path = Path(args.config)
    config = load_robot_config(config_path if config_path.exists() else None)
    hw = NxtHardware(brick_connector(args), config, args.connect_brick_s)
    try:
        hw.open()
        result = measure(hw, config)
    finally:
        hw.close()
    print(f"green {result.green:.1f} %, white {result.white:.1f} %, cone one cell away "
          f"{result.cone_cm} cm -> line_level {result.line_level}, "
          f"cone_distance_cm {result.cone_distance_cm}, line_count "
          f"{'true' if result.line_count else 'false (the firmware cannot tell them apart)'}")
    if not args.dry_run:
        write_thresholds(config_path, result.line_level, result.cone_distance_cm,
                         result.line_count)
        print(f"wrote {config_path}")
    return 0


def nxt_info(args: argparse.Namespace) -> int:
    """Exit 0 when a brick was found, 1 when none was."""
    import logging

    import nxt.locator

    if not args.verbose:  # nxt-python logs each backend tried, and a traceback per refusal
        logging.getLogger("nxt").setLevel(logging.CRITICAL)
    from common.robot_config import load_robot_config
    from services.robot.nxt_info import find_bricks, probe

    config = load_robot_config(args.config)
    filters: dict[str, Any] = {"name": args.nxt_name, "host": args.nxt_host}
    if args.nxt_server:
        host, _, port = args.nxt_server.rpartition(":")
        backends = ["socket"]
        filters.update(server_host=host, server_port=int(port) if port.isdigit() else port)
    elif args.nxt_devfile:
        backends = ["devfile"]
        filters["filename"] = args.nxt_devfile
    else:
        backends = [b.strip() for b in (args.nxt_backends or "usb,bluetooth").split(",")]
    bricks, hints = find_bricks(backends, nxt.locator.find, **filters)
    for brick in bricks:
        try:
            print("\n".join(probe(brick, config).lines()))
        finally:
            brick.close()
    for hint in hints:
        print(hint)
    return 0 if bricks else 1
