"""Every Zenoh key expression the roles use, under an optional namespace.

``Keys("lab1").odom == "lab1/nxt/odom"``; ``Keys().odom == "nxt/odom"``. The
namespace (``--ns NAME`` on every command) lets several robots or test runs
share one Zenoh network without hearing each other.

In a fleet each robot's own keys sit under its name, the arena's do not:
``Keys("lab1", robot="ada").odom == "lab1/ada/nxt/odom"`` while its
``map_grid`` is ``lab1/map/grid``, the one map every robot shares. So
``*/nxt/odom`` shows the whole fleet. The liveliness tokens of a robot's own
roles (robot, navigation) are under its name too; the arena's (mapping,
fleet, viewer, recorder) are not.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from common.errors import ConfigError
from common.mapfile import ROBOT_NAME

_NS = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")

# Relative key expressions, the namespace goes in front.
ODOM = "nxt/odom"                # Odom, robot -> all, fixed rate
SONAR = "nxt/sonar"              # Sonar, robot -> all
LIGHT = "nxt/light"              # Light, robot -> all
JOINT_STATES = "nxt/joint_states"  # JointStates, robot -> all
CMD_VEL = "nxt/cmd_vel"          # CmdVel, teleop / low-level clients -> robot
ANGLE = "nxt/angle"              # Angle, clients -> robot (sonar mount target)
ROBOT_STATUS = "nxt/status"      # RobotStatus, robot -> all
MAP_GRID = "map/grid"            # GridDelta published on change; queryable: GridState
MAP_OBSERVE = "map/observe"      # Observation, navigation -> mapping
MAP_TICK = "map/tick"            # ForgetTick, navigation -> mapping (one per move / re-scan)
MAP_GOAL = "map/goal"            # queryable on the mapping role: NavGoal -> GridState (new goal)
NAV_CMD = "nav/cmd"              # queryable on the robot: motion commands
NAV_STATUS = "nav/status"        # NavStatus, navigation -> all
NAV_GOAL = "nav/goal"            # queryable on the navigation role: NavGoal -> NavGoalReply
SIM_CLOCK = "sim/clock"          # SimClock, simulator -> all
SIM_TRUTH = "sim/truth"          # SimTruth, simulator -> tests and viewers
SIM_CONE = "sim/cone"            # queryable on a simulated robot: SimCone -> ControlReply
FLEET_STEP = "fleet/step"        # queryable on the coordinator: FleetStep -> FleetGrant
FLEET_STATUS = "fleet/status"    # FleetStatus, coordinator -> viewers (on every change)
FLEET_GOAL = "fleet/goal"        # queryable on the coordinator: FleetGoal -> NavGoalReply
FLEET_HOLD = "fleet/hold"        # queryable on the coordinator: FleetHold -> ControlReply
ALIVE = "alive"                  # liveliness tokens: alive/<role>
VIEWER_READY = "viewer/ready"    # a viewer's token once its first frame is drawn

ALL = (ODOM, SONAR, LIGHT, JOINT_STATES, CMD_VEL, ANGLE, ROBOT_STATUS, MAP_GRID, MAP_OBSERVE,
       MAP_TICK, MAP_GOAL, NAV_CMD, NAV_STATUS, NAV_GOAL, SIM_CLOCK, SIM_TRUTH, SIM_CONE,
       FLEET_STEP, FLEET_STATUS, FLEET_GOAL, FLEET_HOLD)
# The arena's keys: one for every robot of a fleet.
ARENA = (MAP_GRID, MAP_OBSERVE, MAP_TICK, MAP_GOAL, FLEET_STEP, FLEET_STATUS, FLEET_GOAL,
         FLEET_HOLD)
# Roles of the arena (their tokens are not under a robot's name).
ARENA_ROLES = ("mapping", "fleet", "viewer", VIEWER_READY, "recorder", "ros2")


def split_robot(relative: str) -> tuple[str, str]:
    """``ada/nxt/odom`` -> ("ada", "nxt/odom"); ``map/grid`` -> ("", "map/grid").

    A key of one robot of a fleet sits under the robot's name; the arena's
    keys and a lone robot's do not. Keys that are none of ours come back as
    ("", key).
    """
    if relative in ALL:
        return "", relative
    robot, _, rest = relative.partition("/")
    if rest in ALL and ROBOT_NAME.fullmatch(robot):
        return robot, rest
    return "", relative


def check_namespace(ns: str) -> str:
    """Return ``ns`` if it is a usable namespace ('' for none); raise ConfigError if not."""
    if ns and not _NS.match(ns):
        raise ConfigError(f"--ns: {ns!r} is not a namespace: use letters, digits, '_', '-' "
                          "and '/' between parts (no wildcards)")
    return ns


@dataclass(frozen=True)
class Keys:
    """Key expressions under namespace ``ns``, for robot ``robot`` of a fleet ('' alone)."""

    ns: str = ""
    robot: str = ""

    def __post_init__(self) -> None:
        check_namespace(self.ns)
        if self.robot and not ROBOT_NAME.fullmatch(self.robot):
            raise ConfigError(f"--name: {self.robot!r} is not a robot name: "
                              "[a-z][a-z0-9_-]* (lower case, then digits, _ or -)")

    def key(self, relative: str) -> str:
        return f"{self.ns}/{relative}" if self.ns else relative

    def own(self, relative: str) -> str:
        """A key of this robot's own (under its name in a fleet)."""
        return self.key(f"{self.robot}/{relative}" if self.robot else relative)

    def of(self, robot: str) -> "Keys":
        """The same namespace, robot ``robot``'s keys."""
        return Keys(self.ns, robot)

    def relative(self, key: str) -> str:
        """Strip the namespace from a full key (the inverse of :meth:`key`)."""
        prefix = f"{self.ns}/" if self.ns else ""
        return key[len(prefix):] if prefix and key.startswith(prefix) else key

    def alive(self, role: str) -> str:
        if role in ARENA_ROLES:
            return self.key(f"{ALIVE}/{role}")
        return self.own(f"{ALIVE}/{role}")

    @property
    def all_keys(self) -> str:
        """A key expression that matches everything under the namespace."""
        return self.key("**")

    odom = property(lambda self: self.own(ODOM))
    sonar = property(lambda self: self.own(SONAR))
    light = property(lambda self: self.own(LIGHT))
    joint_states = property(lambda self: self.own(JOINT_STATES))
    cmd_vel = property(lambda self: self.own(CMD_VEL))
    angle = property(lambda self: self.own(ANGLE))
    robot_status = property(lambda self: self.own(ROBOT_STATUS))
    map_grid = property(lambda self: self.key(MAP_GRID))
    map_observe = property(lambda self: self.key(MAP_OBSERVE))
    map_tick = property(lambda self: self.key(MAP_TICK))
    map_goal = property(lambda self: self.key(MAP_GOAL))
    nav_cmd = property(lambda self: self.own(NAV_CMD))
    nav_status = property(lambda self: self.own(NAV_STATUS))
    nav_goal = property(lambda self: self.own(NAV_GOAL))
    # Each robot's simulator keeps its own time (until one arena simulates them all).
    sim_clock = property(lambda self: self.own(SIM_CLOCK))
    sim_truth = property(lambda self: self.own(SIM_TRUTH))
    sim_cone = property(lambda self: self.own(SIM_CONE))
    fleet_step = property(lambda self: self.key(FLEET_STEP))
    fleet_status = property(lambda self: self.key(FLEET_STATUS))
    fleet_goal = property(lambda self: self.key(FLEET_GOAL))
    fleet_hold = property(lambda self: self.key(FLEET_HOLD))
