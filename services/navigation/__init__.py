"""The navigation role: the mission, as the seed's Navigation node ran it (``gridnav navigation``)."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("navigation", parents=[parents.session],
                       help="run the navigation role: the mission")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--strategy", choices=("seed", "fast"), default="fast",
                   help="seed: scan all four ways at every cell, the seed's timings; "
                        "fast: look only where needed (default)")
    p.add_argument("--max-sim-time", type=flags.positive_seconds, default=3600.0, metavar="S",
                   help="give up after this much simulated (robot) time (default 3600)")
    p.add_argument("--start-heading", choices=("N", "E", "S", "W"), default=None,
                   help="default: the map's, else N")
    p.add_argument("--wait-s", type=flags.positive_seconds, default=30.0, metavar="S",
                   help="how long to wait for the mapping and robot roles (default 30)")
    p.add_argument("--wait-for", type=flags.names, default=("mapping", "robot"), metavar="ROLES",
                   help="liveliness tokens to wait for before starting (default "
                        "mapping,robot; add viewer/ready to have the video start with the run)")
    p.add_argument("--stay", action="store_true",
                   help="after reaching a goal, wait for the next one (nav/goal) until stopped")
    flags.robot_name(p)
    p.set_defaults(func=navigation)


def navigation(args: argparse.Namespace) -> int:
    from common.bus import SessionOptions, open_bus
    from common.cells import Heading
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from services.navigation.navigation_role import NavigationRole
    from services.navigation.navigator import NavParams, Strategy

    arena = load_map(args.map)
    spec = arena.for_robot(args.name) if args.name else arena
    # A robot of a fleet follows the coordinator; it waits for it as for the other roles.
    fleet = args.name is not None and len(arena.fleet) > 1
    wait_for = args.wait_for + (("fleet",) if fleet and "fleet" not in args.wait_for else ())
    params = NavParams(strategy=Strategy(args.strategy), max_sim_time_s=args.max_sim_time,
                       cell_size_m=spec.cell_size_m, seed=spec.seed)
    return run_role(lambda: NavigationRole(open_bus(SessionOptions.from_args(args)),
                                           Keys(robot=args.name or ""), spec, params,
                                           Heading(args.start_heading) if args.start_heading
                                           else spec.start_heading, args.wait_s,
                                           wait_for, fleet=fleet, stay=args.stay), "navigation")
