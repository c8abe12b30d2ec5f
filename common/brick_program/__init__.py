"""The program the host runs on the brick to note the light's crossings there: its mailbox contract.

``edges.nbc`` (its source, NBC, the NXT's assembly language) compiles with
Debian's ``nbc`` to ``edges.rxe``, which the host downloads to the brick and
starts. It samples the light sensor as fast as the firmware runs it and, at
each crossing of the threshold, queues an :class:`Edge` in mailbox 10: the
brick's tick and the three motors' rotation counts as the crossing was seen,
so a slow link (Bluetooth: ~0.1 s a reading) need not place the crossing by
tachos read a batch later. Told to, it brakes two wheels on the next crossing
itself, or has them run on a given angle from there and brake at its end. The
host tells it where the sensor is and what to do with a :class:`Watch` in
mailbox 1; and it starts both wheels' tacho-limited moves in the same
millisecond, a :class:`Move` in mailbox 2 (two SET_OUTPUT_STATEs reach the
brick a telegram apart: over Bluetooth ~30 ms).

Mailboxes keep five messages each; a sixth drops the oldest, which the host
sees as a gap in ``seq``.
"""

from __future__ import annotations

import enum
import hashlib
import struct
from dataclasses import dataclass
from pathlib import Path

from common.simworld.firmware import (UPDATE_MODE, UPDATE_RESET_BLOCK_COUNT, UPDATE_SPEED,
                                      UPDATE_TACHO_LIMIT, Regulation)

SOURCE = Path(__file__).with_name("edges.nbc")
EXECUTABLE = Path(__file__).with_name("edges.rxe")
# Its name on the brick (at most 19 characters), by its contents: a brick that has it has
# this one, and a new version is downloaded beside the old.
NAME = f"gne-{hashlib.sha1(EXECUTABLE.read_bytes()).hexdigest()[:8]}.rxe"
COMMAND_INBOX = 1            # the host's MESSAGE_WRITE to the program: a Watch
MOVE_INBOX = 2               # and a Move
EDGE_MAILBOX = 10            # the program's messages, the host's MESSAGE_READ
_EDGE = struct.Struct("<IiiiBB")
HYSTERESIS = 20  # normalised: white from threshold + this, green from threshold - this


class StopOn(enum.IntEnum):
    """Where the program brakes the wheels, once."""

    NOTHING = 0
    GREEN = 1   # the next crossing from white to green
    WHITE = 2   # the next crossing onto white


@dataclass(frozen=True)
class Watch:
    """What the program is told: where the light sensor is, the threshold, what to stop on."""

    light_port: int          # 0-3 (S1-S4)
    threshold: int           # normalised (0..1023): white above it (HYSTERESIS either side)
    stop_on: StopOn = StopOn.NOTHING
    wheels: tuple[int, int] = (1, 2)  # the ports (0-2) it brakes
    # Not 0: at the stop's crossing the wheels are not braked but run this far on [motor
    # degrees], each its tacho limit set from where it is, as it runs, braked at its end.
    run_on_deg: int = 0

    MAX_RUN_ON = 0xFFFF      # two bytes in the message

    def message(self) -> bytes:
        """The MESSAGE_WRITE payload (nxt-python adds the ending null)."""
        if not 0 <= self.run_on_deg <= self.MAX_RUN_ON:
            raise ValueError(f"a watch runs on 0..{self.MAX_RUN_ON} degrees: {self.run_on_deg}")
        t = max(0, min(1023, self.threshold))
        return bytes((self.light_port, t & 0xFF, t >> 8, int(self.stop_on), *self.wheels,
                      *struct.pack("<H", self.run_on_deg)))


@dataclass(frozen=True)
class Move:
    """Both wheels' tacho-limited moves, started together: SET_OUTPUT_STATE's run (motor on,
    brake, regulated, RUNNING) for each, the block counts reset first for a SYNC pair."""

    ports: tuple[int, int]       # the wheels' ports (0-2)
    powers: tuple[int, int]      # -100..100, the way each turns
    limits: tuple[int, int]      # tacho limits [deg], 0..MAX_LIMIT (0: no limit)
    regulation: int              # 1 speed, 2 sync (nxt-python's RegulationMode)

    MAX_LIMIT = 0xFFFF           # two bytes each in the message

    def message(self) -> bytes:
        if not all(0 <= n <= self.MAX_LIMIT for n in self.limits):
            raise ValueError(f"a move's tacho limits are 0..{self.MAX_LIMIT}: {self.limits}")
        flags = UPDATE_MODE | UPDATE_SPEED | UPDATE_TACHO_LIMIT | \
            (UPDATE_RESET_BLOCK_COUNT if self.regulation == Regulation.SYNC else 0)
        powers = (max(-100, min(100, n)) & 0xFF for n in self.powers)
        return bytes((*self.ports, *powers, *struct.pack("<HH", *self.limits),
                      self.regulation, flags))


@dataclass(frozen=True)
class Edge:
    """One crossing, as the program saw it."""

    tick_ms: int                           # the brick's clock
    rotation_deg: tuple[int, int, int]     # motors A, B, C's rotation counts then
    white: bool                            # onto white (True) or back onto green
    seq: int                               # counts crossings, mod 256

    @classmethod
    def decode(cls, message: bytes) -> "Edge":
        """From a MESSAGE_READ's bytes (the program's flattened record and its null)."""
        if len(message) < _EDGE.size:
            raise ValueError(f"an edge message is {_EDGE.size} bytes, got {len(message)}")
        tick, a, b, c, white, seq = _EDGE.unpack_from(message)
        return cls(tick, (a, b, c), bool(white), seq)
