"""Open travelling-salesman paths on points in the plane (Euclidean), fast and deterministic.

The path starts at a fixed position (the robot) and may end anywhere. Small instances are solved
exactly (Held-Karp); larger ones by greedy-edge construction followed by 2-opt and Or-opt local
search over k-nearest-neighbour candidate lists with don't-look bits -- the classic recipe
(Johnson & McGeoch) that lands within a few per cent of optimal in near-linear time.

The path lives in an array ``tour`` (position -> node) with its inverse ``pos``; node ``K`` is the
start and always sits at position 0, so every move is a handful of segment reversals that never
touch position 0. Moves are evaluated in plain Python over short neighbour lists (the hot loop is
O(k) per city) and applied with numpy slices.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from scipy.spatial import cKDTree

EXACT_MAX = 10  # Held-Karp up to this many points: 2^10 * 10^2 state updates, a few ms
_EPS = 1e-9  # a move must gain more than this (metres) -- guards against float cycling


def open_tour(
    points: np.ndarray,
    start_xy: np.ndarray,
    *,
    time_budget_s: float | None = None,
    n_neighbours: int = 10,
    exact_max: int = EXACT_MAX,
) -> np.ndarray:
    """Order ``(K,)`` of point indices for a short open path that starts at ``start_xy``.

    Deterministic unless ``time_budget_s`` cuts the local search short (then the result depends on
    the machine's speed; it is still a valid order). ``exact_max`` is the largest instance solved
    exactly.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    start = np.asarray(start_xy, dtype=float).reshape(2)
    k = len(pts)
    if k == 0:
        return np.zeros(0, dtype=np.intp)
    if k == 1:
        return np.zeros(1, dtype=np.intp)
    if k <= exact_max:
        return _held_karp(pts, start)
    deadline = None if time_budget_s is None else time.perf_counter() + time_budget_s
    nodes = np.vstack([pts, start])  # node k is the start
    nbrs = _neighbour_lists(nodes, n_neighbours)
    tour = _greedy_edge(nodes, nbrs)
    _LocalSearch(nodes, nbrs, tour).run(deadline)
    return tour[1:].astype(np.intp)


def path_length(points: np.ndarray, start_xy: np.ndarray, order: np.ndarray) -> float:
    """Euclidean length of start -> points[order[0]] -> ... -> points[order[-1]]."""
    seq = np.vstack([np.asarray(start_xy, dtype=float).reshape(1, 2), np.asarray(points)[order]])
    return float(np.sum(np.hypot(*np.diff(seq, axis=0).T)))


# --------------------------------------------------------------------------------------------
# exact solution for tiny instances


def _held_karp(pts: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Exact open path from ``start`` over all points, free end: O(2^K K^2) dynamic programming."""
    k = len(pts)
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))  # (K, K)
    full = 1 << k
    cost = np.full((full, k), np.inf)
    parent = np.full((full, k), -1, dtype=np.intp)
    first = np.hypot(*(pts - start).T)
    for j in range(k):
        cost[1 << j, j] = first[j]
    bits = 1 << np.arange(k)
    for mask in range(1, full):
        row = cost[mask]
        outside = np.flatnonzero((mask & bits) == 0)
        if len(outside) == 0 or not np.isfinite(row).any():
            continue
        # each (mask | n, n) is reached only from this mask, so plain assignment is the minimum
        cand = row[:, None] + d[:, outside]  # (end j, next n)
        best_j = np.argmin(cand, axis=0)
        cost[mask | bits[outside], outside] = cand[best_j, np.arange(len(outside))]
        parent[mask | bits[outside], outside] = best_j
    mask = full - 1
    end = int(np.argmin(cost[mask]))
    order = []
    while end >= 0:
        order.append(end)
        prev = parent[mask, end]
        mask ^= 1 << end
        end = int(prev)
    return np.array(order[::-1], dtype=np.intp)


# --------------------------------------------------------------------------------------------
# construction


def _neighbour_lists(nodes: np.ndarray, n_neighbours: int) -> list[list[int]]:
    """For each node, its ``n_neighbours`` nearest other nodes, nearest first (ties by index)."""
    n = len(nodes)
    kq = min(n_neighbours + 1, n)
    _, idx = cKDTree(nodes).query(nodes, k=kq)
    out = []
    for i, row in enumerate(idx.tolist()):
        out.append([j for j in row if j != i][:n_neighbours])
    return out


def _greedy_edge(nodes: np.ndarray, nbrs: list[list[int]]) -> np.ndarray:
    """Greedy matching on candidate edges (shortest first, degree <= 2, no cycles; the start has
    degree <= 1), then fragments chained by nearest free endpoint. Returns the tour array."""
    n = len(nodes)
    s = n - 1
    pairs = {(min(i, j), max(i, j)) for i, row in enumerate(nbrs) for j in row}
    cand = np.array(sorted(pairs), dtype=np.intp).reshape(-1, 2)
    lens = np.hypot(*(nodes[cand[:, 0]] - nodes[cand[:, 1]]).T)
    cand = cand[np.argsort(lens, kind="stable")]
    cap = [2] * n
    cap[s] = 1
    deg = [0] * n
    adj: list[list[int]] = [[] for _ in range(n)]
    root = list(range(n))

    def find(x: int) -> int:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    for u, v in cand.tolist():
        if deg[u] >= cap[u] or deg[v] >= cap[v]:
            continue
        ru, rv = find(u), find(v)
        if ru == rv:
            continue
        root[ru] = rv
        deg[u] += 1
        deg[v] += 1
        adj[u].append(v)
        adj[v].append(u)

    # Chain the fragments: walk the current one to its end, then jump to the nearest endpoint of
    # an unused fragment. Endpoints are nodes of degree < 2 (degree 0: a single-node fragment).
    endpoint = np.array([deg[i] < cap[i] or deg[i] == 0 for i in range(n)])
    endpoint[s] = False
    used = np.zeros(n, dtype=bool)
    tour = []
    cur, prev = s, -1
    while True:
        # walk the fragment from cur
        while True:
            tour.append(cur)
            used[cur] = True
            nxt = [w for w in adj[cur] if w != prev]
            if not nxt:
                break
            prev, cur = cur, nxt[0]
        free = np.flatnonzero(endpoint & ~used)
        if len(free) == 0:
            break
        dd = np.hypot(*(nodes[free] - nodes[cur]).T)
        prev, cur = -1, int(free[np.argmin(dd)])
    assert len(tour) == n, "greedy construction lost nodes"
    return np.array(tour, dtype=np.intp)


# --------------------------------------------------------------------------------------------
# local search


class _LocalSearch:
    """2-opt and Or-opt (segments of 1-3 nodes, either orientation) on an open path whose first
    node is fixed. Neighbour lists bound the candidate moves; don't-look bits (a FIFO of active
    cities) make later passes touch only the cities near recent changes."""

    def __init__(self, nodes: np.ndarray, nbrs: list[list[int]], tour: np.ndarray) -> None:
        self.x = nodes[:, 0].tolist()
        self.y = nodes[:, 1].tolist()
        self.nbrs = nbrs
        self.tour = tour  # modified in place
        self.pos = np.empty(len(tour), dtype=np.intp)
        self.pos[tour] = np.arange(len(tour))
        self.last = len(tour) - 1

    def d(self, a: int, b: int) -> float:
        return math.hypot(self.x[a] - self.x[b], self.y[a] - self.y[b])

    def reverse(self, i: int, j: int) -> None:
        """Reverse tour positions i..j inclusive (1 <= i <= j)."""
        if j <= i:
            return
        seg = self.tour[i : j + 1][::-1].copy()
        self.tour[i : j + 1] = seg
        self.pos[seg] = np.arange(i, j + 1)

    def run(self, deadline: float | None, max_moves: int | None = None) -> None:
        n = len(self.tour)
        max_moves = 50 * n if max_moves is None else max_moves
        queue = deque(self.tour.tolist())
        active = [True] * n
        moves = 0
        checks = 0
        while queue and moves < max_moves:
            a = queue.popleft()
            active[a] = False
            checks += 1
            if deadline is not None and checks % 256 == 0 and time.perf_counter() > deadline:
                return
            touched = self.try_two_opt(a) or self.try_or_opt(a)
            if touched:
                moves += 1
                for c in touched:
                    if not active[c]:
                        active[c] = True
                        queue.append(c)

    # -- 2-opt ---------------------------------------------------------------------------

    def try_two_opt(self, a: int) -> list[int] | None:
        """First improving 2-opt move whose new edge joins ``a`` to one of its neighbours. Every
        neighbour is tried (no ``d(a, c) < d(a, b)`` cut-off), so a converged search leaves no
        improving move of that kind -- a property the tests check independently."""
        tour, pos, d, last = self.tour, self.pos, self.d, self.last
        i = int(pos[a])
        # successor side: drop (a, b=succ a) and (c, succ c), add (a, c) and (b, succ c)
        if i < last:
            b = int(tour[i + 1])
            dab = d(a, b)
            for c in self.nbrs[a]:
                dac = d(a, c)
                j = int(pos[c])
                if j == last:  # c is the free end: drop (a, b), add (a, c)
                    gain = dab - dac
                    nd = -1
                else:
                    nd = int(tour[j + 1])
                    gain = dab + d(c, nd) - dac - d(b, nd)
                if gain > _EPS and c != b:
                    if j > i:
                        self.reverse(i + 1, j)
                    else:
                        self.reverse(j + 1, i)
                    return [x for x in (a, b, c, nd) if x >= 0]
        # predecessor side: drop (b=pred a, a) and (pred c, c), add (a, c) and (b, pred c)
        if i > 0:
            b = int(tour[i - 1])
            dab = d(a, b)
            for c in self.nbrs[a]:
                dac = d(a, c)
                j = int(pos[c])
                if j == 0 or c == b:
                    continue
                pd = int(tour[j - 1])
                gain = dab + d(c, pd) - dac - d(b, pd)
                if gain > _EPS:
                    if j > i:
                        self.reverse(i, j - 1)
                    else:
                        self.reverse(j, i - 1)
                    return [a, b, c, pd]
        return None

    # -- Or-opt --------------------------------------------------------------------------

    def try_or_opt(self, a: int) -> list[int] | None:
        """Move the segment that starts at ``a`` (length 1-3, forward along the path) next to a
        neighbour of one of its ends, in whichever orientation is shorter."""
        tour, pos, d, last = self.tour, self.pos, self.d, self.last
        i = int(pos[a])
        if i == 0:
            return None
        p = int(tour[i - 1])
        for seg_len in (1, 2, 3):
            e = i + seg_len - 1  # last position of the segment
            if e > last:
                break
            s0, s1 = a, int(tour[e])
            n = int(tour[e + 1]) if e < last else -1
            removed = d(p, s0) + (d(s1, n) - d(p, n) if n >= 0 else 0.0)
            if removed <= _EPS:
                continue
            best = None
            for end in (s0, s1) if s0 != s1 else (s0,):
                for c in self.nbrs[end]:
                    j = int(pos[c])
                    if i <= j <= e:
                        continue
                    # two candidate edges at c: (c, succ c) and (pred c, c); written (u, w), w at
                    # position pos(u) + 1, or w = -1 when u is the free end
                    for pu in (j, j - 1):
                        if pu < 0 or i - 1 <= pu <= e:  # edge (p, s0) or inside/after segment
                            continue
                        u = int(tour[pu])
                        w = int(tour[pu + 1]) if pu < last else -1
                        duw = d(u, w) if w >= 0 else 0.0
                        # orientation "fwd": u - s0 ... s1 - w ; "rev": u - s1 ... s0 - w
                        add_f = d(u, s0) + (d(s1, w) if w >= 0 else 0.0) - duw
                        add_r = d(u, s1) + (d(s0, w) if w >= 0 else 0.0) - duw
                        add, fwd = (add_f, True) if add_f <= add_r else (add_r, False)
                        gain = removed - add
                        if gain > _EPS and (best is None or gain > best[0]):
                            best = (gain, pu, fwd, u, w)
            if best is not None:
                _, pu, fwd, u, w = best
                self._move_segment(i, e, pu, fwd)
                return [x for x in (p, n, s0, s1, u, w) if x >= 0]
        return None

    def _move_segment(self, i: int, e: int, pu: int, fwd: bool) -> None:
        """Move tour[i..e] between positions pu and pu+1 (pu outside [i-1, e]) as three reversals."""
        seg_len = e - i + 1
        if pu > e:  # X B C Y -> X C B Y, C = [e+1, pu]
            self.reverse(i, pu)  # X C^r B^r Y
            c_len = pu - e
            self.reverse(i, i + c_len - 1)  # X C B^r Y
            if fwd:
                self.reverse(i + c_len, pu)
        else:  # X C B Y -> X B C Y, C = [pu+1, i-1]
            self.reverse(pu + 1, e)  # X B^r C^r Y
            self.reverse(pu + 1 + seg_len, e)  # X B^r C Y
            if fwd:
                self.reverse(pu + 1, pu + seg_len)
