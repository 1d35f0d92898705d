"""Closed-form Dubins shortest paths, vectorised over many pose pairs.

A Dubins path is the shortest forward-only path between two poses for a vehicle whose
curvature is bounded by 1/R. It is one of six words of three pieces each: a left arc (L), a
right arc (R) or a straight (S). We evaluate all six words for every pair at once in numpy and
keep the shortest, so a planner can price thousands of candidate joins in one call.

Conventions: poses are ``(x, y, yaw)`` in metres and radians, yaw CCW from east. Internally the
problem is normalised (Shkel & Lumelsky; Walker's ``dubins.c``): translate q0 to the origin,
rotate so q1 lies on the +x axis at distance ``d = |q1 - q0| / R``; ``a`` and ``b`` are the
headings relative to that axis, in [0, 2 pi). Segment lengths are returned in metres (arc
length for arcs, not angles). Yaws returned by :func:`sample` are wrapped to [-pi, pi).

Round-off is handled explicitly rather than hoped away:

* tangent lengths come from circle-centre distances (``hypot``), so LSL/RSR never take the
  square root of a negative number, and LSR/RSL/CCC feasibility tests use a relative tolerance;
* an arc within ``_ANGLE_SNAP`` of a full turn is a round-off artefact of a zero turn and is
  snapped to zero (a shortest path never contains a full loop);
* when the two circles of an LSL/RSR word coincide the tangent direction is undefined, so the
  word degenerates to a single arc ``b - a`` (or ``a - b``) explicitly;
* coincident poses (same point within ``_COINCIDENT`` R, same heading within ``_COINCIDENT``
  rad) give a zero-length path, matching OMPL's convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geodesy.angles import wrap_angle  # the yaw normalisation of everything returned here

WORDS: tuple[str, ...] = ("LSL", "LSR", "RSL", "RSR", "RLR", "LRL")

# Signed curvature (units of 1/R) of the three pieces of each word, in WORDS order.
_KAPPA = np.array(
    [[1, 0, 1], [1, 0, -1], [-1, 0, 1], [-1, 0, -1], [-1, 1, -1], [1, -1, 1]], dtype=float
)
_TWO_PI = 2.0 * np.pi
_ANGLE_SNAP = 1e-12  # rad: mod-2pi results this close to 2 pi are zero turns
_COINCIDENT = 1e-9  # normalised distance / rad below which two poses are the same pose
_FEAS_TOL = 1e-12  # relative tolerance on squared centre distances in feasibility tests
_DM_CHUNK = 1 << 20  # pairs per chunk in distance_matrix (bounds temporaries to ~100 MB)


@dataclass(frozen=True)
class DubinsSolution:
    """Shortest Dubins paths for a batch of pose pairs (shape ``(...)`` = broadcast shape)."""

    length: np.ndarray  # (...,) total length, metres
    word: np.ndarray  # (...,) int index into WORDS
    segments: np.ndarray  # (..., 3) the three segment lengths, metres


def _mod2pi(x: np.ndarray) -> np.ndarray:
    """Angle in [0, 2 pi), with near-2pi round-off snapped to 0 (see module docstring)."""
    y = np.mod(x, _TWO_PI)
    return np.where(y > _TWO_PI - _ANGLE_SNAP, 0.0, y)


def _check_radius(radius: float) -> float:
    r = float(radius)
    if not np.isfinite(r) or r <= 0.0:
        raise ValueError(f"turning radius must be positive and finite, got {radius!r}")
    return r


def _solve_normalised(d: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(6, 3, N) segment lengths in units of R for every word; inf where a word is infeasible.

    The angles of all words are reduced mod 2 pi together (three calls instead of fourteen:
    for the small batches the joins ask for, the call count is the cost).
    """
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    inf = np.inf
    n = d.size
    # LSL and LRL join the two left circles, RSR and RLR the two right ones: same centre vector.
    lx, ly = d + sa - sb, cb - ca
    l_dir = np.arctan2(ly, lx)
    rx, ry = d - sa + sb, ca - cb
    r_dir = np.arctan2(ry, rx)
    ang = np.empty((10, n))  # angles before reduction mod 2 pi

    # Same-direction words: outer tangent between equal circles, always feasible.
    # LSL: left centres at (-sa, ca) and (d - sb, cb).
    p_lsl = np.hypot(lx, ly)
    th = np.where(p_lsl < _COINCIDENT, b, l_dir)
    ang[0], ang[1] = th - a, b - th
    # RSR: right centres at (sa, -ca) and (d + sb, -cb).
    p_rsr = np.hypot(rx, ry)
    th = np.where(p_rsr < _COINCIDENT, b, r_dir)
    ang[2], ang[3] = a - th, th - b

    # Opposite-direction words: inner tangent, needs centre distance >= 2.
    # LSR: left centre (-sa, ca) to right centre (d + sb, -cb).
    vx, vy = d + sa + sb, -ca - cb
    c2 = vx * vx + vy * vy
    ok_lsr = c2 >= 4.0 - _FEAS_TOL * (1.0 + c2)
    p_lsr = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(-2.0, p_lsr)
    ang[4], ang[5] = th - a, th - b
    # RSL: right centre (sa, -ca) to left centre (d - sb, cb).
    vx, vy = d - sa - sb, ca + cb
    c2 = vx * vx + vy * vy
    ok_rsl = c2 >= 4.0 - _FEAS_TOL * (1.0 + c2)
    p_rsl = np.sqrt(np.maximum(c2 - 4.0, 0.0))
    th = np.arctan2(vy, vx) - np.arctan2(2.0, p_rsl)
    ang[6], ang[7] = a - th, b - th

    # Three-arc words: the middle circle touches both end circles, needs centre distance <= 4.
    # RLR: right centres, vector (d - sa + sb, ca - cb); cos(middle) = 1 - |v|^2 / 8.
    c2 = rx * rx + ry * ry
    ok_rlr = c2 <= 16.0 + _FEAS_TOL * (1.0 + c2)
    ang[8] = _TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0))
    # LRL: left centres, vector (d + sa - sb, cb - ca).
    c2 = lx * lx + ly * ly
    ok_lrl = c2 <= 16.0 + _FEAS_TOL * (1.0 + c2)
    ang[9] = _TWO_PI - np.arccos(np.clip(1.0 - c2 / 8.0, -1.0, 1.0))

    ang = _mod2pi(ang)
    p_rlr, p_lrl = ang[8], ang[9]
    t = np.empty((2, n))
    t[0], t[1] = a - r_dir + p_rlr / 2.0, l_dir - a + p_lrl / 2.0
    t = _mod2pi(t)
    q = np.empty((2, n))
    q[0], q[1] = a - b - t[0] + p_rlr, b - a - t[1] + p_lrl
    q = _mod2pi(q)

    out = np.empty((6, 3, n))
    out[0] = ang[0], p_lsl, ang[1]
    out[1] = np.where(ok_lsr, ang[4], inf), p_lsr, np.where(ok_lsr, ang[5], inf)
    out[2] = np.where(ok_rsl, ang[6], inf), p_rsl, np.where(ok_rsl, ang[7], inf)
    out[3] = ang[2], p_rsr, ang[3]
    out[4] = np.where(ok_rlr, t[0], inf), p_rlr, np.where(ok_rlr, q[0], inf)
    out[5] = np.where(ok_lrl, t[1], inf), p_lrl, np.where(ok_lrl, q[1], inf)
    return out


