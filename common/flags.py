"""The command line's shared pieces: a parser that fails in one line, shared flags, value types.

Each role package adds its own subcommand to ``gridnav`` (its flags and the
function that runs it, bound with ``set_defaults(func=...)``) and takes the
flags every role shares from the parent parsers here, the way zenoh-cli
binds its subcommands. ``services/cli.py`` only assembles them.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from common.bus import DEFAULT_ENDPOINT, MODES
from common.errors import ConfigError
from common.keys import check_namespace


class Parser(argparse.ArgumentParser):
    """argparse that exits 2 with one line, as every other bad input does."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: {message}\n")


def _namespace(text: str) -> str:
    try:
        return check_namespace(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--ns: ")) from None


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ns", default="", metavar="NAME", type=_namespace,
                   help="key namespace, so several robots or runs share one network")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def verbose_flags() -> argparse.ArgumentParser:
    """A parent parser with ``-v`` only (commands that talk to no Zenoh network)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    return p


def namespace_flags() -> argparse.ArgumentParser:
    """A parent parser with ``--ns`` and ``-v``."""
    p = argparse.ArgumentParser(add_help=False)
    _add_common(p)
    return p


def session_flags(default_mode: str = "client") -> argparse.ArgumentParser:
    """A parent parser with ``--ns``, ``-v`` and the Zenoh session's flags."""
    p = argparse.ArgumentParser(add_help=False)
    _add_common(p)
    g = p.add_argument_group("zenoh session")
    g.add_argument("--connect", "-e", action="append", metavar="ENDPOINT",
                   help=f"endpoint to connect to, e.g. tcp/HOST:7447 (default {DEFAULT_ENDPOINT}); "
                        "repeatable")
    g.add_argument("--listen", "-l", action="append", metavar="ENDPOINT",
                   help="endpoint to listen on, e.g. tcp/127.0.0.1:7448; repeatable")
    g.add_argument("--mode", "-m", choices=MODES, default=None,
                   help=f"zenoh session mode (default {default_mode})")
    g.add_argument("--connect-timeout-s", type=positive_seconds, default=10.0, metavar="S",
                   help="how long to keep trying to reach the router at start (default 10)")
    g.add_argument("--zenoh-config", metavar="FILE",
                   help="a zenoh json5 config file (TLS, auth, multicast on a real LAN); "
                        "the flags above override it")
    return p


def _number(check: Callable[[float], bool], what: str) -> Callable[[str], float]:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if value != value or not check(value):  # NaN fails every check
            raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
        return value

    return parse


# Simulated time per wall second: 0 runs as fast as possible.
speed = _number(lambda v: 0.0 <= v < float("inf"), "0 (as fast as possible) or more")
def robot_name(parser: argparse.ArgumentParser) -> None:
    """``--name``: which robot of a fleet file this role is (its keys go under the name)."""
    parser.add_argument("--name", metavar="ROBOT", default=None,
                        help="the robot of a fleet file this role serves; its keys go under "
                             "the name (ada/nxt/odom)")


positive_seconds = _number(lambda v: 0.0 < v < float("inf"), "a positive number of seconds")
positive = _number(lambda v: 0.0 < v < float("inf"), "positive")


def names(text: str) -> tuple[str, ...]:
    """A comma-separated list of names (``mapping,robot``); empty items dropped."""
    return tuple(item.strip() for item in text.split(",") if item.strip())


class Parents:
    """The parent parsers a package's subcommands build on; made once by ``services/cli.py``."""

    def __init__(self) -> None:
        self.session = session_flags()      # --ns, -v and the Zenoh session's flags
        self.namespace = namespace_flags()  # --ns and -v
        self.verbose = verbose_flags()      # -v


def command_line(*adders: Callable[[argparse._SubParsersAction, Parents], None],
                 prog: str = "gridnav") -> Parser:
    """A ``gridnav`` parser with the subcommands that ``adders`` (packages' ``add_commands``) add."""
    parser = Parser(prog=prog, description="Drive a LEGO NXT across a grid arena over Zenoh.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=Parser)
    parents = Parents()
    for add in adders:
        add(sub, parents)
    return parser


def dispatch(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the subcommand it names; project errors become one line and a code."""
    from common.errors import GridnavError
    from common.logs import setup_logging

    args = parser.parse_args(argv)
    setup_logging(args.command, getattr(args, "verbose", False))
    try:
        return int(args.func(args) or 0)
    except GridnavError as exc:
        print(f"gridnav {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
