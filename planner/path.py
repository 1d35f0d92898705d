"""Turning ordered poses into one sampled, drivable :class:`~planner.types.Path`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner import dubins
from planner.types import Path

# The drivable path's sampling step: every planner samples its path (and every piece spliced
# into it: lattice arcs, detours, spurs, run-outs) at most this far apart, and the field and
# clearance checks during planning sample joins as finely.
PATH_STEP_M = 0.05


def path_through(poses: np.ndarray, radius: float, step: float = PATH_STEP_M) -> Path:
    """Dubins-join consecutive poses into one continuous path sampled every <= ``step`` m.

    All N-1 joins are solved by a single vectorised :func:`planner.dubins.shortest` call and
    sampled in one pass; each joint pose appears once (the sample that starts the next join),
    so the result has no duplicated samples. Identical consecutive poses contribute nothing.
    A single pose gives a one-sample path.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) == 0:
        raise ValueError(f"poses must be a non-empty (N, 3) array, got shape {poses.shape}")
    if len(poses) == 1:
        single = poses.copy()
        single[:, 2] = dubins.wrap_angle(single[:, 2])
        return Path(poses=single, curvature=np.zeros(1))
    sol = dubins.shortest(poses[:-1], poses[1:], radius)
    n = len(poses) - 1
    if n <= _JOINS_PER_PASS:
        samples, curvature, _ = dubins.sample_many(poses[:-1], sol.word, sol.segments, radius, step)
        return Path(poses=samples, curvature=curvature)
    # A field-scale route (10^5 joins, 10^7 samples): sampled a slice of joins at a time, so
    # the vectorised pass's temporaries (some ten arrays the size of the path) stay small.
    # Each join's samples depend on that join alone: the result is the one-pass result.
    parts, curvs = [], []
    for i in range(0, n, _JOINS_PER_PASS):
        j = min(i + _JOINS_PER_PASS, n)
        xy, k, _ = dubins.sample_many(
            poses[i:j], sol.word[i:j], sol.segments[i:j], radius, step, include_end=j == n
        )
        parts.append(xy)
        curvs.append(k)
    if len(parts[-1]) == 1 and sum(len(k) for k in curvs[:-1]):
        # the last slice was all zero-length joins: its end sample repeats the curvature of
        # the last sample before it, as in one pass
        curvs[-1] = np.array([next(k for k in reversed(curvs[:-1]) if len(k))[-1]])
    return Path(poses=np.concatenate(parts), curvature=np.concatenate(curvs))


_JOINS_PER_PASS = 4096  # joins sampled in one vectorised pass (see path_through)


def concat(paths: Sequence[Path], *, tol: float = 1e-6) -> Path:
    """Join paths end to start into one path, keeping a single sample at each joint.

    At a joint the *next* path's first sample is kept (its curvature is that of the piece
    that follows; the previous path's last entry only repeats its predecessor). Empty paths
    are skipped. Raises ``ValueError`` if a path does not start within ``tol`` m of where the
    previous one ends: silently bridging a gap would hide a planning bug.
    """
    parts = [p for p in paths if len(p.poses) > 0]
    if not parts:
        raise ValueError("concat needs at least one non-empty path")
    poses: list[np.ndarray] = []
    curvature: list[np.ndarray] = []
    for i, p in enumerate(parts):
        if i + 1 < len(parts):
            gap = float(np.hypot(*(parts[i + 1].poses[0, :2] - p.poses[-1, :2])))
            if gap > tol:
                raise ValueError(f"path {i + 1} starts {gap:.3g} m from the end of path {i}")
            poses.append(p.poses[:-1])
            curvature.append(p.curvature[:-1])
        else:
            poses.append(p.poses)
            curvature.append(p.curvature)
    return Path(poses=np.concatenate(poses), curvature=np.concatenate(curvature))


def path_length(path: Path) -> float:
    """Arc length of a sampled path, metres.

    Unlike :attr:`Path.length` (sum of chords) this is exact for pieces that are circular
    arcs: a chord c at curvature k spans the arc ``2 asin(c |k| / 2) / |k|``. Straight pieces
    (k == 0) count their chord.
    """
    if len(path.poses) < 2:
        return 0.0
    chord = np.hypot(*np.diff(path.poses[:, :2], axis=0).T)
    k = np.abs(np.asarray(path.curvature[:-1], dtype=float))
    safe_k = np.where(k > 0.0, k, 1.0)
    arc = np.where(
        k > 0.0, 2.0 * np.arcsin(np.clip(0.5 * chord * safe_k, 0.0, 1.0)) / safe_k, chord
    )
    return float(arc.sum())
