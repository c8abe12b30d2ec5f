"""The motion primitives in the simulator, on simulated time."""

from __future__ import annotations

import dataclasses
import math
import random
from pathlib import Path
from typing import Generator

import pytest

from common.cells import Heading, in_bounds
from common.mapfile import load_map, parse_map
from common.messages import NavError
from common.simworld import SimParams, Simulator
from services.robot.sim_backend import SimBackend
from services.robot.drive import run
from services.robot.hardware import Reading
from services.robot.motion_params import MotionParams
from services.robot.odometry import wrap_rad
from services.robot.primitives import (FIRMWARE_SETTLE_S, FIRMWARE_SWEEP_MARGIN_RAD, ONTO_AHEAD_SHARE,
                                       Motion, Outcome)
from tests.support.nav import letters

REPO = Path(__file__).resolve().parents[2]
SEED_MAP = load_map(REPO / "config/mappa.yaml")
OPEN = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 2]\ngoal: [4, 4]\n")


def setup(spec=SEED_MAP, noise: bool = True, seed: int = 1, heading: Heading = Heading.N,
          **params) -> tuple[Simulator, Motion]:
    sim = SimBackend(spec, SimParams() if noise else SimParams().quiet(), seed=seed,
                    start_heading_rad=heading.yaw_rad)
    motion = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, heading,
                    MotionParams(**params))
    return sim, motion


def yaw_error_deg(sim: Simulator, heading: Heading) -> float:
    return abs(math.degrees(wrap_rad(sim.state.yaw_rad - heading.yaw_rad)))


@pytest.mark.parametrize("start,end", [(Heading.N, Heading.E), (Heading.N, Heading.W),
                                       (Heading.W, Heading.S), (Heading.S, Heading.W),
                                       (Heading.E, Heading.W), (Heading.S, Heading.N)])
def test_rotate_the_short_way_across_the_wrap(start: Heading, end: Heading) -> None:
    sim, m = setup(OPEN, noise=False, heading=start)
    yaws = []
    m2 = m.rotate(end)
    outcome = None
    while outcome is None:
        try:
            next(m2)
        except StopIteration as done:
            outcome = done.value
            break
        sim.tick(m.params.control_period_s)
        m.sense()
        yaws.append(sim.state.yaw_rad)
    assert outcome.ok and m.heading is end
    assert yaw_error_deg(sim, end) < 1.0
    turned = sum(abs(wrap_rad(b - a)) for a, b in zip(yaws, yaws[1:]))
    want = abs(wrap_rad(end.yaw_rad - start.yaw_rad))
    assert turned < want + math.radians(10)  # the short way, not around
    assert math.hypot(sim.state.x_m - 0.75, sim.state.y_m - 0.75) < 0.005


def test_a_half_turn_whose_estimate_first_moves_the_other_way_turns_at_coarse_power() -> None:
    # A half turn's error is near +-180 deg: a stop's tail (or tachos that come late) moving
    # the estimate the other way first flips its sign. That is not the target passed: the
    # coarse phase goes on (it ended there, and the fine power did the half turn: 3.3 s).
    sim, m = setup(OPEN, noise=False)
    sim.set_wheel_power(60, -60)  # the tail of a clockwise turn
    for _ in range(3):
        sim.tick(m.params.control_period_s)
        m.sense()
    m.est.yaw_rad = Heading.N.yaw_rad + math.radians(0.5)  # ahead of it: S is +179.5 deg away
    t0 = sim.now()
    assert run(m, m.rotate(Heading.S)).ok
    assert sim.now() - t0 < 1.5
    assert abs(wrap_rad(Heading.S.yaw_rad - m.est.yaw_rad)) <= m.params.rotate_final_tol_rad


def test_go_straight_by_odometry() -> None:
    sim, m = setup(OPEN, noise=False)
    assert run(m, m.go_straight(0.20)).ok
    assert sim.state.y_m - 0.75 == pytest.approx(0.20, abs=0.006)
    assert run(m, m.go_straight(-0.10)).ok
    assert sim.state.y_m - 0.75 == pytest.approx(0.10, abs=0.008)


def test_advance_ends_in_the_middle_of_the_next_cell() -> None:
    sim, m = setup(OPEN, noise=True, seed=4)
    for heading in (Heading.N, Heading.E, Heading.S, Heading.W):
        assert run(m, m.rotate(heading)).ok
        before = m.cell
        outcome = run(m, m.advance())
        assert outcome.ok, outcome
        assert m.cell == heading.step(before) == sim.true_cell()
        assert max(map(abs, sim.offset_in_cell_m())) < 0.03
    assert sim.faults() == ()


LONG = parse_map("size: {rows: 9, cols: 9}\nstart: [4, 0]\ngoal: [4, 8]\n")


def test_a_run_counts_the_lines_and_ends_in_the_middle_of_its_last_cell() -> None:
    sim, m = setup(LONG, noise=True, seed=3)
    outcome = run(m, m.advance(to=(4, 4)))
    assert outcome.ok and m.cell == (4, 4) == sim.true_cell(), outcome
    assert max(map(abs, sim.offset_in_cell_m())) < 0.03
    assert sim.faults() == ()
    # Without squaring, four cells in one go take less than four advances that stop in each.
    sim1, m1 = setup(LONG, noise=False)
    assert run(m1, m1.advance(to=(4, 4), square=False)).ok and sim1.true_cell() == (4, 4)
    sim2, m2 = setup(LONG, noise=False)
    for _ in range(4):
        assert run(m2, m2.advance(square=False)).ok
    assert m2.cell == (4, 4) == sim2.true_cell()
    assert sim1.t_s < 0.9 * sim2.t_s


@pytest.mark.parametrize("seed", range(6))
def test_runs_with_noise_never_miscount_a_line(seed: int) -> None:
    """Light noise makes a line's edge flicker; a run still counts each line once."""
    sim, m = setup(LONG, noise=True, seed=seed)
    rng = random.Random(seed)
    for leg in range(16):
        options = []
        for h in Heading:
            cell, cells = m.cell, []
            while in_bounds(h.step(cell), LONG.rows, LONG.cols) and len(cells) < 4:
                cell = h.step(cell)
                cells.append(cell)
            if cells:
                options.append((h, cells))
        heading, cells = rng.choice(options)
        to = cells[rng.randrange(len(cells))]
        assert run(m, m.rotate(heading)).ok
        outcome = run(m, m.advance(to=to))
        assert outcome.ok, (leg, outcome)
        assert m.cell == to == sim.true_cell(), f"leg {leg}: believed {m.cell}, truly {sim.true_cell()}"
    assert sim.faults() == ()


