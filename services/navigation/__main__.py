"""``python -m services.navigation`` is ``gridnav navigation``."""

import sys

from common.flags import command_line, dispatch
from services.navigation import add_commands

sys.exit(dispatch(command_line(add_commands), ["navigation", *sys.argv[1:]]))
