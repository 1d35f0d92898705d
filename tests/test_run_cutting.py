"""Segments made ready one at a time (mission/run/cutting.py) and the first upload's time bound.

A run builds and certifies each segment only when it is next (the first before the first
upload, the others in the transfer worker while driving). What these tests hold it to: a
segment further along that fails its check is never uploaded, and the run stops when its
turn comes (a forced run logs the findings and uploads it); the loop's bound on the first
upload counts from the worker's offer, on the vehicle clock, not from the computing before.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import pytest
from test_run_uploads_cap import _big_plan, _Ids, _Vehicle

from link.mavlink import mavutil
from link.mavlink.connection import Target
from link.mavlink.items import Autopilot, Cmd
from mission.errors import MissionError
from mission.run import cutting
from mission.run.cutting import SegmentGate, Segments
from mission.run.handover import SegmentHandover
from mission.run.lockstep import LockstepPeer
from mission.run.queuelink import QueueLink
from mission.run.segments import Cut, cut_plan
from mission.run.transfer import Transfer
from mission.run.uploads import Uploads
from planner.plandoc import as_plan

mavlink = mavutil.mavlink
TARGET = Target(1, 1, Autopilot.ARDUPILOTMEGA, mavlink.MAV_TYPE_GROUND_ROVER)
BAD = 2  # the segment (index) whose build goes wrong


def _uploads(vehicle: _Vehicle, events: list, *, timeout_s: float = 2.0) -> Uploads:
    return Uploads(
        vehicle.qlink,
        TARGET,
        LockstepPeer(enabled=False),
        lambda: vehicle.t,
        vehicle.pump,
        lambda level, text, *a, **k: events.append((level, text)),
        retries=3,
        timeout_s=timeout_s,
        verify=False,
    )


def _moved(seg):
    """``seg`` with one NAV item 1e-6 deg (11 cm) north of its waypoint: a builder's bug."""
    items = list(seg.items)
    j = next(i for i, it in enumerate(items) if it.command == Cmd.NAV_WAYPOINT and i > 3)
    items[j] = replace(items[j], x=items[j].x + 10)
    return replace(seg, items=tuple(items))


@pytest.fixture
def broken_builder(monkeypatch):
    """Segment ``BAD``'s items come out wrong (the gate must catch it, not the builder)."""
    build = cutting.build_segment

    def wrong(plan, cut, **kw):
        seg = build(plan, cut, **kw)
        return _moved(seg) if cut.index == BAD else seg

    monkeypatch.setattr(cutting, "build_segment", wrong)


def _drive_to(h, uploads, vehicle, wp: int, *, until=lambda: False, steps: int = 3000) -> None:
    """The loop's side, as it runs while driving: the rover heads for ``wp``; pump and take
    the segment steps (Uploads.step) until no worker runs (bounded)."""
    h.target_wp = wp
    for _ in range(steps):
        vehicle.pump(0.002)
        uploads.step(h, lambda: 1.0)  # (moving: the worker does not restart the mission)
        if uploads.transfer is None and until():
            return
    raise AssertionError(f"no end after {steps} steps")


def _run(force: bool):
    plan = as_plan(_big_plan(600))
    vehicle = _Vehicle(QueueLink(_Ids()), capacity=100)  # type: ignore[arg-type]
    events: list[tuple[str, str]] = []
    uploads = _uploads(vehicle, events)
    gates: list[SegmentGate] = []

    def gate(ardupilot: bool) -> SegmentGate:
        gates.append(SegmentGate(plan, ardupilot=ardupilot, force=force))
        return gates[-1]

    segments = uploads.first(plan, None, gate)
    assert len(segments) > BAD + 1 and segments.ready == 1
    h = SegmentHandover(lambda msg: None, TARGET, lambda: vehicle.t, lambda *a, **k: None)
    h.begin(segments)
    return plan, vehicle, events, uploads, segments, h


def _on_board(vehicle):
    return [(i.seq, int(i.command), i.x, i.y) for i in vehicle.server.items()[1:]]


def _key(seg):
    return [(i.seq, int(i.command), i.x, i.y) for i in seg.items[1:]]


