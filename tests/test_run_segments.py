"""Segments: every waypoint driven, each segment fits, seams sit on straight runs."""

from __future__ import annotations

import math

import pytest

from link.mavlink.items import Cmd
from mission.mission_items import plan_mission_items
from mission.run.segments import cut_plan, mission_size, plan_segments

# What a plan document needs besides its origin and waypoints (planner.plandoc).
_DOCUMENT = {
    "format": "weed-mission-plan",
    "version": 1,
    "robot": {},
    "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "field": {"enu": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]},
    "weeds": [],
    "path": {"poses": []},
}


def _plan(n_straight: int = 30, n_arc: int = 30, blocks: int = 4) -> dict:
    """A plan of straight legs (8 m) then an arc (0.5 m), alternating speeds."""
    wps, x, y, yaw = [], 0.0, 0.0, 0.0
    for block in range(blocks):
        for _ in range(n_straight):
            x += 8 * math.cos(yaw)
            y += 8 * math.sin(yaw)
            wps.append({"x": x, "y": y, "speed_mps": 0.8, "curved": False})
        for _ in range(n_arc):
            yaw += 0.5 / 2.0 * (1 if block % 2 else -1)
            x += 0.5 * math.cos(yaw)
            y += 0.5 * math.sin(yaw)
            wps.append({"x": x, "y": y, "speed_mps": 0.4, "curved": True})
    for i, w in enumerate(wps):
        w.update(seq=i, lat=45.0 + w["y"] * 1e-5, lon=15.0 + w["x"] * 1e-5)
    return {**_DOCUMENT, "origin": {"lat": 45.0, "lon": 15.0, "alt": 0.0}, "waypoints": wps}


@pytest.mark.parametrize("ardupilot", [True, False])
def test_a_plan_that_fits_is_one_segment_equal_to_the_whole_mission(ardupilot):
    plan = _plan()
    whole = plan_mission_items(plan, ardupilot=ardupilot)
    (seg,) = plan_segments(plan, len(whole), ardupilot=ardupilot)
    assert list(seg.items) == whole and seg.last
    assert mission_size(plan, 0, len(plan["waypoints"]), ardupilot=ardupilot) == len(whole)


@pytest.mark.parametrize("capacity", [25, 60, 100])
@pytest.mark.parametrize("ardupilot", [True, False])
def test_segments_fit_overlap_and_cover_every_waypoint(capacity, ardupilot):
    plan = _plan()
    n = len(plan["waypoints"])
    segs = plan_segments(plan, capacity, ardupilot=ardupilot)
    assert len(segs) > 1 and segs[0].first == 0 and segs[-1].stop == n and segs[-1].last
    for a, b in zip(segs, segs[1:], strict=False):
        assert len(a.items) <= capacity
        assert a.first < a.handover <= a.seam < a.stop  # the seam leaves a tail
        assert b.first == a.seam
    for s in segs:
        nav = [it for it in s.items[int(ardupilot) :] if it.command == Cmd.NAV_WAYPOINT]
        assert len(nav) == s.stop - s.first
        for w in (s.first, s.stop - 1):  # the seq map points at the right coordinates
            item = s.items[s.seq_of(w)]
            assert item.x == round(plan["waypoints"][w]["lat"] * 1e7)
        assert s.waypoint_of(s.seq_of(s.first)) == s.first
        assert s.items[int(ardupilot)].command == Cmd.DO_CHANGE_SPEED  # speed set first


def test_seams_end_straight_runs_when_there_are_any():
    plan = _plan(n_straight=5, n_arc=5, blocks=12)  # a straight run in every stretch
    segs = plan_segments(plan, 40, ardupilot=True)
    assert len(segs) > 2
    for s in segs[:-1]:
        w = plan["waypoints"]
        assert not w[s.seam]["curved"], s
        assert s.handover < s.seam  # the rover is on the straight when the upload starts


def test_too_small_a_capacity_is_refused():
    with pytest.raises(ValueError, match="capacity"):
        plan_segments(_plan(), 3, ardupilot=True)


