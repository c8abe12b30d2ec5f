"""Keys to ``nxt/cmd_vel``, as teleop_twist_keyboard does for ROS.

A terminal sends no key-up: holding a key repeats it (after a first delay of
about half a second), so the twist of the last key is sent again at
``RATE_HZ`` for ``HOLD_S`` after it; then nothing, and the robot's 0.5 s
cmd_vel timeout stops it. Space sends a stop at once; q stops and quits.
The robot follows teleop over the mission (it stops the running command; the
mission resumes, re-localised, once teleop ends).
"""

from __future__ import annotations

import logging
import os
import select
import sys
import termios
import threading
import time
import tty

from common.bus import Bus
from common.keys import Keys
from common.messages import CmdVel

logger = logging.getLogger(__name__)

RATE_HZ = 10.0
HOLD_S = 0.6  # longer than a terminal's first auto-repeat delay
# key -> (forward, turn) in units of --linear and --angular
KEYS = {"\x1b[A": (1, 0), "w": (1, 0), "\x1b[B": (-1, 0), "s": (-1, 0),
        "\x1b[D": (0, 1), "a": (0, 1), "\x1b[C": (0, -1), "d": (0, -1), " ": (0, 0)}
HELP = "gridnav teleop: arrows or WASD drive, space stops, q quits"


class Teleop:
    """Reads keys from the terminal on stdin and publishes CmdVel for robot ``keys``."""

    def __init__(self, bus: Bus, keys: Keys, linear: float, angular: float) -> None:
        self.bus, self.keys = bus, keys
        self.linear, self.angular = linear, angular
        self.twist = (0.0, 0.0)
        self.last_key = -float("inf")
        self.sent = 0

    def _send(self, v: float, w: float) -> None:
        self.bus.put(self.keys.cmd_vel, CmdVel(linear_mps=v, angular_radps=w).encode())
        self.sent += 1

    def on_key(self, key: str) -> bool:
        """Handle one key; False to quit."""
        if key in ("q", "Q", "\x03"):
            self._send(0.0, 0.0)
            return False
        if key.lower() in KEYS or key in KEYS:
            f, t = KEYS.get(key, KEYS.get(key.lower(), (0, 0)))
            self.twist = (f * self.linear, t * self.angular)
            self.last_key = time.monotonic()
            self._send(*self.twist)
            self._show()
        return True

    def _show(self) -> None:
        v, w = self.twist
        sys.stdout.write(f"\r{'stop' if v == w == 0 else 'drive'}: {v:+.2f} m/s {w:+.2f} rad/s   ")
        sys.stdout.flush()

    def run(self, stop: threading.Event) -> int:
        fd = sys.stdin.fileno()
        saved = termios.tcgetattr(fd)
        print(HELP + "\r")
        try:
            tty.setcbreak(fd)
            next_send = time.monotonic()
            while not stop.is_set():
                ready, _, _ = select.select([fd], [], [], 1.0 / RATE_HZ)
                if ready:
                    key = os.read(fd, 8).decode(errors="ignore")
                    for k in _split(key):
                        if not self.on_key(k):
                            return 0
                now = time.monotonic()
                if self.twist != (0.0, 0.0) and now - self.last_key < HOLD_S and now >= next_send:
                    self._send(*self.twist)
                    next_send = now + 1.0 / RATE_HZ
        finally:
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)
            print("\r")
        return 0

    def close(self) -> None:
        self.bus.close()


def _split(data: str) -> list[str]:
    """Keys in what one read returned: arrow keys are three-byte escapes."""
    out, i = [], 0
    while i < len(data):
        if data[i] == "\x1b" and data[i + 1:i + 2] == "[" and i + 2 < len(data):
            out.append(data[i:i + 3])
            i += 3
        else:
            out.append(data[i])
            i += 1
    return out
