"""``gridnav calibrate``'s procedure on the sim backend (simulated time): thresholds from the arena."""

from __future__ import annotations

import dataclasses

import pytest

from common.mapfile import parse_map
from common.robot_config import RobotConfig
from common.simworld import SimParams
from services.robot.calibrate import calibrate
from services.robot.sim_backend import SimBackend

# A cone in the cell ahead of the start (north).
ARENA = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [0, 0]\nobstacles: [[2, 3]]\n")


@pytest.mark.parametrize("green,white,counts", [(35.0, 60.0, True), (42.0, 62.0, False),
                                                (30.0, 47.0, False)])
def test_calibration_says_whether_the_firmware_can_count_the_lines(
        green: float, white: float, counts: bool) -> None:
    """The firmware's own threshold is 45 %: its count of the light's changes shows the lines
    only where the green and the white lie either side of it, by 4 points at least."""
    params = dataclasses.replace(SimParams().quiet(), light_green=green, light_white=white)
    result = calibrate(SimBackend(ARENA, params, seed=1), RobotConfig())
    assert result.green == pytest.approx(green, abs=1)
    assert result.white == pytest.approx(white, abs=1)
    assert result.line_level == round((result.green + result.white) / 2)
    assert result.line_count is counts