def _spur_plan(spurs: int = 6) -> dict:
    """Straight 8 m legs east with reverse spurs north: S -> B (4 m, forward, with a waypoint
    half-way), B -> M -> S backwards, S -> S2 (0.1 m) forwards, on east."""
    wps, x = [], 0.0

    def add(px: float, py: float, reverse: bool = False, speed: float = 0.8) -> None:
        wps.append({"x": px, "y": py, "speed_mps": speed, "curved": False, "reverse": reverse})

    add(0.0, 0.0)
    for _ in range(spurs):
        for _ in range(3):
            x += 8.0
            add(x, 0.0)
        wps[-1]["speed_mps"] = 0.4  # S: the spur is driven at the reverse speed
        add(x, 2.0, speed=0.4)
        add(x, 4.0, reverse=True, speed=0.4)  # B: the leg from B on is reversed
        add(x, 2.0, reverse=True, speed=0.4)
        add(x, 0.0, speed=0.4)  # S again (on the leg S2 is 0.1 m on, forwards)
        x += 0.1
        add(x, 0.0)
    for i, w in enumerate(wps):
        w.update(seq=i, lat=45.0 + w["y"] * 1e-5, lon=15.0 + w["x"] * 1e-5)
    return {**_DOCUMENT, "origin": {"lat": 45.0, "lon": 15.0, "alt": 0.0}, "waypoints": wps}


def _directions(items) -> list[bool]:
    """Per leg k -> k+1 of the segment: the direction in force once NAV k+1 is the target."""
    nav = [i for i, it in enumerate(items) if it.command == Cmd.NAV_WAYPOINT][1:]  # no home
    state, out = False, []
    for j, i in enumerate(nav):
        end = nav[j + 1] if j + 1 < len(nav) else len(items)
        for it in items[i + 1 : end]:
            if it.command == Cmd.DO_SET_REVERSE:
                state = it.param1 >= 0.5
        if j:
            out.append(state)
    return out


@pytest.mark.parametrize("capacity", [14, 17, 20, 26, 40])
def test_segments_of_a_plan_with_spurs_keep_every_spur_whole(capacity):
    plan = _spur_plan()
    wps = plan["waypoints"]
    rev = [bool(w["reverse"]) for w in wps]
    segs = plan_segments(plan, capacity, ardupilot=True)
    assert len(segs) > 1 and segs[-1].stop == len(wps)
    for s in segs:
        assert len(s.items) == mission_size(plan, s.first, s.stop, ardupilot=True) <= capacity
        # each leg is driven in the plan's direction: the DO_SET_REVERSE 1 and its 0 are in
        assert _directions(s.items) == rev[s.first : s.stop - 1]
        assert not rev[s.stop - 2]  # never ends reversing: the 0 is never cut off
        if s.first > 0:  # a later segment states the direction before it starts
            do = [it for it in s.items[: s.seq_of(s.first)] if it.command == Cmd.DO_SET_REVERSE]
            assert [it.param1 for it in do] == [0.0]
        if not s.last:
            # the rover drives forwards along the whole handover run into the seam
            assert not any(rev[s.handover - 1 : s.seam])


@pytest.mark.parametrize("capacity", [14, 17, 26, 40])
@pytest.mark.parametrize("spurs", [True, False])
def test_each_segment_is_the_longest_that_fits(capacity, spurs):
    """cut_plan counts every stop's items in one pass (_longest_stop): each segment is as
    long as the capacity allows, up to the rule that it never ends on a reverse leg."""
    plan = _spur_plan() if spurs else _plan(n_straight=5, n_arc=5, blocks=12)
    wps = plan["waypoints"]
    rev = [bool(w.get("reverse", False)) for w in wps]
    cuts = cut_plan(plan, capacity, ardupilot=True)
    assert [(c.first, c.stop, c.handover, c.seam) for c in cuts] == [
        (s.first, s.stop, s.handover, s.seam) for s in plan_segments(plan, capacity, ardupilot=True)
    ]
    for c in cuts[:-1]:
        assert mission_size(plan, c.first, c.stop, ardupilot=True) <= capacity
        longer = c.stop
        while longer < len(wps) and rev[longer - 1]:  # (it stopped before a reverse leg)
            longer += 1
        assert mission_size(plan, c.first, longer + 1, ardupilot=True) > capacity
