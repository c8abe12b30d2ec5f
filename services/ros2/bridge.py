"""The ROS 2 bridge role (``gridnav ros2``): the run as rmw_zenoh topics, teleop and goals back.

It follows everything under the namespace, turns it into ROS 2 samples
(:class:`common.ros2.view.RosView`: ``/map``, ``/odom``, ``/tf``, ...) and
publishes them the way rmw_zenoh does (:mod:`.rmw`): data keys with the type
hash, CDR, the attachment, a liveliness token for the node and for each
publisher and subscription, so ``ros2 topic list`` and rviz2 see a node
``gridnav_bridge``. ``/map`` is transient local (an advanced publisher with a
cache): an rviz2 that starts late still gets it.

The other way, per robot: ``/cmd_vel`` (geometry_msgs/Twist, from
``teleop_twist_keyboard``) goes to ``nxt/cmd_vel``, ``/goal_pose``
(geometry_msgs/PoseStamped, rviz2's "2D Goal Pose") to ``nav/goal`` as the
cell the pose lies in. What does not decode, a Twist beyond the teleop
limits, a goal outside the map: dropped, with a rate-limited warning.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

from common.bus import Bus, Inbox
from common.errors import MessageError
from common.grid_replica import fetch_state
from common.keys import Keys
from common.logs import RateLimitedWarning
from common.messages import (MAX_ANGULAR_RADPS, MAX_LINEAR_MPS, CmdVel, NavGoal, NavGoalReply)
from common.ros2 import types as rt
from common.ros2.view import TOPIC_TYPES, RosSample, RosView, topic_of
from services.ros2 import rmw

logger = logging.getLogger(__name__)

NODE_NAME = "gridnav_bridge"
INBOUND = ("cmd_vel", "goal_pose")
GOAL_TIMEOUT_S = 3.0


class _Publisher:
    """One ROS 2 publisher: its key, GID, sequence numbers and graph token."""

    def __init__(self, bridge: "Ros2Bridge", sample: RosSample) -> None:
        import zenoh
        import zenoh.ext

        session = bridge.ros.session
        self.typename = sample.typename
        self.key = rmw.data_key(bridge.domain, sample.topic, sample.typename)
        self.gid = rmw.new_gid()
        self.sequence = 0
        if sample.latched:
            self.pub = zenoh.ext.declare_advanced_publisher(
                session, self.key, cache=zenoh.ext.CacheConfig(max_samples=1),
                publisher_detection=True)
        else:
            self.pub = session.declare_publisher(self.key)
        qos = rmw.qos_text(transient_local=sample.latched, depth=1 if sample.latched else 10)
        self.token = session.liveliness().declare_token(
            bridge.node.endpoint_token(bridge.entity_id(), "MP", sample.topic, sample.typename,
                                       qos))

    def put(self, msg: Any) -> None:
        self.sequence += 1
        self.pub.put(rt.serialize(msg, self.typename),
                     attachment=rmw.attachment(self.sequence, time.time_ns(), self.gid))

    def undeclare(self) -> None:
        for item in (self.token, self.pub):
            try:
                item.undeclare()
            except Exception:  # the session is going down with it
                pass


class Ros2Bridge:
    """Publishes the run under ``keys`` on ROS 2 ``domain``, topics under ``ros_namespace``."""

    def __init__(self, bus: Bus, keys: Keys, domain: int = 0, ros_namespace: str = "",
                 robots: tuple[str, ...] = (), ros: Bus | None = None) -> None:
        """``bus``: gridnav's session (under ``--ns``); ``ros``: the ROS 2 side's, whose keys
        are not under it (``bus`` itself when it has no namespace)."""
        import zenoh

        self.bus, self.keys, self.domain = bus, keys, domain
        self.ros = ros if ros is not None else bus
        self.ros_namespace = rmw.check_ros_namespace(ros_namespace)
        self.robots = robots or ("",)
        self.node = rmw.Node(domain, str(self.ros.session.zid()), self.ros_namespace, NODE_NAME)
        self.view = RosView(self.ros_namespace, fetch_grid=lambda: fetch_state(bus, keys, 1.0))
        self.warn = RateLimitedWarning(logger)
        self.inbox = Inbox(maxsize=100_000)
        self._entities = 0
        self._publishers: dict[str, _Publisher] = {}
        self._declared: list[Any] = []
        self.published = 0
        self.forwarded = {"cmd_vel": 0, "goal_pose": 0}
        session = self.ros.session
        self._declared.append(session.liveliness().declare_token(self.node.token()))
        bus.subscribe(keys.all_keys, lambda k, p: self.inbox.post("gridnav", (k, p)))
        for robot in self.robots:
            for name in INBOUND:
                topic = topic_of(name, robot, self.ros_namespace)
                typename = TOPIC_TYPES[name]
                # '*' for the hash: a Humble publisher (no hash) is heard too.
                key = rmw.data_key(domain, topic, typename, "*")
                self._declared.append(session.declare_subscriber(
                    key, self._inbound(name, robot), allowed_origin=zenoh.Locality.REMOTE))
                self._declared.append(session.liveliness().declare_token(
                    self.node.endpoint_token(self.entity_id(), "MS", topic, typename,
                                             rmw.qos_text())))
        self._token: object | None = None

    def entity_id(self) -> int:
        self._entities += 1
        return self._entities

    def _inbound(self, name: str, robot: str) -> Any:
        def on_sample(sample: Any) -> None:
            try:
                self.inbox.post(name, (robot, sample.payload.to_bytes()))
            except Exception:  # never take zenoh's thread down
                logger.exception("ROS 2 %s callback failed", name)
        return on_sample

    # --- gridnav -> ROS 2 ------------------------------------------------------------

    def publish(self, full_key: str, payload: bytes) -> None:
        key = self.keys.relative(full_key)
        try:
            samples = self.view.feed(key, payload)
        except (MessageError, ValueError) as exc:
            self.warn.warn("bad_gridnav", "%s: not published on ROS 2: %s", key, exc)
            return
        for sample in samples:
            try:
                pub = self._publishers.get(sample.topic)
                if pub is None:
                    pub = self._publishers[sample.topic] = _Publisher(self, sample)
                    logger.info("publishing %s (%s)", sample.topic, sample.typename)
                pub.put(sample.msg)
                self.published += 1
            except Exception as exc:  # one topic failing must not take the bridge down
                self.warn.warn(f"publish_{sample.topic}", "could not publish %s: %s",
                               sample.topic, exc)

    # --- ROS 2 -> gridnav ------------------------------------------------------------

    def on_cmd_vel(self, robot: str, payload: bytes) -> None:
        try:
            twist = rt.deserialize(payload, TOPIC_TYPES["cmd_vel"])
            v, w = float(twist.linear.x), float(twist.angular.z)
        except ValueError as exc:
            self.warn.warn("bad_cmd_vel", "dropped a /cmd_vel that is not a Twist: %s", exc)
            return
        if not (math.isfinite(v) and math.isfinite(w)) or abs(v) > MAX_LINEAR_MPS \
                or abs(w) > MAX_ANGULAR_RADPS:
            self.warn.warn("cmd_vel_limits", "dropped a /cmd_vel beyond the teleop limits "
                           "(%g m/s, %g rad/s; at most %g, %g)", v, w, MAX_LINEAR_MPS,
                           MAX_ANGULAR_RADPS)
            return
        self.bus.put(self.keys.of(robot).cmd_vel, CmdVel(linear_mps=v, angular_radps=w).encode())
        self.forwarded["cmd_vel"] += 1

    def on_goal_pose(self, robot: str, payload: bytes) -> NavGoalReply | None:
        try:
            pose = rt.deserialize(payload, TOPIC_TYPES["goal_pose"]).pose.position
            x, y = float(pose.x), float(pose.y)
        except ValueError as exc:
            self.warn.warn("bad_goal", "dropped a /goal_pose that is not a PoseStamped: %s", exc)
            return None
        model = self.view.model
        if model is None:
            self.warn.warn("goal_no_map", "dropped a /goal_pose: no map yet")
            return None
        if not (math.isfinite(x) and math.isfinite(y)):
            self.warn.warn("bad_goal", "dropped a /goal_pose at (%s, %s)", x, y)
            return None
        cell = (math.floor(x / model.cell_size_m), math.floor(y / model.cell_size_m))
        replies = self.bus.get(self.keys.of(robot).nav_goal, timeout_s=GOAL_TIMEOUT_S,
                               payload=NavGoal(op="go", to=cell, source="ros2").encode())
        if not replies:
            self.warn.warn("goal_away", "/goal_pose %s: the navigation role did not answer",
                           cell)
            return None
        try:
            reply = NavGoalReply.decode(replies[0])
        except MessageError as exc:
            self.warn.warn("goal_reply", "bad nav/goal reply: %s", exc)
            return None
        self.forwarded["goal_pose"] += 1
        if reply.accepted:
            logger.info("goal %s%s accepted", cell, f" for {robot}" if robot else "")
        else:
            self.warn.warn("goal_refused", "goal %s refused: %s (%s)", cell, reply.reason,
                           reply.detail)
        return reply

    # --- the role ----------------------------------------------------------------------

    def run(self, stop: threading.Event) -> int:
        self._token = self.bus.liveliness_token(self.keys.alive("ros2"))
        logger.info("ROS 2 node %s/%s on domain %d", self.ros_namespace, NODE_NAME, self.domain)
        state = fetch_state(self.bus, self.keys, 1.0)  # /map at once if a run is on
        if state is not None:
            self.publish(self.keys.map_grid, state.encode())
        while not stop.is_set():
            item = self.inbox.get(0.1)
            if item is None:
                continue
            kind, (a, b) = item
            if kind == "gridnav":
                self.publish(a, b)
            elif kind == "cmd_vel":
                self.on_cmd_vel(a, b)
            elif kind == "goal_pose":
                self.on_goal_pose(a, b)
        return 0

    def close(self) -> None:
        for pub in self._publishers.values():
            pub.undeclare()
        for item in reversed(self._declared):
            try:
                item.undeclare()
            except Exception:
                pass
        if self.ros is not self.bus:
            self.ros.close()
        self.bus.close()