def shortest(q0: np.ndarray, q1: np.ndarray, radius: float) -> DubinsSolution:
    """Shortest Dubins path from each q0 to each q1 (broadcast over leading axes)."""
    r = _check_radius(radius)
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if q0.shape[-1:] != (3,) or q1.shape[-1:] != (3,):
        raise ValueError(f"poses must have a last axis of 3, got {q0.shape} and {q1.shape}")
    if q0.shape != q1.shape:
        q0, q1 = np.broadcast_arrays(q0, q1)
    shape = q0.shape[:-1]
    q0 = q0.reshape(-1, 3)
    q1 = q1.reshape(-1, 3)

    dx, dy = q1[:, 0] - q0[:, 0], q1[:, 1] - q0[:, 1]
    d = np.hypot(dx, dy) / r
    phi = np.arctan2(dy, dx)
    a = _mod2pi(q0[:, 2] - phi)
    b = _mod2pi(q1[:, 2] - phi)

    segs = _solve_normalised(d, a, b)  # (6, 3, N)
    totals = segs.sum(axis=1)  # (6, N)
    word = np.argmin(totals, axis=0)
    cols = np.arange(d.size)
    best = segs[word, :, cols]  # (N, 3)

    dyaw = np.abs(wrap_angle(q1[:, 2] - q0[:, 2]))
    same = (d < _COINCIDENT) & (dyaw < _COINCIDENT)
    if np.any(same):
        word = np.where(same, 0, word)
        best = np.where(same[:, None], np.stack([0 * d, d, 0 * d], axis=1), best)

    segments = best * r
    length = segments.sum(axis=1)
    return DubinsSolution(
        length=length.reshape(shape),
        word=word.reshape(shape),
        segments=segments.reshape(*shape, 3),
    )


def distance(q0: np.ndarray, q1: np.ndarray, radius: float) -> np.ndarray:
    """Shortest Dubins path lengths only, metres (broadcast over leading axes)."""
    return shortest(q0, q1, radius).length


