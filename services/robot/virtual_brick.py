"""A virtual NXT brick: the simulator's world behind nxt-python's socket (nxt-server) protocol.

``gridnav virtual-brick --map MAP.yaml --port P`` listens on 127.0.0.1:P by
default. The protocol (nxt-python's socket backend, which an ``nxt-server``
also speaks): bare telegrams with no length prefix; a ``0x98`` byte is
answered with the connection type (``usb``), ``0x99`` closes. Telegrams are
``[type][opcode][fields]``; replies ``[0x02][opcode][status][payload]``; types
with bit 0x80 set want no reply. As no length is sent, requests are split by
their opcode's known size (LS_WRITE carries its own). Byte layouts:
``shared/NXT-FACTS.md``, checked against nxt-python 3.5.

Implemented: SET/GET_OUTPUT_STATE, RESET_MOTOR_POSITION, SET_INPUT_MODE,
GET_INPUT_VALUES (light: normalised 0..1023, brighter higher; data invalid
for 50 ms after SET_INPUT_MODE, as the firmware does, so clients' retry path
runs), LS_WRITE / LS_GET_STATUS / LS_READ against the ultrasonic sensor's
I2C registers, KEEP_ALIVE, GET_BATTERY_LEVEL, PLAY_TONE, STOP_SOUND,
GET_FIRMWARE_VERSION and GET_DEVICE_INFO. Anything else: status 0xBE.

The world is the same :class:`Simulator` as the sim backend, stepped in real
time by its own thread; motor power turns its wheels and mount (ports, gear
ratios and signs from the robot config), its tachos come back, its light
sensor and sonar read its arena. Like a real brick it serves one connection
at a time, and like a real brick it keeps its motors running if the
connection drops.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time

from services.robot.config import RobotConfig
from services.robot.sim import Simulator

logger = logging.getLogger(__name__)

# Request sizes after [type][opcode]; LS_WRITE (0x0F) is 3 + its tx length.
REQUEST_SIZES = {0x03: 4, 0x04: 10, 0x05: 3, 0x06: 1, 0x07: 1, 0x08: 1, 0x0A: 2, 0x0B: 0,
                 0x0C: 0, 0x0D: 0, 0x0E: 1, 0x10: 1, 0x88: 0, 0x9B: 0}
LS_WRITE = 0x0F
HANDSHAKE, CLOSE = 0x98, 0x99
STATUS_OK, STATUS_UNKNOWN, STATUS_RANGE = 0x00, 0xBE, 0xC0
LIGHT_TYPES = (0x05, 0x06)
INVALID_AFTER_MODE_S = 0.05
MODE_ON = 0x01
RUN_IDLE = 0x00

# The ultrasonic sensor's I2C registers, keyed by start address: the type
# (0x10, 8 bytes) and the units (0x14) overlap as addresses, so each field
# is read from its own start.
US_FIELDS = {0x00: b"V1.0\0\0\0\0", 0x08: b"LEGO\0\0\0\0", 0x10: b"Sonar\0\0\0",
             0x14: b"10E-2m\0", 0x12: b"\x01", 0x13: b"\x01", 0x51: b"\x01", 0x52: b"\x0e"}


class BrickWorld:
    """The simulator and the brick's own state (outputs, inputs, I2C), behind one lock."""

    def __init__(self, sim: Simulator, config: RobotConfig, speed: float = 1.0) -> None:
        self.sim = sim
        self.config = config
        self.speed = speed
        self.lock = threading.Lock()
        self.outputs = {p: [0, 0, 0, 0, RUN_IDLE, 0] for p in range(3)}  # power, mode, reg, turn, run, limit
        self.offsets = {p: [0.0, 0.0] for p in range(3)}  # block, rotation reset points
        self.inputs = {p: [0, 0, -1.0] for p in range(4)}  # type, mode, set time
        self.i2c_pending: dict[int, bytes] = {}
        self.us_command = 0x02
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="world", daemon=True)
        motor = {"A": 0, "B": 1, "C": 2}
        self.left, self.right, self.mount = (motor[config.left_wheel], motor[config.right_wheel],
                                             motor[config.sonar_mount])

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        wall0, t0 = time.monotonic(), self.sim.t_s
        step = self.sim.p.physics_step_s
        while not self._stop.is_set():
            target = t0 + (time.monotonic() - wall0) * self.speed
            with self.lock:
                while self.sim.t_s + step <= target:
                    self.sim.tick(step)
            time.sleep(0.002)

    # --- outputs -------------------------------------------------------------------

    def _effective(self, port: int) -> int:
        power, mode, _, _, run, _ = self.outputs[port]
        if not mode & MODE_ON or run == RUN_IDLE:
            return 0
        return power

    def apply_outputs(self) -> None:
        c = self.config
        self.sim.set_wheel_power(self._effective(self.left) * c.left_sign,
                                 self._effective(self.right) * c.right_sign)
        self.sim.set_mount_power(self._effective(self.mount) * c.mount_sign)

    def raw_tacho(self, port: int) -> float:
        """The motor's own tacho [deg], as the brick counts it (gears and signs applied)."""
        c = self.config
        s = self.sim.state
        if port == self.left:
            return s.tacho_deg[0] * c.wheel_ratio * c.left_sign
        if port == self.right:
            return s.tacho_deg[1] * c.wheel_ratio * c.right_sign
        if port == self.mount:
            return math.degrees(s.mount_motor_rad) * c.mount_ratio * c.mount_sign
        return 0.0

    # --- inputs --------------------------------------------------------------------------

    def input_values(self, port: int) -> bytes:
        typ, mode, set_t = self.inputs[port]
        valid = time.monotonic() - set_t >= INVALID_AFTER_MODE_S
        raw = norm = 0
        if port == self.config.light - 1 and typ in LIGHT_TYPES:
            norm = max(0, min(1023, round(self.sim.light_level() * 10.23)))
            raw = 1023 - norm  # brighter: a lower voltage on the sensor line
        scaled = norm
        return struct.pack("<B??BBHHhh", port, valid, False, typ, mode, raw, norm, scaled, scaled)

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


