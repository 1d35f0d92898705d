"""MAVLink heading (clockwise from north) <-> plan yaw (counter-clockwise from east)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from link.mavlink import heading as h

# (plan yaw, compass heading in degrees): east, north, west, south, north-east
CARDINAL = [
    (0.0, 90.0),
    (math.pi / 2, 0.0),
    (math.pi, 270.0),
    (-math.pi / 2, 180.0),
    (math.pi / 4, 45.0),
]

angles = st.floats(-20.0, 20.0, allow_nan=False)


@pytest.mark.parametrize(("yaw", "deg"), CARDINAL)
def test_cardinal_directions(yaw: float, deg: float) -> None:
    assert h.heading_deg_from_plan_yaw(yaw) == pytest.approx(deg, abs=1e-9)
    assert h.cdeg_from_plan_yaw(yaw) == round(deg * 100) % 36000
    back = h.plan_yaw_from_heading_deg(deg)
    assert math.cos(back - yaw) == pytest.approx(1.0)
    att = h.mavlink_yaw_from_plan_yaw(yaw)
    assert -math.pi < att <= math.pi
    assert math.degrees(att) % 360.0 == pytest.approx(deg % 360.0, abs=1e-9)


@given(angles)
def test_round_trips(yaw: float) -> None:
    y = h.wrap_pi(yaw)
    assert -math.pi < y <= math.pi
    for there, back in [
        (h.mavlink_yaw_from_plan_yaw, h.plan_yaw_from_mavlink_yaw),
        (h.heading_deg_from_plan_yaw, h.plan_yaw_from_heading_deg),
    ]:
        r = back(there(yaw))
        assert math.sin(r - yaw) == pytest.approx(0.0, abs=1e-9)
        assert math.cos(r - yaw) == pytest.approx(1.0, abs=1e-9)
    c = h.cdeg_from_plan_yaw(yaw)
    assert 0 <= c <= 35999
    assert abs(math.remainder(h.plan_yaw_from_cdeg(c) - yaw, 2 * math.pi)) <= math.radians(0.005)


@given(angles)
def test_turning_left_lowers_the_compass_heading(yaw: float) -> None:
    d = 0.01
    delta = h.heading_deg_from_plan_yaw(yaw + d) - h.heading_deg_from_plan_yaw(yaw)
    assert math.remainder(delta, 360.0) == pytest.approx(-math.degrees(d), abs=1e-6)
    assert h.mavlink_rate_from_plan_rate(0.3) == -0.3
    assert h.plan_rate_from_mavlink_rate(h.mavlink_rate_from_plan_rate(0.3)) == 0.3


def test_unknown_heading_and_arrays() -> None:
    assert math.isnan(h.plan_yaw_from_cdeg(h.UNKNOWN_CDEG))
    yaws = np.array([c[0] for c in CARDINAL])
    np.testing.assert_allclose(
        h.heading_deg_from_plan_yaw(yaws), [c[1] for c in CARDINAL], atol=1e-9
    )
    assert h.cdeg_from_plan_yaw(yaws).dtype.kind == "i"


def test_velocity_frames() -> None:
    n, e, d = h.ned_from_enu(1.0, 2.0, 3.0)
    assert (n, e, d) == (2.0, 1.0, -3.0)
    assert h.enu_from_ned(n, e, d) == (1.0, 2.0, 3.0)
