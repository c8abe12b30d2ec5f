"""The ROS 2 bridge (``gridnav ros2``): the run on rmw_zenoh topics, teleop and goals from ROS 2."""

from __future__ import annotations

import argparse
import dataclasses
import os

from common import flags
from common.flags import Parents


def _domain(text: str) -> int:
    value = int(text)
    if not 0 <= value <= 232:
        raise argparse.ArgumentTypeError("a ROS domain id is 0..232")
    return value


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("ros2", parents=[parents.session],
                       help="bridge the run to ROS 2 (rmw_zenoh): /map, /odom, /tf, ... out, "
                            "/cmd_vel and /goal_pose in")
    p.add_argument("--domain", type=_domain, default=int(os.environ.get("ROS_DOMAIN_ID", "0")),
                   metavar="N", help="ROS domain id (default $ROS_DOMAIN_ID or 0)")
    p.add_argument("--ros-namespace", default="", metavar="/NAME",
                   help="put every topic under this ROS namespace (a fleet's robots get one "
                        "each below it: /NAME/ada/odom)")
    p.add_argument("--ros-connect", action="append", metavar="ENDPOINT",
                   help="the ROS 2 side's router (rmw_zenohd, e.g. tcp/HOST:7447) when it is not "
                        "gridnav's: the bridge then joins both networks")
    p.add_argument("--robots", type=flags.names, default=(), metavar="NAMES",
                   help="a fleet: its robots' names, for their /cmd_vel and /goal_pose")
    p.set_defaults(func=ros2)


def ros2(args: argparse.Namespace) -> int:
    from common.bus import SessionOptions, open_bus
    from common.errors import ConfigError
    from common.keys import Keys
    from common.lifecycle import run_role
    from services.ros2 import rmw
    from services.ros2.bridge import Ros2Bridge

    try:
        rmw.check_ros_namespace(args.ros_namespace)
    except ValueError as exc:
        raise ConfigError(f"--ros-namespace: {exc}") from None
    opts = SessionOptions.from_args(args)
    # The ROS 2 side's keys are not under --ns: a session of its own, with the timestamps
    # /map's advanced publisher (transient local) needs, as rmw_zenoh's sessions have.
    ros_opts = dataclasses.replace(opts, namespace="", timestamping=True)
    if args.ros_connect:  # another network: only its endpoint, none of gridnav's credentials
        ros_opts = SessionOptions(connect=tuple(args.ros_connect), timestamping=True)
    return run_role(lambda: Ros2Bridge(open_bus(opts), Keys(), args.domain, args.ros_namespace,
                                       args.robots, ros=open_bus(ros_opts)), "ros2")
