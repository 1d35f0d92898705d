"""Reverse spurs: cover the weeds no forward turn reaches (issue #3, past the thesis).

A forward-only car of turning radius R cannot reach into a concave corner of the grown
obstacles or a dead-end pocket narrower than 2R, yet issue #3 counts a weed unreachable only
when no admissible pose puts the tool within its r_i. A rover that can reverse covers such a
weed with a *spur*: at an anchor pose S = (x, y, theta) it drives straight ahead a length d
to a tip B, stops, reverses straight back to S with its yaw unchanged, stops again, and
drives on forward. B lies ``obstacles.spur_overshoot_m`` *past* the weed (its lateral offset
within r_i), so the tool centre drives over the weed on the way in and the tool acts on it
like on any pass-by, not at the cusp: the footprint is only ``tool_length_m`` long, and a
weed up to r_i ahead of the stop (what "within r_i" alone allows) is missed. Only where no
such tip is admissible does a spur stop with the weed inside the footprint (within
tool_length_m / 2 - CUSP_SPARE_M of the tool centre, ahead or behind), and the mission loop
acts just before the cusp. The forward path visits S on a detour from one of its own
samples q_a to a later (or the same) sample q_b, replacing the stretch between them:

    q_a -Dubins-> S -straight-> B -reverse-> S -straight, PAD_M-> S2 -Dubins-> q_b

The short forward pad puts the second cusp on a straight, as the validator requires (a cusp
is a stop on a straight of zero curvature). The anchors are searched vectorised: headings
every 360 / SPUR_HEADINGS degrees, a few lateral offsets of the line from the weed, and the
shortest d (and a few longer ones) whose straight S -> B (B included) is admissible
(sampled) with both radius-R turning circles at S inside the admissible region. The detours
are priced with Dubins lengths against nearby path samples, and the cheapest are tried with
the real, sampled and checked joins (:class:`~planner.obstacles.detour.JoinPlanner`). A
replaced stretch never contains a route pose or an earlier spur, and every weed it covered
must still be covered. Every loop is bounded. See docs/obstacles.md ("Reverse spurs").
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree

from planner import dubins
from planner.geometry import COVER_EPS_M, point_segment_distance
from planner.motion import reverse_pieces
from planner.obstacles.clearance import locate_route_samples
from planner.obstacles.cspace import ObstacleSpace
from planner.obstacles.detour import Join, JoinPlanner
from planner.params import PlanParams
from planner.path import PATH_STEP_M
from planner.types import Path, Problem, Route

SPUR_HEADINGS = 72  # headings tried per weed (every 5 degrees)
LATERAL_FRACTIONS = (0.0, -0.6, 0.6)  # offsets of the spur line from the weed, x reach
PAD_M = 0.1  # forward straight after the return, so that cusp sits on a straight
REACH_SPARE_M = 1e-3  # the spur line passes within r_i - this of the weed
# A spur that must stop with the weed under the tool: it lies within tool_length_m / 2 - this
# of the tool centre, the loop's margin off the footprint's edges (mission.run.loop
# LoopConfig.margin_m, 0.03 m) plus how far short of a cusp it acts (cusp_slack_m, 0.05 m).
CUSP_SPARE_M = 0.08
CUSP_ALONG_STEPS = 5  # weed offsets from B tried, from -(that) to +(that)
MAX_SPUR_M = 12.0  # longest spur (S -> B)
ANCHOR_STEP_M = 0.25  # anchor positions along the spur line
MAX_ANCHORS = 24  # anchors per weed priced against the path (shortest first)
EXTRA_BACK_M = (0.0, 1.5, 3.0)  # anchors at the shortest spur of a heading and this much longer
NEAR_PATH_M = 12.0  # path samples within this of an anchor may start or end the detour
FALLBACK_SAMPLES = 400  # ... or, when the path passes farther away, this many nearest ones
PATH_STRIDE = 8  # every 8th path sample is a candidate detour end (0.4 m at 5 cm)
MAX_WINDOW_M = 15.0  # longest stretch of path a detour may replace
WINDOW_CANDIDATES = 40  # detour end samples tried after each start
MAX_PAIRS = 2000  # cheapest priced detours considered, per weed
MAX_TRIES = 32  # new sampled Dubins joins planned for them, per weed
DETOUR_TRIES = 6  # ... then new joins by the full join planner
MAX_SPURS = 64  # spurs per plan
MAX_WEEDS = 128  # weeds tried per plan (the rest are reported failed)


@dataclass(frozen=True)
class Anchor:
    """Where a spur leaves the forward path: pose S, the straight length d to B and where
    the weed lies in B's frame (along the heading, negative: passed; left of it)."""

    pose: np.ndarray  # (3,) S = x, y, theta
    length_m: float  # d, S -> B
    weed_along_m: float  # the weed's offset from B along theta (<= -overshoot: passed over)
    weed_lateral_m: float  # ... and across it (|.| < r_i)

    @property
    def tip(self) -> np.ndarray:
        """B, the stop at the spur's far end (heading theta)."""
        x, y, th = self.pose
        return np.array([x + self.length_m * np.cos(th), y + self.length_m * np.sin(th), th])


