"""Geometry of sampled paths, computed from the samples alone (never from planner claims).

These helpers back :mod:`planner.metrics` and :mod:`planner.validate`, which judge every
planner by the same rules, so they take only sample positions and derive everything else.
All functions are vectorised over samples; see ``docs/metrics.md`` for the estimators.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from geodesy.angles import wrap_angle  # re-exported for the planner's callers

# Pieces shorter than this have no meaningful direction (duplicated samples).
DEGENERATE_M = 1e-9


def segment_lengths(xy: np.ndarray) -> np.ndarray:
    """Length of each piece between consecutive samples: (M, 2) -> (M-1,)."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return np.zeros(0)
    d = np.diff(xy[:, :2], axis=0)
    return np.hypot(d[:, 0], d[:, 1])


def chord_headings(xy: np.ndarray) -> np.ndarray:
    """Direction of each piece (M-1,), radians CCW from east; NaN for degenerate pieces."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return np.zeros(0)
    d = np.diff(xy[:, :2], axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    th[np.hypot(d[:, 0], d[:, 1]) <= DEGENERATE_M] = np.nan
    return th


def turning_angles(poses: np.ndarray) -> np.ndarray:
    """Signed turn of the chord direction at every sample (M,); 0 at the two ends.

    Duplicated samples (pieces shorter than DEGENERATE_M) are skipped and repeat the value of
    the sample they duplicate, so a duplicate neither hides nor invents a bend.
    """
    return _per_sample(poses, curvature=False)


def vertex_curvature(poses: np.ndarray, *, min_chord_m: float = DEGENERATE_M) -> np.ndarray:
    """Signed curvature at every sample (M,), from the turn of the chords meeting there.

    kappa_j = wrap(theta_j - theta_{j-1}) / ((h_{j-1} + h_j) / 2), where theta are chord
    directions and h chord lengths. For samples anywhere on a circle of radius R this is
    (alpha1 + alpha2) / (2 R (sin(alpha1/2) + sin(alpha2/2))), alpha = angle a chord subtends:
    never below 1/R and above it by a relative (h/R)^2/24 (2.6e-5 at h = 0.05 m, R = 2 m),
    even for uneven spacing. A conservative estimate; a kink shows as a large value.
    The two end samples read 0; duplicates repeat the sample they duplicate.

    ``min_chord_m`` > DEGENERATE_M also skips every sample within that distance of the last
    sample kept (see :func:`_apart`): the direction of a chord of a few nanometres between
    coordinates of hundreds of metres is rounding noise (1e-6 rad at 3e-8 m, 300 m), enough
    to read 0.506 1/m on an arc of radius 2 m (issue 18). A skipped sample's turn is not lost:
    the turns of the kept samples still add up to the same change of direction.
    """
    return _per_sample(poses, curvature=True, min_chord=min_chord_m)


def _per_sample(
    poses: np.ndarray, *, curvature: bool, min_chord: float = DEGENERATE_M
) -> np.ndarray:
    xy = np.asarray(poses, dtype=float)[:, :2]
    m = len(xy)
    out = np.zeros(m)
    if m < 3:
        return out
    h = segment_lengths(xy)
    keep = np.concatenate(([True], h > DEGENERATE_M))  # sample 0 + every sample that moved
    if min_chord > DEGENERATE_M:
        keep = _apart(xy, h, keep, min_chord)
    if keep.all():  # no duplicates (the usual path): the same numbers without index copies
        d = np.diff(xy, axis=0)
        hr = h
    else:
        idx = np.flatnonzero(keep)
        if len(idx) < 3:
            return out
        d = np.diff(xy[idx], axis=0)
        hr = np.hypot(d[:, 0], d[:, 1])
    del h
    turn = wrap_angle(np.diff(np.arctan2(d[:, 1], d[:, 0])))
    del d
    vals = out if keep.all() else np.zeros(len(idx))
    vals[1:-1] = turn / (0.5 * (hr[:-1] + hr[1:])) if curvature else turn
    if vals is not out:
        # Each sample takes the value of the last kept sample at or before it.
        out[:] = vals[np.searchsorted(idx, np.arange(m), side="right") - 1]
    return out


def _apart(xy: np.ndarray, h: np.ndarray, keep: np.ndarray, min_chord: float) -> np.ndarray:
    """``keep`` without the samples within ``min_chord`` of the last sample kept before them.

    Only samples that close to their predecessor start a scan (a few per segment joint, not
    per sample), and each scan runs on while the samples stay that close to where it began,
    so a creep of short steps still keeps a sample every ``min_chord``."""
    keep = keep.copy()
    m = len(xy)
    done = 0
    for j in (np.flatnonzero(h <= min_chord) + 1).tolist():
        if j < done:
            continue
        a = j - 1  # kept: a sample a scan drops is followed by the scan to the next kept one
        k = j
        while k < m and float(np.hypot(*(xy[k] - xy[a]))) <= min_chord:
            keep[k] = False
            k += 1
        if k < m:
            keep[k] = True  # farther than min_chord from a: kept (even if it repeats k - 1)
        done = k + 1
    return keep


def discrete_curvature(poses: np.ndarray) -> np.ndarray:
    """Signed curvature of each piece (M-1,), from the geometry only.

    A piece is as curved as the *less* curved of its two end samples (see
    :func:`vertex_curvature`), and 0 if they bend opposite ways. So the straight piece next
    to an arc, whose far end does not bend, reads 0, and an arc piece reads 1/R: piece
    classification (straight/curved) is off by at most one piece per transition. The first
    and last pieces use their one interior end. A lone kink does not make its pieces curved
    (it is no drivable turn; :mod:`planner.validate` reports it). Degenerate pieces read 0.
    """
    xy = np.asarray(poses, dtype=float)[:, :2]
    m = len(xy)
    if m < 2:
        return np.zeros(0)
    if m == 2:
        return np.zeros(1)
    kv = vertex_curvature(xy)
    a = kv[:-1].copy()
    b = kv[1:].copy()
    a[0] = b[0]  # first piece: only its far end is interior
    b[-1] = a[-1]  # last piece: only its near end is interior
    h = segment_lengths(xy)
    same = np.sign(a) == np.sign(b)
    k = np.where(same, np.sign(a) * np.minimum(np.abs(a), np.abs(b)), 0.0)
    k[h <= DEGENERATE_M] = 0.0
    return k


# --------------------------------------------------------------------------------------
# Point-to-polyline distance


# Points per block of the per-point arithmetic below: a call over millions of samples keeps
# its temporaries to a few megabytes instead of ~150 bytes per point (issue 18). Each point's
# result comes from the same operations either way, so blocks change no value.
BLOCK_POINTS = 1 << 17


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact distance of points p to segments [a, b] (broadcasting over leading axes)."""
    shape = np.broadcast_shapes(np.shape(p), np.shape(a), np.shape(b))
    n = shape[0] if len(shape) >= 2 else 0
    rows = max(1, BLOCK_POINTS // max(1, math.prod(shape[1:-1])))
    if n <= rows:
        return _point_segment_distance(p, a, b)
    # in blocks along the first axis (the inputs that have it; the others broadcast whole)
    args = [np.asarray(x) for x in (p, a, b)]
    cut = [x.ndim == len(shape) and x.shape[0] == n for x in args]
    out = np.empty(shape[:-1])
    for s in range(0, n, rows):
        out[s : s + rows] = _point_segment_distance(
            *(x[s : s + rows] if c else x for x, c in zip(args, cut, strict=True))
        )
    return out


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    ap = p - a
    den = np.einsum("...i,...i->...", ab, ab)
    t = np.einsum("...i,...i->...", ap, ab) / np.where(den > 0, den, 1.0)
    t = np.clip(np.where(den > 0, t, 0.0), 0.0, 1.0)
    q = a + t[..., None] * ab
    d = p - q
    return np.hypot(d[..., 0], d[..., 1])


class SegmentIndex:
    """A k-d tree over many segments for exact nearest-segment distances.

    Each segment is cut into sub-pieces of length <= ell whose centres go into the tree.
    Any point q of a sub-piece with centre c satisfies |p - q| >= |p - c| - ell/2, which
    turns nearest-centre queries into exact bounds; cutting long segments keeps those
    bounds tight even where the nearest sample is far from the nearest segment point.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        self.a = np.asarray(a, dtype=float).reshape(-1, 2)
        self.b = np.asarray(b, dtype=float).reshape(-1, 2)
        length = np.hypot(*(self.b - self.a).T)
        pos = length[length > 0]
        total = float(length.sum())
        # Sub-piece length: the typical segment, but never so short that there are > 5M pieces.
        ell = max(float(np.median(pos)) if len(pos) else 1.0, total / (4.0 * max(len(length), 1)))
        longest = float(length.max()) if len(length) else 0.0
        if longest <= 1.5 * ell:
            # Evenly sampled (a path): cutting the pieces a little longer than the median in
            # two would double the tree for no tighter bound.
            ell = longest
        n_sub = np.maximum(np.ceil(length / max(ell, 1e-12)).astype(np.int64), 1)
        self.parent: np.ndarray | None  # sub-piece -> segment; None: the identity
        if len(n_sub) and int(n_sub.max()) == 1:
            self.parent = None  # one sub-piece per segment: no index array of the path's length
            centres = self.a + 0.5 * (self.b - self.a)
        else:
            self.parent = np.repeat(np.arange(len(length)), n_sub)
            first = np.cumsum(n_sub) - n_sub
            frac = (np.arange(len(self.parent)) - first[self.parent] + 0.5) / n_sub[self.parent]
            centres = self.a[self.parent] + frac[:, None] * (self.b - self.a)[self.parent]
        self.half = float(np.max(length / n_sub)) / 2.0 if len(length) else 0.0
        self.n = len(centres)
        # Built for few queries: a faster build beats a slightly faster search. Leaves of 32
        # (not 16): half the nodes (a path's tree was ~36 bytes per sample), searches as fast.
        self.tree = (
            cKDTree(centres, leafsize=32, balanced_tree=False, compact_nodes=False)
            if self.n
            else None
        )

    def segment_of(self, sub: np.ndarray) -> np.ndarray:
        """The segment of each sub-piece index (what the tree's queries return)."""
        return sub if self.parent is None else self.parent[sub]

    def _exact(self, points: np.ndarray, seg: np.ndarray) -> np.ndarray:
        return point_segment_distance(points[:, None, :], self.a[seg], self.b[seg]).min(axis=1)

    def bounds(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cheap (lower, upper) bounds on each point's distance, from the nearest centre."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.tree is None or len(points) == 0:
            return np.full(len(points), np.inf), np.full(len(points), np.inf)
        dc, ic = self.tree.query(points, k=1)
        upper = self._exact(points, self.segment_of(ic)[:, None])
        return np.maximum(dc - self.half, 0.0), upper

    def distance(self, points: np.ndarray, *, k0: int = 8, k_max: int = 512) -> np.ndarray:
        """Exact distance of each point to the nearest segment.

        The k nearest centres give a candidate d (exact distance to their parents); every
        unseen sub-piece is at least (k-th centre distance - ell/2) away, so once that bound
        reaches d the answer is exact. Unsettled points retry with 4x k, then take every
        sub-piece within d + ell/2 of them (a ball query).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        n = len(points)
        if self.tree is None or n == 0:
            return np.full(n, np.inf)
        out = np.full(n, np.inf)
        best = np.full(n, np.inf)
        todo = np.arange(n)
        k = k0
        while len(todo) and k <= k_max:
            kk = min(k, self.n)
            dc, ic = self.tree.query(points[todo], k=kk)
            dc = dc.reshape(len(todo), kk)
            d = self._exact(points[todo], self.segment_of(ic.reshape(len(todo), kk)))
            best[todo] = d
            done = (kk == self.n) | (dc[:, -1] - self.half >= d)
            out[todo[done]] = d[done]
            todo = todo[~done]
            k *= 4
        if len(todo):
            balls = self.tree.query_ball_point(points[todo], best[todo] + self.half)
            counts = np.array([len(c) for c in balls])
            out[todo] = best[todo]
            has = counts > 0  # always, bar floating-point ties: best + ell/2 >= nearest centre
            if has.any():
                seg = self.segment_of(
                    np.concatenate([np.asarray(c, dtype=np.int64) for c in balls])
                )
                owner = np.repeat(np.arange(len(todo)), counts)
                d = point_segment_distance(points[todo][owner], self.a[seg], self.b[seg])
                first = (np.cumsum(counts) - counts)[has]
                sel = todo[has]
                out[sel] = np.minimum(out[sel], np.minimum.reduceat(d, first))
        return out


def distance_to_segments(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact distance of each point to the nearest of the segments [a_j, b_j]."""
    return SegmentIndex(a, b).distance(points)


def distance_to_polyline(points: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Exact distance of each point (N, 2) to the polyline through xy (M, 2) -> (N,).

    A single-sample polyline is a point; an empty one is infinitely far.
    """
    xy = np.asarray(xy, dtype=float)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return np.full(len(points), np.inf)
    xy = xy[:, :2]
    if len(xy) == 1:
        return np.hypot(*(points - xy[0]).T)
    return _polyline_index(xy).distance(points)


def polyline_index(xy: np.ndarray) -> SegmentIndex:
    """The index :func:`distance_to_polyline` measures against, for a polyline of >= 2
    samples: for a caller that measures many batches of points against one polyline (its
    ``distance`` is distance_to_polyline's, found once instead of once per batch)."""
    xy = np.asarray(xy, dtype=float)[:, :2]
    if len(xy) < 2:
        raise ValueError("a polyline index needs at least two samples")
    return _polyline_index(xy)


def pieces_in_order(points: np.ndarray, xy: np.ndarray, within: float, k: int = 8) -> np.ndarray:
    """For points that follow the polyline ``xy`` in order (waypoints on a path), a piece of
    it near each: among the pieces of its ``k`` nearest (sub-piece) centres within ``within``,
    the first one not before the previous point's (a path that crosses itself has a near
    piece on each pass). Non-decreasing; a point with no such piece repeats the previous one.
    A guess, not a measurement: callers bound distances with it and measure exactly where the
    bound is not enough."""
    xy = np.asarray(xy, dtype=float)[:, :2]
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(xy) < 2 or len(points) == 0:
        return np.zeros(len(points), dtype=np.intp)
    index = _polyline_index(xy)
    kk = min(k, index.n)
    dc, ic = index.tree.query(points, k=kk)
    seg = index.segment_of(ic.reshape(len(points), kk))
    seg = np.where(dc.reshape(len(points), kk) <= within + index.half, seg, -1)
    seg.sort(axis=1)
    out = np.empty(len(points), dtype=np.intp)
    prev = 0
    for i, row in enumerate(seg.tolist()):
        for c in row:
            if c >= prev:
                prev = c
                break
        out[i] = prev
    return out


# A field-scale path (millions of samples) is measured against several times in a row: the
# coverage check, the metrics, the validator, the waypoints (issue 18). Building its index is
# most of each measurement, so the index of the last long polyline is kept, found again by
# the polyline's shape and a hash of its coordinates (the same numbers give the same index,
# so every answer is the one a fresh index gives). Shorter polylines are indexed anew: cheap.
_CACHE_MIN_VERTICES = 1_000_000
_cached: list[tuple[tuple[tuple[int, ...], bytes], SegmentIndex]] = []


def _polyline_index(xy: np.ndarray) -> SegmentIndex:
    if len(xy) < _CACHE_MIN_VERTICES:
        return SegmentIndex(xy[:-1], xy[1:])
    import hashlib

    own = np.ascontiguousarray(xy)
    key = (xy.shape, hashlib.blake2b(own.data, digest_size=16).digest())
    if _cached and _cached[0][0] == key:
        return _cached[0][1]
    _cached.clear()  # the old index goes before the new one is built: one at a time in memory
    if own is xy or own.base is not None:
        own = own.copy()  # the index's own coordinates: the caller may change xy later
    index = SegmentIndex(own[:-1], own[1:])
    _cached.append((key, index))
    return index


def clear_polyline_cache() -> None:
    """Forget the kept index (its memory is the size of the path's coordinates, several times)."""
    _cached.clear()


COVER_EPS_M = 1e-6  # slack on r_i for floating-point ties
# The free space's parts are cut with the obstacles grown so that the polygon *contains* the
# exact margin offset: a polygonal buffer is inscribed in it (shapely's default 16 segments
# per quarter circle lie up to 1.7 mm inside at 1.4 m), so a corner gap just under
# 2 x margin, closed for the exact-distance clearance test, would otherwise look open.
PARTS_EPS_M = 1e-4  # at least this much more than the margin
PARTS_QUAD_SEGS = 64


def grown_for_parts(raw, margin: float):
    """The obstacles grown by the margin plus just enough that the buffer polygon (vertices
    on a circle, chords inside it) circumscribes the exact offset: the keep-out the free
    space's parts are cut with (components, validator)."""
    circumscribe = margin * (1.0 / math.cos(math.pi / (4 * PARTS_QUAD_SEGS)) - 1.0)
    return raw.buffer(margin + max(PARTS_EPS_M, 1.01 * circumscribe), quad_segs=PARTS_QUAD_SEGS)


def within_reach(
    points: np.ndarray, radius: np.ndarray, xy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Which points lie within their ``radius`` of the polyline ``xy``, and their distances.

    The one definition of "covered" that planners, repair, metrics and the validator share.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(points) == 0:
        return np.zeros(0, dtype=bool), np.zeros(0)
    d = distance_to_polyline(points, xy)
    return d <= np.asarray(radius, dtype=float) + COVER_EPS_M, d
