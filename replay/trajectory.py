"""Driven trajectory against the planned path: smoothing, cross-track, ATE, RPE, heading.

All functions are vectorised over samples (a one-hour run is 36 000 fixes against ~10^5 path
samples). Definitions, with formulas, are in ``docs/analysis.md``. Frame: ENU metres around
the plan's origin, yaw radians CCW from east; cross-track is positive to the left of the path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from planner.geometry import DEGENERATE_M, SegmentIndex, discrete_curvature, wrap_angle
from planner.metrics import CURVED_FRACTION
from planner.params import RobotParams
from planner.plandoc import PlanDocument

# Constant-velocity smoother defaults.
ACCEL_SIGMA_MPS2 = 0.5  # white-acceleration process noise: a ground robot's manoeuvres
FIX_SIGMA_M = 0.02  # 1-sigma horizontal fix noise when the log gives none (RTK fixed)
MOVING_MPS = 0.1  # slower than this the vehicle stands: no heading, no field time


@dataclass(frozen=True)
class PlannedPath:
    """The plan's path with the plan's own timing: v_straight on straights, v_curved on arcs.

    ``s`` arc length and ``t`` plan time at each sample; ``curved`` per piece (M-1,), the
    same classification as :mod:`planner.metrics` (|kappa| > CURVED_FRACTION / R).
    ``reverse`` per piece (M-1,): driven backwards (a reverse spur; the pose yaw is still
    where the body faces), timed at ``v_curved_mps`` like the planner's metrics.
    """

    poses: np.ndarray  # (M, 3)
    s: np.ndarray  # (M,)
    t: np.ndarray  # (M,)
    curved: np.ndarray  # (M-1,) bool
    yaw_unwrapped: np.ndarray  # (M,) continuous yaw, for interpolation
    reverse: np.ndarray | None = None  # (M-1,) bool; None: every piece forward

    @property
    def backwards(self) -> np.ndarray:
        """(M-1,) bool: the piece is driven backwards."""
        if self.reverse is None:
            return np.zeros(max(len(self.poses) - 1, 0), dtype=bool)
        return self.reverse

    @property
    def length(self) -> float:
        return float(self.s[-1]) if len(self.s) else 0.0

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


def planned_path(
    poses: np.ndarray, robot: RobotParams, reverse: np.ndarray | None = None
) -> PlannedPath:
    """Arc length, speed-profile time and straight/curved pieces of a sampled path.

    ``reverse``: per piece (M-1,) or per sample (M,, the plan's flags) of ``poses``, True
    where the piece is driven backwards (see :func:`path_reverse`)."""
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    rev = None
    if reverse is not None and len(p) >= 2:
        rev = np.asarray(reverse, dtype=bool).reshape(-1)[: len(p) - 1]
        if len(rev) != len(p) - 1:
            raise ValueError(f"reverse has {len(rev)} entries for a path of {len(p)} samples")
    if len(p) >= 2:  # duplicated samples have no direction and take no time
        keep = np.concatenate(([True], np.hypot(*np.diff(p[:, :2], axis=0).T) > DEGENERATE_M))
        kept = np.flatnonzero(keep)
        p = p[keep]
        if rev is not None and len(kept) >= 2:
            rev = rev[kept[1:] - 1]  # the one non-degenerate piece before each kept sample
    if len(p) < 2:
        raise ValueError("the plan's path needs at least two distinct samples")
    h = np.hypot(*np.diff(p[:, :2], axis=0).T)
    curved = np.abs(discrete_curvature(p)) > CURVED_FRACTION / robot.turning_radius_m
    v = np.where(curved, robot.v_curved_mps, robot.v_straight_mps)
    if rev is not None:
        v = np.where(rev, robot.v_curved_mps, v)
    s = np.concatenate(([0.0], np.cumsum(h)))
    t = np.concatenate(([0.0], np.cumsum(h / v)))
    return PlannedPath(
        p, s, t, curved, np.unwrap(p[:, 2]), rev if rev is not None and rev.any() else None
    )


def path_reverse(plan: PlanDocument, m: int) -> np.ndarray | None:
    """(M-1,) reverse flags of the plan's ``path.poses`` from ``path.reverse_runs``, or None."""
    runs = plan.path.reverse_runs
    if not runs or m < 2:
        return None
    rev = np.zeros(m - 1, dtype=bool)
    for a, b in runs:
        rev[int(a) : int(b)] = True
    return rev


def plan_pose_at(pp: PlannedPath, t: np.ndarray) -> np.ndarray:
    """Planned pose (N, 3) at plan times ``t``; before the start / after the end it waits."""
    t = np.asarray(t, dtype=float)
    x = np.interp(t, pp.t, pp.poses[:, 0])
    y = np.interp(t, pp.t, pp.poses[:, 1])
    yaw = wrap_angle(np.interp(t, pp.t, pp.yaw_unwrapped))
    return np.column_stack([x, y, yaw])


# ----------------------------------------------------------------------------- smoothing


@dataclass(frozen=True)
class Track:
    """A driven trajectory: times, positions, headings and speeds per sample."""

    t: np.ndarray  # (N,)
    xy: np.ndarray  # (N, 2)
    yaw: np.ndarray  # (N,) rad CCW from east
    speed: np.ndarray  # (N,) m/s

    def __len__(self) -> int:
        return len(self.t)


def rts_smooth(
    t: np.ndarray,
    xy: np.ndarray,
    sigma_m: np.ndarray | float = FIX_SIGMA_M,
    accel_sigma: float = ACCEL_SIGMA_MPS2,
) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoothing of 2-D fixes with a constant-velocity model (filterpy).

    State (x, y, vx, vy); per step F = [[I, dt I], [0, I]], Q from white acceleration of
    std ``accel_sigma`` (Q = q^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]] per axis), R = sigma^2 I.
    Returns smoothed positions (N, 2) and velocities (N, 2). Handles uneven dt (dropouts).
    """
    from filterpy.kalman import KalmanFilter

    t = np.asarray(t, dtype=float)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(t)
    if n < 3:
        v = np.zeros_like(xy)
        if n == 2 and t[1] > t[0]:
            v[:] = (xy[1] - xy[0]) / (t[1] - t[0])
        return xy.copy(), v
    sig = np.broadcast_to(np.asarray(sigma_m, dtype=float), (n,)).copy()
    sig[~np.isfinite(sig) | (sig <= 0)] = FIX_SIGMA_M
    dt = np.diff(t, prepend=t[0])
    dt[0] = 0.0
    eye = np.eye(2)
    Fs = np.tile(np.eye(4), (n, 1, 1))
    Fs[:, 0:2, 2:4] = dt[:, None, None] * eye
    q2 = accel_sigma**2
    Qs = np.zeros((n, 4, 4))
    Qs[:, 0:2, 0:2] = (q2 * dt**4 / 4)[:, None, None] * eye
    Qs[:, 0:2, 2:4] = Qs[:, 2:4, 0:2] = (q2 * dt**3 / 2)[:, None, None] * eye
    Qs[:, 2:4, 2:4] = (q2 * dt**2)[:, None, None] * eye
    Rs = (sig**2)[:, None, None] * eye
    kf = KalmanFilter(dim_x=4, dim_z=2)
    kf.inv = _inv2  # S is 2 x 2: closed form, a third of np.linalg.inv's per-call cost
    kf.H = np.hstack([eye, np.zeros((2, 2))])
    v0 = (xy[min(5, n - 1)] - xy[0]) / max(t[min(5, n - 1)] - t[0], 1e-6)
    kf.x = np.concatenate([xy[0], v0])
    kf.P = np.diag([sig[0] ** 2, sig[0] ** 2, 1.0, 1.0])
    mu, cov, _, _ = kf.batch_filter(xy, Fs=list(Fs), Qs=list(Qs), Rs=list(Rs))
    # filterpy's smoother uses F[k+1] and Q[k+1] to go from step k to k+1: exactly our Fs, Qs.
    xs, _, _, _ = kf.rts_smoother(mu, cov, Fs=list(Fs), Qs=list(Qs))
    return xs[:, 0:2].copy(), xs[:, 2:4].copy()


def _inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of a 2 x 2 matrix (the innovation covariance, SPD)."""
    (a, b), (c, d) = m.tolist()
    det = a * d - b * c
    return np.array([[d / det, -b / det], [-c / det, a / det]])


