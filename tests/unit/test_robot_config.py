"""The robot config file: defaults, every value checked, one line per mistake."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.errors import RobotConfigError
from services.cli import main
from common.robot_config import RobotConfig, load_robot_config, write_thresholds

REPO = Path(__file__).resolve().parents[2]


def test_shipped_config_is_the_defaults() -> None:
    assert load_robot_config(REPO / "config/robot.yaml") == RobotConfig()
    assert load_robot_config(None) == RobotConfig()


@pytest.mark.parametrize("text,expected", [
    ("", "auto"), ("brick: {edge_program: auto}\n", "auto"),
    ("brick: {edge_program: true}\n", "on"), ("brick: {edge_program: off}\n", "off"),
    ("brick: {edge_program: 0}\n", "off")])
def test_where_the_brick_program_runs(text: str, expected: str, tmp_path: Path) -> None:
    """``brick.edge_program``: auto by default, or YAML's yes and no in any spelling."""
    path = tmp_path / "robot.yaml"
    path.write_text(text or "ports: {light: 3}\n")
    assert load_robot_config(path).edge_program == expected


@pytest.mark.parametrize("text,expected", [
    ("ports: {left_wheel: D}\n", "ports.left_wheel: must be a motor port A, B or C, got 'D'"),
    ("ports: {light: 5}\n", "ports.light: must be a sensor port 1-4, got 5"),
    ("ports: {left_wheel: A}\n", "ports: the three motors need three ports"),
    ("ports: {ultrasonic: 3}\n", "ports: the light and ultrasonic sensors share a port"),
    ("geometry: {wheel_radius_m: 2}\n", "geometry.wheel_radius_m: must be between 0.005 and 0.2"),
    ("gears: {left_sign: 2}\n", "gears.left_sign: must be 1 or -1, got 2"),
    ("mount: {mount_damping: 1.5}\n", "mount.mount_damping: must be between 0.02 and 0.9"),
    ("thresholds: {line_level: 48.5}\n", "thresholds.line_level: must be an integer, got 48.5"),
    ("thresholds: {line_count: maybe}\n", "thresholds.line_count: must be 0 or 1, got 'maybe'"),
    ("brick: {edge_program: sometimes}\n",
     "brick.edge_program: must be auto, true or false, got 'sometimes'"),
    ("thresholds: {cone_distanc_cm: 40}\n",
     "thresholds.cone_distanc_cm: unknown key (did you mean 'cone_distance_cm'?)"),
    ("port: {}\n", "port: unknown key (did you mean 'ports'?)"),
    ("- 1\n", "the top level must be a mapping"),
    ("", "file is empty"),
])
def test_bad_configs(text: str, expected: str, tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    with pytest.raises(RobotConfigError) as err:
        load_robot_config(path)
    assert str(err.value).startswith(f"{path}: ") and expected in str(err.value)


def test_a_bad_config_is_one_line_and_exit_2(tmp_path: Path, capsys) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text("gears: {mount_sign: 0}\n")
    assert main(["virtual-brick", "--map", str(REPO / "config/mappa.yaml"), "--config",
                 str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"gridnav virtual-brick: {path}: gears.mount_sign: must be 1 or -1, got 0"]


def test_write_thresholds_keeps_comments(tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text((REPO / "config/robot.yaml").read_text())
    write_thresholds(path, 51, 37, line_count=False)
    text = path.read_text()
    assert "line_level: 51" in text and "cone_distance_cm: 37" in text
    assert "# light [%]: white above, green below" in text
    config = load_robot_config(path)
    assert (config.line_level, config.cone_distance_cm, config.line_count) == (51, 37, False)
    fresh = tmp_path / "new.yaml"
    write_thresholds(fresh, 45, 42)  # from the defaults when there is no file yet
    assert load_robot_config(fresh).line_level == 45
