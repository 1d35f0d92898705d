"""Build a :class:`~planner.types.Problem` from weeds already in the local frame."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planner.params import PlanParams, RobotParams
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


def confidence_radius(sigma: np.ndarray, confidence: float) -> np.ndarray:
    """Radius of the disk holding a weed with probability ``confidence``.

    A fix with 1-sigma horizontal uncertainty sigma is read as an isotropic 2-D Gaussian, so
    its distance from the fix is Rayleigh: P(d <= k sigma) = 1 - exp(-k^2 / 2), and
    k = sqrt(-2 ln(1 - confidence)) (2.45 at 95 %, 3.03 at 99 %).
    """
    k = math.sqrt(-2.0 * math.log(1.0 - confidence)) if confidence > 0 else 0.0
    return k * np.asarray(sigma, dtype=float)


def area_mask(sigma: np.ndarray, radius: np.ndarray, robot: RobotParams) -> np.ndarray:
    """Weeds planned as area targets: one tool pass cannot cover them (r_i <= 0) but the fix
    is usable (sigma <= area_max_sigma_m), with area targets on (area_confidence > 0).

    The r_i <= 0 rule is today's point-target rule, so every weed planned as a point before
    is planned exactly as before."""
    sigma = np.asarray(sigma, dtype=float)
    if robot.area_confidence <= 0:
        return np.zeros(len(sigma), dtype=bool)
    return (np.asarray(radius) <= 0) & np.isfinite(sigma) & (sigma <= robot.area_max_sigma_m)


def make_problem(
    ids: Sequence[str],
    xy: np.ndarray,
    sigma: np.ndarray | None,
    field: Polygon,
    start: Pose,
    robot: RobotParams,
    obstacles: BaseGeometry | None = None,
) -> Problem:
    """Weeds with r_i <= 0 are listed unreachable ("uncertainty") before any planner runs,
    unless they are area targets (:func:`area_mask`): those carry their confidence radius in
    ``Weeds.region`` and are swept (:mod:`planner.areas`)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    sigma_arr = np.zeros(len(xy)) if sigma is None else np.asarray(sigma, dtype=float)
    radius = coverage_radius(sigma_arr, robot)
    area = area_mask(sigma_arr, radius, robot)
    region = None
    if area.any():
        region = np.where(area, confidence_radius(sigma_arr, robot.area_confidence), 0.0)
    weeds = Weeds(
        ids=tuple(str(i) for i in ids), xy=xy, sigma=sigma_arr, radius=radius, region=region
    )
    unreachable = tuple(
        Unreachable(
            weed_index=int(i),
            weed_id=weeds.ids[i],
            reason="uncertainty",
            detail=_uncertainty_detail(float(radius[i]), float(sigma_arr[i])),
        )
        for i in np.flatnonzero((radius <= 0) & ~area)
    )
    return Problem(
        weeds=weeds, field=field, start=start, obstacles=obstacles, unreachable=unreachable
    )


def _uncertainty_detail(radius: float, sigma: float) -> str:
    if sigma > SIGMA_CAP_M:
        return f"sigma {sigma:.3g} m: the fix gives no usable position (r_i <= 0)"
    return f"r_i = {radius:.3f} m <= 0 (sigma {sigma:.3f} m)"


ROOM_SHARE_WARN = 0.1  # warn when the turning circles' centres fit in less of the field


def turn_room_warnings(field: Polygon, params: PlanParams) -> list[str]:
    """Warnings, not refusals, about a turning radius the field barely holds (empty: none).

    No circle of R fitting in the field does not make the problem infeasible: a straight pass
    needs no turn (a 3 m strip with R = 2 m and its weeds on one line plans and validates),
    and the weeds no turn reaches are the validator-checked ``no_turn_room`` ones. But a
    radius whose circles fit in only a small share of the field makes most joins leave it:
    the planners search long (minutes on ``examples/pasture`` at R = 20 m) and the plan
    usually fails validation. Checked for ``robot.turning_radius_m`` and, where larger, for
    ``behavioral.dotsp_turn_radius_m`` (the behavioral planner turns its DOTSP tail on
    ``max(dotsp, R)``). Cheap: one inward buffer per radius, the inscribed circle only for
    the text. Pure: the caller prints or records them.
    """
    if field.is_empty or field.area <= 0.0:
        return []
    robot_r = params.robot.turning_radius_m
    radii = [("robot.turning_radius_m", robot_r)]
    dotsp = params.behavioral.dotsp_turn_radius_m
    if dotsp > robot_r:
        radii.append(("behavioral.dotsp_turn_radius_m (behavioral planner)", dotsp))
    out: list[str] = []
    inscribed = None
    for key, radius in radii:
        share = field.buffer(-radius).area / field.area
        if share >= ROOM_SHARE_WARN:
            continue
        if inscribed is None:
            inscribed = shapely.maximum_inscribed_circle(field, 0.01 * radius).length
        if share <= 0.0:
            what = (
                "no circle of that radius fits in the field, so the robot cannot turn "
                "anywhere in it: only weeds on straight passes can be covered"
            )
        else:
            what = (
                f"circles of that radius fit in only {100.0 * share:.1f} % of the field, so "
                "most turns would leave it: planning can take minutes and the plan may fail "
                "validation"
            )
        out.append(
            f"{key} = {radius:g} m: {what} (the largest circle in the field has radius "
            f"{inscribed:.2f} m)"
        )
    return out