def window_motion(
    t: np.ndarray, xy: np.ndarray, half_window_s: float = 0.25
) -> tuple[np.ndarray, np.ndarray]:
    """Speed and direction of travel from the displacement over t +- half_window_s.

    A finite difference over a fixed time window, not over neighbouring samples: GNSS noise of
    a few cm over 0.1 s would read as tens of cm/s. Ends use the part of the window inside the
    track. Returns speed (N,) m/s and heading (N,) rad CCW from east.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t)), np.zeros(len(t))
    lo = np.maximum(t - half_window_s, t[0])
    hi = np.minimum(t + half_window_s, t[-1])
    dx = np.interp(hi, t, xy[:, 0]) - np.interp(lo, t, xy[:, 0])
    dy = np.interp(hi, t, xy[:, 1]) - np.interp(lo, t, xy[:, 1])
    span = np.maximum(hi - lo, 1e-9)
    return np.hypot(dx, dy) / span, np.arctan2(dy, dx)


def moving_mask(t: np.ndarray, speed: np.ndarray, min_duration_s: float = 1.0) -> np.ndarray:
    """Samples in runs of speed >= MOVING_MPS lasting at least ``min_duration_s`` (so a noise
    blip while standing does not count as driving)."""
    m = np.asarray(speed) >= MOVING_MPS
    if not m.any():
        return m
    edges = np.flatnonzero(np.diff(np.concatenate(([0], m.astype(np.int8), [0]))))
    starts, ends = edges[0::2], edges[1::2] - 1
    out = np.zeros_like(m)
    for a, b in zip(starts, ends, strict=True):
        if t[b] - t[a] >= min_duration_s:
            out[a : b + 1] = True
    return out


def interp_angle(t_new: np.ndarray, t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Interpolate angles along time without wrapping artefacts."""
    return wrap_angle(np.interp(t_new, t, np.unwrap(angle)))


