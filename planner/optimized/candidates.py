"""Candidate poses for each target of an ordered sequence: where and how to pass it.

A target is a disk (its centre and slack): passing anywhere within the slack covers all its
weeds. So besides the centre we offer the two points of the disk, ``offset_fraction`` of
the slack away, across the local direction of travel; at a corner the inner one cuts it.
Headings are the directions that make straight driving possible -- the chords arriving at
and leaving the target and their bisector, small deviations from the bisector, optionally
a sweep axis -- plus a coarse absolute grid so the DP can always find a drivable loop.
"""

from __future__ import annotations

import numpy as np

from geodesy.angles import wrap_angle


def _directions(start_xy: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Direction of the chord arriving at and leaving each target (the last leaves as it came)."""
    seq = np.vstack([np.asarray(start_xy, dtype=float).reshape(1, 2), xy])
    step = np.diff(seq, axis=0)
    arrive = np.arctan2(step[:, 1], step[:, 0])
    leave = np.append(arrive[1:], arrive[-1:])
    return arrive, leave


def candidate_poses(
    start_xy: np.ndarray,
    xy: np.ndarray,
    slack: np.ndarray,
    *,
    deltas_rad: tuple[float, ...],
    grid: int,
    offset_fraction: float,
    offsets: bool = True,
    axis: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(K, C, 3) candidate poses and a (K, C) validity mask for ordered targets ``xy``.

    ``axis`` (K,) optionally adds a preferred heading per target (e.g. a strip's direction)
    with the same deviations as the bisector.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    k = len(xy)
    arrive, leave = _directions(start_xy, xy)
    turn = wrap_angle(leave - arrive)
    bis = arrive + turn / 2.0
    yaws = [arrive, leave, bis]
    for d in deltas_rad:
        yaws += [bis + d, bis - d]
    if axis is not None:
        axis = np.asarray(axis, dtype=float).reshape(k)
        yaws.append(axis)
        for d in deltas_rad:
            yaws += [axis + d, axis - d]
    if grid > 0:
        g = np.arange(grid) * (2.0 * np.pi / grid)
        yaws += [np.full(k, a) for a in g]
    yaw = wrap_angle(np.stack(yaws, axis=1))  # (K, H)

    # Pass-by points: across the bisector, the inner side of the corner first.
    side = np.where(turn >= 0.0, 1.0, -1.0)
    normal = np.stack([-np.sin(bis), np.cos(bis)], axis=1) * side[:, None]
    a = offset_fraction * np.maximum(np.asarray(slack, dtype=float).reshape(k), 0.0)
    pts = [xy]
    if offsets:
        pts += [xy + a[:, None] * normal, xy - a[:, None] * normal]
    pos = np.stack(pts, axis=1)  # (K, P, 2)
    p, h = pos.shape[1], yaw.shape[1]
    cand = np.empty((k, p, h, 3))
    cand[..., :2] = pos[:, :, None, :]
    cand[..., 2] = yaw[:, None, :]
    cand = cand.reshape(k, p * h, 3)
    valid = np.ones((k, p * h), dtype=bool)
    if offsets:  # targets without slack: the offset points are the centre again
        no_slack = a <= 0.0
        valid[no_slack, h:] = False
    return cand, valid
