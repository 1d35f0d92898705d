"""The vehicle clock as the companion sees it: follows a sped-up clock, never runs back."""

from __future__ import annotations

import pytest

from mission.run.clock import VehicleClock


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.mark.parametrize("speedup", [1.0, 20.0])
def test_measured_rate_tracks_a_sped_up_vehicle_with_jittery_delivery(speedup):
    wall = FakeWall()
    clock = VehicleClock(wall=wall)
    delays = [0.001, 0.004, 0.0, 0.002, 0.003]
    for k in range(200):  # 10 Hz of vehicle time for 20 vehicle seconds
        t_vehicle = 0.1 * k
        wall.t = 100.0 + t_vehicle / speedup + delays[k % len(delays)]
        clock.observe(t_vehicle)
    assert clock.rate == pytest.approx(speedup, rel=0.02)
    wall.t += 0.05 / speedup
    true_now = (wall.t - 100.0) * speedup  # the vehicle's clock started at wall 100
    # the least-delayed readings (0 ms here) define the offset: jitter does not show
    assert clock.now() == pytest.approx(true_now, abs=0.002 * speedup)


def test_announced_rate_and_monotonic_readings():
    wall = FakeWall()
    clock = VehicleClock(rate=10.0, fixed=True, wall=wall)
    assert not clock.synced and clock.now() == 0.0
    clock.observe(5.0)
    wall.t += 0.1
    assert clock.now() == pytest.approx(6.0)
    clock.observe(5.5)  # a late, old reading must not pull the clock back
    assert clock.now() >= 6.0


def test_a_vehicle_clock_restart_is_followed():
    wall = FakeWall()
    clock = VehicleClock(rate=1.0, wall=wall)
    clock.observe(500.0)
    wall.t += 1.0
    clock.observe(0.5)  # rebooted
    assert clock.now() == pytest.approx(0.5)
    assert clock.resyncs == 1
