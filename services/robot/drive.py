"""The drive loop: one primitive at a time on the hardware, one control period per step.

A primitive is a generator that sets motor powers and yields once per
control period. Driving it is always the same three things: run it up to its
next yield, let the period pass on the hardware (``hw.tick``: the simulator
steps its physics, a real brick waits on the wall clock), and sense (the
tachos into odometry, the sonar mount's loop, faults). The robot role does
that in its loop, between handling requests and publishing telemetry;
:func:`run` does it to the end, for tests, benchmarks and in-process runs.
"""

from __future__ import annotations

from services.robot.primitives import Motion, MotionError, Outcome, Step
from common.messages import NavError


class DriveLoop:
    """Runs one primitive at a time on ``motion``'s hardware."""

    def __init__(self, motion: Motion) -> None:
        self.motion = motion
        self._step: Step | None = None

    @property
    def running(self) -> bool:
        return self._step is not None

    def start(self, step: Step) -> None:
        """Take ``step`` as the running primitive (none may be running)."""
        assert self._step is None, "a primitive is already running"
        self._step = step

    def cancel(self) -> None:
        """Close the running primitive: its ``finally`` stops the motors."""
        if self._step is not None:
            self._step.close()
            self._step = None

    def advance(self) -> Outcome | None:
        """Run the primitive up to its next period; its outcome once it has ended."""
        assert self._step is not None
        try:
            next(self._step)
        except StopIteration as done:
            self._step = None
            return done.value
        except MotionError as exc:
            self._step = None
            return Outcome(ok=False, error=exc.code, detail=exc.detail)
        return None

    def period(self) -> None:
        """Let one control period pass on the hardware, then sense."""
        self.motion.hw.tick(self.motion.params.control_period_s)
        self.motion.sense()


def run(motion: Motion, primitive: Step, max_s: float = 600.0) -> Outcome:
    """Drive ``primitive`` to its end on ``motion.hw``; ``timeout`` after ``max_s`` of robot time."""
    loop = DriveLoop(motion)
    loop.start(primitive)
    deadline = motion.hw.now() + max_s
    try:
        while True:
            outcome = loop.advance()
            if outcome is not None:
                return outcome
            loop.period()
            if motion.hw.now() > deadline:
                loop.cancel()
                return Outcome(ok=False, error=NavError.TIMEOUT, detail=f"over {max_s} s")
    finally:
        motion.hw.set_wheel_power(0, 0)
