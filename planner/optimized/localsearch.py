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
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
from scipy.spatial import cKDTree

from planner.dubins import wrap_angle
from planner.optimized.headings import FieldGuard, JoinCost, _pair_costs

_EPS = 1e-6  # a move must gain more than this (cost units)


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
        self.pos = np.full(len(centres), -1, dtype=np.intp)  # target -> route index (0: none)
        self.pos[self.order] = np.arange(1, len(self.order) + 1)
        pts = centres[self.order]
        kq = min(n_neighbours + 1, len(pts))
        _, idx = cKDTree(pts).query(pts, k=kq)
        idx = np.asarray(idx).reshape(len(pts), kq)
        self.nbrs = {int(self.order[i]): [int(self.order[j]) for j in row if j != i]
                     for i, row in enumerate(idx)}
        self.join = self.price(self.q[:-1], self.q[1:])  # join i: pose i -> pose i+1

    def price(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
        q_from, q_to = np.broadcast_arrays(np.asarray(q_from, float), np.asarray(q_to, float))
        if q_from.ndim == 1:
            return self.price(q_from[None], q_to[None])[0]
        c_from = self.guard.clearance(q_from[..., :2].reshape(-1, 2)).reshape(q_from.shape[:-1])
        c_to = self.guard.clearance(q_to[..., :2].reshape(-1, 2)).reshape(q_to.shape[:-1])
        return _pair_costs(q_from, q_to, c_from, c_to, self.cost, self.guard)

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

    def try_relocate(self, t: int) -> list[int] | None:
        q, pos, last = self.q, self.pos, len(self.q) - 1
        i = int(pos[t])
        if i <= 0:
            return None
        has_next = i < last
        # gain of removing t: joins i-1 and i replaced by (i-1 -> i+1)
        if has_next:
            bridge = float(self.price(q[i - 1], q[i + 1]))
            removed = self.join[i - 1] + self.join[i] - bridge
        else:
            bridge = 0.0
            removed = self.join[i - 1]
        if not removed > _EPS:
            return None
        gaps = set()
        for u in self.nbrs[t]:
            j = int(pos[u])
            if j <= 0:
                continue
            for g in (j - 1, j):  # gap g: between pose g and pose g + 1 (g = last: append)
                if g not in (i - 1, i):
                    gaps.add(g)
        if not gaps:
            return None
        gaps_arr = np.array(sorted(gaps), dtype=np.intp)
        inner = gaps_arr[gaps_arr < last]
        best = (_EPS, -1, None)
        if len(inner):
            a, b = q[inner], q[inner + 1]
            cand = self._insert_poses(t, a, b)  # (G, 9, 3)
            add = self.price(a[:, None, :], cand) + self.price(cand, b[:, None, :])
            add = add - self.join[inner][:, None]
            gain = removed - add
            g, h = np.unravel_index(int(np.argmin(-gain)), gain.shape)
            if gain[g, h] > best[0]:
                best = (float(gain[g, h]), int(inner[g]), cand[g, h])
        if last in gaps:  # append after the current end
            a = q[last][None, :]
            towards = np.array([[self.centres[t][0], self.centres[t][1], 0.0]])
            cand = self._insert_poses(t, a, towards)[0]
            add = self.price(a, cand)
            gain = removed - add
            h = int(np.argmax(gain))
            if gain[h] > best[0]:
                best = (float(gain[h]), last, cand[h])
        if best[1] < 0:
            return None
        _, g, pose = best
        self._relocate(i, g, pose, bridge if has_next else None)
        return [t, *self._around(i), *self._around(g)]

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

    def try_reverse(self, t: int) -> list[int] | None:
        """Reverse route poses i..j (t at i, or t at j) if the two new end joins are cheaper."""
        q, pos, last = self.q, self.pos, len(self.q) - 1
        i = int(pos[t])
        if i <= 0:
            return None
        cands = []
        for u in self.nbrs[t]:
            j = int(pos[u])
            if j <= 0 or j == i:
                continue
            # make t and u consecutive: reversing a..b joins a-1 -> rev(b) and rev(a) -> b+1
            if j > i:
                cands += [(i + 1, j), (i, j - 1)]  # t, rev(u ...)  /  rev(... t), u
            else:
                cands += [(j, i - 1), (j + 1, i)]  # rev(... u), t  /  u, rev(t ...)
        cands = [(a, b) for a, b in cands if 1 <= a < b]
        if not cands:
            return None
        a = np.array([c[0] for c in cands])
        b = np.array([c[1] for c in cands])
        rev_a = q[a].copy()
        rev_a[:, 2] += np.pi
        rev_b = q[b].copy()
        rev_b[:, 2] += np.pi
        new_in = self.price(q[a - 1], rev_b)
        has_out = b < last
        out_to = q[np.minimum(b + 1, last)]
        new_out = np.where(has_out, self.price(rev_a, out_to), 0.0)
        old = self.join[a - 1] + np.where(has_out, self.join[np.minimum(b, last - 1)], 0.0)
        gain = old - new_in - new_out
        k = int(np.argmax(gain))
        if not gain[k] > _EPS:
            return None
        ia, ib = int(a[k]), int(b[k])
        seg = self.q[ia : ib + 1][::-1].copy()
        seg[:, 2] = wrap_angle(seg[:, 2] + np.pi)
        self.q[ia : ib + 1] = seg
        self.order[ia - 1 : ib] = self.order[ia - 1 : ib][::-1].copy()
        self.join[ia : ib] = self.join[ia : ib][::-1].copy()
        self.join[ia - 1] = new_in[k]
        if ib < last:
            self.join[ib] = new_out[k]
        self.pos[self.order[ia - 1 : ib]] = np.arange(ia, ib + 1)
        return [t, *self._around(ia), *self._around(ib)]

    def run(self, deadline: float | None = None, max_moves: int | None = None) -> int:
        n = len(self.order)
        max_moves = 20 * n if max_moves is None else max_moves
        queue = deque(int(t) for t in self.order)
        active = set(queue)
        moves = 0
        while queue and moves < max_moves:
            if deadline is not None and time.perf_counter() > deadline:
                break
            t = queue.popleft()
            active.discard(t)
            touched = self.try_reverse(t) or self.try_relocate(t)
            if touched:
                moves += 1
                for c in touched:
                    if c not in active:
                        active.add(c)
                        queue.append(c)
        return moves
