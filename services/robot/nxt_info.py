"""``gridnav nxt-info``: what a user runs first with a real brick.

It looks for bricks over the backends asked for and, for each one found,
prints its name, firmware, battery, what answers on each port, and the
round trip the link gives; where a backend fails, one line says why and
what to do (no libusb, no permission on the USB device, Bluetooth not
paired, PyBluez missing, no serial device, nothing listening).
"""

from __future__ import annotations

import errno
import statistics
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from common.robot_config import RobotConfig

ROUND_TRIPS = 20         # requests timed for the round trip
LOW_BATTERY_MV = 6500    # six AA cells, nearly flat: motors weaken, readings sag


@dataclass
class BrickInfo:
    name: str
    address: str
    firmware: str
    battery_mv: int
    round_trip_ms: tuple[float, float, float]   # min, median, max
    ports: dict[str, str] = field(default_factory=dict)
    together: str = ""  # how it answers requests sent back to back
    program: str = ""   # whether the robot will run the brick program on it, and why

    def lines(self) -> list[str]:
        lo, med, hi = self.round_trip_ms
        out = [f"brick {self.name!r} ({self.address}): firmware {self.firmware}, battery "
               f"{self.battery_mv / 1000:.2f} V"
               + (" (low: fresh batteries, or the motors and sensors sag)"
                  if self.battery_mv < LOW_BATTERY_MV else ""),
               f"  round trip: median {med:.1f} ms (min {lo:.1f}, max {hi:.1f}) over "
               f"{ROUND_TRIPS} requests" + _link_hint(med)]
        out += [f"  {port}: {what}" for port, what in self.ports.items()]
        if self.together:
            out.append(f"  requests sent together: {self.together}")
        if self.program:
            out.append(f"  brick program: {self.program}")
        return out


def _link_hint(median_ms: float) -> str:
    if median_ms > 60:
        return ": a Bluetooth-like link (the robot reads as fast as it allows)"
    if median_ms > 5:
        return ": a USB-like link"
    return ""


def hint_for(backend: str, exc: BaseException) -> str:
    """One line saying what an error from ``backend`` means and what to do about it."""
    text = f"{type(exc).__name__}: {exc}"
    name = type(exc).__name__
    if name == "NoBackendError":
        return ("usb: no libusb on this machine: install it (Debian, Ubuntu: sudo apt install "
                "libusb-1.0-0)")
    if name == "USBError" and (getattr(exc, "errno", None) == errno.EACCES
                               or "Access denied" in str(exc)):
        return ("usb: no permission to open the brick: add the udev rule for vendor 0694, "
                "product 0002 (docs/nxt-hardware.md), then replug it")
    if backend == "bluetooth" and isinstance(exc, ImportError):
        return ("bluetooth: PyBluez is not installed: pip install pybluez, or pair the brick, "
                "bind a serial device (sudo rfcomm bind /dev/rfcomm0 ADDR 1) and use "
                "--nxt-devfile /dev/rfcomm0")
    if backend == "bluetooth":
        return (f"bluetooth: {text}: is the brick paired and in range? Pair it once "
                "(bluetoothctl, scan on, pair ADDR, PIN 1234), then --nxt-host ADDR")
    if backend == "devfile" and isinstance(exc, FileNotFoundError):
        return (f"devfile: {exc.filename or 'the device'} does not exist: bind it first "
                "(sudo rfcomm bind /dev/rfcomm0 ADDR 1)")
    if backend == "devfile" and isinstance(exc, PermissionError):
        return (f"devfile: no permission on {exc.filename or 'the device'}: add yourself to "
                "the dialout group (sudo usermod -aG dialout $USER), then log in again")
    if backend == "socket" and isinstance(exc, (ConnectionRefusedError, OSError)):
        return (f"socket: {text}: nothing answers there; start nxt-server beside the brick "
                "(or gridnav virtual-brick)")
    return f"{backend}: {text}"