def test_a_run_refuses_a_cell_not_straight_ahead() -> None:
    sim, m = setup(LONG, noise=False)  # at (4, 0) facing N
    for to in [(4, 0), (5, 3), (4, -2)]:
        outcome = run(m, m.advance(to=to))
        assert not outcome.ok and outcome.error is NavError.BAD_REQUEST, to
    outcome = run(m, m.advance(to=(4, 9)))
    assert not outcome.ok and outcome.error is NavError.BLOCKED and "outside" in outcome.detail
    assert m.cell == (4, 0) == sim.true_cell() and sim.wheel_tachos_deg() == (0, 0)


def test_a_guarded_run_stops_before_a_cone_that_appears_ahead() -> None:
    # The cone lands three cells ahead while the robot runs: it stops in the cell before it.
    spec = parse_map("size: {rows: 9, cols: 5}\nstart: [2, 0]\ngoal: [2, 8]\n"
                     "events: [{t: 2.0, add: [2, 4]}]\n")
    sim, m = setup(spec, noise=True, seed=2)
    outcome = run(m, m.advance(to=(2, 6), guard=True))
    assert not outcome.ok and outcome.error is NavError.BLOCKED, outcome
    assert m.cell == (2, 3) == sim.true_cell() and sim.faults() == ()
    assert max(map(abs, sim.offset_in_cell_m())) < 0.03


def _advance_watching_speed(sim, m, **kwargs):
    """An advance, and the robot's lowest true wheel speed [rad/s] in each cell it was in."""
    slowest: dict[tuple[int, int], float] = {}
    sense = m.sense

    def watched() -> None:
        sense()
        cell = sim.true_cell()
        speed = min(abs(w) for w in sim.state.wheel_radps)
        slowest[cell] = min(slowest.get(cell, math.inf), speed)

    m.sense = watched
    try:
        return run(m, m.advance(**kwargs)), slowest
    finally:
        m.sense = sense


@pytest.mark.parametrize("seed", [1, 2])
def test_a_look_aside_with_a_cone_there_drives_on_without_stopping(seed: int) -> None:
    spec = parse_map("size: {rows: 5, cols: 4}\nstart: [1, 0]\ngoal: [1, 4]\n"
                     "obstacles: [[2, 1]]\n")
    sim, m = setup(spec, noise=True, seed=seed)
    outcome, slowest = _advance_watching_speed(sim, m, to=(1, 3), guard=True, square=False,
                                               looks={(1, 1): Heading.E}, look_settle_deg=6.0,
                                               look_window_s=0.15)
    assert outcome.ok and outcome.blocked == {Heading.E: True}, outcome
    assert m.cell == (1, 3) == sim.true_cell() and sim.faults() == ()
    assert slowest[(1, 1)] > 1.0  # it drove through the cell it looked aside in
    assert max(map(abs, sim.offset_in_cell_m())) < 0.03
    assert abs(m.mount_rad) <= m.params.mount_tol_rad  # back ahead for the guard


@pytest.mark.parametrize("seed", [1, 2])
def test_a_look_aside_with_nothing_there_ends_the_run_in_that_cell(seed: int) -> None:
    spec = parse_map("size: {rows: 5, cols: 4}\nstart: [1, 0]\ngoal: [1, 4]\n"
                     "obstacles: [[0, 1], [3, 2]]\n")
    sim, m = setup(spec, noise=True, seed=seed)
    outcome = run(m, m.advance(to=(1, 3), guard=True, looks={(1, 1): Heading.E, (1, 2): Heading.W},
                               look_settle_deg=6.0, look_window_s=0.15))
    assert outcome.ok and outcome.blocked == {Heading.E: False}, outcome
    assert outcome.range_cm[Heading.E] > m.params.cone_distance_cm
    assert m.cell == (1, 1) == sim.true_cell() and sim.faults() == ()
    assert max(map(abs, sim.offset_in_cell_m())) < 0.03
    # Looking west, then east: a cone aside at the first, nothing at the run's end.
    sim, m = setup(spec, noise=True, seed=seed)
    outcome = run(m, m.advance(to=(1, 2), looks={(1, 1): Heading.W, (1, 2): Heading.E},
                               look_settle_deg=6.0))
    assert outcome.ok and outcome.blocked == {Heading.E: False}, outcome
    assert m.cell == (1, 2) == sim.true_cell()


def test_a_look_aside_must_be_on_the_run_and_to_the_side() -> None:
    sim, m = setup(OPEN, noise=False)
    for looks in ({(2, 4): Heading.E}, {(2, 3): Heading.N}):
        outcome = run(m, m.advance(to=(2, 3), looks=looks))
        assert not outcome.ok and outcome.error is NavError.BAD_REQUEST, outcome
    assert sim.true_cell() == (2, 2)


def test_advance_refuses_to_leave_the_arena() -> None:
    spec = parse_map("size: {rows: 2, cols: 2}\nstart: [0, 1]\ngoal: [1, 0]\n")
    sim, m = setup(spec, noise=False)
    outcome = run(m, m.advance())
    assert not outcome.ok and outcome.error is NavError.BLOCKED
    assert sim.true_cell() == (0, 1) and sim.state.wheel_radps == [0.0, 0.0]


def test_advance_without_a_line_stops_with_no_line() -> None:
    """A floor with no line on it (white as dark as green: neither the readings nor the
    firmware's count see one)."""
    quiet = SimParams().quiet()
    sim = SimBackend(OPEN, dataclasses.replace(quiet, light_white=quiet.light_green))
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    outcome = run(m, m.advance())
    assert not outcome.ok and outcome.error is NavError.NO_LINE
    assert sim.faults() == ()


