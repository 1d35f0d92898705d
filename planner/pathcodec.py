"""The sampled path as its pieces: straight and arc runs with their parameters (issue 18).

A path of a 100 000-weed field is millions of samples 0.05 m apart; written as one
``[x, y, yaw]`` triple each, the plan file ran to hundreds of megabytes. Every planner builds
its path from constant-curvature runs sampled at an even step (Dubins joins, lattice arcs,
detours, spurs, run-outs: :mod:`planner.path`), so a run is stored once as

    ``[x, y, yaw, kappa, ds, n]``

its first sample (the pose, exactly as the planner made it), its signed curvature (1/m), the
signed arc length of each step (negative where the path is driven backwards) and its number
of samples: sample k = 0 … n − 1 of the run is ``dubins.advance(pose, kappa, k ds)`` with the
yaw wrapped to [−π, π) (sample 0 is the pose itself). The pieces follow each other, so the
samples of the path are those of piece 0, then piece 1, … (the last piece ends with the
path's last sample). A sample that fits no run is a piece of its own (``n = 1``), so any path
can be written; the writer checks that :func:`decode` gives back every sample within
:data:`TOL_M` (position) and :data:`TOL_RAD` (yaw) and stores a run sample by sample where
it would not. docs/plan-format.md describes the format.
"""

from __future__ import annotations

import numpy as np

from geodesy.angles import wrap_angle
from planner.dubins import advance
from planner.geometry import BLOCK_POINTS

TOL_M = 1e-9  # a decoded sample lies within a nanometre of the planner's ...
TOL_RAD = 1e-9  # ... and faces the same way to a nanoradian
STEP_TOL_M = 1e-9  # steps this close in arc length belong to one run
PIECE_FIELDS = ("x", "y", "yaw", "kappa", "ds", "n")


def decode(pieces: np.ndarray) -> np.ndarray:
    """(M, 3) samples of ``pieces`` (P, 6); see the module docstring."""
    pieces = np.asarray(pieces, dtype=float).reshape(-1, 6)
    if len(pieces) == 0:
        return np.zeros((0, 3))
    n = pieces[:, 5].astype(np.int64)
    first = np.cumsum(n) - n
    total = int(n.sum())
    out = np.empty((total, 3))
    # In blocks of samples (millions at field scale: the per-sample temporaries of one pass
    # were several times the path); every sample is computed the same way either way.
    for s in range(0, total, BLOCK_POINTS):
        j = np.arange(s, min(s + BLOCK_POINTS, total))
        piece = np.searchsorted(first, j, side="right") - 1  # the piece sample j belongs to
        k = j - first[piece]
        block = advance(pieces[piece, :3], pieces[piece, 3], k * pieces[piece, 4])
        block[:, 2] = wrap_angle(block[:, 2])
        out[j[0] : j[-1] + 1] = block
    out[first] = pieces[:, :3]  # sample 0 of every piece is its pose, bit for bit
    return out


def encode(poses: np.ndarray, curvature: np.ndarray, reverse: np.ndarray | None) -> np.ndarray:
    """Pieces (P, 6) whose :func:`decode` gives ``poses`` back within TOL_M / TOL_RAD.

    ``curvature[i]`` is the curvature of the step from sample i to i + 1 as the planner made
    it (:class:`planner.types.Path`), ``reverse[i]`` whether that step is driven backwards.
    Consecutive steps of one curvature, direction and arc length form a run; a run that does
    not decode within the tolerance is stored sample by sample.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    m = len(poses)
    if m == 0:
        return np.zeros((0, 6))
    if m == 1:
        return np.array([[*poses[0], 0.0, 0.0, 1.0]])
    kappa = np.asarray(curvature, dtype=float)[: m - 1]
    back = np.zeros(m - 1, dtype=bool) if reverse is None else np.asarray(reverse)[: m - 1]
    ds = _step_arc(poses, kappa) * np.where(back, -1.0, 1.0)
    # A run breaks where the curvature, the direction or the step length changes.
    brk = np.ones(m - 1, dtype=bool)
    brk[1:] = (
        (kappa[1:] != kappa[:-1])
        | (back[1:] != back[:-1])
        | (np.abs(ds[1:] - ds[:-1]) > STEP_TOL_M)
    )
    start = np.flatnonzero(brk)  # first step of each run
    count = np.diff(np.append(start, m - 1))  # steps per run
    run_ds = np.add.reduceat(ds, start) / count
    pieces = np.column_stack(
        [poses[start], kappa[start], run_ds, count.astype(float)]
    )  # each run's samples: its first .. one before the next run's first
    pieces = np.vstack([pieces, [*poses[-1], 0.0, 0.0, 1.0]])
    bad = _misfit_runs(pieces, poses)
    if len(bad):
        pieces = _split(pieces, poses, bad)
    return pieces


def _step_arc(poses: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Arc length of each step (chord c at curvature k spans 2 asin(c |k| / 2) / |k|)."""
    chord = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    k = np.abs(kappa)
    safe = np.where(k > 0.0, k, 1.0)
    return np.where(k > 0.0, 2.0 * np.arcsin(np.clip(0.5 * chord * safe, 0.0, 1.0)) / safe, chord)


def _misfit_runs(pieces: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Indices of the pieces with a decoded sample off the original beyond the tolerance."""
    got = decode(pieces)
    off = np.hypot(got[:, 0] - poses[:, 0], got[:, 1] - poses[:, 1]) > TOL_M
    off |= np.abs(wrap_angle(got[:, 2] - poses[:, 2])) > TOL_RAD
    n = pieces[:, 5].astype(np.int64)
    owner = np.repeat(np.arange(len(pieces)), n)
    return np.unique(owner[off])


def _split(pieces: np.ndarray, poses: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """``pieces`` with each of ``bad`` replaced by one single-sample piece per sample."""
    n = pieces[:, 5].astype(np.int64)
    first = np.cumsum(n) - n
    parts: list[np.ndarray] = []
    prev = 0
    for b in bad.tolist():
        parts.append(pieces[prev:b])
        s = poses[first[b] : first[b] + n[b]]
        single = np.zeros((len(s), 6))
        single[:, :3] = s
        single[:, 5] = 1.0
        parts.append(single)
        prev = b + 1
    parts.append(pieces[prev:])
    return np.vstack(parts)


__all__ = ["PIECE_FIELDS", "STEP_TOL_M", "TOL_M", "TOL_RAD", "decode", "encode"]
