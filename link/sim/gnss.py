"""The GNSS receiver: true antenna position + correlated noise, with optional dropouts.

Noise is a first-order Gauss-Markov process per axis with stationary standard deviation
``sigma_m`` and correlation time ``tau_s`` (RTK errors wander slowly rather than jump every
fix; ``tau_s = 0`` gives white noise). Dropouts arrive as a Poisson process of
``dropout_rate_hz`` per simulated second and last ``dropout_duration_s`` each: during one the
receiver has no fix. Everything is drawn from one seeded generator, in simulated time, so a
run repeats exactly for a seed whatever the speed-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# MAVLink GPS_FIX_TYPE values
NO_FIX = 1
FIX_3D = 3
RTK_FLOAT = 5
RTK_FIXED = 6


@dataclass(frozen=True)
class GnssConfig:
    sigma_m: float = 0.02  # 1-sigma horizontal error per axis (RTK fixed ~2 cm)
    tau_s: float = 2.0  # noise correlation time; 0 = white
    dropout_rate_hz: float = 0.0  # mean dropouts per simulated second
    dropout_duration_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sigma_m) and self.sigma_m >= 0):
            raise ValueError(f"GNSS sigma must be >= 0 m, got {self.sigma_m}")
        if self.tau_s < 0 or self.dropout_rate_hz < 0 or self.dropout_duration_s < 0:
            raise ValueError("GNSS tau, dropout rate and duration must be >= 0")

    @property
    def fix_type(self) -> int:
        """What the receiver reports while it has a fix: RTK fixed / float / plain 3D."""
        if self.sigma_m <= 0.05:
            return RTK_FIXED
        if self.sigma_m <= 0.5:
            return RTK_FLOAT
        return FIX_3D


@dataclass(frozen=True)
class GnssFix:
    t: float
    x: float  # ENU metres (NaN without a fix)
    y: float
    fix_type: int
    h_acc_m: float

    @property
    def valid(self) -> bool:
        return self.fix_type >= FIX_3D


class Gnss:
    """Call :meth:`update` once per simulation step (in time order)."""

    def __init__(self, config: GnssConfig | None = None) -> None:
        self.config = config or GnssConfig()
        self._rng = np.random.default_rng(self.config.seed)
        self._err = (
            self._rng.normal(0.0, self.config.sigma_m, 2) if self.config.sigma_m else np.zeros(2)
        )
        self._t: float | None = None
        self._dropout_until = -math.inf
        self._next_dropout = self._draw_gap(0.0)
        self.dropouts = 0

    def _draw_gap(self, t: float) -> float:
        rate = self.config.dropout_rate_hz
        if rate <= 0 or self.config.dropout_duration_s <= 0:
            return math.inf
        return t + float(self._rng.exponential(1.0 / rate))

    @property
    def error(self) -> tuple[float, float]:
        """The current position error (m, east and north); held during a dropout."""
        return float(self._err[0]), float(self._err[1])

    def in_dropout(self, t: float) -> bool:
        return t < self._dropout_until

    def update(self, t: float, x: float, y: float) -> GnssFix:
        cfg = self.config
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        while t >= self._next_dropout:  # dropouts that began since the last step
            self._dropout_until = self._next_dropout + cfg.dropout_duration_s
            self.dropouts += 1
            self._next_dropout = self._draw_gap(self._dropout_until)
        if self.in_dropout(t):
            return GnssFix(t, math.nan, math.nan, NO_FIX, math.inf)
        if cfg.sigma_m > 0 and dt > 0:
            if cfg.tau_s > 0:
                a = math.exp(-dt / cfg.tau_s)
                self._err = a * self._err + self._rng.normal(
                    0.0, cfg.sigma_m * math.sqrt(1.0 - a * a), 2
                )
            else:
                self._err = self._rng.normal(0.0, cfg.sigma_m, 2)
        return GnssFix(
            t, x + float(self._err[0]), y + float(self._err[1]), cfg.fix_type, cfg.sigma_m
        )
