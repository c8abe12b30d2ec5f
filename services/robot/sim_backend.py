"""The simulator as the robot role's hardware: the simulated world, opened and closed like a brick."""

from __future__ import annotations

import threading

from common.simworld import Simulator


class SimBackend(Simulator):
    """:class:`services.robot.hardware.Hardware` over the simulated world.

    The world already has motors, tachos, sensors and a clock; this adds what
    a brick has besides: it is always connected, and closing it stops it.
    """

    link = "up"

    def open(self, stop: threading.Event) -> None:
        """The simulator is always there."""

    def close(self) -> None:
        self.stop_all()
