"""``gridnav secure init DIR``: credentials and configs for a secured network.

Zenoh's user/password authentication plus an access-control policy on the
router: every session must log in; only the ``navigation`` user may put or
query ``nav/cmd``; only ``teleop`` users may put ``nxt/cmd_vel``. The
templates are in ``config/secure/``; this writes, into DIR (mode 0700):

- ``users.txt``: the router's dictionary, ``user:password`` per line (0600);
- ``router.json5``: the router's config;
- ``<user>.json5``: one client config per user (0600), for ``--zenoh-config``.

Passwords come from ``secrets``; nothing secret is written anywhere else.
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from common.errors import ConfigError

USERS = ("navigation", "robot", "mapping", "viewer", "teleop", "monitor")
TEMPLATES = Path(__file__).resolve().parent.parent / "config" / "secure"


def init(out: Path, listen: str, connect: str) -> dict[str, str]:
    """Write the files above; return the users' passwords (for the caller to show or use)."""
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out}: exists and is not empty; pick a new directory")
    out.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(out, 0o700)
    passwords = {user: secrets.token_urlsafe(18) for user in USERS}
    _write(out / "users.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()))
    router = (TEMPLATES / "router.json5.template").read_text()
    router = router.replace("@LISTEN@", listen).replace("@DICTIONARY@", str(out / "users.txt"))
    _write(out / "router.json5", router)
    client = (TEMPLATES / "client.json5.template").read_text()
    for user, password in passwords.items():
        _write(out / f"{user}.json5", client.replace("@CONNECT@", connect)
               .replace("@USER@", user).replace("@PASSWORD@", password))
    return passwords


def _write(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
