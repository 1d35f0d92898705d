"""Where the tool is: an extended Kalman filter over GNSS position and heading.

State ``[x, y, yaw, v, omega]`` of the GNSS antenna (ENU metres, yaw CCW from east, speed
along the heading, yaw rate) with a unicycle motion model: the rover drives along its heading,
which is what lets the filter carry a heading measurement into the position between fixes.
``v`` is signed: negative while reversing (a reverse spur), where the yaw is still where the
body faces and the caller passes the ground speed negated (see mission/run/loop.py). Process
noise is white longitudinal and yaw acceleration. The filter runs on the vehicle's clock
(:mod:`mission.run.clock`): measurements are applied at their own timestamps, and
:meth:`ToolEstimator.predict_pose` looks ahead to when a trigger will act, without changing
the state. A fix further than ``gate_sigma`` standard deviations from the prediction is
rejected (a GNSS jump), unless several in a row are, which means the filter is the one that
is wrong: then it restarts from the fix.

The tool centre is ``antenna_to_tool_m`` ahead of the antenna along the heading
(:class:`link.can.footprint.ToolFootprint`, the same geometry the tool uses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from geodesy.angles import wrap_pi_atan2 as wrap_pi

Pose3 = tuple[float, float, float]

X, Y, YAW, V, W = range(5)


@dataclass(frozen=True)
class EstimatorConfig:
    accel_sigma: float = 0.2  # m/s^2, white longitudinal acceleration (a rover cruises)
    yaw_accel_sigma: float = 0.5  # rad/s^2, white yaw acceleration
    heading_sigma_rad: float = math.radians(0.5)  # heading measurement, 1 sigma
    min_gnss_sigma_m: float = 0.005  # floor under the receiver's reported accuracy
    speed_sigma_mps: float = 0.05  # ground-speed measurement, 1 sigma
    gate_sigma: float = 6.0  # fixes beyond this Mahalanobis distance are rejected
    max_rejects: int = 5  # ... unless this many in a row: then restart from the fix
    max_predict_s: float = 5.0  # prediction horizon cap (a stale filter must not fly off)


def advance(x: np.ndarray, dt: float) -> np.ndarray:
    """The unicycle state after ``dt`` at constant speed and yaw rate (an exact arc)."""
    yaw, v, w = x[YAW], x[V], x[W]
    half = 0.5 * w * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
    out = x.copy()
    out[X] += chord * math.cos(yaw + half)
    out[Y] += chord * math.sin(yaw + half)
    out[YAW] = wrap_pi(yaw + w * dt)
    return out


def jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    """d advance / d x (small-angle chord: the heading change per step is tiny)."""
    yaw, v, w = x[YAW], x[V], x[W]
    ym = yaw + 0.5 * w * dt
    c, s = math.cos(ym), math.sin(ym)
    F = np.eye(5)
    F[X, YAW], F[X, V], F[X, W] = -v * dt * s, dt * c, -0.5 * v * dt * dt * s
    F[Y, YAW], F[Y, V], F[Y, W] = v * dt * c, dt * s, 0.5 * v * dt * dt * c
    F[YAW, W] = dt
    return F


class _Ekf(ExtendedKalmanFilter):
    """filterpy's EKF with the unicycle model as its state transition."""

    dt = 0.0

    def predict_x(self, u=0):
        self.x = advance(self.x, self.dt)


def _h_pos(x: np.ndarray) -> np.ndarray:
    return x[[X, Y]]


_H_POS = np.zeros((2, 5))
_H_POS[0, X] = _H_POS[1, Y] = 1.0
_H_POSV = np.zeros((3, 5))
_H_POSV[0, X] = _H_POSV[1, Y] = _H_POSV[2, V] = 1.0
_H_YAW = np.zeros((1, 5))
_H_YAW[0, YAW] = 1.0
_H_V = np.zeros((1, 5))
_H_V[0, V] = 1.0


def _yaw_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    return np.array([wrap_pi(float(z[0] - hx[0]))])


