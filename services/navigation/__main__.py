"""``python -m services.navigation`` is ``gridnav navigation``."""

import sys

from services.cli import main

sys.exit(main(["navigation", *sys.argv[1:]]))
