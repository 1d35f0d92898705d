"""Collision check of a straight move and salient points (thesis §3.2).

A straight move collides when its segment meets an extended obstacle; the first obstacle hit
along the move is the one to get round. Its salient points are the two buffer points farthest
from the line of the robot's heading, one on each side, among the buffer points up to the
farthest one along the heading: the corners the robot steers for to bypass the obstacle.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from planner.obstacles.grid import ObstacleGrid


def first_collision(p0: np.ndarray, p1: np.ndarray, grids: list[ObstacleGrid]) -> int | None:
    """Index of the first extended obstacle the segment p0 -> p1 meets, or None."""
    seg = shapely.LineString([np.asarray(p0, dtype=float)[:2], np.asarray(p1, dtype=float)[:2]])
    best, best_d = None, math.inf
    start = shapely.Point(np.asarray(p0, dtype=float)[:2])
    for k, g in enumerate(grids):
        if not g.polygon.intersects(seg):
            continue
        d = start.distance(g.polygon.intersection(seg))
        if d < best_d:
            best, best_d = k, d
    return best


def salient_points(grid: ObstacleGrid, pose: np.ndarray) -> np.ndarray:
    """(2, 2) the left and right salient points for a robot at ``pose`` heading at the obstacle
    (rows: left, right; a side without buffer points repeats the other side's point)."""
    pts = grid.buffer_points
    if len(pts) == 0:
        raise ValueError("obstacle grid has no buffer points")
    x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(yaw), math.sin(yaw)
    along = (pts[:, 0] - x) * c + (pts[:, 1] - y) * s
    # The farthest buffer point along the heading ends the line; distances are taken from it.
    far = pts[int(np.argmax(along))]
    ux, uy = far[0] - x, far[1] - y
    n = math.hypot(ux, uy)
    if n > 1e-9:
        c, s = ux / n, uy / n
    lateral = (pts[:, 1] - y) * c - (pts[:, 0] - x) * s  # + left of the line
    left = np.flatnonzero(lateral > 0)
    right = np.flatnonzero(lateral < 0)
    out = []
    for side, sign in ((left, 1.0), (right, -1.0)):
        if len(side) == 0:
            out.append(None)
            continue
        out.append(pts[side[int(np.argmax(sign * lateral[side]))]])
    if out[0] is None:
        out[0] = out[1]
    if out[1] is None:
        out[1] = out[0]
    return np.vstack(out)
