"""What an NXT's firmware does with its motors by itself, once SET_OUTPUT_STATE has told it.

A direct command sets, per output port: a power (-100..100), mode flags (ON,
BRAKE, REGULATED), a regulation (none, SPEED, SYNC), a turn ratio
(-100..100), a run state (IDLE, RAMP_UP, RUNNING, RAMP_DOWN) and a tacho
limit in degrees from where the motor stands (0: run on). The firmware then,
every millisecond and with no word from the computer:

- stops the motor once it has turned its limit (run state back to IDLE),
  braking if BRAKE is set, coasting on if not, so it overshoots by what it
  still carries;
- with SPEED regulation, holds the speed the power asks for against load,
  battery and a motor's own weakness (an unregulated power is a duty cycle);
- with SYNC regulation on two motors, keeps them in step, the turn ratio
  steering them: 0 straight, 50 one motor stopped, 100 the two turning
  opposite ways; negative ratios steer the other way. In step means by the
  two motors' block counts (LEGO's d_output.c: the sync error is block count
  one less block count two, held to +-500 degrees, with what the turn ratio
  has asked for since the command taken off), and a SET_OUTPUT_STATE does not
  reset them: only a relative RESET_MOTOR_POSITION does. A synced straight
  sent after a turn on the spot without that reset first makes up the turn's
  difference (the wheels 360 degrees apart: the robot turned back);
- ramps the power up (RAMP_UP) or down (RAMP_DOWN) over the limit.

``shared/NXT-FACTS.md`` has the telegram's layout. This is a model of that
behaviour, stepped with the physics (each step: :meth:`OutputFirmware.duty`
per motor): pure code, no clocks.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from common.robot_config import LIGHT_COUNT_PCT

MODE_ON, MODE_BRAKE, MODE_REGULATED = 0x01, 0x02, 0x04
# What a SETOUT's update flags ask of the output module (LEGO's c_output.c).
UPDATE_MODE, UPDATE_SPEED, UPDATE_TACHO_LIMIT, UPDATE_RESET_COUNT = 0x01, 0x02, 0x04, 0x08
UPDATE_RESET_BLOCK_COUNT, UPDATE_RESET_ROTATION_COUNT = 0x20, 0x40


class Regulation(enum.IntEnum):
    IDLE = 0
    SPEED = 1
    SYNC = 2


class RunState(enum.IntEnum):
    IDLE = 0x00
    RAMP_UP = 0x10
    RUNNING = 0x20
    RAMP_DOWN = 0x40


# Regulated speed at power 100, as a share of a nominal motor's unloaded top
# speed: the firmware keeps headroom to correct with.
REGULATED_TOP_SHARE = 0.85
SPEED_KP = 60.0          # duty per (rad/s of error / top speed) [%]
SPEED_KI = 150.0         # duty per (error integrated over a second) [%]
INTEGRAL_LIMIT = 0.08    # anti-windup: the integral corrects at most this x SPEED_KI [%]
SYNC_KP = 1.5            # duty per degree the two motors are out of step [%]
SYNC_MAX_DEG = 500.0     # the firmware holds the sync error to this
RAMP_MIN_SHARE = 0.15    # a ramp starts (or ends) at this share of the power


@dataclass
class Output:
    """One port's settings, as the last SET_OUTPUT_STATE gave them, and what the firmware keeps."""

    power: int = 0
    mode: int = 0
    regulation: Regulation = Regulation.IDLE
    turn_ratio: int = 0
    run_state: RunState = RunState.IDLE
    tacho_limit: int = 0
    start_deg: float = 0.0      # the motor's tacho when this command came
    integral: float = 0.0       # speed regulation's integral of the error

    @property
    def driven(self) -> bool:
        return bool(self.mode & MODE_ON) and self.run_state is not RunState.IDLE

    @property
    def brakes(self) -> bool:
        return bool(self.mode & MODE_BRAKE)


