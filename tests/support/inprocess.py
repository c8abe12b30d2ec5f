"""In-process links: the navigator drives a simulator and a grid in this process.

For tests and benchmarks of the mission logic without Zenoh or processes.
The robot side goes through the same wire form, dispatch and primitives as
the robot role, so the replies are what the robot role would send.
"""

from __future__ import annotations

from common.errors import MessageError
from common.cells import Heading
from common.grid_model import GridModel
from common.mapfile import MapSpec
from common.messages import NavError, NavOp, NavReply, NavRequest
from services.robot.dispatch import primitive_for, refusal, reply_to
from services.robot.drive import run
from services.navigation.navigator import Navigator, NavParams, Strategy
from services.robot.primitives import Motion, Outcome


class LocalRobot:
    """A RobotLink over a Motion in this process (commands run to their end at once)."""

    def __init__(self, motion: Motion) -> None:
        self.motion = motion

    def command(self, request: NavRequest) -> NavReply:
        try:
            cmd = NavRequest.decode(request.encode())
        except MessageError as exc:
            return reply_to(refusal(NavError.BAD_REQUEST, str(exc)), self.motion, None,
                            self.motion.hw.now())
        outcome = Outcome() if cmd.op is NavOp.STOP else run(self.motion,
                                                              primitive_for(self.motion, cmd))
        return reply_to(outcome, self.motion, cmd, self.motion.hw.now())


class LocalMap:
    """A MapLink over a GridModel in this process (the owner itself)."""

    def __init__(self, model: GridModel) -> None:
        self.model = model

    def observe(self, cells: list[tuple[int, int, bool]]) -> None:
        self.model.observe(cells)

    def tick(self, count: int = 1) -> None:
        self.model.tick(count)


def local_navigator(motion: Motion, spec: MapSpec, strategy: Strategy = Strategy.FAST,
                    unknown: bool | None = None) -> Navigator:
    """A navigator of ``spec``'s mission over ``motion`` and a grid in this process, facing
    N at the start; ``unknown``: the map's cones unknown (default: as the map file says)."""
    return Navigator(LocalRobot(motion), LocalMap(GridModel.from_spec(spec)), spec.start,
                     spec.goal, Heading.N, spec.unknown_map if unknown is None else unknown,
                     NavParams(strategy=strategy))