def test_a_later_segment_that_fails_its_check_is_never_uploaded_and_stops_the_run_at_its_turn(
    broken_builder,
):
    _, vehicle, events, uploads, segments, h = _run(force=False)
    first = segments[0]
    # while the rover drives segment 1, the worker makes segment 2 ready (built, certified)
    _drive_to(h, uploads, vehicle, first.first, until=lambda: segments.ready == 2)
    # at the handover segment 2 is uploaded and taken up
    _drive_to(h, uploads, vehicle, first.handover, until=lambda: h.seg.index == 1)
    second = segments[1]
    assert _on_board(vehicle) == _key(second)
    # then the worker prepares segment 3, whose items are wrong: refused, logged at once
    _drive_to(h, uploads, vehicle, second.first, until=lambda: segments.failure(BAD))
    refused = [t for lv, t in events if lv == "error"]
    assert (
        len(refused) == 1 and "segment 3 of" in refused[0] and "will not be uploaded" in refused[0]
    )
    assert "not the validated mission" in refused[0] and "not at those waypoints" in refused[0]
    # the rover drives on in segment 2 (nothing is due yet, the run goes on) ...
    _drive_to(h, uploads, vehicle, second.handover - 1, until=lambda: True)
    counts = list(vehicle.counts)
    # ... and when segment 3 is due, the run stops: it is never uploaded, not even tried
    with pytest.raises(MissionError, match=r"segment 3/\d+ is not uploaded: segment 3 of"):
        _drive_to(h, uploads, vehicle, second.handover, until=lambda: False, steps=5)
    assert vehicle.counts == counts and _on_board(vehicle) == _key(second)
    with pytest.raises(MissionError):  # asked again, the same verdict
        segments.prepare(BAD, lambda *a: None)


def test_a_forced_run_logs_the_findings_of_a_later_segment_and_uploads_it(broken_builder):
    _, vehicle, events, uploads, segments, h = _run(force=True)
    _drive_to(h, uploads, vehicle, segments[0].handover, until=lambda: h.seg.index == 1)
    _drive_to(h, uploads, vehicle, segments[1].handover, until=lambda: h.seg.index == 2)
    assert _on_board(vehicle) == _key(segments[BAD])  # the moved item is on board ...
    warned = [t for lv, t in events if lv == "warning"]
    assert any("(--force)" in t and "segment 3 (" in t for t in warned)  # ... and logged


def test_segments_are_made_ready_once_and_a_refused_one_stays_refused():
    made: list[int] = []

    def make(cut, _event):
        made.append(cut.index)
        if cut.index == 1:
            raise MissionError("refused")
        return cut

    segs = Segments([Cut(i, i, i + 2, i + 1, i + 1) for i in range(3)], make)
    assert segs.get(0) is None and segs.ready == 0
    with pytest.raises(LookupError, match="segment 1 of 3 is not ready"):
        segs[0]
    assert segs.prepare(0, print) is segs.prepare(0, print) is segs[0] is segs[-3]
    for _ in range(2):
        with pytest.raises(MissionError, match="refused"):
            segs.prepare(1, print)
    assert made == [0, 1] and segs.failure(1) is not None and segs.get(1) is None


def test_the_gate_refuses_a_segment_that_is_not_the_cut_it_checked():
    plan = as_plan(_big_plan(600))
    cuts = cut_plan(plan, 100, ardupilot=True)
    gate = SegmentGate(plan, ardupilot=True, force=False)
    gate.seams(cuts, print)
    segs = Segments.of_plan(plan, cuts, gate, ardupilot=True)
    seg = segs.prepare(1, print)
    with pytest.raises(MissionError, match="not the segment of the cut"):
        gate.segment(replace(seg, stop=seg.stop - 1, items=seg.items[:-1]), print)
    # a cut whose seams leave waypoints out is refused before anything is built
    gap = [cuts[0], replace(cuts[1], first=cuts[1].first + 1), *cuts[2:]]
    with pytest.raises(MissionError, match="mission segments are not the validated mission"):
        gate.seams(gap, print)


class _Clock:
    """A vehicle clock that runs while the loop pumps (10 ms of vehicle time per pump)."""

    def __init__(self) -> None:
        self.t = 0.0

    def pump(self, timeout_s: float) -> None:
        time.sleep(timeout_s)
        self.t += 0.01


def test_the_first_uploads_bound_counts_from_the_offer_on_the_vehicle_clock():
    clock = _Clock()
    uploads = Uploads(
        QueueLink(_Ids()),  # type: ignore[arg-type]
        TARGET,
        LockstepPeer(enabled=False),
        lambda: clock.t,
        clock.pump,
        lambda *a, **k: None,
        retries=3,
        timeout_s=0.1,
        verify=False,
    )
    bound = uploads.transfer_bound_s(3)  # 1 s of vehicle time for a 3-item mission
    offered_at: list[float] = []

    def job(tr: Transfer, release: threading.Event) -> str:
        end = clock.t + 3 * bound  # computing (cutting, certifying) for 3 bounds
        while clock.t < end:
            time.sleep(0.001)
        offered_at.append(clock.t)
        tr.offer(3)
        release.wait(30.0)
        return "uploaded"

    # computing longer than the transfer's bound does not count against it
    done = threading.Event()
    done.set()
    assert uploads.wait(Transfer("upload", lambda tr: job(tr, done))) == "uploaded"
    # a transfer that never ends is given up on the vehicle clock, the bound after its offer
    hung = threading.Event()
    offered_at.clear()
    try:
        with pytest.raises(MissionError, match=r"no end 1 s \(vehicle time\) after offering 3"):
            uploads.wait(Transfer("upload", lambda tr: job(tr, hung)))
        assert clock.t >= offered_at[0] + bound
    finally:
        hung.set()
