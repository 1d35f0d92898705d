"""Lockstep between the simulator and its companion: simulated time never outruns the peer.

Free-running, the simulator advances ``speedup`` simulated seconds per wall second whatever
the companion does; on a busy machine the companion falls behind and acts on an old picture
(late triggers, missed weeds, "link lost"). In lockstep the simulator waits for it instead,
so a slow CPU slows the run but never changes its outcome. The protocol (docs/sim.md):

* The simulator advertises it: NAMED_VALUE_FLOAT ``LOCKSTEP`` with every HEARTBEAT, value =
  ``delay_s``, the fixed simulated delay after which the companion's input takes effect.
  A real autopilot never sends it, so against a real rover nothing changes.
* A companion that saw the advert reports what it has done: NAMED_VALUE_INT ``LS_REPORT``,
  ``time_boot_ms`` = the newest vehicle time it has fully handled (estimator updated,
  triggers decided and sent), ``value`` = the CAN frames it has sent so far (``-1``: it is
  leaving, run free). Everything it sent before a report was decided at that time.
* From the first report on the simulator is *engaged*: it holds every received message
  until the report that follows it and applies the batch at ``report time + delay_s`` (a
  constant transport delay in simulated time); it never steps past ``newest report +
  delay_s``; the CAN tool reads exactly the frames the report counts at that step; and after
  every step it sends NAMED_VALUE_INT ``LS_SYNC`` (``time_boot_ms`` = the step's time,
  ``value`` = CAN frames the tool has delivered so far), the last message of the step, so
  the companion handles each step's telemetry and CAN answers as one unit.
* No report for ``release_wall_s`` of *wall* time (a companion killed or hung): the
  simulator releases the lock and runs free again, so its own failsafes can act; the next
  report engages it again.

This module is the simulator's side, without sockets: :class:`LockstepGate`.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from link.mavlink import mavutil

mavlink = mavutil.mavlink

ADVERT = "LOCKSTEP"  # NAMED_VALUE_FLOAT, simulator -> companion: value = delay_s
REPORT = "LS_REPORT"  # NAMED_VALUE_INT, companion -> simulator
SYNC = "LS_SYNC"  # NAMED_VALUE_INT, simulator -> companion
DETACH = -1  # LS_REPORT value: the companion is leaving
DEFAULT_DELAY_S = 0.06  # three 20 ms physics steps: the simulator may run this far ahead
DEFAULT_RELEASE_WALL_S = 10.0  # wall seconds without a report before running free
_EPS = 1e-6


def msg_name(msg) -> str:
    """The ``name`` of a NAMED_VALUE_* message as text (pymavlink gives str or bytes)."""
    name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
    return name.rstrip("\x00")


def is_named(msg, mtype: str, name: str) -> bool:
    return msg.get_type() == mtype and msg_name(msg) == name


def advert(time_boot_ms: int, delay_s: float):
    return mavlink.MAVLink_named_value_float_message(time_boot_ms, ADVERT.encode(), delay_s)


def sync(time_boot_ms: int, can_frames: int):
    return mavlink.MAVLink_named_value_int_message(
        time_boot_ms, SYNC.encode(), int(can_frames) & 0x7FFFFFFF
    )


def report(time_boot_ms: int, can_frames: int):
    value = DETACH if can_frames == DETACH else int(can_frames) & 0x7FFFFFFF
    return mavlink.MAVLink_named_value_int_message(
        int(time_boot_ms) & 0xFFFFFFFF, REPORT.encode(), value
    )


@dataclass
class _Batch:
    release_t: float  # simulated time at which these messages take effect
    msgs: list
    can_frames: int  # the companion's CAN frames sent by then (its count)


@dataclass
class GateStats:
    reports: int = 0
    engagements: int = 0
    releases: int = 0  # lost the companion (no report for release_wall_s)
    detaches: int = 0  # the companion said it leaves
    waited_wall_s: float = 0.0  # wall time the simulator stood waiting for the companion
    can_resyncs: int = 0  # CAN frames counted but never arrived: the counts were realigned


class LockstepGate:
    """The simulator's side of lockstep: holds, releases and paces on the companion's reports."""

    def __init__(
        self,
        delay_s: float = DEFAULT_DELAY_S,
        *,
        release_wall_s: float = DEFAULT_RELEASE_WALL_S,
        first_report_wall_s: float = 60.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not delay_s > 0:
            raise ValueError(f"the lockstep delay must be positive, got {delay_s}")
        self.delay_s = float(delay_s)
        self.release_wall_s = float(release_wall_s)
        self.first_report_wall_s = float(first_report_wall_s)
        self._wall = wall
        self.engaged = False
        self.report_t = -math.inf  # newest reported vehicle time
        self._last_report_wall = -math.inf
        self._held: list = []
        self._batches: deque[_Batch] = deque()
        self._can_due = 0  # companion CAN frames (its count) that may reach the tool by now
        self._can_base = 0  # tool frames received - companion count, fixed at engagement
        self._waiting_since: float | None = None
        self.stats = GateStats()

    def start(self, *, wait_for_companion: bool = False) -> None:
        """The host starts running. ``wait_for_companion``: engaged from time 0 as if a
        companion had reported it, so simulated time does not run before one reports (a
        seeded run then repeats exactly); without a report within ``release_wall_s`` the
        simulator runs free."""
        self._last_report_wall = self._wall()
        if wait_for_companion and not self.engaged:
            self.engaged = True
            self.report_t = 0.0
            self.stats.engagements += 1

    @property
    def awaiting_first_report(self) -> bool:
        return self.engaged and self.stats.reports == 0

    # -- receiving -------------------------------------------------------------------------

    def accept(self, msg, now: float, tool_frames: Callable[[], int] = lambda: 0) -> list:
        """One received message; returns what to handle now (the rest is held).

        ``tool_frames()``: frames the CAN tool has received so far (read at engagement)."""
        if is_named(msg, "NAMED_VALUE_INT", REPORT):
            return self._on_report(msg, now, tool_frames)
        if not self.engaged or self.awaiting_first_report:
            return [msg]  # (waiting at time 0: the clock stands, so now is deterministic)
        self._held.append(msg)
        return []

    def _on_report(self, msg, now: float, tool_frames: Callable[[], int]) -> list:
        self.stats.reports += 1
        self._last_report_wall = self._wall()
        t = int(msg.time_boot_ms) / 1000.0
        value = int(msg.value)
        if value == DETACH:
            self.stats.detaches += 1
            return self.release()
        if not self.engaged:
            self.engaged = True
            self.stats.engagements += 1
            self._can_base = max(tool_frames() - value, 0)
            self._can_due = value
        last = self._batches[-1].release_t if self._batches else -math.inf
        release_t = max(t + self.delay_s, last)
        self._batches.append(_Batch(release_t, self._held, value))
        self._held = []
        self.report_t = max(self.report_t, t)
        return []

    def release(self) -> list:
        """Run free again; everything held is handed back to be applied now."""
        out = [m for b in self._batches for m in b.msgs] + self._held
        if self._batches:
            self._can_due = max(self._can_due, self._batches[-1].can_frames)
        self._batches.clear()
        self._held = []
        self.engaged = False
        self.report_t = -math.inf
        self._waiting_since = None
        return out

    # -- stepping --------------------------------------------------------------------------

    def may_step(self, t_next: float) -> bool:
        """May the clock advance to ``t_next``? Counts the wall time spent waiting."""
        ok = not self.engaged or t_next <= self.report_t + self.delay_s + _EPS
        w = self._wall()
        if ok:
            if self._waiting_since is not None:
                self.stats.waited_wall_s += w - self._waiting_since
                self._waiting_since = None
        elif self._waiting_since is None:
            self._waiting_since = w
        return ok

    def due(self, now: float) -> list:
        """Messages whose release time has come (call after each step, at its time)."""
        out: list = []
        while self._batches and self._batches[0].release_t <= now + _EPS:
            b = self._batches.popleft()
            out += b.msgs
            self._can_due = max(self._can_due, b.can_frames)
        return out

    def tool_frames_due(self) -> int:
        """Frames the CAN tool may have read by now (its own count)."""
        return self._can_due + self._can_base

    def can_resync(self, tool_frames: int) -> None:
        """Counted frames never arrived (another client, a lost frame): align the counts."""
        self.stats.can_resyncs += 1
        self._can_base = tool_frames - self._can_due

    def lost(self) -> bool:
        """Engaged, and no report for ``release_wall_s`` of wall time: the companion is gone.
        (Waiting for the first one, ``first_report_wall_s``: a companion that is still
        starting up on a busy machine.)"""
        limit = self.release_wall_s
        if self.awaiting_first_report:
            limit = max(limit, self.first_report_wall_s)
        return self.engaged and self._wall() - self._last_report_wall > limit

    def summary(self) -> dict:
        s = self.stats
        return {
            "delay_s": self.delay_s,
            "reports": s.reports,
            "engagements": s.engagements,
            "releases": s.releases,
            "detaches": s.detaches,
            "waited_wall_s": round(s.waited_wall_s, 3),
            "can_resyncs": s.can_resyncs,
        }
