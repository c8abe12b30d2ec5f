"""The simulated arena: a continuous NXT robot on the grid, its sensors, its faults.

Used by the robot role's simulator backend, by the virtual brick (the same
world behind the NXT protocol) and by the benchmarks. Pure code: no clocks,
no I/O; time passes only when :meth:`Simulator.tick` is called.
"""

from common.simworld.params import SimParams
from common.simworld.world import RobotState, Simulator

__all__ = ["RobotState", "SimParams", "Simulator"]
