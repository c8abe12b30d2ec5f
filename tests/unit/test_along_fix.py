"""A line counted between two readings, weighed against odometry (services.robot.along_fix)."""

from __future__ import annotations

import math

import pytest

from services.robot.along_fix import SCALE_SD, AlongSpread, counted_error


def test_a_span_holding_nought_leaves_a_good_estimate_near_where_it_was() -> None:
    """Over Bluetooth a span 6 cm wide, odometry good to 3 mm: the span's middle would move the
    estimate 2.7 cm; weighed, it moves it under 1 mm, and is as sure as odometry."""
    error, sd = counted_error(-0.004, 0.058, 0.003, 0.003)
    assert abs(error) < 0.001 and sd == pytest.approx(0.003, rel=0.15)


def test_a_span_with_odometry_unsure_gives_its_middle() -> None:
    error, sd = counted_error(-0.004, 0.058, 0.2, 0.003)
    assert error == pytest.approx(0.027, abs=0.001)
    assert sd == pytest.approx(0.062 / math.sqrt(12.0), rel=0.1)  # a flat span's spread


def test_a_span_clear_of_nought_puts_the_error_in_it() -> None:
    """After a run across, odometry unsure (2 cm): the span [2.9, 3.8] cm holds the truth
    (2.8 cm in a Bluetooth walk), and the error lands in it, either way."""
    error, sd = counted_error(0.029, 0.038, 0.02, 0.003)
    assert 0.029 < error < 0.034 and sd < 0.004
    error, _ = counted_error(-0.038, -0.029, 0.02, 0.003)
    assert -0.034 < error < -0.029


def test_a_span_far_beyond_a_narrow_prior_meets_it_half_way() -> None:
    """Weights past what a float holds (50 sds from both the prior and the span) are summed
    in logs: prior and span's edge, each 1 mm sure, meet half way."""
    error, sd = counted_error(0.05, 0.06, 0.001, 0.001)
    assert error == pytest.approx(0.025, abs=0.0005) and sd == pytest.approx(0.0007, abs=0.0002)


def test_the_spread_grows_along_by_the_scale_and_across_by_the_heading() -> None:
    spread = AlongSpread(0.002)
    spread.moved(0.0, 0.5, math.radians(1.0))  # half a metre north, heading good to 1 deg
    assert spread.sd_m[1] == pytest.approx(0.002 + SCALE_SD * 0.5)
    assert spread.sd_m[0] == pytest.approx(0.002 + math.radians(1.0) * 0.5)
    spread.fixed(0, 0.003)
    assert spread.sd_m == [0.003, pytest.approx(0.002 + SCALE_SD * 0.5)]