def test_scan_on_the_seed_map_as_the_issue_says() -> None:
    # Robot at (5, 2) facing north: only N is blocked; then E, advance: (6, 2), E blocked.
    sim, m = setup(SEED_MAP, noise=True, seed=2)
    t0 = sim.t_s
    first = run(m, m.scan())
    assert letters(first.blocked) == {"S": False, "E": False, "N": True, "W": False}
    assert list(letters(first.blocked)) == ["S", "E", "N", "W"]  # the seed's order
    assert 4 * 3.0 <= sim.t_s - t0 < 4 * 3.0 + 4  # 2 s settle + 1 s window each
    assert first.range_cm[Heading.N] < 30
    assert run(m, m.rotate(Heading.E)).ok and run(m, m.advance()).ok
    assert m.cell == (6, 2) == sim.true_cell()
    second = run(m, m.scan())
    assert letters(second.blocked) == {"S": False, "E": True, "N": False, "W": False}


def test_scan_timings_are_parameters() -> None:
    sim, m = setup(SEED_MAP, noise=True, seed=2)
    t0 = sim.t_s
    quick = run(m, m.scan([Heading.N], settle_s=0.3, window_s=0.2))
    assert quick.blocked == {Heading.N: True} and sim.t_s - t0 < 1.5


class SlowSonar(SimBackend):
    """The simulator whose sonar readings come DELAY_S after they are asked for (over a link a
    reading is three telegrams)."""

    DELAY_S = 0.1

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._asked: float | None = None
        self._done: Reading | None = None

    def sonar_since(self, t_s: float) -> Reading | None:
        if self._done is not None and self._done.asked_s >= t_s:
            return self._done
        if self._asked is None:
            self._asked = self.t_s
        if self.t_s >= self._asked + self.DELAY_S - 1e-9:
            self._done = Reading(self.sonar_cm(), self._asked, self._asked + self.DELAY_S / 2)
            self._asked = None
            return self._done if self._done.asked_s >= t_s else None
        return None


def test_a_look_over_a_slow_link_asks_again_as_soon_as_a_reading_is_in() -> None:
    """Readings are asked for scan_sample_s apart; one that took longer to come is followed
    by the next ask at once, not by scan_sample_s more (three readings at 0.1 s each took
    0.4 s; the sim's pace is unchanged: it asks every scan_sample_s as before)."""
    sim = SlowSonar(OPEN, SimParams().quiet(), seed=1, start_heading_rad=Heading.N.yaw_rad)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    t0 = sim.t_s
    assert run(m, m.scan([Heading.N], settle_s=0.0, window_s=0.0)).ok
    assert sim.t_s - t0 < 0.37, sim.t_s - t0  # three readings, 0.1 s each


class PipelinedSonar(SimBackend):
    """The simulator behind a slow link that keeps a sonar reading on its way (as the
    backend's owner does while a search goes on): the k-th asked for at k * DELAY_S, in by
    (k + 1) * DELAY_S, from the first ask on; the one on its way was asked for before the
    last one came (and before the primitive saw it)."""

    DELAY_S = 0.13  # not a multiple of the control period: a reading comes between two

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._start: float | None = None

    def sonar_since(self, t_s: float) -> Reading | None:
        if self._start is None:
            self._start = self.t_s
        k = math.floor((self.t_s - self._start) / self.DELAY_S + 1e-9) - 1  # the last one in
        if k < 0:
            return None
        asked = self._start + k * self.DELAY_S
        return Reading(self.sonar_cm(), asked, asked + self.DELAY_S / 2) if asked >= t_s else None


def test_a_look_counts_the_reading_already_on_its_way() -> None:
    """Each reading of a look is asked for after the last one's ask, not after it came: over
    a link that keeps one on its way, the one asked for before the last came is a reading of
    its own (taken after the mount settled). Asking for one after now skipped it: three
    readings took five round trips, not three."""
    sim = PipelinedSonar(OPEN, SimParams().quiet(), seed=1, start_heading_rad=Heading.N.yaw_rad)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    t0 = sim.t_s
    assert run(m, m.scan([Heading.N], settle_s=0.0, window_s=0.0)).ok
    assert sim.t_s - t0 < 4 * PipelinedSonar.DELAY_S, sim.t_s - t0  # three, one a round trip


def test_center_recovers_an_offset() -> None:
    sim, m = setup(OPEN, noise=False)
    sim.state.x_m += 0.05
    sim.state.y_m -= 0.04
    assert run(m, m.center()).ok
    assert max(map(abs, sim.offset_in_cell_m())) < 0.012
    assert m.heading is Heading.N and yaw_error_deg(sim, Heading.N) < 1.5


def test_a_fault_stops_the_primitive() -> None:
    spec = parse_map("size: {rows: 3, cols: 3}\nstart: [1, 0]\ngoal: [0, 0]\nobstacles: [[1, 1]]\n")
    sim, m = setup(spec, noise=False)
    outcome = run(m, m.advance())  # drives into the cone: the sim sees the touch
    assert not outcome.ok and outcome.error is NavError.FAULT and "cone" in outcome.detail
    sim.tick(0.3)  # the motors were cut: after a short coast the wheels stand still
    assert sim.state.wheel_radps == pytest.approx([0.0, 0.0], abs=0.05)


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_random_walk_of_200_moves_with_noise(seed: int) -> None:
    """Never loses its cell, never touches a cone, heading within a few degrees."""
    sim, m = setup(SEED_MAP, noise=True, seed=seed)
    rng = random.Random(seed)
    worst_yaw = 0.0
    for move in range(200):
        options = [h for h in Heading if in_bounds(h.step(m.cell), SEED_MAP.rows, SEED_MAP.cols)
                   and h.step(m.cell) not in sim.cones]
        heading = rng.choice(options)
        assert run(m, m.rotate(heading)).ok
        outcome = run(m, m.advance())
        assert outcome.ok, (move, outcome)
        assert sim.true_cell() == m.cell, f"lost the cell at move {move}"
        dx, dy = sim.offset_in_cell_m()
        assert max(abs(dx), abs(dy)) < SEED_MAP.cell_size_m / 4, f"left the inner half at {move}"
        worst_yaw = max(worst_yaw, yaw_error_deg(sim, heading))
    assert sim.faults() == ()
    assert worst_yaw < 4.0
    assert m.squares > 30  # the heading was fixed on the lines, where it may have drifted


