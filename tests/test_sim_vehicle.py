"""The kinematic car: never tighter than the turning radius, speed within its limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from link.sim.vehicle import Car, CarLimits, CarState


def _circumradius(a, b, c) -> float:
    ab, bc, ca = math.dist(a, b), math.dist(b, c), math.dist(c, a)
    area2 = abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
    return math.inf if area2 < 1e-12 else ab * bc * ca / (2.0 * area2)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-3, 3), st.floats(-50, 50), st.floats(0.005, 0.2)),
        min_size=20,
        max_size=60,
    )
)
def test_never_tighter_than_turning_radius_and_accel_limited(cmds) -> None:
    lim = CarLimits(
        turning_radius_m=2.0, max_speed_mps=1.2, accel_mps2=0.5, decel_mps2=1.0, curvature_rate=1.0
    )
    car = Car(lim, CarState(speed=0.5))
    pts = [(0.0, 0.0)]
    for v_cmd, k_cmd, dt in cmds:
        v0, k0 = car.state.speed, car.state.curvature
        s = car.step(dt, v_cmd, k_cmd)
        assert abs(s.curvature) <= lim.max_curvature + 1e-12
        assert -lim.decel_mps2 * dt - 1e-12 <= s.speed - v0 <= lim.accel_mps2 * dt + 1e-12
        assert 0.0 <= s.speed <= lim.max_speed_mps
        assert abs(s.curvature - k0) <= lim.curvature_rate * dt + 1e-12
        pts.append((s.x, s.y))
    for a, b, c in zip(pts, pts[1:], pts[2:], strict=False):
        if math.dist(a, b) > 1e-3 and math.dist(b, c) > 1e-3:
            assert _circumradius(a, b, c) >= lim.turning_radius_m * (1 - 1e-6)


def test_full_lock_drives_the_circle_of_the_turning_radius() -> None:
    lim = CarLimits(turning_radius_m=2.5, curvature_rate=100.0)
    car = Car(lim, CarState(x=1.0, y=2.0, yaw=0.3, speed=0.5, curvature=1 / 2.5))
    centre = (1.0 - 2.5 * math.sin(0.3), 2.0 + 2.5 * math.cos(0.3))
    dt = 0.05
    n = int(round(2 * math.pi * 2.5 / 0.5 / dt))
    radii = []
    for _ in range(n):
        s = car.step(dt, 0.5, 10.0)
        radii.append(math.dist((s.x, s.y), centre))
    np.testing.assert_allclose(radii, 2.5, atol=1e-9)  # the arcs are exact, whatever dt
    assert math.dist((car.state.x, car.state.y), (1.0, 2.0)) == pytest.approx(0.0, abs=0.03)


def test_speed_ramps_and_braking_distance() -> None:
    car = Car(CarLimits(accel_mps2=0.5, decel_mps2=1.0, max_speed_mps=1.0))
    for _ in range(100):  # 2 s at 0.5 m/s^2 from rest: 1 m/s, 1 m
        car.step(0.02, 5.0, 0.0)
    assert car.state.speed == pytest.approx(1.0)
    assert car.state.x == pytest.approx(1.0, rel=1e-6)
    x0 = car.state.x
    while car.state.speed > 0:
        car.step(0.02, 0.0, 0.0)
    assert car.state.x - x0 == pytest.approx(0.5, rel=1e-6)  # v^2 / 2 d
    assert car.state.odometer_m == pytest.approx(1.5, rel=1e-6)


def test_limits_are_checked() -> None:
    with pytest.raises(ValueError, match="turning_radius_m"):
        CarLimits(turning_radius_m=0.0)
