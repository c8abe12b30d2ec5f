"""The virtual brick (``gridnav virtual-brick``): the simulated world served as an NXT brick.

It speaks nxt-python's socket (nxt-server) protocol, so the robot role's
real-NXT backend, or plain nxt-python, drives it as it would a brick.
"""

from __future__ import annotations

import argparse

from common.flags import Parents

LINK_NAMES = ("ideal", "usb", "bluetooth")  # services.virtual_brick.links.LINKS


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("virtual-brick", parents=[parents.session],
                       help="serve the simulator as an NXT brick (nxt-server); with --connect "
                            "it publishes the world's truth (sim/truth, sim/clock) too")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=2727, help="TCP port (default 2727, nxt-server's)")
    p.add_argument("--config", metavar="ROBOT.yaml", help="robot config: ports, gears, signs")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--start-heading", choices=("N", "E", "S", "W"), default=None,
                   help="default: the map's, else N")
    p.add_argument("--no-noise", action="store_true")
    p.add_argument("--link", choices=LINK_NAMES, default="usb",
                   help="the link to emulate between the client and the brick: its round trip, "
                        "its cost per telegram, its jitter (default usb: 10-20 ms a round trip; "
                        "bluetooth: 100-140 ms, with an occasional late reply; ideal: none)")
    p.set_defaults(func=virtual_brick)


def virtual_brick(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from common.bus import SessionOptions, open_bus
    from common.cells import Heading
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from common.robot_config import load_robot_config
    from common.simworld import SimParams, Simulator
    from services.virtual_brick.brick_server import VirtualBrick
    from services.virtual_brick.brick_world import BrickWorld
    from services.virtual_brick.links import LINKS

    spec = load_map(args.map)
    config = load_robot_config(args.config)
    params = replace(SimParams().quiet() if args.no_noise else SimParams(), **config.geometry())

    def build() -> VirtualBrick:
        sim = Simulator(spec, params, seed=args.seed,
                        start_heading_rad=(Heading(args.start_heading) if args.start_heading
                                           else spec.start_heading).yaw_rad)
        bus = open_bus(SessionOptions.from_args(args)) if args.connect else None
        return VirtualBrick(BrickWorld(sim, config), host=args.host, port=args.port,
                            link=LINKS[args.link], seed=sim.seed, bus=bus, keys=Keys(args.ns))

    return run_role(build, "virtual-brick")
