"""``plan(problem, params)`` for the behavioral planner: targets -> behaviors -> DOTSP -> path."""

from __future__ import annotations

import time

import numpy as np

from planner.behavioral.algorithm import behavioral_order
from planner.behavioral.boundary import keep_inside
from planner.behavioral.config import Settings
from planner.dotsp import dubins_open_tour
from planner.params import PlanParams
from planner.path import concat, path_length, path_through
from planner.preprocess import make_targets
from planner.types import Path, PlanResult, Problem, Route

DOTSP = "dotsp"


def plan(problem: Problem, params: PlanParams) -> PlanResult:
    """Plan a route visiting every reachable target (thesis Algorithm 1).

    Each stage's poses are joined by Dubins paths of its own turning radius (the robot's for
    behaviors 1 and 2, ``dotsp_turn_radius_m`` for the tail) and the pieces are concatenated.
    """
    t0 = time.perf_counter()
    s = Settings.from_params(params)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    start = problem.start.as_array()
    order = behavioral_order(targets.xy, start, s, slack=targets.radius)

    pieces: list[tuple[str, np.ndarray, float, int]] = []  # name, poses, radius, steps
    last = start
    for stage in order.stages:
        poses = stage.pose_array
        pieces.append((stage.name, np.vstack([last, poses]), s.turning_radius, stage.steps))
        if len(poses):
            last = poses[-1]
    if len(order.remaining):
        tour = dubins_open_tour(order.end_pose, targets.xy[order.remaining], s.dotsp_radius)
    else:
        tour = order.end_pose.reshape(1, 3)
    pieces.append((DOTSP, tour, s.dotsp_radius, 0))

    paths: list[Path] = []
    behaviors = []
    outside = 0
    fixed_pieces = []
    last = start
    for name, poses, radius, steps in pieces:
        poses = np.vstack([last, poses[1:]])  # the previous piece's end may have a new heading
        poses, n_out = keep_inside(poses, radius, problem.field)
        outside += n_out
        last = poses[-1]
        fixed_pieces.append((name, poses, radius, steps))
        piece = path_through(poses, radius)
        paths.append(piece)
        behaviors.append(
            {
                "name": name,
                "targets": len(poses) - 1,
                "poses": len(poses) - 1,
                "route_m": round(path_length(piece), 3),
                "steps": steps,
            }
        )
    route_poses = np.vstack([start] + [poses[1:] for _, poses, _, _ in fixed_pieces])
    path = concat(paths)
    trace = {
        "shift_percentage": order.shift.percentage,
        "shift_ring": order.shift.ring_index,
        "shift_ring_radii_m": [round(r, 3) for r in order.shift.radii],
        "shift_ring_share_pct": [round(p, 2) for p in order.shift.ring_share_pct],
        "behaviors": behaviors,
        "targets_at_start": order.at_start,
        "joins_outside_field": outside,
    }
    return PlanResult(
        planner="behavioral",
        targets=targets,
        route=Route(route_poses),
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace=trace,
    )
