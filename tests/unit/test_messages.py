"""Every schema round-trips; every kind of bad payload raises MessageError."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from common.cells import Heading
from common.errors import MessageError
from common.messages import (SCHEMAS, Angle, CmdVel, ControlReply, FleetGoal, FleetGrant,
                             FleetHold, SimCone, FleetStatus, FleetStep,
                             ForgetTick, GridDelta, GridState, JointStates, Light, NavError,
                             NavGoal, NavGoalReply, NavOp, NavReply, NavRequest, NavStatus,
                             Observation, Odom,
                             RobotStatus, SimClock, SimTruth, Sonar, decode_any)

SAMPLES = [
    Odom(t_s=1.5, x_m=0.3, y_m=-0.6, yaw_rad=1.57, v_mps=0.1, w_radps=-0.2),
    Sonar(t_s=2.0, range_cm=37, mount_rad=3.14),
    Light(t_s=2.0, level=58),
    JointStates(t_s=1.0, names=("left", "right", "mount"), position_rad=(0.0, 1.0, 2.0),
                velocity_radps=(0.5, 0.5, 0.0)),
    CmdVel(linear_mps=0.1, angular_radps=0.0),
    Angle(target_rad=-1.57),
    SimClock(t_s=12.25),
    SimTruth(t_s=1.0, x_m=1.65, y_m=0.75, yaw_rad=0.0, cones=((1, 2), (3, 4)), faults=("touch",)),
    RobotStatus(t_s=2.0, state="busy", cell=(5, 2), heading="E", command="advance", commands=3),
    Observation(cells=((1, 2, True), (2, 2, False)), source="sonar", t_s=3.0),
    ForgetTick(count=2),
    GridDelta(rev=5, base_rev=4, ticks=1, cells=((1, 1, True, 20),), replans=3),
    GridState(rev=1, rows=2, cols=3, start=(0, 0), goal=(2, 1),
              blocked=GridState.pack_mask(np.zeros((2, 3), dtype=bool)), counters=b"",
              field=b"", replans=0),
    NavStatus(state="moving", cell=(1, 2), heading="N", path=((1, 2), (1, 3)), moves=4,
              outcome=None),
    NavRequest(op=NavOp.SCAN, id="nav-7", directions=(Heading.S, Heading.N), settle_s=0.1,
               window_s=0.3),
    NavReply(ok=False, cell=(5, 2), heading=Heading.E, t_s=12.5, op=NavOp.SCAN, id=7,
             error=NavError.NAVIGATION_GONE, detail="the navigation role is gone",
             blocked={Heading.S: False, Heading.N: True}, range_cm={Heading.S: 255, Heading.N: 24}),
    NavGoal(op="go", to=(3, 1), source="ros2"),
    NavGoalReply(accepted=False, goal=(9, 9), reason="outside", detail="the map is 5 x 5"),
    FleetStep(robot="ada", cell=(0, 1)),
    FleetGrant(cell=(1, 1)),
    FleetGoal(robot="ada", to=(2, 0), source="page"),
    FleetHold(hold=True, source="page"),
    SimCone(cell=(3, 1), present=True, source="page"),
    ControlReply(accepted=False, reason="robot_there", detail="the robot is there"),
    FleetStatus(held={"ada": ((0, 0), (1, 0)), "bob": ((3, 1),)}, gone=("cy",)),
]


def test_every_schema_has_a_sample() -> None:
    assert {type(m) for m in SAMPLES} == set(SCHEMAS)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg) -> None:
    data = msg.encode()
    assert type(msg).decode(data) == msg
    assert decode_any(data, *SCHEMAS) == msg
    body = msgpack.unpackb(data)
    assert body["_s"] == msg.SCHEMA and body["_v"] == msg.VERSION


def test_garbage_and_wrong_schemas() -> None:
    for junk in (b"", b"\xc1", b"\x93\x01\x02", bytes(range(40)), b"\xdd\xff\xff\xff\xff"):
        with pytest.raises(MessageError):
            Odom.decode(junk)
    with pytest.raises(MessageError, match="expected schema gridnav.Odom"):
        Odom.decode(Sonar(t_s=0.0, range_cm=1, mount_rad=0.0).encode())
    with pytest.raises(MessageError, match="unexpected schema"):
        decode_any(Light(t_s=0.0, level=1).encode(), GridState, GridDelta)


def _body(msg) -> dict:
    return msgpack.unpackb(msg.encode())


def test_versions_types_and_values() -> None:
    odom = SAMPLES[0]
    newer = _body(odom) | {"_v": 99}
    with pytest.raises(MessageError, match="newer"):
        Odom.decode(msgpack.packb(newer))
    for field, value, why in (("x_m", "far", "expected a number"), ("x_m", True, "expected a number"),
                              ("t_s", math.nan, "not a finite"), ("v_mps", math.inf, "not a finite")):
        with pytest.raises(MessageError, match=why):
            Odom.decode(msgpack.packb(_body(odom) | {field: value}))
    missing = _body(odom)
    del missing["yaw_rad"]
    with pytest.raises(MessageError, match="missing field 'yaw_rad'"):
        Odom.decode(msgpack.packb(missing))
    with pytest.raises(MessageError, match=r"expected 3 items"):
        Observation.decode(msgpack.packb({"_s": "gridnav.Observation", "_v": 1,
                                          "cells": [[1, 2]]}))
    with pytest.raises(MessageError, match="expected a boolean"):
        Observation.decode(msgpack.packb({"_s": "gridnav.Observation", "_v": 1,
                                          "cells": [[1, 2, "yes"]]}))
    # Fields a newer sender adds are ignored.
    assert Odom.decode(msgpack.packb(_body(odom) | {"extra": 1})) == odom


def test_huge_payload_refused_before_decoding() -> None:
    with pytest.raises(MessageError, match="over"):
        Odom.decode(b"\x00" * (65 << 20))


def test_grid_state_guards_its_arrays() -> None:
    state = next(m for m in SAMPLES if isinstance(m, GridState))
    assert not state.blocked_mask().any()
    bad = GridState(**{**state.__dict__, "blocked": b"not zlib"})
    with pytest.raises(MessageError):
        bad.blocked_mask()
    import zlib

    bomb = GridState(**{**state.__dict__, "field": zlib.compress(b"\0" * (50 << 20))})
    with pytest.raises(MessageError, match="expands past"):
        bomb.distance_field()
    with pytest.raises(MessageError):
        GridState.decode(msgpack.packb(_body(state) | {"rows": 0}))


def test_nav_cmd_requests_are_checked() -> None:
    def request(**fields) -> NavRequest:
        return NavRequest.decode(msgpack.packb({"_s": "gridnav.NavRequest", "_v": 1, **fields}))

    assert request(op="rotate", heading="e").heading is Heading.E  # typed by hand: lower case
    assert request(op="advance", guard=True).guard
    assert request(op="scan", settle_deg=6).settle_deg == 6.0
    assert request(op="scan").directions is None  # the robot's default: the seed's S, E, N, W
    assert request(op="advance", to=[6, 4]).to == (6, 4) and request(op="advance").to is None
    assert request(op="advance", final=True).final and not request(op="advance").final
    for fields, why in (({"op": "fly"}, "expected one of rotate, advance"),
                        ({"op": "rotate"}, "rotate needs a heading"),
                        ({"op": "rotate", "heading": "NE"}, "expected one of N, E, S, W"),
                        ({"op": "scan", "directions": []}, "directions"),
                        ({"op": "scan", "directions": ["N"] * 9}, "directions"),
                        ({"op": "scan", "settle_s": -1.0}, "settle_s"),
                        ({"op": "scan", "window_s": 31}, "window_s"),
                        ({"op": "scan", "settle_deg": 0.0}, "settle_deg"),
                        ({"op": "scan", "settle_deg": 90}, "settle_deg"),
                        ({"op": "scan", "settle_deg": 3, "settle_s": 1}, "one or the other"),
                        ({"op": "advance", "to": [6]}, "NavRequest.to"),
                        ({"op": "advance", "to": "far"}, "NavRequest.to"),
                        ({"op": "rotate", "heading": "N", "final": True}, "an advance's"),
                        ({"op": "stop", "id": [1]}, "NavRequest.id"),
                        ({"op": "stop", "id": True}, "NavRequest.id")):
        with pytest.raises(MessageError, match=why):
            request(**fields)


def test_nav_cmd_replies_carry_codes_not_prose() -> None:
    reply = next(m for m in SAMPLES if isinstance(m, NavReply))
    body = _body(reply)
    # On the wire: plain strings a client in any language reads.
    assert body["error"] == "navigation_gone" and body["heading"] == "E"
    assert body["blocked"] == {"S": False, "N": True}
    assert list(NavReply.decode(reply.encode()).blocked) == [Heading.S, Heading.N]  # in order
    with pytest.raises(MessageError, match="expected one of bad_request"):
        NavReply.decode(msgpack.packb(body | {"error": "the navigation role is gone"}))


def test_the_heading_toward_a_cell_in_its_row_or_column() -> None:
    assert Heading.toward((2, 2), (2, 5)) is Heading.N
    assert Heading.toward((2, 2), (0, 2)) is Heading.W
    assert Heading.toward((2, 2), (3, 2)) is Heading.E
    assert Heading.toward((2, 2), (2, 1)) is Heading.S
    assert Heading.toward((2, 2), (2, 2)) is None and Heading.toward((2, 2), (3, 3)) is None
    assert all(Heading.toward((4, 4), h.step((4, 4))) is h for h in Heading)
