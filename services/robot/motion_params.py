"""The motion primitives' tuning: powers, tolerances, and the seed's scan timings."""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.robot_config import RobotConfig


@dataclass(frozen=True)
class MotionParams:
    """Tuning of the primitives. The scan timings default to the seed's."""

    control_period_s: float = 0.02
    wheel_radius_m: float = 0.028
    axle_track_m: float = 0.12
    light_offset_m: float = 0.07          # light sensor ahead of the axle
    line_width_m: float = 0.02
    line_threshold: int = 48              # white above, green below [%]
    rotate_coarse_power: int = 70
    rotate_fine_power: int = 12
    rotate_coarse_tol_rad: float = 0.1    # the seed's 0.1
    rotate_final_tol_rad: float = math.radians(0.8)
    coast_s: float = 0.05                 # how long the robot coasts after power off
    drive_power: int = 80
    approach_power: int = 25              # near the expected line, for a precise fix
    approach_window_m: float = 0.05
    heading_gain: float = 150.0           # power per rad of heading error
    straight_tol_m: float = 0.003
    line_search_cells: float = 1.6        # no line within this: error no_line
    square_on_lines: bool = True
    square_after_straight: int = 3        # without learn_odometry: square after a turn, or this many cells
    square_drift_sd_rad: float = math.radians(0.7)  # square when the heading may have drifted this far
    square_sweep_rad: float = math.radians(60)  # at most; a pass ends past its edge
    square_power: int = 60           # at most: a sweep paces itself by the light
    square_max_fix_rad: float = math.radians(15)
    learn_odometry: bool = True           # learn track and wheel-radius errors from fixes
    mount_kp: float = 90.0                # mount power per rad of error
    mount_max_power: int = 70
    mount_tol_rad: float = math.radians(2.5)
    mount_timeout_s: float = 4.0
    scan_settle_s: float = 2.0            # the seed: wait 2 s for the mount to settle
    mount_spring_hz: float = 3.0          # the sonar head's coupling: how it rings (mount_ring.py)
    mount_damping: float = 0.12
    mount_arm_m: float = 0.1
    scan_window_s: float = 1.0            # the seed: then sample for 1 s
    scan_sample_s: float = 0.05
    scan_min_readings: int = 3            # however slow the link, at least this many per direction
    cone_distance_cm: int = 40
    guard_sample_s: float = 0.05          # guarded advance: sonar reading period
    guard_margin_cm: float = 6.0          # closer than the next cell's cone plus this: stop

    @classmethod
    def for_robot(cls, config: RobotConfig, **overrides: object) -> "MotionParams":
        """The defaults, with a robot config's geometry and thresholds."""
        return cls(**{**config.geometry(), "line_threshold": config.line_level,
                      "cone_distance_cm": config.cone_distance_cm, **overrides})  # type: ignore[arg-type]
