"""Build a :class:`~planner.types.Problem` from weeds already in the local frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planner.params import ParamError, PlanParams, RobotParams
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


def check_fits_field(field: Polygon, params: PlanParams) -> None:
    """Refuse a turning radius no circle of which fits in the field (``ParamError`` naming
    ``robot.turning_radius_m``).

    The robot could not turn anywhere: every join between two weeds would leave the field, and
    the planners would search long (minutes at R = 20 m in a 45 m-wide field) for a plan that
    cannot validate. Cheap: one inward buffer; the inscribed circle only for the message.
    """
    radius = params.robot.turning_radius_m
    if field.is_empty or not field.buffer(-radius).is_empty:
        return
    inscribed = shapely.maximum_inscribed_circle(field, 0.01 * radius).length
    raise ParamError(
        "robot.turning_radius_m",
        f"= {radius:g} m: no circle of that radius fits in the field (the largest circle in it "
        f"has radius {inscribed:.2f} m), so the robot could not turn anywhere and every weed "
        "would be unreachable; use a larger field or check the radius",
    )
