"""Weaving corridors for dense fields: the thesis's "drive straight, catch what is near" made
optimal by dynamic programming.

The field is cut into strips of width ``w`` along a direction theta. In each strip the path is
a polyline over stations ``du`` apart along the strip, its lateral position at each station
taken from a grid of step ``dv`` across the strip; the corners are rounded with arcs of the
turning radius R (fillets). A DP over (lateral position, last lateral step) picks the polyline
that covers every weed of the strip for the least

    length + curved_weight * fillet arc + turn_penalty * (fillets of >= turn_min)
           + miss_penalty * (weeds left uncovered),

with each corner at most ``max_corner`` (so fillets fit between stations) and each piece at
most ``max_slope`` off the strip direction. Coverage is judged conservatively: the lateral
(not the perpendicular) distance from the weed to the polyline at its station, against r_j
minus the most a fillet can cut a corner. Weeds left uncovered (rare: two weeds too far
apart across the strip at the same station) are patched later by the coverage repair.

Strips are driven boustrophedon with skipping (U-turns span >= 2R) and the route is the
fillet tangent points of every strip, so consecutive strips are joined by Dubins U-turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.lawnmower import order_rows
from planner.optimized.joincost import dubins_price


@dataclass(frozen=True)
class CorridorSpec:
    theta: float  # strip direction, radians
    width: float  # strip width, metres
    du: float = 1.0  # station spacing along the strip
    dv: float = 0.1  # lateral grid step
    max_corner_rad: float = math.radians(20.0)
    max_slope_rad: float = math.radians(35.0)
    miss_penalty: float = 60.0
    overlap: float = 0.2  # a strip's path may reach this far into its neighbours
    handover: float = 0.2  # weeds this close to the top reach are left to the next strip ...
    handover_penalty: float = 3.0  # ... at this cost if missed


def fitting_corner(station: float, radius: float, corner: float, gap: float = 0.05) -> float:
    """The largest corner (radians) at most ``corner`` whose fillets of ``radius`` fit between
    stations ``station`` apart with a straight piece of ``gap`` left between them (two
    fillets share a piece: 2 R tan(c / 2) <= station - gap). Larger fillets would overlap and
    the route would double back; a larger robot radius therefore gets smaller corners."""
    return min(corner, 2.0 * math.atan(max(station - gap, 0.0) / (2.0 * radius)))


@dataclass(frozen=True)
class CorridorPlan:
    route: np.ndarray  # (N, 3) poses, start pose first
    cost: float  # DP costs of the strips + priced U-turns
    n_strips: int
    missed: int  # weeds the DP could not cover (left to the repair)


def _strip_dp(
    u: np.ndarray,
    v: np.ndarray,
    r: np.ndarray,
    penalty: np.ndarray,
    v_lo: float,
    v_hi: float,
    spec: CorridorSpec,
    radius: float,
    curved_weight: float,
    turn_penalty: float,
    turn_min: float,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Polyline (stations u_k, lateral v_k) through one strip, along +u; and which weeds it
    covers. Missing weed t costs ``penalty[t]``.

    The state at a station is (lateral index, last lateral step). The slope limit bounds a
    step to ``|d| <= D`` grid cells, so a station costs ``nv (2D + 1)^2`` instead of the
    ``nv^3`` of a (previous, current) lateral state: wide strips stay affordable."""
    du = spec.du
    n_st = max(2, int(math.ceil((u.max() - u.min()) / du)) + 1)
    u0 = 0.5 * (u.min() + u.max()) - 0.5 * (n_st - 1) * du
    us = u0 + du * np.arange(n_st)
    nv = max(1, int(round((v_hi - v_lo) / spec.dv)) + 1)
    vs = np.linspace(v_lo, v_hi, nv) if nv > 1 else np.array([0.5 * (v_lo + v_hi)])
    step = float(vs[1] - vs[0]) if nv > 1 else 0.0
    dev = radius * (1.0 / math.cos(spec.max_corner_rad / 2.0) - 1.0)
    need = r - dev - 1e-4  # conservative coverage radius

    # lateral steps d = -D..D (column c = d + D); a piece k goes from station k to k + 1
    span = int(math.floor(du * math.tan(spec.max_slope_rad) / step + 1e-9)) if step > 0 else 0
    span = min(span, nv - 1)
    steps = np.arange(-span, span + 1)
    ang = np.arctan2(steps * step, du)
    seg_len = np.hypot(du, steps * step)
    start_ok = (np.arange(nv)[:, None] + steps[None, :] >= 0) & (
        np.arange(nv)[:, None] + steps[None, :] < nv
    )  # (i, c): the piece from lateral index i with step d stays on the grid
    k_of = np.clip(np.floor((u - u0) / du).astype(np.int64), 0, n_st - 2)
    frac = (u - us[k_of]) / du
    piece = np.broadcast_to(
        np.where(start_ok, seg_len[None, :], np.inf), (n_st - 1, nv, len(steps))
    ).copy()
    order = np.argsort(k_of, kind="stable")
    bounds = np.searchsorted(k_of[order], np.arange(n_st))
    for k in np.flatnonzero(np.diff(bounds)):
        idx = order[bounds[k] : bounds[k + 1]]
        vp = vs[:, None, None] + (steps * step)[None, :, None] * frac[idx][None, None, :]
        out = np.abs(vp - v[idx][None, None, :]) > need[idx][None, None, :]
        piece[k] += (out * penalty[idx][None, None, :]).sum(axis=2)

    turn = np.abs(ang[None, :] - ang[:, None])  # (c1, c2)
    corner = curved_weight * radius * turn + turn_penalty * (turn >= turn_min)
    corner = np.where(turn <= spec.max_corner_rad + 1e-12, corner, np.inf)

    # cost at station k + 1 of (j, c) is the value of the piece that started at j - d
    src = np.arange(nv)[:, None] - steps[None, :]
    gather = np.where((src >= 0) & (src < nv), src * len(steps) + np.arange(len(steps)), -1)
    flat_inf = np.full(nv * len(steps) + 1, np.inf)

    def arrive(val: np.ndarray) -> np.ndarray:
        flat_inf[:-1] = val.ravel()
        return flat_inf[gather]  # index -1: the inf sentinel

    cost = arrive(piece[0])  # state at station 1
    back = np.zeros((n_st - 1, nv, len(steps)), dtype=np.intp)
    for k in range(1, n_st - 1):
        total = cost[:, :, None] + corner[None, :, :]  # (i, c1, c2)
        b = np.argmin(total, axis=1)  # (i, c2)
        back[k] = b
        best_in = np.take_along_axis(total, b[:, None, :], axis=1)[:, 0, :]
        cost = arrive(best_in + piece[k])
    j, c = np.unravel_index(int(np.argmin(cost)), cost.shape)
    best = float(cost[j, c])
    lat = np.empty(n_st, dtype=np.intp)
    lat[-1] = j
    for k in range(n_st - 1, 0, -1):
        lat[k - 1] = lat[k] - steps[c]
        if k > 1:
            c = back[k - 1, lat[k - 1], c]
    vl = vs[lat]
    at = vl[k_of] + (vl[k_of + 1] - vl[k_of]) * frac
    return us, vl, best, np.abs(at - v) <= need


