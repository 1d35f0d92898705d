"""``plan(problem, params)`` for the behavioral planner: targets -> behaviors -> DOTSP -> path."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from planner.behavioral.algorithm import behavioral_order
from planner.behavioral.boundary import keep_inside
from planner.behavioral.config import Settings
from planner.dotsp import dubins_open_tour
from planner.obstacles.legs import ObstacleContext
from planner.params import PlanParams
from planner.path import PATH_STEP_M, concat, path_length, path_through
from planner.preprocess import make_targets
from planner.types import PlanResult, Problem, Route

DOTSP = "dotsp"


@dataclass(frozen=True)
class _Piece:
    name: str
    poses: np.ndarray  # (n + 1, 3): the previous piece's last pose, then this stage's poses
    radius: float
    steps: int


def plan(problem: Problem, params: PlanParams) -> PlanResult:
    """Plan a route visiting every reachable target (thesis Algorithm 1).

    Each stage's poses are joined by Dubins paths of its own turning radius (the robot's for
    behaviors 1 and 2, ``dotsp_turn_radius_m`` for the tail), with headings re-chosen where a
    join would leave the field, and the pieces are concatenated.
    """
    t0 = time.perf_counter()
    s = Settings.from_params(params)
    if problem.obstacles is not None and not problem.obstacles.is_empty:
        s = replace(s, line_of_sight=ObstacleContext.of(problem, params).line_of_sight)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    start = problem.start.as_array()
    order = behavioral_order(targets.xy, start, s, slack=targets.radius)

    stages = [(st.name, st.pose_array, s.turning_radius, st.steps) for st in order.stages]
    tail = targets.xy[order.remaining]
    tour = dubins_open_tour(order.end_pose, tail, s.dotsp_radius)[1:] if len(tail) else None
    stages.append((DOTSP, np.zeros((0, 3)) if tour is None else tour, s.dotsp_radius, 0))

    # Fix headings over the whole route at once: a stage's first join may need a new heading
    # at the previous stage's last pose.
    route = np.vstack([start] + [poses for _, poses, _, _ in stages])
    join_radius = np.concatenate([np.full(len(poses), r) for _, poses, r, _ in stages])
    route, outside = keep_inside(route, join_radius, problem.field)
    pieces: list[_Piece] = []
    first = 0
    for name, poses, radius, steps in stages:
        pieces.append(_Piece(name, route[first : first + len(poses) + 1], radius, steps))
        first += len(poses)

    paths = [path_through(p.poses, p.radius, PATH_STEP_M) for p in pieces]
    path = concat(paths)
    trace = {
        "shift_percentage": order.shift.percentage,
        "shift_ring": order.shift.ring_index,
        "shift_ring_radii_m": [round(r, 3) for r in order.shift.radii],
        "shift_ring_share_pct": [round(p, 2) for p in order.shift.ring_share_pct],
        "behaviors": [
            {
                "name": p.name,
                "targets": len(p.poses) - 1,
                "poses": len(p.poses) - 1,
                "route_m": round(path_length(pp), 3),
                "steps": p.steps,
            }
            for p, pp in zip(pieces, paths, strict=True)
        ],
        "targets_at_start": order.at_start,
        "joins_outside_field": outside,
    }
    return PlanResult(
        planner="behavioral",
        targets=targets,
        route=Route(route),
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace=trace,
    )
