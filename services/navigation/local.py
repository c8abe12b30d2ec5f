"""In-process links: the navigator drives a simulator and a grid in this process.

For tests and benchmarks of the mission logic without Zenoh or processes;
the robot side goes through the same request parsing and primitives as the
robot role, and the replies have the same form.
"""

from __future__ import annotations

import msgpack

from common.errors import MessageError
from services.mapping.grid import GridModel
from services.robot.commands import make_reply, parse_command, start
from services.robot.primitives import Motion, Outcome, run


class LocalRobot:
    """A RobotLink over a Motion in this process (commands run to their end at once)."""

    def __init__(self, motion: Motion) -> None:
        self.motion = motion

    def command(self, request: dict) -> dict:
        try:
            cmd = parse_command(msgpack.packb(request))
        except MessageError as exc:
            return make_reply(Outcome(ok=False, error="bad_request", detail=str(exc)),
                              self.motion, None, self.motion.hw.now())
        if cmd.op == "stop":
            outcome = Outcome()
        else:
            outcome = run(self.motion, start(self.motion, cmd))
        return make_reply(outcome, self.motion, cmd, self.motion.hw.now())


class LocalMap:
    """A MapLink over a GridModel in this process (the owner itself)."""

    def __init__(self, model: GridModel) -> None:
        self.model = model

    def observe(self, cells: list[tuple[int, int, bool]]) -> None:
        self.model.observe(cells)

    def tick(self, count: int = 1) -> None:
        self.model.tick(count)
