"""The simulator as the robot role's hardware: the simulated world, opened and closed like a brick."""

from __future__ import annotations

import threading

from common.simworld import Simulator
from services.robot.hardware import Reading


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

    # The world is read the moment it is asked: every reading is fresh, and the
    # tachos are always of now.

    def light_since(self, t_s: float) -> Reading:
        return Reading(self.light_level(), self.t_s, self.t_s)

    def sonar_since(self, t_s: float) -> Reading:
        return Reading(self.sonar_cm(), self.t_s, self.t_s)

    def tacho_time_s(self) -> float:
        return self.t_s
