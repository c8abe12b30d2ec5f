"""The robot role: owns the hardware (or the simulator), runs the primitives, serves ``nav/cmd``.

One thread owns the hardware and runs a fixed control period (20 ms): it
handles what arrived on the bus, advances the running primitive by one
period, lets the period pass on the hardware, and publishes telemetry.

Inputs:
- ``nav/cmd`` (queryable): rotate, advance, center, scan, stop. One at a
  time: a second gets ``busy``; ``stop`` cancels the running one at once.
- liveliness of ``alive/navigation``: when that token goes (the navigation
  role died or lost its link), the running command is cancelled at once.
- ``nxt/cmd_vel`` (CmdVel): teleop; the wheels stop after 0.5 s without one
  (as ros2_control's ``cmd_vel_timeout``). Teleop overrides autonomy (the
  twist_mux pattern): a cmd_vel while a command runs stops that command (its
  reply: ``teleop``), and commands that arrive while teleop drives wait; when
  it ends the robot re-localises (the cell its odometry puts it in, re-centred
  and squared on the lines) before the next command. A robot of a fleet
  ignores cmd_vel while a command runs (the coordinator holds its cells).
- ``nxt/angle`` (Angle): the sonar mount's target, while no scan runs.

Outputs: ``nxt/odom``, ``nxt/sonar``, ``nxt/light``, ``nxt/joint_states``,
``nxt/status``, and with the simulator ``sim/clock`` and ``sim/truth``;
liveliness token ``alive/robot`` once the hardware is open. With
``odometry_path`` the odometry calibration starts from that file, and what it
learnt is written back when the role closes (``services.robot.odometry_file``).

Time: with the simulator, ``speed`` X > 0 runs simulated time at X times the
wall clock; ``speed`` 0 runs as fast as possible while a command, teleop or
an angle message's turn of the sonar mount is active, and stops time while
nothing is (a mount still turning back ahead after a command's look aside
turns on in the next command's periods), so that a mission's simulated
time, and with the same seed its whole course, does not depend on how fast
the processes talk. Telemetry goes out at fixed rates of the robot's time,
but never faster than a wall-clock cap, so a fast simulation does not flood
the network.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

from common.bus import Bus, Inbox, Request, answer
from common.cells import in_bounds
from common.errors import MessageError
from common.keys import Keys
from common.logs import RateLimitedWarning
from common.rates import Throttle, TruthPacer
from common.messages import (MAX_ANGULAR_RADPS, MAX_LINEAR_MPS, Angle, CmdVel, ControlReply,
                             JointStates, Light, NavError, NavOp, NavReply, NavRequest, Odom,
                             RobotStatus, SimCone, SimClock, Sonar, control_reply)
from common.simworld import Simulator
from services.robot import odometry_file
from services.robot.dispatch import primitive_for, refusal, reply_to
from services.robot.drive import DriveLoop
from services.robot.hardware import Hardware
from services.robot.nxt_backend import BrickLost
from services.robot.primitives import Motion, Outcome, Step

logger = logging.getLogger(__name__)

CMD_VEL_TIMEOUT_S = 0.5


class RobotRole:
    """Serves ``motion``'s primitives on ``hw`` over the bus; ``simulator`` publishes its truth."""

    def __init__(self, bus: Bus, keys: Keys, hw: Hardware, motion: Motion, speed: float = 0.0,
                 simulator: Simulator | None = None, backend: str = "sim",
                 odom_rate_hz: float = 20.0, odometry_path: Path | None = None) -> None:
        self.bus, self.keys, self.hw, self.motion = bus, keys, hw, motion
        # The odometry calibration an earlier session learnt, and where this one's goes.
        self.odometry_path = odometry_path
        if odometry_path is not None:
            odometry_file.restore(motion, odometry_path)
        self.speed = speed
        self.sim = simulator
        self.backend = backend
        self.drive = DriveLoop(motion)
        self.inbox = Inbox()
        self.warn = RateLimitedWarning(logger)
        self._running: tuple[NavRequest, Request] | None = None  # the command the drive runs
        self._waiting: list[Request] = []  # re-sent requests for the running command's id
        self._results: OrderedDict[Any, NavReply] = OrderedDict()  # recent outcomes by id
        self._recenter = False  # an advance was cut short: back to the cell's middle first
        self._cmd_vel: CmdVel | None = None
        self._cmd_vel_t = -math.inf
        self._teleop = False
        self._mount_asked = False  # an angle message turns the mount (not a primitive)
        self._teleop_held: list[Request] = []  # commands that came while teleop drove
        self._relocalise = False  # teleop drove: re-localise before the next command
        self.commands_done = 0
        self._lines_missed = 0  # motion.lines_missed, as last logged
        self.bad_messages = 0
        self._joints_last: tuple[float, tuple[float, float, float]] | None = None
        self._token: object | None = None  # alive/robot, once the hardware is open
        self._truth = TruthPacer()
        self.navigation_up = False  # this robot's navigation role holds alive/navigation
        self.navigation_seen = False  # it has, once
        # A host that steps several robots on one clock (services.robot.arena_host) holds a
        # finished command's reply until it releases it (:meth:`release`), one robot at a time.
        self.hold_replies = False
        self._held: list[tuple[Request, NavReply]] = []
        self._throttles = {
            "odom": Throttle(1.0 / odom_rate_hz, 0.02),
            "sensors": Throttle(0.1, 0.05),
            "clock": Throttle(0.0, 0.01),
            "status": Throttle(0.5, 0.1),
        }
        bus.subscribe(keys.cmd_vel, lambda _k, p: self.inbox.post("cmd_vel", p))
        bus.subscribe(keys.angle, lambda _k, p: self.inbox.post("angle", p))
        bus.queryable(keys.nav_cmd, lambda req: self.inbox.post("cmd", req))
        bus.queryable(keys.sim_cone, lambda req: self.inbox.post("cone", req))
        # A navigation role that dies mid-command must not leave the robot driving.
        bus.watch_alive(keys.alive("navigation"), lambda _k, up: self.inbox.post("navigation", up))

    # --- the loop ------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> int:
        if not self.open(stop):
            return 0
        wall0, t0 = time.monotonic(), self.hw.now()
        try:
            while not stop.is_set():
                self.take_inputs()
                if self.speed == 0 and not self.active():
                    # As fast as possible, and nothing to do: time stands still
                    # until a command arrives, so a mission's simulated time
                    # does not depend on how fast its processes talk.
                    self.publish()
                    self._wait_inbox(0.05)
                    continue
                self.step()
                if self.speed > 0:
                    ahead = wall0 + (self.hw.now() - t0) / self.speed - time.monotonic()
                    if ahead > 0:
                        self._wait_inbox(ahead)
        finally:
            self.shut_down()
        return 0

    def open(self, stop: threading.Event) -> bool:
        """Open the hardware and declare ``alive/robot``; False if ``stop`` came first."""
        self.hw.open(stop)
        if stop.is_set():
            return False
        self._token = self.bus.liveliness_token(self.keys.alive("robot"))
        logger.info("robot %s: %s backend, cell %s facing %s, speed %s", self.keys.robot or "-",
                    self.backend, self.motion.cell, self.motion.heading.value,
                    "as fast as possible" if self.speed == 0 else f"{self.speed}x")
        return True

    def take_inputs(self) -> None:
        """Handle whatever arrived on the bus."""
        for kind, item in self.inbox.drain():
            self.handle(kind, item)

    def step(self) -> None:
        """One control period: the running primitive, the hardware's period, telemetry."""
        self._control()
        try:
            self.drive.period()
        except BrickLost as exc:
            self._brick_lost(str(exc))
            return
        self.publish()

    def shut_down(self) -> None:
        """Stop the motors; a command still running ends ``stopped``."""
        self.hw.stop_all()
        if self._running is not None:
            self.drive.cancel()
            self._finish(refusal(NavError.STOPPED, "the robot role stopped"))
        for req in self._teleop_held:
            self._reply(req, refusal(NavError.STOPPED, "the robot role stopped"), None)
        self._teleop_held.clear()
        self.release()

    def _brick_lost(self, why: str) -> None:
        """The hardware is gone: the running command ends now; new ones wait for it."""
        if self._running is not None:
            self.drive.cancel()
            self._finish(refusal(NavError.FAULT, why))
        self._teleop = False
        self.warn.warn("link", "%s", why)
        self.publish(force=True)

    def active(self) -> bool:
        """Something is moving or about to: a command, teleop, the sonar mount turned by an
        angle message (or, at ``speed`` > 0, by the last command: after a look aside it
        turns back ahead while the navigation decides).

        At ``speed`` 0 such a return goes on in the next command's periods instead: how
        far it got between two commands had hung on how soon the next came (a mission
        run twice for its seed on a loaded machine took 88.3 and 89.0 s)."""
        m = self.motion
        mount_moving = m.mount_active and \
            abs(m.mount_target_rad - m.mount_rad) > m.params.mount_tol_rad
        if not mount_moving:
            self._mount_asked = False
        elif self.speed == 0 and not self._mount_asked:
            mount_moving = False
        return self._running is not None or self._teleop or mount_moving

    def _wait_inbox(self, timeout_s: float) -> None:
        item = self.inbox.get(min(timeout_s, 0.5))
        if item is not None:
            self.handle(*item)

    def _control(self) -> None:
        if self._running is not None:
            outcome = self.drive.advance()
            if outcome is not None:
                self._finish(outcome)
            return
        if self._teleop:
            if self.hw.now() - self._cmd_vel_t > CMD_VEL_TIMEOUT_S:
                self.hw.set_wheel_power(0, 0)
                self._teleop = False
                logger.info("no cmd_vel for %.1f s: wheels stopped", CMD_VEL_TIMEOUT_S)
                held, self._teleop_held = self._teleop_held, []
                for req in held:  # the first runs (re-localised first), a retry joins it
                    self.on_command(req)
            elif self._cmd_vel is not None:
                self.hw.set_wheel_power(*self._wheel_powers(self._cmd_vel))

    def _wheel_powers(self, cmd: CmdVel) -> tuple[int, int]:
        p = self.motion.params
        half = cmd.angular_radps * p.axle_track_m / 2.0
        top = 17.8 * p.wheel_radius_m  # wheel speed at full power [m/s]
        left, right = (cmd.linear_mps - half) / top, (cmd.linear_mps + half) / top
        scale = max(1.0, abs(left), abs(right))
        return int(round(100 * left / scale)), int(round(100 * right / scale))

    # --- inputs ---------------------------------------------------------------------------

    def handle(self, kind: str, item: Any) -> None:
        if kind == "navigation":
            self.navigation_up = bool(item)
            self.navigation_seen = self.navigation_seen or self.navigation_up
            if item:
                logger.info("the navigation role is here")
            elif self._running is None:
                logger.warning("the navigation role is gone (the robot was idle)")
            else:
                logger.warning("the navigation role is gone: %s stopped", self._running[0].op.value)
                self._recenter = self._running[0].op is NavOp.ADVANCE
                self.drive.cancel()
                self._finish(refusal(NavError.NAVIGATION_GONE, "the navigation role is gone"))
            return
        try:
            if kind == "cmd":
                self.on_command(item)
            elif kind == "cone":
                self.on_cone(item)
            elif kind == "cmd_vel":
                self.on_cmd_vel(CmdVel.decode(item))
            elif kind == "angle":
                self.on_angle(Angle.decode(item))
        except MessageError as exc:
            self.bad_messages += 1
            self.warn.warn(kind, "dropped a bad %s message: %s", kind, exc)

    def on_cone(self, req: Request) -> None:
        """An operator's cone put in or taken out of the simulated arena."""
        answer(req, lambda p: control_reply(p, SimCone, self._cone))

    def _cone(self, msg: SimCone) -> ControlReply:
        """Refused on a brick, outside the arena, and on the cell the robot is in."""
        sim = self.sim
        if sim is None:
            return ControlReply(accepted=False, reason="real_hardware",
                                detail="a real arena's cones are placed by hand")
        cell = (int(msg.cell[0]), int(msg.cell[1]))
        if not in_bounds(cell, self.motion.rows, self.motion.cols):
            return ControlReply(accepted=False, reason="outside",
                                detail=f"the arena is {self.motion.cols} x {self.motion.rows}")
        c = self.motion.cell_m
        if msg.present and (int(sim.state.x_m // c), int(sim.state.y_m // c)) == cell:
            return ControlReply(accepted=False, reason="robot_there", detail="the robot is there")
        if msg.present:
            sim.cones.add(cell)
        else:
            sim.cones.discard(cell)
        logger.info("a cone %s %s (by %s)", "put in" if msg.present else "taken out of", cell,
                    msg.source or "?")
        return ControlReply(accepted=True)

    def on_command(self, req: Request) -> None:
        try:
            cmd = NavRequest.decode(req.payload or b"")
        except MessageError as exc:
            self.bad_messages += 1
            self.warn.warn("cmd", "refused a bad nav/cmd request: %s", exc)
            self._reply(req, refusal(NavError.BAD_REQUEST, str(exc)), None)
            return
        if cmd.id is not None and cmd.id in self._results:  # a retry of a finished command
            self._answer(req, self._results[cmd.id])
            return
        if cmd.id is not None and self._running is not None and self._running[0].id == cmd.id:
            self._waiting.append(req)  # a retry of the running one: answered when it ends
            return
        if self._teleop and not self.keys.robot:
            self._teleop_held.append(req)  # teleop has the robot: this waits for its end
            return
        if cmd.op is NavOp.STOP and self._running is None and self._relocalise:
            # The navigation's way to learn where teleop left the robot: it re-localises.
            self._relocalise = False
            self.drive.start(self.motion.relocalise())
            self._running = (cmd, req)
            return
        if cmd.op is NavOp.STOP:
            if self._running is not None:
                # An advance cut short: the next command first drives back to the cell's middle.
                self._recenter = self._recenter or self._running[0].op is NavOp.ADVANCE
                self.drive.cancel()  # its finally stops the motors
                self._finish(refusal(NavError.STOPPED, "stopped by request"))
            self.hw.set_wheel_power(0, 0)
            self._teleop = False
            self._reply(req, Outcome(), cmd)
            return
        if self._running is not None:
            self._reply(req, refusal(NavError.BUSY, f"{self._running[0].op.value} is running"), cmd)
            return
        self._teleop = False
        step = primitive_for(self.motion, cmd)
        if self._relocalise:
            self._relocalise = self._recenter = False
            step = _then(self.motion.relocalise(), step)
        elif self._recenter and cmd.op is not NavOp.SCAN:
            self._recenter = False
            step = _then(self.motion.back_to_cell(), step)
        self.drive.start(step)
        self._running = (cmd, req)

    def on_cmd_vel(self, msg: CmdVel) -> None:
        if abs(msg.linear_mps) > MAX_LINEAR_MPS or abs(msg.angular_radps) > MAX_ANGULAR_RADPS:
            raise MessageError(f"cmd_vel out of range: {msg.linear_mps} m/s, "
                               f"{msg.angular_radps} rad/s")
        if self._running is not None:
            if self.keys.robot:  # a fleet's robot: its cells are the coordinator's
                self.warn.warn("cmd_vel_busy", "cmd_vel ignored while %s runs",
                               self._running[0].op.value)
                return
            logger.info("teleop takes over: %s stopped", self._running[0].op.value)
            self.drive.cancel()
            self._finish(refusal(NavError.TELEOP, "teleop took the robot over"))
        self._cmd_vel = msg
        self._cmd_vel_t = self.hw.now()
        self._teleop = True
        self._relocalise = True

    def on_angle(self, msg: Angle) -> None:
        if abs(msg.target_rad) > math.pi + 1e-6:
            raise MessageError(f"angle out of range: {msg.target_rad} rad (the mount turns "
                               "-pi..pi)")
        if self._running is not None and self._running[0].op is NavOp.SCAN:
            return
        self.motion.mount_target_rad = msg.target_rad
        self.motion.mount_active = True
        self._mount_asked = True

    # --- replies and telemetry --------------------------------------------------------

    def _finish(self, outcome: Outcome) -> None:
        assert self._running is not None
        cmd, req = self._running
        self._running = None
        self.hw.set_wheel_power(0, 0)
        self.commands_done += 1
        if self.motion.lines_missed > self._lines_missed:
            logger.warning("%s: a line crossed between two light readings, found again backing "
                           "up (%d so far): the host or the link was late", cmd.op.value,
                           self.motion.lines_missed)
            self._lines_missed = self.motion.lines_missed
        self.publish(force=True)
        body = self._reply(req, outcome, cmd, send=False)
        for waiter in [req] + self._waiting:
            if self.hold_replies:
                self._held.append((waiter, body))
            else:
                self._answer(waiter, body)
        self._waiting.clear()
        if cmd.id is not None:
            self._results[cmd.id] = body
            while len(self._results) > 256:
                self._results.popitem(last=False)

    @property
    def held(self) -> bool:
        """A finished command's reply waits for :meth:`release`."""
        return bool(self._held)

    def release(self) -> None:
        """Send the replies held back."""
        held, self._held = self._held, []
        for req, body in held:
            self._answer(req, body)

    def _answer(self, req: Request, body: NavReply) -> None:
        try:
            req.reply(body.encode())
        finally:
            req.finish()

    def _reply(self, req: Request, outcome: Outcome, cmd: NavRequest | None,
               send: bool = True) -> NavReply:
        body = reply_to(outcome, self.motion, cmd, self.hw.now())
        if send:
            self._answer(req, body)
        if not outcome.ok and outcome.error not in (NavError.BUSY, NavError.BAD_REQUEST):
            logger.warning("%s ended: %s (%s)", cmd.op.value if cmd else "command",
                           outcome.error.value if outcome.error else None, outcome.detail)
        return body

    def publish(self, force: bool = False) -> None:
        """Telemetry that is due; with ``force`` (a command ended, the link changed) the state
        now, put lossless: the robot may stand still, and its state go unrepeated, for long."""
        t = self.hw.now()
        put = self.bus.put
        k = self.keys
        th = self._throttles
        if self.sim is not None and (force or th["clock"].due(t)):
            put(k.sim_clock, SimClock(t_s=t).encode(), force)
        if force or th["odom"].due(t):
            o, e = self.motion.odom, self.motion.est
            put(k.odom, Odom(t_s=t, x_m=o.x_m, y_m=o.y_m, yaw_rad=o.yaw_rad, v_mps=o.v_mps,
                             w_radps=o.w_radps, est=(e.x_m, e.y_m, e.yaw_rad)).encode(), force)
        if th["sensors"].due(t):
            light, sonar = self.hw.last_readings()  # ask for nothing new: the NXT is slow
            if light is not None:
                put(k.light, Light(t_s=t, level=light).encode())
            if sonar is not None:
                put(k.sonar, Sonar(t_s=t, range_cm=sonar, mount_rad=self.motion.mount_rad).encode())
            left, right = self.hw.wheel_tachos_deg()
            pos = (math.radians(left), math.radians(right), self.motion.mount_rad)
            vel = (0.0, 0.0, 0.0)
            if self._joints_last is not None and t > self._joints_last[0]:
                dt = t - self._joints_last[0]
                vel = tuple((a - b) / dt for a, b in zip(pos, self._joints_last[1]))  # type: ignore
            self._joints_last = (t, pos)
            put(k.joint_states, JointStates(t_s=t, names=("left_wheel", "right_wheel", "sonar_mount"),
                                            position_rad=pos, velocity_radps=vel).encode())
        if self.sim is not None:
            send, lossless = self._truth.due(len(self.sim.fault_log), self.sim.cell_entered(), t,
                                             force)
            if send:
                put(k.sim_truth, self.sim.truth().encode(), lossless)
        if force or th["status"].due(t):
            running = self._running[0].op.value if self._running else None
            state = "busy" if running else ("fault" if self.hw.faults() else "idle")
            put(k.robot_status, RobotStatus(
                t_s=t, state=state, cell=self.motion.cell, heading=self.motion.heading.value,
                command=running, commands=self.commands_done, faults=self.hw.faults(),
                heading_fixes=self.motion.squares, lines_missed=self.motion.lines_missed,
                lines_counted=self.motion.lines_counted,
                backend=self.backend,
                link=self.hw.link).encode(), force)

    def close(self) -> None:
        if self.odometry_path is not None:
            try:
                odometry_file.save(self.motion, self.odometry_path)
            except OSError as exc:
                logger.warning("could not save the odometry calibration: %s", exc)
        self.hw.close()
        self.bus.close()


def _then(first: Step, second: Step) -> Step:
    """Run ``first`` to its end, then ``second``; the outcome is ``second``'s."""
    yield from first
    return (yield from second)
