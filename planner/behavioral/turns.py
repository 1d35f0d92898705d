"""Turn points and the headings out of them (thesis §2.4 "Incorporating Non-Holonomic
Constraints for Turns", "Orientation Towards Centroid"; §2.5 "Refined Criteria").

At the end of a line the robot turns onto a remaining point in the annulus
[turn_inner, outer] around it; the outer radius starts at turn_outer_factor R and grows by
turn_growth_m up to turn_outer_max_m. Among the points of the first non-empty annulus the one
with the best normalised (distance, heading deviation) score is the turn point. Behavior 1 then
heads towards the centroid, behavior 2 towards the next point in the same rotational sense.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from geodesy.angles import wrap_angle
from planner.behavioral.config import Settings

CCW, CW = 1, -1


def _alive_within(
    tree: cKDTree, alive: np.ndarray, x: float, y: float, radius: float
) -> np.ndarray:
    idx = np.asarray(tree.query_ball_point((x, y), radius), dtype=np.intp)
    return np.sort(idx[alive[idx]]) if idx.size else idx


def select_turn_point(
    xy: np.ndarray, alive: np.ndarray, tree: cKDTree, pose: np.ndarray, s: Settings, side: int = 0
) -> int | None:
    """Global index of the turn point from ``pose``, or None when every annulus is empty.

    ``side`` = CCW / CW restricts the choice to points left / right of the heading when any
    exists within the largest annulus (behavior 2's PotentialPointToTurnCCW); 0 allows both.
    """
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    idx = _alive_within(tree, alive, x, y, s.turn_outers[-1])
    if idx.size == 0:
        return None
    dx, dy = xy[idx, 0] - x, xy[idx, 1] - y
    d = np.hypot(dx, dy)
    keep = d >= s.turn_inner
    if side:
        c, sn = math.cos(yaw), math.sin(yaw)
        on_side = keep & (side * (dy * c - dx * sn) > 0)
        if on_side.any():
            keep = on_side
    if not keep.any():
        return None
    idx, dx, dy, d = idx[keep], dx[keep], dy[keep], d[keep]
    # Grow the annulus: the first outer radius that holds a point.
    outer = next(r for r in s.turn_outers if r >= d.min())
    inside = d <= outer
    idx, dx, dy, d = idx[inside], dx[inside], dy[inside], d[inside]
    dev = np.abs(wrap_angle(np.arctan2(dy, dx) - yaw))
    dev_n = dev / dev.max() if dev.max() > 0 else np.zeros_like(dev)
    w = s.turn_distance_weight
    cost = w * d / d.max() + (1.0 - w) * dev_n
    best = np.lexsort((idx, d, cost))[0]
    return int(idx[best])


def heading_towards(p: np.ndarray, target: np.ndarray, fallback: float) -> float:
    """Heading from ``p`` to ``target`` (behavior 1: the centroid); ``fallback`` if equal."""
    dx, dy = float(target[0] - p[0]), float(target[1] - p[1])
    if math.hypot(dx, dy) < 1e-9:
        return fallback
    return math.atan2(dy, dx)


def turn_sense(pose: np.ndarray, point: np.ndarray, mode: str) -> int:
    """Rotational sense of a turn: fixed by ``mode``, or in "auto" the side the turn point is on."""
    if mode == "ccw":
        return CCW
    if mode == "cw":
        return CW
    c, sn = math.cos(pose[2]), math.sin(pose[2])
    cross = (point[1] - pose[1]) * c - (point[0] - pose[0]) * sn
    return CW if cross < 0 else CCW


def heading_next_in_sense(
    xy: np.ndarray,
    alive: np.ndarray,
    tree: cKDTree,
    p: np.ndarray,
    arrive_yaw: float,
    sense: int,
    s: Settings,
) -> float:
    """Behavior 2's heading at a turn point: towards the next point in the same sense.

    Of the ``n_candidates`` nearest remaining points (beyond the cone's minimum range, within
    the largest annulus), take the one reached first when the heading is swept from the
    arrival heading in the turn's sense. Keeps ``arrive_yaw`` when there is none.
    """
    idx = _alive_within(tree, alive, float(p[0]), float(p[1]), s.turn_outers[-1])
    if idx.size == 0:
        return arrive_yaw
    dx, dy = xy[idx, 0] - p[0], xy[idx, 1] - p[1]
    d = np.hypot(dx, dy)
    far = d >= s.cone_min_range
    if not far.any():
        return arrive_yaw
    idx, dx, dy, d = idx[far], dx[far], dy[far], d[far]
    near = np.lexsort((idx, d))[: s.n_candidates]
    ang = np.arctan2(dy[near], dx[near])
    sweep = np.remainder(sense * (ang - arrive_yaw), math.tau)
    return float(ang[int(np.argmin(sweep))])
