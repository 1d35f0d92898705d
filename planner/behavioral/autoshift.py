"""Automatic behavior-shift percentage from concentric circles (thesis §2.7, Algorithm 5).

Rings of equal width are centred on the targets' centroid, the outermost one reaching the
farthest target (R_max = that distance, R_min = R_max / N). Walking outwards, the ring in which
the cumulative share of targets first exceeds the threshold picks the shift percentage from a
list running from ``shift_pct_inner`` (innermost ring: dense centre, behavior 1 pays off longer)
to ``shift_pct_outer`` (outermost ring: dense rim, hand over to behavior 2 early). The thesis's
pseudocode lists 30 -> 80 % from the inside out, but its text asks for the opposite; the text
states the intent, so the list runs inner -> outer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ShiftDecision:
    percentage: float  # coverage (%) at which behavior 1 hands over to behavior 2
    ring_index: int  # ring in which the threshold was exceeded (0 = innermost)
    radii: tuple[float, ...]  # outer radius of each ring, metres
    ring_share_pct: tuple[float, ...]  # share of targets in each ring, %


def auto_shift(
    xy: np.ndarray,
    threshold_pct: float,
    pct_inner: float,
    pct_outer: float,
    rings: int,
    centroid: np.ndarray | None = None,
) -> ShiftDecision:
    """Algorithm 5 on the target positions ``xy`` (K, 2)."""
    percentages = np.linspace(pct_inner, pct_outer, rings)
    if len(xy) == 0:
        return ShiftDecision(float(percentages[0]), 0, (0.0,) * rings, (0.0,) * rings)
    c = xy.mean(axis=0) if centroid is None else np.asarray(centroid, dtype=float)
    d = np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1])
    r_max = float(d.max())
    radii = r_max * np.arange(1, rings + 1) / rings
    if r_max > 0:
        ring = np.minimum(np.ceil(d / r_max * rings).astype(int) - 1, rings - 1)
        ring = np.maximum(ring, 0)
    else:
        ring = np.zeros(len(d), dtype=int)
    share = 100.0 * np.bincount(ring, minlength=rings) / len(xy)
    over = np.flatnonzero(np.cumsum(share) > threshold_pct)
    i = int(over[0]) if over.size else rings - 1
    return ShiftDecision(
        percentage=float(percentages[i]),
        ring_index=i,
        radii=tuple(float(r) for r in radii),
        ring_share_pct=tuple(float(p) for p in share),
    )
