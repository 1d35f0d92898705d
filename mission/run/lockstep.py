"""The companion's side of the simulator's lockstep (link/sim/lockstep.py, docs/run.md).

Only when the vehicle advertises lockstep (NAMED_VALUE_FLOAT ``LOCKSTEP``, which a real
autopilot never sends) does the loop report its progress; against a real rover this class
stays idle and nothing changes. Once the simulator is engaged it sends ``LS_SYNC`` as the last
message of each physics step; the loop then

* handles one step at a time: it stops reading at each sync, so every decision is made at
  that step's vehicle time with that step's telemetry (the clock is *held* at the newest
  stamp, never extrapolated past what the simulator has reached);
* reads exactly the CAN frames the tool had delivered by then (the sync counts them; the
  loop waits, bounded, for frames still on their way), so answers are seen at the same
  vehicle time on an idle and on a loaded machine;
* reports ``LS_REPORT`` (the step it has handled, the CAN frames it has sent) before it
  reads on, so the simulator applies what the loop sent at that step + the advertised delay.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from link.sim import lockstep as proto

KEEPALIVE_WALL_S = 0.01  # a report at least this often (wall) while lockstep is on


class LockstepPeer:
    """Tracks the advert and the syncs, builds the reports. Not thread-safe: the loop's."""

    def __init__(
        self,
        *,
        enabled: bool = True,
        can_wait_wall_s: float = 1.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.enabled = enabled
        self.delay_s: float | None = None  # the simulator's delay: lockstep offered
        self.synced = False  # syncs arrive: the simulator waits for us
        self.handled_ms: int | None = None  # newest vehicle stamp fully handled
        self.step_done = False  # a sync was handled: the loop's turn for that step
        self.mid_step = False  # some of a step's messages handled, not yet its sync
        self.can_expected = 0  # CAN frames the tool had delivered at the latest sync (ours)
        self.can_resyncs = 0
        self.syncs = 0
        self.reports = 0
        self.detached = False
        self.dirty = False  # sent something since the last report
        self._can_base = 0
        self._can_wait_wall_s = can_wait_wall_s
        self._wall = wall
        self._last: tuple[int, int] | None = None
        self._last_wall = -1e9
        self._since_sync = 0  # messages handled since the latest sync

    @property
    def active(self) -> bool:
        return self.enabled and self.delay_s is not None and not self.detached

    def on_advert(self, value: float) -> None:
        if self.enabled and value > 0:
            self.delay_s = float(value)

    def observed(self, time_boot_ms: int) -> None:
        """A stamped message was handled (before the simulator syncs, this is the progress)."""
        if not self.synced and (self.handled_ms is None or time_boot_ms > self.handled_ms):
            self.handled_ms = time_boot_ms

    def on_sync(self, time_boot_ms: int, tool_frames: int, rx_count: Callable[[], int] | None):
        """A step ends: wait (bounded) until its CAN frames are here; the loop's turn."""
        if self.synced and self.handled_ms is not None and time_boot_ms < self.handled_ms:
            return  # an older step's sync, repeated late: nothing new
        self.synced = True
        self._since_sync = 0
        self.syncs += 1
        self.handled_ms = time_boot_ms
        self.step_done = True
        self.mid_step = False
        if rx_count is None:  # no tool bus yet: nothing to wait for
            return
        need = tool_frames - self._can_base
        if rx_count() < need:
            end = self._wall() + self._can_wait_wall_s
            while rx_count() < need and self._wall() < end:
                time.sleep(0.0002)
            if rx_count() < need:  # counted frames that never came: align the counts
                self.can_resyncs += 1
                self._can_base = tool_frames - rx_count()
                need = rx_count()
        self.can_expected = need

    def handled(self, max_between_syncs: int = 300) -> bool:
        """A message was handled; True when lockstep is lost: this many without a sync
        (engaged, a step brings a dozen at most) mean the simulator runs free (it gave up on
        us while we stalled). Back to the free-running way then (the caller unholds the
        clock); the next report engages the simulator again and its syncs bring it back."""
        if not self.synced:
            return False
        self._since_sync += 1
        self.mid_step = True  # until this step's sync (which clears it)
        if self._since_sync <= max_between_syncs:
            return False
        self.synced = self.mid_step = False
        return True

    def report(self, send: Callable[[object], None], can_sent: int) -> None:
        """``LS_REPORT`` if there is news (a step handled, something sent) or as keepalive."""
        if not self.active or self.handled_ms is None:
            return
        key = (self.handled_ms, can_sent)
        w = self._wall()
        if key == self._last and not self.dirty and w - self._last_wall < KEEPALIVE_WALL_S:
            return
        send(proto.report(self.handled_ms, can_sent))
        self.reports += 1
        self._last, self._last_wall, self.dirty = key, w, False

    def detach(self, send: Callable[[object], None]) -> None:
        """Tell the simulator we leave (it runs free at once instead of after its timeout)."""
        if self.active:
            send(proto.report(self.handled_ms or 0, proto.DETACH))
            self.detached = True
