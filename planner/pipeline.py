"""One planning run: planner -> coverage repair -> metrics -> independent validation.

Every planner goes through this, so every plan is repaired, measured and judged the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from planner.metrics import Metrics, compute_metrics
from planner.obstacles import clear_route
from planner.params import PlanParams
from planner.registry import get_planner
from planner.repair import repair_coverage
from planner.types import Path, PlanResult, Problem, Route, Unreachable
from planner.validate import ValidationReport, validate
from planner.waypoints import Waypoint, waypoints_from_path


@dataclass(frozen=True)
class PlanOutcome:
    result: PlanResult
    metrics: Metrics
    validation: ValidationReport
    waypoints: list[Waypoint]


def route_sample_indices(route: Route, path: Path) -> np.ndarray:
    """Index of the path sample at each route pose (the path passes through them exactly)."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(path.xy).query(route.poses[:, :2])
    return np.asarray(idx, dtype=np.intp)


def run_planner(problem: Problem, params: PlanParams, planner: str = "behavioral") -> PlanOutcome:
    """Plan, patch any coverage gap the smoothing left, clear the path of obstacles and the
    field edge, then measure and validate.

    ``compute_time_s`` covers planning, repair and clearance; validation is the judge, not
    the work. Weeds the clearance step could not reach because no radius-R turn fits where
    they are are listed unreachable ("no_turn_room"), a reason the validator re-checks.
    """
    plan_fn = get_planner(planner)
    t0 = time.perf_counter()
    raw = plan_fn(problem, params)
    route, path, repaired, added = repair_coverage(raw.route, raw.path, problem, raw.targets, params)
    route, path, clearance = clear_route(route, path, problem, params)
    compute_time = time.perf_counter() - t0
    listed = {u.weed_index for u in raw.unreachable}
    no_room = [
        Unreachable(i, problem.weeds.ids[i], "no_turn_room",
                    "no circle of the turning radius in the free space comes within r_i")
        for i in clearance.get("no_turn_room_weeds", []) if i not in listed
    ]
    result = replace(
        raw,
        route=route,
        path=path,
        unreachable=[*raw.unreachable, *no_room],
        compute_time_s=compute_time,
        trace={**raw.trace, "clearance": clearance},
        repaired_weeds=list(repaired),
        repair_length_m=float(added),
    )
    problem = replace(problem, unreachable=tuple(result.unreachable))
    metrics = compute_metrics(
        path,
        problem,
        params.robot,
        n_targets=len(result.targets),
        n_unreachable=len(result.unreachable),
        compute_time_s=compute_time,
    )
    report = validate(path, problem, params, result.unreachable)
    waypoints = waypoints_from_path(path, params.robot, through=route_sample_indices(route, path))
    return PlanOutcome(result=result, metrics=metrics, validation=report, waypoints=waypoints)
