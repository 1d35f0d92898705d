"""A plan.json dict straight from a planner outcome, for tests that need a plan file."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from shapely.geometry import Polygon

from mission.config import params_to_dict
from mission.geo import EnuFrame, Origin
from mission.planfile import build_plan
from planner.params import PlanParams
from planner.pipeline import PlanOutcome
from planner.types import Problem


def plan_dict(
    outcome: PlanOutcome,
    problem: Problem,
    params: PlanParams,
    origin: Origin,
    *,
    source: str = "test",
    obstacles: Sequence[Polygon] = (),
) -> dict[str, Any]:
    """The plan as `mission plan` writes it, its weeds placed in WGS84 around ``origin``."""
    xy = problem.weeds.xy
    lat, lon, _ = EnuFrame(origin).to_geodetic(xy[:, 0], xy[:, 1])
    return build_plan(
        outcome,
        problem,
        origin=origin,
        weed_lat=lat,
        weed_lon=lon,
        params_dict=params_to_dict(params),
        survey_source=source,
        obstacle_polygons=list(obstacles),
    )
