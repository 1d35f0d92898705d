"""Dubins-aware local search on the visiting order: relocate (Or-opt) and reverse (2-opt).

The route is a chain of poses joined by shortest Dubins paths, each join priced by the
planner's cost (energy + turn penalty, infinite if it leaves the field). Moves:

* **relocate** a target to the gap between two consecutive poses near one of its
  geometric neighbours, with a fresh pose (centre or pass-by point, a few headings);
* **reverse** the run of poses between two positions. A Dubins path driven backwards is a
  Dubins path between the reversed poses (yaw + pi) with the same geometry, so every join
  inside the run keeps its cost and only the two joins at its ends change.

Candidates come from k-nearest-neighbour lists, each city's moves are priced in one
vectorised call, and a FIFO of active cities (don't-look bits) keeps later passes local.
Headings are re-optimised by the DP afterwards, so moves only need to be good, not final.
The search is bounded by counts (moves made, cities tried), never by a clock: a time budget
would make the plan depend on the machine and on its neighbours' load.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial import cKDTree

from geodesy.angles import wrap_angle
from planner.optimized.headings import FieldGuard, JoinCost, pair_costs

_EPS = 1e-6  # a move must gain more than this (cost units)


def _finite(gain: np.ndarray) -> np.ndarray:
    """Gains with NaN (inf - inf: an inadmissible join replaced by another) as -inf, so
    ``argmax`` finds the best real gain instead of stopping at the first NaN."""
    return np.where(np.isnan(gain), -np.inf, gain)


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = np.asarray(a)[..., :2] - np.asarray(b)[..., :2]
    return np.hypot(d[..., 0], d[..., 1])


class DubinsLocalSearch:
    def __init__(
        self,
        route: np.ndarray,
        order: np.ndarray,
        centres: np.ndarray,
        slack: np.ndarray,
        cost: JoinCost,
        guard: FieldGuard,
        *,
        n_neighbours: int = 8,
        offset_fraction: float = 0.98,
    ) -> None:
        """``route`` (K+1, 3): start pose then one pose per visited target ``order`` (K,)."""
        self.q = np.asarray(route, dtype=float).copy()
        self.order = np.asarray(order, dtype=np.intp).copy()
        self.centres = centres
        self.slack = slack
        self.cost = cost
        self.guard = guard
        self.offset_fraction = offset_fraction
        self.pos = np.full(
            len(centres), -1, dtype=np.intp
        )  # target -> route index (-1: not visited)
        self.pos[self.order] = np.arange(1, len(self.order) + 1)
        pts = centres[self.order]
        kq = min(n_neighbours + 1, len(pts))
        _, idx = cKDTree(pts).query(pts, k=kq)
        idx = np.asarray(idx).reshape(len(pts), kq)
        self.nbrs = {
            int(self.order[i]): [int(self.order[j]) for j in row if j != i]
            for i, row in enumerate(idx)
        }
        self.join = self.price(self.q[:-1], self.q[1:])  # join i: pose i -> pose i+1

    def price(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
        q_from, q_to = np.broadcast_arrays(np.asarray(q_from, float), np.asarray(q_to, float))
        if q_from.ndim == 1:
            return self.price(q_from[None], q_to[None])[0]
        c_from = self.guard.clearance(q_from[..., :2].reshape(-1, 2)).reshape(q_from.shape[:-1])
        c_to = self.guard.clearance(q_to[..., :2].reshape(-1, 2)).reshape(q_to.shape[:-1])
        return pair_costs(q_from, q_to, c_from, c_to, self.cost, self.guard)

    def total(self) -> float:
        return float(self.join.sum())

    # -- moves -------------------------------------------------------------------------------

    def _insert_poses(self, t: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(G, P, 3) candidate poses for target t between poses a (G, 3) and b (G, 3)."""
        c = self.centres[t]
        chord = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])
        yaws = np.stack([chord, a[:, 2], b[:, 2]], axis=1)  # (G, 3)
        n = np.stack([-np.sin(chord), np.cos(chord)], axis=1) * (
            self.offset_fraction * self.slack[t]
        )
        pts = np.stack([np.broadcast_to(c, n.shape), c + n, c - n], axis=1)  # (G, 3, 2)
        g = len(a)
        out = np.empty((g, 3, 3, 3))
        out[..., :2] = pts[:, :, None, :]
        out[..., 2] = yaws[:, None, :]
        return out.reshape(g, 9, 3)

    def try_move(self, t: int) -> list[int] | None:
        """Best improving relocate or reverse involving target t; applied. Returns the targets
        whose surroundings changed, or None. All candidate joins are priced in one call."""
        q, pos, last = self.q, self.pos, len(self.q) - 1
        i = int(pos[t])
        if i <= 0:
            return None
        has_next = i < last
        src: list[np.ndarray] = []
        dst: list[np.ndarray] = []

        # relocate: gaps next to t's geometric neighbours (gap g joins pose g and g + 1)
        gaps = set()
        rev = set()
        for u in self.nbrs[t]:
            j = int(pos[u])
            if j <= 0:
                continue
            gaps.update(g for g in (j - 1, j) if g not in (i - 1, i))
            # reverse a..b (joins a-1 -> rev(b), rev(a) -> b+1) to make t and u consecutive
            if j > i:
                rev.update(((i + 1, j), (i, j - 1)))
            elif j < i:
                rev.update(((j, i - 1), (j + 1, i)))
        inner = np.array(sorted(g for g in gaps if g < last), dtype=np.intp)
        append = last in gaps
        rv = np.array(sorted((a, b) for a, b in rev if 1 <= a < b), dtype=np.intp).reshape(-1, 2)
        # Euclidean lower bounds on the new joins (a join costs at least its chord, and a
        # pass-by point is at most the slack from the centre): skip hopeless candidates.
        c_t, s_t = self.centres[t], self.offset_fraction * self.slack[t]
        removed_ub = self.join[i - 1] + (
            self.join[i] - _dist(q[i - 1], q[i + 1]) if has_next else 0.0
        )
        if len(inner):
            lb = _dist(q[inner], c_t) + _dist(c_t, q[inner + 1]) - 2.0 * s_t - self.join[inner]
            inner = inner[removed_ub - lb > _EPS]
        if append:
            append = removed_ub - (_dist(q[last], c_t) - s_t) > _EPS
        if len(rv):
            ra, rb = rv[:, 0], rv[:, 1]
            has_out = rb < last
            nxt = np.minimum(rb + 1, last)
            old = self.join[ra - 1] + np.where(has_out, self.join[np.minimum(rb, last - 1)], 0.0)
            lb = _dist(q[ra - 1], q[rb]) + np.where(has_out, _dist(q[ra], q[nxt]), 0.0)
            rv = rv[old - lb > _EPS]
        if not (len(inner) or append or len(rv)):
            return None
        if has_next:
            src.append(q[i - 1][None])
            dst.append(q[i + 1][None])
        if len(inner):
            a, b = q[inner], q[inner + 1]
            cand = self._insert_poses(t, a, b)  # (G, 9, 3)
            src += [np.repeat(a, 9, axis=0), cand.reshape(-1, 3)]
            dst += [cand.reshape(-1, 3), np.repeat(b, 9, axis=0)]
        if append:
            towards = np.array([[self.centres[t][0], self.centres[t][1], 0.0]])
            app = self._insert_poses(t, q[last][None], towards)[0]
            src.append(np.repeat(q[last][None], 9, axis=0))
            dst.append(app)
        if len(rv):
            ra, rb = rv[:, 0], rv[:, 1]
            flip_a, flip_b = q[ra].copy(), q[rb].copy()
            flip_a[:, 2] += np.pi
            flip_b[:, 2] += np.pi
            nxt = q[np.minimum(rb + 1, last)]
            src += [q[ra - 1], flip_a]
            dst += [flip_b, nxt]
        if not src:
            return None
        price = self.price(np.concatenate(src), np.concatenate(dst))

        best_gain, best = _EPS, None
        k = 0
        if has_next:
            bridge = float(price[0])
            removed = self.join[i - 1] + self.join[i] - bridge
            k = 1
        else:
            bridge = None
            removed = self.join[i - 1]
        if len(inner):
            n = 9 * len(inner)
            add = price[k : k + n] + price[k + n : k + 2 * n]
            k += 2 * n
            with np.errstate(invalid="ignore"):  # inf - inf where a join is inadmissible
                gain = _finite(removed - (add - np.repeat(self.join[inner], 9)))
            h = int(np.argmax(gain))
            if gain[h] > best_gain:
                best_gain, best = (
                    float(gain[h]),
                    ("relocate", int(inner[h // 9]), cand[h // 9, h % 9]),
                )
        if append:
            with np.errstate(invalid="ignore"):  # inf - inf where a join is inadmissible
                gain = _finite(removed - price[k : k + 9])
            k += 9
            h = int(np.argmax(gain))
            if gain[h] > best_gain:
                best_gain, best = float(gain[h]), ("relocate", last, app[h])
        if len(rv):
            m = len(rv)
            new_in, new_out = price[k : k + m], price[k + m : k + 2 * m]
            has_out = rb < last
            new_out = np.where(has_out, new_out, 0.0)
            old = self.join[ra - 1] + np.where(has_out, self.join[np.minimum(rb, last - 1)], 0.0)
            with np.errstate(invalid="ignore"):  # inf - inf where a join is inadmissible
                gain = _finite(old - new_in - new_out)
            h = int(np.argmax(gain))
            if gain[h] > best_gain:
                best_gain, best = (
                    float(gain[h]),
                    ("reverse", h, (float(new_in[h]), float(new_out[h]))),
                )
        if best is None:
            return None
        if best[0] == "relocate":
            _, g, pose = best
            self._relocate(i, g, pose, bridge)
            return [t, *self._around(i), *self._around(g)]
        _, h, (cin, cout) = best
        ia, ib = int(ra[h]), int(rb[h])
        self._reverse(ia, ib, cin, cout)
        return [t, *self._around(ia), *self._around(ib)]

    def _around(self, idx: int) -> list[int]:
        lo, hi = max(idx - 1, 1), min(idx + 2, len(self.q) - 1)
        return [int(x) for x in self.order[lo - 1 : hi]]

    def _relocate(self, i: int, g: int, pose: np.ndarray, bridge: float | None) -> None:
        """Move route pose i into gap g (between poses g and g + 1 of the current route)."""
        t = int(self.order[i - 1])
        q = np.delete(self.q, i, axis=0)
        order = np.delete(self.order, i - 1)
        if bridge is not None:
            join = np.delete(self.join, i)
            join[i - 1] = bridge
        else:  # t was the last pose: its arriving join goes
            join = self.join[:-1].copy()
        g2 = g if g < i else g - 1  # gap index after the removal
        q = np.insert(q, g2 + 1, pose, axis=0)
        order = np.insert(order, g2, t)
        new = self.price(q[g2], q[g2 + 1])
        if g2 + 2 < len(q):
            nxt = self.price(q[g2 + 1], q[g2 + 2])
            join = np.concatenate([join[:g2], [new, nxt], join[g2 + 1 :]])
        else:
            join = np.concatenate([join[:g2], [new]])
        self.q, self.order, self.join = q, order, join
        lo, hi = min(i, g2 + 1), max(i, g2 + 1)
        self.pos[order[lo - 1 : hi]] = np.arange(lo, hi + 1)

    def _reverse(self, ia: int, ib: int, cost_in: float, cost_out: float) -> None:
        """Reverse route poses ia..ib (yaw + pi); only the joins at the two ends change."""
        last = len(self.q) - 1
        seg = self.q[ia : ib + 1][::-1].copy()
        seg[:, 2] = wrap_angle(seg[:, 2] + np.pi)
        self.q[ia : ib + 1] = seg
        self.order[ia - 1 : ib] = self.order[ia - 1 : ib][::-1].copy()
        self.join[ia:ib] = self.join[ia:ib][::-1].copy()
        self.join[ia - 1] = cost_in
        if ib < last:
            self.join[ib] = cost_out
        self.pos[self.order[ia - 1 : ib]] = np.arange(ia, ib + 1)

    def run(self, max_tries: int | None = None, max_moves: int | None = None) -> int:
        """Improve until no city's moves gain, or a budget is spent; return the moves made.

        ``max_tries`` caps how many cities are tried (default 6 per city; a search on the
        thesis datasets settles after 1-3), ``max_moves`` the moves made (default 20 per city).
        """
        n = len(self.order)
        max_moves = 20 * n if max_moves is None else max_moves
        max_tries = 6 * n if max_tries is None else max_tries
        queue = deque(int(t) for t in self.order)
        active = set(queue)
        moves = tries = 0
        while queue and moves < max_moves and tries < max_tries:
            tries += 1
            t = queue.popleft()
            active.discard(t)
            touched = self.try_move(t)
            if touched:
                moves += 1
                for c in touched:
                    if c not in active:
                        active.add(c)
                        queue.append(c)
        return moves
