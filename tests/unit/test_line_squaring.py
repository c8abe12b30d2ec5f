"""The squaring geometry: a heading error from where a sweep's light crossed a line's edge."""

from __future__ import annotations

import math

import pytest

from services.robot.line_squaring import crossings, heading_error

R = 0.07  # the light sensor ahead of the axle [m]


def edge_angles(error_rad: float, past_m: float) -> tuple[float, float]:
    """Headings (relative to the nominal one) where a sensor ``past_m`` over the near edge
    leaves the line, turning either way, for a robot whose nominal is off by ``error_rad``."""
    half = math.acos(1.0 - past_m / R)
    return error_rad - half, error_rad + half


@pytest.mark.parametrize("error_deg", [-4.0, 0.0, 2.5])
def test_two_edges_give_the_error(error_deg: float) -> None:
    lo, hi = edge_angles(math.radians(error_deg), 0.006)
    fix = heading_error([(hi, 0.0, (0.0, 0.0)), (lo, 0.0, (0.0, 0.0))], math.radians(60), R,
                        math.radians(15))
    assert fix is not None and math.degrees(fix[0]) == pytest.approx(error_deg, abs=1e-6)


def test_crossings_each_way_round_cancel_a_lag() -> None:
    """Readings placed on the path a little late shift each crossing the way the robot
    turned; an edge crossed once each way averages that out, one crossed once does not."""
    error = math.radians(1.0)
    lo, hi = edge_angles(error, 0.006)
    lag = math.radians(1.5)
    # Out (+), back (-) over both edges, and back (+) over the low one again.
    swept = [(hi + lag, 0.0, (0.0, 0.0)), (hi - lag, 0.0, (0.0, 0.0)),
             (lo - lag, 0.0, (0.0, 0.0)), (lo + lag, 0.0, (0.0, 0.0))]
    fix = heading_error(swept, math.radians(60), R, math.radians(15))
    assert fix is not None and fix[0] == pytest.approx(error, abs=1e-9)
    one_way = heading_error(swept[1:3], math.radians(60), R, math.radians(15))
    assert one_way is not None and abs(one_way[0] - error) > math.radians(1.0)


def test_no_fix_from_too_little() -> None:
    sweep, limit = math.radians(60), math.radians(15)
    assert heading_error([], sweep, R, limit) is None
    assert heading_error([(0.3, 0.0, (0.0, 0.0))], sweep, R, limit) is None
    at_the_end = [(math.radians(-20), 0.0, (0.0, 0.0)), (math.radians(59), 0.0, (0.0, 0.0))]
    assert heading_error(at_the_end, sweep, R, limit) is None


def test_no_fix_from_an_edge_whose_crossings_disagree() -> None:
    """One edge crossed twice, far further apart than the readings' spacing explains, is
    not one edge: a sensor at the near edge when the sweep began, the axle creeping, put a
    crossing near the middle (a Bluetooth sweep: 14.7, 19.9, -19.9 and -2.0 deg; the widest
    gap split them into -19.9 and the rest, a fix 5 deg wrong)."""
    sweep, limit, step = math.radians(60), math.radians(15), math.radians(8)
    seen = [(math.radians(d), 0.0, (0.0, 0.0)) for d in (14.7, 19.9, -19.9, -2.0)]
    assert heading_error(seen, sweep, R, limit) is not None  # unguarded: a wrong fix
    assert heading_error(seen, sweep, R, limit, 1.5 * step) is None
    lo, hi = edge_angles(math.radians(1.0), 0.013)
    apart = math.radians(5.0)  # within the spacing: still one edge each
    fine = [(hi - apart, 0.0, (0.0, 0.0)), (hi, 0.0, (0.0, 0.0)),
            (lo, 0.0, (0.0, 0.0)), (lo + apart, 0.0, (0.0, 0.0))]
    fix = heading_error(fine, sweep, R, limit, 1.5 * step)
    assert fix is not None and math.degrees(fix[0]) == pytest.approx(1.0, abs=1e-6)


def test_a_sensor_past_the_far_edge_still_fixes_by_the_near_one() -> None:
    """Begun with the sensor just past the line's far edge, a sweep also crosses the far
    edge near the nominal heading (a Bluetooth sweep under load: 43.0, 42.9, 8.0, -10.5,
    -44.8 and -42.6 deg). The near edge, crossed each way round, is the outermost two
    groups; the far edge between them is left out (the widest gap had split them wrongly,
    and gave no fix)."""
    sweep, limit, agree = math.radians(60), math.radians(15), math.radians(12)
    lo, hi = edge_angles(math.radians(-0.5), 0.0195)
    near = [(hi, 0.0, (0.0, 0.0)), (hi - math.radians(1.0), 0.0, (0.0, 0.0)),
            (lo, 0.0, (0.0, 0.0)), (lo + math.radians(1.0), 0.0, (0.0, 0.0))]
    far = [(math.radians(8.0), 0.0, (0.0, 0.0)), (math.radians(-10.5), 0.0, (0.0, 0.0))]
    fix = heading_error(near + far, sweep, R, limit, agree)
    assert fix is not None and math.degrees(fix[0]) == pytest.approx(-0.5, abs=1e-6)
    # A far-edge group between them but a near edge crossed only once: no fix.
    assert heading_error(near[1:] + far, sweep, R, limit, agree) is None