def test_without_line_fixes_the_simulated_robot_drifts_off() -> None:
    """The simulator's odometry errors are real: dead reckoning alone loses the robot."""
    sim, m = setup(SEED_MAP, noise=True, seed=0, square_on_lines=False)
    rng = random.Random(0)
    for _ in range(200):
        options = [h for h in Heading if in_bounds(h.step(m.cell), SEED_MAP.rows, SEED_MAP.cols)
                   and h.step(m.cell) not in sim.cones]
        heading = rng.choice(options)
        run(m, m.rotate(heading))
        outcome = run(m, m.advance())
        if not outcome.ok or sim.true_cell() != m.cell or yaw_error_deg(sim, heading) > 10:
            return
    pytest.fail("200 moves by dead reckoning stayed on course: the simulator has no drift")


def test_guarded_advance_stops_for_a_cone_that_appears() -> None:
    spec = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 1]\ngoal: [2, 4]\n"
                     "events: [{t: 0.6, add: [2, 2]}]\n")
    sim, m = setup(spec, noise=True, seed=2)
    outcome = run(m, m.advance(guard=True))
    assert not outcome.ok and outcome.error is NavError.BLOCKED, outcome
    assert m.cell == (2, 1) == sim.true_cell() and sim.faults() == ()
    assert max(map(abs, sim.offset_in_cell_m())) < 0.03
    # Without a cone, a guarded advance is an advance.
    spec2 = parse_map("size: {rows: 5, cols: 5}\nstart: [2, 1]\ngoal: [2, 4]\nobstacles: [[2, 3]]\n")
    sim2, m2 = setup(spec2, noise=True, seed=2)
    assert run(m2, m2.advance(guard=True)).ok and sim2.true_cell() == (2, 2)


class SlowTachos(SimBackend):
    """The simulator with its tachos read only every 0.25 s, as a Bluetooth link gives them;
    a firmware move is done once a read after its stop shows it (as the motors' run state,
    read with the tachos, does over a link)."""

    EVERY_S = 0.25

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._seen, self._seen_t = super().wheel_tachos_deg(), self.t_s
        self._seen_moving = False
        self.seen_yaw_rad = self.state.yaw_rad  # the world's heading as the tachos were read

    def tick(self, dt_s: float) -> None:
        super().tick(dt_s)
        if self.t_s - self._seen_t >= self.EVERY_S - 1e-9:
            self._seen, self._seen_t = super().wheel_tachos_deg(), self.t_s
            self._seen_moving = super().wheels_moving()
            self.seen_yaw_rad = self.state.yaw_rad

    def belief_off_deg(self, m: Motion) -> float:
        """How far the estimate's heading is off the world's as the tachos it has were read
        (while the robot turns, the world's heading now is a tacho interval on)."""
        return abs(math.degrees(wrap_rad(m.est.yaw_rad - self.seen_yaw_rad)))

    def wheels_moving(self) -> bool:
        return super().wheels_moving() or self._seen_moving

    def set_wheel_power(self, left: int, right: int) -> None:
        self._seen_moving = False  # a power cancels a move
        super().set_wheel_power(left, right)

    def wheel_tachos_deg(self) -> tuple[int, int]:
        return self._seen

    def tacho_time_s(self) -> float:
        return self._seen_t

    def tacho_interval_s(self) -> float:
        return self.EVERY_S


def test_with_slow_tachos_a_period_without_new_tachos_is_not_a_wheel_at_rest() -> None:
    """Over a link most control periods bring no tachos: odometry integrates reads, not
    periods, so "the wheels still" compares two reads. A robot still driving is not at rest
    after its first read (it was, by a period without news: a firmware move measured from
    there began with the robot still turning)."""
    sim = SlowTachos(OPEN, SimParams().quiet(), seed=1)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())

    def drive_then_wait() -> Generator[None, None, Outcome]:
        m.hw.set_wheel_power(30, 30)
        yield from m._wait(0.6)
        start = sim.now()
        yield from m._settled(start)  # the wheels driven on all the while
        return Outcome(detail=f"{sim.now() - start:.2f}")

    waited = float(run(m, drive_then_wait()).detail)
    assert waited >= FIRMWARE_SETTLE_S - 0.05, waited  # 0.2 s before
    y0 = m.est.y_m
    assert run(m, m.hold(0.6)).ok and m.est.y_m > y0  # the stop's tail, read at last
    moved = m.est.y_m - (OPEN.start[1] + 0.5) * OPEN.cell_size_m
    assert moved == pytest.approx(sim.state.y_m - (OPEN.start[1] + 0.5) * OPEN.cell_size_m,
                                  abs=0.003)  # odometry took in each read once


def test_with_slow_tachos_a_firmware_move_is_at_rest_on_the_first_read_after_its_stop() -> None:
    """The brick stops a move at its limit, braking: once the read that shows it stopped is
    a coast's time old, the wheels are at rest (a braked motor slows as the move's overshoot
    says). Two reads in a row that agree had to show it, and where the first of them came
    while the wheels still coasted, a third (over Bluetooth ~0.15 s more)."""
    ends: list[float] = []  # each move's settle: how long after the read that showed it stopped
    for wheel_deg in range(60, 200, 10):
        sim = SlowTachos(OPEN, SimParams().quiet(), seed=1)
        m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N,
                   MotionParams())
        assert run(m, m.hold(0.6)).ok
        settled = m._settled

        def timed(since_s: float, each=None):
            yield from settled(since_s, each)
            ends.append(m.est.t_s - since_s)

        m._settled = timed  # type: ignore[method-assign]

        def move():
            yield from m._firmware_move(-wheel_deg, wheel_deg, 30)
            return Outcome()

        assert run(m, move()).ok
        assert sim.state.wheel_radps == pytest.approx([0.0, 0.0], abs=0.02)  # truly at rest
    assert max(ends) < 1.5 * SlowTachos.EVERY_S, ends  # one read on, not two


