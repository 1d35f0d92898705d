"""Hand-built test paths: exact lines and circular arcs sampled along the arc length.

Independent of planner/dubins.py on purpose: metrics and validation are checked against
geometry whose answers are known in closed form.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner.types import Path


def advance(pose: np.ndarray, kappa: float, ds: np.ndarray) -> np.ndarray:
    """Poses reached from ``pose`` after arc lengths ``ds`` at constant curvature ``kappa``."""
    x, y, th = pose
    ds = np.asarray(ds, dtype=float)
    if kappa == 0.0:
        return np.stack([x + ds * np.cos(th), y + ds * np.sin(th), np.full_like(ds, th)], axis=-1)
    t = th + kappa * ds
    return np.stack(
        [x + (np.sin(t) - np.sin(th)) / kappa, y - (np.cos(t) - np.cos(th)) / kappa, t], axis=-1
    )


def build_path(
    segments: Sequence[tuple[str, float]],
    *,
    radius: float = 2.0,
    step: float = 0.05,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Path:
    """Sample a chain of 'S' (straight), 'L' / 'R' (arcs of ``radius``) every ``step`` metres.

    ``segments`` is a list of (kind, length in metres). Samples fall at k * step along the
    whole chain (so they need not hit segment joins) plus the very end. ``Path.curvature`` is
    left at zero on purpose: the judges must not read it.
    """
    kappas = [{"S": 0.0, "L": 1.0 / radius, "R": -1.0 / radius}[k] for k, _ in segments]
    lengths = np.array([float(n) for _, n in segments])
    bounds = np.concatenate(([0.0], np.cumsum(lengths)))
    total = bounds[-1]
    s = np.arange(0.0, total, step)
    if total - s[-1] > 1e-9:
        s = np.append(s, total)
    seg_start = [np.asarray(start, dtype=float)]
    for kappa, n in zip(kappas, lengths, strict=True):
        seg_start.append(advance(seg_start[-1], kappa, np.array([n]))[0])
    which = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, len(segments) - 1)
    poses = np.empty((len(s), 3))
    for j, kappa in enumerate(kappas):
        sel = which == j
        poses[sel] = advance(seg_start[j], kappa, s[sel] - bounds[j])
    return Path(poses=poses, curvature=np.zeros(len(s)))
