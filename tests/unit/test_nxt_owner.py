"""The NXT backend's owner thread, without a brick: what goes out while it waits for replies."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from common.procs import wait_for
from common.robot_config import RobotConfig
from services.robot.nxt_backend import NxtHardware, _ready


class _Sock:
    """nxt-python's socket as the owner reads it: ``recv()`` takes what came, the socket is
    its ``_sock``."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock

    def recv(self) -> bytes:
        return self._sock.recv(1024)


class _Brick:
    """What the owner's motor commands reach: each SET_OUTPUT_STATE, with when it was sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[float, int, int]] = []  # when, power, tacho limit

    def set_output_state(self, port, power, mode, regulation, turn_ratio, run_state,
                         tacho_limit) -> None:
        self.sent.append((time.monotonic(), power, tacho_limit))


class _Motor:
    def brake(self) -> None:
        pass

    def run(self, power: int) -> None:
        pass


def test_a_move_asked_while_the_owner_waits_for_replies_goes_out_before_they_come() -> None:
    """Over Bluetooth the owner waits ~0.1 s for each batch's replies, and a late one a
    quarter of a second more: a move asked meanwhile went out only after them (~40 ms at the
    median), and the brick ended a sweep's pass, or a run at its line, late."""
    ours, brick_end = socket.socketpair()
    hw = NxtHardware(lambda: None, RobotConfig(), pipelined=True)  # never opened
    brick = _Brick()
    hw._parts = {"brick": brick, "motors": [_Motor(), _Motor(), _Motor()],
                 "ready": _ready(_Sock(ours))}
    hw._sent = [0, 0, 0]
    replied: list[float] = []

    def the_brick() -> None:
        hw.move_wheels(90.0, -90.0, 20)
        try:
            wait_for(lambda: len(brick.sent) == 2, 2.0, 0.002, what="the move sent")
        finally:  # the reply comes anyway: the owner is not left waiting
            replied.append(time.monotonic())
            brick_end.sendall(b"\x02\x06\x00")

    helper = threading.Thread(target=the_brick)
    try:
        helper.start()
        hw._more(_Sock(ours))  # as the owner waits for a reply
        assert hw._rx == b"\x02\x06\x00"
        assert [(power, limit) for _, power, limit in brick.sent] == [(20, 90), (-20, 90)]
        assert max(t for t, _, _ in brick.sent) < replied[0]
        assert hw.command_delay_s() == pytest.approx(0.0, abs=0.05)  # the owner's wait, no link
    finally:
        helper.join(5)
        ours.close()
        brick_end.close()