class MissesLines(SimBackend):
    """The simulator whose light readings skip the next ``misses`` lines: none comes while
    the sensor is over one of them (a host too busy to ask in time, a late reply). With
    ``counts`` False its readings carry no firmware count of the light's changes."""

    def __init__(self, *args, misses: int = 1, counts: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.misses = misses
        self.counts = counts
        self._over = False
        self._white = MotionParams().line_threshold

    def light_since(self, t_s: float, placed: bool = False):
        reading = super().light_since(t_s, placed)
        if not self.counts:
            reading = dataclasses.replace(reading, edges=None)
        white = reading.value >= self._white
        if self.misses and white:
            self._over = True
            return None
        if self._over and not white:
            self._over = False
            self.misses -= 1
        return reading


@pytest.mark.parametrize("square", [True, False])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_line_crossed_between_two_readings_is_found_again(square: bool, seed: int) -> None:
    """Where no firmware counts the light's changes, a run's first line goes by unseen: the
    robot backs up to it, and the run ends in the middle of its last cell, the world
    agreeing; were it not found again, the robot stops near it with no_line."""
    sim = MissesLines(LONG, SimParams(), seed=seed, counts=False)
    m = Motion(sim, LONG.rows, LONG.cols, LONG.cell_size_m, LONG.start, Heading.N, MotionParams())
    outcome = run(m, m.advance(to=(4, 3), square=square))
    assert outcome.ok and m.cell == (4, 3) == sim.true_cell(), outcome
    across, ahead = sim.offset_in_cell_m()
    assert abs(ahead) < 0.015 and m.lines_missed == 1  # each line fixes the run's axis
    assert abs(across) < 0.03 or not square  # (the start's heading is fixed only by squaring)
    assert sim.faults() == ()

    sim = MissesLines(LONG, SimParams(), seed=seed, misses=99, counts=False)
    m = Motion(sim, LONG.rows, LONG.cols, LONG.cell_size_m, LONG.start, Heading.N, MotionParams())
    outcome = run(m, m.advance(to=(4, 3), square=square))
    assert not outcome.ok and outcome.error is NavError.NO_LINE and "backing up" in outcome.detail
    assert sim.true_cell() == LONG.start and sim.faults() == ()  # back where it came from


@pytest.mark.parametrize("square", [True, False])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_line_crossed_between_two_readings_shows_in_the_firmwares_count(
        square: bool, seed: int) -> None:
    """The firmware counts the light's changes: a line no reading fell on is known from the
    two readings around it, the position fixed from where they were, with no backing up; a
    line to square on is come back to. Even with no reading ever on a line the run ends in
    the middle of its last cell, the world agreeing."""
    for misses in (1, 99):
        sim = MissesLines(LONG, SimParams(), seed=seed, misses=misses)
        m = Motion(sim, LONG.rows, LONG.cols, LONG.cell_size_m, LONG.start, Heading.N,
                   MotionParams())
        outcome = run(m, m.advance(to=(4, 3), square=square))
        assert outcome.ok and m.cell == (4, 3) == sim.true_cell(), (misses, outcome)
        across, ahead = sim.offset_in_cell_m()
        assert m.lines_missed == 0 and m.lines_counted == min(misses, 3), m.lines_counted
        assert abs(ahead) < 0.015, (misses, ahead)  # each line fixes the run's axis
        assert sim.faults() == ()
    # (A squaring on a line no reading falls on finds no fix: tried on the next line.)


class SlowTachosMissesLines(SlowTachos, MissesLines):
    """Tachos every 0.25 s, and light readings each period that skip the lines (the firmware
    counting them): each reading newer than the tachos."""


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_line_counted_unseen_is_placed_between_tachos_after_its_readings(seed: int) -> None:
    """The two readings a count shows a line between are placed on the robot's path once
    tachos read after them are in, not carried on past the newest (over Bluetooth that put
    the sensor 1.5-3.7 cm off, and the robot as far); the run's lines, all counted unseen,
    still end it in its last cell's middle."""
    sim = SlowTachosMissesLines(LONG, SimParams(), seed=seed, misses=99)
    m = Motion(sim, LONG.rows, LONG.cols, LONG.cell_size_m, LONG.start, Heading.N, MotionParams())
    placed: list[float] = []
    counted_fix = m._counted_fix

    def placing(before: Reading, after: Reading, *args):
        placed.append(sim.tacho_time_s() - after.t_s)
        return counted_fix(before, after, *args)

    m._counted_fix = placing  # type: ignore[method-assign]
    outcome = run(m, m.advance(to=(4, 3), square=False))
    assert outcome.ok and m.cell == (4, 3) == sim.true_cell(), outcome
    assert m.lines_counted == 3 and placed and min(placed) >= 0.0, placed
    assert abs(sim.offset_in_cell_m()[1]) < 0.015


@pytest.mark.parametrize("seed", [1, 4])
def test_with_slow_tachos_the_firmware_turns_and_drives(seed: int) -> None:
    """Steering by tachos 0.25 s old overshoots; tacho-limited moves stop where asked."""
    sim = SlowTachos(OPEN, SimParams(), seed=seed)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    for turns, heading in enumerate((Heading.E, Heading.S, Heading.W, Heading.N), start=1):
        assert run(m, m.rotate(heading)).ok
        # Where the estimate asked: the firmware stopped within its overshoot's correction.
        assert abs(math.degrees(wrap_rad(m.est.yaw_rad - heading.yaw_rad))) < 2.5, heading
        # The world: that, plus the track's own error (up to ~3 %) piling up over the turns,
        # for the line squaring to fix.
        assert yaw_error_deg(sim, heading) < 2.5 + 0.035 * 90 * turns, heading
    y0 = sim.state.y_m
    assert run(m, m.go_straight(0.20)).ok
    assert sim.state.y_m - y0 == pytest.approx(0.20, abs=0.01)
    assert sim.faults() == ()


@pytest.mark.parametrize("heading", [Heading.N, Heading.E])
@pytest.mark.parametrize("left_m", [0.02, -0.02])
def test_with_slow_tachos_a_straight_to_a_cells_middle_aims_at_its_row(
        heading: Heading, left_m: float) -> None:
    """A firmware move cannot steer: a robot that knows it is 2 cm across its row aims its
    straight to the cell's middle at it, and turns back onto its way after. It drove along
    its way, and ended each one-cell move as far across as it began (over Bluetooth, 2 cm
    and more)."""
    sim = SlowTachos(OPEN, SimParams().quiet(), seed=1, start_heading_rad=heading.yaw_rad)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, heading, MotionParams())
    # Put down left_m to the left of its way, and it knows it.
    dx, dy = -left_m * math.sin(heading.yaw_rad), left_m * math.cos(heading.yaw_rad)
    sim.state.x_m += dx
    sim.state.y_m += dy
    m.est.correct(x_m=m.est.x_m + dx, y_m=m.est.y_m + dy)
    outcome = run(m, m.advance())
    assert outcome.ok and m.cell == heading.step(OPEN.start) == sim.true_cell(), outcome
    across = sim.offset_in_cell_m()[0 if heading.dy else 1]
    assert abs(across) < 0.006, across
    assert yaw_error_deg(sim, heading) < 2.0
    assert sim.faults() == ()


