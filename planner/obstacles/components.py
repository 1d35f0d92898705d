"""Weeds cut off from the start: the free space split into parts by the obstacles.

The free space F is the field minus the obstacles grown by the safe margin (the validator's
drivable region). Obstacles can split it into separate parts: a wall across the field, a ring
of obstacles round the start. Every admissible path is a continuous curve in F from the
start, so it stays in the start's part; a weed whose r_i-disk reaches F only in other parts
cannot be covered by any path, whatever the planner. Such weeds are listed unreachable
("disconnected") before planning, so no planner wastes its search on them, drives through the
wall to them, or fails validation over them. :mod:`planner.validate` re-checks the claim on
its own: the weed's disk misses the part of F that holds the start.

Parts touching in a single point count as separate (a zero-width neck is not drivable). The
obstacles are grown a hair more than the margin (:func:`planner.geometry.grown_for_parts`:
a fine buffer that contains the exact offset), so a corner gap just under 2 x margin, which
the exact-distance clearance test finds closed, splits F here too. A
part merely too narrow to turn in stays connected: a straight pass through it needs no turn,
and the pocket weeds there are the clearance step's and the reverse spurs' (``no_turn_room``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planner.geometry import COVER_EPS_M, grown_for_parts
from planner.params import PlanParams
from planner.types import Pose, Problem, Unreachable

DISCONNECTED = "disconnected"
_TIE_M = 1e-9  # parts this much farther from the start than the nearest one still hold it


def free_parts(free: BaseGeometry) -> list[BaseGeometry]:
    """The separate polygons of the free space (empty pieces dropped)."""
    return [g for g in shapely.get_parts(free) if not g.is_empty and g.area > 0.0]


def start_part(parts: list[BaseGeometry], start: Pose) -> BaseGeometry:
    """The part(s) of the free space holding the start: the nearest to it (distance 0 when
    the start is in F, as ``mission plan`` requires; every part at that distance on a tie)."""
    d = shapely.distance(np.asarray(parts, dtype=object), shapely.Point(start.x, start.y))
    near = np.flatnonzero(d <= float(d.min()) + _TIE_M)
    return shapely.union_all([parts[k] for k in near]) if len(near) > 1 else parts[int(near[0])]


def mark_disconnected(problem: Problem, params: PlanParams) -> Problem:
    """The problem with every weed whose coverage disk reaches the free space only in parts
    the start cannot reach listed unreachable, reason "disconnected".

    Weeds already listed keep their entry; weeds whose disk misses F altogether are left to
    :func:`~planner.obstacles.cspace.mark_unreachable` (``inside_obstacle`` /
    ``outside_field``). A no-op without obstacles (the field is one polygon).
    """
    raw = problem.obstacles
    if raw is None or raw.is_empty:
        return problem
    cand = np.flatnonzero(problem.reachable_mask)
    if len(cand) == 0:
        return problem
    margin = params.obstacles.safe_margin_m
    free = problem.field.difference(grown_for_parts(raw, margin))
    parts = free_parts(free)
    if len(parts) < 2:
        return problem
    home = start_part(parts, problem.start)
    weeds = problem.weeds
    pts = shapely.points(weeds.xy[cand])
    r = weeds.radius[cand]
    d_home = shapely.distance(home, pts)
    lost = d_home > r + COVER_EPS_M
    if not lost.any():
        return problem
    d_free = shapely.distance(free, pts[lost])
    added = []
    for i, dh, dfr in zip(cand[lost].tolist(), d_home[lost].tolist(), d_free.tolist(), strict=True):
        ri = float(weeds.radius[i])
        if dfr > ri + COVER_EPS_M:
            continue  # not in any part of F: another reason's weed
        detail = (
            f"coverage disk (r = {ri:.3f} m) lies in a part of the free space the start cannot "
            f"reach ({dh:.2f} m from the start's part; the obstacles grown by the {margin:g} m "
            f"safe margin split the field into {len(parts)} parts)"
        )
        added.append(Unreachable(i, weeds.ids[i], DISCONNECTED, detail))
    if not added:
        return problem
    merged = tuple(sorted(problem.unreachable + tuple(added), key=lambda u: u.weed_index))
    return dataclasses.replace(problem, unreachable=merged)
