"""The virtual brick's world and firmware: the simulator, stepped in real time, behind NXT direct commands.

The world is the same :class:`common.simworld.Simulator` as the sim backend,
stepped by its own thread; the firmware's state (motor outputs, sensor
modes, the ultrasonic sensor's I2C registers) sits beside it, and
:meth:`BrickWorld.execute` runs one direct-command telegram against both.
Motor power turns the world's wheels and mount (ports, gear ratios and
signs from the robot config), its tachos come back, its light sensor and
sonar read its arena. Byte layouts: ``shared/NXT-FACTS.md``, checked against
nxt-python 3.5.

Implemented: SET/GET_OUTPUT_STATE, RESET_MOTOR_POSITION, SET_INPUT_MODE,
GET_INPUT_VALUES (light: normalised 0..1023, brighter higher; data invalid
for 50 ms after SET_INPUT_MODE, as the firmware does, so clients' retry path
runs; the scaled value by the port's mode, the firmware sampling the sensor
every physics step and counting its changes in EDGE and PULSE modes:
``common.simworld.firmware.InputFirmware``), RESET_INPUT_SCALED_VALUE,
LS_WRITE / LS_GET_STATUS / LS_READ against the ultrasonic sensor's
I2C registers (a transaction takes the bus's time, :func:`i2c_transaction_s`:
asked for before it is over, the brick answers "pending", status 0x20, as
the firmware does, so a client that asks too soon finds out), KEEP_ALIVE,
GET_BATTERY_LEVEL, PLAY_TONE, STOP_SOUND, GET_FIRMWARE_VERSION and
GET_DEVICE_INFO. Anything else: status 0xBE.

And programs, as a host downloads and runs them: the file commands
(``services/virtual_brick/flash.py``), START_PROGRAM (the firmware's
interpreter, ``services/virtual_brick/lego_vm.py``, runs it each physics step,
before the motors are driven; it reaches the ports through the IO map as a
program on a brick does: :meth:`BrickWorld.get_in` and its kin),
STOP_PROGRAM, GET_CURRENT_PROGRAM_NAME, MESSAGE_WRITE and MESSAGE_READ. A
program's start and end reset the devices as the firmware does: sensors
off, motors coasting, every count zeroed.
"""

from __future__ import annotations

import heapq
import logging
import math
import struct
import threading
import time
from typing import Callable

from common.robot_config import RobotConfig
from common.simworld import Simulator
from common.simworld.firmware import (UPDATE_MODE, UPDATE_RESET_BLOCK_COUNT, UPDATE_RESET_COUNT,
                                      UPDATE_RESET_ROTATION_COUNT, UPDATE_SPEED,
                                      UPDATE_TACHO_LIMIT, InputFirmware, OutputFirmware,
                                      light_normalised)
from services.virtual_brick.flash import Flash, file_name
from services.virtual_brick.lego_vm import MAX_MESSAGE_SIZE, Executable, Mailboxes, Vm, VmError
from services.virtual_brick.telegrams import LS_WRITE, STATUS_OK, STATUS_RANGE

logger = logging.getLogger(__name__)

LIGHT_TYPES = (0x05, 0x06)
INVALID_AFTER_MODE_S = 0.05
ERR_NO_PROG = 0xEC        # no program running
PID_DEFAULTS = (96, 32, 32)  # the firmware's P, I, D
STATUS_PENDING = 0x20  # a low-speed (I2C) transaction still in progress
# LEGO's firmware runs I2C at ~9.6 kbit/s (the public figure; third-party firmwares run
# it ~5 times faster): a byte and its acknowledge ~1 ms, and ~3 ms to start and end a
# transaction on the firmware's 1 ms ticks (an estimate, not measured on a brick).
I2C_BYTE_S = 0.001
I2C_SETUP_S = 0.003


def i2c_transaction_s(tx: int, rx: int) -> float:
    """How long one LS_WRITE's transaction holds the bus: ``tx`` bytes out (the address
    first), and for a read the address again and ``rx`` bytes in; the ultrasonic's distance
    (2 out, 1 in) ~7 ms."""
    return I2C_SETUP_S + I2C_BYTE_S * (tx + (1 + rx if rx else 0))

