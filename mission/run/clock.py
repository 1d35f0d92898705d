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

import math
import threading
import time
from collections import deque
from collections.abc import Callable


class VehicleClock:
    """Vehicle seconds; ``observe`` each received timestamp, ``now()`` (or call) to read.

    Thread-safe; O(1) amortised per reading. The rate is measured over ``rate_window_s`` of
    wall time (a prior, e.g. the speed-up a simulator announces, stands in until the
    baseline is long enough, or always if ``fixed``); the offset is the largest
    ``t - rate * wall`` over the last ``offset_window_s``, short so that a rate that is a
    little off (a simulator slipping behind its speed-up) cannot carry an old offset far.
    """

    def __init__(
        self,
        rate: float | None = None,
        *,
        fixed: bool = False,
        wall: Callable[[], float] = time.monotonic,
        rate_window_s: float = 2.0,
        offset_window_s: float = 0.25,
        resync_s: float = 1.0,
        rate_refresh_s: float = 0.1,
    ) -> None:
        if rate is not None and not rate > 0:
            raise ValueError(f"clock rate must be positive, got {rate}")
        self.prior_rate = rate
        self.fixed = fixed and rate is not None
        self._wall = wall
        self._rate_window_s = rate_window_s
        self._offset_window_s = offset_window_s
        self._resync_s = resync_s  # a reading this far (vehicle s) from the estimate restarts it
        self._refresh_s = rate_refresh_s
        self._samples: deque[tuple[float, float]] = deque()  # (wall, vehicle), rate window
        self._maxq: deque[tuple[float, float, float]] = deque()  # (wall, vehicle, offset)
        self._rate = rate if rate is not None else 1.0
        self._rate_w = -math.inf  # wall time of the last rate refresh
        self._last_t = -math.inf  # latest vehicle reading (repeats are skipped)
        self._floor = 0.0
        self._lock = threading.Lock()
        self.resyncs = 0
        self.held = False  # lockstep: the newest reading, never extrapolated (see hold())

    @property
    def synced(self) -> bool:
        return bool(self._samples)

    @property
    def rate(self) -> float:
        return self._rate

    def _measured_rate(self) -> float | None:
        if len(self._samples) < 2:
            return None
        (w0, t0), (w1, t1) = self._samples[0], self._samples[-1]
        if w1 - w0 < 0.2:  # too short a baseline to measure
            return None
        return max((t1 - t0) / (w1 - w0), 1e-6)

    def _refresh_rate(self) -> None:
        measured = None if self.fixed else self._measured_rate()
        rate = measured if measured is not None else (self.prior_rate or 1.0)
        if rate != self._rate:
            self._rate = rate
            old = list(self._maxq)
            self._maxq.clear()
            for w, t, _ in old:
                self._push(w, t)

    def _push(self, w: float, t: float) -> None:
        off = t - self._rate * w
        q = self._maxq
        while q and q[-1][2] <= off:
            q.pop()
        q.append((w, t, off))

    def set_rate(self, rate: float | None, *, fixed: bool = False) -> None:
        """The rate the vehicle announced (a simulator's speed-up), as prior or fixed."""
        if rate is not None and not rate > 0:
            raise ValueError(f"clock rate must be positive, got {rate}")
        with self._lock:
            self.prior_rate = rate
            self.fixed = fixed and rate is not None
            self._refresh_rate()

    def hold(self, held: bool = True) -> None:
        """Read the newest stamp, not an extrapolation: against a simulator in lockstep
        (mission/run/lockstep.py), which waits for us, the clock must never run ahead of
        what the simulator has reached, and each step is handled at its own time."""
        with self._lock:
            self.held = held

    def observe(self, t_vehicle_s: float, wall: float | None = None) -> None:
        """A timestamp the vehicle put on a message just received (seconds)."""
        with self._lock:
            if t_vehicle_s == self._last_t:
                return  # messages of one telemetry burst share a stamp: nothing new
            w = self._wall() if wall is None else wall
            if self._samples and abs(t_vehicle_s - self._estimate(w)) > self._resync_s:
                self._samples.clear()  # the vehicle rebooted or paused: follow its clock anew
                self._maxq.clear()
                self._floor = min(self._floor, t_vehicle_s)
                self.resyncs += 1
            self._last_t = t_vehicle_s
            self._samples.append((w, t_vehicle_s))
            while len(self._samples) > 2 and w - self._samples[0][0] > self._rate_window_s:
                self._samples.popleft()
            if w - self._rate_w >= self._refresh_s:
                self._rate_w = w
                self._refresh_rate()
            self._push(w, t_vehicle_s)
            while len(self._maxq) > 1 and w - self._maxq[0][0] > self._offset_window_s:
                self._maxq.popleft()

    def _estimate(self, w: float) -> float:
        return self._maxq[0][2] + self._rate * w

    def now(self) -> float:
        with self._lock:
            if not self._samples:
                return self._floor
            if self.held:
                t = max(self._last_t, self._floor)
                self._floor = t
                return t
            t = max(self._estimate(self._wall()), self._floor)
            self._floor = t
            return t

    __call__ = now
