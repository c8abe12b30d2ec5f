"""``nav/cmd`` from a test's side: requests from plain fields, replies read back."""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack

from common.cells import Heading
from common.messages import NavReply, NavRequest

V = TypeVar("V")


def nav_payload(**fields: Any) -> bytes:
    """A request's bytes from plain fields (``op="scan"``), as a client in any language sends it."""
    return msgpack.packb({"_s": NavRequest.SCHEMA, "_v": NavRequest.VERSION, **fields})


def letters(per_heading: dict[Heading, V] | None) -> dict[str, V] | None:
    """A scan reply's per-direction map with the headings as letters, in the reply's order."""
    return None if per_heading is None else {h.value: v for h, v in per_heading.items()}


def decode(payload: bytes) -> NavReply:
    return NavReply.decode(payload)
