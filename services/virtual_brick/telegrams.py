"""The NXT's telegrams as nxt-python's socket backend (and an nxt-server) sends them.

Bare telegrams, no length prefix: ``[type][opcode][fields]``; replies are
``[0x02][opcode][status][payload]``; a type with bit 0x80 set wants no reply.
A ``0x98`` byte asks for the connection type, ``0x99`` closes. As no length
is sent, requests are split by their opcode's known size (LS_WRITE and
MESSAGE_WRITE carry their own; a file's WRITE is what the client sent before
it waits for the reply). Byte layouts: ``shared/NXT-FACTS.md``.
"""

from __future__ import annotations

import enum

# Request sizes after [type][opcode]; LS_WRITE (0x0F) is 3 + its tx length, MESSAGE_WRITE
# (0x09) 2 + its message's; a file's WRITE (0x83) carries no length (below).
REQUEST_SIZES = {0x00: 20, 0x01: 0, 0x03: 4, 0x04: 10, 0x05: 3, 0x06: 1, 0x07: 1, 0x08: 1,
                 0x0A: 2, 0x0B: 0, 0x0C: 0, 0x0D: 0, 0x0E: 1, 0x10: 1, 0x11: 0, 0x13: 3,
                 0x80: 20, 0x81: 24, 0x82: 3, 0x84: 1, 0x85: 20, 0x88: 0, 0x9B: 0}
LS_WRITE = 0x0F
MESSAGE_WRITE = 0x09
FILE_WRITE = 0x83
HANDSHAKE, CLOSE = 0x98, 0x99
NO_REPLY = 0x80
STATUS_OK, STATUS_UNKNOWN, STATUS_RANGE = 0x00, 0xBE, 0xC0


class Frame(enum.Enum):
    HANDSHAKE = "handshake"    # answer with the connection type
    CLOSE = "close"
    TELEGRAM = "telegram"      # a whole request telegram
    UNKNOWN = "unknown"        # an opcode of unknown size: the rest of the stream is lost
    INCOMPLETE = "incomplete"  # wait for more bytes


def next_frame(buf: bytes) -> tuple[Frame, bytes, bytes]:
    """The first frame of ``buf``: its kind, its bytes, and what follows it."""
    if buf[0] == HANDSHAKE:
        return Frame.HANDSHAKE, buf[:1], buf[1:]
    if buf[0] == CLOSE:
        return Frame.CLOSE, buf[:1], buf[1:]
    if len(buf) < 2:
        return Frame.INCOMPLETE, b"", buf
    opcode = buf[1]
    if opcode in (LS_WRITE, MESSAGE_WRITE):
        if len(buf) < 4:
            return Frame.INCOMPLETE, b"", buf
        size = (3 if opcode == LS_WRITE else 2) + buf[3]
    elif opcode == FILE_WRITE and wants_reply(buf):
        # Its data runs to the telegram's end, which only the stream's pause shows: a client
        # waits for this reply before it sends again (nxt-python does), so it is all there is.
        size = len(buf) - 2
    elif opcode in REQUEST_SIZES:
        size = REQUEST_SIZES[opcode]
    else:
        return Frame.UNKNOWN, buf, b""
    if len(buf) < 2 + size:
        return Frame.INCOMPLETE, b"", buf
    return Frame.TELEGRAM, buf[:2 + size], buf[2 + size:]


def wants_reply(telegram: bytes) -> bool:
    return not telegram[0] & NO_REPLY
