"""Handing the rover from one mission segment to the next (mission/run/segments.py).

The loop's thread follows the vehicle (MISSION_CURRENT, MISSION_ITEM_REACHED, MISSION_ACK) and
decides when the next segment is due; a transfer worker uploads it. What the two threads
share goes through :class:`Handoff` only, under its lock: the upload ended (*committed*), the
loop reads the new numbering (*switched*), and the segment *ran out* before the upload (set
by the loop, taken, i.e. read and cleared at once, by the worker, which then restarts the
mission). Before this object the flag was a bare attribute written by both threads, so the
loop's "ran out" could be lost between the worker's read and its clear.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

from link.mavlink import mavutil
from mission.errors import MissionError
from mission.run.cutting import Segments
from mission.run.estimator import ToolEstimator
from mission.run.route import Route
from mission.run.segments import Segment

mavlink = mavutil.mavlink

EventSink = Callable[..., None]  # (level, text, *, echo=None): the loop's event log
RETARGET_GAP_S = 0.02  # MISSION_SET_CURRENT at most this often (vehicle s) while retargeting
STILL_S = 3.0  # standing this long at a segment's last waypoint: it has ended


class Handoff:
    """The thread-safe hand-off between the loop and the worker uploading a segment."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ran_out = False
        self._committed = threading.Event()
        self._switched = threading.Event()

    def begin(self) -> None:
        """The loop, before it starts the worker for the next segment."""
        self._committed.clear()
        self._switched.clear()

    def commit(self) -> None:
        """The worker: the upload ended (the loop switches now if it has not seen the ACK)."""
        self._committed.set()

    @property
    def committed(self) -> bool:
        return self._committed.is_set()

    def switched(self) -> None:
        """The loop reads MISSION_CURRENT in the new segment's numbering now."""
        self._switched.set()

    def wait_switched(self, timeout_s: float) -> bool:
        return self._switched.wait(timeout_s)

    def mark_ran_out(self) -> None:
        """The loop: the active segment ended before the next one came."""
        with self._lock:
            self._ran_out = True

    @property
    def ran_out(self) -> bool:
        with self._lock:
            return self._ran_out

    def take_ran_out(self) -> bool:
        """The worker: whether the segment ran out, clearing it in the same step."""
        with self._lock:
            ran_out, self._ran_out = self._ran_out, False
            return ran_out


