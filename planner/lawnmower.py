"""Lawnmower (boustrophedon) baseline, as compared in the thesis's chapter 9.

Rows run parallel to the field's longer side, one swath apart; rows and row ends without weeds
are skipped; consecutive rows are joined by Dubins turns. The swath is the tool's *effective*
width 2 r_min (r_i = tool half-width - tracking margin - 2 sigma_i), not the nominal 0.6 m:
with 0.6 m rows a weed half-way between two rows would be 0.3 m from both, outside its
r_i = 0.25 m, and the baseline would not be complete.

Row order skips rows so that each U-turn spans at least 2R (a tighter U-turn is not drivable
as a semicircle and would need a loop): from the current row the sweep takes the nearest
unvisited row at least 2R away in the sweep direction, and reverses when none is left.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from shapely import affinity
from shapely.geometry import LineString, MultiLineString
from shapely.geometry.base import BaseGeometry

from geodesy.angles import wrap_pi_atan2
from planner.obstacles.cspace import grown_obstacles
from planner.params import PlanParams
from planner.path import path_through
from planner.preprocess import make_targets
from planner.types import PlanResult, Problem, Route


def row_angle(problem: Problem) -> float:
    """Direction of the rows: along the longer side of the field's minimum rotated rectangle."""
    rect = problem.field.minimum_rotated_rectangle
    xs, ys = np.asarray(rect.exterior.coords).T
    edges = np.column_stack([np.diff(xs), np.diff(ys)])
    longest = edges[np.argmax(np.hypot(edges[:, 0], edges[:, 1]))]
    return math.atan2(longest[1], longest[0]) % math.pi


def _row_pieces(
    drivable: BaseGeometry, y: float, xmin: float, xmax: float
) -> list[tuple[float, float]]:
    """x-intervals of the horizontal line at y that lie inside the drivable area."""
    cut = drivable.intersection(LineString([(xmin - 1.0, y), (xmax + 1.0, y)]))
    if cut.is_empty:
        return []
    lines = cut.geoms if isinstance(cut, MultiLineString) else [cut]
    out = []
    for g in lines:
        if isinstance(g, LineString) and g.length > 0:
            x0, x1 = sorted((g.coords[0][0], g.coords[-1][0]))
            out.append((x0, x1))
    return sorted(out)


@dataclass(frozen=True)
class Rows:
    """Row segments in the row frame (rows horizontal): (S, 3) of row y, x_start < x_end."""

    segments: np.ndarray
    angle: float  # row direction in ENU, radians CCW from east
    pitch: float  # distance between adjacent rows, metres


def plan_rows(problem: Problem, params: PlanParams) -> Rows:
    """The rows that carry weeds, trimmed to their weeds, in the field minus grown obstacles."""
    mask = problem.reachable_mask & (problem.weeds.radius > 0)
    xy = problem.weeds.xy[mask]
    r = problem.weeds.radius[mask]
    if len(xy) == 0:
        return Rows(np.zeros((0, 3)), 0.0, 0.0)
    theta = row_angle(problem)
    c, s = math.cos(-theta), math.sin(-theta)
    local = xy @ np.array([[c, s], [-s, c]])  # rotate by -theta: rows become horizontal
    pitch = 2.0 * float(r.min())
    y0 = float(local[:, 1].min())
    row_index = np.floor((local[:, 1] - y0) / pitch + 0.5).astype(int)
    row_y = y0 + row_index * pitch

    field_local = affinity.rotate(problem.field, -theta, origin=(0, 0), use_radians=True)
    drivable = field_local
    grown = grown_obstacles(problem, params)
    if grown is not None:
        drivable = field_local.difference(
            affinity.rotate(grown, -theta, origin=(0, 0), use_radians=True)
        )
    xmin, _, xmax, _ = field_local.bounds

    segments = []
    for k in np.unique(row_index):
        in_row = row_index == k
        y = float(row_y[in_row][0])
        wx = np.sort(local[in_row, 0])
        for a, b in _row_pieces(drivable, y, xmin, xmax):
            inside = wx[(wx >= a) & (wx <= b)]
            if len(inside):
                # skip the row ends without weeds; a one-weed row is a short straight stub
                segments.append(
                    (y, float(inside[0]), float(min(b, max(inside[-1], inside[0] + 0.1))))
                )
    return Rows(np.array(segments, dtype=float).reshape(-1, 3), theta, pitch)


def order_rows(segments: np.ndarray, start_y: float, min_gap: float) -> list[tuple[int, bool]]:
    """Boustrophedon order with row skipping: (segment index, drive left-to-right?)."""
    remaining = list(range(len(segments)))
    order: list[tuple[int, bool]] = []
    if not remaining:
        return order
    ys = segments[:, 0]
    current_y = start_y
    sweep = 1.0 if start_y <= np.median(ys) else -1.0
    left_to_right = True
    first = True
    while remaining:
        cand = np.array(remaining)
        dy = (ys[cand] - current_y) * sweep
        gap = 0.0 if first else min_gap
        ahead = cand[dy >= gap - 1e-9]
        if len(ahead) == 0:
            sweep = -sweep
            dy = (ys[cand] - current_y) * sweep
            ahead = cand[dy >= gap - 1e-9]
            if len(ahead) == 0:  # everything left is closer than 2R: take the nearest anyway
                ahead = cand
        nxt = int(ahead[np.argmin(np.abs(ys[ahead] - current_y))])
        order.append((nxt, left_to_right))
        remaining.remove(nxt)
        current_y = ys[nxt]
        left_to_right = not left_to_right
        first = False
    return order


def plan(problem: Problem, params: PlanParams) -> PlanResult:
    t0 = time.perf_counter()
    radius = params.robot.turning_radius_m
    targets = make_targets(problem.weeds, problem.reachable_mask)
    rows = plan_rows(problem, params)
    segments, theta = rows.segments, rows.angle
    c, s = math.cos(theta), math.sin(theta)
    start = problem.start.as_array()
    start_local_y = -s * start[0] + c * start[1]
    order = order_rows(segments, start_local_y, 2.0 * radius)

    poses = [start]
    for idx, ltr in order:
        y, xa, xb = segments[idx]
        ends = [(xa, y), (xb, y)] if ltr else [(xb, y), (xa, y)]
        heading = theta if ltr else theta + math.pi
        for lx, ly in ends:
            poses.append(
                np.array(
                    [
                        c * lx - s * ly,
                        s * lx + c * ly,
                        wrap_pi_atan2(heading),
                    ]
                )
            )
    route = np.array(poses)
    path = path_through(route, radius)
    return PlanResult(
        planner="lawnmower",
        targets=targets,
        route=Route(route),
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace={"rows": len(order), "row_angle_deg": math.degrees(theta), "row_pitch_m": rows.pitch},
    )
