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
    p.add_argument("--arena", action="store_true",
                   help="one brick per robot of the fleet file, all in one simulated arena "
                        "(each sonar sees the other robots); robot k listens on the k-th of "
                        "--ports")
    p.add_argument("--ports", metavar="P1,P2,...",
                   help="with --arena: a TCP port per robot, in the file's order")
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
    from services.virtual_brick.brick_server import BrickArena, VirtualBrick
    from services.virtual_brick.brick_world import BrickWorld
    from services.virtual_brick.links import LINKS

    spec = load_map(args.map)
    config = load_robot_config(args.config)
    params = replace(SimParams().quiet() if args.no_noise else SimParams(), **config.geometry())
    if args.arena:
        ports = _ports(args.ports, len(spec.fleet))

        def arena() -> BrickArena:
            from common.simworld.arena import Arena

            bodies = Arena(spec, params, seed=args.seed).bodies
            bus = open_bus(SessionOptions.from_args(args)) if args.connect else None
            return BrickArena([VirtualBrick(BrickWorld(body, config, name=f"gridnav-{name}"),
                                            host=args.host, port=port, link=LINKS[args.link],
                                            seed=body.seed, bus=bus, keys=Keys(robot=name))
                               for (name, body), port in zip(bodies.items(), ports)], bus)

        return run_role(arena, "virtual-brick")

    def build() -> VirtualBrick:
        sim = Simulator(spec, params, seed=args.seed,
                        start_heading_rad=(Heading(args.start_heading) if args.start_heading
                                           else spec.start_heading).yaw_rad)
        bus = open_bus(SessionOptions.from_args(args)) if args.connect else None
        return VirtualBrick(BrickWorld(sim, config), host=args.host, port=args.port,
                            link=LINKS[args.link], seed=sim.seed, bus=bus, keys=Keys())

    return run_role(build, "virtual-brick")


def _ports(given: str | None, robots: int) -> list[int]:
    from common.errors import ConfigError

    try:
        ports = [int(p) for p in (given or "").split(",") if p.strip()]
    except ValueError:
        raise ConfigError(f"--ports {given}: expected port numbers, comma-separated") from None
    if len(ports) != robots or len(set(ports)) != robots or not all(0 < p < 65536 for p in ports):
        raise ConfigError(f"--arena needs --ports with {robots} distinct ports, one per robot "
                          "of the file")
    return ports
