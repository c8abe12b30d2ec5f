"""Recording (``gridnav record``) and replaying (``gridnav replay``) a run, in MCAP files."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("record", parents=[parents.session],
                       help="record everything the roles publish into an MCAP file")
    p.add_argument("--out", required=True, metavar="RUN.mcap")
    p.add_argument("--format", choices=("ros2", "gridnav"), default="ros2",
                   help="ros2 (default): a ROS 2-profile MCAP, ROS 2 topics in CDR that Foxglove "
                        "and ros2 bag open, with gridnav's messages kept for gridnav replay; "
                        "gridnav: gridnav's msgpack messages only")
    p.set_defaults(func=record)

    p = sub.add_parser("replay", parents=[parents.session],
                       help="publish a recorded MCAP file again")
    p.add_argument("file", metavar="RUN.mcap")
    p.add_argument("--speed", type=flags.speed, default=1.0, metavar="X",
                   help="replay pace: 1 as recorded (default), 0 as fast as possible")
    p.add_argument("--wait-for", type=flags.names, default=(), metavar="ROLES",
                   help="roles to wait for before replaying, e.g. viewer")
    p.set_defaults(func=replay)


def record(args: argparse.Namespace) -> int:
    from pathlib import Path

    from common.bus import SessionOptions, open_bus
    from common.keys import Keys
    from common.lifecycle import run_role
    from services.recording.record import Recorder

    return run_role(lambda: Recorder(open_bus(SessionOptions.from_args(args)), Keys(),
                                     Path(args.out), args.format), "record")


def replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from common.bus import SessionOptions, open_bus
    from common.keys import Keys
    from common.lifecycle import run_role
    from services.recording.replay import Replayer

    return run_role(lambda: Replayer(open_bus(SessionOptions.from_args(args)), Keys(),
                                     Path(args.file), args.speed, args.wait_for), "replay")
