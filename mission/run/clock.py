"""The vehicle's clock, seen from the companion computer: the run's one clock.

Every time the loop uses (telemetry stamps, staleness limits, trigger re-send budgets, log
times) is a reading of :class:`VehicleClock`. It follows the ``time_boot_ms`` the vehicle
stamps on its messages, so the same code runs against a real autopilot (its clock runs at
wall rate) and a simulator running N times faster than wall time.

Between readings the clock extrapolates at ``rate`` (simulated seconds per wall second):
the rate the simulator announces, or the slope of its readings over the last couple of wall
seconds. Transport delay only ever makes a reading look *older*, so the offset kept is the
largest ``t - rate * wall`` seen recently (the least-delayed reading), which removes jitter.
Readings never move the clock backwards, except when the vehicle restarts its clock.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable


class VehicleClock:
    """Vehicle seconds; ``observe`` each received timestamp, ``now()`` (or call) to read."""

    def __init__(
        self,
        rate: float | None = None,
        *,
        wall: Callable[[], float] = time.monotonic,
        window_s: float = 2.0,
        resync_s: float = 1.0,
    ) -> None:
        if rate is not None and not rate > 0:
            raise ValueError(f"clock rate must be positive, got {rate}")
        self.fixed_rate = rate
        self._wall = wall
        self._window_s = window_s  # wall seconds of readings used for rate and offset
        self._resync_s = resync_s  # a reading this far (vehicle s) from the estimate restarts it
        self._samples: deque[tuple[float, float]] = deque()  # (wall, vehicle)
        self._floor = 0.0
        self.resyncs = 0

    @property
    def synced(self) -> bool:
        return bool(self._samples)

    @property
    def rate(self) -> float:
        if self.fixed_rate is not None:
            return self.fixed_rate
        if len(self._samples) < 2:
            return 1.0
        (w0, t0), (w1, t1) = self._samples[0], self._samples[-1]
        if w1 - w0 < 0.2:  # too short a baseline to measure: assume real time meanwhile
            return 1.0
        return max((t1 - t0) / (w1 - w0), 1e-6)

    def set_rate(self, rate: float | None) -> None:
        """The rate the vehicle announced (a simulator's speed-up), or None to measure it."""
        if rate is not None and not rate > 0:
            raise ValueError(f"clock rate must be positive, got {rate}")
        self.fixed_rate = rate

    def observe(self, t_vehicle_s: float, wall: float | None = None) -> None:
        """A timestamp the vehicle put on a message just received (seconds)."""
        w = self._wall() if wall is None else wall
        if self._samples and abs(t_vehicle_s - self._estimate(w)) > self._resync_s:
            self._samples.clear()  # the vehicle rebooted or paused: follow its clock anew
            self._floor = min(self._floor, t_vehicle_s)
            self.resyncs += 1
        self._samples.append((w, t_vehicle_s))
        while len(self._samples) > 2 and w - self._samples[0][0] > self._window_s:
            self._samples.popleft()

    def _estimate(self, w: float) -> float:
        r = self.rate
        return max(t - r * ws for ws, t in self._samples) + r * w

    def now(self) -> float:
        if not self._samples:
            return self._floor
        t = max(self._estimate(self._wall()), self._floor)
        self._floor = t
        return t

    __call__ = now
