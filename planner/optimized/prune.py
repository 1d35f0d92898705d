"""Targets the path covers anyway: find them (to drop them) and check them (to restore them).

In dense fields a path sweeping past one target often covers its neighbours too; visiting
those again costs manoeuvres for nothing. A visited target is droppable when every member
weed has a path sample within its r_j outside the joins around the target's own pose (those
joins change when the pose goes). Sample distances overestimate the polyline distance, so
the test is conservative. Dropping changes the path, so the caller re-plans and then asks
:func:`uncovered_targets` which dropped targets lost their coverage, and puts them back.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from planner.geometry import distance_to_polyline
from planner.types import Path, Targets, Weeds

_WINDOW = 2  # joins on each side of a target's pose that do not count as "elsewhere"


def covered_elsewhere(
    order: np.ndarray, first: np.ndarray, path: Path, targets: Targets, weeds: Weeds
) -> np.ndarray:
    """(K,) mask over visiting positions: targets whose weeds the path covers elsewhere.

    ``first[j]`` is the first path sample of join j (join j ends at visiting position j).
    No two consecutive positions are both marked, and never the last one.
    """
    k = len(order)
    if k < 3:
        return np.zeros(k, dtype=bool)
    pos = np.arange(k)
    lo = first[np.clip(pos - _WINDOW + 1, 0, k)]
    hi = first[np.clip(pos + _WINDOW + 1, 0, k)]
    hi[pos + _WINDOW + 1 > k] = len(path.poses)
    members = [targets.members[t] for t in order]
    counts = np.array([len(m) for m in members])
    w = np.fromiter((j for m in members for j in m), dtype=np.intp, count=int(counts.sum()))
    owner = np.repeat(pos, counts)
    tree = cKDTree(path.poses[:, :2])
    hits = tree.query_ball_point(weeds.xy[w], weeds.radius[w])
    ok = np.fromiter(
        (any(i < lo[o] or i >= hi[o] for i in h) for h, o in zip(hits, owner, strict=True)),
        dtype=bool,
        count=len(w),
    )
    all_ok = np.minimum.reduceat(ok.astype(np.int8), np.cumsum(counts) - counts) > 0
    out = np.zeros(k, dtype=bool)
    prev = False
    for i in range(k - 1):
        if all_ok[i] and not prev:
            out[i] = prev = True
        else:
            prev = False
    return out


def uncovered_targets(tids: np.ndarray, path: Path, targets: Targets, weeds: Weeds) -> np.ndarray:
    """(len(tids),) mask: targets with a member weed farther than its r_j from the path."""
    if len(tids) == 0:
        return np.zeros(0, dtype=bool)
    members = [targets.members[t] for t in tids]
    counts = np.array([len(m) for m in members])
    w = np.fromiter((j for m in members for j in m), dtype=np.intp, count=int(counts.sum()))
    miss = distance_to_polyline(weeds.xy[w], path.poses[:, :2]) > weeds.radius[w]
    return np.maximum.reduceat(miss.astype(np.int8), np.cumsum(counts) - counts) > 0
