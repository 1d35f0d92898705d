"""Visiting orders to try: a Euclidean open TSP (sparse fields) and strips (dense fields).

Both return ``(order, axis)``: target indices in visiting order and, per visited target, a
preferred heading (NaN where there is none). The heading DP then prices each order with the
real join costs, so orders are compared on what the vehicle would actually drive.
"""

from __future__ import annotations

import math

import numpy as np

from planner.lawnmower import order_rows
from planner.tsp import open_tour


def tsp_order(xy: np.ndarray, start_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shortest open path through the target centres from the start (2-opt + Or-opt)."""
    order = open_tour(np.asarray(xy, dtype=float).reshape(-1, 2), start_xy)
    return order, np.full(len(order), np.nan)


def strip_order(
    xy: np.ndarray, start_xy: np.ndarray, theta: float, width: float, min_gap: float
) -> tuple[np.ndarray, np.ndarray]:
    """Strips of ``width`` along direction ``theta``, each driven end to end, alternating.

    Within a strip the targets are sorted along the strip. Strips are taken boustrophedon
    with skipping, so that consecutive strips are at least ``min_gap`` (2R) apart and the
    U-turn between them needs no loop (:func:`planner.lawnmower.order_rows`).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    c, s = math.cos(theta), math.sin(theta)
    u = xy[:, 0] * c + xy[:, 1] * s  # along the strips
    v = -xy[:, 0] * s + xy[:, 1] * c  # across
    v0 = float(v.min())
    strip = np.floor((v - v0) / width).astype(np.int64)
    ids = np.unique(strip)
    ys = v0 + (ids + 0.5) * width
    segments = np.column_stack([ys, np.zeros_like(ys), np.ones_like(ys)])
    start_v = -start_xy[0] * s + start_xy[1] * c
    rows = order_rows(segments, start_v, min_gap)
    by_strip = np.argsort(strip, kind="stable")
    bounds = np.searchsorted(strip[by_strip], np.append(ids, ids[-1] + 1))
    order_parts, axis_parts = [], []
    # first strip: drive it from the end nearer the start
    start_u = start_xy[0] * c + start_xy[1] * s
    first = by_strip[bounds[rows[0][0]] : bounds[rows[0][0] + 1]]
    ltr = abs(u[first].min() - start_u) <= abs(u[first].max() - start_u)
    for idx, _ in rows:
        members = by_strip[bounds[idx] : bounds[idx + 1]]
        members = members[np.argsort(u[members] if ltr else -u[members], kind="stable")]
        order_parts.append(members)
        axis_parts.append(np.full(len(members), theta if ltr else theta + math.pi))
        ltr = not ltr
    return np.concatenate(order_parts), np.concatenate(axis_parts)
