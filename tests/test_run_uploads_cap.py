"""The first upload of a field-scale plan: more mission items than MISSION_COUNT can count.

MISSION_COUNT's ``count`` is a uint16, so a plan of more than 65 535 items cannot be offered
whole (packing the message fails). ``Uploads.first`` offers at most 65 535; the vehicle's
refusal (ArduPilot's ACK NO_SPACE + "Only N items are supported") then cuts the plan into
segments of N. Here the vehicle is the in-process MissionServer, fed through the same
QueueLink the loop uses, every message packed and parsed as on the wire (no sockets).

Each attempt cuts the whole plan and checks the seams, but builds and certifies only the
segment it offers: the first upload does not wait for the other segments, which are made
ready one at a time later (a refused one is never uploaded: test_run_cutting.py).
"""

from __future__ import annotations

import math
import queue
from collections.abc import Iterator

from test_run_segments import _DOCUMENT as _SEGMENTS_DOCUMENT

from link.mavlink import mavutil
from link.mavlink.connection import Target
from link.mavlink.items import Autopilot
from link.mavlink.mission_server import MissionServer, ServerConfig
from mission.run.cutting import SegmentGate
from mission.run.lockstep import LockstepPeer
from mission.run.queuelink import QueueLink
from mission.run.segments import mission_size
from mission.run.uploads import MAX_MISSION_COUNT, Uploads
from planner.plandoc import as_plan

mavlink = mavutil.mavlink

_DOCUMENT = {**_SEGMENTS_DOCUMENT, "origin": {"lat": 45.0, "lon": 15.0, "alt": 0.0}}


def _big_plan(n: int) -> dict:
    """``n`` waypoints on a zig-zag of 2 m legs (turning 60° every 50 legs)."""
    wps, x, y, yaw = [], 0.0, 0.0, 0.0
    for i in range(n):
        if i % 50 == 49:
            yaw += math.radians(60.0)
        x += 2.0 * math.cos(yaw)
        y += 2.0 * math.sin(yaw)
        wps.append(
            {"seq": i, "x": x, "y": y, "lat": 45.0 + y * 1e-5, "lon": 15.0 + x * 1e-5}
            | {"speed_mps": 0.8, "curved": False}
        )
    return {**_DOCUMENT, "waypoints": wps}


class _Ids:
    """The ids and signing state the worker's client reads of the loop's link."""

    source = (255, 190)
    signed = False
    rejected = 0


class _Vehicle:
    """A MissionServer behind a QueueLink: what the worker sends is packed (as the loop's
    MavLink.send would: a count over 16 bits fails here), parsed and answered."""

    def __init__(self, qlink: QueueLink, capacity: int) -> None:
        self.server = MissionServer(ServerConfig(flavour="ardupilot", capacity=capacity))
        self.qlink = qlink
        self.t = 0.0
        self.counts: list[int] = []  # every MISSION_COUNT offered
        self.pumps = 0
        self._mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self._vehicle_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._parser = mavlink.MAVLink(None)

    def _answer(self, msgs: list) -> None:
        for msg in msgs:
            if msg.get_type() != "MISSION_CURRENT":
                (got,) = self._parser.parse_buffer(msg.pack(self._vehicle_mav))
                self.qlink.feed(got)

    def _sent(self, timeout_s: float) -> Iterator:
        """What the worker sent: waiting up to ``timeout_s`` for the first, as the loop's
        pump waits on its socket (a pump that spun instead would starve the worker)."""
        try:
            yield self.qlink.outbox.get(timeout=timeout_s)
        except queue.Empty:
            return
        while not self.qlink.outbox.empty():
            yield self.qlink.outbox.get_nowait()

    def pump(self, timeout_s: float) -> None:
        self.pumps += 1
        self.t += 0.01
        self.qlink.settle(0.5)
        for msg in self._sent(timeout_s):
            if msg.get_type() == "MISSION_COUNT":
                self.counts.append(msg.count)
            (got,) = self._parser.parse_buffer(msg.pack(self._mav))
            self._answer(self.server.handle(got, self.t))
        self._answer(self.server.tick(self.t))


def test_a_plan_over_65535_items_is_offered_at_most_that_and_then_cut_to_the_capacity():
    doc = _big_plan(70_000)
    plan = as_plan(doc)
    # (mission_size is len(plan_mission_items(...)) without building them: test_run_segments)
    whole = mission_size(plan, 0, len(plan.waypoints), ardupilot=True)
    assert whole > MAX_MISSION_COUNT  # the case: the whole mission cannot be counted
    qlink = QueueLink(_Ids())  # type: ignore[arg-type]  # no I/O: the pump is it
    vehicle = _Vehicle(qlink, capacity=700)
    target = Target(1, 1, Autopilot.ARDUPILOTMEGA, mavlink.MAV_TYPE_GROUND_ROVER)
    events: list[str] = []
    certified: list[int] = []
    uploads = Uploads(
        qlink,
        target,
        LockstepPeer(enabled=False),
        lambda: vehicle.t,
        vehicle.pump,
        lambda level, text, *a, **k: events.append(text),
        retries=3,
        timeout_s=2.0,
        verify=False,
    )
    pumps_at_certify: list[int] = []
    built: list[tuple[int, int]] = []  # (segment index, MISSION_COUNTs offered before it)

    class Recording:
        """The run's own gate, noting what it was asked when."""

        def __init__(self, ardupilot: bool) -> None:
            self.gate = SegmentGate(plan, ardupilot=ardupilot, force=False)

        def seams(self, cuts, event):
            certified.append(len(cuts))
            pumps_at_certify.append(vehicle.pumps)
            self.gate.seams(cuts, event)

        def segment(self, seg, event):
            built.append((seg.index, len(vehicle.counts)))
            return self.gate.segment(seg, event)

    segments = uploads.first(plan, None, Recording)
    assert vehicle.counts[0] == MAX_MISSION_COUNT  # never more than a uint16 holds
    assert max(vehicle.counts) <= MAX_MISSION_COUNT
    assert vehicle.counts[-1] == len(segments[0].items) <= 700
    assert certified == [2, len(segments)]  # 65 535 items, then the vehicle's 700: told once
    # each cut is made and certified in the worker while the loop's thread pumps on
    assert pumps_at_certify[1] > pumps_at_certify[0] > 0
    # each attempt built and certified the one segment it offered, before offering it
    assert built == [(0, 0), (0, 1)] and segments.ready == 1
    assert len(segments) > 100
    # the rest, made ready one by one (as the worker does while driving), fit and pass
    for k in range(1, len(segments)):
        assert len(segments.prepare(k, events.append).items) <= 700
    assert [k for k, _ in built[2:]] == list(range(1, len(segments)))

    def key(items):
        return [(i.seq, int(i.command), i.x, i.y) for i in items[1:]]  # home: the vehicle's

    assert key(vehicle.server.items()) == key(segments[0].items)  # segment 1 is on board
    assert any("holds 700 items" in e and f"needs {whole}" in e for e in events)
