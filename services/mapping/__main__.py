"""``python -m services.mapping`` is ``gridnav mapping``."""

import sys

from services.cli import main

sys.exit(main(["mapping", *sys.argv[1:]]))
