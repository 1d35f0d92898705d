"""What every mission-protocol transfer with one autopilot shares (mavlink.io services/mission).

:class:`Session` holds the link, the target, the limits and the round-trip estimate; it
receives the target's messages (STATUSTEXT collected on the way), runs one request/answer
exchange with resends (:meth:`Session.exchange`: download, clear, set-current) and builds the
errors. The upload's own state machine is :mod:`link.mavlink.upload`; the client that offers
the transfers is :class:`link.mavlink.mission_client.MissionClient`.

Timeouts adapt to the link: the retransmission timeout is the RFC 6298 estimate
``SRTT + 4 RTTVAR``, but at least ``2 SRTT``, over request->answer round trips (Karn's rule: a
retransmitted exchange gives no sample), clamped to [min_rto, max_rto] and doubled on each
consecutive timeout; only a clean sample undoes the backoff. After ``retries`` consecutive
timeouts, or ``timeout_s`` without progress, the transfer fails. Every wait goes through
:meth:`MavLink.recv`, which keeps our 1 Hz HEARTBEAT going.

All of these times are read from one ``clock``: wall time by default (``mission upload``,
where the vehicle's clock runs at wall rate), the vehicle's clock when one is given
(``mission run``, where a simulator in lockstep slows down with a busy machine: a transfer's
timeouts then slow down with it, and measure round trips in the time the vehicle answers
in). Because a stopped vehicle clock would stop every timeout, a clock that does not move for
``stall_s`` of wall time fails the transfer.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from link.mavlink import mavutil
from link.mavlink.connection import MavLink, Target
from link.mavlink.errors import LinkError, TransferError
from link.mavlink.items import MissionResult

mavlink = mavutil.mavlink

_CAPACITY = re.compile(r"Only (\d+) items are supported")
MAYBE_STALE = frozenset({MissionResult.ERROR, MissionResult.INVALID_SEQUENCE})
_STALE_STRIKES = 3  # maybe-stale refusals an exchange ignores (then asks again) before failing
_POLL_S = 0.01  # on a vehicle clock, the longest wall wait before the clock is read again


class _StallWatch:
    """Fails a wait whose vehicle clock has not moved for ``stall_s`` of wall time: the
    vehicle (or the simulator that drives its clock) stopped, and no timeout would ever
    fire. A slow clock is not a stalled one: any movement restarts the watch."""

    def __init__(self, clock: Callable[[], float], stall_s: float) -> None:
        self._clock, self._stall_s = clock, stall_s
        self._seen = clock()
        self._wall = time.monotonic()

    def check(self, who: str) -> None:
        t = self._clock()
        now = time.monotonic()
        if t != self._seen:
            self._seen, self._wall = t, now
        elif now - self._wall > self._stall_s:
            raise TransferError(
                f"the clock of {who} stopped: no vehicle time passed in {self._stall_s:g} s "
                "(the vehicle or its simulator is no longer running)"
            )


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


def mission_type_of(msg) -> int:
    """The message's mission_type (0, the mission, when MAVLink 1 or absent)."""
    return int(getattr(msg, "mission_type", 0) or 0)


