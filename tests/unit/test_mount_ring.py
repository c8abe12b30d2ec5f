"""The sonar head rings when the body moves, and the scans' settle follows from the model of it."""

from __future__ import annotations

import math

import pytest

from common.cells import Heading
from common.mapfile import parse_map
from common.simworld import SimParams, Simulator
from services.robot.drive import run
from services.robot.hardware import Reading
from services.robot.motion_params import MotionParams
from services.robot.mount_ring import MountRing
from services.robot.primitives import Motion
from services.robot.sim_backend import SimBackend

OPEN = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n")


def _ring_deg(sim: Simulator) -> float:
    return abs(math.degrees(sim.state.head_rad - sim.state.mount_motor_rad))


def _peak_after(sim: Simulator, left: int, right: int, s: float = 0.5) -> float:
    """Drive at these powers for ``s``, stop; the largest swing of the head over the next 0.5 s."""
    sim.set_wheel_power(left, right)
    sim.tick(s)
    sim.set_wheel_power(0, 0)
    peak = 0.0
    for _ in range(100):
        sim.tick(0.005)
        peak = max(peak, _ring_deg(sim))
    return peak


def test_the_head_rings_when_the_body_turns_or_brakes_with_it_sideways() -> None:
    turned = Simulator(OPEN, SimParams().quiet(), seed=1)
    assert _peak_after(turned, -70, 70) > 5.0
    ahead = Simulator(OPEN, SimParams().quiet(), seed=1)
    assert _peak_after(ahead, 80, 80) < 0.01  # pointing ahead, braking pulls along its axis
    sideways = Simulator(OPEN, SimParams().quiet(), seed=1)
    sideways.state.head_rad = sideways.state.mount_motor_rad = math.pi / 2
    assert _peak_after(sideways, 80, 80) > 3.0


class _Watched(SimBackend):
    """The sim backend, noting when the first sonar reading was asked for."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.first_ask: float | None = None

    def sonar_since(self, t_s: float) -> Reading:
        if self.first_ask is None:
            self.first_ask = self.t_s
        return super().sonar_since(t_s)


def _first_sample_rings(settle: dict, heading: Heading, seed: int) -> tuple[float, Motion]:
    """Turn to ``heading``, then scan it: how far the head truly swings over a period (1/3 s)
    from the first reading on (the scan samples at rest, so the robot keeps still)."""
    sim = _Watched(OPEN, SimParams(), seed=seed)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    assert run(m, m.rotate(heading)).ok
    sim.first_ask = None
    trace: list[tuple[float, float]] = []
    tick = sim.tick

    def traced(dt_s: float) -> None:
        tick(dt_s)
        trace.append((sim.t_s, _ring_deg(sim)))

    sim.tick = traced  # type: ignore[method-assign]
    assert run(m, m.scan([heading], window_s=0.1, **settle)).ok
    while sim.t_s < sim.first_ask + 1 / 3:
        traced(0.005)
    return max(r for t, r in trace if t >= sim.first_ask), m


@pytest.mark.parametrize("heading", [Heading.E, Heading.S, Heading.W])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_scan_samples_once_the_model_says_the_head_is_still(heading: Heading, seed: int) -> None:
    """After a body turn, a scan with a tolerance waits until the head rings within it."""
    tol = 3.0
    ring, m = _first_sample_rings({"settle_deg": tol}, heading, seed)
    assert ring <= tol + 0.5, m.settled_s
    assert 0.0 < m.settled_s[heading] < 1.5
    # Without the wait the head was still swinging past the tolerance: the wait was needed.
    hasty, _ = _first_sample_rings({"settle_s": 0.0}, heading, seed)
    assert hasty > tol


def test_the_model_follows_the_simulated_head() -> None:
    """The amplitude the robot computes from its tachos bounds the head's true swing."""
    sim = SimBackend(OPEN, SimParams(), seed=3)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    for heading in (Heading.E, Heading.W, Heading.S):
        assert run(m, m.rotate(heading)).ok
        model = math.degrees(m.ring.amplitude_rad(sim.now()))
        assert _ring_deg(sim) <= model * 1.2 + 0.5
        assert model < 3 * _ring_deg(sim) + 2.0  # and is not far above it


def test_a_still_model_needs_no_wait_and_a_kick_decays_as_damped() -> None:
    ring = MountRing(3.0, 0.12, 0.1)
    for t in (0.0, 0.1, 0.2):
        ring.observe(t, 0.0, 0.0, 0.0)
    assert ring.settle_s(0.2, math.radians(1)) == 0.0
    ring.observe(0.3, 0.3, 0.0, 0.0)  # the mount moved 0.3 rad in 0.1 s: a 3 rad/s kick at 0.25
    a0 = ring.amplitude_rad(0.3)
    decay = 0.12 * 2 * math.pi * 3.0
    assert a0 == pytest.approx(3.0 / (2 * math.pi * 3.0) * math.exp(-decay * 0.05), rel=0.02)
    wait = ring.settle_s(0.3, math.radians(1))
    assert wait == pytest.approx(math.log(a0 / math.radians(1)) / decay)
    assert ring.amplitude_rad(1.3) == pytest.approx(a0 * math.exp(-decay), rel=0.02)


def test_the_seeds_two_seconds_cover_the_worst_ring() -> None:
    """The seed's blind 2 s settle against the model: the largest kick the primitives give (a
    coarse turn stopped dead, or the mount stopped at its top power) rings down within 0.5 deg."""
    p, sim = MotionParams(), SimParams()
    turn = 2 * p.rotate_coarse_power / 100 * sim.motor_max_radps * sim.wheel_radius_m / \
        sim.axle_track_m
    mount = p.mount_max_power / 100 * sim.mount_max_radps
    for mount_rate, yaw_rate in ((0.0, turn), (mount, 0.0)):
        ring = MountRing(p.mount_spring_hz, p.mount_damping, p.mount_arm_m)
        for k in range(26):  # moving for a second, tachos every 40 ms
            ring.observe(0.04 * k, mount_rate * 0.04 * k, yaw_rate * 0.04 * k, 0.0)
        ring.observe(1.04, mount_rate, yaw_rate, 0.0)  # then stopped dead
        assert math.degrees(ring.amplitude_rad(1.04)) > 10.0
        assert ring.settle_s(1.04, math.radians(0.5)) <= p.scan_settle_s
