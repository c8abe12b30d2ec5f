"""The viewer role: the live map as the seed drew it, as images, a video and a page (``gridnav viewer``)."""

from __future__ import annotations

import argparse

from common import flags
from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("viewer", parents=[parents.session],
                       help="run the viewer role: the live map as images, video, a page")
    p.add_argument("--out", metavar="DIR", help="write map.png, run.mp4 (and snapshots) here")
    p.add_argument("--serve", type=int, metavar="PORT", help="serve a live page on this port")
    p.add_argument("--serve-host", default="127.0.0.1",
                   help="address for the live page (default 127.0.0.1)")
    p.add_argument("--snapshots", action="store_true", help="a PNG whenever the map changes")
    p.add_argument("--video-rate", type=flags.positive, default=2.0, metavar="HZ",
                   help="video frames per simulated second (default 2)")
    p.add_argument("--video-fps", type=int, default=20, help="video playback rate (default 20)")
    p.add_argument("--cell-size-m", type=flags.positive, default=0.30)
    p.add_argument("--control", action="store_true",
                   help="the live page's controls: goals, cones in a simulated arena, teleop, "
                        "stop (the secured mode's ACL still decides what this identity may do)")
    p.add_argument("--robots", type=flags.names, default=(), metavar="NAMES",
                   help="a fleet: its robots' names (their keys are under them), comma separated")
    p.set_defaults(func=viewer)


def viewer(args: argparse.Namespace) -> int:
    from pathlib import Path

    from common.bus import SessionOptions, open_bus
    from common.errors import ConfigError
    from common.keys import Keys
    from common.lifecycle import run_role
    from services.viewer.viewer_role import ViewerRole

    if args.video_fps <= 0:
        raise ConfigError("--video-fps must be positive")
    out = Path(args.out) if args.out else None
    return run_role(lambda: ViewerRole(open_bus(SessionOptions.from_args(args)), Keys(),
                                       out, args.serve, args.serve_host, args.video_rate,
                                       args.video_fps, args.snapshots,
                                       cell_size_m=args.cell_size_m, robots=args.robots,
                                       control=args.control),
                       "viewer")
