"""geodesy.angles: each wrap's range at its edges (+-pi, 2 pi, -0.0) and the exact formulas
its callers (planner.dubins, link.mavlink.heading, mission.run.estimator, planner.lawnmower,
planner.behavioral.turns) relied on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geodesy.angles import wrap_2pi, wrap_angle, wrap_pi, wrap_pi_atan2

PI = math.pi


def test_wrap_angle_is_half_open_at_plus_pi():
    out = wrap_angle(np.array([PI, -PI, 3 * PI, -3 * PI, 2 * PI, -2 * PI, 0.0, -0.0]))
    assert out.tolist() == [-PI, -PI, -PI, -PI, 0.0, 0.0, 0.0, 0.0]
    assert not np.signbit(wrap_angle(-0.0))  # -0.0 comes back as +0.0
    assert isinstance(wrap_angle(1.0), np.floating)  # a numpy value even for a scalar


def test_wrap_pi_is_half_open_at_minus_pi():
    assert wrap_pi(PI) == PI
    assert wrap_pi(-PI) == PI
    assert wrap_pi(3 * PI) == PI
    assert wrap_pi(2 * PI) == 0.0 and wrap_pi(-2 * PI) == 0.0
    assert wrap_pi(-0.0) == 0.0 and not math.copysign(1.0, wrap_pi(-0.0)) < 0
    assert type(wrap_pi(1.0)) is float
    assert isinstance(wrap_pi(np.array([1.0, 7.0])), np.ndarray)


def test_wrap_2pi_never_returns_2pi():
    assert wrap_2pi(2 * PI) == 0.0
    assert wrap_2pi(-1e-20) == 0.0  # np.mod would give exactly 2 pi here
    assert wrap_2pi(-PI) == PI and wrap_2pi(PI) == PI
    assert wrap_2pi(-0.0) == 0.0
    assert type(wrap_2pi(1.0)) is float


def test_wrap_pi_atan2_keeps_both_ends_and_the_sign_of_zero():
    assert wrap_pi_atan2(PI) == PI
    assert wrap_pi_atan2(-PI) == -PI
    assert math.copysign(1.0, wrap_pi_atan2(-0.0)) < 0
    assert abs(wrap_pi_atan2(2 * PI)) < 1e-15
    assert type(wrap_pi_atan2(1.0)) is float


@pytest.mark.parametrize("x", np.linspace(-20.0, 20.0, 401).tolist())
def test_the_conventions_agree_away_from_the_cut(x):
    a, b, c = float(wrap_angle(x)), wrap_pi(x), wrap_pi_atan2(x)
    assert -PI <= a < PI and -PI < b <= PI and -PI <= c <= PI
    if abs(abs(a) - PI) > 1e-9:
        assert a == pytest.approx(b, abs=1e-12) and a == pytest.approx(c, abs=1e-12)
    assert wrap_2pi(x) == pytest.approx(a % (2 * PI), abs=1e-12)


def test_callers_use_these_functions():
    from link.mavlink import heading
    from mission.run import estimator
    from planner import dubins, geometry, lawnmower
    from planner.behavioral import turns

    assert dubins.wrap_angle is wrap_angle and geometry.wrap_angle is wrap_angle
    assert turns.wrap_angle is wrap_angle and lawnmower.wrap_pi_atan2 is wrap_pi_atan2
    assert heading.wrap_pi is wrap_pi and heading.wrap_2pi is wrap_2pi
    assert estimator.wrap_pi is wrap_pi_atan2
