"""A peer's view of the simulator's clock, for tests that stand in for a companion.

A minimal follower of the ``time_boot_ms`` the simulator stamps (docs/sim.md, the clock
convention): the latest reading plus wall time since, times the rate (given, or the ratio of
simulated to wall time between the first and the latest reading, so over a whole run it reads
the average rate including slips). ``mission run``'s own clock is mission.run.clock.VehicleClock,
which measures the rate over a short window instead; this one lives here because only tests
use it (it was link.sim.clock.PeerClock).
"""

from __future__ import annotations

import time
from collections.abc import Callable


class PeerClock:
    """A peer's estimate of the simulator's clock from the ``time_boot_ms`` it receives.

    ``now()`` = the latest reading + wall time since it arrived x the rate, where the rate is
    the given speed-up (the simulator announces it, see docs/sim.md) or, when unknown, the
    ratio of simulated to wall time between the first and the latest reading. Readings never
    move the estimate backwards. Against a real autopilot the same code works with rate 1.
    """

    def __init__(
        self, rate: float | None = None, wall: Callable[[], float] = time.monotonic
    ) -> None:
        self.rate = rate
        self._wall = wall
        self._first: tuple[float, float] | None = None  # (sim s, wall s)
        self._last: tuple[float, float] | None = None
        self._floor = 0.0

    @property
    def synced(self) -> bool:
        return self._last is not None

    def observe(self, time_boot_ms: int) -> None:
        sim, wall = time_boot_ms / 1000.0, self._wall()
        if self._first is None or sim < self._first[0]:  # first reading, or the sim restarted
            self._first = (sim, wall)
            self._floor = 0.0
        self._last = (sim, wall)

    def estimated_rate(self) -> float:
        if self.rate is not None:
            return self.rate
        if self._first is None or self._last is None:
            return 1.0
        dw = self._last[1] - self._first[1]
        if dw < 0.2:  # too short a baseline to measure: assume real time until it grows
            return 1.0
        return max((self._last[0] - self._first[0]) / dw, 0.0)

    def now(self) -> float:
        """Estimated simulated time; 0.0 until the first reading (the sim starts at 0)."""
        if self._last is None:
            return self._floor
        sim, wall = self._last
        t = max(sim + (self._wall() - wall) * self.estimated_rate(), self._floor)
        self._floor = t
        return t
