"""The ground station's half of the MAVLink mission protocol (mavlink.io services/mission).

Upload: MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST_INT or legacy MISSION_REQUEST
(ArduPilot), in whatever order and as often as the vehicle asks, until its MISSION_ACK. When the
next request does not come in time, the items from the one asked for last to the one after the
highest sent (usually two: the lost message may be the next request) are sent again; before the
first request MISSION_COUNT is repeated. Download: MISSION_REQUEST_LIST, MISSION_COUNT,
MISSION_REQUEST_INT per item, final MISSION_ACK.

Timeouts adapt to the link: the retransmission timeout is the RFC 6298 estimate
``SRTT + 4 RTTVAR``, but at least ``2 SRTT``, over request->answer round trips (Karn's rule: a
retransmitted exchange gives no sample), clamped to [min_rto, max_rto] and doubled on each
consecutive timeout; only a clean sample undoes the backoff. After ``retries`` consecutive
timeouts, or ``timeout_s`` without progress, the transfer fails. Every wait goes through
:meth:`MavLink.recv`, which keeps our 1 Hz HEARTBEAT going.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from link.mavlink import mavutil
from link.mavlink.connection import MavLink, Target
from link.mavlink.errors import LinkError, TransferError
from link.mavlink.items import (
    MissionItem,
    MissionResult,
    MissionType,
    item_differences,
    renumber,
    unstored_fields,
)

mavlink = mavutil.mavlink

_CAPACITY = re.compile(r"Only (\d+) items are supported")
_MAYBE_STALE = frozenset({MissionResult.ERROR, MissionResult.INVALID_SEQUENCE})
_STALE_STRIKES = 3  # maybe-stale refusals an exchange ignores (then asks again) before failing


class RttEstimator:
    """RFC 6298 retransmission timeout from measured round trips (at least 2 SRTT), with
    exponential backoff."""

    def __init__(self, initial_s: float = 1.0, min_s: float = 0.02, max_s: float = 5.0) -> None:
        self.min_s, self.max_s = min_s, max_s
        self.srtt: float | None = None
        self.rttvar = 0.0
        self._rto = initial_s
        self._backoff = 1.0
        self.samples = 0

    def sample(self, rtt: float) -> None:
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2.0
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt
        # RFC 6298's SRTT + 4 RTTVAR, but at least twice the round trip: on a steady serial
        # link RTTVAR goes to 0, and a few ms behind a HEARTBEAT would fire spurious repeats.
        self._rto = self.srtt + max(4.0 * self.rttvar, self.srtt, 0.005)
        self._backoff = 1.0
        self.samples += 1

    def backoff(self) -> None:
        """Double the RTO. Only a clean sample (:meth:`sample`) undoes it (RFC 6298 5.7): an
        answer to a repeated message says nothing about the round trip, and clearing the backoff
        on it would keep the RTO below a round trip that has grown, repeating every message."""
        self._backoff = min(self._backoff * 2.0, 64.0)

    @property
    def horizon(self) -> float:
        """The longest a round trip is expected to take: the RTO before the floor and backoff,
        never more than :attr:`rto` (0 before a sample)."""
        return 0.0 if self.srtt is None else min(self._rto, self.rto)

    @property
    def rto(self) -> float:
        # RFC 6298: the bounded RTO is what backs off (5.5), so a floor-clamped one doubles too.
        return min(max(self._rto, self.min_s) * self._backoff, self.max_s)


@dataclass
class TransferStats:
    items: int = 0
    duration_s: float = 0.0
    retransmissions: int = 0  # our own resends after a timeout
    requests: int = 0  # requests (or answers) received
    legacy_requests: int = 0  # MISSION_REQUEST (float) rather than MISSION_REQUEST_INT
    duplicates_ignored: int = 0
    srtt_s: float | None = None
    statustext: list[str] = field(default_factory=list)


class MissionClient:
    """Mission, fence and rally transfers with one autopilot over a :class:`MavLink`."""

    def __init__(
        self,
        link: MavLink,
        target: Target,
        *,
        retries: int = 10,
        timeout_s: float = 15.0,
        rtt: RttEstimator | None = None,
        progress: bool | None = None,
        statustext: Callable[[str], None] | None = None,
    ) -> None:
        self.link = link
        self.target = target
        self.retries = retries
        self.timeout_s = timeout_s
        self.rtt = rtt or RttEstimator()
        self.progress = progress
        self._statustext = statustext

    # ------------------------------------------------------------------ receiving

    def _from_target(self, msg) -> bool:
        if msg.get_srcSystem() != self.target.system:
            return False
        if msg.get_type() == "STATUSTEXT":
            return True  # any component of the vehicle may explain a refusal
        if msg.get_srcComponent() != self.target.component:
            return False
        ts = getattr(msg, "target_system", None)
        return ts is None or ts in (0, self.link.source[0])

    def _recv(self, until: float, stats: TransferStats):
        """Next message from the target before ``until`` (monotonic), or None."""
        while (remaining := until - time.monotonic()) > 0:
            msg = self.link.recv(remaining)
            if msg is None:
                # A thread that woke late must not call a timeout while the answer waits.
                msg = self.link.recv(0.0)
                if msg is None:
                    return None
            if not self._from_target(msg):
                continue
            if msg.get_type() == "STATUSTEXT":
                text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
                stats.statustext.append(text)
                if self._statustext:
                    self._statustext(text)
                continue
            return msg
        return None

    def _fail_silence(self, what: str, tries: int, since: float) -> TransferError:
        hint = ""
        if self.link.signed and self.link.rejected:
            hint = f"; {self.link.rejected} messages were dropped for a bad or missing signature"
        return TransferError(
            f"no answer from {self.target.name} (system {self.target.system}) while {what} "
            f"after {tries} retries / {time.monotonic() - since:.1f} s{hint}"
        )

    def _ack(self, mission_type: int, result: int):
        return mavlink.MAVLink_mission_ack_message(
            self.target.system, self.target.component, result, mission_type
        )

    def _cancel(self, mission_type: int) -> None:
        for _ in range(2):  # the link may drop one
            try:
                self.link.send(self._ack(mission_type, MissionResult.OPERATION_CANCELLED))
            except LinkError:
                pass

    def _capacity(self, stats: TransferStats) -> int | None:
        for text in reversed(stats.statustext):
            m = _CAPACITY.search(text)
            if m:
                return int(m.group(1))
        return None

    # ------------------------------------------------------------------ upload

    def upload(
        self, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION
    ) -> TransferStats:
        """Replace the vehicle's list of ``mission_type`` with ``items`` (seq must be 0..n-1).

        Every request is answered. When the next request does not come within the RTO, an
        item or a request was lost (mavlink.io: a message that needs an answer is resent on
        timeout): the items from the one the vehicle asked for last to the one after the
        highest sent go again (never past the last; usually two). A vehicle drops an item it
        did not expect (MAVSDK, PX4) or answers INVALID_SEQUENCE (ArduPilot), which is
        recoverable; an ERROR is final only if the vehicle then stops asking. Before the first
        request MISSION_COUNT is repeated. When the final ACK does not come, the last item goes
        again (PX4 ACKs it again) and, in turn (never with PX4, which can take it as the end
        of its upload), MISSION_REQUEST_LIST asks whether the vehicle finished: its list is then
        downloaded and compared.

        Fails after ``timeout_s`` without progress (a request for an item not asked for before,
        or the final ACK: re-requests of one item are not progress), or after ``retries``
        consecutive timeouts.
        """
        items = list(items)
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"item {i} has seq {it.seq}; renumber the items first")
            if it.mission_type != mission_type:
                raise ValueError(f"item {i} has mission_type {it.mission_type}, not {mission_type}")
        up = _Upload(self, items, mission_type)
        try:
            up.run()
        except KeyboardInterrupt:
            self._cancel(mission_type)
            raise
        finally:
            if up.bar is not None:
                up.bar.close()
        up.stats.duration_s = time.monotonic() - up.t0
        up.stats.srtt_s = self.rtt.srtt
        return up.stats

    def _error_grace(self) -> float:
        """How long an error ACK waits for a further request: three of ArduPilot's 1 s
        re-requests (so one or two lost on the link do not turn a recoverable ACK final)."""
        return max(3.5, 3.0 * self.rtt.rto)

    def _wait_capacity(self, stats: TransferStats) -> int | None:
        """ArduPilot sends "Only N items are supported" just after ACK(NO_SPACE): wait for it."""
        until = time.monotonic() + min(max(2.0 * self.rtt.rto, 0.5), 2.0)
        while (capacity := self._capacity(stats)) is None and time.monotonic() < until:
            if self._recv(until, stats) is None:
                break
        return capacity

    def _confirm(
        self,
        items: list[MissionItem],
        mission_type: int,
        stats: TransferStats,
        count: int | None = None,
    ) -> bool:
        """True when the vehicle holds ``items`` (downloaded and compared): a lost final ACK."""
        if count is not None and count != len(items):
            return False
        try:
            return not self.verify(items, mission_type)
        except TransferError:
            return False

    def upload_slice(
        self,
        items: Sequence[MissionItem],
        start: int,
        stop: int,
        *,
        home: MissionItem | None = None,
        mission_type: int = MissionType.MISSION,
    ) -> TransferStats:
        """Upload ``items[start:stop]`` as the whole mission (renumbered from 0).

        For segment-by-segment driving; pass ``home`` for ArduPilot, which keeps seq 0 for it.
        """
        part = list(items[start:stop])
        if home is not None:
            part = [home, *part]
        return self.upload(renumber(part), mission_type)

    # ------------------------------------------------------------------ download

    def _exchange(
        self,
        send: Callable[[], None],
        accept: Callable[[object], object],
        what: str,
        stats: TransferStats,
        mission_type: int | None = None,
    ):
        """Send, wait for a message ``accept`` maps to non-None; resend on RTO; bounded.

        A refusing MISSION_ACK fails it, unless it is for another ``mission_type`` (None: any
        counts), or one of the first few ERROR / INVALID_SEQUENCE (perhaps stale)."""
        tries = 0
        start = time.monotonic()
        sent_t = start
        first = True
        strikes = 0
        send()
        while True:
            msg = self._recv(min(sent_t + self.rtt.rto, start + self.timeout_s), stats)
            now = time.monotonic()
            if msg is None:
                if now >= start + self.timeout_s:
                    raise self._fail_silence(what, tries, start)
                if now < sent_t + self.rtt.rto:
                    continue
                tries += 1
                if tries > self.retries:
                    raise self._fail_silence(what, tries - 1, start)
                self.rtt.backoff()
                stats.retransmissions += 1
                first = False
                sent_t = now
                send()
                continue
            if (
                msg.get_type() == "MISSION_ACK"
                and int(msg.type) != MissionResult.ACCEPTED
                and mission_type in (None, int(getattr(msg, "mission_type", 0) or 0))
            ):
                code = int(msg.type)
                if code in _MAYBE_STALE and strikes < _STALE_STRIKES:
                    # Perhaps the answer to a late duplicate from an earlier transfer
                    # (ArduPilot ACKs ERROR to each item after its upload ended; the upload's
                    # window may have sent several): ask again.
                    strikes, first, sent_t = strikes + 1, False, now
                    send()
                    continue
                raise TransferError(f"{self.target.name} refused {what}", code)
            value = accept(msg)
            if value is not None:
                if first:
                    self.rtt.sample(now - sent_t)
                return value

    def download(self, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
        """The vehicle's list of ``mission_type`` (ArduPilot: seq 0 is its current home)."""
        items, _ = self.download_with_stats(mission_type)
        return items

    def download_with_stats(
        self, mission_type: int = MissionType.MISSION
    ) -> tuple[list[MissionItem], TransferStats]:
        stats = TransferStats()
        t0 = time.monotonic()
        sys_, comp = self.target.system, self.target.component

        def is_count(msg):
            if (
                msg.get_type() == "MISSION_COUNT"
                and int(getattr(msg, "mission_type", 0) or 0) == mission_type
            ):
                return int(msg.count)
            return None

        try:
            count = self._exchange(
                lambda: self.link.send(
                    mavlink.MAVLink_mission_request_list_message(sys_, comp, mission_type)
                ),
                is_count,
                "answering the mission request list",
                stats,
                mission_type,
            )
            stats.items = count
            items: list[MissionItem] = []
            bar = self._bar(count, "download")
            try:
                for seq in range(count):

                    def is_item(msg, seq=seq):
                        if (
                            msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                            and int(msg.seq) == seq
                            and int(getattr(msg, "mission_type", 0) or 0) == mission_type
                        ):
                            return MissionItem.from_message(msg)
                        return None

                    items.append(
                        self._exchange(
                            lambda seq=seq: self.link.send(
                                mavlink.MAVLink_mission_request_int_message(
                                    sys_, comp, seq, mission_type
                                )
                            ),
                            is_item,
                            f"sending item {seq} of {count}",
                            stats,
                            mission_type,
                        )
                    )
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
            self.link.send(self._ack(mission_type, MissionResult.ACCEPTED))
        except (KeyboardInterrupt, TransferError):
            # The vehicle may be in its sending state: end it rather than leave it busy.
            self._cancel(mission_type)
            raise
        stats.duration_s = time.monotonic() - t0
        stats.srtt_s = self.rtt.srtt
        return items, stats

    # ------------------------------------------------------------------ others

    def clear(self, mission_type: int = MissionType.MISSION) -> None:
        stats = TransferStats()
        sys_, comp = self.target.system, self.target.component

        def is_ack(msg):
            if (
                msg.get_type() == "MISSION_ACK"
                and int(getattr(msg, "mission_type", 0) or 0) == mission_type
            ):
                return True
            return None

        self._exchange(
            lambda: self.link.send(
                mavlink.MAVLink_mission_clear_all_message(sys_, comp, mission_type)
            ),
            is_ack,
            "clearing the mission",
            stats,
            mission_type,
        )

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current mission item; waits for MISSION_CURRENT to confirm."""
        stats = TransferStats()
        sys_, comp = self.target.system, self.target.component

        def is_current(msg):
            return True if msg.get_type() == "MISSION_CURRENT" and int(msg.seq) == seq else None

        self._exchange(
            lambda: self.link.send(mavlink.MAVLink_mission_set_current_message(sys_, comp, seq)),
            is_current,
            f"setting the current item to {seq}",
            stats,
        )

    def verify(
        self, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION
    ) -> list[str]:
        """Download and compare with ``items``; the differences, one line each ([] when equal).

        ArduPilot replaces seq 0 of a mission with its current home: that item is compared by
        kind (command) only. Fields the vehicle does not store are not compared
        (:func:`~link.mavlink.items.unstored_fields`: the frame of a DO item, and for ArduPilot
        a fence item's autocontinue, param2..4 and z).
        """
        got = self.download(mission_type)
        diffs: list[str] = []
        if len(got) != len(items):
            diffs.append(f"the vehicle holds {len(got)} items, {len(items)} were uploaded")
        ardupilot = self.target.is_ardupilot
        home_by_kind = ardupilot and mission_type == MissionType.MISSION
        for sent, back in zip(items, got, strict=False):
            d = item_differences(
                sent,
                back,
                by_kind=home_by_kind and sent.seq == 0,
                ignore=unstored_fields(sent, ardupilot=ardupilot),
            )
            if d:
                diffs.append(f"item {sent.seq}: " + ", ".join(d))
        return diffs

    def _bar(self, total: int, desc: str):
        if self.progress is False or total < 20:
            return None
        from tqdm import tqdm

        return tqdm(
            total=total,
            desc=desc,
            unit="item",
            file=sys.stderr,
            leave=False,
            disable=None if self.progress is None else False,
        )


class _Done(Exception):
    """The upload ended successfully (internal control flow of :class:`_Upload`)."""


class _Upload:
    """One upload's state: what was sent when, what the vehicle asked for, the deadlines."""

    def __init__(self, client: MissionClient, items: list[MissionItem], mission_type: int) -> None:
        self.c = client
        self.items = items
        self.mission_type = mission_type
        self.count = len(items)
        self.stats = TransferStats(items=self.count)
        self.t0 = time.monotonic()
        self.bar = client._bar(self.count, "upload")
        self.sys, self.comp = client.target.system, client.target.component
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
        self.may_probe = not client.target.is_px4

    # -------------------------------------------------------------- helpers

    @property
    def all_sent(self) -> bool:
        """The last item went out: the vehicle may hold them all, a silence may be a lost ACK."""
        return self.count > 0 and (self.count - 1) in self.sent_at

    def _window(self) -> range:
        """The items the vehicle may be waiting for: from the one it asked for last up to the
        one after the highest we sent (it takes items in order, whether asked for or not), but
        no further than two past the highest asked for: earlier repeats must not grow it."""
        top = min(max(self.sent_at, default=self.highest) + 1, self.highest + 2)
        return range(max(self.highest, 0), min(top, self.count - 1) + 1)

    def _deadline(self) -> float:
        return self.progress_t + self.c.timeout_s

    def _progress(self, now: float) -> None:
        # The backoff stays: only a clean RTT sample clears it (RttEstimator.backoff).
        self.progress_t = now

    def _send_item(self, seq: int, now: float, *, retransmission: bool) -> None:
        if retransmission or seq in self.sent_at:
            self.resent.add(seq)
        if retransmission:
            self.stats.retransmissions += 1
        self.sent_at[seq] = now
        self.last_sent = seq
        self.c.link.send(self.items[seq].to_message(self.sys, self.comp))

    def _probe(self, now: float) -> None:
        self.stats.retransmissions += 1
        self.probe_at, self.probe_open = now, True
        self.c.link.send(
            mavlink.MAVLink_mission_request_list_message(self.sys, self.comp, self.mission_type)
        )

    def _what(self) -> str:
        if self.last_sent is None:
            return "waiting for the first item request"
        if self.all_sent:
            return "waiting for the final acknowledgement"
        return f"waiting for the request after item {self.highest}"

    def _rejected(self, result: int | None, message: str | None = None) -> TransferError:
        return TransferError(
            message or f"{self.c.target.name} rejected the upload of {self.count} items", result
        )

    # -------------------------------------------------------------- the loop

    def run(self) -> None:
        self.c.link.send(self.count_msg)
        done = False
        try:
            self._loop()
            done = True
        finally:
            if self.probe_open:
                # The vehicle may have begun sending its list on our last probe: close it.
                result = MissionResult.ACCEPTED if done else MissionResult.OPERATION_CANCELLED
                try:
                    self.c.link.send(self.c._ack(self.mission_type, result))
                except LinkError:
                    pass

    def _loop(self) -> None:
        grace = self.c._error_grace
        try:
            while True:
                until = min(self.last_t + self.c.rtt.rto, self._deadline())
                if self.error is not None:
                    until = min(until, self.error[2] + grace())
                msg = self.c._recv(until, self.stats)
                now = time.monotonic()
                if msg is None:
                    self._on_silence(now)
                    continue
                mtype = msg.get_type()
                if int(getattr(msg, "mission_type", 0) or 0) != self.mission_type:
                    continue
                if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    self._on_request(msg, now)
                elif mtype == "MISSION_COUNT" and self.probe_at is not None:
                    self._on_probe_answer(int(msg.count), now)
                elif mtype == "MISSION_ACK":
                    self._on_ack(int(msg.type), now)
        except _Done:
            if self.bar is not None:
                self.bar.update(self.count - self.bar.n)

    def _on_silence(self, now: float) -> None:
        c = self.c
        if self.error is not None and now >= self.error[2] + c._error_grace():
            message, result, _ = self.error
            if result is not None and self.all_sent and self._confirm():
                raise _Done
            raise self._rejected(result, message)
        if now >= self._deadline():
            if self.error is not None:
                raise self._rejected(self.error[1], self.error[0])
            raise c._fail_silence(f"uploading ({self._what()})", self.tries, self.progress_t)
        if now < self.last_t + c.rtt.rto:
            return  # woken early (a deadline that has not passed)
        self.tries += 1
        if self.tries > c.retries:
            if self.error is not None:
                raise self._rejected(self.error[1], self.error[0])
            raise c._fail_silence(f"uploading ({self._what()})", self.tries - 1, self.progress_t)
        c.rtt.backoff()
        self.last_t = now
        if self.last_sent is None:
            self.stats.retransmissions += 1
            self.count_at, self.count_resent = now, True
            c.link.send(self.count_msg)
        elif self.all_sent and self.may_probe and self.tries % 2 == 0:
            self._probe(now)  # did the vehicle finish, and its ACK got lost?
        else:
            # An item or a request was lost; the vehicle may be waiting for any item of the
            # window (it takes items in order whether asked for or not). Less than the whole
            # window could leave it waiting for one we do not send while our repeats keep
            # resetting its own re-request timer (MAVSDK refreshes it on any item).
            for seq in self._window():
                self._send_item(seq, now, retransmission=True)

    def _on_request(self, msg, now: float) -> None:
        c = self.c
        seq = int(msg.seq)
        self.stats.requests += 1
        if msg.get_type() == "MISSION_REQUEST":
            self.stats.legacy_requests += 1
        if not 0 <= seq < self.count:
            return  # nonsense request; the vehicle will time out or ack an error
        self.error = None  # still asking: an earlier error was not the end
        # Round-trip sample: our last answer (sent once) produced this request.
        if self.last_sent is None and seq == 0 and not self.count_resent:
            c.rtt.sample(now - self.count_at)
        elif (
            self.last_sent is not None
            and seq == self.last_sent + 1
            and self.last_sent not in self.resent
        ):
            c.rtt.sample(now - self.sent_at[self.last_sent])
        if seq > self.highest:
            if self.bar is not None:
                self.bar.update(seq - self.bar.n)
            self.highest = seq
            self._progress(now)
            self.tries = 0
        prev = self.sent_at.get(seq)
        if prev is not None and now - prev < c.rtt.horizon:
            # Sent within a round trip (the RTO): the vehicle asked before our copy arrived (a
            # repeat after a timeout, a duplicated request). Answering would put a second copy
            # on the link, which ArduPilot answers with ERROR once it has all items; if ours was
            # lost, our own timeout repeats it.
            self.stats.duplicates_ignored += 1
            return
        self.tries = 0  # the vehicle is asking: the link lives
        self.last_t = now
        self._send_item(seq, now, retransmission=False)

    def _on_probe_answer(self, count: int, now: float) -> None:
        # The vehicle answers our MISSION_REQUEST_LIST: it is no longer receiving (or it
        # answers from its old list while it still receives: then it asks again).
        self.probe_open = False
        if count != self.count:
            # Close the send the probe began (the download in _confirm closes its own).
            self.c.link.send(self.c._ack(self.mission_type, MissionResult.ACCEPTED))
        elif self._confirm(count):
            raise _Done
        if self.error is None:  # an error the vehicle sent explains more than this
            self.error = (
                f"{self.c.target.name} ended the upload of {self.count} items without "
                "acknowledging it, and its list does not match",
                None,
                now,
            )

    def _on_ack(self, result: int, now: float) -> None:
        c = self.c
        if result == MissionResult.ACCEPTED:
            # Ours only once the vehicle asked for the last item, or for the one before when
            # our window then sent the last (its request may be the lost message): anything
            # earlier is a stale ACK from an earlier transfer.
            if self.count == 0 or (self.all_sent and self.highest >= self.count - 2):
                raise _Done
            return
        if result == MissionResult.DENIED and self.probe_at is not None and self.highest >= 0:
            self.probe_open = False
            return  # our probe, while it still receives (ArduPilot)
        if result in _MAYBE_STALE:
            # INVALID_SEQUENCE is recoverable (mavlink.io): an item of ours arrived twice or
            # early. ERROR may be final, or a late duplicate of ours hitting a finished upload
            # (ArduPilot: our repeat of the last item after a lost ACK), or a repeated COUNT
            # (PX4). Decided by whether the vehicle asks again.
            if self.error is None:  # the first: later ones may answer our repeats
                self.error = (
                    f"{c.target.name} rejected the upload of {self.count} items",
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
            return
        capacity = None
        if result == MissionResult.NO_SPACE:
            capacity = c._capacity(self.stats) or c._wait_capacity(self.stats)
        raise TransferError(
            f"{c.target.name} rejected the upload of {self.count} items", result, capacity
        )

    def _confirm(self, count: int | None = None) -> bool:
        return self.c._confirm(self.items, self.mission_type, self.stats, count)
