"""The mapping role: the mission's grid, its forget counters and its distance field (``gridnav mapping``).

Also ``gridnav check``: a map file validated and planned on, in one line.
"""

from __future__ import annotations

import argparse

from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("check", parents=[parents.verbose],
                       help="validate a map file and print a one-line summary")
    p.add_argument("map", metavar="MAP.yaml")
    p.set_defaults(func=check)

    p = sub.add_parser("mapping", parents=[parents.session], help="run the mapping role")
    p.add_argument("--map", required=True, metavar="MAP.yaml")
    p.add_argument("--planner", choices=("auto", "python", "jit"), default="auto",
                   help="planner kernels: plain Python, numba JIT, or by grid size (default)")
    p.add_argument("--state", metavar="FILE",
                   help="save the grid here on every change, and start from it if it exists")
    p.set_defaults(func=mapping)


def check(args: argparse.Namespace) -> int:
    from common.grid_model import GridModel
    from common.mapfile import load_map
    from common.wavefront import distance_fields

    spec = load_map(args.map)
    model = GridModel.from_spec(spec)
    if len(spec.fleet) > 1:
        fields = distance_fields(spec.blocked_mask(), [r.goal for r in spec.fleet])
        lengths = [int(f[r.start[1], r.start[0]]) for f, r in zip(fields, spec.fleet)]
        plan = "shortest paths: " + ", ".join(
            f"{r.name} {n} moves" if n < model.unreachable else f"{r.name} unreachable"
            for r, n in zip(spec.fleet, lengths))
    else:
        length = model.wavefront.distance(spec.start)
        plan = (f"shortest path {length} moves" if length < model.unreachable
                else "goal unreachable on the known map")
    if spec.unknown_map:
        plan = f"cones unknown to the robot, {spec.cone_count()} in the arena"
    print(f"{args.map}: ok: {spec.summary()}; {plan}")
    return 0


def mapping(args: argparse.Namespace) -> int:
    from pathlib import Path

    from common.bus import SessionOptions, open_bus
    from common.heap import trim_heap
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.mapfile import load_map
    from services.mapping.mapping_role import MappingRole

    spec = load_map(args.map)
    trim_heap()  # the YAML parse of a large map leaves freed heap behind
    state = Path(args.state) if args.state else None
    return run_role(lambda: MappingRole(open_bus(SessionOptions.from_args(args)), Keys(),
                                        spec, backend=args.planner, state_path=state), "mapping")
