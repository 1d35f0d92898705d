"""Pose choice along a fixed visiting order: a Viterbi DP over candidate poses per target.

Each target offers a set of candidate poses (pass-by points inside its slack disk, times
headings). The DP picks one pose per target minimising the summed join cost from the fixed
start pose, where a join is the shortest Dubins path and its cost is

    length + curved_weight * arc length + turn_penalty * (arcs turning >= turn_min),

so with ``curved_weight = 3`` the DP minimises the actual-geometry energy (straight + 4 x
curved) plus a price per sharp turn. Joins that would leave the field are forbidden
(infinite cost): a cheap sufficient test clears almost all of them (a join of length L from
p to q stays within L of p and q combined, so ``d(p) + d(q) >= L`` with d the distance to
the field boundary proves it inside) and only the rest are sampled and tested exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import shapely.geometry.polygon
from shapely.geometry import Polygon

from planner import dubins
from planner.optimized.joincost import dubins_price

_PAIRS_PER_CHUNK = 1 << 18  # Dubins evaluations per vectorised call
_FIELD_STEP_M = 0.2  # sampling step of the exact field test (sagitta 2.5 mm at R = 2 m)
_FIELD_SHRINK_M = 0.01  # the exact test uses the field shrunk by this (covers the sagitta)
_KAPPA = np.array(  # signed curvature (units of 1/R) of the pieces of each word, dubins.WORDS
    [[1, 0, 1], [1, 0, -1], [-1, 0, 1], [-1, 0, -1], [-1, 1, -1], [1, -1, 1]], dtype=float
)


@dataclass(frozen=True)
class JoinCost:
    radius: float
    curved_weight: float = 3.0
    turn_penalty: float = 0.0
    turn_min_rad: float = np.radians(15.0)

    def of(self, q0: np.ndarray, q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(cost, length) of the shortest Dubins join of each pair (broadcast)."""
        return dubins_price(
            q0, q1, self.radius, self.curved_weight, self.turn_penalty, self.turn_min_rad
        )


class FieldGuard:
    """Tells which Dubins joins leave the field polygon."""

    def __init__(self, field: Polygon | None) -> None:
        self.field = field
        if field is not None:
            self.boundary = field.exterior
            self.inner = field.buffer(-_FIELD_SHRINK_M)
            self.convex = field.convex_hull.area <= field.area * (1.0 + 1e-9)
            if self.convex:  # inside a convex polygon: distance to the nearest edge line
                ring = np.asarray(shapely.get_coordinates(shapely.geometry.polygon.orient(field)))
                e = np.diff(ring, axis=0)
                keep = np.hypot(e[:, 0], e[:, 1]) > 0
                e, p0 = e[keep], ring[:-1][keep]
                n = np.column_stack([e[:, 1], -e[:, 0]]) / np.hypot(e[:, 0], e[:, 1])[:, None]
                self._normals = n  # outward (counter-clockwise ring)
                self._offsets = np.einsum("ij,ij->i", n, p0)
            shapely.prepare(self.inner)

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance of points to the field boundary (inf without a field; 0 outside)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.field is None:
            return np.full(len(xy), np.inf)
        if self.convex:
            return np.maximum((self._offsets[None, :] - xy @ self._normals.T).min(axis=1), 0.0)
        pts = shapely.points(xy)
        d = shapely.distance(self.boundary, pts)
        return np.where(shapely.contains(self.field, pts), d, 0.0)

    def leaves(self, q0: np.ndarray, sol: dubins.DubinsSolution, radius: float) -> np.ndarray:
        """Exact test for flat arrays of joins starting at q0 (N, 3).

        Piece by piece: an arc whose centre is at least R inside the field is inside, a
        straight whose end clearances add up to its length is inside; only the pieces left
        undecided are sampled and tested point by point.
        """
        n = len(q0)
        out = np.zeros(n, dtype=bool)
        if self.field is None or n == 0:
            return out
        kappa = _KAPPA[sol.word] / radius  # (N, 3)
        seg = sol.segments
        starts = [np.asarray(q0, dtype=float)]
        for j in range(3):
            starts.append(dubins.advance(starts[j], kappa[:, j], seg[:, j]))
        todo_pose, todo_k, todo_s, todo_owner = [], [], [], []
        for j in range(3):
            p, k, s = starts[j], kappa[:, j], seg[:, j]
            live = s > 1e-12
            arc = live & (k != 0.0)
            straight = live & (k == 0.0)
            undecided = np.zeros(n, dtype=bool)
            if arc.any():
                i = np.flatnonzero(arc)
                inv = 1.0 / k[i]
                centre = p[i, :2] + inv[:, None] * np.column_stack(
                    [-np.sin(p[i, 2]), np.cos(p[i, 2])]
                )
                undecided[i] = self.clearance(centre) < radius
            if straight.any():
                i = np.flatnonzero(straight)
                c = self.clearance(np.vstack([p[i, :2], starts[j + 1][i, :2]]))
                c0, c1 = c[: len(i)], c[len(i) :]
                if self.convex:  # a chord between two inside points stays inside
                    out[i] |= (c0 <= 0.0) | (c1 <= 0.0)
                else:
                    undecided[i] = c0 + c1 < s[i]
            if undecided.any():
                i = np.flatnonzero(undecided)
                todo_pose.append(p[i])
                todo_k.append(k[i])
                todo_s.append(s[i])
                todo_owner.append(i)
        if not todo_pose:
            return out
        p = np.concatenate(todo_pose)
        k = np.concatenate(todo_k)
        s = np.concatenate(todo_s)
        owner = np.concatenate(todo_owner)
        counts = np.ceil(s / _FIELD_STEP_M).astype(np.int64) + 1
        rep = np.repeat(np.arange(len(s)), counts)
        first = np.cumsum(counts) - counts
        frac = (np.arange(len(rep)) - first[rep]) / (counts[rep] - 1)
        pts = dubins.advance(p[rep], k[rep], s[rep] * frac)
        bad = ~shapely.contains_xy(self.inner, pts[:, 0], pts[:, 1])
        hit = np.add.reduceat(bad.astype(np.int64), first) > 0
        out[owner[hit]] = True
        return out


