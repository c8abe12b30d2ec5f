"""``gridnav run``: a whole mission on one machine, every role its own process."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents,
                 brick: argparse.ArgumentParser, links: tuple[str, ...]) -> None:
    """``brick``: the robot role's brick flags, passed on to the robot it starts; ``links``:
    the links the virtual brick emulates."""
    p = sub.add_parser("run", parents=[parents.namespace, brick],
                       help="run a mission: start the roles, drive to the goal, stop")
    p.add_argument("map", metavar="MAP.yaml")
    p.add_argument("--report", metavar="FILE", help="write a JSON report of the run")
    p.add_argument("--out", metavar="DIR", help="logs (and, with the viewer, images and video)")
    p.add_argument("--strategy", choices=("seed", "fast"), default="fast")
    p.add_argument("--speed", type=flags.speed, default=0.0, metavar="X",
                   help="simulated time per wall second; 0 = as fast as possible (default)")
    p.add_argument("--realtime", action="store_const", const=1.0, dest="speed",
                   help="the same as --speed 1")
    p.add_argument("--max-sim-time", type=flags.positive_seconds, default=3600.0, metavar="S")
    p.add_argument("--backend", choices=("sim", "nxt", "virtual-nxt"), default="sim",
                   help="sim (default); nxt: a real brick (see the robot's brick flags, "
                        "passed on); virtual-nxt: a virtual brick driven through nxt-python")
    p.add_argument("--seed", type=int, default=None, help="simulator seed (default: the map's)")
    p.add_argument("--link", choices=links, default="usb",
                   help="with --backend virtual-nxt: the link the virtual brick emulates "
                        "(default usb)")
    p.add_argument("--stay", action="store_true",
                   help="after reaching the goal, wait for the next one (nav/goal: a ROS 2 "
                        "goal pose, the operator's page) until stopped (Ctrl-C)")
    p.add_argument("--no-draw", action="store_true", help="do not start the viewer")
    p.add_argument("--draw", action="store_true",
                   help="start the viewer even if the map does not ask for it (DrawMap: 0)")
    p.add_argument("--serve", type=int, metavar="PORT",
                   help="the viewer's live page on 127.0.0.1:PORT (starts the viewer)")
    p.add_argument("--snapshots", action="store_true", help="the viewer's PNG per map change")
    p.add_argument("--control", action="store_true",
                   help="with --serve: the operator's page (goals, cones, teleop, stop)")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="use this router instead of starting one")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from common.errors import ConfigError
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from services.mission.fleet_run import FleetRun
    from services.mission.mission_run import MissionRun

    spec = load_map(args.map)  # a bad map fails here, before any process starts
    if args.backend != "sim" and args.speed not in (0.0, 1.0):
        raise ConfigError(f"--speed: a {args.backend} brick runs in real time; drop --speed")
    if len(spec.fleet) > 1:
        fleet = FleetRun(args, spec)  # what a fleet cannot do yet fails here
        return run_role(lambda: fleet, "run")
    return run_role(lambda: MissionRun(args, spec), "run")
