"""The robot config file: ports, geometry, gears and signs, thresholds of a real NXT.

A contract shared by the robot role (which drives the brick) and the virtual
brick (which plays one). Every key is optional (``config/robot.yaml`` shows
the defaults); a bad config gets the same one-line errors as map files.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.errors import RobotConfigError
from common.validate import FieldValidator, load_yaml_mapping, read_file

MOTOR_PORTS = ("A", "B", "C")
LIGHT_COUNT_PCT = 45.0  # the NXT firmware's dark/bright threshold for a light sensor [%]
SENSOR_PORTS = (1, 2, 3, 4)
EDGE_PROGRAM = ("auto", "on", "off")  # brick.edge_program: where the brick program runs

# The file's sections and the RobotConfig fields each holds (defaults: the dataclass's).
_SECTIONS: dict[str, tuple[str, ...]] = {
    "ports": ("left_wheel", "right_wheel", "sonar_mount", "light", "ultrasonic"),
    "geometry": ("wheel_radius_m", "axle_track_m", "light_offset_m"),
    "gears": ("wheel_ratio", "mount_ratio", "left_sign", "right_sign", "mount_sign"),
    "thresholds": ("line_level", "cone_distance_cm", "line_count"),
    "polling": ("tacho_hz",),
    "mount": ("mount_spring_hz", "mount_damping", "mount_arm_m"),
    "brick": ("edge_program",),
}
_RANGES = {"wheel_radius_m": (0.005, 0.2), "axle_track_m": (0.03, 0.5),
           "light_offset_m": (0.0, 0.3), "wheel_ratio": (0.05, 50.0),
           "mount_ratio": (0.05, 50.0), "line_level": (1, 99), "cone_distance_cm": (5, 250),
           "tacho_hz": (1.0, 100.0), "mount_spring_hz": (0.5, 50.0), "mount_damping": (0.02, 0.9),
           "mount_arm_m": (0.005, 10.0)}


@dataclass(frozen=True)
class RobotConfig:
    left_wheel: str = "B"
    right_wheel: str = "C"
    sonar_mount: str = "A"
    light: int = 3
    ultrasonic: int = 4
    wheel_radius_m: float = 0.028
    axle_track_m: float = 0.12
    light_offset_m: float = 0.07
    wheel_ratio: float = 1.0
    mount_ratio: float = 1.0
    left_sign: int = 1
    right_sign: int = 1
    mount_sign: int = 1
    line_level: int = 48
    cone_distance_cm: int = 40
    # The brick's firmware counts the light's changes across its own fixed threshold (45 % of
    # the range, LIGHT_COUNT_PCT), so a line crossed between two readings is known; only where
    # the arena's green and white lie either side of it (gridnav calibrate checks).
    line_count: bool = True
    tacho_hz: float = 50.0
    mount_spring_hz: float = 3.0
    mount_damping: float = 0.12
    mount_arm_m: float = 0.1
    # The host downloads and runs a program on the brick that notes each crossing of a line
    # with the wheels' counts then (common/brick_program): a slow link's crossings exact.
    # One of EDGE_PROGRAM: "auto" runs it where the link's round trip is slow (Bluetooth).
    edge_program: str = "auto"
    path: str = field(default="<defaults>", compare=False)

    def geometry(self) -> dict[str, float]:
        """The body's measurements (the sonar head's ringing too), as the simulator's and the
        primitives' parameters name them."""
        return {"wheel_radius_m": self.wheel_radius_m, "axle_track_m": self.axle_track_m,
                "light_offset_m": self.light_offset_m, "mount_spring_hz": self.mount_spring_hz,
                "mount_damping": self.mount_damping, "mount_arm_m": self.mount_arm_m}


class _RobotConfigValidator(FieldValidator):
    error = RobotConfigError

    def config(self, doc: dict) -> RobotConfig:
        self.check_keys(None, doc, tuple(_SECTIONS), ())
        defaults = RobotConfig()
        values: dict[str, Any] = {}
        for section, keys in _SECTIONS.items():
            body = self.mapping(section, doc.get(section) or {})
            self.check_keys(section, body, keys, ())
            for key in keys:
                values[key] = self.value(f"{section}.{key}", key,
                                         body.get(key, getattr(defaults, key)))
        motors = [values["left_wheel"], values["right_wheel"], values["sonar_mount"]]
        if len(set(motors)) != 3:
            raise self.fail("ports", f"the three motors need three ports, got {motors}")
        if values["light"] == values["ultrasonic"]:
            raise self.fail("ports", "the light and ultrasonic sensors share a port")
        return RobotConfig(**values, path=self.path)

    def value(self, name: str, key: str, raw: Any) -> Any:
        if key in ("left_wheel", "right_wheel", "sonar_mount"):
            if not isinstance(raw, str) or raw.upper() not in MOTOR_PORTS:
                raise self.fail(name, f"must be a motor port A, B or C, got {raw!r}")
            return raw.upper()
        if key in ("light", "ultrasonic"):
            port = self.integer(name, raw)
            if port not in SENSOR_PORTS:
                raise self.fail(name, f"must be a sensor port 1-4, got {port}")
            return port
        if key == "line_count":
            return self.flag(name, raw)
        if key == "edge_program":  # true and false (YAML's on, off, 1, 0 too): "on", "off"
            if isinstance(raw, int) and raw in (0, 1):
                return "on" if raw else "off"
            if raw not in EDGE_PROGRAM:
                raise self.fail(name, f"must be auto, true or false, got {raw!r}")
            return raw
        if key.endswith("_sign"):
            sign = self.integer(name, raw)
            if sign not in (1, -1):
                raise self.fail(name, f"must be 1 or -1, got {sign}")
            return sign
        integer = key in ("line_level", "cone_distance_cm")
        number = self.integer(name, raw) if integer else self.number(name, raw)
        low, high = _RANGES[key]
        if not low <= number <= high:
            raise self.fail(name, f"must be between {low} and {high}, got {number}")
        return number


def load_robot_config(path: str | Path | None) -> RobotConfig:
    """The config at ``path`` (None: the defaults); RobotConfigError with one line."""
    if path is None:
        return RobotConfig()
    doc = load_yaml_mapping(read_file(path, RobotConfigError), str(path), RobotConfigError,
                            "robot configs")
    return _RobotConfigValidator(str(path)).config(doc)


def write_thresholds(path: str | Path, line_level: int, cone_distance_cm: int,
                     line_count: bool = True) -> None:
    """Set the thresholds in a config file, keeping its comments and layout."""
    p = Path(path)
    text = p.read_text() if p.exists() else Path(__file__).resolve().parents[1].joinpath(
        "config", "robot.yaml").read_text()
    for key, value in (("line_level", line_level), ("cone_distance_cm", cone_distance_cm),
                       ("line_count", "true" if line_count else "false")):
        pattern = re.compile(rf"^(\s*{key}:\s*)[^\s#]+", re.M)
        if pattern.search(text):
            text = pattern.sub(rf"\g<1>{value}", text, count=1)
        elif re.search(r"^thresholds:\s*$", text, re.M):
            text = re.sub(r"^(thresholds:\s*)$", rf"\1\n  {key}: {value}", text, count=1, flags=re.M)
        else:
            text += f"\nthresholds:\n  {key}: {value}\n"
    p.write_text(text)
    load_robot_config(p)  # what was written reads back