def distance_matrix(q_from: np.ndarray, q_to: np.ndarray, radius: float) -> np.ndarray:
    """(N, M) Dubins lengths from every ``q_from`` row to every ``q_to`` row.

    Not symmetric (the vehicle only drives forward). Rows are processed in chunks so that the
    temporaries stay bounded whatever N * M is.
    """
    q_from = np.asarray(q_from, dtype=float).reshape(-1, 3)
    q_to = np.asarray(q_to, dtype=float).reshape(-1, 3)
    n, m = len(q_from), len(q_to)
    out = np.empty((n, m))
    if n == 0 or m == 0:
        return out
    rows = max(1, _DM_CHUNK // m)
    for i in range(0, n, rows):
        out[i : i + rows] = distance(q_from[i : i + rows, None, :], q_to[None, :, :], radius)
    return out


def advance(pose: np.ndarray, kappa: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Pose after driving arc length ``s`` at constant signed curvature ``kappa`` (1/m).

    Uses the chord form (chord ``2 sin(k s / 2) / k`` along heading ``yaw + k s / 2``), which
    is exact for arcs, reduces to ``s`` for straights and has no 1/k cancellation. Yaw is left
    unwrapped; callers wrap once at the end.
    """
    pose = np.asarray(pose, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    s = np.asarray(s, dtype=float)
    half = 0.5 * kappa * s
    straight = kappa == 0.0
    safe_k = np.where(straight, 1.0, kappa)
    chord = np.where(straight, s, 2.0 * np.sin(half) / safe_k)
    mid = pose[..., 2] + half
    x = pose[..., 0] + chord * np.cos(mid)
    y = pose[..., 1] + chord * np.sin(mid)
    yaw = pose[..., 2] + 2.0 * half
    out = np.empty(x.shape + (3,))  # all three have the broadcast shape of pose, kappa, s
    out[..., 0], out[..., 1], out[..., 2] = x, y, yaw
    return out


def sample_many(
    q0: np.ndarray,
    word: np.ndarray,
    segments: np.ndarray,
    radius: float,
    step: float,
    *,
    include_end: bool = True,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample N Dubins paths in one vectorised pass, concatenated.

    Path i contributes its samples from its start up to, but excluding, its end pose; with
    ``include_end`` the end pose of the *last* path is appended (so consecutive joins that
    start where the previous one ends concatenate without duplicated joint samples).
    Returns ``(poses (K, 3), curvature (K,), start_index (N + 1,))``; path i's samples are
    ``poses[start_index[i]:start_index[i + 1]]``. Zero-length segments produce no samples.

    ``stride`` > 1 keeps only every stride-th sample of each segment (its first included),
    computed exactly as the full sampling computes them: a cheap subset for a screening test
    whose verdict on a sample carries over to the full sampling.
    """
    r = _check_radius(radius)
    if not step > 0.0:
        raise ValueError(f"sampling step must be positive, got {step!r}")
    q0 = np.asarray(q0, dtype=float).reshape(-1, 3)
    word = np.asarray(word, dtype=int).reshape(-1)
    seg = np.asarray(segments, dtype=float).reshape(-1, 3)
    n = len(q0)
    kappa = _KAPPA[word] / r  # (N, 3)

    # Start pose of each of the three segments, and the end pose.
    starts = np.empty((n, 4, 3))
    starts[:, 0] = q0
    for j in range(3):
        starts[:, j + 1] = advance(starts[:, j], kappa[:, j], seg[:, j])

    counts = np.where(seg > 1e-12 * r, np.ceil(seg / step), 0).astype(np.int64)  # (N, 3)
    flat = counts.ravel()
    ds = np.divide(seg.ravel(), flat, out=np.zeros(flat.size), where=flat > 0)
    if stride > 1:
        counts = -(-counts // stride)  # samples 0, stride, 2 stride, ... of each segment
        flat = counts.ravel()
    total = int(flat.sum())
    seg_id = np.repeat(np.arange(flat.size), flat)
    first = np.cumsum(flat) - flat
    k = np.arange(total) - first[seg_id]
    if stride > 1:
        k = k * stride
    seg_start = starts[:, :3].reshape(-1, 3)
    kap = kappa.ravel()
    poses = advance(seg_start[seg_id], kap[seg_id], k * ds[seg_id])
    curv = kap[seg_id]

    start_index = np.concatenate([[0], np.cumsum(counts.sum(axis=1))])
    if include_end and n > 0:
        poses = np.concatenate([poses, starts[-1, 3][None, :]])
        curv = np.concatenate([curv, curv[-1:] if total else [0.0]])
        start_index[-1] += 1
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses, curv, start_index


def sample(
    q0: np.ndarray, word: int, segments: np.ndarray, radius: float, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (K, 3) along one Dubins path, from q0 to its end inclusive, at most ``step``
    apart in arc length and including the segment joints; and the signed curvature (K,) of
    the piece starting at each sample (+1/R left, -1/R right, 0 straight; the last entry
    repeats the previous one, as :class:`planner.types.Path` expects).
    """
    poses, curv, _ = sample_many(
        np.asarray(q0, dtype=float)[None],
        np.array([int(word)]),
        np.asarray(segments, dtype=float)[None],
        radius,
        step,
    )
    return poses, curv
