"""The companion computer's side of the tool protocol: one trigger per weed, acks, re-sends.

Usage, from the loop that follows the plan::

    client = ToolClient(bus, weed_ids=plan_weed_ids, clock=sim_clock, on_outcome=log)
    client.trigger("w17", lateral_offset_m=0.04, along_track_m=0.0)
    ...
    client.poll()          # every loop step: reads frames, re-sends, times out, heartbeats

Each trigger ends in exactly one :class:`TriggerOutcome` (extracted, missed, rejected, fault
or no_ack), delivered by ``on_outcome``, by the ``outcomes`` queue and as ``poll()``'s return
value, within ``(max_resends + 1) * ack_timeout_s + result_timeout_s`` of clock time after
it was sent: nothing here waits forever. The frame carries the weed's *index* in
``weed_ids`` (the plan's order); the client maps it back to the string id.

One trigger per weed: a weed cannot be triggered again once it was, except after a
``rejected`` outcome (the tool was busy or disarmed and never actuated), which gives the weed
back so that the caller may try once more while it is still under the tool.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import can

from link.can.bus import FrameReader
from link.can.protocol import (
    HEARTBEAT_TIMEOUT_CYCLES,
    CompanionHeartbeat,
    FaultCode,
    Protocol,
    ProtocolError,
    ToolHeartbeat,
    ToolState,
    ToolStatus,
    Trigger,
    TriggerResult,
)

Clock = Callable[[], float]


class Outcome(StrEnum):
    EXTRACTED = "extracted"
    MISSED = "missed"  # the tool actuated and missed
    REJECTED = "rejected"  # the tool did not act (busy, disarmed): the weed may be re-triggered
    FAULT = "fault"
    NO_ACK = "no_ack"  # the tool never confirmed: no ack after all re-sends, or no result


@dataclass(frozen=True)
class TriggerOutcome:
    weed_id: str
    weed_index: int
    seq: int
    outcome: Outcome
    sends: int  # transmissions of the trigger frame, the first one included
    t_sent: float  # clock time of the first transmission
    t_acked: float | None  # clock time ACCEPTED arrived, if it did
    t_done: float
    tool_state: ToolState | None  # state in the final status, None without one
    fault: FaultCode
    detail: str


@dataclass
class ClientStats:
    triggers: int = 0
    resends: int = 0
    refreshes: int = 0  # same trigger, a later estimate of the distance to go
    statuses: int = 0
    unmatched_statuses: int = 0  # late answers (after we gave up) and strangers
    malformed: int = 0
    send_errors: int = 0


class WeedIndexMap:
    """Plan weed ids <-> the numeric index carried on the bus (the position in the plan)."""

    def __init__(self, weed_ids: Sequence[str], max_index: int) -> None:
        self._ids = list(weed_ids)
        self._index = {w: i for i, w in enumerate(self._ids)}
        if len(self._index) != len(self._ids):
            raise ValueError("weed ids must be unique")
        if len(self._ids) - 1 > max_index:
            raise ValueError(f"{len(self._ids)} weeds: the trigger carries at most {max_index + 1}")

    def index_of(self, weed_id: str) -> int:
        try:
            return self._index[weed_id]
        except KeyError:
            raise ValueError(f"weed {weed_id!r} is not in the plan") from None

    def id_of(self, index: int) -> str | None:
        return self._ids[index] if 0 <= index < len(self._ids) else None


@dataclass
class _Pending:
    weed_id: str
    trigger: Trigger
    frame: can.Message
    t_sent: float
    deadline: float
    sends: int = 1
    t_acked: float | None = None


_FINAL = {
    TriggerResult.EXTRACTED: Outcome.EXTRACTED,
    TriggerResult.MISSED: Outcome.MISSED,
    TriggerResult.FAULT: Outcome.FAULT,
    TriggerResult.REJECTED: Outcome.REJECTED,
}


class ToolClient:
    """Triggers the tool and tracks every trigger to one outcome. Thread-safe; close() when done."""

    def __init__(
        self,
        bus: can.BusABC,
        weed_ids: Sequence[str],
        *,
        clock: Clock = time.monotonic,
        ack_timeout_s: float = 0.2,
        max_resends: int = 2,
        result_timeout_s: float = 3.0,
        armed: bool = True,
        on_outcome: Callable[[TriggerOutcome], None] | None = None,
        protocol: Protocol | None = None,
    ) -> None:
        if ack_timeout_s <= 0 or result_timeout_s <= 0 or max_resends < 0:
            raise ValueError("timeouts must be > 0 and max_resends >= 0")
        self._proto = protocol or Protocol()
        self._weeds = WeedIndexMap(
            weed_ids, int(self._proto.signal_range(Trigger, "weed_index")[1])
        )
        self._bus = bus
        self._reader = FrameReader(bus)
        self._clock = clock
        self.ack_timeout_s = ack_timeout_s
        self.max_resends = max_resends
        self.result_timeout_s = result_timeout_s
        self.armed = armed
        self._on_outcome = on_outcome
        # called (message, clock time) for decoded frames that are neither the tool's answers
        # nor its heartbeat: the camera's CameraDetection (mission/run/detections.py)
        self.on_message: Callable[[Any, float], None] | None = None
        self.outcomes: queue.SimpleQueue[TriggerOutcome] = queue.SimpleQueue()
        self.stats = ClientStats()
        self.late_statuses: list[ToolStatus] = []
        self.frames_read = 0  # frames taken from the bus by poll()
        # triggers given up on (no_ack) whose tool may still answer: clock time given up
        self._unanswered: dict[tuple[int, int], float] = {}
        self._lock = threading.RLock()
        self._pending: dict[tuple[int, int], _Pending] = {}
        self._triggered: set[int] = set()
        self._seq = 0
        self._hb_period = self._proto.cycle_time_s(CompanionHeartbeat)
        self._tool_timeout = HEARTBEAT_TIMEOUT_CYCLES * self._proto.cycle_time_s(ToolHeartbeat)
        self._hb_counter = 0
        self._next_hb = clock()
        self._tool_seen: float | None = None
        self.tool_state: ToolState | None = None  # from the latest ToolHeartbeat
        self.tool_fault = FaultCode.NONE
        self._heartbeat(self._next_hb)  # arm the tool before any trigger can reach it

    # -- queries -------------------------------------------------------------------------

    @property
    def pending(self) -> int:
        """Triggers sent that have no outcome yet."""
        return len(self._pending)

    def tool_alive(self) -> bool:
        """A ToolHeartbeat arrived within the last HEARTBEAT_TIMEOUT_CYCLES cycle times."""
        seen = self._tool_seen
        return seen is not None and self._clock() - seen <= self._tool_timeout

    def weed_id_of(self, index: int) -> str | None:
        return self._weeds.id_of(index)

    def may_trigger(self, weed_id: str) -> bool:
        """True when :meth:`trigger` would accept ``weed_id``: never triggered, or its trigger
        ended ``rejected``. ValueError for a weed that is not in the plan."""
        with self._lock:
            return self._weeds.index_of(weed_id) not in self._triggered

    def allow_again(self, weed_id: str) -> bool:
        """A new pass over ``weed_id`` (a revisit pass for a weed the tool missed or never
        answered): it may be triggered once more. False, and nothing changes, while a trigger
        for it waits for its answer. ValueError for a weed that is not in the plan."""
        with self._lock:
            index = self._weeds.index_of(weed_id)
            if any(key[0] == index for key in self._pending):
                return False
            self._triggered.discard(index)
            return True

    # -- commands ------------------------------------------------------------------------

    def trigger(self, weed_id: str, *, lateral_offset_m: float, along_track_m: float) -> int:
        """Send the one trigger for ``weed_id``; returns its sequence number.

        ValueError (ProtocolError) for an unknown weed, a second trigger for the same weed
        (unless the first one ended ``rejected``), or an offset outside the DBC's range;
        nothing is sent then.
        """
        with self._lock:
            index = self._weeds.index_of(weed_id)
            if index in self._triggered:
                raise ValueError(f"weed {weed_id!r} was already triggered (one trigger per weed)")
            seq = self._seq
            if any(key[1] == seq for key in self._pending):
                raise RuntimeError("256 triggers in flight: the sequence number would repeat")
            trig = Trigger(index, seq, lateral_offset_m, along_track_m)
            frame = self._proto.encode(trig)
            now = self._clock()
            self._triggered.add(index)
            self._seq = (seq + 1) % 256
            self._pending[(index, seq)] = _Pending(
                weed_id, trig, frame, now, now + self.ack_timeout_s
            )
            self.stats.triggers += 1
            self._send(frame)
            return seq

    def refresh(self, weed_id: str, *, lateral_offset_m: float, along_track_m: float) -> bool:
        """Send the weed's pending trigger again with a later estimate of its offsets.

        Same WeedIndex and Seq, so the tool never acts twice; a distance-timed tool moves
        its mark if it has not started on the weed (docs/can-protocol.md). Later re-sends
        carry these offsets. False (nothing sent) when the weed has no trigger pending or
        its offsets are out of the DBC's range.
        """
        with self._lock:
            index = self._weeds.index_of(weed_id)
            key = next((k for k in self._pending if k[0] == index), None)
            if key is None:
                return False
            p = self._pending[key]
            trig = Trigger(index, key[1], lateral_offset_m, along_track_m)
            try:
                frame = self._proto.encode(trig)
            except ProtocolError:
                return False
            p.trigger, p.frame = trig, frame
            self.stats.refreshes += 1
            self._send(frame)
            return True

    def settled(self) -> bool:
        """Nothing pending, and no trigger given up on (``no_ack``) whose tool may still answer
        (within ``result_timeout_s`` of giving up): the end of a run waits for this, so the log
        holds every answer the tool sent."""
        with self._lock:
            now = self._clock()
            for key, t in list(self._unanswered.items()):
                if now - t > self.result_timeout_s:
                    del self._unanswered[key]
            return not self._pending and not self._unanswered

    def poll(self, max_frames: int | None = None, wait_wall_s: float = 0.0) -> list[TriggerOutcome]:
        """Read answers, re-send or give up on overdue triggers, send the heartbeat when due.

        ``max_frames``: read at most that many frames, waiting up to ``wait_wall_s`` for them
        (a caller that knows they were received: the loop in lockstep, which counts them).
        Returns the outcomes decided during this call (also queued and called back).
        """
        with self._lock:
            now = self._clock()
            done: list[TriggerOutcome] = []
            if max_frames is None:
                frames = self._reader.drain()
            else:
                frames = self._reader.drain(max_frames) if max_frames > 0 else []
                end = time.monotonic() + wait_wall_s
                while len(frames) < max_frames and time.monotonic() < end:
                    time.sleep(0.0001)
                    frames += self._reader.drain(max_frames - len(frames))
            self.frames_read += len(frames)
            for frame in frames:
                try:
                    msg = self._proto.decode(frame)
                except ProtocolError:
                    self.stats.malformed += 1
                    continue
                if isinstance(msg, ToolStatus):
                    self._on_status(msg, now, done)
                elif isinstance(msg, ToolHeartbeat):
                    self._tool_seen = now
                    self.tool_state, self.tool_fault = msg.state, msg.fault
                elif msg is not None and self.on_message is not None:
                    self.on_message(msg, now)  # another node's (the camera's detections)
            for key, p in list(self._pending.items()):
                if now < p.deadline:
                    continue
                if p.t_acked is not None:
                    detail = f"accepted but no result within {self.result_timeout_s:g} s"
                    done.append(self._finish(key, Outcome.NO_ACK, now, None, detail))
                elif p.sends <= self.max_resends:
                    p.sends += 1
                    p.deadline = now + self.ack_timeout_s
                    self.stats.resends += 1
                    self._send(p.frame)
                else:
                    detail = f"no ack after {p.sends} sends"
                    done.append(self._finish(key, Outcome.NO_ACK, now, None, detail))
            # (or the clock stepped back: the companion's vehicle clock, extrapolated through a
            # busy spell, resyncs to the vehicle's readings, and the schedule must follow it,
            # or the tool goes without a heartbeat, DISARMED, until the clock catches up)
            if now >= self._next_hb or self._next_hb > now + self._hb_period:
                self._heartbeat(now)
        for outcome in done:
            self.outcomes.put(outcome)
            if self._on_outcome is not None:
                self._on_outcome(outcome)
        return done

    def wait(self, max_wall_s: float, poll_interval_s: float = 0.001) -> bool:
        """Poll until no trigger is pending or ``max_wall_s`` of *wall* time passed.

        For real-time clocks (hardware, another process); a simulated clock must be advanced
        by its owner, which then calls poll() itself. True when nothing is pending.
        """
        end = time.monotonic() + max_wall_s
        while True:
            self.poll()
            if not self._pending:
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(poll_interval_s)

    def close(self) -> None:
        self._reader.stop()

    # -- internals -----------------------------------------------------------------------

    def _on_status(self, st: ToolStatus, now: float, done: list[TriggerOutcome]) -> None:
        self.stats.statuses += 1
        key = (st.weed_index, st.seq)
        p = self._pending.get(key)
        if p is None:
            self.stats.unmatched_statuses += 1
            self.late_statuses.append(st)
            if st.result != TriggerResult.ACCEPTED:
                self._unanswered.pop(key, None)  # the late answer came: nothing to wait for
            return
        if st.result == TriggerResult.ACCEPTED:
            if p.t_acked is None:  # a repeated ack (answer to a re-send) changes nothing
                p.t_acked = now
                p.deadline = now + self.result_timeout_s
            return
        detail = st.result.name.lower()
        if st.result == TriggerResult.REJECTED:
            detail = f"rejected: tool {st.state.name}"
            self._triggered.discard(key[0])  # never actuated: the weed may be tried again
        elif st.fault != FaultCode.NONE:
            detail = f"fault {st.fault.name}"
        done.append(self._finish(key, _FINAL[st.result], now, st, detail))

    def _finish(
        self,
        key: tuple[int, int],
        outcome: Outcome,
        now: float,
        status: ToolStatus | None,
        detail: str,
    ) -> TriggerOutcome:
        p = self._pending.pop(key)
        if outcome == Outcome.NO_ACK:
            self._unanswered[key] = now
        return TriggerOutcome(
            weed_id=p.weed_id,
            weed_index=key[0],
            seq=key[1],
            outcome=outcome,
            sends=p.sends,
            t_sent=p.t_sent,
            t_acked=p.t_acked,
            t_done=now,
            tool_state=None if status is None else status.state,
            fault=FaultCode.NONE if status is None else status.fault,
            detail=detail,
        )

    def _heartbeat(self, now: float) -> None:
        self._send(self._proto.encode(CompanionHeartbeat(self._hb_counter, self.armed)))
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_hb = min(max(self._next_hb + self._hb_period, now), now + self._hb_period)

    def _send(self, frame: can.Message) -> None:
        try:
            self._bus.send(frame)
        except can.CanError:
            self.stats.send_errors += 1  # the re-send budget covers a frame that did not go out
