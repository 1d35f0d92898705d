"""Straight-line rollouts from one pose over the sampled orientations (thesis §2.4, Alg. 2 l.4-23).

From the current position the planner tries ``n_orientations`` headings spread over
``±orientation_span``; along each it repeatedly moves to the best point in the vision cone
(taking intermediate points on the way) until the cone is empty. The orientation whose line
covers the most points wins.

Speed: a rollout only ever looks at points inside a wedge W (apex at the rollout start, axis
along its first heading, half-angle = cone + intermediate-point angle + drift allowance).
W is a convex cone, every position reached lies in an earlier cone and so in W, and while the
heading stays within the drift allowance of W's axis, every later cone (and every intermediate
point) lies in W too; when the heading drifts further W is rebuilt at the current pose. So the
restriction is exact, and it cuts each cone query to a fraction of the remaining points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from planner.behavioral.cone import choose_next, visible
from planner.behavioral.config import Settings
from planner.behavioral.intermediate import intermediate_points
from planner.behavioral.sight import SightMemo

WEDGE_DRIFT = math.radians(10.0)  # heading drift allowed before the rollout wedge is rebuilt


@dataclass(frozen=True)
class Line:
    """One rollout: pool indices of the points taken, in order, with their headings."""

    indices: np.ndarray  # (m,) indices into the pool the rollout ran on
    yaws: np.ndarray  # (m,) heading at each point

    def __len__(self) -> int:
        return len(self.indices)


def sample_orientations(yaw: float, s: Settings) -> np.ndarray:
    """``n_orientations`` headings ``orientation_step`` apart centred on ``yaw``, leftmost first."""
    half = (s.n_orientations - 1) / 2.0
    return yaw + s.orientation_step * (half - np.arange(s.n_orientations))


def _wedge_half_angle(s: Settings) -> float:
    inter = math.asin(min(s.max_offset / s.end_min, 1.0)) if s.end_min > 0 else math.pi / 2
    return s.cone_half_angle + inter + WEDGE_DRIFT


def _wedge(
    px: np.ndarray,
    py: np.ndarray,
    cand: np.ndarray,
    x: float,
    y: float,
    axis: float,
    tan_half: float,
) -> np.ndarray:
    """Indices among ``cand`` of the pool points inside the wedge at (x, y) along ``axis``."""
    dx, dy = px[cand] - x, py[cand] - y
    c, s = math.cos(axis), math.sin(axis)
    along = dx * c + dy * s
    return cand[np.abs(dy * c - dx * s) <= along * tan_half]


def rollout(
    px: np.ndarray,
    py: np.ndarray,
    x: float,
    y: float,
    yaw: float,
    s: Settings,
    sight: tuple[SightMemo, np.ndarray] | None = None,
    lines_from: dict[tuple[int, ...], Line] | None = None,
    near: Callable[[float, float, float], np.ndarray] | None = None,
) -> Line:
    """Drive cone-to-cone from (x, y, yaw) over the pool (px, py) until nothing is visible.

    With obstacles, visible points must also be in sight (``s.line_of_sight``); ``sight`` =
    (memo, ids) answers that from a :class:`SightMemo`, pool point k being its target ids[k].

    ``lines_from`` shares work between rollouts from the same (x, y) over the same pool: the
    points taken by the first step fix everything after it (where the robot is, its heading,
    what is left; the wedge is exact, so it does not matter), so a rollout whose first step
    took the same points as an earlier one's returns that rollout's line.

    ``near(x, y, yaw)``: the pool points that can be in the cone or be intermediate points
    from that pose, ascending (a superset: :class:`~planner.behavioral.grid.ConeGrid`); each
    step then looks at those of them in the wedge instead of the whole wedge: the same
    points are taken, in the same order (every value is computed per point, ties go by
    index).
    """
    memo, ids = sight if sight is not None else (None, None)
    n = len(px)
    alive = np.ones(n, dtype=bool)
    taken: list[int] = []
    yaws: list[float] = []
    half = _wedge_half_angle(s)
    use_wedge = half < math.radians(89.0)
    tan_half = math.tan(half) if use_wedge else 0.0
    axis = yaw
    if near is None:
        all_idx = np.arange(n)
        sub = _wedge(px, py, all_idx, x, y, axis, tan_half) if use_wedge else all_idx
        sx, sy = px[sub], py[sub]
    apex = (x, y)  # the wedge's apex
    first: tuple[int, ...] | None = None
    for step in range(n):  # every step takes at least one point
        if use_wedge and abs(math.remainder(yaw - axis, math.tau)) > WEDGE_DRIFT:
            axis = yaw
            apex = (x, y)
            if near is None:
                sub = _wedge(px, py, np.flatnonzero(alive), x, y, axis, tan_half)
                sx, sy = px[sub], py[sub]
        if near is not None:  # the wedge's alive points near the pose (see the docstring)
            sub = near(x, y, yaw)
            sub = sub[alive[sub]]
            if use_wedge:
                sub = _wedge(px, py, sub, apex[0], apex[1], axis, tan_half)
            sx, sy = px[sub], py[sub]
        dx, dy = sx - x, sy - y
        d2 = dx * dx + dy * dy
        a = alive[sub]
        vis_idx = np.flatnonzero(visible(dx, dy, d2, yaw, s) & a)
        if vis_idx.size:
            if memo is not None:
                vis_idx = vis_idx[memo.clear(x, y, ids[sub[vis_idx]])]
            elif s.line_of_sight is not None:
                vis_idx = vis_idx[s.line_of_sight(x, y, sx[vis_idx], sy[vis_idx])]
        if vis_idx.size == 0:
            break
        j = choose_next(vis_idx, dx, dy, d2, s)
        inter = intermediate_points(dx, dy, d2, a, float(dx[j]), float(dy[j]), s)
        if inter.size:
            chain = np.append(inter, j)
            cx, cy = dx[chain], dy[chain]
            taken.extend(sub[inter].tolist())
            yaws.extend(np.arctan2(np.diff(cy), np.diff(cx)).tolist())
            alive[sub[inter]] = False
        new_yaw = math.atan2(float(dy[j]), float(dx[j]))
        taken.append(int(sub[j]))
        yaws.append(new_yaw)
        alive[sub[j]] = False
        x, y, yaw = float(sx[j]), float(sy[j]), new_yaw
        if step == 0 and lines_from is not None:
            first = tuple(taken)
            if first in lines_from:
                return lines_from[first]
    line = Line(np.asarray(taken, dtype=np.intp), np.asarray(yaws, dtype=float))
    if first is not None:
        lines_from[first] = line
    return line


def best_rollout(
    px: np.ndarray,
    py: np.ndarray,
    pose: np.ndarray,
    s: Settings,
    sight: tuple[SightMemo, np.ndarray] | None = None,
    near: Callable[[float, float, float], np.ndarray] | None = None,
) -> Line:
    """The line covering most points over the sampled orientations (``sight``, ``near``: see
    rollout).

    Ties go to the orientation closest to the current heading (the straighter continuation),
    then to the leftmost.
    """
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    shared: dict[tuple[int, ...], Line] = {}
    lines = [rollout(px, py, x, y, o, s, sight, shared, near) for o in sample_orientations(yaw, s)]
    half = (s.n_orientations - 1) / 2.0
    key = [(-len(line), abs(half - k), k) for k, line in enumerate(lines)]
    return lines[min(range(len(lines)), key=key.__getitem__)]
