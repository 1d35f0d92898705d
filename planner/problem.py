"""Build a :class:`~planner.types.Problem` from weeds already in the local frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planner.params import RobotParams
from planner.types import Pose, Problem, Unreachable, Weeds

#: Uncertainties above this (1000 km) count as this much in r_i; the weed is unreachable anyway.
SIGMA_CAP_M = 1e6


def coverage_radius(sigma: np.ndarray, robot: RobotParams) -> np.ndarray:
    """r_i = tool half-width - tracking margin - 2 sigma_i.

    The thesis (§1, "Handling Data Uncertainty") says a fix's uncertainty should define its
    region of influence but assumes perfect RTK; 2 sigma (about 95 % in one dimension) and the
    tracking margin are our reading.
    """
    # sigma is capped far beyond any tool's reach, so 2 sigma cannot overflow to inf (a GNSS
    # export may carry 1e308 or "no fix" placeholders): r_i stays a finite, negative number.
    sigma = np.minimum(np.asarray(sigma, dtype=float), SIGMA_CAP_M)
    return robot.tool_half_width_m - robot.tracking_margin_m - 2.0 * sigma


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
            detail=_uncertainty_detail(float(radius[i]), float(sigma_arr[i])),
        )
        for i in np.flatnonzero(radius <= 0)
    )
    return Problem(
        weeds=weeds, field=field, start=start, obstacles=obstacles, unreachable=unreachable
    )


def _uncertainty_detail(radius: float, sigma: float) -> str:
    if sigma > SIGMA_CAP_M:
        return f"sigma {sigma:.3g} m: the fix gives no usable position (r_i <= 0)"
    return f"r_i = {radius:.3f} m <= 0 (sigma {sigma:.3f} m)"