def pair_costs(
    q_from: np.ndarray,
    q_to: np.ndarray,
    c_from: np.ndarray,
    c_to: np.ndarray,
    cost: JoinCost,
    guard: FieldGuard,
) -> np.ndarray:
    """(..., C, D) join costs from q_from (..., C, 1, 3) to q_to (..., 1, D, 3); inf if the
    join leaves the field. c_* are the candidates' boundary clearances, same leading shape."""
    val, length = cost.of(q_from, q_to)
    if guard.field is not None:
        suspect = c_from + c_to < length
        if suspect.any():
            qf = np.broadcast_to(q_from, val.shape + (3,))[suspect]
            qt = np.broadcast_to(q_to, val.shape + (3,))[suspect]
            out = guard.leaves(qf, dubins.shortest(qf, qt, cost.radius), cost.radius)
            sub_val = val[suspect]
            sub_val[out] = np.inf
            val[suspect] = sub_val
    return val


def choose_poses(
    start: np.ndarray,
    cand: np.ndarray,
    valid: np.ndarray,
    cost: JoinCost,
    guard: FieldGuard,
) -> tuple[np.ndarray, float]:
    """Pick one candidate pose per layer minimising the summed join cost from ``start``.

    ``cand`` is (K, C, 3) candidate poses per ordered target, ``valid`` (K, C) marks the
    real ones (layers may have fewer). Returns the chosen poses (K, 3) and the total cost
    (inf if every choice leaves the field).
    """
    k, c, _ = cand.shape
    if k == 0:
        return np.zeros((0, 3)), 0.0
    clear = guard.clearance(cand[..., :2].reshape(-1, 2)).reshape(k, c)
    c0 = guard.clearance(start[None, :2])[0]
    acc = pair_costs(start[None, :], cand[0], np.full(c, c0), clear[0], cost, guard)
    acc = np.where(valid[0], acc, np.inf)
    back = np.zeros((k, c), dtype=np.intp)
    rows = max(1, _PAIRS_PER_CHUNK // (c * c))
    for lo in range(0, k - 1, rows):
        hi = min(lo + rows, k - 1)
        trans = pair_costs(
            cand[lo:hi, :, None, :],
            cand[lo + 1 : hi + 1, None, :, :],
            clear[lo:hi, :, None],
            clear[lo + 1 : hi + 1, None, :],
            cost,
            guard,
        )
        trans = np.where(valid[lo + 1 : hi + 1, None, :], trans, np.inf)
        for i in range(hi - lo):
            total = acc[:, None] + trans[i]
            b = np.argmin(total, axis=0)
            back[lo + i + 1] = b
            acc = total[b, np.arange(c)]
    choice = np.empty(k, dtype=np.intp)
    choice[-1] = int(np.argmin(acc))
    best = float(acc[choice[-1]])
    for i in range(k - 1, 0, -1):
        choice[i - 1] = back[i, choice[i]]
    return cand[np.arange(k), choice], best