# The ultrasonic sensor's I2C registers, keyed by start address: the type
# (0x10, 8 bytes) and the units (0x14) overlap as addresses, so each field
# is read from its own start.
US_FIELDS = {0x00: b"V1.0\0\0\0\0", 0x08: b"LEGO\0\0\0\0", 0x10: b"Sonar\0\0\0",
             0x14: b"10E-2m\0", 0x12: b"\x01", 0x13: b"\x01", 0x51: b"\x01", 0x52: b"\x0e"}


_FILE_COMMANDS = {0x80: "open_read", 0x81: "open_write", 0x82: "read", 0x83: "write",
                  0x84: "close", 0x85: "delete"}


class BrickWorld:
    """The simulator and the brick's own state (outputs, inputs, I2C), behind one lock."""

    def __init__(self, sim: Simulator, config: RobotConfig, speed: float = 1.0,
                 name: str = "gridnav-vnxt") -> None:
        self.sim = sim
        self.config = config
        self.speed = speed
        self.name = name
        self.telegrams = 0
        self.on_step: Callable[[Simulator], None] | None = None  # after each step, under the lock
        self.lock = threading.Lock()
        # Where each port's internal tacho count (reset by a new goal, a SET_OUTPUT_STATE with
        # a tacho limit) and rotation count (an absolute RESET_MOTOR_POSITION) were last
        # reset; the block count's (a relative one) is the firmware's, which syncs by it.
        self.offsets = {p: [0.0, 0.0] for p in range(3)}
        self.inputs = {p: [0, 0, -1.0] for p in range(4)}  # type, mode, set time
        self.i2c_pending: dict[int, bytes] = {}  # a port's transaction's reply bytes
        self.i2c_done_at: dict[int, float] = {}  # when that transaction is over [monotonic s]
        self.us_command = 0x02
        # Telegrams on their way, by when each arrives [monotonic s]: the world's thread
        # steps no further than the first, which runs at its own time (see execute).
        self._held: list[float] = []
        self._now_s = 0.0  # the monotonic time the telegram being run arrived
        self._wall0, self._t0 = time.monotonic(), sim.t_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world", daemon=True)
        motor = {"A": 0, "B": 1, "C": 2}
        self.left, self.right, self.mount = (motor[config.left_wheel], motor[config.right_wheel],
                                             motor[config.sonar_mount])
        # The firmware runs the motors between telegrams: limits, regulation, sync.
        self.firmware = OutputFirmware(sim.p.motor_max_radps * config.wheel_ratio)
        # And samples the light sensor every step, counting its changes (EDGE, PULSE modes).
        self.input_firmware = InputFirmware()
        self.light_sampled = 0  # the light sensor's normalised value at this step's sample
        # The files a host downloaded, the program it started, and the mailboxes they share.
        self.flash = Flash()
        self.mailboxes = Mailboxes()
        self.program: Vm | None = None
        self.program_name = ""
        self._out_pending: dict[int, dict[int, int]] = {p: {} for p in range(3)}

    def start(self) -> None:
        self._wall0, self._t0 = time.monotonic(), self.sim.t_s
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5)

    def _run(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                until = time.monotonic()
                if self._held:
                    until = min(until, self._held[0])
                self._step_to(until)
                if self.on_step is not None:
                    self.on_step(self.sim)
            time.sleep(0.002)

    def _step_to(self, mono_s: float) -> None:
        """Step the world up to where it is at monotonic time ``mono_s`` (under the lock)."""
        if not self._thread.is_alive():
            return  # not started: a world driven by its caller
        step = self.sim.p.physics_step_s
        target = self.sim_time_at(mono_s)
        while self.sim.t_s + step <= target:
            self.drive(step)
            self.sim.tick(step)

    def sim_time_at(self, mono_s: float) -> float:
        """The world's time [s] at monotonic time ``mono_s`` (stepped in real time, from start)."""
        return self._t0 + (mono_s - self._wall0) * self.speed

    def expect(self, at_s: float) -> None:
        """A telegram arrives at monotonic time ``at_s``: the world waits there for it.

        A brick runs a telegram when it comes, its motors and sensors where they are
        then; run by a thread the host's load delays, it would read them later (two
        wheels read one telegram apart differed by twice the link's spacing)."""
        with self.lock:
            heapq.heappush(self._held, at_s)

    def arrived(self, at_s: float) -> None:
        """A telegram announced by :meth:`expect` came and is not run (the world goes on)."""
        with self.lock:
            self._arrived(at_s)

    def release(self) -> None:
        """The connection is gone: what was on its way will not come."""
        with self.lock:
            self._held.clear()

    def _arrived(self, at_s: float | None) -> None:
        if at_s is None:
            self._now_s = time.monotonic()
            return
        self._now_s = at_s
        self._step_to(at_s)
        while self._held and self._held[0] <= at_s:
            heapq.heappop(self._held)

    # --- outputs -------------------------------------------------------------------

    def drive(self, dt_s: float) -> None:
        """One physics step of the firmware: each motor's duty from its port's settings."""
        c = self.config
        fw = self.firmware
        port = c.light - 1
        if self.inputs[port][0] in LIGHT_TYPES:
            self.light_sampled = light_normalised(self.sim.light_sample())
            self.input_firmware.sample(port, self.light_sampled, self.sim.t_s)
        if self.program is not None:
            self._run_program()
        duties = {}
        for port in range(3):
            partner = next(((q, self.raw_tacho(q)) for q in (self.left, self.right)
                            if q != port and port in (self.left, self.right)
                            and fw.outputs[q].regulation == fw.outputs[port].regulation == 2),
                           None)
            duties[port] = fw.duty(port, self.raw_tacho(port), self.raw_speed(port), dt_s,
                                   partner)
        (dl, bl), (dr, br), (dm, bm) = duties[self.left], duties[self.right], duties[self.mount]
        self.sim.set_wheel_duty(dl * c.left_sign, dr * c.right_sign, coast=(not bl, not br))
        self.sim.set_mount_power(dm * c.mount_sign)

    def _gearing(self, port: int) -> tuple[int | None, float]:
        """Which world motor a port drives (0, 1: the wheels, 2: the mount; None: nothing), and
        the factor from its turning to the motor's own count (gear ratio times sign)."""
        c = self.config
        if port == self.left:
            return 0, c.wheel_ratio * c.left_sign
        if port == self.right:
            return 1, c.wheel_ratio * c.right_sign
        if port == self.mount:
            return 2, c.mount_ratio * c.mount_sign
        return None, 0.0

    def raw_speed(self, port: int) -> float:
        """The motor's own speed [rad/s], as its tacho turns."""
        which, factor = self._gearing(port)
        s = self.sim.state
        if which is None:
            return 0.0
        return (s.wheel_radps[which] if which < 2 else s.mount_motor_radps) * factor

    def raw_tacho(self, port: int) -> float:
        """The motor's own tacho [deg], as the brick counts it (gears and signs applied)."""
        which, factor = self._gearing(port)
        s = self.sim.state
        if which is None:
            return 0.0
        return (s.tacho_deg[which] if which < 2 else math.degrees(s.mount_motor_rad)) * factor

    def set_output(self, port: int, power: int, mode: int, regulation: int, turn: int, run: int,
                   limit: int) -> None:
        """A port's new settings, from a SET_OUTPUT_STATE or a program's SETOUT."""
        self.firmware.set_output_state(port, power, mode, regulation, turn, run, limit,
                                       self.raw_tacho(port))
        if limit:
            # A new goal: the firmware counts its internal tacho from here (LEGO's output
            # module; NXC's TachoCountField). Only the rotation count runs on until it is reset.
            self.offsets[port][0] = self.raw_tacho(port)

    def counts(self, port: int) -> tuple[int, int, int]:
        """The port's tacho count, block tacho count and rotation count [deg]."""
        raw = self.raw_tacho(port)
        internal, rotation = self.offsets[port]
        return tuple(int(raw - reset) for reset in  # type: ignore[return-value]
                     (internal, self.firmware.block_zero_deg[port], rotation))

    # --- a program on the brick (the IO map it reaches, its start and stop) ---------------

    def get_in(self, port: int, field_id: int) -> int:
        if not 0 <= port < 4:
            return 0
        typ, mode, set_t = self.inputs[port]
        norm = self.light_sampled if port == self.config.light - 1 and typ in LIGHT_TYPES else 0
        values = (typ, mode, 1023 - norm if norm else 0, norm,
                  self.input_firmware.scaled(port, norm),
                  int(self._program_now_s() - set_t < INVALID_AFTER_MODE_S))
        return values[field_id] if field_id < len(values) else 0

    def set_in(self, port: int, field_id: int, value: int) -> None:
        if not 0 <= port < 4:
            return
        now = self._program_now_s()
        if field_id in (0, 1):  # type, mode: as SET_INPUT_MODE
            self.inputs[port][field_id] = value
            self.inputs[port][2] = now
            self.input_firmware.set_mode(port, self.inputs[port][1])
        elif field_id == 4 and value == 0:
            self.input_firmware.reset(port)
        elif field_id == 5 and value:
            self.inputs[port][2] = now  # invalid until the sensor has settled again

    def get_out(self, port: int, field_id: int) -> int:
        if not 0 <= port < 3:
            return 0
        o = self.firmware.outputs[port]
        tacho, block, rotation = self.counts(port)
        actual = round(100 * self.raw_speed(port) / self.firmware.top_radps)
        values = (0, o.mode, o.power, actual, tacho, o.tacho_limit, int(o.run_state),
                  o.turn_ratio, int(o.regulation), 0, *PID_DEFAULTS, block, rotation)
        return values[field_id] if field_id < len(values) else 0

    def set_out(self, port: int, fields: dict[int, int]) -> None:
        """A SETOUT: the fields wait until update flags (field 0) tell the module to apply them."""
        pending = self._out_pending[port]
        pending.update(fields)
        flags = pending.pop(0, 0)
        if not flags:
            return
        raw = self.raw_tacho(port)
        if flags & UPDATE_RESET_COUNT:
            self.offsets[port][0] = raw
        if flags & UPDATE_RESET_BLOCK_COUNT:
            self.firmware.reset_block(port, raw)
        if flags & UPDATE_RESET_ROTATION_COUNT:
            self.offsets[port][1] = raw
        if flags & (UPDATE_MODE | UPDATE_SPEED | UPDATE_TACHO_LIMIT):
            o = self.firmware.outputs[port]
            now = {1: o.mode, 2: o.power, 5: o.tacho_limit, 6: int(o.run_state), 7: o.turn_ratio,
                   8: int(o.regulation)}
            now.update(pending)
            power = now[2] - 256 if now[2] > 127 else now[2]
            turn = now[7] - 256 if now[7] > 127 else now[7]
            self.set_output(port, power, now[1], now[8], turn, now[6], now[5])
        pending.clear()

    def _program_now_s(self) -> float:
        """The monotonic time [s] the world is at (what input settling is timed by)."""
        return self._wall0 + (self.sim.t_s - self._t0) / self.speed

    def _run_program(self) -> None:
        assert self.program is not None
        try:
            # This step's instructions, [t, t + step), see the world as it is at t.
            self.program.run(1e3 * (self.sim.t_s + self.sim.p.physics_step_s))
        except VmError as exc:
            logger.warning("program %s stopped: %s", self.program_name, exc)
            self.program.finished = True
        if self.program.finished:
            self._end_program()

    def start_program(self, name: str) -> int:
        """START_PROGRAM: load ``name`` from the flash and run it; a status code."""
        data = self.flash.files.get(name)
        if data is None:
            return STATUS_RANGE
        if self.program is not None:
            self._end_program()
        try:
            exe = Executable.parse(data)
            self._reset_devices()
            self.mailboxes.clear()
            self.program = Vm(exe, self, self.mailboxes, start_ms=1e3 * self.sim.t_s)
        except VmError as exc:
            # The firmware would show "File error" and run nothing; the host finds no program.
            logger.warning("program %s not run: %s", name, exc)
            return STATUS_OK
        self.program_name = name
        return STATUS_OK

    def _end_program(self) -> None:
        self.program, self.program_name = None, ""
        self._reset_devices()

    def _reset_devices(self) -> None:
        """What the firmware does as a program starts or ends: sensors off, motors coasting,
        every count zeroed (LEGO's c_cmd.c)."""
        for port in range(3):
            self.set_output(port, 0, 0, 0, 0, 0, 0)
            raw = self.raw_tacho(port)
            self.offsets[port] = [raw, raw]
            self.firmware.reset_block(port, raw)
            self._out_pending[port].clear()
        for port in range(4):
            self.inputs[port] = [0, 0, self._program_now_s()]
            self.input_firmware.set_mode(port, 0)
            self.input_firmware.reset(port)

    # --- inputs --------------------------------------------------------------------------

    def input_values(self, port: int) -> bytes:
        typ, mode, set_t = self.inputs[port]
        valid = self._now_s - set_t >= INVALID_AFTER_MODE_S
        raw = norm = 0
        if port == self.config.light - 1 and typ in LIGHT_TYPES:
            norm = light_normalised(self.sim.light_level())
            raw = 1023 - norm  # brighter: a lower voltage on the sensor line
        scaled = self.input_firmware.scaled(port, norm)
        return struct.pack("<B??BBHHhh", port, valid, False, typ, mode, raw, norm, scaled, scaled)

    def _i2c_busy(self, port: int) -> bool:
        return self._now_s < self.i2c_done_at.get(port, -math.inf)

    def us_register(self, start: int, n: int) -> bytes:
        if start in US_FIELDS:
            data = US_FIELDS[start]
        elif start == 0x41:
            data = bytes([self.us_command])
        elif 0x42 <= start <= 0x49:
            first = self.sim.sonar_cm() if self.us_command in (0x01, 0x02) else 255
            data = bytes([first] + [255] * 7)[start - 0x42:]
        else:
            data = b""
        return (data + b"\0" * n)[:n]

    def execute(self, t: bytes, at_s: float | None = None) -> bytes:
        """One request telegram, as the firmware runs it; the reply telegram.

        ``at_s``: when it arrived (announced by :meth:`expect`), the world stepped to
        then; None: now. The reply is sent only if the telegram's type asks for one.
        """
        self.telegrams += 1
        opcode = t[1]
        body = t[2:]
        w = self
        status, payload = STATUS_OK, b""
        with w.lock:
            w._arrived(at_s)
            if opcode == 0x04:  # SET_OUTPUT_STATE
                port, power, mode, reg, turn, run, limit = struct.unpack("<BbBBbBI", body)
                ports = range(3) if port == 0xFF else [port]
                if port != 0xFF and port > 2:
                    status = STATUS_RANGE
                else:
                    for p in ports:
                        w.set_output(p, power, mode, reg, turn, run, limit)
            elif opcode == 0x06:  # GET_OUTPUT_STATE
                port = body[0]
                if port > 2:
                    status = STATUS_RANGE
                else:
                    o = w.firmware.outputs[port]
                    power, mode, reg, turn, run, limit = (o.power, o.mode, int(o.regulation),
                                                          o.turn_ratio, int(o.run_state),
                                                          o.tacho_limit)
                    payload = struct.pack("<BbBBbBIiii", port, power, mode, reg, turn, run, limit,
                                          *w.counts(port))
            elif opcode == 0x0A:  # RESET_MOTOR_POSITION
                port, relative = body[0], bool(body[1])
                if port > 2:
                    status = STATUS_RANGE
                else:
                    if relative:
                        w.firmware.reset_block(port, w.raw_tacho(port))
                    else:
                        w.offsets[port][1] = w.raw_tacho(port)
            elif opcode == 0x05:  # SET_INPUT_MODE
                port, typ, mode = body
                if port > 3:
                    status = STATUS_RANGE
                else:
                    w.inputs[port] = [typ, mode, w._now_s]
                    w.input_firmware.set_mode(port, mode)
            elif opcode == 0x07:  # GET_INPUT_VALUES
                port = body[0]
                if port > 3:
                    status = STATUS_RANGE
                else:
                    payload = w.input_values(port)
            elif opcode == LS_WRITE:
                port, tx, rx = body[0], body[1], body[2]
                data = body[3:3 + tx]
                if w._i2c_busy(port):
                    status = STATUS_PENDING  # the last one is not over: this one is refused
                elif port != w.config.ultrasonic - 1 or tx < 2 or data[0] != 0x02:
                    status = 0xE0  # no such device on that bus
                else:
                    register = data[1]
                    if tx > 2 and register == 0x41:
                        w.us_command = data[2]
                    # Read now (when the bus reads it), ready when the transaction is over.
                    w.i2c_pending[port] = w.us_register(register, rx) if rx else b""
                    w.i2c_done_at[port] = w._now_s + i2c_transaction_s(tx, rx)
            elif opcode == 0x0E:  # LS_GET_STATUS
                if w._i2c_busy(body[0]):
                    status = STATUS_PENDING
                else:
                    payload = bytes([len(w.i2c_pending.get(body[0], b""))])
            elif opcode == 0x10:  # LS_READ
                if w._i2c_busy(body[0]):
                    status = STATUS_PENDING
                else:
                    data = w.i2c_pending.pop(body[0], b"")
                    payload = bytes([len(data)]) + (data + b"\0" * 16)[:16]
            elif opcode == 0x0D:  # KEEP_ALIVE
                payload = struct.pack("<I", 600_000)
            elif opcode == 0x0B:  # GET_BATTERY_LEVEL
                payload = struct.pack("<H", 8100)
            elif opcode == 0x08:  # RESET_INPUT_SCALED_VALUE
                if body[0] > 3:
                    status = STATUS_RANGE
                else:
                    w.input_firmware.reset(body[0])
            elif opcode in (0x03, 0x0C):  # PLAY_TONE, STOP_SOUND
                pass
            elif opcode == 0x00:  # START_PROGRAM
                status = w.start_program(file_name(body) or "")
            elif opcode == 0x01:  # STOP_PROGRAM
                if w.program is None:
                    status = ERR_NO_PROG
                else:
                    w._end_program()
            elif opcode == 0x11:  # GET_CURRENT_PROGRAM_NAME
                if w.program is None:
                    status = ERR_NO_PROG
                payload = w.program_name.encode("ascii").ljust(20, b"\0")[:20]
            elif opcode == 0x09:  # MESSAGE_WRITE
                inbox, size, data = body[0], body[1], body[2:]
                if size == 0 or size > MAX_MESSAGE_SIZE or len(data) < size or data[size - 1] != 0:
                    status = STATUS_RANGE
                elif w.program is None:
                    status = ERR_NO_PROG
                else:
                    status = w.mailboxes.write(inbox, data[:size])
            elif opcode == 0x13:  # MESSAGE_READ
                remote, local, remove = body
                message = b""
                if w.program is None:
                    status = ERR_NO_PROG
                else:
                    status, message = w.mailboxes.read(remote, bool(remove))
                payload = bytes((local, len(message))) + message.ljust(MAX_MESSAGE_SIZE, b"\0")
            elif opcode in _FILE_COMMANDS:
                status, payload = getattr(w.flash, _FILE_COMMANDS[opcode])(body)
            elif opcode == 0x88:  # GET_FIRMWARE_VERSION: protocol 1.124, firmware 1.31
                payload = bytes((124, 1, 31, 1))
            elif opcode == 0x9B:  # GET_DEVICE_INFO
                name = self.name.encode("ascii")[:14]
                payload = (name + b"\0" * 15)[:15] + bytes((0x00, 0x16, 0x53, 0x0A, 0x0B, 0x0C, 0))
                payload += bytes((0, 0, 0, 0)) + struct.pack("<I", w.flash.free_bytes())
        return bytes((0x02, opcode, status)) + payload
