"""Plan the rest of a mission: the plan's weeds minus those already done, from a new start.

Both a resumed run (``mission run --resume``) and a revisit pass at the end of a run need the
same thing: the weeds the tool has not reported extracted, planned from where the vehicle
stands now, with the plan's own planner, robot parameters, field and obstacles. The new plan
keeps the plan's whole weed list in the same order (the CAN ``WeedIndex`` and a log's
``weed_index`` keep meaning the same weed across the runs of one mission) and lists the done
weeds in ``unreachable`` with reason ``extracted``: the plan does not cover them, and the path
validator accepts that reason without geometry (the logs, not the field, say they are done).
"""

from __future__ import annotations

from collections.abc import Collection

import numpy as np
from shapely.geometry import Polygon

from mission.errors import MissionError
from planner.plandoc import PlanDocument
from planner.registry import DEFAULT_PLANNER, PLANNERS
from planner.types import Pose, Unreachable

DONE_REASON = "extracted"  # unreachable[].reason of a weed an earlier run extracted


def remaining_ids(plan: PlanDocument, done: Collection[str]) -> list[str]:
    """The weeds the plan covers (not listed unreachable) that are not done, in plan order."""
    skip = plan.unreachable_ids() | set(done)
    return [w.id for w in plan.weeds if w.id not in skip]


def plan_rest(
    plan: PlanDocument, done: Collection[str], start: Pose, *, detail: str = ""
) -> PlanDocument:
    """The plan for the weeds not in ``done``, from ``start`` (the tool centre's pose now).

    Planned like ``mission plan`` plans: keep-out zones and the field as in the plan, weeds no
    admissible tool position covers listed unreachable again, then the plan's planner; the
    acceptance radius stays the plan's (the vehicle is set to it). Raises MissionError when
    the start is not a place a plan can start from (outside the field or in an obstacle's
    safe margin)."""
    from shapely.geometry import Point
    from shapely.ops import unary_union

    from mission.certify import plan_acceptance_radius
    from mission.commands.plan import with_acceptance_radius
    from mission.planfile import build_plan, plan_origin
    from planner.pipeline import run_planner
    from planner.problem import make_problem

    params = plan.robot
    field = Polygon(plan.field.enu, plan.field.holes_enu)
    polygons = [Polygon(o.enu, o.holes_enu) for o in plan.obstacles]
    obstacles = unary_union(polygons) if polygons else None
    if not field.covers(Point(start.x, start.y)):
        raise MissionError(
            f"the vehicle ({start.x:.2f}, {start.y:.2f}) is outside the plan's field: "
            "cannot plan the rest from there"
        )
    if obstacles is not None:
        from planner.obstacles.cspace import grow

        if grow(obstacles, params.obstacles.safe_margin_m).contains(Point(start.x, start.y)):
            raise MissionError(
                f"the vehicle ({start.x:.2f}, {start.y:.2f}) is inside an obstacle's safe "
                "margin: cannot plan the rest from there"
            )
    ids = [w.id for w in plan.weeds]
    xy = np.array([[w.x, w.y] for w in plan.weeds], dtype=float).reshape(-1, 2)
    sigma = np.array([w.sigma for w in plan.weeds], dtype=float)
    problem = make_problem(ids, xy, sigma, field, start, params.robot, obstacles)
    if obstacles is not None:
        from planner.obstacles import mark_unreachable

        problem = mark_unreachable(problem, params)
    done = set(done)
    listed = {u.weed_index for u in problem.unreachable}
    extra = [
        Unreachable(i, wid, DONE_REASON, detail or "reported extracted by an earlier run")
        for i, wid in enumerate(ids)
        if wid in done and i not in listed
    ]
    merged = sorted((*problem.unreachable, *extra), key=lambda u: u.weed_index)
    from dataclasses import replace

    problem = replace(problem, unreachable=tuple(merged))
    planner = plan.planner if plan.planner in PLANNERS else DEFAULT_PLANNER
    outcome = run_planner(problem, params, planner)
    source = plan.survey.source if plan.survey is not None else "plan"
    rest = build_plan(
        outcome,
        problem,
        origin=plan_origin(plan),
        weed_lat=np.array([w.lat for w in plan.weeds], dtype=float),
        weed_lon=np.array([w.lon for w in plan.weeds], dtype=float),
        params_dict=plan.to_dict()["robot"],
        survey_source=source,
        obstacle_polygons=polygons,
        obstacle_names=[o.name for o in plan.obstacles],
        warnings=list(plan.warnings),
        far_origin=bool(plan.origin.far_origin),
    )
    return with_acceptance_radius(rest, plan_acceptance_radius(plan))
