"""How late the loop is, on the vehicle clock: its lag behind the telemetry, late triggers.

*Lag*: when the loop handles a stamped message, how far the vehicle clock has moved past the
message's stamp (``now - stamp``). Against a real rover (or a free-running simulator) that is
the time the message waited for a busy loop; against the simulator in lockstep it stays at
zero by construction (the simulator waits instead, docs/sim.md).

*Late trigger*: a trigger that reaches the tool after the moment the tool should have
started on the weed, i.e. whose distance to go at arrival is less than half the travel of
one extraction (the tool can then no longer centre the extraction on the weed: it starts
at once, with less of the footprint to spare). Each one is an event in the log and a count
in the summary.

Also :class:`Deadline` (from :mod:`link.deadline`, re-exported): a timeout on the vehicle
clock with a wall-clock safety net.
"""

from __future__ import annotations

from dataclasses import dataclass

from link.deadline import Deadline

__all__ = ["Deadline", "LagMonitor", "LagStats"]


@dataclass
class LagStats:
    samples: int = 0
    total_s: float = 0.0
    max_s: float = 0.0
    over_100ms: int = 0  # messages handled more than 0.1 s (vehicle) after their stamp
    late_triggers: int = 0
    worst_late_s: float = 0.0  # the latest a trigger came (vehicle seconds)

    @property
    def mean_s(self) -> float:
        return self.total_s / self.samples if self.samples else 0.0


class LagMonitor:
    """Lag of handled messages and late triggers (see the module docstring)."""

    def __init__(self) -> None:
        self.stats = LagStats()

    def handled(self, stamp_s: float, now_s: float) -> float:
        lag = max(now_s - stamp_s, 0.0)
        s = self.stats
        s.samples += 1
        s.total_s += lag
        s.max_s = max(s.max_s, lag)
        if lag > 0.1:
            s.over_100ms += 1
        return lag

    def trigger_late_s(self, along_m: float, speed_mps: float, extraction_time_s: float) -> float:
        """Vehicle seconds by which a trigger with ``along_m`` to go at arrival is late (0: in
        time); records it."""
        if speed_mps <= 0.02:
            return 0.0  # standing or creeping: the tool acts when the weed is under it
        short = 0.5 * speed_mps * extraction_time_s - along_m
        if short <= 1e-3:
            return 0.0
        late = short / speed_mps
        self.stats.late_triggers += 1
        self.stats.worst_late_s = max(self.stats.worst_late_s, late)
        return late
