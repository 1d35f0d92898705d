"""Segments: every waypoint driven, each segment fits, seams sit on straight runs."""

from __future__ import annotations

import math

import pytest

from link.mavlink.items import Cmd
from mission.mission_items import plan_mission_items
from mission.run.segments import mission_size, plan_segments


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
    return {"origin": {"lat": 45.0, "lon": 15.0, "alt": 0.0}, "waypoints": wps}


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