def probe(brick: Any, config: RobotConfig) -> BrickInfo:
    """What ``brick`` (an nxt-python Brick) says about itself and its ports."""
    import nxt.motor
    import nxt.sensor
    import nxt.sensor.generic

    from services.robot.nxt_backend import round_trips

    name, address, _signal, free_flash = brick.get_device_info()
    (pmaj, pmin), (fmaj, fmin) = brick.get_firmware_version()
    battery = brick.get_battery_level()
    trips = [1e3 * t for t in round_trips(brick, ROUND_TRIPS)]
    info = BrickInfo(name=name, address=address, firmware=f"{fmaj}.{fmin:02d} (protocol "
                     f"{pmaj}.{pmin})", battery_mv=battery,
                     round_trip_ms=(min(trips), statistics.median(trips), max(trips)))
    roles = {config.left_wheel: "left wheel", config.right_wheel: "right wheel",
             config.sonar_mount: "sonar mount"}
    for port in ("A", "B", "C"):
        tacho = brick.get_motor(nxt.motor.Port[port]).get_tacho().rotation_count
        info.ports[f"motor {port}"] = f"tacho {tacho} deg (the config's {roles[port]})"
    for number in (1, 2, 3, 4):
        port = nxt.sensor.Port(number - 1)
        what = _ultrasonic(nxt.sensor.generic.Ultrasonic, brick, port)
        if what is None and number == config.light:
            what = _light(nxt.sensor.generic.Light, brick, port)
        expected = ("the config's ultrasonic" if number == config.ultrasonic else
                    "the config's light sensor" if number == config.light else "unused")
        info.ports[f"sensor {number}"] = f"{what or 'nothing answers'} ({expected})"
    info.together = _together(brick)
    info.program = _program(brick, config, min(trips) / 1e3, free_flash)
    return info


def _program(brick: Any, config: RobotConfig, round_trip_s: float, free_flash: int) -> str:
    """Will the robot role run gridnav's program on this brick (``brick.edge_program``), is it
    there already, and is there room for it? Nothing is written to the brick."""
    from common import brick_program
    from services.robot.nxt_backend import has_program, program_wanted

    setting = config.edge_program
    if not program_wanted(setting, round_trip_s):
        why = "brick.edge_program is false" if setting == "off" else \
            f"round trip {round_trip_s * 1e3:.0f} ms: not needed on a link this quick"
        return f"not run ({why})"
    if has_program(brick):
        return f"will run ({brick_program.NAME} is on the brick)"
    size = brick_program.EXECUTABLE.stat().st_size
    if size > free_flash:
        return (f"not run: no room for {brick_program.NAME} ({size} bytes, {free_flash} free): "
                f"delete a program on the brick (My Files), or crossings are placed by the "
                f"light's readings, slower")
    return f"will run (downloaded as the robot connects: {size} bytes, {free_flash} free)"


def _together(brick: Any) -> str:
    """Does the brick answer the three motors' requests sent back to back, in turn? The robot
    batches its reads where it does (checked again as the robot role connects). Last of the
    probe: a reply that never came would leave the link out of step."""
    from services.robot.nxt_backend import batchable, answers_in_turn

    if not batchable(brick):
        return "not tried (this nxt-python Brick has no socket to send them on)"
    try:
        _first, took = answers_in_turn(brick, [0, 1, 2])
    except Exception as exc:  # out of turn, or a reply that never came
        return (f"not answered in turn ({type(exc).__name__}: {exc}): the robot asks one "
                f"request at a time")
    return f"answered in turn, all three in {took * 1e3:.1f} ms: the robot batches its reads"


def _ultrasonic(cls: Callable, brick: Any, port: Any) -> str | None:
    """The ultrasonic sensor's identity over I2C, or None if nothing answers there."""
    try:
        sensor = cls(brick, port, check_compatible=False)
        info = sensor.get_sensor_info()
        distance = sensor.get_distance()
    except Exception:  # an analog port, an empty one: no I2C device answers
        return None
    if not info.product_id.startswith("LEGO"):
        return None
    return (f"ultrasonic ({info.product_id.strip()} {info.sensor_type.strip()} "
            f"{info.version.strip()}), reads {distance} cm")


def _light(cls: Callable, brick: Any, port: Any) -> str | None:
    try:
        level = cls(brick, port).get_lightness() / 10.23
    except Exception:
        return None
    return f"light sensor, reads {level:.0f} %"


def find_bricks(backends: list[str], find: Callable[..., Iterator[Any]],
                **filters: Any) -> tuple[list[Any], list[str]]:
    """Bricks found over each backend (``find`` is ``nxt.locator.find``), and a hint per failure."""
    import importlib

    bricks, hints = [], []
    for backend in backends:
        try:
            if backend == "bluetooth":
                importlib.import_module("bluetooth")  # PyBluez: nxt-python skips the backend without it
            found = list(find(find_all=True, backends=[backend], config=None, **filters))
        except Exception as exc:  # each backend fails in its own way: say how, go on
            hints.append(hint_for(backend, exc))
            continue
        if not found:
            hints.append(f"{backend}: no brick found" + {
                "usb": " (is it on and plugged in? lsusb shows 0694:0002)",
                "bluetooth": " (is it on, paired and in range? --nxt-host ADDR skips the search)",
                "devfile": " (no /dev/rfcomm*: bind one, sudo rfcomm bind /dev/rfcomm0 ADDR 1)",
                "socket": " (does nxt-server, or gridnav virtual-brick, listen there?)",
            }.get(backend, ""))
        bricks += found
    return bricks, hints
