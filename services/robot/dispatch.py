"""``nav/cmd`` on the robot's side: a request to the primitive that carries it out, an outcome to a reply.

The contract itself (:class:`common.messages.NavRequest`, ``NavReply``, the
ops and error codes) lives in ``common/messages.py``; this is only how the
robot role maps it onto its :class:`Motion`.
"""

from __future__ import annotations

from common.cells import SEED_SCAN_ORDER
from common.messages import NavError, NavOp, NavReply, NavRequest
from services.robot.primitives import Motion, Outcome, Step


def primitive_for(motion: Motion, request: NavRequest) -> Step:
    """The primitive that carries out ``request`` (any op but stop)."""
    if request.op is NavOp.ROTATE:
        return motion.rotate(request.heading or motion.heading)
    if request.op is NavOp.ADVANCE:
        looks = dict(zip(request.look_at or (), request.directions or ()))
        return motion.advance(to=request.to, guard=request.guard, looks=looks,
                              look_settle_deg=request.settle_deg,
                              look_window_s=request.window_s, final=request.final)
    if request.op is NavOp.WAIT:
        return motion.hold(request.settle_s or 0.0)
    if request.op is NavOp.CENTER:
        return motion.center()
    if request.op is NavOp.SCAN:
        return motion.scan(request.directions or SEED_SCAN_ORDER, request.settle_s,
                           request.window_s, request.settle_deg)
    raise ValueError(f"no primitive for {request.op.value!r}")


def reply_to(outcome: Outcome, motion: Motion, request: NavRequest | None, t_s: float) -> NavReply:
    """The reply for a finished (or refused) command: the outcome and the robot's belief now."""
    return NavReply(ok=outcome.ok, cell=motion.cell, heading=motion.heading, t_s=round(t_s, 4),
                    op=request.op if request is not None else None,
                    id=request.id if request is not None else None,
                    error=outcome.error, detail=outcome.detail, blocked=outcome.blocked,
                    range_cm=outcome.range_cm)


def refusal(error: NavError, detail: str) -> Outcome:
    """The outcome of a command the robot did not start."""
    return Outcome(ok=False, error=error, detail=detail)
