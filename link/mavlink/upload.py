"""One mission upload's state machine: the ground station's side of MISSION_COUNT .. MISSION_ACK.

MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST_INT or legacy MISSION_REQUEST
(ArduPilot), in whatever order and as often as the vehicle asks, until its MISSION_ACK. When
the next request does not come within the RTO, the items of :func:`repeat_window` go again
(from the one asked for last to the one after the highest sent: usually two, as the lost
message may be the next request); before the first request MISSION_COUNT is repeated. When
the final ACK does not come, the last item goes again (PX4 ACKs it again) and, in turn (never
with PX4), MISSION_REQUEST_LIST asks whether the vehicle finished: its list is then
downloaded and compared (``confirm``).

:class:`Upload` keeps what was sent when, what the vehicle asked for and the deadlines; each
message (or silence) is one handler that returns True when the upload is done, or raises
:class:`~link.mavlink.errors.TransferError`. :meth:`MissionClient.upload
<link.mavlink.mission_client.MissionClient.upload>` is its front end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from link.mavlink import mavutil
from link.mavlink.errors import TransferError
from link.mavlink.items import MissionItem, MissionResult
from link.mavlink.transfer import MAYBE_STALE, Session, TransferStats, mission_type_of

mavlink = mavutil.mavlink

#: ``confirm(count)``: True when the vehicle holds the items (``count``, when given, is the
#: length of its list as it announced it): a finished upload whose final ACK was lost.
Confirm = Callable[[int | None], bool]


def repeat_window(asked: int, sent: Iterable[int], count: int) -> range:
    """The items the vehicle may be waiting for after a timeout.

    From ``asked`` (the highest seq it asked for, -1 before any) up to the one after the
    highest in ``sent`` (it takes items in order, whether asked for or not), but no further
    than two past ``asked`` (earlier repeats must not grow it) and never past the last of
    ``count`` items.
    """
    top = min(max(sent, default=asked) + 1, asked + 2)
    return range(max(asked, 0), min(top, count - 1) + 1)


class Upload:
    """One upload's state: what was sent when, what the vehicle asked for, the deadlines."""

    def __init__(
        self, session: Session, items: list[MissionItem], mission_type: int, confirm: Confirm
    ) -> None:
        self.s = session
        self.items = items
        self.mission_type = mission_type
        self.confirm = confirm
        self.count = len(items)
        self.stats = TransferStats(items=self.count)
        self.t0 = self.s.clock()
        self.bar = session.bar(self.count, "upload")
        self.sys, self.comp = session.target.system, session.target.component
        self.sent_at: dict[int, float] = {}
        self.resent: set[int] = set()  # Karn: no RTT sample from these
        self.count_msg = mavlink.MAVLink_mission_count_message(
            self.sys, self.comp, self.count, mission_type
        )
        self.count_at = self.t0
        self.count_resent = False
        self.last_sent: int | None = None  # the item we sent most recently
        self.highest = -1  # highest seq the vehicle has asked for
        self.progress_t = self.t0  # last progress: the no-progress timeout counts from here
        self.last_t = self.t0  # when we last sent something the vehicle should answer
        self.tries = 0  # consecutive timeouts
        # A result that may not be final (ERROR, INVALID_SEQUENCE, a list that did not match):
        # (message, MAV_MISSION_RESULT or None, when). Final if the vehicle asks nothing more.
        self.error: tuple[str, int | None, float] | None = None
        self.probe_at: float | None = None  # when we last sent MISSION_REQUEST_LIST
        self.probe_open = False  # a probe the vehicle has not answered (it may be sending)
        # PX4 must not be probed: while receiving it takes MISSION_REQUEST_LIST as the end of
        # the upload when its OLD list has one or two items fewer (mavlink_mission.cpp
        # handle_mission_request_list, maybe_completed), answers from the old list, and stays
        # in its sending state 5 s. The repeated last item suffices: idle, it ACKs a repeat.
        self.may_probe = not session.target.is_px4

    # -------------------------------------------------------------- the run

    def run(self) -> TransferStats:
        """Upload; the stats once the vehicle holds the items. Closes the progress bar."""
        try:
            self.s.link.send(self.count_msg)
            done = False
            try:
                self._loop()
                done = True
            finally:
                self._close_probe(done)
        finally:
            if self.bar is not None:
                self.bar.close()
        self.stats.duration_s = self.s.clock() - self.t0
        self.stats.srtt_s = self.s.rtt.srtt
        return self.stats

    def _close_probe(self, done: bool) -> None:
        if self.probe_open:
            # The vehicle may have begun sending its list on our last probe: close it.
            result = MissionResult.ACCEPTED if done else MissionResult.OPERATION_CANCELLED
            self.s.ack_quietly(self.mission_type, result)

    def _loop(self) -> None:
        while not self._next(self._wait()):
            pass
        if self.bar is not None:
            self.bar.update(self.count - self.bar.n)

    def _wait(self):
        """The next message for this upload, or None at the first deadline due."""
        until = min(self.last_t + self.s.rtt.rto, self._deadline())
        if self.error is not None:
            until = min(until, self.error[2] + self.s.error_grace())
        return self.s.recv(until, self.stats)

    def _next(self, msg) -> bool:
        """Handle one message (None: a silence); True when the upload is done."""
        now = self.s.clock()
        if msg is None:
            return self._on_silence(now)
        if mission_type_of(msg) != self.mission_type:
            return False
        mtype = msg.get_type()
        if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(msg, now)
            return False
        if mtype == "MISSION_COUNT" and self.probe_at is not None:
            return self._on_probe_answer(int(msg.count), now)
        if mtype == "MISSION_ACK":
            return self._on_ack(int(msg.type), now)
        return False

    # -------------------------------------------------------------- state

    @property
    def all_sent(self) -> bool:
        """The last item went out: the vehicle may hold them all, a silence may be a lost ACK."""
        return self.count > 0 and (self.count - 1) in self.sent_at

    def _deadline(self) -> float:
        return self.progress_t + self.s.timeout_s

    def _what(self) -> str:
        if self.last_sent is None:
            return "waiting for the first item request"
        if self.all_sent:
            return "waiting for the final acknowledgement"
        return f"waiting for the request after item {self.highest}"

    def _rejected(self, result: int | None, message: str | None = None) -> TransferError:
        return TransferError(
            message or f"{self.s.target.name} rejected the upload of {self.count} items", result
        )

    def _final_error(self, tries: int) -> TransferError:
        """Out of time or retries: the vehicle's pending refusal, else its silence."""
        if self.error is not None:
            return self._rejected(self.error[1], self.error[0])
        return self.s.silence_error(f"uploading ({self._what()})", tries, self.progress_t)

    # -------------------------------------------------------------- sending

    def _send_item(self, seq: int, now: float, *, retransmission: bool) -> None:
        if retransmission or seq in self.sent_at:
            self.resent.add(seq)
        if retransmission:
            self.stats.retransmissions += 1
        self.sent_at[seq] = now
        self.last_sent = seq
        self.s.link.send(self.items[seq].to_message(self.sys, self.comp))

    def _probe(self, now: float) -> None:
        self.stats.retransmissions += 1
        self.probe_at, self.probe_open = now, True
        self.s.link.send(
            mavlink.MAVLink_mission_request_list_message(self.sys, self.comp, self.mission_type)
        )

    # -------------------------------------------------------------- silence

    def _on_silence(self, now: float) -> bool:
        if self.error is not None and now >= self.error[2] + self.s.error_grace():
            message, result, _ = self.error
            if result is not None and self.all_sent and self.confirm(None):
                return True
            raise self._rejected(result, message)
        if now >= self._deadline():
            raise self._final_error(self.tries)
        if now < self.last_t + self.s.rtt.rto:
            return False  # woken early (a deadline that has not passed)
        self.tries += 1
        if self.tries > self.s.retries:
            raise self._final_error(self.tries - 1)
        self.s.rtt.backoff()
        self.last_t = now
        self._resend(now)
        return False

    def _resend(self, now: float) -> None:
        """After a timeout: MISSION_COUNT again, a probe, or the window of items."""
        if self.last_sent is None:
            self.stats.retransmissions += 1
            self.count_at, self.count_resent = now, True
            self.s.link.send(self.count_msg)
        elif self.all_sent and self.may_probe and self.tries % 2 == 0:
            self._probe(now)  # did the vehicle finish, and its ACK got lost?
        else:
            # An item or a request was lost; the vehicle may be waiting for any item of the
            # window (it takes items in order whether asked for or not). Less than the whole
            # window could leave it waiting for one we do not send while our repeats keep
            # resetting its own re-request timer (MAVSDK refreshes it on any item).
            for seq in repeat_window(self.highest, self.sent_at, self.count):
                self._send_item(seq, now, retransmission=True)

    # -------------------------------------------------------------- requests

    def _on_request(self, msg, now: float) -> None:
        seq = int(msg.seq)
        self.stats.requests += 1
        if msg.get_type() == "MISSION_REQUEST":
            self.stats.legacy_requests += 1
        if not 0 <= seq < self.count:
            return  # nonsense request; the vehicle will time out or ack an error
        self.error = None  # still asking: an earlier error was not the end
        self._sample_rtt(seq, now)
        if seq > self.highest:
            if self.bar is not None:
                self.bar.update(seq - self.bar.n)
            self.highest = seq
            self.progress_t = now  # the backoff stays: only a clean RTT sample clears it
            self.tries = 0
        prev = self.sent_at.get(seq)
        if prev is not None and now - prev < self.s.rtt.horizon:
            # Sent within a round trip (the RTO): the vehicle asked before our copy arrived (a
            # repeat after a timeout, a duplicated request). Answering would put a second copy
            # on the link, which ArduPilot answers with ERROR once it has all items; if ours was
            # lost, our own timeout repeats it.
            self.stats.duplicates_ignored += 1
            return
        self.tries = 0  # the vehicle is asking: the link lives
        self.last_t = now
        self._send_item(seq, now, retransmission=False)

    def _sample_rtt(self, seq: int, now: float) -> None:
        """Round-trip sample: our last answer (sent once) produced this request (Karn)."""
        if self.last_sent is None:
            if seq == 0 and not self.count_resent:
                self.s.rtt.sample(now - self.count_at)
        elif seq == self.last_sent + 1 and self.last_sent not in self.resent:
            self.s.rtt.sample(now - self.sent_at[self.last_sent])

    def _on_probe_answer(self, count: int, now: float) -> bool:
        # The vehicle answers our MISSION_REQUEST_LIST: it is no longer receiving (or it
        # answers from its old list while it still receives: then it asks again).
        self.probe_open = False
        if count != self.count:
            # Close the send the probe began (the download in confirm closes its own).
            self.s.ack(self.mission_type, MissionResult.ACCEPTED)
        elif self.confirm(count):
            return True
        if self.error is None:  # an error the vehicle sent explains more than this
            self.error = (
                f"{self.s.target.name} ended the upload of {self.count} items without "
                "acknowledging it, and its list does not match",
                None,
                now,
            )
        return False

    # -------------------------------------------------------------- acknowledgements

    def _on_ack(self, result: int, now: float) -> bool:
        if result == MissionResult.ACCEPTED:
            # Ours only once the vehicle asked for the last item, or for the one before when
            # our window then sent the last (its request may be the lost message): anything
            # earlier is a stale ACK from an earlier transfer.
            return self.count == 0 or (self.all_sent and self.highest >= self.count - 2)
        if result == MissionResult.DENIED and self.probe_at is not None and self.highest >= 0:
            self.probe_open = False
            return False  # our probe, while it still receives (ArduPilot)
        if result in MAYBE_STALE:
            self._on_maybe_stale(result, now)
            return False
        capacity = None
        if result == MissionResult.NO_SPACE:
            capacity = self.s.capacity(self.stats) or self.s.wait_capacity(self.stats)
        raise TransferError(
            f"{self.s.target.name} rejected the upload of {self.count} items", result, capacity
        )

    def _on_maybe_stale(self, result: int, now: float) -> None:
        # INVALID_SEQUENCE is recoverable (mavlink.io): an item of ours arrived twice or
        # early. ERROR may be final, or a late duplicate of ours hitting a finished upload
        # (ArduPilot: our repeat of the last item after a lost ACK), or a repeated COUNT
        # (PX4). Decided by whether the vehicle asks again.
        if self.error is None:  # the first: later ones may answer our repeats
            self.error = (
                f"{self.s.target.name} rejected the upload of {self.count} items",
                result,
                now,
            )
        if (
            result == MissionResult.ERROR
            and self.all_sent
            and self.may_probe
            and self.probe_at is None
        ):
            self.last_t = now
            self._probe(now)  # most likely it finished and our repeat came late
