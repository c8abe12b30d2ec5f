"""The simulator as the robot role's hardware: the simulated world, opened and closed like a brick."""

from __future__ import annotations

import math
import threading
from typing import Any

from common.simworld import Simulator
from common.simworld.firmware import (MODE_BRAKE, MODE_ON, MODE_REGULATED, SENSOR_EDGE,
                                      InputFirmware, OutputFirmware, Regulation, RunState,
                                      light_normalised)
from common.brick_program import StopOn
from services.robot.hardware import LineEdge, Reading, straight_move


class SimBackend(Simulator):
    """:class:`services.robot.hardware.Hardware` over the simulated world.

    The world already has motors, tachos, sensors and a clock; this adds what
    a brick has besides: it is always connected, and closing it stops it.
    """

    link = "up"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # What a brick's firmware does with a tacho-limited move, modelled as the virtual brick does.
        self._firmware = OutputFirmware(self.p.motor_max_radps)
        self._moving = False
        self._synced = False  # both wheels in the firmware's SYNC until the next command
        self._run_synced = False  # and driven by a synced run (no tacho limit)
        self._mount_moving = False  # the firmware drives the mount to a tacho limit
        # The light's changes, counted every physics step as a brick's firmware counts them
        # (EDGE mode).
        self._inputs = InputFirmware(ports=1)
        self._inputs.set_mode(0, SENSOR_EDGE)

    def open(self, stop: threading.Event) -> None:
        """The simulator is always there."""

    def close(self) -> None:
        self.stop_all()

    def set_wheel_power(self, left: int, right: int) -> None:
        self._moving = self._synced = self._run_synced = False
        super().set_wheel_power(left, right)

    def stop_all(self) -> None:
        self._moving = self._synced = self._mount_moving = self._run_synced = False
        super().stop_all()

    def move_wheels(self, left_deg: float, right_deg: float, power: int) -> None:
        straight = straight_move(left_deg, right_deg)
        if straight:
            self._reset_blocks()
        for i, deg in enumerate((left_deg, right_deg)):
            self._firmware.set_output_state(
                i, power if deg >= 0 else -power, MODE_ON | MODE_BRAKE | MODE_REGULATED,
                Regulation.SYNC if straight else Regulation.SPEED, 0, RunState.RUNNING,
                int(round(abs(deg))), self.state.tacho_deg[i])
        self._moving, self._synced, self._run_synced = True, straight, False

    def wheels_moving(self) -> bool:
        return self._moving

    def move_mount(self, deg: float, power: int) -> None:
        self._firmware.set_output_state(2, power if deg >= 0 else -power,
                                        MODE_ON | MODE_BRAKE | MODE_REGULATED, Regulation.SPEED, 0,
                                        RunState.RUNNING, int(round(abs(deg))),
                                        math.degrees(self.state.mount_motor_rad))
        self._mount_moving = True

    def mount_moving(self) -> bool:
        return self._mount_moving

    def set_mount_power(self, power: float) -> None:
        self._mount_moving = False
        super().set_mount_power(power)

    def _reset_blocks(self) -> None:
        """Both wheels' block counts reset before a synced command from rest, as
        :class:`NxtHardware` resets them (the firmware keeps the pair in step by them)."""
        for i in (0, 1):
            self._firmware.reset_block(i, self.state.tacho_deg[i])

    def drive_synced(self, power: int, turn: int = 0) -> None:
        if not self._run_synced:  # a run's steering goes on from its own counts
            self._reset_blocks()
        for i in (0, 1):  # the left wheel is the lower port: a positive ratio slows the right
            self._firmware.set_output_state(i, power, MODE_ON | MODE_BRAKE | MODE_REGULATED,
                                            Regulation.SYNC, -turn, RunState.RUNNING, 0,
                                            self.state.tacho_deg[i])
        self._moving, self._synced, self._run_synced = False, True, True

    def _step(self, dt: float) -> None:
        if self._mount_moving:
            duty, _ = self._firmware.duty(2, math.degrees(self.state.mount_motor_rad),
                                          self.state.mount_motor_radps, dt)
            super().set_mount_power(duty)
            if self._firmware.outputs[2].run_state is RunState.IDLE:
                self._mount_moving = False
                super().set_mount_power(0)
        if self._moving or self._synced:  # the firmware drives the wheels, each physics step
            duties = [self._firmware.duty(i, self.state.tacho_deg[i], self.state.wheel_radps[i], dt,
                                          (1 - i, self.state.tacho_deg[1 - i]) if self._synced
                                          else None)
                      for i in (0, 1)]
            self.set_wheel_duty(duties[0][0], duties[1][0],
                                coast=(not duties[0][1], not duties[1][1]))
            if all(o.run_state is RunState.IDLE for o in self._firmware.outputs[:2]):
                self._moving = False
        self._inputs.sample(0, light_normalised(self.light_sample()), self.t_s)
        super()._step(dt)

    # The world is read the moment it is asked: every reading is fresh, and the
    # tachos are always of now.

    def light_since(self, t_s: float, placed: bool = False) -> Reading:
        return Reading(self.light_level(), self.t_s, self.t_s, self._inputs.inputs[0].scaled)

    def sonar_since(self, t_s: float) -> Reading:
        return Reading(self.sonar_cm(), self.t_s, self.t_s)

    def edges_noted(self) -> bool:
        return False  # a reading a control period, at once: the primitives place crossings

    def watch_lines(self, threshold_pct: float, stop_on: StopOn = StopOn.NOTHING,
                    run_on_deg: float = 0.0) -> None:
        pass

    def line_edges_since(self, t_s: float) -> list[LineEdge]:
        return []

    def line_edges_in(self, t_s: float) -> bool:
        return True

    def tacho_time_s(self) -> float:
        return self.t_s

    def tacho_interval_s(self) -> float:
        return 0.0  # read the moment they are asked for

    def command_delay_s(self) -> float:
        return 0.0  # and told at once
