"""``nav/cmd``: the requests the robot role serves and the replies it sends.

A request is a msgpack map: ``{"op": "rotate", "heading": "N"}``,
``{"op": "advance"}``, ``{"op": "center"}``, ``{"op": "scan", "directions":
["S", "E", "N", "W"]}`` (directions optional; also ``settle_s`` and
``window_s`` to override the scan timings), or ``{"op": "stop"}``.
``{"op": "advance", "guard": true}`` watches ahead with the sonar while it
drives and stops, back in its cell, with ``blocked`` if a cone appears. An ``id``
of any plain type is echoed back. The reply, sent when the command has
finished, is a msgpack map with ``ok``, ``cell`` [x, y], ``heading``,
``error`` (None or one of ERRORS), ``detail``, ``t_s`` (simulated or wall
time), ``id``, and for a scan ``blocked`` and ``range_cm`` per direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import msgpack

from common.errors import MessageError
from common.grid import SEED_SCAN_ORDER, Heading
from common.messages import unpack

if TYPE_CHECKING:
    from services.robot.primitives import Motion, Outcome, Step

OPS = ("rotate", "advance", "center", "scan", "stop")
# The robot's reason when it cancels a command because the navigation role's
# liveliness token went: the navigation role asks again once it is back.
NAVIGATION_GONE = "the navigation role is gone"
ERRORS = ("bad_request", "busy", "blocked", "fault", "stopped", "no_line", "timeout")


@dataclass(frozen=True)
class NavCommand:
    op: str
    heading: Heading | None = None
    directions: tuple[Heading, ...] = SEED_SCAN_ORDER
    settle_s: float | None = None
    window_s: float | None = None
    guard: bool = False
    id: Any = None


def _heading(value: Any, where: str) -> Heading:
    if not isinstance(value, str) or value.upper() not in Heading.__members__:
        raise MessageError(f"{where}: expected one of N, E, S, W, got {value!r}")
    return Heading[value.upper()]


def _seconds(body: dict, key: str) -> float | None:
    value = body.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not 0.0 <= value <= 30.0:
        raise MessageError(f"{key}: expected seconds between 0 and 30, got {value!r}")
    return float(value)


def parse_command(payload: bytes | None) -> NavCommand:
    """A request from its bytes; MessageError with a short reason if it is not one."""
    if not payload:
        raise MessageError("empty request: expected a msgpack map with 'op'")
    body = unpack(payload)
    if not isinstance(body, dict):
        raise MessageError("expected a msgpack map with 'op'")
    op = body.get("op")
    if op not in OPS:
        raise MessageError(f"op: expected one of {', '.join(OPS)}, got {op!r}")
    ident = body.get("id")
    if not (ident is None or isinstance(ident, (int, str)) and not isinstance(ident, bool)):
        raise MessageError("id: expected an integer or a string")
    if op == "rotate":
        return NavCommand(op, heading=_heading(body.get("heading"), "heading"), id=ident)
    if op == "scan":
        raw = body.get("directions")
        if raw is None:
            dirs = SEED_SCAN_ORDER
        elif isinstance(raw, list) and 0 < len(raw) <= 8:
            dirs = tuple(_heading(d, "directions") for d in raw)
        else:
            raise MessageError("directions: expected a list of 1 to 8 of N, E, S, W")
        return NavCommand(op, directions=dirs, settle_s=_seconds(body, "settle_s"),
                          window_s=_seconds(body, "window_s"), id=ident)
    if op == "advance":
        guard = body.get("guard", False)
        if not isinstance(guard, bool):
            raise MessageError("guard: expected true or false")
        return NavCommand(op, guard=guard, id=ident)
    return NavCommand(op, id=ident)


def start(motion: "Motion", cmd: NavCommand) -> "Step":
    """The primitive that carries out ``cmd`` (any op but stop)."""
    if cmd.op == "rotate":
        return motion.rotate(cmd.heading or motion.heading)
    if cmd.op == "advance":
        return motion.advance(guard=cmd.guard)
    if cmd.op == "center":
        return motion.center()
    if cmd.op == "scan":
        return motion.scan(cmd.directions, cmd.settle_s, cmd.window_s)
    raise ValueError(f"no primitive for {cmd.op!r}")


def make_reply(outcome: "Outcome", motion: "Motion", cmd: NavCommand | None,
               t_s: float) -> dict[str, Any]:
    """The reply map for a finished (or refused) command."""
    body: dict[str, Any] = {"ok": outcome.ok, "cell": list(motion.cell),
                            "heading": motion.heading.value, "error": outcome.error,
                            "detail": outcome.detail, "t_s": round(t_s, 4),
                            "id": cmd.id if cmd is not None else None,
                            "op": cmd.op if cmd is not None else None}
    if outcome.blocked is not None:
        body["blocked"] = outcome.blocked
        body["range_cm"] = outcome.range_cm
    return body


def encode_reply(reply: dict[str, Any]) -> bytes:
    return msgpack.packb(reply, use_bin_type=True)


def decode_reply(payload: bytes) -> dict[str, Any]:
    """A reply from its bytes (for clients); MessageError if it is not one."""
    body = unpack(payload)
    if not isinstance(body, dict) or not isinstance(body.get("ok"), bool):
        raise MessageError("not a nav/cmd reply")
    return body
