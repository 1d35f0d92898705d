"""One simulated clock for the whole simulator, paced against wall time with a speed-up.

Every time the simulator uses (physics, telemetry periods, heartbeat, mission-protocol
timeouts, the CAN tool's timers, MAVLink ``time_boot_ms``) is a reading of :class:`SimClock`.
The clock advances only in the simulator's own steps (:meth:`SimClock.advance`), so the
physics and every timestamp agree exactly; :meth:`SimClock.wall_delay` tells the host how long
to sleep so that simulated time runs ``speedup`` times faster than wall time. When the host
falls behind (a slow machine), the clock slips instead of racing to catch up: simulated time
stays consistent, it only runs a little slower than asked (:attr:`SimClock.slipped_s`).

Peers (``mission run``) see the clock through MAVLink: ``time_boot_ms`` of every message is
``SimClock.now()`` in milliseconds, SYSTEM_TIME carries it with ``time_unix_usec`` =
``epoch + now``. The receiving side is the companion's clock,
``mission.run.clock.VehicleClock``, which follows those readings.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class SimClock:
    """Simulated seconds since the simulator started; advanced by the simulator's steps."""

    def __init__(
        self,
        speedup: float = 1.0,
        *,
        epoch_unix_s: float | None = None,
        max_lag_s: float = 0.25,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.speedup = float(speedup)
        self.epoch_unix_s = time.time() if epoch_unix_s is None else float(epoch_unix_s)
        self.max_lag_s = max_lag_s  # simulated seconds the clock may lag before it slips
        self._wall = wall
        self._t = 0.0
        self._wall0 = wall()
        self._sim0 = 0.0
        self.slipped_s = 0.0  # simulated time given up to slips (host too slow)

    def now(self) -> float:
        return self._t

    def __call__(self) -> float:  # usable wherever a ``clock()`` callable is expected
        return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError("the simulated clock never runs backwards")
        self._t += dt
        return self._t

    def target(self) -> float:
        """Simulated time the wall clock asks for now (anchor + speedup x wall elapsed)."""
        return self._sim0 + (self._wall() - self._wall0) * self.speedup

    def behind(self) -> float:
        """Simulated seconds the clock should advance now; slips if it lags too far."""
        lag = self.target() - self._t
        if lag > self.max_lag_s:
            self.slipped_s += lag - self.max_lag_s
            self._reanchor(self._t + self.max_lag_s)
            lag = self.max_lag_s
        return max(lag, 0.0)

    def wall_delay(self, sim_t: float) -> float:
        """Wall seconds until the wall clock asks for simulated time ``sim_t`` (>= 0)."""
        return max((sim_t - self.target()) / self.speedup, 0.0)

    def start_pacing(self) -> None:
        """Pace from now: wall time spent before the host loop starts is not owed."""
        self._reanchor(self._t)

    def _reanchor(self, sim_t: float) -> None:
        self._wall0, self._sim0 = self._wall(), sim_t

    def time_boot_ms(self) -> int:
        return int(self._t * 1000.0) & 0xFFFFFFFF

    def time_unix_usec(self) -> int:
        return int(round((self.epoch_unix_s + self._t) * 1e6))