class OutputFirmware:
    """Three output ports (0, 1, 2 for A, B, C) and the firmware's control of them."""

    def __init__(self, top_radps: float) -> None:
        self.top_radps = top_radps  # a nominal motor's unloaded top speed [rad/s]
        self.outputs = [Output() for _ in range(3)]
        self.block_zero_deg = [0.0, 0.0, 0.0]  # each motor's tacho at its block count's reset

    def reset_block(self, port: int, tacho_deg: float) -> None:
        """A relative RESET_MOTOR_POSITION for ``port``, whose motor stands at ``tacho_deg``."""
        self.block_zero_deg[port] = tacho_deg

    def set_output_state(self, port: int, power: int, mode: int, regulation: int, turn_ratio: int,
                         run_state: int, tacho_limit: int, tacho_deg: float) -> None:
        """A SET_OUTPUT_STATE telegram for ``port``, whose motor stands at ``tacho_deg``."""
        o = self.outputs[port]
        o.power, o.mode, o.turn_ratio, o.tacho_limit = power, mode, turn_ratio, tacho_limit
        o.regulation = Regulation(regulation) if regulation in (0, 1, 2) else Regulation.IDLE
        o.run_state = RunState(run_state) if run_state in (0x00, 0x10, 0x20, 0x40) else \
            RunState.IDLE
        o.start_deg = tacho_deg
        o.integral = 0.0

    def duty(self, port: int, tacho_deg: float, speed_radps: float, dt_s: float,
             partner: tuple[int, float] | None = None) -> tuple[float, bool]:
        """The duty [-100..100] to apply to ``port``'s motor now, and whether to brake at 0.

        ``tacho_deg`` and ``speed_radps`` are the motor's own (after its sign);
        ``partner`` is (port, tacho) of the other motor of a SYNC pair.
        """
        o = self.outputs[port]
        if not o.driven or (o.power == 0 and o.brakes):
            return 0.0, o.brakes  # BRAKE at no power shorts the motor: it stops, no regulation
        travelled = abs(tacho_deg - o.start_deg)
        if o.tacho_limit and travelled >= o.tacho_limit:
            o.run_state = RunState.IDLE  # the firmware stops the motor itself
            return 0.0, o.brakes
        power = float(o.power)
        if o.tacho_limit and o.run_state in (RunState.RAMP_UP, RunState.RAMP_DOWN):
            done = travelled / o.tacho_limit
            share = done if o.run_state is RunState.RAMP_UP else 1.0 - done
            power *= max(RAMP_MIN_SHARE, min(1.0, share))
        if not (o.mode & MODE_REGULATED) or o.regulation is Regulation.IDLE:
            return max(-100.0, min(100.0, power)), o.brakes
        factor = 1.0
        if o.regulation is Regulation.SYNC and partner is not None:
            factor = self._sync_factor(port, partner[0])
        target = power / 100.0 * REGULATED_TOP_SHARE * self.top_radps * factor
        error = (target - speed_radps) / self.top_radps
        o.integral = max(-INTEGRAL_LIMIT, min(INTEGRAL_LIMIT, o.integral + error * dt_s))
        duty = power * factor * REGULATED_TOP_SHARE + SPEED_KP * error + SPEED_KI * o.integral
        if o.regulation is Regulation.SYNC and partner is not None:
            duty += self._sync_correction(port, tacho_deg, partner)
        return max(-100.0, min(100.0, duty)), o.brakes

    def _sync_factor(self, port: int, other: int) -> float:
        """Each motor's share of the speed for the pair's turn ratio (the lower port is the first)."""
        t = self.outputs[port].turn_ratio / 50.0
        first = port < other
        if t >= 0:
            return 1.0 if first else 1.0 - t
        return 1.0 + t if first else 1.0

    def _sync_correction(self, port: int, tacho_deg: float, partner: tuple[int, float]) -> float:
        """Pull a motor of a SYNC pair back into step with its partner, by their shares."""
        other, other_tacho = partner
        mine = tacho_deg - self.outputs[port].start_deg
        theirs = other_tacho - self.outputs[other].start_deg
        f_mine, f_theirs = self._sync_factor(port, other), self._sync_factor(other, port)
        if abs(f_theirs) < 1e-6:
            return 0.0  # the partner is meant to stand still: nothing to keep step with
        lag = theirs * (f_mine / f_theirs) - mine  # where I should be, by the partner's progress
        # And the block counts' difference as each command came: the error is kept by them.
        lag += (self.outputs[other].start_deg - self.block_zero_deg[other]) - \
            (self.outputs[port].start_deg - self.block_zero_deg[port])
        return SYNC_KP * max(-SYNC_MAX_DEG, min(SYNC_MAX_DEG, lag))


