"""The simulated robot's and arena's numbers: NXT-like, with the imperfections a real one has."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class SimParams:
    """Numbers of the simulated robot and arena. Units in the names."""

    physics_step_s: float = 0.005
    wheel_radius_m: float = 0.028          # nominal, what odometry assumes
    axle_track_m: float = 0.12             # nominal, what odometry assumes
    motor_max_radps: float = 17.8          # ~170 rpm unloaded
    motor_tau_s: float = 0.05              # first-order response of a wheel motor (and braking)
    motor_coast_tau_s: float = 0.25        # a motor left floating slows this slowly
    body_radius_m: float = 0.08            # the robot's footprint, a circle
    light_offset_m: float = 0.07           # light sensor ahead of the axle
    light_spot_m: float = 0.004            # radius of the spot the sensor sees
    line_width_m: float = 0.02
    light_green: float = 35.0
    light_white: float = 60.0
    light_noise: float = 1.0               # std dev [%]
    cone_radius_m: float = 0.05
    sonar_half_beam_rad: float = math.radians(15.0)
    sonar_noise_cm: float = 1.0
    sonar_dropout: float = 0.02            # chance of a 255 (no echo) per reading
    mount_max_radps: float = 6.0           # mount motor at full power, after gearing
    mount_tau_s: float = 0.04
    mount_spring_hz: float = 3.0           # head on its flexible coupling
    mount_damping: float = 0.12            # damping ratio: rings ~1.5 s
    mount_arm_m: float = 0.1               # the head's moment of inertia over its mass times the
                                           # offset of its centre of mass from the axis
    # Imperfections, drawn once per run around 1 (gains, radii, track) or 0.
    motor_gain_sd: float = 0.04
    wheel_radius_sd: float = 0.01
    axle_track_sd: float = 0.03
    slip_sd: float = 0.02                  # per-step multiplicative slip noise
    noise: bool = True

    def quiet(self) -> "SimParams":
        """The same robot with every imperfection and noise off (for unit tests)."""
        return replace(self, motor_gain_sd=0.0, wheel_radius_sd=0.0, axle_track_sd=0.0,
                       slip_sd=0.0, light_noise=0.0, sonar_noise_cm=0.0, sonar_dropout=0.0,
                       noise=False)