# ----------------------------------------------------------------------------- projection


@dataclass(frozen=True)
class Projection:
    """Each sample against the planned path.

    ``cross_track`` is measured to the globally nearest point of the path. The other fields
    describe the *matched* point: with headings given, the branch is the piece, among the
    MATCH_CANDIDATES nearest, minimising (d / 0.1 m)^2 + (heading difference / 20 deg)^2, and the
    point the nearest one within MATCH_WINDOW pieces of it along the path, so that where the path
    crosses or passes near itself a sample is matched to the branch it is driving, not the one it
    crosses; without headings, the nearest point.
    """

    cross_track: np.ndarray  # (N,) signed distance to the nearest point, + left
    segment: np.ndarray  # (N,) index of the matched path piece
    s: np.ndarray  # (N,) arc length of the matched point
    xy: np.ndarray  # (N, 2) the matched point
    yaw: np.ndarray  # (N,) path yaw there (interpolated along the piece)
    curved: np.ndarray  # (N,) the matched piece is curved


MATCH_CANDIDATES = 32  # nearest sub-pieces searched for the matched point
MATCH_DIST_M = 0.1  # match cost: (d / MATCH_DIST_M)^2 + (heading difference / MATCH_ANGLE_RAD)^2
MATCH_ANGLE_RAD = np.radians(20.0)
MATCH_WINDOW = 8  # pieces either side of the chosen one searched for its nearest point


