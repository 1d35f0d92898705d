"""The behavioral planner with the thesis's obstacle variant (Algorithm 7), as a wrapper.

Runs :func:`planner.behavioral.planner.plan` unchanged, then: the behaviors' route (behaviors 1
and 2) is post-processed straight move by straight move with Algorithm 10
(:func:`~planner.obstacles.legs.avoid_route`), the DOTSP tail is replaced by Algorithm 11
(:func:`~planner.obstacles.legs.route_tail`) over the same points plus any the step-backs gave
up, route poses lying in the keep-out are moved onto its edge, and the Dubins path through it
all is made admissible by :func:`~planner.obstacles.clearance.clear_route` (past the thesis:
its arcs, not only its straight moves, keep the clearance). Targets are returned adjusted
(:func:`~planner.obstacles.cspace.adjust_targets`) so later coverage repair aims outside the
keep-out. Without obstacles it is the behavioral planner (plus field containment).

It lives here, not in planner/obstacles, so the dependency runs one way: behavioral uses the
obstacle machinery; the obstacle package knows no planner.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from planner.behavioral.planner import DOTSP
from planner.behavioral.planner import plan as behavioral_plan
from planner.obstacles.clearance import clear_route
from planner.obstacles.cspace import adjust_targets
from planner.obstacles.legs import ObstacleContext, avoid_route, route_tail
from planner.params import PlanParams
from planner.path import path_through
from planner.types import PlanResult, Problem, Route


def plan(problem: Problem, params: PlanParams) -> PlanResult:
    t0 = time.perf_counter()
    raw = behavioral_plan(problem, params)
    if problem.obstacles is None or problem.obstacles.is_empty:
        route, path, clear = clear_route(raw.route, raw.path, problem, params)
        return replace(
            raw,
            route=route,
            path=path,
            compute_time_s=time.perf_counter() - t0,
            trace={**raw.trace, "clearance": clear},
        )
    ctx = ObstacleContext.of(problem, params)
    poses = np.asarray(raw.route.poses, dtype=float)
    n_tail = sum(b["poses"] for b in raw.trace.get("behaviors", []) if b.get("name") == DOTSP)
    head, tail = poses[: len(poses) - n_tail], poses[len(poses) - n_tail :]
    bad = ~ctx.space.admissible(head[:, :2])
    bad[0] = False
    head = head.copy()
    head[bad, :2] = ctx.space.project(head[bad, :2])
    route_head, requeued = avoid_route(head, ctx)
    tail_xy = np.vstack([tail[:, :2], requeued[:, :2]])
    tail_xy = ctx.space.project(tail_xy) if len(tail_xy) else tail_xy
    route_tail_poses = route_tail(route_head[-1], tail_xy, ctx)
    all_poses = np.vstack([route_head, route_tail_poses]) if len(route_tail_poses) else route_head
    keep = np.ones(len(all_poses), dtype=bool)
    keep[1:] = np.hypot(*np.diff(all_poses[:, :2], axis=0).T) > 1e-9  # no repeated poses
    all_poses = all_poses[keep]
    path = path_through(all_poses, params.robot.turning_radius_m)
    route, path, clear = clear_route(Route(all_poses), path, problem, params)
    targets = adjust_targets(raw.targets, problem, params)
    trace = {
        **raw.trace,
        "obstacles": {
            **ctx.trace,
            "requeued_by_step_back": int(len(requeued)),
            "tail_points": int(len(tail_xy)),
        },
        "clearance": clear,
    }
    return replace(
        raw,
        targets=targets,
        route=route,
        path=path,
        compute_time_s=time.perf_counter() - t0,
        trace=trace,
    )