class SegmentHandover:
    """The segments, the active one, and where the rover heads in it (the loop's thread)."""

    def __init__(
        self,
        send: Callable[[Any], None],
        target: Any,
        clock: Callable[[], float],
        event: EventSink,
        on_switched: Callable[[], None] = lambda: None,
    ) -> None:
        self._send, self.target, self._clock, self._event = send, target, clock, event
        self._on_switched = on_switched
        self.handoff = Handoff()
        self.segments: Segments | None = None
        self.seg: Segment | None = None
        self.target_wp = 0  # the plan waypoint the rover heads for
        self.uploading = False  # the next segment is being uploaded
        self.handover_wp = 0
        self.retarget_seq: int | None = None  # mission seq the rover must head for now
        self._retarget_sent = -math.inf  # vehicle time of the last MISSION_SET_CURRENT for it
        self._still_since: float | None = None

    def begin(self, segments: Segments | Sequence[Segment]) -> None:
        """The run's segments (the first one ready: it is on board)."""
        if not isinstance(segments, Segments):
            segments = Segments.ready_made(segments)
        self.segments = segments
        self.seg = segments[0]

    @property
    def count(self) -> int:
        """How many segments the plan is driven in (0 before the first upload)."""
        return len(self.segments) if self.segments is not None else 0

    # -- the vehicle's messages ----------------------------------------------------------

    def on_current(self, msg: Any, mission_seq: int, started: bool) -> None:
        """MISSION_CURRENT (``mission_seq``: the one before it): switch, retarget."""
        if self.uploading and self._shows_next_segment(msg, mission_seq, started):
            self.switch()
        if self.retarget_seq is not None:
            self.retarget(int(msg.seq))

    def follow(self, seq: int) -> None:
        """The vehicle heads for mission item ``seq`` of the active segment."""
        if self.seg is not None:
            wp = self.seg.waypoint_of(seq)
            if wp is not None:
                self.target_wp = wp

    def on_reached(self, seq: int, started: bool) -> bool:
        """MISSION_ITEM_REACHED; True when it ends the mission."""
        seg = self.seg
        if seg is None or not started or seq != seg.waypoint_seqs[-1]:
            return False
        if seg.last:
            return True
        self._ran_out(seg)
        return False

    def on_ack(self, msg: Any, accepted_mission: bool) -> None:
        # The vehicle switches to an uploaded mission when it acknowledges it: so does the
        # loop, at the same message, so later MISSION_CURRENTs are read in the new numbering.
        if self.uploading and accepted_mission:
            self.switch()

    def _shows_next_segment(self, msg: Any, mission_seq: int, started: bool) -> bool:
        """The vehicle runs the segment being uploaded: MISSION_CURRENT counts its items and
        points at its start (the vehicle restarts a replaced mission at its first item),
        which the old segment, driven past its handover, never does. MISSION_CURRENT streams
        at the telemetry rate, so the switch is seen at once even when the MISSION_ACK is
        lost, and the rover is put back on its leg before it has turned for the seam."""
        seg = self.seg
        if seg is None or seg.last or not started or self.segments is None:
            return False
        nxt = self.segments.get(seg.index + 1)
        if nxt is None:  # not ready, so not uploaded
            return False
        total = getattr(msg, "total", None)
        seam_seq = nxt.waypoint_seqs[0]
        return (
            total is not None
            and int(total) == len(nxt.items)
            and int(msg.seq) <= seam_seq
            and seg.seq_of(seg.handover) > seam_seq
            and mission_seq > seam_seq
        )

    def retarget(self, seq: int) -> None:
        """After a handover: MISSION_SET_CURRENT until the rover heads where it was heading.

        Sent from the loop, the moment the vehicle switched, and again for every
        MISSION_CURRENT that still shows an earlier item (at most every 20 ms of vehicle
        time), so neither a lost message nor a busy transfer worker sends the rover back to
        the seam it has already passed."""
        target = self.retarget_seq
        if target is None:
            return
        if seq >= target:
            self.retarget_seq = None
            return
        now = self._clock()
        if now - self._retarget_sent >= RETARGET_GAP_S:
            self._retarget_sent = now
            self._send(
                mavlink.MAVLink_mission_set_current_message(
                    self.target.system, self.target.component, target
                )
            )

    def switch(self) -> None:
        """The next segment is the vehicle's mission now (its ACK, or the client confirmed
        the upload by reading the list back when the ACK was lost)."""
        if self.uploading:
            assert self.seg is not None and self.segments is not None
            old, nxt = self.seg, self.segments[self.seg.index + 1]  # (ready: it was uploaded)
            # where the rover must go on: the waypoint it was heading for (or, if it stopped
            # at the end of the old segment, the one after it)
            ran_out = self.handoff.ran_out
            self.handover_wp = max(old.stop if ran_out else self.target_wp, nxt.first)
            self.seg = nxt
            if self.handover_wp > nxt.first:
                self.retarget_seq = nxt.seq_of(min(self.handover_wp, nxt.stop - 1))
                self._retarget_sent = -math.inf
                self.retarget(-1)
            self.uploading = False
            self._on_switched()
            self._event(
                "info",
                f"segment {nxt.index + 1}/{self.count} active "
                f"(waypoints {nxt.first}..{nxt.stop - 1})",
            )
        self.handoff.switched()

    # -- the loop's decisions ------------------------------------------------------------

    def next_due(self, transfer_busy: bool) -> Segment | None:
        """The segment to upload now (the rover heads for the handover or later), if any;
        the upload is then under way (:attr:`uploading`). None while the next segment is
        not ready yet (:meth:`to_prepare`); MissionError when it was refused (it failed its
        check: it is never uploaded, and the run holds here)."""
        if self.uploading and self.handoff.committed:
            self.switch()
        seg = self.seg
        if seg is None or seg.last or transfer_busy or self.uploading:
            return None
        if self.target_wp < seg.handover:
            return None
        assert self.segments is not None
        k = seg.index + 1
        refused = self.segments.failure(k)
        if refused is not None:
            raise MissionError(f"segment {k + 1}/{self.count} is not uploaded: {refused}")
        nxt = self.segments.get(k)
        if nxt is None:
            return None
        self.handoff.begin()
        self.uploading = True
        self.handover_wp = nxt.first
        self._event(
            "info",
            f"uploading segment {nxt.index + 1}/{self.count} "
            f"(the rover heads for waypoint {self.target_wp})",
        )
        return nxt

    def to_prepare(self) -> int | None:
        """The next segment, if it is neither ready nor refused: to be made ready now, while
        the rover drives this one."""
        seg, segments = self.seg, self.segments
        if seg is None or seg.last or segments is None:
            return None
        k = seg.index + 1
        if segments.get(k) is not None or segments.failure(k) is not None:
            return None
        return k

    def upload_failed(self) -> None:
        self.uploading = False

    def stopped_at_end(
        self, now: float, mission_seq: int, estimator: ToolEstimator, route: Route
    ) -> bool:
        """The end of a mission (or segment) when its MISSION_ITEM_REACHED was lost: the rover
        heads for the last item, stands still and is within a couple of metres of it. True
        when that ends the mission."""
        seg = self.seg
        if (
            seg is None
            or self.handoff.ran_out
            or mission_seq != seg.waypoint_seqs[-1]
            or not estimator.initialised
        ):
            self._still_since = None
            return False
        wx, wy = route.xy[seg.stop - 1]
        x, y, _ = estimator.predict_antenna(now)
        if abs(estimator.speed) > 0.03 or math.hypot(x - wx, y - wy) > 2.0:
            self._still_since = None
            return False
        if self._still_since is None:
            self._still_since = now
        elif now - self._still_since >= STILL_S:
            if seg.last:
                self._event("info", "the rover stopped at the last waypoint: mission complete")
                return True
            self._ran_out(seg)
        return False

    def _ran_out(self, seg: Segment) -> None:
        self.handoff.mark_ran_out()
        self._event(
            "warning",
            f"segment {seg.index + 1} ended before the next one was uploaded; the rover waits "
            "for it",
        )