def test_the_near_edge_is_the_pair_of_groups_that_puts_the_sensor_where_it_is() -> None:
    """A robot knocked 14 deg unseen and some 8 cm across its row: a slow link's sweep (the
    crossings in deg, rounded) met the near edge at 18.7-21.4 each way round and at -45.7,
    and the line across its row at 43.5 and 45.0. The outermost two groups put the sensor
    2 cm past the near edge, where the axle's place puts it 1.3 cm past: the fix was 0.7 deg,
    the truth 14. Told where the near edge is, the pair that agrees is the near edge's."""
    sweep, limit, agree = math.radians(60), math.radians(15), math.radians(12)
    past = 0.013  # the sensor past the near edge, facing the line
    lo, hi = edge_angles(math.radians(-12.0), past)
    axle = 0.0  # on the axle positions' axis; the near edge is then at R - past

    def at(deg: float) -> tuple:
        return (math.radians(deg), axle, (0.0, 0.0))

    near = [at(math.degrees(hi) - 1.3), at(math.degrees(hi) + 1.3), at(math.degrees(hi) + 0.4),
            at(math.degrees(hi) - 0.4), at(math.degrees(lo) + 0.4), at(math.degrees(lo) - 0.4)]
    across = [at(43.5), at(45.0)]  # the line across the row
    unguided = heading_error(near + across, sweep, R, limit, agree)
    assert unguided is not None and abs(math.degrees(unguided[0]) + 12.0) > 10.0
    fix = heading_error(near + across, sweep, R, limit, agree, near_edge_m=R - past)
    assert fix is not None and math.degrees(fix[0]) == pytest.approx(-12.0, abs=0.1)
    # The sensor past the far edge (the test above): the outermost groups still, the far
    # edge's crossed once each side.
    lo, hi = edge_angles(math.radians(-0.5), 0.0195)
    edge = [at(math.degrees(hi)), at(math.degrees(hi) - 1.0), at(math.degrees(lo)),
            at(math.degrees(lo) + 1.0), at(8.0), at(-10.5)]
    fix = heading_error(edge, sweep, R, limit, agree, near_edge_m=R - 0.013)
    assert fix is not None and math.degrees(fix[0]) == pytest.approx(-0.5, abs=1e-6)


def test_a_crossing_between_readings_far_apart_does_not_count() -> None:
    """A Bluetooth sweep's readings (heading in deg, light): out over the high edge, back
    over both, and back over the low edge again, where a late reply left 21 deg between two
    readings. The crossing between those was placed 10 deg off the low edge's other one (at
    -27.7, not -37.4), and the fix came out 2 deg wrong; without it, the low edge is its one
    crossing the other way, and the fix is within a few tenths of a degree."""
    def samples(pairs: list[tuple[float, int]]) -> list:
        return [(light, math.radians(deg), 0.0, (0.0, 0.0)) for deg, light in pairs]

    passes = [samples([(28.3, 56), (32.8, 48), (36.8, 38), (40.9, 35)]),          # out, off
              samples([(39.0, 34), (33.4, 48), (28.0, 61), (-31.3, 61), (-36.9, 52),
                       (-41.3, 39), (-44.8, 35)]),                                  # back, both
              samples([(-46.5, 35), (-40.2, 35), (-18.8, 59), (-16.4, 61)])]       # the gap
    threshold, step = 48, math.radians(8)
    sweep, limit = math.radians(60), math.radians(15)
    kept = [e for taken in passes for e in crossings(taken, threshold, 2.0 * step)]
    every = [e for taken in passes for e in crossings(taken, threshold, math.pi)]
    assert len(every) == 4 and len(kept) == 3
    gapped = [e for e in every if e not in kept][0]
    assert abs(math.degrees(gapped[0]) + 38.2) > 8.0  # the low edge, crossed the other way
    truth = 0.5 * (33.4 - 38.6)  # the two edges' middles as the other crossings put them
    fix_every = heading_error(every, sweep, R, limit, 1.5 * step)
    fix_kept = heading_error(kept, sweep, R, limit, 1.5 * step)
    assert fix_every is not None and abs(math.degrees(fix_every[0]) - truth) > 2.0
    assert fix_kept is not None and abs(math.degrees(fix_kept[0]) - truth) < 0.5
