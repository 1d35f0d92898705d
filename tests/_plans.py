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
from planner.plandoc import PlanDocument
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
    """The plan as `mission plan` writes it (the JSON dict, for tests that edit it), its weeds
    placed in WGS84 around ``origin``."""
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
    ).to_dict()


# What a plan document needs (planner.plandoc) that a test's partial plan may leave out.
_REQUIRED: dict[str, Any] = {
    "format": "weed-mission-plan",
    "version": 1,
    "origin": {"lat": 45.0, "lon": 7.0, "alt": 0.0},
    "robot": {},
    "start": {"x": 0.0, "y": 0.0, "yaw": 0.0},
    "field": {"enu": [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]},
    "weeds": [],
    "path": {"poses": []},
    "waypoints": [],
}


def complete_plan(partial: dict[str, Any]) -> dict[str, Any]:
    """``partial`` (a test's plan with only the parts the code under test reads) as a whole
    plan dict: the missing required parts filled in, weeds and waypoints given a lat/lon of 0."""
    plan = {**_REQUIRED, **partial}
    plan["weeds"] = [{"lat": 0.0, "lon": 0.0, **w} for w in plan["weeds"]]
    plan["waypoints"] = [{"lat": 0.0, "lon": 0.0, **w} for w in plan["waypoints"]]
    return plan


def plan_document(partial: dict[str, Any]) -> PlanDocument:
    """:func:`complete_plan` as the typed document."""
    return PlanDocument.from_dict(complete_plan(partial))


def path_poses(plan: dict[str, Any]) -> list[list[float]]:
    """The path samples of a plan dict, whether written as ``path.pieces`` (version 2) or
    ``path.poses`` (version 1), as lists."""
    from planner.plandoc import PlanPath

    return PlanPath.from_dict(plan["path"]).poses.tolist()


def set_path_poses(plan: dict[str, Any], poses: Any) -> None:
    """Give a plan dict the path ``poses`` (written sample by sample, ``path.poses``, which
    every version reads), in place of its pieces or poses; other path keys are kept."""
    rest = {k: v for k, v in plan["path"].items() if k not in ("poses", "pieces")}
    plan["path"] = {"poses": [list(p) for p in poses], **rest}