class VirtualBrick:
    """The TCP server: one connection at a time, telegrams in, replies out."""

    def __init__(self, world: BrickWorld, host: str = "127.0.0.1", port: int = 2727,
                 name: str = "gridnav-vnxt") -> None:
        self.world = world
        self.name = name
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(1)
        self.sock.settimeout(0.2)
        self.address = self.sock.getsockname()
        self.telegrams = 0

    def serve(self, stop: threading.Event) -> None:
        self.world.start()
        logger.info("virtual brick on %s:%d", *self.address)
        try:
            while not stop.is_set():
                try:
                    conn, peer = self.sock.accept()
                except socket.timeout:
                    continue
                logger.info("client %s:%d connected", *peer)
                try:
                    self._session(conn, stop)
                except OSError as exc:
                    logger.info("client %s:%d dropped: %s", peer[0], peer[1], exc)
                finally:
                    conn.close()
                logger.info("client %s:%d gone", *peer)
        finally:
            self.sock.close()
            self.world.stop()

    def _session(self, conn: socket.socket, stop: threading.Event) -> None:
        # Small telegrams would wait ~40 ms for delayed ACKs without these.
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        quickack = getattr(socket, "TCP_QUICKACK", None)
        conn.settimeout(0.2)
        buf = b""
        while not stop.is_set():
            try:
                chunk = conn.recv(4096)
            except socket.timeout:
                continue
            if quickack is not None:
                conn.setsockopt(socket.IPPROTO_TCP, quickack, 1)
            if not chunk:
                return
            buf += chunk
            while buf:
                if buf[0] == HANDSHAKE:
                    conn.sendall(b"usb")
                    buf = buf[1:]
                    continue
                if buf[0] == CLOSE:
                    return
                if len(buf) < 2:
                    break
                opcode = buf[1]
                if opcode == LS_WRITE:
                    size = 3 + buf[3] if len(buf) >= 4 else None
                else:
                    size = REQUEST_SIZES.get(opcode, -1)
                if size == -1:  # unknown: its length is unknown too, so drop the rest
                    if not buf[0] & 0x80:
                        conn.sendall(bytes((0x02, opcode, STATUS_UNKNOWN)))
                    buf = b""
                    break
                if size is None or len(buf) < 2 + size:
                    break  # wait for the rest
                telegram, buf = buf[:2 + size], buf[2 + size:]
                reply = self.handle(telegram)
                if not telegram[0] & 0x80:
                    conn.sendall(reply)

    def handle(self, t: bytes) -> bytes:
        """One request telegram; the reply telegram (sent only if the type asks for one)."""
        self.telegrams += 1
        opcode = t[1]
        body = t[2:]
        w = self.world
        status, payload = STATUS_OK, b""
        with w.lock:
            if opcode == 0x04:  # SET_OUTPUT_STATE
                port, power, mode, reg, turn, run, limit = struct.unpack("<BbBBbBI", body)
                ports = range(3) if port == 0xFF else [port]
                if port != 0xFF and port > 2:
                    status = STATUS_RANGE
                else:
                    for p in ports:
                        w.outputs[p] = [power, mode, reg, turn, run, limit]
                    w.apply_outputs()
            elif opcode == 0x06:  # GET_OUTPUT_STATE
                port = body[0]
                if port > 2:
                    status = STATUS_RANGE
                else:
                    power, mode, reg, turn, run, limit = w.outputs[port]
                    raw = w.raw_tacho(port)
                    block, rotation = w.offsets[port]
                    payload = struct.pack("<BbBBbBIiii", port, power, mode, reg, turn, run, limit,
                                          int(raw), int(raw - block), int(raw - rotation))
            elif opcode == 0x0A:  # RESET_MOTOR_POSITION
                port, relative = body[0], bool(body[1])
                if port > 2:
                    status = STATUS_RANGE
                else:
                    w.offsets[port][0 if relative else 1] = w.raw_tacho(port)
            elif opcode == 0x05:  # SET_INPUT_MODE
                port, typ, mode = body
                if port > 3:
                    status = STATUS_RANGE
                else:
                    w.inputs[port] = [typ, mode, time.monotonic()]
            elif opcode == 0x07:  # GET_INPUT_VALUES
                port = body[0]
                if port > 3:
                    status = STATUS_RANGE
                else:
                    payload = w.input_values(port)
            elif opcode == LS_WRITE:
                port, tx, rx = body[0], body[1], body[2]
                data = body[3:3 + tx]
                if port != w.config.ultrasonic - 1 or tx < 2 or data[0] != 0x02:
                    status = 0xE0  # no such device on that bus
                else:
                    register = data[1]
                    if tx > 2 and register == 0x41:
                        w.us_command = data[2]
                    w.i2c_pending[port] = w.us_register(register, rx) if rx else b""
            elif opcode == 0x0E:  # LS_GET_STATUS
                payload = bytes([len(w.i2c_pending.get(body[0], b""))])
            elif opcode == 0x10:  # LS_READ
                data = w.i2c_pending.pop(body[0], b"")
                payload = bytes([len(data)]) + (data + b"\0" * 16)[:16]
            elif opcode == 0x0D:  # KEEP_ALIVE
                payload = struct.pack("<I", 600_000)
            elif opcode == 0x0B:  # GET_BATTERY_LEVEL
                payload = struct.pack("<H", 8100)
            elif opcode in (0x03, 0x0C, 0x08):  # PLAY_TONE, STOP_SOUND, RESET_INPUT_SCALED
                pass
            elif opcode == 0x88:  # GET_FIRMWARE_VERSION: protocol 1.124, firmware 1.31
                payload = bytes((124, 1, 31, 1))
            elif opcode == 0x9B:  # GET_DEVICE_INFO
                name = self.name.encode("ascii")[:14]
                payload = (name + b"\0" * 15)[:15] + bytes((0x00, 0x16, 0x53, 0x0A, 0x0B, 0x0C, 0))
                payload += bytes((0, 0, 0, 0)) + struct.pack("<I", 60_000)
        return bytes((0x02, opcode, status)) + payload
