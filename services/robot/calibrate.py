"""``gridnav calibrate``: measure the arena's green and white and a cone, for the thresholds.

Put the robot in the middle of a cell, facing a white line, with a cone in
the next cell ahead (on the seed's map: the start cell, facing north). The
robot then, by itself:

1. reads the light over green, at rest;
2. creeps forward until the light rises over the line, reads the white, and
   backs up to where it started (by its tachos);
3. reads the sonar, looking ahead at the cone.

The line threshold is half-way between green and white; the cone threshold
half a cell beyond the cone's reading, so a cone two cells away reads well
above it. The brick's firmware counts the light's changes across its own
fixed threshold (45 %): ``line_count`` says whether green and white lie
either side of it, by ``COUNT_MARGIN_PCT`` at least, so the count can be
trusted to show a line crossed between two readings.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from typing import Callable

from common.errors import GridnavError
from common.robot_config import LIGHT_COUNT_PCT, RobotConfig
from services.robot.hardware import Hardware, Reading

PERIOD_S = 0.05
CREEP_POWER = 22
SEARCH_M = 0.35
COUNT_MARGIN_PCT = 4.0  # the firmware's threshold this far inside green..white: its count holds


@dataclass(frozen=True)
class Calibration:
    green: float
    white: float
    cone_cm: int
    line_level: int
    cone_distance_cm: int
    line_count: bool  # the firmware's threshold lies between green and white: it counts lines


def _travelled_m(hw: Hardware, start: tuple[int, int], config: RobotConfig) -> float:
    left, right = hw.wheel_tachos_deg()
    return math.radians(0.5 * ((left - start[0]) + (right - start[1]))) * config.wheel_radius_m


Read = Callable[[float], "Reading | None"]


def _fresh(hw: Hardware, read: Read) -> int:
    """A reading asked for from now on: the time passes on the hardware until it comes."""
    since = hw.now()
    while (reading := read(since)) is None:
        hw.tick(PERIOD_S / 5)
    return reading.value


def _samples(hw: Hardware, read: Read, duration_s: float) -> list[int]:
    out: list[int] = []
    end = hw.now() + duration_s
    while not out or hw.now() < end:
        hw.tick(PERIOD_S)
        out.append(_fresh(hw, read))
    return out


def calibrate(hw: Hardware, config: RobotConfig, cell_size_m: float = 0.30) -> Calibration:
    """Run the procedure above on ``hw``; GridnavError if the arena is not as expected."""
    hw.stop_all()
    _samples(hw, hw.light_since, 0.3)  # the sensor's first readings after it is switched on
    green = statistics.median(_samples(hw, hw.light_since, 1.0))
    start = hw.wheel_tachos_deg()
    white_readings: list[int] = []
    try:
        hw.set_wheel_power(CREEP_POWER, CREEP_POWER)
        while _travelled_m(hw, start, config) < SEARCH_M:
            hw.tick(PERIOD_S / 2)
            level = _fresh(hw, hw.light_since)
            if level > green + 8:
                white_readings.append(level)
            elif white_readings:
                break  # past the line
    finally:
        hw.set_wheel_power(0, 0)
    if not white_readings:
        raise GridnavError(f"no white line within {SEARCH_M} m ahead (green reads {green:.0f} %): "
                           "put the robot in a cell, facing a line")
    white = max(white_readings)
    try:
        hw.set_wheel_power(-CREEP_POWER, -CREEP_POWER)
        while _travelled_m(hw, start, config) > 0.005:
            hw.tick(PERIOD_S / 2)
    finally:
        hw.set_wheel_power(0, 0)
    _samples(hw, hw.sonar_since, 0.5)
    echoes = [r for r in _samples(hw, hw.sonar_since, 1.0) if r < 255]
    if not echoes:
        raise GridnavError("the sonar hears no echo: put a cone in the next cell ahead")
    cone = int(statistics.median(echoes))
    if cone > 100 * cell_size_m * 1.5:
        raise GridnavError(f"the sonar reads {cone} cm: that is not a cone in the next cell")
    return Calibration(green=green, white=white, cone_cm=cone,
                       line_level=int(round((green + white) / 2)),
                       cone_distance_cm=int(round(cone + 100 * cell_size_m / 2)),
                       line_count=green + COUNT_MARGIN_PCT <= LIGHT_COUNT_PCT
                       <= white - COUNT_MARGIN_PCT)