class SlowLink(SlowTachos):
    """The simulator as a Bluetooth link gives it: tachos 0.15 s apart, and each wheel
    command reaches the motors DELAY_S after it was sent (a move is under way from then on,
    as :class:`NxtHardware` says)."""

    EVERY_S = 0.15
    DELAY_S = 0.1

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._due: list[tuple[float, str, tuple]] = []  # when, SimBackend's method, its args

    def _later(self, name: str, *args) -> None:
        self._due.append((self.t_s + self.DELAY_S, name, args))

    def move_wheels(self, left_deg: float, right_deg: float, power: int) -> None:
        self._later("move_wheels", left_deg, right_deg, power)

    def set_wheel_power(self, left: int, right: int) -> None:
        self._later("set_wheel_power", left, right)

    def drive_synced(self, power: int, turn: int = 0) -> None:
        self._later("drive_synced", power, turn)

    def wheels_moving(self) -> bool:
        return any(name == "move_wheels" for _, name, _ in self._due) or super().wheels_moving()

    def command_delay_s(self) -> float:
        return self.DELAY_S

    def tick(self, dt_s: float) -> None:
        while self._due and self._due[0][0] <= self.t_s + 1e-9:
            _, name, args = self._due.pop(0)
            getattr(SimBackend, name)(self, *args)
        super().tick(dt_s)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_over_a_slow_link_a_squarings_passes_follow_one_another_without_a_stop(
        seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each pass of a firmware sweep is sent to reach the brick as the one before it ends, and
    begins where that one was to end: over Bluetooth each stop, seen a round trip late, and the
    next pass's way to the brick cost ~0.4 s. The fix is as good."""
    sim = SlowLink(OPEN, SimParams(), seed=seed)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    # Each pass after the first: how long after the pass before it stopped it reached the
    # motors (0: before it stopped).
    waited: list[float] = []
    stopped: list[float | None] = [None]
    sweeping = [False]
    tick = sim.tick

    def ticked(dt_s: float) -> None:
        moving = sim._moving
        due = [d for d in sim._due if d[1] == "move_wheels" and d[0] <= sim.t_s + 1e-9]
        tick(dt_s)
        if not sweeping[0]:
            return
        if due and stopped[0] is not None:
            waited.append(sim.t_s - dt_s - stopped[0] if not moving else 0.0)
        if moving and not sim._moving:
            stopped[0] = sim.t_s

    sim.tick = ticked  # type: ignore[method-assign]
    sweep = m._firmware_sweep
    fixed: list[float] = []  # the estimate's heading off the world's, the sweep's fix taken

    def watched(nominal: float, reach: float, noted: bool = False, past_m: float | None = None):
        sweeping[0], stopped[0] = True, None
        try:
            return (yield from sweep(nominal, reach, noted, past_m))
        finally:
            sweeping[0] = False

    monkeypatch.setattr(m, "_firmware_sweep", watched)
    monkeypatch.setattr(m, "on_fix", lambda _: fixed.append(sim.belief_off_deg(m)))
    outcome = run(m, m.advance(square=True))
    assert outcome.ok and outcome.squared, outcome
    # Unchained, each pass reached the motors a command's delay after the stop, at least.
    assert len(waited) == 2 and max(waited) < 0.8 * SlowLink.DELAY_S, waited
    assert len(fixed) == 1 and fixed[0] < 1.0, fixed
    assert sim.true_cell() == (2, 3) and sim.faults() == ()


@pytest.mark.parametrize("seed", [1, 4])
def test_with_slow_tachos_a_line_to_square_on_is_crossed_and_come_back_to(seed: int) -> None:
    """A stop on a line by the light is a round trip late: over a slow link the approach had
    to crawl (over Bluetooth ~3.5 cm/s, ~3 s a line). The line is crossed as a run crosses it
    and the robot comes back onto it by a firmware move: at speed on the way, the sensor a
    little past its middle when the sweep begins, and the sweep, by tacho-limited turns,
    finds its fix."""
    sim = SlowTachos(OPEN, SimParams(), seed=seed)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    params = sim.p
    line = (OPEN.start[1] + 1) * OPEN.cell_size_m  # the line's middle, ahead (north)

    def sensor_y() -> float:
        return sim.state.y_m + params.light_offset_m * math.sin(sim.state.yaw_rad)

    edge_mps: list[float] = []  # the sensor's speed as it met the line's near edge
    tick = sim.tick
    at_sweep: list[float] = []  # the sensor's place as the sweep began
    swung: list[float] = []  # the world's heading off the line's normal, while it swept
    ended: list[float] = []  # the estimate's heading error as the squaring ended [deg]

    def ticked(dt_s: float) -> None:
        before = sensor_y()
        tick(dt_s)
        if not edge_mps and before < line - params.line_width_m / 2 <= sensor_y():
            edge_mps.append((sensor_y() - before) / dt_s)
        if at_sweep:
            swung.append(abs(yaw_error_deg(sim, Heading.N)))

    sim.tick = ticked  # type: ignore[method-assign]
    square = m._square_on_line

    def sweep(heading: Heading, straight_next: bool = False, past_m: float | None = None):
        at_sweep.append(sensor_y())
        try:
            return (yield from square(heading, straight_next, past_m))
        finally:
            ended.append(math.degrees(wrap_rad(m.est.yaw_rad - sim.state.yaw_rad)))

    m._square_on_line = sweep  # type: ignore[method-assign]
    outcome = run(m, m.advance(square=True))
    assert outcome.ok and outcome.squared, outcome
    assert edge_mps[0] > 0.1, edge_mps  # a run's speed, not a crawl
    # Past the middle, away from the near edge the sweep finds (there it leaves the line a
    # few degrees either side, and the axle's creep decides: a fix 5 deg wrong).
    assert len(at_sweep) == 1 and 0.0 < at_sweep[0] - line < params.line_width_m / 2, at_sweep
    # Each pass a turn the brick stops where it is told: as far as the edge should be and
    # the margin (ended by readings 0.25 s late, a pass swung on far past it).
    past = (0.5 + ONTO_AHEAD_SHARE) * params.line_width_m
    reach = math.degrees(math.acos(1.0 - past / params.light_offset_m) + FIRMWARE_SWEEP_MARGIN_RAD)
    assert max(swung) < reach + 3.0, (max(swung), reach)
    assert abs(ended[0]) < 1.0, ended  # the fix, against the world
    assert sim.true_cell() == (2, 3) and sim.faults() == ()


def _belief_off_deg(sim: SimBackend, m: Motion) -> float:
    return abs(math.degrees(wrap_rad(m.est.yaw_rad - sim.state.yaw_rad)))


def test_a_fix_far_from_the_belief_alone_is_doubted(monkeypatch) -> None:
    """A sweep that sees the heading 14 deg off, when it can have drifted a degree or two,
    is wrong (over Bluetooth one of some 500 logged did, and lost the robot): not taken;
    the next line squares again, and that fix is taken."""
    import services.robot.primitives as primitives

    sim, m = setup(OPEN, noise=False, heading=Heading.E)
    # Two fixes first: after one, weighed against how the robot was put down, it may have
    # drifted 3-4 deg by the next line.
    assert run(m, m.advance(square=True)).ok and run(m, m.rotate(Heading.W)).ok
    assert run(m, m.advance(square=True)).ok and run(m, m.rotate(Heading.E)).ok
    assert run(m, m.advance()).ok and m.squares >= 2
    assert run(m, m.rotate(Heading.N)).ok
    squares = m.squares
    honest = primitives.heading_error
    wrong = [math.radians(14.0)]

    def once_wrong(*args, **kwargs):
        fix = honest(*args, **kwargs)
        if fix is not None and wrong:
            fix = (fix[0] + wrong.pop(), fix[1])
        return fix

    monkeypatch.setattr(primitives, "heading_error", once_wrong)
    assert run(m, m.advance(square=True)).ok
    assert not wrong and m.fixes_doubted == 1 and m.squares == squares
    assert _belief_off_deg(sim, m) < 1.5
    assert run(m, m.advance()).ok  # squares on its first line: the last sweep gave no fix
    assert m.squares == squares + 1 and _belief_off_deg(sim, m) < 1.0
    assert sim.true_cell() == m.cell == (3, 4)


def _knocked(slow: bool, knock_deg: float = 9.0) -> tuple[SimBackend, Motion]:
    """A robot on a 3x7 arena that has squared on six lines (five fixes at least), turning
    between some (its odometry calibration has learnt from them), in the middle of (1, 2)
    facing N; then turned ``knock_deg`` by a knock its estimate cannot see."""
    spec = parse_map("size: {rows: 7, cols: 3}\nstart: [1, 0]\ngoal: [1, 6]\n")
    sim = SlowTachos(spec, SimParams().quiet(), seed=1) if slow else \
        SimBackend(spec, SimParams().quiet(), seed=1)
    m = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N, MotionParams())
    for heading in (Heading.N, Heading.N, Heading.S, Heading.N, Heading.S, Heading.N):
        assert run(m, m.rotate(heading)).ok and run(m, m.advance(square=True)).ok
    assert m.squares >= 5 and m.cell == (1, 2), (m.squares, m.cell)
    sim.state.yaw_rad += math.radians(knock_deg)
    return sim, m


