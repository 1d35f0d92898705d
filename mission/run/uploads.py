"""Mission transfers while the loop runs: the first upload, and each later segment.

Each runs in a worker thread (:class:`~mission.run.transfer.Transfer`) with its own
:class:`~link.mavlink.mission_client.MissionClient` on the loop's
:class:`~mission.run.queuelink.QueueLink`; the loop's thread keeps pumping (``pump``) while
it waits, so telemetry and triggering never stop. The worker that uploads the next segment
talks to the loop only through the :class:`~mission.run.handover.Handoff`. The worker also
makes each segment ready (built and certified, mission.run.cutting) before it is due.

Time bounds: the transfer itself is bounded by the client, on the vehicle clock (no progress
for ``timeout_s``, ``retries`` consecutive timeouts, a clock that stopped). The loop's wait
for the first upload adds a backstop from the worker's offer on, also on the vehicle clock;
the worker's computing before it (our own CPU work, which a busy machine slows) is not
timed against the vehicle: it has only a generous wall-clock safety net.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from link.deadline import Deadline
from link.mavlink import mavutil
from link.mavlink.command import CommandClient
from link.mavlink.errors import TransferError
from link.mavlink.items import MissionItem, MissionResult, MissionType
from link.mavlink.mission_client import MissionClient, RttEstimator
from mission.errors import MissionError
from mission.run.cutting import Gate, Segments
from mission.run.handover import EventSink, Handoff, SegmentHandover
from mission.run.lockstep import LockstepPeer
from mission.run.queuelink import SETTLE_WALL_S, QueueLink
from mission.run.segments import Segment, cut_plan, mission_size
from mission.run.transfer import Transfer
from planner.plandoc import PlanDocument

mavlink = mavutil.mavlink

Job = Callable[[MissionClient, Transfer], Any]
# ardupilot -> the gate every segment passes before it is uploaded (mission.run.cutting)
MakeGate = Callable[[bool], Gate]


MAX_MISSION_COUNT = 65535  # MAVLink MISSION_COUNT.count is a uint16
COMPUTE_WALL_S = 3600.0  # the worker's own computing before an offer: a safety net only


class Uploads:
    def __init__(
        self,
        qlink: QueueLink,
        target: Any,
        lockstep: LockstepPeer,
        clock: Callable[[], float],
        pump: Callable[[float], None],
        event: EventSink,
        *,
        retries: int,
        timeout_s: float,
        verify: bool,
    ) -> None:
        self.qlink, self.target, self._ls, self._clock = qlink, target, lockstep, clock
        self._pump, self._event = pump, event
        self._retries, self._timeout_s, self._verify = retries, timeout_s, verify
        self.transfer: Transfer | None = None  # the worker, while one runs (or until reaped)

    # -- the worker ----------------------------------------------------------------------

    def _client(self) -> MissionClient:
        # Every timeout of the transfer is on the vehicle clock, which a simulator in lockstep
        # slows down with a busy machine: a slow machine then causes no retransmission and no
        # no-progress failure. In lockstep a round trip is a fixed few vehicle steps, so a
        # silence is a lost message, not a congested link: an RTO of 0.2 s to 1 s of vehicle
        # time (ArduPilot's own re-request period) keeps the steps' jitter from causing
        # repeats, and a backoff capped there lets a run of losses (10 % each way: one round
        # trip in five) cost seconds, not the whole no-progress timeout.
        rtt = RttEstimator(min_s=0.2, max_s=1.0) if self._ls.active else None
        return MissionClient(
            self.qlink,  # type: ignore[arg-type]  # a VehicleLink, as MissionClient uses it
            self.target,
            retries=self._retries,
            timeout_s=self._timeout_s,
            rtt=rtt,
            progress=False,
            clock=self._clock,
        )

    def start(self, name: str, fn: Job) -> Transfer:
        self.qlink.drain_inbox()
        client = self._client()
        self.qlink.started()
        self.transfer = Transfer(name, lambda tr: fn(client, tr))
        return self.transfer

    def done(self, tr: Transfer) -> bool:
        """Has the worker ended? In lockstep first let it react to what it was fed, so the
        answer is the same in the same vehicle step on any machine."""
        if self._ls.active and tr.uses_link:
            self.qlink.settle(SETTLE_WALL_S, done=lambda: tr.done)
        return tr.done

    def transfer_bound_s(self, items: int) -> float:
        """Vehicle seconds a transfer of ``items`` (upload and read-back) may take: each of
        its steps (an item, the count, the ACK) makes progress within ``timeout_s`` or the
        client fails it. The loop's backstop behind the client's own bounds."""
        return (2 * items + 4) * self._timeout_s

    def wait(self, tr: Transfer) -> Any:
        """The worker's end (its result, or what it raised), the loop pumping meanwhile.
        Timed from its offer on, on the vehicle clock (:meth:`transfer_bound_s`, with the
        Deadline's generous wall net); before the offer the worker computes, which only a
        wall safety net bounds."""
        safety = time.monotonic() + COMPUTE_WALL_S
        if self._ls.active:
            # the worker's computing (one segment's, a second or two at 10^5 waypoints) within
            # the vehicle step it started in, so the offer falls in the same step on any
            # machine; beyond SETTLE_WALL_S the loop pumps on (the simulator's lockstep
            # would run free after 10 s without a report)
            tr.wait_computed(SETTLE_WALL_S)
        deadline: Deadline | None = None
        bound = 0.0
        while not self.done(tr):
            if deadline is None and tr.offered:
                bound = self.transfer_bound_s(tr.offered_items)
                deadline = Deadline(self._clock, bound)
            if deadline.expired() if deadline is not None else time.monotonic() >= safety:
                break
            self._pump(0.002)
        if not tr.done:
            if deadline is None:
                raise MissionError(
                    f"{tr.name}: still preparing the mission after {COMPUTE_WALL_S:g} s"
                )
            raise MissionError(
                f"{tr.name}: no end {bound:g} s (vehicle time) "
                f"after offering {tr.offered_items} items"
            )
        if tr.error is not None:
            raise tr.error
        return tr.result

    def reap(self) -> Transfer | None:
        """The worker that has ended, if one has (it is then no longer :attr:`transfer`)."""
        tr = self.transfer
        if tr is not None and self.done(tr):
            self.transfer = None
            return tr
        return None

    def verify(self, client: MissionClient, items: list[MissionItem]) -> None:
        if self._verify:
            diffs = client.verify(items, MissionType.MISSION)
            if diffs:
                raise MissionError("verification failed: " + "; ".join(diffs[:3]))

    # -- the jobs ------------------------------------------------------------------------

    def first(self, plan: PlanDocument, capacity: int | None, make_gate: MakeGate) -> Segments:
        """Upload the whole plan, or its first segment when the vehicle holds fewer items;
        the segments the plan is driven in (the first ready, the others made ready later:
        :meth:`prepare`).

        The vehicle's capacity is what it says after refusing (ArduPilot's "Only N items are
        supported"); if that message is lost, the segment size is halved until one fits.

        Each attempt's cut, the check of its seams and the first segment's build and check
        run in the worker, before it offers the mission, while this thread keeps pumping: a
        loop that did not pump meanwhile would leave the simulator's lockstep (it runs free
        after 10 s without a report) and come back to a clock far on, past every transfer
        timeout. At field scale (10^5 waypoints) that is a second or two of CPU, not the
        minutes the whole plan's segments would take.
        """
        ardupilot = self.target.is_ardupilot
        n_wp = len(plan.waypoints)
        if n_wp == 0:
            raise MissionError("the plan has no waypoints")
        whole = mission_size(plan, 0, n_wp, ardupilot=ardupilot)
        capacity = capacity if capacity is not None else whole
        # MISSION_COUNT's count is 16 bits: a field-scale plan (10^5 waypoints) cannot even be
        # offered whole (packing it raised struct.error), so the first offer is at most that.
        capacity = min(capacity, MAX_MISSION_COUNT)
        gates: list[Gate] = []  # made once, in the worker (it reads the whole plan)

        def job(c: MissionClient, tr: Transfer, cap: int, found: list[Segments]) -> None:
            with self.qlink.parked():  # computing, not waiting on the link
                if not gates:
                    gates.append(make_gate(ardupilot))
                try:
                    cuts = cut_plan(plan, cap, ardupilot=ardupilot)
                except ValueError as exc:
                    raise MissionError(str(exc)) from None
                gates[0].seams(cuts, tr.say)
                segments = Segments.of_plan(plan, cuts, gates[0], ardupilot=ardupilot)
                items = list(segments.prepare(0, tr.say).items)
            found.append(segments)
            tr.offer(len(items))
            c.upload(items, MissionType.MISSION)
            self.verify(c, items)

        for _ in range(12):
            found: list[Segments] = []
            tr = self.start("upload", lambda c, t, k=capacity, f=found: job(c, t, k, f))
            try:
                self.wait(tr)
                return found[0]
            except TransferError as exc:
                if exc.result != MissionResult.NO_SPACE:
                    raise
                self._let_answers_pass()
                offered = len(found[0][0].items)
                told = exc.capacity is not None and exc.capacity < offered
                capacity = exc.capacity if told else offered // 2
                self._event(
                    "info",
                    f"the vehicle holds {'' if told else 'fewer than '}"
                    f"{capacity if told else offered} items, the plan needs "
                    f"{whole}: driving it in segments",
                )
            finally:
                self.log_events(tr)
        raise MissionError("the vehicle refuses every mission size offered")

    def step(self, handover: SegmentHandover, speed: Callable[[], float]) -> None:
        """The loop's turn at the segments, once per pump while driving: reap a worker that
        ended (logging its events; MissionError if it failed), start the next segment's
        upload when it is due (a refused one raises MissionError then: handover.next_due),
        or else, with no worker busy, make the next segment ready."""
        tr = self.reap()
        if tr is not None:
            self.log_events(tr)
            if tr.error is not None:
                handover.upload_failed()
                raise MissionError(f"{tr.name} failed: {tr.error}")
        busy = self.transfer is not None
        nxt = handover.next_due(transfer_busy=busy)
        if nxt is not None:
            self.segment(nxt, handover.handoff, speed)
        elif not busy and (k := handover.to_prepare()) is not None:
            assert handover.segments is not None
            self.prepare(handover.segments, k)

    def log_events(self, tr: Transfer) -> None:
        """What the ended worker had to log (the certificate's findings in a forced run)."""
        for a, k in tr.events:
            self._event(*a, **k)
        tr.events.clear()

    def prepare(self, segments: Segments, k: int) -> Transfer:
        """Make segment ``k`` ready (built and certified) in a worker, ahead of its upload.
        The worker only computes (it is fed no messages); a segment refused is kept as
        refused (:meth:`Segments.failure`) for the loop to act on when it is due."""

        def job(tr: Transfer) -> None:
            try:
                segments.prepare(k, tr.say)
            except MissionError as exc:
                tr.say("error", f"segment {k + 1} of {len(segments)} will not be uploaded: {exc}")

        tr = self.transfer = Transfer(f"prepare segment {k + 1}", job, uses_link=False)
        if self._ls.active:
            # one segment's work (milliseconds): done in the vehicle step it started in, so a
            # lockstep run hands over in the same step on any machine (bounded: a safety net)
            tr.thread.join(SETTLE_WALL_S)
        return tr

    def _let_answers_pass(self, vehicle_s: float = 1.0) -> None:
        """Between two attempts: read (and drop) what the vehicle still answers to the last
        one (its refusal of a repeated MISSION_COUNT, say) for ``vehicle_s``, so that the next
        attempt cannot take it for its own answer."""
        deadline = Deadline(self._clock, vehicle_s, 10.0)
        while not deadline.expired():
            self._pump(0.002)

    def segment(self, nxt: Segment, handoff: Handoff, speed: Callable[[], float]) -> Transfer:
        """Start the worker's upload of the next segment (its side of the Handoff);
        ``speed()`` is the rover's, as the filter has it."""

        def job(client: MissionClient, tr: Transfer) -> None:
            tr.offer(len(nxt.items))
            client.upload(list(nxt.items), MissionType.MISSION)
            handoff.commit()  # the loop switches now if it has not seen the ACK
            deadline = Deadline(self._clock, 10.0, 60.0)
            with self.qlink.parked():
                while not (switched := handoff.wait_switched(0.05)) and not deadline.expired():
                    pass
            if not switched:
                raise MissionError("the loop did not take up the uploaded segment")
            # The rover restarted at the seam; if it was already past it, the loop puts it
            # back on its leg (SegmentHandover.retarget). If it ran out of mission before the
            # upload (maybe its last REACHED was lost), it is started again from here.
            ran_out = handoff.take_ran_out()
            if ran_out or abs(speed()) < 0.05:
                self._worker_commands().command(
                    mavlink.MAV_CMD_MISSION_START,
                    what="restart the mission",
                    tries=5,
                    timeout_s=1.0,
                )
            self.verify(client, list(nxt.items))

        return self.start(f"upload segment {nxt.index + 1}", job)

    def _worker_commands(self) -> CommandClient:
        """A command client for a transfer worker: through the queue link, in its thread."""
        qlink = self.qlink

        def wait() -> None:
            msg = qlink.recv(0.05)
            if msg is not None:
                client.observe(msg)

        client = CommandClient(qlink.send, self.target, self._clock, wait)
        return client
