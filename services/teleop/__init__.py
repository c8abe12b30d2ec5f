"""``gridnav teleop``: drive the robot from a terminal (arrow keys or WASD)."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("teleop", parents=[parents.session],
                       help="drive the robot from the terminal: arrows or WASD, space stops, "
                            "q quits (overrides the mission while it drives)")
    p.add_argument("--linear", type=flags.positive, default=0.15, metavar="M/S",
                   help="forward speed of a key press (default 0.15 m/s)")
    p.add_argument("--angular", type=flags.positive, default=1.5, metavar="RAD/S",
                   help="turn rate of a key press (default 1.5 rad/s)")
    flags.robot_name(p)
    p.set_defaults(func=teleop)


def teleop(args: argparse.Namespace) -> int:
    import sys

    from common.bus import SessionOptions, open_bus
    from common.errors import ConfigError
    from common.keys import Keys
    from common.lifecycle import run_role
    from common.messages import MAX_ANGULAR_RADPS, MAX_LINEAR_MPS
    from services.teleop.keyboard import Teleop

    if args.linear > MAX_LINEAR_MPS or args.angular > MAX_ANGULAR_RADPS:
        raise ConfigError(f"--linear/--angular: at most {MAX_LINEAR_MPS} m/s and "
                          f"{MAX_ANGULAR_RADPS} rad/s (the teleop limits)")
    if not sys.stdin.isatty():
        raise ConfigError("gridnav teleop reads keys from a terminal: run it in one")
    return run_role(lambda: Teleop(open_bus(SessionOptions.from_args(args)),
                                   Keys(robot=args.name or ""), args.linear,
                                   args.angular), "teleop")
