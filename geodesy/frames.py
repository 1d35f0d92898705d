"""Geometry in the local ENU frame that every layer shares: points seen from a moving pose.

The tool simulator (link/), the log analysis (replay/) and the companion's trigger logic
(mission/) all ask the same question: where is a weed relative to the tool centre, along the
heading and across it? One vectorised formula here keeps their sign conventions identical;
it lives in this leaf package because link/ and replay/ may not import each other.

Frame: x east, y north, yaw radians counter-clockwise from east.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def along_lateral(pose_xy_yaw: ArrayLike, points: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(along, lateral) of ``points`` in the frame of ``pose_xy_yaw``: + ahead, + left.

    ``pose_xy_yaw`` is (..., 3) as (x, y, yaw) and ``points`` (..., 2) as (x, y); the leading
    dimensions broadcast (one pose against N points, or N poses against N points). The result
    is the point rotated into the pose's frame: along = d . (cos yaw, sin yaw), lateral =
    d . (-sin yaw, cos yaw), with d = point - pose position.
    """
    pose = np.asarray(pose_xy_yaw, dtype=float)
    pts = np.asarray(points, dtype=float)
    if pose.shape[-1:] != (3,) or pts.shape[-1:] != (2,):
        raise ValueError(
            f"expected poses (..., 3) and points (..., 2), got {pose.shape} and {pts.shape}"
        )
    dx = pts[..., 0] - pose[..., 0]
    dy = pts[..., 1] - pose[..., 1]
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    return dx * c + dy * s, dy * c - dx * s


__all__ = ["along_lateral"]
