"""``gridnav``: one command, assembled from the subcommands each package offers.

Each package under ``services/`` adds its own subcommands with its flags and
the function that runs them (``add_commands``); this module only puts the
packages together. Every error a user can cause ends in one line on stderr
and an exit code: 0 done, 2 bad map file or flags, 3 goal not reached, 1
anything else.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from common.flags import Parents, command_line, dispatch
from services import (fleet, mapping, mission, navigation, recording, robot, ros2, router,
                      secure, teleop, viewer, virtual_brick)


def _run_command(sub: argparse._SubParsersAction, parents: Parents) -> None:
    # gridnav run starts a robot role and a virtual brick: it passes their flags on.
    mission.add_commands(sub, parents, brick=robot.brick_flags(odometry=True),
                         links=virtual_brick.LINK_NAMES)


def build_parser() -> argparse.ArgumentParser:
    return command_line(mapping.add_commands, router.add_commands, robot.add_commands,
                        virtual_brick.add_commands, navigation.add_commands,
                        fleet.add_commands, viewer.add_commands, recording.add_commands, ros2.add_commands,
                        teleop.add_commands,
                        secure.add_commands, _run_command)


def main(argv: Sequence[str] | None = None) -> int:
    return dispatch(build_parser(), argv)


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())


if __name__ == "__main__":
    entry()
