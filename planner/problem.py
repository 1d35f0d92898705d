"""Build a :class:`~planner.types.Problem` from weeds already in the local frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planner.params import RobotParams
from planner.types import Pose, Problem, Unreachable, Weeds


def coverage_radius(sigma: np.ndarray, robot: RobotParams) -> np.ndarray:
    """r_i = tool half-width - tracking margin - 2 sigma_i.

    The thesis (§1, "Handling Data Uncertainty") says a fix's uncertainty should define its
    region of influence but assumes perfect RTK; 2 sigma (about 95 % in one dimension) and the
    tracking margin are our reading.
    """
    return robot.tool_half_width_m - robot.tracking_margin_m - 2.0 * np.asarray(sigma, dtype=float)


def make_problem(
    ids: Sequence[str],
    xy: np.ndarray,
    sigma: np.ndarray | None,
    field: Polygon,
    start: Pose,
    robot: RobotParams,
    obstacles: BaseGeometry | None = None,
) -> Problem:
    """Weeds with r_i <= 0 are listed unreachable ("uncertainty") before any planner runs."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    sigma_arr = np.zeros(len(xy)) if sigma is None else np.asarray(sigma, dtype=float)
    radius = coverage_radius(sigma_arr, robot)
    weeds = Weeds(ids=tuple(str(i) for i in ids), xy=xy, sigma=sigma_arr, radius=radius)
    unreachable = tuple(
        Unreachable(
            weed_index=int(i),
            weed_id=weeds.ids[i],
            reason="uncertainty",
            detail=f"r_i = {radius[i]:.3f} m <= 0 (sigma {sigma_arr[i]:.3f} m)",
        )
        for i in np.flatnonzero(radius <= 0)
    )
    return Problem(
        weeds=weeds, field=field, start=start, obstacles=obstacles, unreachable=unreachable
    )
