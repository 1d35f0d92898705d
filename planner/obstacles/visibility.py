"""Visibility graph around the grown obstacles (thesis Algorithm 11, "GenerateVisibilityGraph").

Nodes are the vertices of the obstacles grown by ``offset`` (>= the safe margin, coarse arcs)
plus the vertices of the field shrunk by the same offset; an edge joins two nodes when the
straight segment between them stays inside the field and outside the keep-out (obstacles grown
by the safe margin only, so narrow passages stay open). Shortest obstacle-free polylines between
any two points come from Dijkstra over the graph with the two points added. The graph depends
only on the obstacles and the offset, so it is built once per offset and cached.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.sparse.csgraph import dijkstra

from planner.obstacles.cspace import ObstacleSpace

_QUAD_SEGS = 2  # arc resolution of the node polygons: 8 nodes per full turn around a vertex


class VisibilityGraph:
    """Nodes, their pairwise visibility and straight-line lengths, for shortest-path queries."""

    def __init__(self, space: ObstacleSpace, offset: float) -> None:
        self.space = space
        self.offset = float(offset)
        nodes = []
        if space.raw is not None:
            nodes.append(_vertices(space.raw.buffer(self.offset, quad_segs=_QUAD_SEGS)))
        inner = space.field.buffer(-self.offset, quad_segs=_QUAD_SEGS, join_style="mitre")
        if not inner.is_empty:
            nodes.append(_vertices(inner))
        xy = np.unique(np.vstack(nodes), axis=0) if nodes else np.zeros((0, 2))
        self.nodes = xy[space.admissible(xy)] if len(xy) else xy
        n = len(self.nodes)
        self.weights = np.zeros((n, n))
        if n >= 2:
            i, j = np.triu_indices(n, 1)
            ok = self.visible(self.nodes[i], self.nodes[j])
            d = np.hypot(*(self.nodes[i[ok]] - self.nodes[j[ok]]).T)
            self.weights[i[ok], j[ok]] = d
            self.weights[j[ok], i[ok]] = d

    def visible(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(N,) bool: the segments a[k]-b[k] keep the clearance and stay in the field."""
        a = np.asarray(a, dtype=float).reshape(-1, 2)
        b = np.asarray(b, dtype=float).reshape(-1, 2)
        if len(a) == 0:
            return np.zeros(0, dtype=bool)
        same = np.hypot(*(a - b).T) < 1e-12
        lines = shapely.linestrings(np.stack([a, b + same[:, None] * 1e-9], axis=1))
        ok = shapely.contains(self.space.inner_field, lines)
        if self.space.raw is not None:
            ok &= ~shapely.intersects(self.space.keepout, lines)
        return ok

    def shortest_path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """Shortest obstacle-free polyline (K, 2) from point a to point b, ends included;
        None when b cannot be reached (or an end is not admissible)."""
        a = np.asarray(a, dtype=float).reshape(2)
        b = np.asarray(b, dtype=float).reshape(2)
        if self.visible(a, b)[0]:
            return np.vstack([a, b])
        n = len(self.nodes)
        if n == 0:
            return None
        w = np.zeros((n + 2, n + 2))
        w[:n, :n] = self.weights
        for k, p in ((n, a), (n + 1, b)):
            vis = self.visible(np.broadcast_to(p, (n, 2)), self.nodes)
            d = np.where(vis, np.hypot(*(self.nodes - p).T), 0.0)
            d[vis & (d == 0.0)] = 1e-12  # zero means "no edge" to csgraph
            w[k, :n] = d
            w[:n, k] = d
        dist, pred = dijkstra(w, directed=False, indices=n, return_predecessors=True)
        if not np.isfinite(dist[n + 1]):
            return None
        chain = [n + 1]
        while chain[-1] != n:
            chain.append(int(pred[chain[-1]]))
        pts = np.vstack([self.nodes, a, b])
        return pts[chain[::-1]]

    def distances_from(self, p: np.ndarray) -> np.ndarray:
        """Obstacle-free shortest-path length from point p to every node (inf if unreachable)."""
        p = np.asarray(p, dtype=float).reshape(2)
        n = len(self.nodes)
        if n == 0:
            return np.zeros(0)
        w = np.zeros((n + 1, n + 1))
        w[:n, :n] = self.weights
        vis = self.visible(np.broadcast_to(p, (n, 2)), self.nodes)
        d = np.where(vis, np.maximum(np.hypot(*(self.nodes - p).T), 1e-12), 0.0)
        w[n, :n] = d
        w[:n, n] = d
        return dijkstra(w, directed=False, indices=n)[:n]


def _vertices(geom) -> np.ndarray:
    """Ring vertices of every polygon part (closing duplicates dropped)."""
    out = []
    for part in shapely.get_parts(geom):
        rings = [part.exterior, *part.interiors] if isinstance(part, shapely.Polygon) else [part]
        for ring in rings:
            c = shapely.get_coordinates(ring)
            if len(c) > 1 and np.allclose(c[0], c[-1]):
                c = c[:-1]
            out.append(c)
    return np.vstack(out) if out else np.zeros((0, 2))


def polyline_poses(
    poly: np.ndarray, yaw0: float | None = None, yaw1: float | None = None
) -> np.ndarray:
    """Poses along a polyline: each interior vertex heads along the bisector of its two edges
    (the tangent of a curve rounding that corner); the ends take ``yaw0`` / ``yaw1`` or their
    edge's direction."""
    poly = np.asarray(poly, dtype=float).reshape(-1, 2)
    d = np.diff(poly, axis=0)
    u = d / np.maximum(np.hypot(*d.T), 1e-12)[:, None]
    yaw = np.empty(len(poly))
    if len(poly) >= 3:
        bis = u[:-1] + u[1:]
        yaw[1:-1] = np.arctan2(bis[:, 1], bis[:, 0])
    yaw[0] = np.arctan2(u[0, 1], u[0, 0]) if yaw0 is None else yaw0
    yaw[-1] = np.arctan2(u[-1, 1], u[-1, 0]) if yaw1 is None else yaw1
    return np.column_stack([poly, yaw])
