"""Forward and reverse motion along a sampled path (reverse spurs, issue #3).

A :class:`~planner.types.Path` may carry ``reverse``: per piece (sample i to i+1) whether the
vehicle drives it backwards, yaw unchanged. Where the direction changes (a *cusp*) the vehicle
stops. Within one direction run the path is an ordinary forward curve of the motion, so the
metrics and the validator measure each run on its own and judge the cusps separately; these
helpers give them the runs and the cusps from the flags alone.
"""

from __future__ import annotations

import numpy as np

from planner.types import Path


def reverse_pieces(path: Path) -> np.ndarray:
    """(M-1,) bool: piece i is driven in reverse. All False when ``path.reverse`` is None.

    ``reverse`` has one entry per sample like ``curvature`` (the last repeats the previous
    one); a (M-1,) array is accepted too. Any other length raises ValueError.
    """
    m = len(path.poses)
    n = max(m - 1, 0)
    if path.reverse is None:
        return np.zeros(n, dtype=bool)
    rev = np.asarray(path.reverse, dtype=bool).reshape(-1)
    if len(rev) not in (m, n):
        raise ValueError(f"reverse has {len(rev)} entries for a path of {m} samples")
    return rev[:n].copy()


def has_reverse(path: Path) -> bool:
    return path.reverse is not None and bool(np.any(path.reverse))


def cusp_samples(rev: np.ndarray) -> np.ndarray:
    """Sample indices j where piece j-1 and piece j have opposite directions."""
    rev = np.asarray(rev, dtype=bool)
    return np.flatnonzero(rev[1:] != rev[:-1]) + 1


def direction_runs(rev: np.ndarray, m: int) -> list[tuple[int, int, bool]]:
    """(first sample, last sample, reverse) of each run of one direction; neighbouring runs
    share their cusp sample. A path of fewer than two samples is one forward run."""
    if m < 2:
        return [(0, max(m - 1, 0), False)]
    cut = cusp_samples(rev)
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [m - 1]])
    return [(int(s), int(e), bool(rev[s])) for s, e in zip(starts, ends, strict=True)]


def reverse_runs(rev: np.ndarray) -> list[list[int]]:
    """[first piece, end piece) of each run of reverse pieces (the compact form plan.json
    stores)."""
    rev = np.asarray(rev, dtype=bool)
    if not rev.any():
        return []
    m = np.concatenate(([False], rev, [False])).astype(np.int8)
    d = np.diff(m)
    return [
        [int(s), int(e)]
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True)
    ]


def flags_from_runs(runs: list[list[int]], m: int) -> np.ndarray | None:
    """Inverse of :func:`reverse_runs`: the (M,) per-sample flags, or None when no run."""
    if not runs:
        return None
    rev = np.zeros(max(m, 1), dtype=bool)
    for s, e in runs:
        rev[s:e] = True
    if m >= 2:
        rev[-1] = rev[-2]
    return rev
