"""Keep the Dubins joins of a route inside the field by re-choosing headings at its poses.

The thesis plans in an open field; a real field's edge cuts into the turns at the ends of the
lines (a line ending near the edge leaves heading outwards and must loop back). Positions are
fixed by the behaviors; only headings are free, so a join that leaves the field gets the
cheapest heading at one of its two poses (or, failing that, at both) that keeps both joins
touching that pose inside. Joins are screened cheaply first: a point of a join of length l
can only leave the field if d0 + d1 <= l, with d0, d1 the end poses' distances to the edge.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import shapely
from shapely.geometry import Polygon

from planner import dubins
from planner.path import PATH_STEP_M  # the inside test samples joins as the path does

N_HEADINGS = 16  # evenly spaced candidate yaws, besides the chord directions
MAX_PASSES = 3
_SCREEN_STRIDE = 8  # the first pass tests every 8th sample only (most failing joins fail there)


def _inside_joins(
    q0: np.ndarray, q1: np.ndarray, radius: np.ndarray, field: Polygon, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """(inside (n,) bool, length (n,)) of the shortest joins q0[i] -> q1[i] of radius[i]."""
    n = len(q0)
    inside = np.ones(n, dtype=bool)
    length = np.zeros(n)
    if n == 0:
        return inside, length
    d0 = shapely.distance(field.boundary, shapely.points(q0[:, :2]))
    d1 = shapely.distance(field.boundary, shapely.points(q1[:, :2]))
    ends_in = shapely.contains_xy(field, q0[:, 0], q0[:, 1]) & shapely.contains_xy(
        field, q1[:, 0], q1[:, 1]
    )
    for r in np.unique(radius):
        rows = np.flatnonzero(radius == r)
        sol = dubins.shortest(q0[rows], q1[rows], float(r))
        length[rows] = sol.length
        sus = np.flatnonzero(ends_in[rows] & (d0[rows] + d1[rows] <= sol.length))
        inside[rows[~ends_in[rows]]] = False
        # Screen with every _SCREEN_STRIDE-th sample (a subset of the full sampling, computed
        # identically): a join with one of them outside is out, the rest get the full test.
        for stride in (_SCREEN_STRIDE, 1):
            if sus.size == 0:
                break
            ok = _all_inside(q0[rows[sus]], sol, sus, float(r), field, step, stride)
            inside[rows[sus[~ok]]] = False
            sus = sus[ok]
    return inside, length


def _all_inside(
    q0: np.ndarray, sol, sus: np.ndarray, r: float, field: Polygon, step: float, stride: int
) -> np.ndarray:
    """(len(sus),) bool: every sample (every stride-th) of the joins ``sus`` is in the field."""
    xy, _, first = dubins.sample_many(
        q0, sol.word[sus], sol.segments[sus], r, step, include_end=False, stride=stride
    )
    out = ~shapely.contains_xy(field, xy[:, 0], xy[:, 1])
    n_out = np.zeros(len(sus), dtype=np.int64)
    nonempty = np.diff(first) > 0
    if out.size:
        n_out[nonempty] = np.add.reduceat(out.astype(np.int64), first[:-1][nonempty])
    return n_out == 0


def _candidates(poses: np.ndarray, k: int) -> np.ndarray:
    grid = np.arange(N_HEADINGS) * (2.0 * math.pi / N_HEADINGS)
    extra = [poses[k, 2]]
    for a, b in ((k - 1, k), (k, k + 1)):
        if 0 <= a and b < len(poses):
            extra.append(math.atan2(poses[b, 1] - poses[a, 1], poses[b, 0] - poses[a, 0]))
    return np.concatenate([extra, grid])


def _try(poses: np.ndarray, ks: tuple[int, ...], radius: np.ndarray, field: Polygon) -> bool:
    """Set the yaws at ``ks`` to the cheapest combination keeping their joins inside."""
    n = len(poses)
    cands = [_candidates(poses, k) for k in ks]
    combos = np.array(list(itertools.product(*cands)))  # (C, len(ks))
    joins = sorted({j for k in ks for j in (k - 1, k) if 0 <= j < n - 1})
    c = len(combos)
    q0 = np.repeat(poses[None, joins], c, axis=0)  # (C, J, 3)
    q1 = np.repeat(poses[None, [j + 1 for j in joins]], c, axis=0)
    for col, k in enumerate(ks):
        for jj, j in enumerate(joins):
            if j == k:
                q0[:, jj, 2] = combos[:, col]
            if j + 1 == k:
                q1[:, jj, 2] = combos[:, col]
    r = np.repeat(radius[None, joins], c, axis=0).reshape(-1)
    inside, length = _inside_joins(q0.reshape(-1, 3), q1.reshape(-1, 3), r, field, PATH_STEP_M)
    ok = inside.reshape(c, -1).all(axis=1)
    if not ok.any():
        return False
    total = np.where(ok, length.reshape(c, -1).sum(axis=1), np.inf)
    best = int(np.argmin(total))
    for col, k in enumerate(ks):
        poses[k, 2] = combos[best, col]
    return True


def keep_inside(
    poses: np.ndarray, radius: float | np.ndarray, field: Polygon
) -> tuple[np.ndarray, int]:
    """Poses with headings changed so that every join stays inside ``field``, and the number
    of joins still leaving it. ``radius`` is the turning radius of every join (scalar or one
    per join). The first pose (where the robot starts) is never changed."""
    poses = np.array(poses, dtype=float, copy=True)
    n = len(poses)
    if n < 2:
        return poses, 0
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (n - 1,)).copy()
    shapely.prepare(field)
    for _ in range(MAX_PASSES):
        inside, _ = _inside_joins(poses[:-1], poses[1:], radius, field, PATH_STEP_M)
        bad = np.flatnonzero(~inside)
        if bad.size == 0:
            return poses, 0
        for j in bad:
            now, _ = _inside_joins(
                poses[j : j + 1], poses[j + 1 : j + 2], radius[j : j + 1], field, PATH_STEP_M
            )
            if now[0]:
                continue  # fixed by a neighbour's change
            for ks in ((j + 1,), (j,), (j, j + 1)):
                if 0 not in ks and _try(poses, ks, radius, field):
                    break
    inside, _ = _inside_joins(poses[:-1], poses[1:], radius, field, PATH_STEP_M)
    return poses, int(np.count_nonzero(~inside))
