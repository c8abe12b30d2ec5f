"""``gridnav run`` of a fleet: robot-robot contacts counted from the world's truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from common.mapfile import load_map
from common.messages import SimTruth
from services.mission.fleet_run import FleetRun

REPO = Path(__file__).resolve().parents[2]


def test_contacts_come_from_the_bodies_true_positions(tmp_path: Path) -> None:
    spec = load_map(REPO / "config/maps/fleet_corridor.yaml")
    args = argparse.Namespace(map="fleet.yaml", backend="sim", speed=4.0, ns="",
                              out=str(tmp_path), seed=None, draw=False, no_draw=True, serve=None)
    run = FleetRun(args, spec)

    def at(name: str, x_m: float) -> None:
        run._on_truth(name, SimTruth(t_s=0.0, x_m=x_m, y_m=0.15, yaw_rad=0.0).encode())

    at("ada", 0.15)
    at("bob", 0.45)                  # a cell apart: no contact
    at("bob", 0.28)                  # 13 cm: the bodies (15 cm across) touch
    at("ada", 0.16)                  # still touching: the same contact
    at("bob", 0.45)
    at("bob", 0.20)                  # again: a second one
    run._on_truth("bob", b"junk")    # a bad message changes nothing
    assert [c["robots"] for c in run.contacts] == [["ada", "bob"], ["ada", "bob"]]
