"""The ground station's half of the MAVLink mission protocol (mavlink.io services/mission).

Upload: MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST_INT or legacy
MISSION_REQUEST (ArduPilot), in whatever order and as often as the vehicle asks, until its
MISSION_ACK. Download: MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT per item,
final MISSION_ACK.

Timeouts adapt to the link: the retransmission timeout is the RFC 6298 estimate
``SRTT + 4 RTTVAR`` over request->answer round trips (Karn's rule: a retransmitted exchange
gives no sample), doubled on each consecutive timeout and clamped to [min_rto, max_rto].
After ``retries`` consecutive timeouts, or ``timeout_s`` without progress, the transfer fails.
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
from link.mavlink.items import MissionItem, MissionResult, MissionType, item_differences, renumber

mavlink = mavutil.mavlink

_CAPACITY = re.compile(r"Only (\d+) items are supported")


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
        """Replace the vehicle's list of ``mission_type`` with ``items`` (seq must be 0..n-1)."""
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
        tries = 0
        try:
            while True:
                last_t = sent_at.get(last_sent, count_at) if last_sent is not None else count_at
                msg = self._recv(last_t + self.rtt.rto, stats)
                now = time.monotonic()
                if msg is None:
                    tries += 1
                    if tries > self.retries or now - progress_t > self.timeout_s:
                        what = (
                            "waiting for the first item request" if last_sent is None
                            else "waiting for the final acknowledgement" if highest == count - 1
                            else f"waiting for the request after item {last_sent}"
                        )
                        raise self._fail_silence(f"uploading ({what})", tries - 1, progress_t)
                    self.rtt.backoff()
                    stats.retransmissions += 1
                    if last_sent is None:
                        count_at, count_resent = now, True
                        self.link.send(count_msg)
                    else:
                        sent_at[last_sent] = now
                        resent.add(last_sent)
                        self.link.send(items[last_sent].to_message(sys_, comp))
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
                    # Round-trip sample: our last answer (sent once) produced this request.
                    if last_sent is None and seq == 0 and not count_resent:
                        self.rtt.sample(now - count_at)
                    elif last_sent is not None and seq == last_sent + 1 and last_sent not in resent:
                        self.rtt.sample(now - sent_at[last_sent])
                    if seq > highest:
                        if bar is not None:
                            bar.update(seq - bar.n)
                        highest, progress_t, tries = seq, now, 0
                        self.rtt.progress()
                    prev = sent_at.get(seq)
                    srtt = self.rtt.srtt or 0.0
                    if prev is not None and now - prev < 0.5 * srtt:
                        stats.duplicates_ignored += 1  # our answer is still on its way
                        continue
                    if prev is not None:
                        resent.add(seq)
                    sent_at[seq] = now
                    last_sent = seq
                    self.link.send(items[seq].to_message(sys_, comp))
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
                    raise TransferError(
                        f"{self.target.name} rejected the upload of {count} items",
                        result,
                        self._capacity(stats) if result == MissionResult.NO_SPACE else None,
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

    def _exchange(self, send: Callable[[], None], accept: Callable[[object], object], what: str,
                  stats: TransferStats):
        """Send, wait for a message ``accept`` maps to non-None; resend on RTO; bounded."""
        tries = 0
        start = time.monotonic()
        sent_t = start
        first = True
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
                raise TransferError(f"{self.target.name} refused {what}", int(msg.type))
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
            if msg.get_type() == "MISSION_COUNT" and int(getattr(msg, "mission_type", 0) or 0) == mission_type:
                return int(msg.count)
            return None

        try:
            count = self._exchange(
                lambda: self.link.send(mavlink.MAVLink_mission_request_list_message(sys_, comp, mission_type)),
                is_count, "answering the mission request list", stats,
            )
            stats.items = count
            items: list[MissionItem] = []
            bar = self._bar(count, "download")
            try:
                for seq in range(count):
                    def is_item(msg, seq=seq):
                        if msg.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and int(msg.seq) == seq \
                                and int(getattr(msg, "mission_type", 0) or 0) == mission_type:
                            return MissionItem.from_message(msg)
                        return None

                    items.append(self._exchange(
                        lambda seq=seq: self.link.send(
                            mavlink.MAVLink_mission_request_int_message(sys_, comp, seq, mission_type)),
                        is_item, f"sending item {seq} of {count}", stats,
                    ))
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
            if msg.get_type() == "MISSION_ACK" and int(getattr(msg, "mission_type", 0) or 0) == mission_type:
                return True
            return None

        self._exchange(
            lambda: self.link.send(mavlink.MAVLink_mission_clear_all_message(sys_, comp, mission_type)),
            is_ack, "clearing the mission", stats,
        )

    def set_current(self, seq: int) -> None:
        """Make ``seq`` the current mission item; waits for MISSION_CURRENT to confirm."""
        stats = TransferStats()
        sys_, comp = self.target.system, self.target.component

        def is_current(msg):
            return True if msg.get_type() == "MISSION_CURRENT" and int(msg.seq) == seq else None

        self._exchange(
            lambda: self.link.send(mavlink.MAVLink_mission_set_current_message(sys_, comp, seq)),
            is_current, f"setting the current item to {seq}", stats,
        )

    def verify(
        self, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION
    ) -> list[str]:
        """Download and compare with ``items``; the differences, one line each ([] when equal).

        ArduPilot replaces seq 0 of a mission with its current home: that item is compared by
        kind (command) only.
        """
        got = self.download(mission_type)
        diffs: list[str] = []
        if len(got) != len(items):
            diffs.append(f"the vehicle holds {len(got)} items, {len(items)} were uploaded")
        home_by_kind = self.target.is_ardupilot and mission_type == MissionType.MISSION
        for sent, back in zip(items, got, strict=False):
            d = item_differences(sent, back, by_kind=home_by_kind and sent.seq == 0)
            if d:
                diffs.append(f"item {sent.seq}: " + ", ".join(d))
        return diffs

    def _bar(self, total: int, desc: str):
        if self.progress is False or total < 20:
            return None
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="item", file=sys.stderr, leave=False,
                    disable=None if self.progress is None else False)