def spur_anchors(
    weed_xy: np.ndarray,
    reach_m: float,
    space: ObstacleSpace,
    radius: float,
    *,
    weed_along_m: Sequence[float],
    max_anchors: int = MAX_ANCHORS,
) -> list[Anchor]:
    """Spur anchors for one weed, best tip first.

    For each heading theta, lateral offset e of the spur line from the weed (a fraction of
    ``reach_m`` - REACH_SPARE_M) and offset a of the weed from the tip along theta (from
    ``weed_along_m``, in order of preference), the tip is B = weed - e n - a u; S is a point
    behind B and the weed (on an ANCHOR_STEP_M grid, at least max(-a, 0) + PAD_M + PATH_STEP_M
    back) such that every sample of S -> B, B included, is admissible and both turning
    circles at S lie in the admissible region (their centres in
    :meth:`ObstacleSpace.turn_centres`). Each heading keeps its best (a first, then the
    shortest spur) line; the headings are ranked the same way, each with its nearest S and
    S moved EXTRA_BACK_M farther back (more room for the joins into and out of S).
    """
    reach = float(reach_m) - REACH_SPARE_M
    a_off = np.asarray(weed_along_m, dtype=float).reshape(-1)  # (K,)
    if reach <= 0.0 or len(a_off) == 0:
        return []
    w = np.asarray(weed_xy, dtype=float).reshape(2)
    th = np.arange(SPUR_HEADINGS) * (2.0 * np.pi / SPUR_HEADINGS)
    u = np.column_stack([np.cos(th), np.sin(th)])  # (H, 2)
    n = np.column_stack([-u[:, 1], u[:, 0]])
    e = np.asarray(LATERAL_FRACTIONS, dtype=float) * reach  # (L,)
    tip = (
        w
        - e[None, :, None, None] * n[:, None, None, :]
        - a_off[None, None, :, None] * u[:, None, None, :]
    )  # (H, L, K, 2)
    t = np.arange(int(np.ceil(MAX_SPUR_M / PATH_STEP_M)) + 1) * PATH_STEP_M  # (T,)
    pts = tip[..., None, :] - t[:, None] * u[:, None, None, None, :]  # (H, L, K, T, 2)
    ok = space.admissible(pts.reshape(-1, 2)).reshape(pts.shape[:4])
    n_ok = np.cumprod(ok, axis=3).sum(axis=3)  # admissible samples in a row from B back
    stride = int(round(ANCHOR_STEP_M / PATH_STEP_M))
    ks = np.arange(stride, len(t), stride)  # anchor sample indices along the line
    first = (np.maximum(-a_off, 0.0) + PAD_M + PATH_STEP_M) - 1e-9  # S behind the weed and pad
    anchor_xy = tip[..., None, :] - t[ks][:, None] * u[:, None, None, None, :]
    valid = ks < n_ok[..., None]  # S and all of S -> B admissible: (H, L, K, A)
    valid &= t[ks] >= first[:, None]
    centres = space.turn_centres(radius)
    good = np.zeros(valid.shape, dtype=bool)
    if not centres.is_empty and valid.any():
        h, l_, k_, a = np.nonzero(valid)
        s = anchor_xy[h, l_, k_, a]
        left = s + radius * n[h]
        right = s - radius * n[h]
        good[h, l_, k_, a] = shapely.contains_xy(centres, left[:, 0], left[:, 1]) & (
            shapely.contains_xy(centres, right[:, 0], right[:, 1])
        )
    has = good.any(axis=3)
    best_a = np.argmax(good, axis=3)  # (H, L, K): nearest good S
    length = np.where(has, t[ks][best_a], np.inf)
    # rank (a's preference, length) per heading: a flat key, a's rank dominating
    rank = np.where(has, np.arange(len(a_off))[None, None, :] * (2.0 * MAX_SPUR_M) + length, np.inf)
    flat = rank.reshape(SPUR_HEADINGS, -1)
    per_heading = np.argmin(flat, axis=1)
    li, ki = np.unravel_index(per_heading, rank.shape[1:])
    d = flat[np.arange(SPUR_HEADINGS), per_heading]
    order = [int(k) for k in np.argsort(d, kind="stable") if np.isfinite(d[k])]
    out: list[tuple[int, float, Anchor]] = []
    for h in order[: max(1, max_anchors // len(EXTRA_BACK_M))]:
        a0 = int(best_a[h, li[h], ki[h]])
        for extra in EXTRA_BACK_M:
            # farther back along the same line: more room for the joins, if still good
            a = a0 + int(round(extra / ANCHOR_STEP_M))
            if a < good.shape[3] and good[h, li[h], ki[h], a]:
                s = anchor_xy[h, li[h], ki[h], a]
                pose = np.array([s[0], s[1], th[h]])
                anchor = Anchor(pose, float(t[ks][a]), float(a_off[ki[h]]), float(e[li[h]]))
                out.append((int(ki[h]), anchor.length_m, anchor))
    out.sort(key=lambda item: item[:2])
    return [anchor for *_, anchor in out[:max_anchors]]


def cusp_offsets(tool_length_m: float, overshoot_m: float) -> np.ndarray:
    """The fallback weed offsets from B, best first: within tool_length_m / 2 - CUSP_SPARE_M
    of the tool centre at the cusp, fewer than ``overshoot_m`` behind it (else a
    first-choice tip); empty when the footprint is too short for any."""
    half = tool_length_m / 2.0 - CUSP_SPARE_M
    if half < 0.0:
        return np.zeros(0)
    a = np.linspace(-half, half, CUSP_ALONG_STEPS) if half > 0.0 else np.zeros(1)
    return a[a > -overshoot_m + 1e-9]


def spur_samples(anchor: Anchor, step: float = PATH_STEP_M) -> tuple[np.ndarray, np.ndarray]:
    """Samples S -> B -> S -> S2 (inclusive) and the reverse flag of each piece (K-1,).

    The return drives back over the outbound samples exactly, so each cusp folds back on
    itself; S2 lies PAD_M ahead of S on the same line.
    """
    d = anchor.length_m
    n = max(int(np.ceil(d / step - 1e-9)), 1)
    t = d * np.arange(n + 1) / n
    n_pad = min(max(int(np.ceil(PAD_M / (d / n) - 1e-9)), 1), n)
    along = np.concatenate([t, t[-2::-1], t[1 : n_pad + 1]])
    x, y, th = anchor.pose
    poses = np.column_stack(
        [x + along * np.cos(th), y + along * np.sin(th), np.full(len(along), th)]
    )
    rev = np.concatenate([np.zeros(n, bool), np.ones(n, bool), np.zeros(n_pad, bool)])
    return poses, rev


@dataclass
class _Work:
    """The path being edited: samples, per-piece curvature and direction, route positions."""

    poses: np.ndarray  # (M, 3)
    curv: np.ndarray  # (M,)
    rev: np.ndarray  # (M-1,)
    locked: (
        np.ndarray
    )  # (M,) samples of a spur (S .. S2): no later detour starts, ends or cuts there
    route: np.ndarray  # (N, 3)
    at: np.ndarray  # (N,) sample index of each route pose, non-decreasing

    def cum(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(self.poses[:, :2], axis=0).T))])


