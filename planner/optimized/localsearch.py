"""Dubins-aware local search on the visiting order: relocate (Or-opt) and reverse (2-opt).

The route is a chain of poses joined by shortest Dubins paths, each join priced by the
planner's cost (energy + turn penalty, infinite if it leaves the field). Moves:

* **relocate** a target to the gap between two consecutive poses near one of its
  geometric neighbours, with a fresh pose (centre or pass-by point, a few headings);
* **reverse** the run of poses between two positions. A Dubins path driven backwards is a
  Dubins path between the reversed poses (yaw + pi) with the same geometry, so every join
  inside the run keeps its cost and only the two joins at its ends change;
* **move a chain** (Or-opt) of 2 .. ``max_chain`` consecutive poses, as they are or driven
  the other way, to a gap near the chain's first or last target: three joins change (the
  bridge where it was, and its two ends where it goes). Tried on a city only when neither
  move above gains, so it finds what single moves cannot (a pair that belongs elsewhere
  together) without repeating their work.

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
# A chain goes next to one of the nearest few neighbours of its ends only: the dense
# surveys' 40-long lists would make a chain move 5 x dearer for little more.
_CHAIN_NEIGHBOURS = 8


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
        max_chain: int = 0,
    ) -> None:
        """``route`` (K+1, 3): start pose then one pose per visited target ``order`` (K,)."""
        self.q = np.asarray(route, dtype=float).copy()
        self.order = np.asarray(order, dtype=np.intp).copy()
        self.centres = centres
        self.slack = slack
        self.cost = cost
        self.guard = guard
        self.offset_fraction = offset_fraction
        self.max_chain = max_chain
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

    def try_chain(self, t: int) -> list[int] | None:
        """Best improving move of a chain of 2 .. max_chain poses starting or ending at target
        t to a gap near either end of the chain, in either direction; applied. Returns the
        targets whose surroundings changed, or None."""
        q, pos, last = self.q, self.pos, len(self.q) - 1
        i0 = int(pos[t])
        if i0 <= 0 or self.max_chain < 2:
            return None
        chains = sorted(
            {
                (a, a + n - 1)
                for n in range(2, self.max_chain + 1)
                for a in (i0, i0 - n + 1)
                if a >= 1 and a + n - 1 <= last
            }
        )
        cands: list[tuple[int, int, int]] = []  # (chain start, chain end, gap)
        for a, e in chains:
            gaps = set()
            for end in (int(self.order[a - 1]), int(self.order[e - 1])):
                for u in self.nbrs[end][:_CHAIN_NEIGHBOURS]:
                    j = int(pos[u])
                    if j > 0:
                        gaps.update((j - 1, j))
            if e == last:
                gaps.discard(last)  # the chain is already at the end
            cands += [(a, e, g) for g in sorted(gaps) if g < a - 1 or g > e]
        if not cands:
            return None
        c = np.array(cands, dtype=np.intp)
        a, e, g = c[:, 0], c[:, 1], c[:, 2]
        has_out = e < last
        nxt = np.minimum(e + 1, last)
        gap_end = g < last
        g_next = np.minimum(g + 1, last)
        old_gap = np.where(gap_end, self.join[np.minimum(g, last - 1)], 0.0)
        removed = self.join[a - 1] + np.where(has_out, self.join[np.minimum(e, last - 1)], 0.0)
        # Euclidean lower bound of the new joins; the bridge is at least its chord
        bridge_lb = np.where(has_out, _dist(q[a - 1], q[nxt]), 0.0)
        fwd_lb = _dist(q[g], q[a]) + np.where(gap_end, _dist(q[e], q[g_next]), 0.0)
        rev_lb = _dist(q[g], q[e]) + np.where(gap_end, _dist(q[a], q[g_next]), 0.0)
        keep = removed + old_gap - bridge_lb - np.minimum(fwd_lb, rev_lb) > _EPS
        if not keep.any():
            return None
        a, e, g, has_out, nxt = a[keep], e[keep], g[keep], has_out[keep], nxt[keep]
        gap_end, g_next, old_gap, removed = (
            gap_end[keep],
            g_next[keep],
            old_gap[keep],
            removed[keep],
        )
        m = len(a)
        head, tail = q[a], q[e]
        flip_head, flip_tail = head.copy(), tail.copy()
        flip_head[:, 2] += np.pi
        flip_tail[:, 2] += np.pi
        src = np.concatenate([q[a - 1], q[g], tail, q[g], flip_head])
        dst = np.concatenate([q[nxt], head, q[g_next], flip_tail, q[g_next]])
        price = self.price(src, dst)
        bridge = np.where(has_out, price[:m], 0.0)
        fwd = price[m : 2 * m] + np.where(gap_end, price[2 * m : 3 * m], 0.0)
        rev = price[3 * m : 4 * m] + np.where(gap_end, price[4 * m : 5 * m], 0.0)
        with np.errstate(invalid="ignore"):  # inf - inf where a join is inadmissible
            gain_f = _finite(removed + old_gap - bridge - fwd)
            gain_r = _finite(removed + old_gap - bridge - rev)
        both = np.concatenate([gain_f, gain_r])
        h = int(np.argmax(both))
        if both[h] <= _EPS:
            return None
        flip = h >= m
        k = h - m if flip else h
        if flip:
            cin, cout = float(price[3 * m + k]), float(price[4 * m + k])
        else:
            cin, cout = float(price[m + k]), float(price[2 * m + k])
        ia, ie, ig = int(a[k]), int(e[k]), int(g[k])
        touched = {int(x) for x in self.order[ia - 1 : ie]}
        for idx in (ia - 1, ie + 1, ig, ig + 1):
            if 1 <= idx <= last:
                touched.add(int(self.order[idx - 1]))
        self._move_chain(ia, ie, ig, flip, float(bridge[k]), cin, cout)
        return sorted(touched)

    def _move_chain(
        self, a: int, e: int, g: int, flip: bool, bridge: float, cin: float, cout: float
    ) -> None:
        """Move route poses a..e into gap g (between poses g and g + 1, g outside a - 1..e),
        reversed if ``flip``; the three changed joins are given, the rest are kept."""
        last = len(self.q) - 1
        chain = np.arange(a, e + 1)
        inner = self.join[a:e]
        if flip:
            chain, inner = chain[::-1], inner[::-1]
        has_out = e < last
        out_join = [cout] if g < last else []
        bridge_join = [bridge] if has_out else []
        if g < a - 1:
            idx = np.concatenate(
                [np.arange(0, g + 1), chain, np.arange(g + 1, a), np.arange(e + 1, last + 1)]
            )
            join = np.concatenate(
                [
                    self.join[:g],
                    [cin],
                    inner,
                    out_join,
                    self.join[g + 1 : a - 1],
                    bridge_join,
                    self.join[e + 1 :],
                ]
            )
        else:
            idx = np.concatenate(
                [np.arange(0, a), np.arange(e + 1, g + 1), chain, np.arange(g + 1, last + 1)]
            )
            join = np.concatenate(
                [
                    self.join[: a - 1],
                    bridge_join,
                    self.join[e + 1 : g],
                    [cin],
                    inner,
                    out_join,
                    self.join[g + 1 :],
                ]
            )
        q = self.q[idx]
        if flip:
            sel = np.zeros(len(idx), dtype=bool)
            sel[np.isin(idx, chain)] = True
            q[sel, 2] = wrap_angle(q[sel, 2] + np.pi)
        self.q, self.join = q, join
        self.order = self.order[idx[1:] - 1]
        self.pos[self.order] = np.arange(1, len(self.order) + 1)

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
            if not touched and self.max_chain >= 2:
                touched = self.try_chain(t)
            if touched:
                moves += 1
                for c in touched:
                    if c not in active:
                        active.add(c)
                        queue.append(c)
        return moves