def test_a_robot_knocked_off_its_heading_takes_the_fix_two_sweeps_agree_on() -> None:
    """The first sweep after the knock sees it, further than the heading can have drifted:
    doubted. The second agrees with it and is taken, not learnt as the wheels' error (learnt,
    the estimate was 1.4 deg off at that cell's middle, and 3.8 deg at the next)."""
    sim, m = _knocked(slow=False)
    fixes = m.squares
    assert run(m, m.advance(square=True)).ok
    assert m.fixes_doubted == 1 and m.squares == fixes and _belief_off_deg(sim, m) > 8.0
    assert run(m, m.advance()).ok  # squares on its first line: the last sweep gave no fix
    assert m.squares == fixes + 1 and _belief_off_deg(sim, m) < 1.0
    assert run(m, m.advance()).ok
    assert yaw_error_deg(sim, Heading.N) < 1.5 and sim.true_cell() == m.cell == (1, 5)
    assert sim.faults() == ()


def test_with_slow_tachos_a_sweep_after_one_without_a_fix_reaches_as_far_as_a_sweep_may(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Aimed by a belief 9 deg off, a firmware sweep's passes (here a margin of 5 deg past where
    the line's edge should be) miss the edge on one side: no fix. The next sweep's passes go
    on up to ``square_sweep_rad`` and find both edges: a fix that sees the knock (doubted, the
    calibration having learnt that the heading drifts less)."""
    import services.robot.primitives as primitives

    sim, m = _knocked(slow=True)
    monkeypatch.setattr(primitives, "FIRMWARE_SWEEP_MARGIN_RAD", math.radians(5.0))
    fixes = m.squares
    assert run(m, m.advance(square=True)).ok
    assert m.squares == fixes and m.fixes_doubted == 0 and _belief_off_deg(sim, m) > 8.0
    assert run(m, m.advance()).ok  # squares again: the last sweep gave no fix
    assert m.fixes_doubted == 1 and m._doubted is not None
    assert math.degrees(m._doubted) == pytest.approx(-9.0, abs=1.0)
    assert sim.true_cell() == m.cell == (1, 4) and sim.faults() == ()


def test_with_slow_tachos_a_robot_knocked_far_off_its_row_finds_the_near_edge_all_the_same(
        ) -> None:
    """Knocked 14 deg unseen, the robot drives a cell on by its belief and ends some 8 cm
    across its row; the next sweep's passes then also meet the line across the row. The
    crossings that put the sensor where it is past the near edge are that edge's: a fix
    that sees the knock (doubted), then one that agrees with it (the outermost crossings
    had given a fix of 0.7 deg, taken, and the robot left its row for good)."""
    sim, m = _knocked(slow=True, knock_deg=14.0)
    # As a cell's drive by its belief leaves it, its line to square on crossed and come back
    # to: 7.8 cm across its row, the sensor 0.7 cm past the line's near edge (the belief,
    # facing its way, has it 1.3 cm past, where the move back onto the line puts it). Put
    # there, not driven there: which of the near edge's crossings a pass meets comes and
    # goes with a few millimetres of the drive.
    p = m.params
    near = m._near_edge_m(Heading.N)
    sim.state.x_m = m.cell_center(m.cell)[0] - 0.078
    sim.state.y_m = near + 0.007 - p.light_offset_m * math.sin(sim.state.yaw_rad)
    m.est.correct(x_m=m.cell_center(m.cell)[0],
                  y_m=near + (0.5 + ONTO_AHEAD_SHARE) * p.line_width_m - p.light_offset_m)
    assert run(m, m._square_on_line(Heading.N)) is False
    assert m.fixes_doubted == 1 and m._doubted is not None
    assert math.degrees(m._doubted) == pytest.approx(-14.0, abs=2.0)
    assert run(m, m.advance()).ok  # squares again: the last sweep's fix was doubted
    assert _belief_off_deg(sim, m) < 1.0


def test_a_goals_last_run_squares_only_where_its_heading_would_not_hold_to_its_end() -> None:
    """Nothing follows a goal's last move: a squaring there would keep the heading for moves
    that never come (over Bluetooth ~4 s of it). Where the heading is due a fix for the next
    move, the last run drives on to its end's middle; where the heading may be so far off that
    the run itself would end a centimetre off (a robot that has not squared yet), it squares.
    (Squared once only, the robot is not that sure of its wheels yet: its first fix is
    weighed against how it was put down. It squares twice first.)"""
    def squared_after_a_turn(final: bool) -> tuple[bool, SimBackend, Motion]:
        sim, m = setup(OPEN, heading=Heading.N)
        assert run(m, m.advance(square=True)).ok and run(m, m.rotate(Heading.S)).ok
        assert run(m, m.advance(square=True)).ok and m.squares == 2
        assert run(m, m.rotate(Heading.E)).ok and run(m, m.rotate(Heading.N)).ok
        assert m._square_due(m.cell_m / 2 + m.params.light_offset_m)  # due, for the next move
        outcome = run(m, m.advance(final=final))
        assert outcome.ok and m.cell == sim.true_cell()
        return outcome.squared, sim, m

    assert squared_after_a_turn(final=False)[0]
    squared, sim, m = squared_after_a_turn(final=True)
    assert not squared and max(abs(v) for v in sim.offset_in_cell_m()) < 0.01
    fresh_sim, fresh = setup(OPEN, heading=Heading.N)
    assert run(fresh, fresh.rotate(Heading.E)).ok  # by the calibration's prior: ~4 deg off
    outcome = run(fresh, fresh.advance(final=True))
    assert outcome.ok and outcome.squared and fresh.cell == fresh_sim.true_cell()


def test_with_slow_tachos_a_look_aside_ends_the_run_where_it_would_look() -> None:
    """On a slow link the mount moves by firmware moves and a sonar reading takes a third of
    a second: the run stops at the look's cell with nothing seen (the navigator turns to
    look, as it does without looks aside), and never drives on past it."""
    spec = parse_map("size: {rows: 5, cols: 4}\nstart: [1, 0]\ngoal: [1, 4]\n"
                     "obstacles: [[2, 1]]\n")
    sim = SlowTachos(spec, SimParams(), seed=1)
    m = Motion(sim, spec.rows, spec.cols, spec.cell_size_m, spec.start, Heading.N, MotionParams())
    outcome = run(m, m.advance(to=(1, 3), looks={(1, 1): Heading.E}, look_settle_deg=6.0))
    assert outcome.ok and outcome.blocked is None, outcome
    assert m.cell == (1, 1) == sim.true_cell() and sim.faults() == ()


def test_with_slow_tachos_the_mount_learns_what_its_firmware_move_overshoots() -> None:
    """The mount points by tacho-limited moves the brick stops, braking past the limit. Its
    first pointing learns by how much: from then on one move a pointing, not a second gentle
    one for what it overshot (over Bluetooth ~0.8 s each), and the head where asked."""
    sim = SlowTachos(OPEN, SimParams().quiet(), seed=1)
    m = Motion(sim, OPEN.rows, OPEN.cols, OPEN.cell_size_m, OPEN.start, Heading.N, MotionParams())
    moves: list[float] = []
    move_mount = sim.move_mount

    def counted(deg: float, power: int) -> None:
        moves.append(deg)
        move_mount(deg, power)

    sim.move_mount = counted  # type: ignore[method-assign]
    per_pointing = []
    for target in (-90.0, 0.0, 90.0, 0.0, -90.0, 0.0):
        before = len(moves)

        def point() -> Generator[None, None, Outcome]:
            yield from m.point_mount(math.radians(target))
            return Outcome()

        assert run(m, point()).ok
        per_pointing.append(len(moves) - before)
        truth = math.degrees(sim.state.mount_motor_rad)
        assert abs(truth - target) <= math.degrees(m.params.mount_tol_rad) + 1.0, (target, truth)
    assert per_pointing[0] == 2, per_pointing  # the first: the brake's overshoot seen, and undone
    assert per_pointing[1:] == [1] * 5, per_pointing
