"""What the simulated sensors see, as pure geometry (no noise): the light spot and the sonar beam."""

from __future__ import annotations

import math
from typing import Iterable

from common.cells import Cell

SONAR_MAX_M = 2.55  # the NXT ultrasonic sensor reads 0..255 cm; 255 is "no echo"


def line_coverage(x_m: float, y_m: float, width_m: float, height_m: float, cell_m: float,
                  line_width_m: float, spot_m: float) -> float:
    """Fraction of a light sensor's spot (radius ``spot_m``) on white at (x, y).

    White lines ``line_width_m`` wide run along every cell border; outside the
    arena the floor is green.
    """
    if not (0.0 <= x_m <= width_m and 0.0 <= y_m <= height_m):
        return 0.0
    dx = abs(x_m - round(x_m / cell_m) * cell_m)
    dy = abs(y_m - round(y_m / cell_m) * cell_m)
    d = min(dx, dy)
    half = line_width_m / 2.0
    return max(0.0, min(1.0, (half + spot_m - d) / (2.0 * spot_m)))


def sonar_range_cm(x_m: float, y_m: float, beam_rad: float, cones: Iterable[Cell], cell_m: float,
                   cone_radius_m: float, half_beam_rad: float,
                   bodies: Iterable[tuple[float, float]] = (), body_radius_m: float = 0.0) -> float:
    """Range to the nearest cone (or other robot's body) surface inside the beam [cm]; 255 if
    none within 2.55 m.

    Cones stand at the centres of their cells; ``bodies`` are other robots'
    centres, each a circle of ``body_radius_m``. A circle is in the beam when
    its centre lies within ``half_beam_rad`` of the beam's axis, widened by
    the circle's own angular radius.
    """
    circles = [((cx + 0.5) * cell_m, (cy + 0.5) * cell_m, cone_radius_m) for cx, cy in cones]
    circles += [(bx, by, body_radius_m) for bx, by in bodies]
    best = SONAR_MAX_M
    cos_b, sin_b = math.cos(beam_rad), math.sin(beam_rad)
    for cx, cy, r in circles:
        vx = cx - x_m
        vy = cy - y_m
        d = math.hypot(vx, vy)
        if d - r >= best or d <= r:
            continue
        along = vx * cos_b + vy * sin_b
        if along <= 0.0:
            continue
        off = math.atan2(abs(vx * sin_b - vy * cos_b), along)
        if off <= half_beam_rad + math.asin(min(1.0, r / d)):
            best = d - r
    return best * 100.0 if best < SONAR_MAX_M else 255.0
