"""Weeds -> targets: merge weeds whose coverage disks share a point into one target.

The thesis merges overlapping weed regions into the centroid of the overlap chain. A chain
of overlaps (A touches B touches C ...) can put that centroid farther than r_j from a member,
so a path through the centroid misses the weed. Here every target comes with a proof of
coverage instead: for each member j of target k,

    |xy[k] - weed_xy[j]| + radius[k] <= r_j,    radius[k] >= 0,

so any path point within ``radius[k]`` (the slack) of the target is within r_j of every member.

Algorithm (deterministic; O(N log N) plus work linear in the neighbours of each seed):

1. Overlap graph of the r-disks with a k-d tree (``query_pairs``). Weeds without a neighbour
   become their own target (slack r_j); this is the bulk of sparse fields and is vectorised.
2. The rest are visited in a west-to-east sweep (x, then y). Each unassigned
   seed s tries a handful of centre candidates (s itself, the best point of s and each
   unassigned neighbour, centroids of s and its nearest neighbours); the candidate covering
   the most unassigned neighbours (ties: largest slack) takes them. Any point covering s
   covers only weeds whose disks overlap s's, so the neighbour list suffices.
3. Each merged group's centre is moved to the point maximising min_j (r_j - |c - w_j|), an
   additively weighted 1-centre problem (convex, LP-type of dimension 3): exact by
   enumerating all 1-, 2- and 3-constraint bases for groups up to ``_EXACT_MAX`` members,
   otherwise a farthest-ball (Badoiu-Clarkson) iteration. A move is kept only where it does
   not reduce the slack, so correctness never depends on the optimiser.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
from scipy.spatial import cKDTree

from planner.types import Targets, Weeds

# Slack given away on merged targets so that |c - w| + slack <= r survives float rounding
# of the distance (the checker may compute it differently, e.g. hypot vs norm).
_GUARD_M = 1e-9
_EXACT_MAX = 12  # largest group solved by exhaustive basis enumeration
_CHUNK = 2_000_000  # bound on candidate x member elements evaluated at once
_BC_ITERATIONS = 200


def make_targets(
    weeds: Weeds, mask: np.ndarray | None = None, *, min_slack_m: float = 0.0
) -> Targets:
    """Group the weeds selected by ``mask`` (default: r_j > 0) into coverage targets.

    ``min_slack_m`` is the least slack a merged target may keep; a larger value leaves the
    path more tolerance but merges fewer weeds. Isolated weeds keep their own r_j.
    Every selected weed is a member of exactly one target; targets are ordered by their
    smallest member index and members are sorted.
    """
    xy_all = np.asarray(weeds.xy, dtype=float).reshape(-1, 2)
    r_all = np.asarray(weeds.radius, dtype=float).reshape(-1)
    if len(r_all) != len(xy_all):
        raise ValueError(f"{len(xy_all)} weed positions but {len(r_all)} radii")
    if mask is None:
        mask = r_all > 0
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    if mask.shape != r_all.shape:
        raise ValueError(f"mask has {mask.size} entries for {r_all.size} weeds")
    if not (min_slack_m >= 0 and np.isfinite(min_slack_m)):
        raise ValueError(f"min_slack_m must be a finite value >= 0, got {min_slack_m!r}")
    idx = np.flatnonzero(mask)
    xy, r = xy_all[idx], r_all[idx]
    area = weeds.area_mask[idx]
    if area.any():
        shown = ", ".join(weeds.ids[i] for i in idx[area][:5]) + (" ..." if area.sum() > 5 else "")
        raise ValueError(
            f"{int(area.sum())} selected weed(s) are area targets ({shown}): their fix is too "
            "uncertain for one tool pass, and a planner plans point weeds only; plan them "
            "with planner.pipeline.run_planner (it sweeps their regions, planner.areas) or "
            "set robot.area_confidence = 0 (then they are listed unreachable)"
        )
    if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(r))):
        raise ValueError("selected weeds must have finite positions and radii")
    if np.any(r < 0):
        raise ValueError("selected weeds must have r_j >= 0 (negative radii are unreachable)")
    if len(idx) == 0:
        return Targets(xy=np.zeros((0, 2)), radius=np.zeros(0), members=())

    centre, slack, group = _greedy_groups(xy, r, min_slack_m + _GUARD_M)
    centre, slack = _refine(xy, r, centre, slack, group)

    # Order targets by smallest member (group ids are assigned in seed order).
    n_groups = len(centre)
    first = np.full(n_groups, len(idx))
    np.minimum.at(first, group, np.arange(len(idx)))
    order = np.argsort(first, kind="stable")
    rank = np.empty(n_groups, dtype=int)
    rank[order] = np.arange(n_groups)
    g = rank[group]
    by_group = np.argsort(g, kind="stable")  # members ascending within each group
    bounds = np.searchsorted(g[by_group], np.arange(n_groups + 1))
    members = tuple(
        tuple(int(m) for m in idx[by_group[bounds[k] : bounds[k + 1]]]) for k in range(n_groups)
    )
    return Targets(xy=centre[order], radius=slack[order], members=members)


def _greedy_groups(
    xy: np.ndarray, r: np.ndarray, eff: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Greedy partition into groups with a common point of slack >= ``eff``.

    Returns per-group centre (G, 2) and slack (G,) and per-weed group id (N,).
    """
    n = len(xy)
    group = np.full(n, -1, dtype=int)
    nbr_ptr, nbr = _neighbours(xy, r, eff)
    degree = np.diff(nbr_ptr)

    isolated = np.flatnonzero(degree == 0)
    centres = [xy[isolated]]
    slacks = [r[isolated]]
    group[isolated] = np.arange(len(isolated))
    n_groups = len(isolated)

    rest = np.flatnonzero(degree > 0)
    order = rest[np.lexsort((xy[rest, 1], xy[rest, 0]))]  # west-to-east sweep
    c_list: list[np.ndarray] = []
    s_list: list[float] = []
    for s in order:
        if group[s] >= 0:
            continue
        cand_nb = nbr[nbr_ptr[s] : nbr_ptr[s + 1]]
        cand_nb = cand_nb[group[cand_nb] < 0]
        if len(cand_nb) == 0:
            c, taken, slack = xy[s], np.array([s]), float(r[s])
        else:
            c, taken, slack = _best_centre(xy, r, s, cand_nb, eff)
        group[taken] = n_groups
        n_groups += 1
        c_list.append(c)
        s_list.append(slack)
    if c_list:
        centres.append(np.asarray(c_list, dtype=float).reshape(-1, 2))
        slacks.append(np.asarray(s_list, dtype=float))
    return np.concatenate(centres), np.concatenate(slacks), group


