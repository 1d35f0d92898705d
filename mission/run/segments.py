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
from mission.mission_items import mission_item_count, mission_layout, plan_mission_items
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
    plan: PlanDocument | Mapping[str, Any],
    first: int,
    stop: int,
    *,
    ardupilot: bool,
    reverse_legs: bool | None = None,
) -> int:
    """Items of the mission for waypoints first..stop-1 (home, speed changes, direction
    changes, waypoints): exactly ``len(segment_items(...)[0])``, counted by the code that
    lays out plan_mission_items (mission.mission_items.mission_item_count).
    ``reverse_legs``: whether the plan has any (:func:`has_reverse_legs`), if known."""
    plan = as_plan(plan)
    wps = plan.waypoints[first:stop]
    return mission_item_count(wps, ardupilot=ardupilot) + int(
        _explicit_forward(plan, first, ardupilot, reverse_legs)
    )


def has_reverse_legs(plan: PlanDocument) -> bool:
    """Any leg of the plan driven backwards (a pass over the whole plan: callers that
    build many segments ask once)."""
    return any(w.reverse for w in plan.waypoints[:-1])


def _explicit_forward(
    plan: PlanDocument, first: int, ardupilot: bool, reverse_legs: bool | None
) -> bool:
    """A later segment of a plan with reverse legs opens with DO_SET_REVERSE 0: the vehicle's
    direction is then the mission's own, whatever the previous segment left it in."""
    if not ardupilot or first == 0:
        return False
    return has_reverse_legs(plan) if reverse_legs is None else reverse_legs


def segment_items(
    plan: PlanDocument | Mapping[str, Any],
    first: int,
    stop: int,
    *,
    ardupilot: bool,
    reverse_legs: bool | None = None,
) -> tuple[list[MissionItem], list[int]]:
    """The mission for waypoints first..stop-1 and the seq of each waypoint in it.

    ``plan_mission_items`` of those waypoints; a later segment (``first`` > 0) of a plan with
    reverse legs also gets a DO_SET_REVERSE 0 before its first waypoint (ArduPilot runs the
    DO items ahead of the first NAV item at the mission's start), so it never inherits a
    direction from the segment before it. ``reverse_legs``: :func:`has_reverse_legs`, if
    known (else found here, a pass over the whole plan)."""
    plan = as_plan(plan)
    sub = replace(plan, waypoints=plan.waypoints[first:stop])
    items = plan_mission_items(sub, ardupilot=ardupilot)
    if _explicit_forward(plan, first, ardupilot, reverse_legs):
        # after home and the first speed, before the first waypoint: run at the mission's start
        forward = MissionItem(seq=0, command=Cmd.DO_SET_REVERSE, frame=Frame.MISSION, param1=0.0)
        items = [*items[:2], forward, *items[2:]]
        items = [it.with_seq(i) for i, it in enumerate(items)]
    start = 1 if ardupilot else 0
    seqs = [it.seq for it in items[start:] if it.command == Cmd.NAV_WAYPOINT]
    return items, seqs


def _straight_run_starts(plan: PlanDocument) -> np.ndarray:
    """For each waypoint j, the first waypoint of the straight run ending at j (<= j).

    A curved waypoint starts its own run; a straight one continues the run of the one before
    when that is straight too and the two legs turn by at most ``_STRAIGHT_TOL_RAD``, else
    its run starts at the waypoint before it. Vectorised: the field-scale plans have 10^5
    waypoints."""
    xy = plan.waypoint_xy()
    n = len(xy)
    curved = np.array([bool(w.curved) for w in plan.waypoints], dtype=bool)
    idx = np.arange(n)
    base = np.where(curved | (idx == 0), idx, idx - 1)  # a run's start, unless it continues
    joins = np.zeros(n, dtype=bool)
    if n >= 3:
        d = np.diff(xy, axis=0)  # d[k]: the leg from waypoint k to k + 1
        d1, d2 = d[:-1], d[1:]  # the legs into j - 1 and into j, for j = 2 .. n - 1
        long_enough = (np.hypot(d1[:, 0], d1[:, 1]) > 1e-6) & (np.hypot(d2[:, 0], d2[:, 1]) > 1e-6)
        cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
        dot = np.einsum("ij,ij->i", d1, d2)
        turn = np.abs(np.arctan2(cross, dot))
        joins[2:] = ~curved[2:] & ~curved[1:-1] & long_enough & (turn <= _STRAIGHT_TOL_RAD)
    # a joined waypoint takes the start of the last waypoint before it that is not joined
    head = np.maximum.accumulate(np.where(joins, 0, idx))
    return base[head]