def _covered(xy: np.ndarray, r: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(N,) bool: each point is within its r (+ COVER_EPS_M) of the path polyline.

    Exact, and cheap for a few points on a long path: a piece within r of a point has an end
    within r + half its length of it, so only those pieces are measured."""
    p = poses[:, :2]
    r = np.broadcast_to(np.asarray(r, dtype=float), (len(xy),)) + COVER_EPS_M
    if len(p) == 1:
        return np.hypot(*(xy - p[0]).T) <= r
    half = 0.5 * np.hypot(*np.diff(p, axis=0).T)
    out = np.zeros(len(xy), dtype=bool)
    for k, q in enumerate(np.asarray(xy, dtype=float).reshape(-1, 2)):
        d = np.hypot(p[:, 0] - q[0], p[:, 1] - q[1])
        cand = np.flatnonzero(np.minimum(d[:-1], d[1:]) <= r[k] + half)
        if len(cand):
            out[k] = float(point_segment_distance(q, p[cand], p[cand + 1]).min()) <= r[k]
    return out


def add_spurs(
    route: Route, path: Path, problem: Problem, params: PlanParams, weeds: np.ndarray
) -> tuple[Route, Path, dict]:
    """Cover each listed weed (weed indices, uncovered by ``path``) with a reverse spur.

    Returns the route with each spur's S and B inserted, the path with the spurs spliced in
    (``reverse`` set; None when no spur was added) and a trace: ``spurs`` (count),
    ``weeds`` (indices covered by them), ``at_cusp`` (those of them whose spur stops with
    the weed under the tool instead of passing over it: no tip past it was admissible or
    joined), ``failed`` (indices no spur reaches), ``length_m`` (path length added) and
    ``time_s``.
    """
    t0 = time.perf_counter()
    weeds_idx = [int(i) for i in np.asarray(weeds, dtype=np.intp).reshape(-1)]
    trace: dict = {"spurs": 0, "weeds": [], "at_cusp": [], "failed": [], "length_m": 0.0}
    if not weeds_idx:
        trace["time_s"] = 0.0
        return route, path, trace
    space = ObstacleSpace.of(problem, params)
    planner = JoinPlanner(space, params)
    poses = np.asarray(path.poses, dtype=float).copy()
    work = _Work(
        poses=poses,
        curv=np.asarray(path.curvature, dtype=float).copy(),
        rev=reverse_pieces(path),
        locked=_locked(reverse_pieces(path), len(poses)),
        route=np.asarray(route.poses, dtype=float).reshape(-1, 3).copy(),
        at=_route_samples(np.asarray(route.poses, dtype=float).reshape(-1, 3), poses),
    )
    length0 = float(work.cum()[-1])
    all_w = problem.weeds
    reach = np.flatnonzero(problem.reachable_mask & (all_w.radius > 0))
    overshoot = params.obstacles.spur_overshoot_m
    tip_offsets = (  # the weed's offsets from B: passed over, else under the tool at the cusp
        np.array([-overshoot]),
        cusp_offsets(params.robot.tool_length_m, overshoot),
    )
    for n_tried, w in enumerate(weeds_idx):
        if trace["spurs"] >= MAX_SPURS or n_tried >= MAX_WEEDS:
            trace["failed"].append(w)
            continue
        r = float(all_w.radius[w])
        if _covered(all_w.xy[w : w + 1], r, work.poses)[0]:
            trace["weeds"].append(w)  # an earlier spur covers it too
            continue
        for k, offsets in enumerate(tip_offsets):
            if len(offsets) and _spur_for(w, work, problem, planner, reach, offsets):
                trace["spurs"] += 1
                trace["weeds"].append(w)
                if k > 0:
                    trace["at_cusp"].append(w)
                break
        else:
            trace["failed"].append(w)
    if trace["spurs"] == 0:
        trace["time_s"] = round(time.perf_counter() - t0, 4)
        return route, path, trace
    rev = np.concatenate([work.rev, work.rev[-1:]]) if len(work.rev) else np.zeros(1, bool)
    out = Path(poses=work.poses, curvature=work.curv, reverse=rev)
    trace["length_m"] = round(float(work.cum()[-1]) - length0, 4)
    trace["time_s"] = round(time.perf_counter() - t0, 4)
    return Route(work.route), out, trace


def _locked(rev: np.ndarray, m: int) -> np.ndarray:
    """Samples next to a reverse piece, and two more on either side: what a path that came
    with reverse pieces keeps fixed (a join there would bend a cusp's straight)."""
    near = np.zeros(m, dtype=bool)
    for j in np.flatnonzero(rev):
        near[max(j - 2, 0) : min(j + 4, m)] = True
    return near


def _route_samples(route: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Sample index of each route pose, non-decreasing. A route the path passes within 5 cm
    of (what ``clear_route`` leaves) is located exactly; any other (``clear_route`` returns
    an already admissible path unchecked) by nearest sample, made monotonic."""
    try:
        return locate_route_samples(route, samples)
    except ValueError:
        _, idx = cKDTree(samples[:, :2]).query(route[:, :2])
        return np.maximum.accumulate(np.asarray(idx, dtype=np.intp))


def _spur_for(
    w: int,
    work: _Work,
    problem: Problem,
    planner: JoinPlanner,
    reach: np.ndarray,
    weed_along_m: np.ndarray,
) -> bool:
    """Find the cheapest admissible spur detour for weed ``w`` whose tip has the weed at one
    of ``weed_along_m`` along it, and splice it in; False if none."""
    weeds = problem.weeds
    radius = planner.radius
    anchors = spur_anchors(
        weeds.xy[w], float(weeds.radius[w]), planner.space, radius, weed_along_m=weed_along_m
    )
    if not anchors:
        return False
    poses, m = work.poses, len(work.poses)
    cum = work.cum()
    # Candidate detour ends: samples near the anchors, off earlier spurs.
    q = _near_samples(poses[:, :2], np.array([a.pose[:2] for a in anchors]))
    q = q[~work.locked[q]]
    q = q[(q % PATH_STRIDE == 0) | np.isin(q, work.at) | (q == m - 1)]
    if len(q) == 0:
        return False
    starts = np.array([a.pose for a in anchors])  # (A, 3)
    exits = []
    for a in anchors:
        s_poses, _ = spur_samples(a)
        exits.append(s_poses[-1])
    exits = np.array(exits)
    spur_len = np.array([2.0 * a.length_m for a in anchors]) + PAD_M
    d_in = dubins.distance(poses[q][:, None, :], starts[None, :, :], radius)  # (Q, A)
    d_out = dubins.distance(exits[None, :, :], poses[q][:, None, :], radius)  # (Q, A)
    # Pairs (i, j) of candidate ends, j = i + k: no route pose or spur sample strictly
    # inside, at most MAX_WINDOW_M of path replaced.
    k = np.arange(WINDOW_CANDIDATES + 1)
    i_idx = np.repeat(np.arange(len(q)), len(k))
    j_idx = i_idx + np.tile(k, len(q))
    inside = j_idx < len(q)
    i_idx, j_idx = i_idx[inside], j_idx[inside]
    qa, qb = q[i_idx], q[j_idx]
    lock_prefix = np.concatenate([[0], np.cumsum(work.locked)])
    at = np.sort(work.at)
    n_route_inside = np.searchsorted(at, qb, side="left") - np.searchsorted(at, qa, side="right")
    ok = (cum[qb] - cum[qa] <= MAX_WINDOW_M) & (lock_prefix[qb] == lock_prefix[qa])
    ok &= n_route_inside <= 0
    i_idx, j_idx = i_idx[ok], j_idx[ok]
    cost = d_in[i_idx] + spur_len[None, :] + d_out[j_idx] - (cum[q[j_idx]] - cum[q[i_idx]])[:, None]
    flat = cost.reshape(-1)
    if len(flat) > MAX_PAIRS:  # the cheapest MAX_PAIRS, then in order
        top = np.argpartition(flat, MAX_PAIRS - 1)[:MAX_PAIRS]
        flat = top[np.argsort(flat[top], kind="stable")]
    else:
        flat = np.argsort(flat, kind="stable")
    pair, anchor_k = np.unravel_index(flat, cost.shape)
    ia, ib = i_idx[pair], j_idx[pair]
    # One vectorised coarse check of the distinct joins of these pairs (a necessary
    # condition): the direct phase tries only pairs whose two joins pass it.
    n_a = len(anchors)
    feasible = np.ones(len(pair), dtype=bool)
    for ends, into in ((ia, True), (ib, False)):
        key, inverse = np.unique(ends * n_a + anchor_k, return_inverse=True)
        qk, ak = poses[q[key // n_a]], key % n_a
        ok = planner.coarse_ok(qk, starts[ak]) if into else planner.coarse_ok(exits[ak], qk)
        feasible &= ok[inverse.reshape(-1)]
    cache: dict[tuple, Join | None] = {}
    # Cheapest pairs first, each join planned once (many pairs share one): direct Dubins joins
    # for up to MAX_TRIES new joins, then the full join planner (visibility detours, lead-in
    # turns, lattice) for DETOUR_TRIES more.
    for detour, budget in ((False, MAX_TRIES), (True, DETOUR_TRIES)):
        sel = np.arange(len(pair)) if detour else np.flatnonzero(feasible)
        if _try_pairs(
            work, q[ia[sel]], q[ib[sel]], anchor_k[sel], anchors, starts, exits,
            planner, cache, detour, budget, problem, reach,
        ):  # fmt: skip
            return True
    return False


def _try_pairs(
    work: _Work,
    qa: np.ndarray,
    qb: np.ndarray,
    anchor_k: np.ndarray,
    anchors: list[Anchor],
    starts: np.ndarray,
    exits: np.ndarray,
    planner: JoinPlanner,
    cache: dict,
    detour: bool,
    budget: int,
    problem: Problem,
    reach: np.ndarray,
) -> bool:
    """Plan the joins of ranked (a, b, anchor) detours until one splices or ``budget`` new
    joins were planned."""
    planned = 0
    for a, b, ak in zip(qa.tolist(), qb.tolist(), anchor_k.tolist(), strict=True):
        if planned >= budget:
            break
        joins = []
        for key, p0, p1 in (("in", work.poses[a], starts[ak]), ("out", exits[ak], work.poses[b])):
            k = (key, a if key == "in" else b, ak, detour)
            if k not in cache:
                planned += 1
                cache[k] = (
                    planner.join(p0, p1) if detour else planner.through(np.vstack([p0, p1]), "spur")
                )
            if cache[k] is None:
                break
            joins.append(cache[k])
        if len(joins) == 2 and _splice(work, a, b, anchors[ak], *joins, problem, reach):
            return True
    return False


def _near_samples(xy: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Sorted indices of the path samples within NEAR_PATH_M of some anchor; when there are
    hardly any, the FALLBACK_SAMPLES nearest ones (the path may pass far from a pocket)."""
    lo, hi = anchors.min(axis=0) - NEAR_PATH_M, anchors.max(axis=0) + NEAR_PATH_M
    box = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1))
    d = np.full(len(xy), np.inf)
    for a in anchors:  # at most MAX_ANCHORS
        d[box] = np.minimum(d[box], np.hypot(*(xy[box] - a).T))
    near = np.flatnonzero(d <= NEAR_PATH_M)
    if len(near) >= FALLBACK_SAMPLES // 10:
        return near
    d_all = np.hypot(*(xy - anchors[0]).T)
    k = min(FALLBACK_SAMPLES, len(xy))
    return np.sort(np.argpartition(d_all, k - 1)[:k])


def _splice(
    work: _Work,
    a: int,
    b: int,
    anchor: Anchor,
    j_in: Join,
    j_out: Join,
    problem: Problem,
    reach: np.ndarray,
) -> bool:
    """Replace samples a..b with q_a -> spur -> q_b if that keeps every weed the stretch
    covered; update the route (S and B inserted after the route poses at or before a)."""
    s_poses, s_rev = spur_samples(anchor)
    new_poses = np.vstack(
        [work.poses[: a + 1], j_in.samples[1:-1], s_poses, j_out.samples[1:-1], work.poses[b:]]
    )
    n_in, n_out, n_s = len(j_in.samples), len(j_out.samples), len(s_poses)
    new_curv = np.concatenate(
        [work.curv[:a], j_in.curvature[:-1], np.zeros(n_s - 1), j_out.curvature[:-1], work.curv[b:]]
    )
    new_rev = np.concatenate(
        [work.rev[:a], np.zeros(n_in - 1, bool), s_rev, np.zeros(n_out - 1, bool), work.rev[b:]]
    )
    if b > a:
        # weeds the replaced stretch covered must stay covered
        seg = work.poses[a : b + 1, :2]
        weeds = problem.weeds
        lo, hi = seg.min(axis=0) - weeds.radius.max(), seg.max(axis=0) + weeds.radius.max()
        xy = weeds.xy[reach]
        box = np.all((xy >= lo) & (xy <= hi), axis=1)
        cand = reach[box]
        if len(cand):
            r = weeds.radius[cand]
            was = _covered(weeds.xy[cand], r, work.poses[a : b + 1])
            if was.any() and not _covered(weeds.xy[cand[was]], r[was], new_poses).all():
                return False
    s_index = a + n_in - 1  # S in the new samples
    b_index = s_index + int(np.argmax(s_rev))  # the first reverse piece starts at B
    delta = len(new_poses) - len(work.poses)
    at = np.where(work.at > a, work.at + delta, work.at)
    ins = int(np.searchsorted(at, a, side="right"))
    work.route = np.insert(work.route, ins, [anchor.pose, anchor.tip], axis=0)
    work.at = np.insert(at, ins, [s_index, b_index])
    new_locked = np.concatenate(
        [
            work.locked[: a + 1],
            np.zeros(n_in - 2, bool),
            np.ones(n_s, bool),
            np.zeros(n_out - 2, bool),
            work.locked[b:],
        ]
    )
    work.poses, work.curv, work.rev, work.locked = new_poses, new_curv, new_rev, new_locked
    return True
