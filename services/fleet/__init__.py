"""The fleet's coordination (``gridnav fleet``): one plan for every robot of an arena,
executed by cell hand-overs."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("fleet", parents=[parents.session],
                       help="run the fleet's coordinator: plans, and hands cells over in plan order")
    p.add_argument("--map", required=True, metavar="FLEET.yaml")
    p.add_argument("--wait-s", type=flags.positive_seconds, default=30.0, metavar="S",
                   help="how long to wait for the mapping role (default 30)")
    p.set_defaults(func=fleet)


def fleet(args: argparse.Namespace) -> int:
    from common.bus import SessionOptions, open_bus
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from services.fleet.coordinator import FleetCoordinator

    spec = load_map(args.map)
    return run_role(lambda: FleetCoordinator(open_bus(SessionOptions.from_args(args)),
                                             Keys(), spec, args.wait_s), "fleet")
