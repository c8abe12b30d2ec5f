"""gridnav's messages as ROS 2 topics: what a recording holds and the ROS 2 bridge publishes.

:class:`RosView` is fed every gridnav message (its key without namespace and
its payload) and returns the ROS 2 samples they stand for:

=========================  =====================================  ==================
gridnav key                ROS 2 topic                            type
=========================  =====================================  ==================
``map/grid``               ``/map`` (transient local), ``/cones`` OccupancyGrid, MarkerArray
                           (each when it changed)
``map/observe``            ``/map`` (cells seen change)           OccupancyGrid
``nxt/odom``               ``/odom``, ``/tf``                     Odometry, TFMessage
``nxt/sonar``              ``/sonar``, ``/tf``                    Range, TFMessage
``nxt/cmd_vel``            ``/cmd_vel``                           Twist
``nav/status``             ``/plan`` (on change), ``/path``       Path
``sim/truth``              ``/ground_truth``                      Odometry
=========================  =====================================  ==================

Axes are REP 103's, which are the arena's: x east, y north, the origin at the
south-west corner of cell (0, 0), yaw counter-clockwise from east. The odometry
frame is the arena's (the robot starts at its start cell's middle); ``/odom``
is the raw wheel odometry, which drifts, and map -> odom carries the fixes the
white lines gave (the robot's estimate times the raw pose's inverse), as a
localiser's does. Stamps are robot time (simulated time in
simulation). A robot of a fleet gets its own namespace and frames
(``/ada/odom``, ``ada/base_link``; ROS names take no '-', so a name's '-'
becomes '_'); the map is the arena's, ``/map``.

``/map``: 0 free, 100 a cone, and on an unknown map -1 for a cell nobody has
seen free yet (seen: observed free by a sonar scan, or visited; a cone that
was forgotten is unknown again unless it was seen free). A view that starts
late knows only what it has seen since, and the cones.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any, Callable

import numpy as np

from common.cells import Cell
from common.errors import MessageError
from common.grid_model import GridModel
from common.keys import MAP_GRID, MAP_OBSERVE, ODOM, SONAR, CMD_VEL, NAV_STATUS, SIM_TRUTH
from common.keys import split_robot
from common.messages import (CmdVel, GridDelta, GridState, NavStatus, Observation, Odom,
                             SimTruth, Sonar, decode_any)
from common.ros2 import types as rt

logger = logging.getLogger(__name__)

# The NXT ultrasonic sensor: 0-255 cm, 255 = no echo, a cone about 30 degrees wide.
SONAR_FOV_RAD = math.radians(30.0)
SONAR_MAX_M = 2.55
SONAR_MIN_M = 0.03
CONE_HEIGHT_M = 0.20

TOPIC_TYPES = {
    "map": "nav_msgs/msg/OccupancyGrid",
    "cones": "visualization_msgs/msg/MarkerArray",
    "odom": "nav_msgs/msg/Odometry",
    "tf": "tf2_msgs/msg/TFMessage",
    "sonar": "sensor_msgs/msg/Range",
    "cmd_vel": "geometry_msgs/msg/Twist",
    "plan": "nav_msgs/msg/Path",
    "path": "nav_msgs/msg/Path",
    "ground_truth": "nav_msgs/msg/Odometry",
    "goal_pose": "geometry_msgs/msg/PoseStamped",
}
# Topics a late subscriber still gets the last sample of (rviz2's /map).
LATCHED = frozenset({"map"})


def ros_name(robot: str) -> str:
    """A robot's name as a ROS name (no '-')."""
    return robot.replace("-", "_")


def topic_of(name: str, robot: str = "", namespace: str = "") -> str:
    """The fully qualified topic: ``/[namespace/][robot/]name``."""
    parts = [p for p in namespace.strip("/").split("/") if p]
    if robot:
        parts.append(ros_name(robot))
    return "/" + "/".join(parts + [name])


@dataclasses.dataclass(frozen=True)
class RosSample:
    """One ROS 2 message: its topic, type, the message, its robot time."""

    topic: str
    name: str          # the topic's last part, a key of TOPIC_TYPES
    typename: str
    msg: Any
    t_s: float

    @property
    def latched(self) -> bool:
        return self.name in LATCHED