def _neighbours(xy: np.ndarray, r: np.ndarray, eff: float) -> tuple[np.ndarray, np.ndarray]:
    """CSR lists of weeds whose disks can share a point of slack >= eff, nearest first."""
    n = len(xy)
    reach = 2.0 * float(r.max()) - 2.0 * eff
    if n < 2 or reach <= 0:
        return np.zeros(n + 1, dtype=int), np.zeros(0, dtype=int)
    pairs = cKDTree(xy).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(n + 1, dtype=int), np.zeros(0, dtype=int)
    i, j = pairs[:, 0], pairs[:, 1]
    d = np.hypot(*(xy[i] - xy[j]).T)
    # Best pair slack (see _pair_points), and each weed must itself allow that slack.
    keep = ((r[i] + r[j] - d) / 2.0 >= eff) & (np.minimum(r[i], r[j]) >= eff)
    i, j, d = i[keep], j[keep], d[keep]
    src = np.concatenate([i, j])
    dst = np.concatenate([j, i])
    dd = np.concatenate([d, d])
    order = np.lexsort((dst, dd, src))
    ptr = np.searchsorted(src[order], np.arange(n + 1))
    return ptr, dst[order]


def _pair_points(p: np.ndarray, rp: float, q: np.ndarray, rq: np.ndarray) -> np.ndarray:
    """The point of each segment p-q maximising min(rp - |c-p|, rq - |c-q|)."""
    v = q - p
    dist = np.hypot(v[:, 0], v[:, 1])
    a = np.clip((dist + rp - rq) / 2.0, 0.0, dist)
    t = np.divide(a, dist, out=np.zeros_like(a), where=dist > 0)
    return p + v * t[:, None]