# --- inputs ---------------------------------------------------------------------------------

# A sensor port's mode (SET_INPUT_MODE's mode byte, its top three bits): what the firmware
# reports as the "scaled" value of GET_INPUT_VALUES. LEGO's firmware (c_input.c) samples each
# port every millisecond and, for a light sensor, first turns the A/D reading into the
# normalised value (0..1023, brighter higher); the boolean is then true at or below 45 % of
# the range (dark) and false above it; EDGE counts the boolean's changes, PULSE its periods
# (false, true, false), each count followed by 100 samples in which none is counted (what
# changes meanwhile is not counted later either).
SENSOR_RAW, SENSOR_BOOL, SENSOR_EDGE, SENSOR_PULSE, SENSOR_PERCENT = 0x00, 0x20, 0x40, 0x60, 0x80
SENSOR_MODE_MASK = 0xE0
BOOL_DARK_NORMALISED = int(1023 * LIGHT_COUNT_PCT / 100)  # true (dark) at or below this: 460
EDGE_DEBOUNCE_S = 0.1   # 100 samples of the firmware's 1 ms


@dataclass
class InputCount:
    """What the firmware keeps for one sensor port besides its readings."""

    mode: int = SENSOR_RAW
    scaled: int = 0          # the count (EDGE, PULSE), reset by RESET_INPUT_SCALED_VALUE
    dark: bool = False       # the boolean at the last sample
    edges: int = 0           # PULSE: changes since its period began
    quiet_until_s: float = -1.0  # no change counts before this (after the last one counted)


def light_normalised(percent: float) -> int:
    """A light reading [%] as the firmware's normalised value (0..1023)."""
    return max(0, min(1023, round(percent * 10.23)))


class InputFirmware:
    """The firmware's counting of a sensor port's boolean (EDGE and PULSE modes), sample by sample."""

    def __init__(self, ports: int = 4) -> None:
        self.inputs = [InputCount() for _ in range(ports)]

    def set_mode(self, port: int, mode: int) -> None:
        """SET_INPUT_MODE: the count is kept (a program resets it after a change of mode)."""
        self.inputs[port].mode = mode & SENSOR_MODE_MASK

    def reset(self, port: int) -> None:
        """RESET_INPUT_SCALED_VALUE."""
        self.inputs[port].scaled = 0
        self.inputs[port].edges = 0

    def sample(self, port: int, normalised: int, t_s: float) -> None:
        """One sample of ``port``'s sensor, its normalised value at time ``t_s``."""
        i = self.inputs[port]
        dark = normalised <= BOOL_DARK_NORMALISED
        if i.mode in (SENSOR_EDGE, SENSOR_PULSE) and dark != i.dark and t_s >= i.quiet_until_s:
            i.quiet_until_s = t_s + EDGE_DEBOUNCE_S
            if i.mode == SENSOR_EDGE:
                i.scaled = (i.scaled + 1) & 0xFFFF
            else:
                i.edges += 1
                if i.edges > 1 and not dark:
                    i.edges = 0
                    i.scaled = (i.scaled + 1) & 0xFFFF
        i.dark = dark

    def scaled(self, port: int, normalised: int) -> int:
        """GET_INPUT_VALUES's scaled value (signed 16 bits), the port's normalised value now."""
        i = self.inputs[port]
        if i.mode == SENSOR_BOOL:
            return int(normalised <= BOOL_DARK_NORMALISED)
        if i.mode in (SENSOR_EDGE, SENSOR_PULSE):
            return i.scaled - 0x10000 if i.scaled >= 0x8000 else i.scaled
        if i.mode == SENSOR_PERCENT:
            return normalised * 100 // 1023
        return normalised