def _fillet_poses(pts: np.ndarray, radius: float) -> np.ndarray:
    """Route poses of a polyline with corners rounded by arcs of ``radius``: the tangent
    points of each fillet (heading of the piece they lie on), and the two ends."""
    d = np.diff(pts, axis=0)
    phi = np.arctan2(d[:, 1], d[:, 0])
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    out = [np.array([pts[0, 0], pts[0, 1], phi[0]])]
    for k in range(1, len(pts) - 1):
        turn = math.remainder(phi[k] - phi[k - 1], 2.0 * math.pi)
        if abs(turn) < 1e-9:
            continue
        t = radius * math.tan(abs(turn) / 2.0)
        a = pts[k] - t * unit[k - 1]
        b = pts[k] + t * unit[k]
        out.append(np.array([a[0], a[1], phi[k - 1]]))
        out.append(np.array([b[0], b[1], phi[k]]))
    out.append(np.array([pts[-1, 0], pts[-1, 1], phi[-1]]))
    return np.vstack(out)


def corridor_plan(
    xy: np.ndarray,
    r: np.ndarray,
    start: np.ndarray,
    spec: CorridorSpec,
    radius: float,
    curved_weight: float,
    turn_penalty: float,
    turn_min: float,
) -> CorridorPlan:
    """Route through weeds ``xy`` (radii ``r``) by weaving corridors, from pose ``start``."""
    c, s = math.cos(spec.theta), math.sin(spec.theta)
    u = xy[:, 0] * c + xy[:, 1] * s
    v = -xy[:, 0] * s + xy[:, 1] * c
    v0 = float(v.min())
    strip = np.floor((v - v0) / spec.width).astype(np.int64)
    ids = np.unique(strip)
    ys = v0 + (ids + 0.5) * spec.width
    rows = order_rows(
        np.column_stack([ys, np.zeros_like(ys), np.ones_like(ys)]),
        -start[0] * s + start[1] * c,
        2.0 * radius,
    )
    by = np.argsort(strip, kind="stable")
    bounds = np.searchsorted(strip[by], np.append(ids, ids[-1] + 1))

    # Strips in lateral order; each may reach ``ext`` into its neighbours. Weeds near the top
    # edge are cheap to miss (the next strip takes them over), so no strip contorts for them.
    ext = spec.overlap
    polylines: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    total, missed = 0.0, 0
    carry = np.zeros(0, dtype=np.intp)
    for si in range(len(ids)):
        own = by[bounds[si] : bounds[si + 1]]
        m = np.concatenate([carry, own])
        lo = v0 + ids[si] * spec.width
        hi = lo + spec.width
        last = si == len(ids) - 1 or ids[si + 1] != ids[si] + 1
        top = (v[m] >= hi - ext - spec.handover) & ~last
        top[: len(carry)] = False
        pen = np.where(top, spec.handover_penalty, spec.miss_penalty)
        us, vl, cost, cov = _strip_dp(
            u[m],
            v[m],
            r[m],
            pen,
            lo - ext,
            hi + ext,
            spec,
            radius,
            curved_weight,
            turn_penalty,
            turn_min,
        )
        total += cost
        polylines[si] = (us, vl)
        gone = m[~cov]
        carry = gone[top[~cov]] if not last else np.zeros(0, dtype=np.intp)
        missed += int((~cov).sum()) - len(carry)

    start_u = start[0] * c + start[1] * s
    f_us, _ = polylines[rows[0][0]]
    ltr = abs(f_us[0] - start_u) <= abs(f_us[-1] - start_u)
    parts = [start[None, :]]
    for idx, _ in rows:
        us, vl = polylines[idx]
        if not ltr:  # same polyline, driven the other way
            us, vl = us[::-1], vl[::-1]
        pts = np.column_stack([us * c - vl * s, us * s + vl * c])
        parts.append(_fillet_poses(pts, radius))
        ltr = not ltr
    route = np.vstack(parts)
    # price the joins between strips (and from the start) like any other join
    heads = np.cumsum([len(p) for p in parts])[:-1]
    uturn, _ = dubins_price(
        route[heads - 1], route[heads], radius, curved_weight, turn_penalty, turn_min
    )
    return CorridorPlan(
        route=route, cost=total + float(uturn.sum()), n_strips=len(rows), missed=missed
    )
