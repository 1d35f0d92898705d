"""Driving a plan larger than the vehicle's mission memory, one segment at a time.

A segment is a run of consecutive plan waypoints small enough to upload as a whole mission
(with ArduPilot's home item and the DO_CHANGE_SPEED items :func:`plan_mission_items` adds).
Consecutive segments overlap: segment k+1 starts at a *seam* waypoint inside segment k, and
segment k goes on past the seam (its tail) so the rover still has a mission if the next
upload is late. The loop uploads segment k+1 once the rover heads for a waypoint at or after
segment k's ``handover``; the new mission's first waypoint is the seam.

The seam is the latest waypoint (before the tail) that ends a straight run at least half as
long as the segment's longest:
while the rover is on that run, every waypoint between it and the seam lies on the same
line, so the new mission sends it along the line it is already on, wherever on the run the
upload completes. ``handover`` is the first waypoint of that run.

Reverse spurs (waypoints with ``reverse``) are never split so that the direction is left
wrong: a segment does not end on a reverse leg, the handover run into a seam is driven
forwards, and later segments open with DO_SET_REVERSE 0 (see :func:`segment_items`).

Pure functions over the plan document; nothing here talks to a vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from link.mavlink.items import Cmd, Frame, MissionItem
from mission.mission_items import mission_item_count, plan_mission_items
from planner.plandoc import PlanDocument, Waypoint, as_plan

_STRAIGHT_TOL_RAD = math.radians(1.0)  # legs this close in direction count as one line


@dataclass(frozen=True)
class Segment:
    index: int
    first: int  # first plan waypoint (the seam with the previous segment)
    stop: int  # one past the last plan waypoint
    handover: int  # upload the next segment once the rover heads for this waypoint or later
    seam: int  # first waypoint of the next segment (== stop for the last segment)
    items: tuple[MissionItem, ...]
    waypoint_seqs: tuple[int, ...]  # mission seq of plan waypoints first .. stop-1

    @property
    def last(self) -> bool:
        return self.seam >= self.stop

    def seq_of(self, waypoint: int) -> int:
        """Mission seq of a plan waypoint of this segment."""
        if not self.first <= waypoint < self.stop:
            raise IndexError(
                f"waypoint {waypoint} is not in segment {self.index} "
                f"({self.first}..{self.stop - 1})"
            )
        return self.waypoint_seqs[waypoint - self.first]

    def waypoint_of(self, seq: int) -> int | None:
        """Plan waypoint of mission item ``seq`` (the next waypoint for a DO item), or None."""
        seqs = self.waypoint_seqs
        i = int(np.searchsorted(seqs, seq))
        return self.first + i if i < len(seqs) else None


def mission_size(
    plan: PlanDocument | Mapping[str, Any], first: int, stop: int, *, ardupilot: bool
) -> int:
    """Items of the mission for waypoints first..stop-1 (home, speed changes, direction
    changes, waypoints): exactly ``len(segment_items(...)[0])``, counted by the code that
    lays out plan_mission_items (mission.mission_items.mission_item_count)."""
    plan = as_plan(plan)
    wps = plan.waypoints[first:stop]
    return mission_item_count(wps, ardupilot=ardupilot) + int(
        _explicit_forward(plan, first, ardupilot)
    )


def _has_reverse(plan: PlanDocument) -> bool:
    return any(w.reverse for w in plan.waypoints[:-1])


def _explicit_forward(plan: PlanDocument, first: int, ardupilot: bool) -> bool:
    """A later segment of a plan with reverse legs opens with DO_SET_REVERSE 0: the vehicle's
    direction is then the mission's own, whatever the previous segment left it in."""
    return ardupilot and first > 0 and _has_reverse(plan)


def segment_items(
    plan: PlanDocument | Mapping[str, Any], first: int, stop: int, *, ardupilot: bool
) -> tuple[list[MissionItem], list[int]]:
    """The mission for waypoints first..stop-1 and the seq of each waypoint in it.

    ``plan_mission_items`` of those waypoints; a later segment (``first`` > 0) of a plan with
    reverse legs also gets a DO_SET_REVERSE 0 before its first waypoint (ArduPilot runs the
    DO items ahead of the first NAV item at the mission's start), so it never inherits a
    direction from the segment before it."""
    plan = as_plan(plan)
    sub = replace(plan, waypoints=plan.waypoints[first:stop])
    items = plan_mission_items(sub, ardupilot=ardupilot)
    if _explicit_forward(plan, first, ardupilot):
        # after home and the first speed, before the first waypoint: run at the mission's start
        forward = MissionItem(seq=0, command=Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=0.0)
        items = [*items[:2], forward, *items[2:]]
        items = [it.with_seq(i) for i, it in enumerate(items)]
    start = 1 if ardupilot else 0
    seqs = [it.seq for it in items[start:] if it.command == Cmd.NAV_WAYPOINT]
    return items, seqs


