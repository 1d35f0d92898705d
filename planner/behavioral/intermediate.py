"""Intermediate points along a straight segment (thesis §2.5, "Enhancing Coverage").

A remaining point is taken on the way from a pose to the chosen next point when it lies within
``max_offset`` of the segment, at least ``end_min`` from both ends and at least ``spacing`` from
the intermediate point taken before it. Points are taken greedily in order along the segment,
which for a near-1-D strip takes the largest number of them.
"""

from __future__ import annotations

import math

import numpy as np

from planner.behavioral.config import Settings


def intermediate_points(
    dx: np.ndarray,
    dy: np.ndarray,
    d2: np.ndarray,
    alive: np.ndarray,
    ex: float,
    ey: float,
    s: Settings,
) -> np.ndarray:
    """Indices of the intermediate points, ordered from the segment's start to its end.

    ``dx, dy, d2`` are the pool's points relative to the segment start; ``(ex, ey)`` is the
    segment end relative to the start; ``alive`` masks the pool points still to be covered.
    """
    length = math.hypot(ex, ey)
    # Shortest segment on which a point can be end_min from both ends and max_offset from it.
    reach = math.sqrt(max(s.end_min * s.end_min - s.max_offset * s.max_offset, 0.0))
    if length <= 2.0 * reach or length == 0.0:
        return np.empty(0, dtype=np.intp)
    ux, uy = ex / length, ey / length
    t = dx * ux + dy * uy
    off = np.abs(dy * ux - dx * uy)
    e2 = s.end_min * s.end_min
    near = (
        alive
        & (off <= s.max_offset)
        & (t > 0.0)
        & (t < length)
        & (d2 >= e2)
        & ((dx - ex) ** 2 + (dy - ey) ** 2 >= e2)
    )
    idx = np.flatnonzero(near)
    if idx.size == 0:
        return idx
    idx = idx[np.lexsort((idx, t[idx]))]
    if idx.size == 1:
        return idx
    keep = [int(idx[0])]
    sp2 = s.spacing * s.spacing
    for j in idx[1:]:
        k = keep[-1]
        if (dx[j] - dx[k]) ** 2 + (dy[j] - dy[k]) ** 2 >= sp2:
            keep.append(int(j))
    return np.asarray(keep, dtype=np.intp)