def _longest_stop(
    wps: Sequence[Waypoint], first: int, capacity: int, *, ardupilot: bool, forward: bool
) -> int:
    """The largest ``stop`` > ``first`` whose mission (waypoints first..stop-1) holds at most
    ``capacity`` items (``first + 1`` if none does): :func:`mission_size` for every stop at
    once. Every waypoint is an item, so the stop lies within ``capacity`` waypoints; the
    layout of that window decides the DO items of each shorter mission too (the layout of a
    waypoint depends on the ones before it only), so one pass over it counts them all."""
    window = wps[first : min(len(wps), first + max(capacity, 1))]
    layout = mission_layout(window, ardupilot=ardupilot)
    lag = 1 if ardupilot else 0
    # a DO item keyed k sits after NAV k, for the leg from window waypoint k - lag: the
    # mission of the first ``m`` waypoints has it when k - lag <= m - 2
    legs = np.sort(np.array([*layout.changes, *layout.flips], dtype=np.int64) - lag)
    m = np.arange(1, len(window) + 1)
    sizes = int(ardupilot) + 1 + m + np.searchsorted(legs, m - 2, side="right") + int(forward)
    fits = np.flatnonzero(sizes <= capacity)
    return first + int(fits[-1]) + 1 if len(fits) else first + 1


@dataclass(frozen=True)
class Cut:
    """Where one segment lies in the plan (what the cut decides): its items are built from
    it only when the segment is needed (:func:`build_segment`)."""

    index: int
    first: int
    stop: int
    handover: int
    seam: int

    @property
    def last(self) -> bool:
        return self.seam >= self.stop


def cut_plan(
    plan: PlanDocument | Mapping[str, Any],
    capacity: int,
    *,
    ardupilot: bool,
    tail: int | None = None,
) -> list[Cut]:
    """Cut the plan's waypoints into overlapping segments of at most ``capacity`` items,
    without building their items (:func:`plan_segments` does both).

    ``tail``: waypoints a segment keeps after its seam (default: half the segment). The tail
    is the time the next upload has: on a slow link (a lossy radio, or a simulator running
    many times faster than wall time) an upload of hundreds of items takes a while.
    ValueError when the capacity cannot hold a useful segment. Each segment costs a pass over
    its own waypoints, not over the plan: 10^5 waypoints cut into 700-item segments in well
    under a second.
    """
    plan = as_plan(plan)
    wps = plan.waypoints
    n = len(wps)
    if n == 0:
        raise ValueError("the plan has no waypoints")
    min_items = mission_size(plan, 0, min(n, 4), ardupilot=ardupilot)
    if capacity < min_items:
        raise ValueError(
            f"a mission capacity of {capacity} items cannot hold a segment "
            f"(at least {min_items} needed)"
        )
    xy = plan.waypoint_xy()
    run_start = _straight_run_starts(plan)
    rev = plan.waypoint_reverse()
    has_reverse = bool(rev[:-1].any())
    # prefix count of reverse legs: any reverse leg among waypoints a..b-1 in O(1)
    rev_cum = np.concatenate([[0], np.cumsum(rev)])
    cuts: list[Cut] = []
    first = 0
    while True:
        forward = ardupilot and first > 0 and has_reverse  # _explicit_forward
        stop = _longest_stop(wps, first, capacity, ardupilot=ardupilot, forward=forward)
        if stop >= n:
            cuts.append(Cut(len(cuts), first, n, n, n))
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
        lengths = np.hypot(*(xy[cands] - xy[run_start[cands]]).T)
        # The rover reaches the seam forwards on its straight run (the new mission starts
        # forwards): no reverse leg from the run's start to the seam.
        forward_run = rev_cum[cands] - rev_cum[run_start[cands]] == 0
        lengths = np.where(forward_run, lengths, -1.0)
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
        cuts.append(Cut(len(cuts), first, stop, handover, seam))
        first = seam
    return cuts


def build_segment(
    plan: PlanDocument | Mapping[str, Any],
    cut: Cut,
    *,
    ardupilot: bool,
    reverse_legs: bool | None = None,
) -> Segment:
    """The segment ``cut`` describes, with its mission items (:func:`segment_items`)."""
    items, seqs = segment_items(
        plan, cut.first, cut.stop, ardupilot=ardupilot, reverse_legs=reverse_legs
    )
    return Segment(
        cut.index, cut.first, cut.stop, cut.handover, cut.seam, tuple(items), tuple(seqs)
    )


def plan_segments(
    plan: PlanDocument | Mapping[str, Any],
    capacity: int,
    *,
    ardupilot: bool,
    tail: int | None = None,
) -> list[Segment]:
    """Cut the plan into segments of at most ``capacity`` items (:func:`cut_plan`) and build
    every one (the run builds each only when it needs it: mission.run.cutting)."""
    plan = as_plan(plan)
    cuts = cut_plan(plan, capacity, ardupilot=ardupilot, tail=tail)
    rev = has_reverse_legs(plan)
    return [build_segment(plan, c, ardupilot=ardupilot, reverse_legs=rev) for c in cuts]
