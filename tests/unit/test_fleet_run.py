"""``gridnav run`` of a fleet: robot-robot contacts counted from what the world recorded."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from common.errors import ConfigError
from common.mapfile import load_map
from common.messages import SimTruth
from services.mission.fleet_run import FleetRun

REPO = Path(__file__).resolve().parents[2]


def test_contacts_are_the_worlds_once_a_pair(tmp_path: Path) -> None:
    spec = load_map(REPO / "config/maps/fleet_corridor.yaml")
    args = argparse.Namespace(map="fleet.yaml", backend="sim", speed=0.0, ns="",
                              out=str(tmp_path), seed=None, draw=False, no_draw=True, serve=None)
    run = FleetRun(args, spec)

    def truth(name: str, t_s: float, *faults: str) -> None:
        run._on_truth(name, SimTruth(t_s=t_s, x_m=0.15, y_m=0.15, yaw_rad=0.0,
                                     faults=faults).encode())

    truth("ada", 1.0)
    truth("ada", 2.0, "touched robot bob")                     # a contact
    truth("bob", 2.0, "touched robot ada")                     # the same, as bob saw it
    truth("ada", 2.1, "touched robot bob")                     # nothing new
    truth("ada", 3.0, "touched robot bob", "touched the cone at (3, 1)")  # a cone: not a robot
    truth("ada", 9.0, "touched robot bob", "touched the cone at (3, 1)", "touched robot bob")
    run._on_truth("bob", b"junk")                              # a bad message changes nothing
    assert run.contacts == [{"robots": ["ada", "bob"], "t_s": 2.0},
                            {"robots": ["ada", "bob"], "t_s": 9.0}]


def test_a_fleet_refuses_one_robots_odometry_file(tmp_path: Path) -> None:
    spec = load_map(REPO / "config/maps/fleet_corridor.yaml")
    args = argparse.Namespace(map="fleet.yaml", backend="sim", speed=0.0, ns="",
                              out=str(tmp_path), seed=None, draw=False, no_draw=True, serve=None,
                              odometry=str(tmp_path / "odometry.json"))
    with pytest.raises(ConfigError, match="--odometry"):
        FleetRun(args, spec)
