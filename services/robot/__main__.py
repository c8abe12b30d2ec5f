"""``python -m services.robot`` is ``gridnav robot``."""

import sys

from common.flags import command_line, dispatch
from services.robot import add_commands

sys.exit(dispatch(command_line(add_commands), ["robot", *sys.argv[1:]]))