def project(
    points: np.ndarray,
    pp: PlannedPath,
    yaw: np.ndarray | None = None,
    backwards: np.ndarray | None = None,
) -> Projection:
    """Nearest and matched points of the path polyline for every point (k-d tree, vectorised).

    ``yaw`` is where the body faces (the path's pose yaw is too, also on reverse pieces).
    ``backwards`` (N,) says which samples were driven backwards: then the match compares
    directions of travel, which tells the two legs of a reverse spur apart (they lie on one
    line with one yaw); without it, a sample on a spur may match either leg.

    The exact nearest distance comes from :class:`planner.geometry.SegmentIndex`; the piece
    attaining it is found among the pieces of the nearest sub-piece centres, and, for the rare
    point where none does, by a ball query of radius d + ell/2.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(pts)
    rows = np.arange(n)
    a, b = pp.poses[:-1, :2], pp.poses[1:, :2]
    idx = SegmentIndex(a, b)
    d_exact = idx.distance(pts)
    k = min(MATCH_CANDIDATES if yaw is not None else 8, idx.n)
    _, ic = idx.tree.query(pts, k=k)
    cand = idx.segment_of(np.asarray(ic).reshape(n, k))
    d_c, _ = _seg_dist(pts[:, None, :], a[cand], b[cand])
    best = np.argmin(d_c, axis=1)
    near = cand[rows, best]
    for i in np.flatnonzero(d_c[rows, best] > d_exact + 1e-9):  # practically never
        ball = np.asarray(idx.tree.query_ball_point(pts[i], d_exact[i] + idx.half + 1e-9))
        segs = np.unique(idx.segment_of(ball))
        dd, _ = _seg_dist(pts[i][None, :], a[segs], b[segs])
        near[i] = segs[np.argmin(dd)]
    d, _ = _seg_dist(pts, a[near], b[near])
    ab = b[near] - a[near]
    ap = pts - a[near]
    cross = np.sign(ab[:, 0] * ap[:, 1] - ab[:, 1] * ap[:, 0]) * d

    seg = near
    if yaw is not None:  # the branch being driven: close *and* running the same way
        piece_dir = np.arctan2(*(b - a)[:, ::-1].T)  # direction of travel
        ref = np.asarray(yaw, dtype=float)
        if backwards is not None:
            ref = ref + np.pi * np.asarray(backwards, dtype=bool)  # the sample's travel
        else:
            piece_dir = piece_dir + np.pi * pp.backwards  # the piece's body heading
        dpsi = wrap_angle(piece_dir[cand] - ref[:, None])
        cost = (d_c / MATCH_DIST_M) ** 2 + (dpsi / MATCH_ANGLE_RAD) ** 2
        branch = cand[rows, np.argmin(cost, axis=1)]
        # then the nearest point of that branch: the neighbouring pieces by index
        win = np.clip(branch[:, None] + np.arange(-MATCH_WINDOW, MATCH_WINDOW + 1), 0, len(a) - 1)
        d_w, _ = _seg_dist(pts[:, None, :], a[win], b[win])
        if pp.reverse is not None:  # across a cusp the other leg lies on the same line
            bw = pp.backwards
            d_w = np.where(bw[win] == bw[branch][:, None], d_w, np.inf)
        seg = win[rows, np.argmin(d_w, axis=1)]
    _, u = _seg_dist(pts, a[seg], b[seg])
    s = pp.s[seg] + u * (pp.s[seg + 1] - pp.s[seg])
    xy = a[seg] + u[:, None] * (b[seg] - a[seg])
    yw = wrap_angle(pp.yaw_unwrapped[seg] + u * (pp.yaw_unwrapped[seg + 1] - pp.yaw_unwrapped[seg]))
    return Projection(cross_track=cross, segment=seg, s=s, xy=xy, yaw=yw, curved=pp.curved[seg])


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of p to segments [a, b] and the parameter u in [0, 1] of the nearest point."""
    ab = b - a
    den = np.einsum("...i,...i->...", ab, ab)
    u = np.einsum("...i,...i->...", p - a, ab) / np.where(den > 0, den, 1.0)
    u = np.clip(np.where(den > 0, u, 0.0), 0.0, 1.0)
    q = a + u[..., None] * ab
    return np.hypot(*np.moveaxis(p - q, -1, 0)), u


