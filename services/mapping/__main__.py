"""``python -m services.mapping`` is ``gridnav mapping``."""

import sys

from common.flags import command_line, dispatch
from services.mapping import add_commands

sys.exit(dispatch(command_line(add_commands), ["mapping", *sys.argv[1:]]))
