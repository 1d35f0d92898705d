"""A uniform grid over the targets, for the rollouts' cone queries at field scale (issue 18).

A rollout step looks only at points inside the vision cone (``cone_max_range`` long,
``cone_half_angle`` either side of the heading) and at intermediate points within
``max_offset`` of a segment inside it. Every such point lies in one triangle: the cone's
wedge with its apex moved back by ``max_offset / sin(half angle)`` (its sides then lie
``max_offset`` outside the cone's), cut ``cone_max_range + max_offset`` ahead of the robot.
:meth:`ConeGrid.near` returns the points of the grid cells that triangle overlaps: a superset,
in ascending order, so a step computed over them takes exactly what it takes over the whole
pool (every per-point value is computed alone, and ties go by index order, which is kept).
At 100 000 weeds the cone covers about 2 % of the field, the rollout's wedge several times
that: the step's arithmetic shrinks accordingly.
"""

from __future__ import annotations

import math

import numpy as np

from planner.behavioral.config import Settings

SLACK_M = 1e-3  # the triangle is this much larger than it needs to be (rounding)
MIN_POOL = 4096  # smaller pools are scanned whole: the grid would not pay for itself


class ConeGrid:
    """The targets (K, 2) sorted by grid cell; :meth:`use_pool` says which are in the pool."""

    def __init__(self, xy: np.ndarray, s: Settings) -> None:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        self.settings = s
        delta = s.max_offset + SLACK_M
        self.back = delta / math.sin(s.cone_half_angle)  # apex moved back by this
        self.length = s.cone_max_range + delta + self.back  # from the moved apex
        self.tan = math.tan(s.cone_half_angle)
        self.cell = max(self.length / 8.0, 1e-3)
        lo = xy.min(axis=0) if len(xy) else np.zeros(2)
        self.x0, self.y0 = float(lo[0]), float(lo[1])
        col = np.floor((xy[:, 0] - self.x0) / self.cell).astype(np.int64)
        row = np.floor((xy[:, 1] - self.y0) / self.cell).astype(np.int64)
        self.ncol = int(col.max()) + 1 if len(xy) else 1
        self.nrow = int(row.max()) + 1 if len(xy) else 1
        key = row * self.ncol + col
        self.order = np.argsort(key, kind="stable")  # by cell, ascending index within a cell
        self.start = np.searchsorted(key[self.order], np.arange(self.nrow * self.ncol + 1)).tolist()
        self.pos = np.full(len(xy), -1, dtype=np.intp)

    def use_pool(self, pool: np.ndarray) -> None:
        """The pool the next rollouts run on (ascending target indices): ``near`` answers
        in pool positions."""
        self.pos[:] = -1
        self.pos[pool] = np.arange(len(pool))

    def triangle(self, x: float, y: float, yaw: float) -> list[tuple[float, float]]:
        """The three corners of the triangle that holds the cone from (x, y) along ``yaw``,
        dilated by the intermediate points' offset."""
        c, s = math.cos(yaw), math.sin(yaw)
        ax, ay = x - self.back * c, y - self.back * s
        fx, fy = ax + self.length * c, ay + self.length * s
        w = self.length * self.tan
        return [(ax, ay), (fx - w * s, fy + w * c), (fx + w * s, fy - w * c)]

    def near(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Pool positions (ascending) of the pool's points in the cells the triangle overlaps."""
        tri = self.triangle(x, y, yaw)
        cell, y0, x0 = self.cell, self.y0, self.x0
        ys = [p[1] for p in tri]
        r0 = max(math.floor((min(ys) - y0) / cell), 0)
        r1 = min(math.floor((max(ys) - y0) / cell), self.nrow - 1)
        if r1 < r0:
            return np.zeros(0, dtype=np.intp)
        # Each row band's x-extent: the edges clipped to the band's two boundary lines (an
        # edge that does not reach a line gives its end there), which covers every point of
        # the triangle inside the band. Plain floats: a few dozen values per query.
        edges = []  # (x at the start, y at the start, 1 / dy, dx) of each non-horizontal edge
        lo_h, hi_h = math.inf, -math.inf  # the ends of a horizontal edge: in every band
        for k in range(3):
            (px, py), (qx, qy) = tri[k], tri[(k + 1) % 3]
            if abs(qy - py) < 1e-12:
                lo_h, hi_h = min(lo_h, px, qx), max(hi_h, px, qx)
            else:
                edges.append((px, py, 1.0 / (qy - py), qx - px))
        lo_line, hi_line = [], []  # the edges' x-extent on each band boundary line
        for r in range(r0, r1 + 2):
            ly = y0 + cell * r
            lo, hi = lo_h, hi_h
            for px, py, inv, ex in edges:
                t = (ly - py) * inv
                xe = px + (0.0 if t < 0.0 else 1.0 if t > 1.0 else t) * ex
                if xe < lo:
                    lo = xe
                if xe > hi:
                    hi = xe
            lo_line.append(lo)
            hi_line.append(hi)
        ncol, start, order = self.ncol, self.start, self.order
        last = ncol - 1
        parts = []
        for i in range(r1 - r0 + 1):
            lo = min(lo_line[i], lo_line[i + 1])
            hi = max(hi_line[i], hi_line[i + 1])
            c0 = min(max(math.floor((lo - x0) / cell), 0), last)
            c1 = min(max(math.floor((hi - x0) / cell), 0), last)
            base = (r0 + i) * ncol
            a, b = start[base + c0], start[base + c1 + 1]
            if b > a:
                parts.append(order[a:b])
        if not parts:
            return np.zeros(0, dtype=np.intp)
        got = self.pos[np.concatenate(parts)]
        got = got[got >= 0]
        got.sort()
        return got
