"""The small interface every robot backend implements: the simulator, and a real NXT.

Everything the motion primitives need and nothing more: two wheel motors
(power -100..100, tacho in degrees), the sonar mount's motor (the same), the
light sensor (reflected light, %), the ultrasonic sensor (cm, 255 = no echo),
and time, which the backend owns: ``tick(dt_s)`` lets ``dt_s`` pass (the
simulator steps its physics, a real brick sleeps on the wall clock; it
raises ``BrickLost`` while a real brick is gone). A backend opens and closes
itself: :meth:`Hardware.open` when the robot role starts to run, and
:meth:`Hardware.close` when it closes.

Sensor readings are fresh: a primitive asks for a reading taken at a time
``t`` or later and gets it, or None while the backend takes one (a brick
over Bluetooth needs a round trip of ~0.1 s for the light sensor and three
for the sonar). Each reading says when it was asked for and when, as best
the backend knows, it was taken, so a primitive can tell where the robot was
then. The simulator answers at once, with a reading of the world now.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Protocol

from common.brick_program import StopOn


@dataclass(frozen=True)
class Reading:
    """One sensor reading: light [%] or range [cm, 255 = no echo]."""

    value: int
    asked_s: float   # when it was asked of the sensor (a brick: when the request went out)
    t_s: float       # when it was taken, as best known (a brick: mid-way through the request)
    # The light: how often the brick's firmware saw it change between dark and bright (its own
    # threshold, sampled every millisecond) up to this reading, modulo 2**16; None where no
    # firmware counts. Two readings' counts differ where a line passed between them unseen.
    edges: int | None = None


@dataclass(frozen=True)
class LineEdge:
    """One crossing of the light's threshold, as a program on the brick noted it
    (``common.brick_program``): the wheels' tachos then, exact, not a reading's placed
    between two reads of them."""

    white: bool      # onto a line (True) or off it
    left_deg: float  # the wheel tachos at the crossing [deg], as wheel_tachos_deg counts them
    right_deg: float
    t_s: float       # when, by the tachos read around it (the backend's time); where no
    #                  two reads bracket it, the time of the reads nearest it in counts


class Hardware(Protocol):
    link: str
    """``up`` for the simulator; ``connecting``, ``connected`` or ``lost`` for a brick."""

    def open(self, stop: threading.Event) -> None:
        """Get ready to drive: a brick connects (``GridnavError`` if it does not answer in time)."""

    def close(self) -> None:
        """Every motor off and the connection released."""

    def now(self) -> float:
        """The backend's time [s]: simulated, or wall since start."""

    def tick(self, dt_s: float) -> None:
        """Let ``dt_s`` of the backend's time pass."""

    def set_wheel_power(self, left: int, right: int) -> None:
        """Wheel motor powers, -100..100; positive drives forward. Cancels a move_wheels."""

    def move_wheels(self, left_deg: float, right_deg: float, power: int) -> None:
        """Let the brick turn each wheel by its angle [deg] at ``power`` (speed-regulated), then brake.

        The firmware stops each motor at its angle by itself (a tacho limit),
        however slow the link; it overshoots by what the wheel still carries.
        A straight move (:func:`straight_move`) runs the two in step (SYNC).
        """

    def wheels_moving(self) -> bool:
        """A move_wheels is still under way, as last heard from the brick."""

    def move_mount(self, deg: float, power: int) -> None:
        """Let the brick turn the sonar mount by ``deg`` (mount degrees) at ``power``, then brake;
        a set_mount_power cancels it."""

    def mount_moving(self) -> bool:
        """A move_mount is still under way, as last heard from the brick."""

    def drive_synced(self, power: int, turn: int = 0) -> None:
        """Both wheels at ``power`` (negative: back), kept in step by the brick's firmware
        (SYNC regulation), until the next wheel command: straight without a fast steering
        loop, where the tachos come too late for one. ``turn`` (-100..100, positive to the
        left) is the firmware's turn ratio: one wheel at (1 - |turn| / 50) of the other."""

    def wheel_tachos_deg(self) -> tuple[int, int]:
        """Left and right wheel motor tachos [deg], forward positive."""

    def set_mount_power(self, power: int) -> None:
        """Sonar mount motor power, -100..100; positive turns counter-clockwise."""

    def mount_tacho_deg(self) -> int:
        """Sonar mount motor tacho [deg] (gear ratio applied: mount degrees)."""

    def light_since(self, t_s: float, placed: bool = False) -> Reading | None:
        """The newest light reading asked for at ``t_s`` or later; None until one is taken.
        ``placed``: each reading comes with tachos read with it (a sweep places each by them);
        otherwise, over a slow link, the tachos may be read with every other one.

        Reflected light [%]: about 35 over green, 60 over a white line; with ``edges``
        where the firmware counts the light's changes (a brick whose light sensor is in EDGE
        mode, and the simulator, which counts as such a brick does).
        """

    def edges_noted(self) -> bool:
        """The brick notes the light's crossings itself (its program runs): see line_edges_since."""

    def watch_lines(self, threshold_pct: float, stop_on: StopOn = StopOn.NOTHING,
                    run_on_deg: float = 0.0) -> None:
        """Where the brick's program puts white (above ``threshold_pct``), and where it brakes
        the wheels, once: the next crossing onto white or off it; or, with ``run_on_deg``,
        where it sets both wheels to run that far on from [motor degrees] and brake there.
        Each call arms it anew, and the program drops what it noted before that the link has
        not read yet."""

    def line_edges_since(self, t_s: float) -> list[LineEdge]:
        """The crossings noted at ``t_s`` or later whose time the tachos place by now, oldest
        first; a primitive that calls this is waiting for them (the link reads them)."""

    def line_edges_in(self, t_s: float) -> bool:
        """Every crossing the brick noted before ``t_s`` is in :meth:`line_edges_since`'s
        answers, placed (between two reads, or at the reads nearest): a read of them asked
        at ``t_s`` or later found none left. A primitive that calls this is waiting (the
        link reads them)."""

    def sonar_since(self, t_s: float) -> Reading | None:
        """The newest ultrasonic reading asked for at ``t_s`` or later; None until one is taken."""

    def tacho_time_s(self) -> float:
        """When the tachos that :meth:`wheel_tachos_deg` returns were read."""

    def tacho_interval_s(self) -> float:
        """How often the tachos are new, as measured (the simulator: every control period)."""

    def command_delay_s(self) -> float:
        """How long a wheel command takes to reach the motors, as measured (the simulator: 0):
        a move sent this long before the one under way ends follows it without a stop."""

    def last_readings(self) -> tuple[int | None, int | None]:
        """The latest light and sonar values for telemetry, without asking for new reads."""

    def stop_all(self) -> None:
        """Every motor off, at once."""

    def faults(self) -> tuple[str, ...]:
        """Faults detected since start (the simulator's collisions); () on hardware."""


def straight_move(left_deg: float, right_deg: float) -> bool:
    """A wheel move that drives straight: the brick keeps such wheels in step (SYNC), or each
    wheel's own start and stop would turn the robot off its way (~6 deg at full power)."""
    return abs(left_deg - right_deg) < 0.5 and abs(left_deg) >= 0.5
