"""Line of sight past the extended obstacles: many straight moves from one apex at once.

The vision-cone hook of the behaviors (Algorithms 8/9) asks, thousands of times per plan,
which of N points an apex can drive to straight without crossing an obstacle. The obstacles
are kept as bounding circles and edge arrays, so one query is a handful of (N, E) array
operations: obstacles whose circle lies beyond the farthest point are skipped, and each move
is crossed with the remaining edges by the orientation test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry


@dataclass(frozen=True)
class SightLines:
    """Polygons as bounding circles (C,) and directed edges p -> q (E,), owner-sorted."""

    cx: np.ndarray
    cy: np.ndarray
    radius: np.ndarray  # bounding-circle radius (+1e-6)
    px: np.ndarray
    py: np.ndarray
    qx: np.ndarray
    qy: np.ndarray
    owner: np.ndarray  # (E,) polygon of each edge

    @classmethod
    def of(cls, geom: BaseGeometry | None) -> SightLines:
        """Edges of every polygon part of ``geom`` (exteriors and holes)."""
        c, r, edges, owner = [], [], [], []
        parts = [] if geom is None or geom.is_empty else shapely.get_parts(geom)
        for k, poly in enumerate(parts):
            x0, y0, x1, y1 = poly.bounds
            c.append([(x0 + x1) / 2.0, (y0 + y1) / 2.0])
            r.append(0.5 * float(np.hypot(x1 - x0, y1 - y0)) + 1e-6)
            for ring in [poly.exterior, *poly.interiors]:
                xy = shapely.get_coordinates(ring)
                edges.append(np.hstack([xy[:-1], xy[1:]]))
                owner.append(np.full(len(xy) - 1, k))
        c = np.asarray(c, dtype=float).reshape(-1, 2)
        e = np.vstack(edges) if edges else np.zeros((0, 4))
        own = np.concatenate(owner) if owner else np.zeros(0, dtype=np.intp)
        return cls(
            c[:, 0].copy(),
            c[:, 1].copy(),
            np.asarray(r, dtype=float),
            *(e[:, k].copy() for k in range(4)),
            own,
        )

    @property
    def empty(self) -> bool:
        return len(self.px) == 0

    def clear(self, x: float, y: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """(N,) bool: the moves (x, y) -> (px[k], py[k]) cross no edge.

        A move crosses an edge when neither lies strictly on one side of the other's line
        (touching counts as crossing). Obstacles whose bounding circle is farther from the apex
        than the farthest point cannot be reached and are skipped.
        """
        px = np.asarray(px, dtype=float).reshape(-1)
        py = np.asarray(py, dtype=float).reshape(-1)
        n = len(px)
        if self.empty or n == 0:
            return np.ones(n, dtype=bool)
        bx = px - x
        by = py - y
        reach = float(np.sqrt((bx**2 + by**2).max()))
        near = np.hypot(self.cx - x, self.cy - y) - self.radius <= reach
        if not near.any():
            return np.ones(n, dtype=bool)
        if near.all():
            ex0, ey0, ex1, ey1 = self.px, self.py, self.qx, self.qy
        else:
            e = np.flatnonzero(near[self.owner])
            ex0, ey0, ex1, ey1 = self.px[e], self.py[e], self.qx[e], self.qy[e]
        bxc = bx[:, None]
        byc = by[:, None]
        # p and q (edge ends) not strictly on one side of the move
        o1 = bxc * (ey0 - y) - byc * (ex0 - x)
        o2 = bxc * (ey1 - y) - byc * (ex1 - x)
        hit = o1 * np.sign(o2) <= 0
        # the move's ends not strictly on one side of the edge
        dx, dy = ex1 - ex0, ey1 - ey0
        s3 = np.sign(dx * (y - ey0) - dy * (x - ex0))
        o4 = dx * (py[:, None] - ey0) - dy * (px[:, None] - ex0)
        hit &= o4 * s3 <= 0
        return ~hit.any(axis=1)
