"""Where a line counted between two readings puts the robot: that span, weighed against odometry.

A line the light sensor crossed between two readings shows only in the
firmware's count of the light's changes (EDGE mode): the sensor met the
line's near edge somewhere between where it was at the two. So the
estimate's error along the way lies in a span [low, high] (belief minus
truth, in the direction of travel). Over Bluetooth that span is 1-6 cm wide
(the readings 0.1-0.4 s apart at 0.25 m/s), while odometry since the last
line seen is seldom more than half a centimetre off: the span's middle,
taken alone, put the robot up to 2.3 cm off where it had been right.

So the span is one measurement and odometry another: the error's prior is
normal, N(0, prior_sd) (:class:`AlongSpread` follows how far each axis may
have drifted since its last fix), and the span's likelihood is flat inside
and falls off over ``blur`` at its ends (where a reading is placed, and the
count's own threshold). The fix is the posterior's mean: near nought where
the span holds it and odometry is good, the span's middle where odometry
knows little, the span's nearer end where the span lies clear of the prior.
Pure code.
"""

from __future__ import annotations

import math

# Driving along an axis, its estimate drifts with the wheels' mean radius error (NXT
# wheels' radii differ by ~1 %, and odometry learns only their difference) [1].
SCALE_SD = 0.01
GRID_POINTS = 241  # the posterior's mean by a sum over this many points


class AlongSpread:
    """How far the position estimate may be off on each of x and y (one sd) [m].

    Each axis' spread grows as the robot moves: along its motion by the
    scale error, across it by the heading's spread; a line's fix on an axis
    sets that axis' spread to the fix's. Spreads add linearly (both errors
    are systematic over a run), which errs on the wide side.
    """

    def __init__(self, sd_m: float) -> None:
        self.sd_m = [sd_m, sd_m]

    def moved(self, dx_m: float, dy_m: float, heading_sd_rad: float) -> None:
        """The estimate moved by (``dx_m``, ``dy_m``), its heading good to ``heading_sd_rad``."""
        self.sd_m[0] += SCALE_SD * abs(dx_m) + heading_sd_rad * abs(dy_m)
        self.sd_m[1] += SCALE_SD * abs(dy_m) + heading_sd_rad * abs(dx_m)

    def fixed(self, axis: int, sd_m: float) -> None:
        """A fix on ``axis`` (0: x, 1: y), good to ``sd_m``."""
        self.sd_m[axis] = sd_m


def _log_upper(z: float) -> float:
    """log P(Z > z) of a standard normal, also far in its tail."""
    if z < 20.0:
        return math.log(0.5 * math.erfc(z / math.sqrt(2.0)))
    return -0.5 * z * z - math.log(z * math.sqrt(2.0 * math.pi))  # its asymptote


def _log_between(a: float, b: float) -> float:
    """log P(a < Z < b) of a standard normal (a < b), also where both lie far in one tail."""
    if a > 0.0:  # both in the upper tail: P(Z > a) - P(Z > b)
        la, lb = _log_upper(a), _log_upper(b)
    elif b < 0.0:  # both in the lower one, by symmetry
        la, lb = _log_upper(-b), _log_upper(-a)
    else:
        return math.log(max(1e-300, 1.0 - math.exp(_log_upper(b)) - math.exp(_log_upper(-a))))
    return la + math.log(max(1e-300, -math.expm1(lb - la)))


def counted_error(low_m: float, high_m: float, prior_sd_m: float,
                  blur_m: float) -> tuple[float, float]:
    """The estimate's error (mean, sd) [m] given that it lies in [``low_m``, ``high_m``],
    each end good to ``blur_m``, and a prior N(0, ``prior_sd_m``)."""
    low, high = min(low_m, high_m), max(low_m, high_m)
    sd = max(prior_sd_m, 1e-4)
    blur = max(blur_m, 1e-4)
    lo = min(low, -4.0 * sd) - 4.0 * blur
    hi = max(high, 4.0 * sd) + 4.0 * blur
    step = (hi - lo) / (GRID_POINTS - 1)
    grid = [lo + i * step for i in range(GRID_POINTS)]
    # In logs: a span clear of a narrow prior leaves weights past what a float holds.
    logs = [-0.5 * (e / sd) ** 2 + _log_between((low - e) / blur, (high - e) / blur)
            for e in grid]
    top = max(logs)
    weights = [math.exp(v - top) for v in logs]
    total = sum(weights)
    mean = sum(w * e for w, e in zip(weights, grid)) / total
    var = sum(w * (e - mean) ** 2 for w, e in zip(weights, grid)) / total
    return mean, math.sqrt(var)