# ----------------------------------------------------------------------------- errors


@dataclass(frozen=True)
class Stats:
    rmse: float
    mean: float
    median: float
    p95: float
    max: float
    n: int

    @classmethod
    def of(cls, e: np.ndarray, *, signed: bool = False) -> Stats:
        """RMS and mean of e; median, p95 and max of |e| (mean is signed when ``signed``)."""
        e = np.asarray(e, dtype=float)
        e = e[np.isfinite(e)]
        if len(e) == 0:
            return cls(*(float("nan"),) * 5, 0)
        ae = np.abs(e)
        return cls(
            float(np.sqrt(np.mean(e * e))),
            float(np.mean(e if signed else ae)),
            float(np.median(ae)),
            float(np.percentile(ae, 95)),
            float(ae.max()),
            len(e),
        )


def estimate_time_offset(
    t: np.ndarray, xy: np.ndarray, pp: PlannedPath, proj: Projection, window_s: float = 30.0
) -> float:
    """Constant offset tau (s) between run clock and plan time: plan time = t - tau.

    Start from the median of t_i - T(s_i), T the plan time at each sample's projection (robust
    to a wait before the start), then minimise the mean squared ATE over tau within
    +- ``window_s`` (bounded Brent search: each evaluation is one vectorised interpolation).
    """
    t_proj = np.interp(proj.s, pp.s, pp.t)
    tau0 = float(np.median(t - t_proj))

    def cost(tau: float) -> float:
        q = plan_pose_at(pp, t - tau)
        return float(np.mean(np.sum((xy - q[:, :2]) ** 2, axis=1)))

    res = minimize_scalar(
        cost, bounds=(tau0 - window_s, tau0 + window_s), method="bounded", options={"xatol": 1e-4}
    )
    return float(res.x) if cost(res.x) <= cost(tau0) else tau0


def ate(t: np.ndarray, xy: np.ndarray, pp: PlannedPath, tau: float) -> np.ndarray:
    """|p_i - planned position at plan time t_i - tau| per sample (m)."""
    q = plan_pose_at(pp, t - tau)
    return np.hypot(*(xy - q[:, :2]).T)


def rpe(track: Track, proj: Projection, delta_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose error over ``delta_m`` of driven travel: translation (m) and rotation (rad).

    For each sample i, j is the first sample having driven >= delta_m beyond i. P are the
    driven poses, Q the matched planned poses (point and path yaw, see :class:`Projection`);
    E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j). Returns |trans E| and |rot E| for every i with a j.
    Matching in space, not in time, makes RPE the local shape error; timing is ATE's job.
    """
    if len(track) < 2:
        return np.zeros(0), np.zeros(0)
    dist = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(track.xy, axis=0).T))))
    j = np.searchsorted(dist, dist + delta_m, side="left")
    i = np.flatnonzero(j < len(dist))
    j = j[i]
    if len(i) == 0:
        return np.zeros(0), np.zeros(0)

    def rel(xy: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = xy[j] - xy[i]
        c, s = np.cos(yaw[i]), np.sin(yaw[i])
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]]), wrap_angle(
            yaw[j] - yaw[i]
        )

    dp, dth_p = rel(track.xy, track.yaw)
    dq, dth_q = rel(proj.xy, proj.yaw)
    # E's translation is R(dth_q)^T (dp - dq): the same length
    return np.hypot(*(dp - dq).T), np.abs(wrap_angle(dth_p - dth_q))


def heading_error(track: Track, proj: Projection) -> np.ndarray:
    """Driven yaw minus the path's yaw at the matched point, wrapped (rad); NaN when standing."""
    e = wrap_angle(track.yaw - proj.yaw)
    return np.where(track.speed >= MOVING_MPS, e, np.nan)
