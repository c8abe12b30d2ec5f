"""The secured mode's set-up (``gridnav secure init``): credentials, an ACL, a config per role."""

from __future__ import annotations

import argparse

from common.flags import Parents


def add_commands(sub: argparse._SubParsersAction, parents: Parents) -> None:
    p = sub.add_parser("secure", parents=[parents.verbose],
                       help="make credentials and configs for a secured network")
    p.add_argument("action", choices=("init",))
    p.add_argument("dir", metavar="DIR", help="a new directory for the credentials and configs")
    p.add_argument("--auth", choices=("usrpwd", "tls"), default="usrpwd",
                   help="how sessions prove who they are: user and password (default), or "
                        "TLS client certificates from a CA made for DIR (needs openssl)")
    p.add_argument("--listen", default=None, help="the router's endpoint (default "
                   "tcp/127.0.0.1:7447, or tls/127.0.0.1:7447 with --auth tls)")
    p.add_argument("--connect", default=None, help="what the clients connect to "
                   "(default: the --listen endpoint)")
    p.add_argument("--host", action="append", default=[], metavar="NAME",
                   help="with --auth tls: another name or address the router's certificate "
                        "is valid for (repeatable)")
    p.set_defaults(func=secure)


def secure(args: argparse.Namespace) -> int:
    from pathlib import Path

    from services.secure.credentials import default_endpoint, init

    out = Path(args.dir)
    listen = args.listen or default_endpoint(args.auth)
    users = init(out, listen, args.connect or listen, args.auth, tuple(args.host))
    what = "a CA (ca.pem, ca.key)" if args.auth == "tls" else "users.txt"
    carry = " carrying its certificate" if args.auth == "tls" else ""
    print(f"wrote {out}: router.json5, {what} and a client config per user{carry} "
          f"({', '.join(users)}); keep the directory private")
    print(f"router: gridnav router --zenoh-config {out / 'router.json5'}")
    print(f"a role: gridnav navigation ... --zenoh-config {out / 'navigation.json5'}")
    return 0
