"""A timeout on the vehicle clock with a wall-clock safety net (used by the command client
and the companion's loop).

Outcomes are decided on the vehicle clock (a busy CPU slows it, never breaks it); the wall
bound is only a safety net against a peer that stopped altogether, so it is generous.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Deadline:
    """``vehicle_s`` on the vehicle clock, or ``wall_s`` of wall time, whichever comes first."""

    def __init__(
        self,
        clock: Callable[[], float],
        vehicle_s: float,
        wall_s: float | None = None,
        *,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self._clock, self._wall = clock, wall
        self.end = clock() + vehicle_s
        self.wall_end = wall() + (max(10.0 * vehicle_s, 60.0) if wall_s is None else wall_s)

    def expired(self) -> bool:
        return self._clock() >= self.end or self._wall() >= self.wall_end