class Session:
    """Transfers with one autopilot over a :class:`MavLink`: receiving, exchanges, errors."""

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
        clock: Callable[[], float] | None = None,
        stall_s: float = 30.0,
    ) -> None:
        self.link = link
        self.target = target
        self.retries = retries
        self.timeout_s = timeout_s
        self.rtt = rtt or RttEstimator()
        self.progress = progress
        self._statustext = statustext
        self.on_wall = clock is None
        self.clock: Callable[[], float] = time.monotonic if clock is None else clock
        self.stall_s = stall_s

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

    def recv(self, until: float, stats: TransferStats):
        """Next message from the target before ``until`` (on :attr:`clock`), or None; its
        STATUSTEXTs go to ``stats`` (and the ``statustext`` callback) on the way."""
        watch = None if self.on_wall else _StallWatch(self.clock, self.stall_s)
        while True:
            remaining = until - self.clock()
            if watch is None:
                if remaining <= 0:
                    return None
                msg = self.link.recv(remaining)
                if msg is None:
                    # A thread that woke late must not call a timeout while the answer waits.
                    msg = self.link.recv(0.0)
                    if msg is None:
                        return None
            else:
                # The link waits in wall time: in short steps, reading the vehicle clock
                # again; once it is past ``until``, what is already queued is still taken.
                watch.check(self.target.name)
                msg = self.link.recv(min(max(remaining, 0.0), _POLL_S))
                if msg is None:
                    if remaining <= 0:
                        return None
                    continue
            if self._for_transfer(msg, stats):
                return msg

    def _for_transfer(self, msg, stats: TransferStats) -> bool:
        """Is ``msg`` the target's and for the transfer? Its STATUSTEXT is collected instead."""
        if not self._from_target(msg):
            return False
        if msg.get_type() == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            stats.statustext.append(text)
            if self._statustext:
                self._statustext(text)
            return False
        return True

    # ------------------------------------------------------------------ sending

    def ack(self, mission_type: int, result: int) -> None:
        """Send MISSION_ACK(``result``): ends a transfer the vehicle is sending us."""
        self.link.send(
            mavlink.MAVLink_mission_ack_message(
                self.target.system, self.target.component, result, mission_type
            )
        )

    def ack_quietly(self, mission_type: int, result: int, times: int = 1) -> None:
        """:meth:`ack` ``times`` over (the link may drop one), a failing link ignored: the
        transfer is over either way, and its own outcome is what the caller reports."""
        for _ in range(times):
            try:
                self.ack(mission_type, result)
            except LinkError:
                pass

    def cancel(self, mission_type: int) -> None:
        """Tell the vehicle the transfer is cancelled (OPERATION_CANCELLED, twice)."""
        self.ack_quietly(mission_type, MissionResult.OPERATION_CANCELLED, times=2)

    # ------------------------------------------------------------------ one exchange

    def exchange(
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
        start = self.clock()
        sent_t = start
        first = True
        strikes = 0
        send()
        while True:
            msg = self.recv(min(sent_t + self.rtt.rto, start + self.timeout_s), stats)
            now = self.clock()
            if msg is None:
                if now >= start + self.timeout_s:
                    raise self.silence_error(what, tries, start)
                if now < sent_t + self.rtt.rto:
                    continue
                tries += 1
                if tries > self.retries:
                    raise self.silence_error(what, tries - 1, start)
                self.rtt.backoff()
                stats.retransmissions += 1
                first = False
                sent_t = now
                send()
                continue
            code = self._refusal(msg, mission_type)
            if code is not None:
                if code in MAYBE_STALE and strikes < _STALE_STRIKES:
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

    @staticmethod
    def _refusal(msg, mission_type: int | None) -> int | None:
        """The result of a refusing MISSION_ACK for ``mission_type`` (None: any), else None."""
        if msg.get_type() != "MISSION_ACK" or int(msg.type) == MissionResult.ACCEPTED:
            return None
        if mission_type not in (None, mission_type_of(msg)):
            return None
        return int(msg.type)

    # ------------------------------------------------------------------ failures

    def silence_error(self, what: str, tries: int, since: float) -> TransferError:
        """The error for a vehicle that stopped answering while ``what``."""
        hint = ""
        if self.link.signed and self.link.rejected:
            hint = f"; {self.link.rejected} messages were dropped for a bad or missing signature"
        return TransferError(
            f"no answer from {self.target.name} (system {self.target.system}) while {what} "
            f"after {tries} retries / {self.clock() - since:.1f} s{hint}"
        )

    def error_grace(self) -> float:
        """How long an error ACK waits for a further request: three of ArduPilot's 1 s
        re-requests (so one or two lost on the link do not turn a recoverable ACK final)."""
        return max(3.5, 3.0 * self.rtt.rto)

    @staticmethod
    def capacity(stats: TransferStats) -> int | None:
        """The item limit a "Only N items are supported" STATUSTEXT gave, if one came."""
        for text in reversed(stats.statustext):
            m = _CAPACITY.search(text)
            if m:
                return int(m.group(1))
        return None

    def wait_capacity(self, stats: TransferStats) -> int | None:
        """ArduPilot sends "Only N items are supported" just after ACK(NO_SPACE): wait for it."""
        until = self.clock() + min(max(2.0 * self.rtt.rto, 0.5), 2.0)
        # recv() collects a STATUSTEXT into ``stats`` and reads on (it is no transfer
        # message), so read in short steps and look again after each: the text counts
        # whenever it arrives before ``until``.
        while (capacity := self.capacity(stats)) is None and (now := self.clock()) < until:
            self.recv(min(until, now + 0.05), stats)
        return capacity

    # ------------------------------------------------------------------ progress

    def bar(self, total: int, desc: str):
        """A tqdm progress bar on stderr for a long transfer, or None."""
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