def _best_centre(
    xy: np.ndarray, r: np.ndarray, s: int, nb: np.ndarray, eff: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """Pick the candidate centre that covers seed ``s`` and most of ``nb`` (nearest first)."""
    pts = np.concatenate([[s], nb])
    w, rw = xy[pts], r[pts]
    k_max = min(len(nb), 4)
    cum = np.cumsum(w[: k_max + 1], axis=0)
    cands = np.concatenate(
        [
            w[:1],
            _pair_points(w[0], rw[0], w[1:], rw[1:]),
            cum[1:] / np.arange(2, k_max + 2)[:, None],  # centroids of s + nearest k
            w.mean(axis=0, keepdims=True),
        ]
    )
    for _ in range(2):  # second round: re-centre on the best set found so far
        slack = rw[None, :] - np.hypot(
            cands[:, None, 0] - w[None, :, 0], cands[:, None, 1] - w[None, :, 1]
        )
        cover = slack >= eff
        cover[~cover[:, 0]] = False  # a candidate must cover the seed
        count = cover.sum(axis=1)
        worst = np.where(cover, slack, np.inf).min(axis=1)
        best = int(np.lexsort((-worst, -count))[0])
        members = cover[best]
        extra = w[members].mean(axis=0, keepdims=True)
        lo, hi = w[members].min(axis=0), w[members].max(axis=0)
        cands = np.concatenate([cands[best : best + 1], extra, ((lo + hi) / 2.0)[None]])
    return cands[0], pts[members], float(worst[best]) - _GUARD_M


def _refine(
    xy: np.ndarray, r: np.ndarray, centre: np.ndarray, slack: np.ndarray, group: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Move each merged group's centre to its max-slack point; keep only improvements."""
    centre, slack = centre.copy(), slack.copy()
    size = np.bincount(group, minlength=len(centre))
    by_group = np.argsort(group, kind="stable")
    starts = np.concatenate([[0], np.cumsum(size)])
    for m in np.unique(size[size >= 2]):
        gids = np.flatnonzero(size == m)
        rows = starts[gids][:, None] + np.arange(m)[None, :]
        mem = by_group[rows]  # (G, m)
        origin = xy[mem[:, 0]]  # work relative to one member: large coordinates stay exact
        w = xy[mem] - origin[:, None, :]
        rw = r[mem]
        if m <= _EXACT_MAX:
            c = _weighted_centre_exact(w, rw)
        else:
            c = _weighted_centre_iterative(w, rw, centre[gids] - origin)
        c_abs = c + origin
        new = (rw - np.hypot(*(c_abs[:, None, :] - xy[mem]).transpose(2, 0, 1))).min(axis=1)
        new = new - _GUARD_M
        better = new > slack[gids]
        centre[gids[better]] = c_abs[better]
        slack[gids[better]] = new[better]
    return centre, slack


def _worst(c: np.ndarray, w: np.ndarray, rw: np.ndarray) -> np.ndarray:
    """f(c) = max_j |c - w_j| - r_j for candidate centres c (G, C, 2), groups w (G, m, 2)."""
    dx = c[:, :, None, 0] - w[:, None, :, 0]
    dy = c[:, :, None, 1] - w[:, None, :, 1]
    return (np.hypot(dx, dy) - rw[:, None, :]).max(axis=2)


def _weighted_centre_exact(w: np.ndarray, rw: np.ndarray) -> np.ndarray:
    """argmin_c max_j |c - w_j| - r_j by enumerating every basis of 1, 2 or 3 constraints.

    The optimum of this LP-type problem is the optimum of some basis of at most three
    constraints, so it is among the candidates; the candidate with the least f is optimal.
    """
    g, m = rw.shape
    cands = [w]  # 1-bases: c = w_j
    if m >= 2:
        i, j = np.array(list(combinations(range(m), 2))).T
        v = w[:, j] - w[:, i]
        dist = np.hypot(v[..., 0], v[..., 1])
        a = np.clip((dist + rw[:, i] - rw[:, j]) / 2.0, 0.0, dist)
        t = np.divide(a, dist, out=np.zeros_like(a), where=dist > 0)
        cands.append(w[:, i] + v * t[..., None])
    if m >= 3:
        cands.append(_three_bases(w, rw, np.array(list(combinations(range(m), 3)))))
    cand = np.concatenate(cands, axis=1)
    best = np.empty((g, 2))
    step = max(1, _CHUNK // (cand.shape[1] * m))
    for lo in range(0, g, step):
        sl = slice(lo, lo + step)
        f = _worst(cand[sl], w[sl], rw[sl])
        f = np.where(np.isfinite(f), f, np.inf)
        k = np.argmin(f, axis=1)
        best[sl] = cand[sl][np.arange(len(k)), k]
    return best


def _three_bases(w: np.ndarray, rw: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Points c with |c - w_i| - r_i equal for the three weeds of each triple (both roots).

    Subtracting the circle equations |c - w_i|^2 = (r_i + t)^2 pairwise gives c = a + b t;
    substituting back leaves a quadratic in t. Degenerate triples yield NaN (ignored).
    """
    p1, p2, p3 = (w[:, tri[:, k]] for k in range(3))
    r1, r2, r3 = (rw[:, tri[:, k]] for k in range(3))
    e2, e3 = p2 - p1, p3 - p1  # work relative to p1
    # 2 e_i . c + 2 (r_i - r1) t = |e_i|^2 - (r_i^2 - r1^2)   (c relative to p1)
    det = e2[..., 0] * e3[..., 1] - e2[..., 1] * e3[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / (2.0 * det)
        k2 = (e2**2).sum(-1) - (r2**2 - r1**2)
        k3 = (e3**2).sum(-1) - (r3**2 - r1**2)
        l2, l3 = -2.0 * (r2 - r1), -2.0 * (r3 - r1)
        # Solve [e2; e3] * 2 c = [k2 + l2 t; k3 + l3 t]  ->  c = a + b t
        ax = (k2 * e3[..., 1] - k3 * e2[..., 1]) * inv
        ay = (e2[..., 0] * k3 - e3[..., 0] * k2) * inv
        bx = (l2 * e3[..., 1] - l3 * e2[..., 1]) * inv
        by = (e2[..., 0] * l3 - e3[..., 0] * l2) * inv
        # |a + b t|^2 = (r1 + t)^2
        qa = bx**2 + by**2 - 1.0
        qb = 2.0 * (ax * bx + ay * by - r1)
        qc = ax**2 + ay**2 - r1**2
        disc = np.sqrt(np.maximum(qb**2 - 4.0 * qa * qc, 0.0))
        linear = np.abs(qa) < 1e-12
        t_lin = -qc / qb
        roots = [
            np.where(linear, t_lin, (-qb + disc) / (2.0 * qa)),
            np.where(linear, t_lin, (-qb - disc) / (2.0 * qa)),
        ]
    out = [p1 + np.stack([ax + bx * t, ay + by * t], axis=-1) for t in roots]
    return np.concatenate(out, axis=1)


def _weighted_centre_iterative(w: np.ndarray, rw: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """Badoiu-Clarkson for the enclosing ball of balls B(w_j, rmax - r_j); best iterate.

    Minimising max_j |c - w_j| - r_j is the smallest ball enclosing the balls of radius
    rho_j = rmax - r_j >= 0; each step moves 1/(t+1) of the way to the farthest ball point.
    """
    rho = rw.max(axis=1, keepdims=True) - rw
    c = c0.copy()
    best, best_f = c.copy(), _worst(c[:, None], w, rw)[:, 0]
    rows = np.arange(len(c))
    for t in range(1, _BC_ITERATIONS + 1):
        v = w - c[:, None, :]
        dist = np.hypot(v[..., 0], v[..., 1])
        j = np.argmax(dist + rho, axis=1)
        u = np.divide(
            v[rows, j], dist[rows, j, None], out=np.zeros_like(c), where=dist[rows, j, None] > 0
        )
        far = w[rows, j] + rho[rows, j, None] * u
        c = c + (far - c) / (t + 1)
        f = _worst(c[:, None], w, rw)[:, 0]
        improved = f < best_f
        best[improved], best_f[improved] = c[improved], f[improved]
    return best