@dataclasses.dataclass
class _Robot:
    t_s: float = 0.0
    trail: list[Cell] = dataclasses.field(default_factory=list)
    plan: tuple[Cell, ...] | None = None


class RosView:
    """Turns gridnav messages into ROS 2 samples (see the module's table).

    ``fetch_grid``, when given, is asked for the full grid when a delta does
    not follow the one held (a gap); without it the map waits for the next
    full state. ``namespace`` goes in front of every topic.
    """

    def __init__(self, namespace: str = "",
                 fetch_grid: Callable[[], GridState | None] | None = None) -> None:
        self.namespace = namespace
        self.fetch_grid = fetch_grid
        self.model: GridModel | None = None
        self.seen: np.ndarray | None = None
        self.robots: dict[str, _Robot] = {}
        self.t_s = 0.0  # the latest robot time of any robot
        self._last_map: np.ndarray | None = None   # the occupancy last sent on /map
        self._last_cones: list[Cell] | None = None  # the cones last sent on /cones

    # --- input ----------------------------------------------------------------------

    def feed(self, key: str, payload: bytes) -> list[RosSample]:
        """The samples for one message on ``key`` (relative); [] for what has none.

        A payload that does not decode is dropped with MessageError.
        """
        robot, base = split_robot(key)
        if base == MAP_GRID:
            return self._grid(decode_any(payload, GridState, GridDelta))
        if base == MAP_OBSERVE:
            return self._observe(Observation.decode(payload))
        if base == ODOM:
            return self._odom(robot, Odom.decode(payload))
        if base == SONAR:
            return self._sonar(robot, Sonar.decode(payload))
        if base == CMD_VEL:
            return self._cmd_vel(robot, CmdVel.decode(payload))
        if base == NAV_STATUS:
            return self._status(robot, NavStatus.decode(payload))
        if base == SIM_TRUTH:
            return self._truth(robot, SimTruth.decode(payload))
        return []

    def _robot(self, name: str, t_s: float | None = None) -> _Robot:
        r = self.robots.setdefault(name, _Robot())
        if t_s is not None:
            r.t_s = t_s
            self.t_s = max(self.t_s, t_s)
        return r

    def _sample(self, name: str, robot: str, msg: Any, t_s: float) -> RosSample:
        return RosSample(topic_of(name, robot if name not in ("map", "cones") else "",
                                  self.namespace), name, TOPIC_TYPES[name], msg, t_s)

    def _frame(self, robot: str, frame: str) -> str:
        return f"{ros_name(robot)}/{frame}" if robot else frame

    # --- the map ----------------------------------------------------------------------

    def _grid(self, msg: GridState | GridDelta) -> list[RosSample]:
        if isinstance(msg, GridState):
            if self.model is not None and msg.rev < self.model.rev:
                return []
            self._set_model(GridModel.from_state(msg))
        elif self.model is None or not self.model.apply_delta(msg):
            state = self.fetch_grid() if self.fetch_grid is not None else None
            self.model = None
            if state is None:
                return []
            self._set_model(GridModel.from_state(state))
        return self._map_samples()

    def _set_model(self, model: GridModel) -> None:
        if self.seen is None or self.seen.shape != (model.rows, model.cols):
            self.seen = np.full((model.rows, model.cols), not model.unknown_map)
            self.seen[model.start[1], model.start[0]] = True
            for r in self.robots.values():
                self._mark(r.trail)
        self.model = model

    def _mark(self, cells: list[Cell] | tuple[Cell, ...]) -> bool:
        """Mark ``cells`` seen; True if any was not."""
        if self.seen is None:
            return False
        rows, cols = self.seen.shape
        new = False
        for x, y in cells:
            if 0 <= x < cols and 0 <= y < rows and not self.seen[y, x]:
                self.seen[y, x] = True
                new = True
        return new

    def _observe(self, obs: Observation) -> list[RosSample]:
        # Seen free only: a cone shows once the mapping role has it (and, forgotten, is unknown).
        if self._mark([(x, y) for x, y, blocked in obs.cells if not blocked]) \
                and self.model is not None:
            return self._map_samples(with_cones=False)
        return []

    def occupancy(self) -> np.ndarray:
        """The grid as OccupancyGrid data, [y, x]: 0 free, 100 cone, -1 not seen."""
        assert self.model is not None and self.seen is not None
        data = np.where(self.seen, 0, -1).astype(np.int8)
        data[self.model.wavefront.blocked] = 100
        return data

    def _map_samples(self, with_cones: bool = True) -> list[RosSample]:
        """/map when the occupancy changed, /cones when the cones did (a forget tick that
        frees nothing changes neither)."""
        m = self.model
        assert m is not None
        t = self.t_s
        out: list[RosSample] = []
        data = self.occupancy()
        if self._last_map is None or not np.array_equal(data, self._last_map):
            self._last_map = data
            grid = rt.build(TOPIC_TYPES["map"], {
                "header": rt.header(t, "map"),
                "info": {"map_load_time": rt.stamp(t), "resolution": float(m.cell_size_m),
                         "width": m.cols, "height": m.rows, "origin": rt.pose(0.0, 0.0)},
                "data": data.reshape(-1)})
            out.append(self._sample("map", "", grid, t))
        cones = m.blocked_cells()
        if with_cones and cones != self._last_cones:
            self._last_cones = cones
            out.append(self._sample("cones", "", self._cones(m, cones, t), t))
        return out

    def _cones(self, m: GridModel, cones: list[Cell], t: float) -> Any:
        """A DELETEALL, then one CUBE_LIST marker of every blocked cell: one marker, not a
        marker a cone (8,000 cones on 200 x 200 are one message rviz2 draws at once)."""
        c = m.cell_size_m
        types = rt.store().types
        point = types["geometry_msgs/msg/Point"]
        z = CONE_HEIGHT_M / 2
        points = [point(x=(x + 0.5) * c, y=(y + 0.5) * c, z=z) for x, y in cones]
        markers: list[dict[str, Any] | Any] = [
            {"header": rt.header(t, "map"), "ns": "cones", "action": 3}]  # DELETEALL
        if points:
            markers.append(rt.build("visualization_msgs/msg/Marker", {
                "header": rt.header(t, "map"), "ns": "cones", "id": 1,
                "type": 6, "action": 0,  # CUBE_LIST, ADD
                "scale": {"x": 0.3 * c, "y": 0.3 * c, "z": CONE_HEIGHT_M},
                "color": {"r": 1.0, "g": 0.45, "b": 0.0, "a": 1.0}, "points": points}))
        return rt.build(TOPIC_TYPES["cones"], {"markers": markers})

    # --- a robot ----------------------------------------------------------------------

    def _odometry(self, t_s: float, frame: str, child: str, x: float, y: float, yaw: float,
                  v: float = 0.0, w: float = 0.0) -> Any:
        return rt.build(TOPIC_TYPES["odom"], {
            "header": rt.header(t_s, frame), "child_frame_id": child,
            "pose": {"pose": rt.pose(x, y, yaw)},
            "twist": {"twist": {"linear": {"x": v}, "angular": {"z": w}}}})

    def _tf(self, t_s: float, *links: tuple[str, str, float, float, float]) -> Any:
        return rt.build(TOPIC_TYPES["tf"], {"transforms": [
            {"header": rt.header(t_s, parent), "child_frame_id": child,
             "transform": {"translation": {"x": x, "y": y},
                           "rotation": rt.yaw_quaternion(yaw)}}
            for parent, child, x, y, yaw in links]})

    def _odom(self, robot: str, o: Odom) -> list[RosSample]:
        self._robot(robot, o.t_s)
        odom, base = self._frame(robot, "odom"), self._frame(robot, "base_link")
        msg = self._odometry(o.t_s, odom, base, o.x_m, o.y_m, o.yaw_rad, o.v_mps, o.w_radps)
        tf = self._tf(o.t_s, ("map", odom, *map_to_odom(o)),
                      (odom, base, o.x_m, o.y_m, o.yaw_rad))
        return [self._sample("odom", robot, msg, o.t_s), self._sample("tf", robot, tf, o.t_s)]

    def _sonar(self, robot: str, s: Sonar) -> list[RosSample]:
        self._robot(robot, s.t_s)
        frame = self._frame(robot, "sonar_link")
        rng = math.inf if s.range_cm >= 255 else s.range_cm / 100.0
        msg = rt.build(TOPIC_TYPES["sonar"], {
            "header": rt.header(s.t_s, frame), "radiation_type": 0,
            "field_of_view": SONAR_FOV_RAD, "min_range": SONAR_MIN_M,
            "max_range": SONAR_MAX_M, "range": rng})
        tf = self._tf(s.t_s, (self._frame(robot, "base_link"), frame, 0.0, 0.0, s.mount_rad))
        return [self._sample("sonar", robot, msg, s.t_s), self._sample("tf", robot, tf, s.t_s)]

    def _cmd_vel(self, robot: str, c: CmdVel) -> list[RosSample]:
        msg = rt.build(TOPIC_TYPES["cmd_vel"], {"linear": {"x": c.linear_mps},
                                               "angular": {"z": c.angular_radps}})
        return [self._sample("cmd_vel", robot, msg, self._robot(robot).t_s)]

    def _path(self, t_s: float, cells: list[Cell] | tuple[Cell, ...]) -> Any:
        c = self.model.cell_size_m if self.model is not None else 0.30
        types = rt.store().types
        stamped, pose_t = types["geometry_msgs/msg/PoseStamped"], types["geometry_msgs/msg/Pose"]
        point, quat = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
        hdr = rt.build("std_msgs/msg/Header", rt.header(t_s, "map"))
        ident = quat(x=0.0, y=0.0, z=0.0, w=1.0)
        poses = [stamped(header=hdr, pose=pose_t(position=point(x=(x + 0.5) * c,
                                                                y=(y + 0.5) * c, z=0.0),
                                                 orientation=ident)) for x, y in cells]
        return types[TOPIC_TYPES["path"]](header=hdr, poses=poses)

    def _status(self, robot: str, st: NavStatus) -> list[RosSample]:
        r = self._robot(robot, st.t_s)
        out: list[RosSample] = []
        cell = (int(st.cell[0]), int(st.cell[1]))
        trail = r.trail
        if st.visited:  # the outcome's full list: statuses in between may have been skipped
            trail = [(int(x), int(y)) for x, y in st.visited]
        elif not trail or trail[-1] != cell:
            trail = trail + [cell]
        if trail != r.trail:
            r.trail = trail
            out.append(self._sample("path", robot, self._path(st.t_s, trail), st.t_s))
            if self._mark(trail) and self.model is not None:
                out += self._map_samples(with_cones=False)
        if st.path != r.plan:
            r.plan = st.path
            out.append(self._sample("plan", robot, self._path(st.t_s, st.path), st.t_s))
        return out

    def _truth(self, robot: str, t: SimTruth) -> list[RosSample]:
        self._robot(robot, t.t_s)
        msg = self._odometry(t.t_s, "map", self._frame(robot, "ground_truth"),
                             t.x_m, t.y_m, t.yaw_rad)
        return [self._sample("ground_truth", robot, msg, t.t_s)]


def map_to_odom(o: Odom) -> tuple[float, float, float]:
    """map -> odom (x, y, yaw): the line fixes the raw odometry lacks, ``est * odom^-1``."""
    if o.est is None:
        return 0.0, 0.0, 0.0
    ex, ey, eyaw = o.est
    yaw = math.remainder(eyaw - o.yaw_rad, 2 * math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    return ex - (c * o.x_m - s * o.y_m), ey - (s * o.x_m + c * o.y_m), yaw


def feed_quietly(view: RosView, key: str, payload: bytes) -> list[RosSample]:
    """:meth:`RosView.feed`, a message that does not decode logged and dropped."""
    try:
        return view.feed(key, payload)
    except (MessageError, ValueError) as exc:
        logger.debug("%s: not converted: %s", key, exc)
        return []