def _straight_run_starts(plan: PlanDocument) -> np.ndarray:
    """For each waypoint j, the first waypoint of the straight run ending at j (<= j)."""
    wps = plan.waypoints
    xy = plan.waypoint_xy()
    n = len(xy)
    start = np.arange(n)
    for j in range(1, n):
        straight = not wps[j].curved
        if not straight:
            continue
        start[j] = j - 1
        if j >= 2 and not wps[j - 1].curved:
            d1, d2 = xy[j - 1] - xy[j - 2], xy[j] - xy[j - 1]
            if np.hypot(*d1) > 1e-6 and np.hypot(*d2) > 1e-6:
                turn = abs(math.atan2(d1[0] * d2[1] - d1[1] * d2[0], float(d1 @ d2)))
                if turn <= _STRAIGHT_TOL_RAD:
                    start[j] = start[j - 1]
    return start


def plan_segments(
    plan: PlanDocument | Mapping[str, Any],
    capacity: int,
    *,
    ardupilot: bool,
    tail: int | None = None,
) -> list[Segment]:
    """Cut the plan's waypoints into overlapping segments of at most ``capacity`` items.

    ``tail``: waypoints a segment keeps after its seam (default: half the segment). The tail
    is the time the next upload has: on a slow link (a lossy radio, or a simulator running
    many times faster than wall time) an upload of hundreds of items takes a while.
    ValueError when the capacity cannot hold a useful segment.
    """
    plan = as_plan(plan)
    n = len(plan.waypoints)
    if n == 0:
        raise ValueError("the plan has no waypoints")
    min_items = mission_size(plan, 0, min(n, 4), ardupilot=ardupilot)
    if capacity < min_items:
        raise ValueError(
            f"a mission capacity of {capacity} items cannot hold a segment "
            f"(at least {min_items} needed)"
        )
    run_start = _straight_run_starts(plan)
    rev = plan.waypoint_reverse()
    # prefix count of reverse legs: any reverse leg among waypoints a..b-1 in O(1)
    rev_cum = np.concatenate([[0], np.cumsum(rev)])
    bounds: list[tuple[int, int, int, int]] = []  # first, stop, handover, seam
    first = 0
    while True:
        # the longest stop that fits (sizes grow with stop: binary search)
        lo, hi = first + 1, n
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if mission_size(plan, first, mid, ardupilot=ardupilot) <= capacity:
                lo = mid
            else:
                hi = mid - 1
        stop = lo
        if stop >= n:
            bounds.append((first, n, n, n))
            break
        # A segment never ends on a reverse leg (its DO_SET_REVERSE 0 would be left out): it
        # stops at the spur's entry, its cusp, or after it.
        while stop - 2 > first and rev[stop - 2]:
            stop -= 1
        size = stop - first
        t = tail if tail is not None else max(size // 2, 1)
        t = min(max(t, 1), size - 2) if size > 2 else 0
        hi_s = max(first + 1, stop - 1 - t)
        lo_s = first + 1 + (hi_s - first - 1) // 2  # the later half: segments make progress
        cands = np.arange(lo_s, hi_s + 1)
        lengths = np.array([_run_length(plan.waypoints, int(run_start[c]), int(c)) for c in cands])
        # The rover reaches the seam forwards on its straight run (the new mission starts
        # forwards): no reverse leg from the run's start to the seam.
        forward = rev_cum[cands] - rev_cum[run_start[cands]] == 0
        lengths = np.where(forward, lengths, -1.0)
        if lengths.max() < 0:
            raise ValueError(
                f"no seam off the reverse spurs between waypoints {int(cands[0])} and "
                f"{int(cands[-1])}: the capacity of {capacity} items is too small for this plan"
            )
        # the latest seam on a run at least half as long as the longest: long segments,
        # and a straight to hand over on
        good = np.flatnonzero(lengths >= 0.5 * lengths.max())
        seam = int(cands[good[-1]])
        handover = int(max(min(run_start[seam] + 1, seam), first + 1))
        bounds.append((first, stop, handover, seam))
        first = seam
    segments = []
    for i, (f, s, h, m) in enumerate(bounds):
        items, seqs = segment_items(plan, f, s, ardupilot=ardupilot)
        segments.append(Segment(i, f, s, h, m, tuple(items), tuple(seqs)))
    return segments


def _run_length(wps: Sequence[Waypoint], a: int, b: int) -> float:
    return math.hypot(wps[b].x - wps[a].x, wps[b].y - wps[a].y)
