"""The router role (``gridnav router``): the Zenoh router every other role connects to."""

from __future__ import annotations

import argparse

from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("router", parents=[parents.session], help="run a Zenoh router")
    p.set_defaults(func=router)


def router(args: argparse.Namespace) -> int:
    from common.bus import SessionOptions
    from common.lifecycle import run_role
    from services.router.router_role import RouterRole

    return run_role(lambda: RouterRole(SessionOptions.from_args(args)), "router")
