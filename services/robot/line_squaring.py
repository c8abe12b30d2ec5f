"""Squaring on a line: the heading that one light sensor cannot see, from a sweep across the line.

A single light sensor crossing a line head-on fixes the position along the
motion axis, not the heading. So the robot turns in place both ways over
the line: the sensor, ``light_offset_m`` ahead of the axle, draws an arc and
leaves the line's near edge at two angles, one each side of the line's
normal. Were the axle still, the normal would lie half-way. But unequal
motors make the axle creep forward while the robot turns one way and back
the other way, which skews the arc. Odometry sees that creep: with the
axle's positions s1, s2 along the normal at the two crossings, psi1 and psi2
their headings relative to the nominal one, half-gap h and middle m, the
normal lies at e = m - asin((s2 - s1) / (2 r sin h)).

Pure code: samples in, a heading error out.
"""

from __future__ import annotations

import math

# One sample of the sweep: light [%], heading relative to the nominal one
# [rad], the axle's position along the line's normal [m], and the odometry
# calibration's running totals (turned [rad], driven [m]).
Sample = tuple[int, float, float, tuple[float, float]]
# Where the light crossed the threshold: (heading, axle position, totals).
Edge = tuple[float, float, tuple[float, float]]

EDGE_MARGIN_RAD = math.radians(3)  # a crossing this close to the sweep's end is not trusted
MIN_HALF_GAP_RAD = math.radians(3)


def threshold_share(a: int, b: int, threshold: int) -> float:
    """How far from light ``a`` to light ``b`` the threshold lies (0..1; half way if they
    are the same)."""
    span = b - a
    return 0.5 if span == 0 else max(0.0, min(1.0, (threshold - a) / span))


def crossing(a: Sample, b: Sample, threshold: int) -> Edge:
    """Linear interpolation between two samples at the light threshold."""
    f = threshold_share(a[0], b[0], threshold)

    def lerp(u: float, v: float) -> float:
        return u + f * (v - u)

    return (lerp(a[1], b[1]), lerp(a[2], b[2]), (lerp(a[3][0], b[3][0]), lerp(a[3][1], b[3][1])))


def crossings(samples: list[Sample], threshold: int, max_step_rad: float) -> list[Edge]:
    """Where one pass's light crossed the threshold, between each two samples in a row on
    either side of it; not between two further apart than ``max_step_rad`` of heading (a
    reply that came late): such a crossing is placed within only half of that (over
    Bluetooth, readings 21 deg apart put one 10 deg off its edge's other crossing, and a fix
    2 deg wrong)."""
    return [crossing(a, b, threshold) for a, b in zip(samples, samples[1:])
            if (a[0] >= threshold) != (b[0] >= threshold) and abs(b[1] - a[1]) <= max_step_rad]


def heading_error(edges: list[Edge], sweep_rad: float, light_offset_m: float,
                  max_fix_rad: float, agree_rad: float = math.pi,
                  near_edge_m: float | None = None
                  ) -> tuple[float, tuple[float, float]] | None:
    """The heading error the sweep shows, and the calibration totals at the sweep's middle.

    ``edges`` are the crossings seen while sweeping ``sweep_rad`` either side
    of the nominal heading, each edge once or twice. None when they do not give a
    trustworthy fix: fewer than two, one at the sweep's end, too close together, one
    edge's crossings further apart than ``agree_rad``, or an error over ``max_fix_rad``.
    ``near_edge_m``: where the line's near edge is on the axle positions' axis (it picks
    that edge's crossings where they are not plain).
    """
    if len(edges) < 2:
        return None
    # Each edge may be crossed twice, once each way round: the crossings fall in two
    # groups, either side of the widest gap; a group's mean is its edge, and any lag
    # between a reading and the pose it is put at cancels between the two ways.
    ordered = sorted(edges)
    gap = max(range(1, len(ordered)), key=lambda i: ordered[i][0] - ordered[i - 1][0])
    groups = ordered[:gap], ordered[gap:]
    # Crossings further apart than ``agree_rad`` are not one edge. Groups of them
    # in between the outermost two are the far edge, reached near the nominal heading by
    # a sensor that began the sweep past it (over Bluetooth the move back onto the line
    # ends within about 1 cm): the near edge, crossed each way round, is the outermost
    # groups. One edge's crossings further apart still are not one edge either: a sensor
    # at the line's near edge when the sweep began leaves it a few degrees either side,
    # and the axle's creep puts a crossing near the middle (Bluetooth: the crossings
    # 14.7, 19.9, -19.9 and -2.0 deg; the widest gap split them, a fix 5 deg wrong).
    apart = [0] + [i for i in range(1, len(ordered))
                   if ordered[i][0] - ordered[i - 1][0] > agree_rad] + [len(ordered)]
    if len(apart) > 3:
        clusters = [ordered[a:b] for a, b in zip(apart, apart[1:])]
        groups = clusters[0], clusters[-1]
        # A robot far off its heading and its row (a knock unseen: 14 deg, 8 cm across)
        # also meets the line across its row near the end of a pass, outside the near edge
        # there: of the groups crossed each way round, the two that put the sensor where
        # the estimate had it past the near edge (the sensor leaves the line where its arc
        # has come back that far, at a half-gap h: r (1 - cos h)). The outermost two had
        # put it 2 cm past, the estimate 1.3 cm, and the fix was 13 deg wrong.
        if near_edge_m is not None:
            pairs = [(a, b) for i, a in enumerate(clusters) for b in clusters[i + 1:]
                     if len(a) >= 2 and len(b) >= 2]
            if pairs:
                groups = min(pairs, key=lambda ab: abs(_past_edge_m(ab, light_offset_m,
                                                                    near_edge_m)))
        if min(len(g) for g in groups) < 2:
            return None
    if any(g[-1][0] - g[0][0] > agree_rad for g in groups):
        return None
    psi1, s1, at1 = _mean(groups[0])
    psi2, s2, at2 = _mean(groups[1])
    half = 0.5 * (psi2 - psi1)
    limit = sweep_rad - EDGE_MARGIN_RAD
    if not (-limit < psi1 and psi2 < limit and half > MIN_HALF_GAP_RAD):
        return None
    skew = (s2 - s1) / (2.0 * light_offset_m * math.sin(half))
    error = 0.5 * (psi1 + psi2) - math.asin(max(-1.0, min(1.0, skew)))
    if abs(error) > max_fix_rad:
        return None
    # The error stands at the sweep's middle: what turned and drove since
    # then belongs to the next segment of the calibration.
    return error, (0.5 * (at1[0] + at2[0]), 0.5 * (at1[1] + at2[1]))


def _past_edge_m(groups: tuple[list[Edge], list[Edge]], light_offset_m: float,
                 near_edge_m: float) -> float:
    """How much further past the near edge (at ``near_edge_m``) two groups of crossings, as
    that edge's either side, put the sensor facing the line than the axle's positions at
    them do [m]."""
    (psi1, s1, _), (psi2, s2, _) = _mean(groups[0]), _mean(groups[1])
    seen = light_offset_m * (1.0 - math.cos(0.5 * (psi2 - psi1)))
    return seen - (0.5 * (s1 + s2) + light_offset_m - near_edge_m)


def _mean(group: list[Edge]) -> Edge:
    n = len(group)
    return (sum(e[0] for e in group) / n, sum(e[1] for e in group) / n,
            (sum(e[2][0] for e in group) / n, sum(e[2][1] for e in group) / n))
