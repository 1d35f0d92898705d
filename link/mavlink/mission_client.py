"""The ground station's half of the MAVLink mission protocol (mavlink.io services/mission).

Upload: MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST_INT or legacy MISSION_REQUEST
(ArduPilot), in whatever order and as often as the vehicle asks, until its MISSION_ACK. Nothing is
sent that was not asked for (only MISSION_COUNT is repeated, before the first request): the vehicle
repeats its own requests. Download: MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT per
item, final MISSION_ACK.

Timeouts adapt to the link: the retransmission timeout is the RFC 6298 estimate
``SRTT + 4 RTTVAR`` over request->answer round trips (Karn's rule: a retransmitted exchange
gives no sample), doubled on each consecutive timeout and clamped to [min_rto, max_rto].
After ``retries`` consecutive timeouts, or ``timeout_s`` without a request, the transfer fails.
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


class RttEstimator:
    """RFC 6298 retransmission timeout from measured round trips, with exponential backoff."""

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
        self._rto = self.srtt + max(4.0 * self.rttvar, 0.005)
        self._backoff = 1.0
        self.samples += 1

    def backoff(self) -> None:
        self._backoff = min(self._backoff * 2.0, 64.0)

    def progress(self) -> None:
        self._backoff = 1.0

    @property
    def rto(self) -> float:
        return min(max(self._rto * self._backoff, self.min_s), self.max_s)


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

        Only items the vehicle asks for are sent: ArduPilot answers any other item with
        INVALID_SEQUENCE, or ERROR once the upload is over, and both autopilots repeat a
        request that got no answer by themselves. Before the first request MISSION_COUNT is
        repeated. INVALID_SEQUENCE is recoverable (mavlink.io); an ERROR is final only if the
        vehicle then stops asking. When the final ACK does not come, the result is confirmed
        with MISSION_REQUEST_LIST and a download instead of being guessed.
        """
        items = list(items)
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"item {i} has seq {it.seq}; renumber the items first")
            if it.mission_type != mission_type:
                raise ValueError(f"item {i} has mission_type {it.mission_type}, not {mission_type}")
        count = len(items)
        stats = TransferStats(items=count)
        t0 = time.monotonic()
        bar = self._bar(count, "upload")
        sys_, comp = self.target.system, self.target.component
        sent_at: dict[int, float] = {}
        resent: set[int] = set()
        count_msg = mavlink.MAVLink_mission_count_message(sys_, comp, count, mission_type)
        count_at = time.monotonic()
        count_resent = False
        self.link.send(count_msg)
        last_sent: int | None = None  # the item we sent most recently
        highest = -1  # highest seq the vehicle has asked for
        progress_t = time.monotonic()
        last_t = count_at  # when we last sent something the vehicle should answer
        tries = 0
        error: tuple[int, float] | None = None  # an ERROR ack not yet known to be final
        probe_at: float | None = None  # when we last asked MISSION_REQUEST_LIST
        try:
            while True:
                until = last_t + self.rtt.rto
                if error is not None:
                    until = min(until, error[1] + self._error_grace())
                msg = self._recv(until, stats)
                now = time.monotonic()
                if msg is None:
                    if error is not None and now >= error[1] + self._error_grace():
                        if highest == count - 1 and self._confirm(items, mission_type, stats):
                            break
                        raise TransferError(
                            f"{self.target.name} rejected the upload of {count} items", error[0]
                        )
                    tries += 1
                    if tries > self.retries or now - progress_t > self.timeout_s:
                        if error is not None:
                            raise TransferError(
                                f"{self.target.name} rejected the upload of {count} items", error[0]
                            )
                        what = (
                            "waiting for the first item request"
                            if last_sent is None
                            else "waiting for the final acknowledgement"
                            if highest == count - 1
                            else f"waiting for the request after item {last_sent}"
                        )
                        raise self._fail_silence(f"uploading ({what})", tries - 1, progress_t)
                    self.rtt.backoff()
                    last_t = now
                    if last_sent is None:
                        stats.retransmissions += 1
                        count_at, count_resent = now, True
                        self.link.send(count_msg)
                    elif highest == count - 1 and count > 0:
                        # All items sent, no ACK: did the vehicle finish (and the ACK got lost)?
                        stats.retransmissions += 1
                        probe_at = now
                        self.link.send(
                            mavlink.MAVLink_mission_request_list_message(sys_, comp, mission_type)
                        )
                    # else: wait; the vehicle repeats its request (ArduPilot after 1 s)
                    continue
                mtype = msg.get_type()
                if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    if int(getattr(msg, "mission_type", 0) or 0) != mission_type:
                        continue
                    seq = int(msg.seq)
                    stats.requests += 1
                    if mtype == "MISSION_REQUEST":
                        stats.legacy_requests += 1
                    if not 0 <= seq < count:
                        continue  # nonsense request; the vehicle will time out or ack an error
                    error = None  # still asking: an earlier ERROR was not the end
                    # Round-trip sample: our last answer (sent once) produced this request.
                    if last_sent is None and seq == 0 and not count_resent:
                        self.rtt.sample(now - count_at)
                    elif last_sent is not None and seq == last_sent + 1 and last_sent not in resent:
                        self.rtt.sample(now - sent_at[last_sent])
                    if seq > highest:
                        if bar is not None:
                            bar.update(seq - bar.n)
                        highest = seq
                        self.rtt.progress()
                    prev = sent_at.get(seq)
                    srtt = self.rtt.srtt or 0.0
                    if prev is not None and now - prev < 0.5 * srtt:
                        stats.duplicates_ignored += 1  # our answer is still on its way
                        continue
                    if prev is not None:
                        resent.add(seq)
                    progress_t, tries = now, 0  # the vehicle is asking: the transfer lives
                    sent_at[seq] = last_t = now
                    last_sent = seq
                    self.link.send(items[seq].to_message(sys_, comp))
                elif mtype == "MISSION_COUNT" and probe_at is not None:
                    if int(getattr(msg, "mission_type", 0) or 0) != mission_type:
                        continue
                    # The vehicle is no longer receiving: the upload ended one way or the other.
                    if self._confirm(items, mission_type, stats, int(msg.count)):
                        break
                    raise TransferError(
                        f"{self.target.name} ended the upload of {count} items without "
                        f"acknowledging it, and its list does not match",
                        error[0] if error is not None else None,
                    )
                elif mtype == "MISSION_ACK":
                    if int(getattr(msg, "mission_type", 0) or 0) != mission_type:
                        continue
                    result = int(msg.type)
                    if result == MissionResult.ACCEPTED:
                        if count == 0 or highest == count - 1:
                            if bar is not None:
                                bar.update(count - bar.n)
                            break
                        continue  # a stale ACK from an earlier transfer
                    if result == MissionResult.DENIED and probe_at is not None and highest >= 0:
                        continue  # our probe, while it still receives (ArduPilot)
                    if result in _MAYBE_STALE:
                        # INVALID_SEQUENCE is recoverable (mavlink.io): an item of ours arrived
                        # twice or late. ERROR may be final, or a late duplicate of ours hitting
                        # a finished upload (ArduPilot), or a repeated COUNT (PX4). Decided by
                        # whether the vehicle asks again.
                        if error is None:
                            error = (result, now)
                        continue
                    capacity = None
                    if result == MissionResult.NO_SPACE:
                        capacity = self._capacity(stats) or self._wait_capacity(stats)
                    raise TransferError(
                        f"{self.target.name} rejected the upload of {count} items", result, capacity
                    )
        except KeyboardInterrupt:
            self._cancel(mission_type)
            raise
        finally:
            if bar is not None:
                bar.close()
        stats.duration_s = time.monotonic() - t0
        stats.srtt_s = self.rtt.srtt
        return stats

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
    ):
        """Send, wait for a message ``accept`` maps to non-None; resend on RTO; bounded."""
        tries = 0
        start = time.monotonic()
        sent_t = start
        first = True
        struck = False
        send()
        while True:
            msg = self._recv(sent_t + self.rtt.rto, stats)
            now = time.monotonic()
            if msg is None:
                tries += 1
                if tries > self.retries or now - start > self.timeout_s:
                    raise self._fail_silence(what, tries - 1, start)
                self.rtt.backoff()
                stats.retransmissions += 1
                first = False
                sent_t = now
                send()
                continue
            if msg.get_type() == "MISSION_ACK" and int(msg.type) != MissionResult.ACCEPTED:
                code = int(msg.type)
                if code in _MAYBE_STALE and not struck:
                    # Perhaps the answer to a late duplicate from an earlier transfer
                    # (ArduPilot ACKs ERROR to an item after its upload ended): ask once more.
                    struck, first, sent_t = True, False, now
                    send()
                    continue
                raise TransferError(f"{self.target.name} refused {what}", code)
            value = accept(msg)
            if value is not None:
                if first:
                    self.rtt.sample(now - sent_t)
                else:
                    self.rtt.progress()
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
                        )
                    )
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
            self.link.send(self._ack(mission_type, MissionResult.ACCEPTED))
        except KeyboardInterrupt:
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
