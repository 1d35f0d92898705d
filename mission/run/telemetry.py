"""The vehicle's position messages: into the filter, and into the run log.

GPS_RAW_INT is the raw fix (the filter's measurement, its 1-sigma from ``h_acc``, its speed
signed by the course and the plan's leg), ATTITUDE the heading, GLOBAL_POSITION_INT the
autopilot's own estimate, logged as telemetry beside the loop's (the loop never drives on it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from link.mavlink.heading import plan_yaw_from_heading_deg, plan_yaw_from_mavlink_yaw
from mission.geo import EnuFrame
from mission.run.estimator import ToolEstimator
from mission.run.route import Route
from mission.run.vehicle import VehicleState


class Telemetry:
    def __init__(
        self,
        frame: EnuFrame,
        estimator: ToolEstimator,
        route: Route,
        vehicle: VehicleState,
        target_wp: Callable[[], int],
        clock: Callable[[], float],
    ) -> None:
        self.frame, self.estimator, self.route, self.vehicle = frame, estimator, route, vehicle
        self._target_wp, self._clock = target_wp, clock
        self.log: Any = None  # the RunLogWriter once the run log is open

    def _lt(self, t: float) -> float:
        return t + (self.vehicle.epoch_offset_s or 0.0)

    def on_gps_raw_int(self, msg: Any) -> None:
        self.vehicle.on_gps_raw(msg)
        if msg.fix_type < 3:
            return
        est = self.estimator
        t = msg.time_usec / 1e6 if msg.time_usec < 1e12 else self._clock()
        lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0
        x, y, _ = self.frame.to_enu(lat, lon)
        h_acc = getattr(msg, "h_acc", 0) or 0
        sigma = h_acc / 1000.0 if h_acc > 0 else (msg.eph / 100.0 if msg.eph != 65535 else 1.0)
        speed = msg.vel / 100.0 if msg.vel != 65535 else None
        if speed is not None:
            yaw = float(est.state[2]) if est.initialised else None
            speed *= self.route.speed_sign(msg.cog, yaw, self._target_wp())
        est.update_fix(t, float(x), float(y), sigma, speed)
        if self.log is not None:
            self.log.fix(lat, lon, alt, horizontal_accuracy_m=sigma, t=self._lt(t))
            if est.initialised:
                ex, ey, eyaw = est.predict_pose(est.t)
                self.log.estimate(ex, ey, eyaw, est.tool_covariance(), t=self._lt(t))

    def on_attitude(self, msg: Any) -> None:
        self.estimator.update_heading(
            msg.time_boot_ms / 1000.0, float(plan_yaw_from_mavlink_yaw(msg.yaw))
        )

    def on_global_position_int(self, msg: Any) -> None:
        if self.log is None:
            return
        v = self.vehicle
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        x, y, _ = self.frame.to_enu(lat, lon)
        hdg = msg.hdg / 100.0 if msg.hdg != 65535 else math.nan
        yaw = float(plan_yaw_from_heading_deg(hdg)) if math.isfinite(hdg) else math.nan
        self.log.telemetry(
            lat=lat,
            lon=lon,
            alt=msg.alt / 1000.0,
            x=float(x),
            y=float(y),
            yaw=yaw,
            heading_deg=hdg,
            ground_speed_mps=math.hypot(msg.vx, msg.vy) / 100.0,
            mission_seq=v.mission_seq,
            mode=v.mode_name,
            armed=v.armed,
            gps_fix_type=v.fix_type,
            satellites=v.satellites,
            t=self._lt(msg.time_boot_ms / 1000.0),
        )
