"""A kinematic car: the true motion of the simulated rover.

State: position of the reference point (the GNSS antenna, on the rear axle), yaw (CCW from
east), speed (< 0 reversing) and path curvature. Each step first moves speed and curvature towards
the commands within the limits (acceleration / deceleration, curvature rate = how fast the
steering turns, |curvature| <= 1 / turning radius), then drives the exact arc of that
curvature. Curvature is held over the step, so the drawn path is a chain of circle arcs none
tighter than the turning radius, whatever the step length. No slip: this is the kinematic
model the planner assumes; tracking errors come from the follower and the GNSS, not physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from link.mavlink.heading import wrap_pi


@dataclass(frozen=True)
class CarLimits:
    turning_radius_m: float = 2.0
    max_speed_mps: float = 1.2
    accel_mps2: float = 0.5
    decel_mps2: float = 1.0
    curvature_rate: float = 1.0  # 1/(m s): 1/R reached from straight in (1/R)/rate seconds

    def __post_init__(self) -> None:
        for name in (
            "turning_radius_m",
            "max_speed_mps",
            "accel_mps2",
            "decel_mps2",
            "curvature_rate",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v}")

    @property
    def max_curvature(self) -> float:
        return 1.0 / self.turning_radius_m


@dataclass
class CarState:
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    speed: float = 0.0  # m/s, + forward, - reverse
    curvature: float = 0.0  # 1/m, + = left
    odometer_m: float = 0.0

    @property
    def yaw_rate(self) -> float:
        return self.speed * self.curvature

    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)


def _toward(value: float, target: float, max_step: float) -> float:
    if target > value:
        return min(target, value + max_step)
    return max(target, value - max_step)


class Car:
    """The kinematic car; :meth:`step` is the only way it moves."""

    def __init__(self, limits: CarLimits, state: CarState | None = None) -> None:
        self.limits = limits
        self.state = state or CarState()

    def step(
        self, dt: float, speed_cmd: float, curvature_cmd: float, *, reverse_ok: bool = False
    ) -> CarState:
        """Move by ``dt``. A negative ``speed_cmd`` drives backwards (at most
        ``max_speed_mps``) when ``reverse_ok``, else it brakes to a stop."""
        if dt <= 0:
            return self.state
        lim, s = self.limits, self.state
        floor = -lim.max_speed_mps if reverse_ok else 0.0
        v_target = min(max(speed_cmd, floor), lim.max_speed_mps)
        # speeding up in the direction of travel, else braking (also through zero)
        faster = abs(v_target) > abs(s.speed) and v_target * s.speed >= 0.0
        rate = lim.accel_mps2 if faster else lim.decel_mps2
        v0 = s.speed
        v1 = _toward(v0, v_target, rate * dt)
        k_target = max(-lim.max_curvature, min(lim.max_curvature, curvature_cmd))
        k = _toward(s.curvature, k_target, lim.curvature_rate * dt)
        k = max(-lim.max_curvature, min(lim.max_curvature, k))
        ds = 0.5 * (v0 + v1) * dt  # exact for the constant acceleration within the step
        dth = k * ds
        if abs(dth) < 1e-9:
            s.x += ds * math.cos(s.yaw + 0.5 * dth)
            s.y += ds * math.sin(s.yaw + 0.5 * dth)
        else:
            r = 1.0 / k
            s.x += r * (math.sin(s.yaw + dth) - math.sin(s.yaw))
            s.y += -r * (math.cos(s.yaw + dth) - math.cos(s.yaw))
        s.yaw = wrap_pi(s.yaw + dth)
        s.speed, s.curvature = v1, k
        s.odometer_m += abs(ds)
        return s