class ToolEstimator:
    """Antenna state from GNSS and heading; tool-centre pose at any time."""

    def __init__(
        self, antenna_to_tool_m: float = 0.0, config: EstimatorConfig | None = None
    ) -> None:
        self.config = config or EstimatorConfig()
        self.antenna_to_tool_m = antenna_to_tool_m
        self._kf = _Ekf(dim_x=5, dim_z=2)
        self.t: float | None = None  # filter time (vehicle seconds)
        self.last_fix_t: float | None = None
        self.last_heading_t: float | None = None
        self._pending_yaw: float | None = None  # heading seen before the first fix
        self._rejects = 0
        self.rejected_fixes = 0
        self.restarts = 0

    # -- state --------------------------------------------------------------------------

    @property
    def initialised(self) -> bool:
        return self.t is not None

    @property
    def state(self) -> np.ndarray:
        return self._kf.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._kf.P.copy()

    @property
    def speed(self) -> float:
        return float(self._kf.x[V]) if self.initialised else 0.0

    def fix_age(self, now: float) -> float:
        """Vehicle seconds since the last accepted GNSS fix (inf before the first)."""
        return math.inf if self.last_fix_t is None else now - self.last_fix_t

    # -- filter steps -------------------------------------------------------------------

    def _predict(self, t: float) -> None:
        assert self.t is not None
        dt = t - self.t
        if dt <= 0:
            return  # a measurement older than the state is applied at the state's time
        dt = min(dt, self.config.max_predict_s)
        cfg = self.config
        F = jacobian(self._kf.x, dt)
        c, s = math.cos(self._kf.x[YAW]), math.sin(self._kf.x[YAW])
        G = np.zeros((5, 2))
        G[X, 0], G[Y, 0], G[V, 0] = 0.5 * dt * dt * c, 0.5 * dt * dt * s, dt
        G[YAW, 1], G[W, 1] = 0.5 * dt * dt, dt
        self._kf.F = F
        self._kf.Q = G @ np.diag([cfg.accel_sigma**2, cfg.yaw_accel_sigma**2]) @ G.T
        self._kf.dt = dt
        self._kf.predict()
        self.t = t

    def _start(self, t: float, x: float, y: float, sigma: float) -> None:
        yaw = self._pending_yaw if self._pending_yaw is not None else 0.0
        self._kf.x = np.array([x, y, yaw, 0.0, 0.0])
        yaw_var = self.config.heading_sigma_rad**2 if self._pending_yaw is not None else math.pi**2
        self._kf.P = np.diag([sigma**2, sigma**2, yaw_var, 1.0, 0.25])
        self.t = t
        self.last_fix_t = t
        self._rejects = 0

    def update_fix(
        self, t: float, x: float, y: float, sigma_m: float, speed_mps: float | None = None
    ) -> bool:
        """A GNSS fix of the antenna (ENU) with its 1-sigma accuracy, and the receiver's
        ground speed if it has one, signed along the heading (one filter update for both);
        False if rejected."""
        sigma = max(float(sigma_m), self.config.min_gnss_sigma_m) if math.isfinite(sigma_m) else 1.0
        if self.t is None:
            self._start(t, x, y, sigma)
            return True
        self._predict(t)
        R = np.eye(2) * sigma**2
        z = np.array([x, y])
        innov = z - _h_pos(self._kf.x)
        S = _H_POS @ self._kf.P @ _H_POS.T + R
        d2 = float(innov @ np.linalg.solve(S, innov))
        if d2 > self.config.gate_sigma**2:
            self._rejects += 1
            self.rejected_fixes += 1
            if self._rejects < self.config.max_rejects:
                return False
            self.restarts += 1
            self._pending_yaw = float(self._kf.x[YAW])  # keep the heading, restart the position
            self._start(t, x, y, sigma)
            return True
        self._rejects = 0
        if speed_mps is not None and math.isfinite(speed_mps):
            z = np.array([x, y, speed_mps])
            R = np.diag([sigma**2, sigma**2, self.config.speed_sigma_mps**2])
            self._kf.update(z, lambda _x: _H_POSV, lambda s: s[[X, Y, V]], R=R)
        else:
            self._kf.update(z, lambda _x: _H_POS, _h_pos, R=R)
        self._kf.x[YAW] = wrap_pi(self._kf.x[YAW])
        self.last_fix_t = max(t, self.last_fix_t or t)
        return True

    def update_heading(self, t: float, yaw: float, sigma_rad: float | None = None) -> None:
        """A heading measurement (rad, CCW from east)."""
        if not math.isfinite(yaw):
            return
        if self.t is None:
            self._pending_yaw = yaw
            return
        self._predict(t)
        sigma = self.config.heading_sigma_rad if sigma_rad is None else sigma_rad
        self._kf.update(
            np.array([yaw]),
            lambda _x: _H_YAW,
            lambda x: x[[YAW]],
            R=np.array([[sigma**2]]),
            residual=_yaw_residual,
        )
        self._kf.x[YAW] = wrap_pi(self._kf.x[YAW])
        self.last_heading_t = t

    def update_speed(self, t: float, speed_mps: float) -> None:
        """A ground-speed measurement (m/s along the heading: negative when reversing)."""
        if self.t is None or not math.isfinite(speed_mps):
            return
        self._predict(t)
        self._kf.update(
            np.array([speed_mps]),
            lambda _x: _H_V,
            lambda x: x[[V]],
            R=np.array([[self.config.speed_sigma_mps**2]]),
        )
        self._kf.x[YAW] = wrap_pi(self._kf.x[YAW])

    # -- looking ahead -------------------------------------------------------------------

    def predict_antenna(self, t: float) -> Pose3:
        """Antenna pose at vehicle time ``t`` (state unchanged)."""
        if self.t is None:
            raise RuntimeError("no GNSS fix yet")
        dt = min(max(t - self.t, 0.0), self.config.max_predict_s)
        x = advance(self._kf.x, dt)
        return float(x[X]), float(x[Y]), float(x[YAW])

    def predict_pose(self, t: float) -> Pose3:
        """Tool-centre pose at vehicle time ``t`` (state unchanged)."""
        ax, ay, yaw = self.predict_antenna(t)
        d = self.antenna_to_tool_m
        return ax + d * math.cos(yaw), ay + d * math.sin(yaw), yaw

    def tool_covariance(self) -> np.ndarray:
        """3x3 covariance of the tool-centre (x, y, yaw) at the filter time."""
        P = self._kf.P
        yaw, d = self._kf.x[YAW], self.antenna_to_tool_m
        J = np.zeros((3, 5))
        J[0, X] = J[1, Y] = J[2, YAW] = 1.0
        J[0, YAW], J[1, YAW] = -d * math.sin(yaw), d * math.cos(yaw)
        return J @ P @ J.T
