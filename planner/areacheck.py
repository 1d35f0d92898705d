"""Is each area target's region swept? The check the validator and the metrics share.

Independent of :mod:`planner.areas` (it never looks at sweep points): the region of an area
weed is the disk of radius ``Weeds.region`` around its fix, sampled on a square grid of
``GRID_M`` plus its rim every ``RIM_M``. A region is

- *swept by the tool* when every sample lies within r = tool half-width - tracking margin of
  the path polyline (the point weeds' coverage rule, ``planner.geometry.within_reach``), and
- *seen by the camera* when every sample lies inside the camera footprint (``camera_width_m``
  across, ``camera_length_m`` along, centred ``camera_offset_m`` ahead of the tool centre,
  turned with the pose's yaw) at some path sample.

Holes in the swept area narrower than the grid step can pass unnoticed; the sweep points'
construction leaves none (its proof is in planner.areas), so the grid only has to catch a
planner or repair that drove elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.geometry import COVER_EPS_M, distance_to_polyline
from planner.params import RobotParams
from planner.types import Weeds

GRID_M = 0.05  # interior sample spacing
RIM_M = 0.01  # rim sample spacing
_CHUNK = 4_000_000  # samples x poses evaluated at once


@dataclass(frozen=True)
class RegionCheck:
    """Per checked area weed: the share of its region's samples the tool / camera missed."""

    index: np.ndarray  # (K,) weed indices
    tool_missed: np.ndarray  # (K,) share of samples farther than r from the path
    camera_missed: np.ndarray  # (K,) share of samples never inside the camera footprint
    worst_m: np.ndarray  # (K,) largest sample distance to the path

    @property
    def swept(self) -> np.ndarray:
        return (self.tool_missed == 0) & (self.camera_missed == 0)


def region_samples(centre: np.ndarray, rho: float) -> np.ndarray:
    """Grid points inside the disk and points on its rim (K, 2)."""
    k = int(math.ceil(rho / GRID_M))
    g = np.arange(-k, k + 1) * GRID_M
    gx, gy = np.meshgrid(g, g)
    inside = gx**2 + gy**2 <= rho * rho
    n_rim = max(8, int(math.ceil(2.0 * math.pi * rho / RIM_M)))
    t = np.arange(n_rim) * (2.0 * math.pi / n_rim)
    rim = rho * np.stack([np.cos(t), np.sin(t)], axis=1)
    pts = np.concatenate([np.stack([gx[inside], gy[inside]], axis=1), rim])
    return pts + np.asarray(centre, dtype=float)[None, :2]


def _camera_seen(q: np.ndarray, poses: np.ndarray, robot: RobotParams) -> np.ndarray:
    """Which samples q (K, 2) lie in the camera footprint at any of the poses (P, 3)."""
    seen = np.zeros(len(q), dtype=bool)
    if len(poses) == 0:
        return seen
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    cx = poses[:, 0] + robot.camera_offset_m * c
    cy = poses[:, 1] + robot.camera_offset_m * s
    hl, hw = robot.camera_length_m / 2.0 + 1e-9, robot.camera_width_m / 2.0 + 1e-9
    step = max(1, _CHUNK // max(len(q), 1))
    for lo in range(0, len(poses), step):
        sl = slice(lo, lo + step)
        dx = q[:, None, 0] - cx[None, sl]
        dy = q[:, None, 1] - cy[None, sl]
        along = dx * c[None, sl] + dy * s[None, sl]
        lat = -dx * s[None, sl] + dy * c[None, sl]
        seen |= ((np.abs(along) <= hl) & (np.abs(lat) <= hw)).any(axis=1)
    return seen


def check_regions(
    poses: np.ndarray, weeds: Weeds, robot: RobotParams, mask: np.ndarray | None = None
) -> RegionCheck:
    """Check the regions of the area weeds selected by ``mask`` (default: all of them)."""
    area = weeds.area_mask if mask is None else (weeds.area_mask & np.asarray(mask, dtype=bool))
    idx = np.flatnonzero(area)
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    k = len(idx)
    tool_missed, cam_missed, worst = np.zeros(k), np.zeros(k), np.zeros(k)
    if k == 0:
        return RegionCheck(idx, tool_missed, cam_missed, worst)
    reach = robot.tool_half_width_m - robot.tracking_margin_m
    samples = [region_samples(weeds.xy[i], float(weeds.region[i])) for i in idx.tolist()]
    d = distance_to_polyline(np.concatenate(samples), poses[:, :2])
    tree = cKDTree(poses[:, :2]) if len(poses) else None
    far = math.hypot(
        abs(robot.camera_offset_m) + robot.camera_length_m / 2.0, robot.camera_width_m / 2.0
    )
    start = 0
    for n, (i, q) in enumerate(zip(idx.tolist(), samples, strict=True)):
        dq = d[start : start + len(q)]
        start += len(q)
        tool_missed[n] = float(np.mean(dq > reach + COVER_EPS_M))
        worst[n] = float(dq.max())
        near = (
            [] if tree is None else tree.query_ball_point(weeds.xy[i], float(weeds.region[i]) + far)
        )
        seen = _camera_seen(q, poses[np.asarray(near, dtype=int)], robot)
        cam_missed[n] = float(np.mean(~seen))
    return RegionCheck(idx, tool_missed, cam_missed, worst)
