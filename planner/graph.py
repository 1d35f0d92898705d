"""The thesis's chapter-9 graph-search baseline: targets as nodes, Dubins lengths as edge costs.

Chapter 9 describes it only as "points of interest (weeds and clusters of weeds) treated as
nodes, paths between them as edges; a graph search finds an optimal path that covers all nodes
while adhering to the non-holonomic constraints", with no preference for straight driving. We
take the standard reading of that: a Dubins open TSP over the preprocessed targets from the
robot's start pose (:func:`planner.dotsp.dubins_tour` -- Euclidean open-TSP order, then the
heading of every node chosen by dynamic programming over discretised headings with exact Dubins
edge costs), and the path is the chain of shortest Dubins joins through the resulting poses.

It is a baseline and is implemented as described, without tuning: it ignores obstacles and the
field boundary, and it passes through every target's centre rather than using its slack.
"""

from __future__ import annotations

import time

import numpy as np

from planner.dotsp import dubins_tour
from planner.params import PlanParams
from planner.path import path_through
from planner.preprocess import make_targets
from planner.types import PlanResult, Problem, Route

N_HEADINGS = 16  # heading grid per node (plus the two edge directions, see planner.dotsp)


def plan(problem: Problem, params: PlanParams) -> PlanResult:
    t0 = time.perf_counter()
    radius = params.robot.turning_radius_m
    targets = make_targets(problem.weeds, problem.reachable_mask)
    start = problem.start.as_array()
    tour = dubins_tour(start, targets.xy, radius, n_headings=N_HEADINGS)
    route = Route(poses=tour.poses)
    path = path_through(route.poses, radius)
    return PlanResult(
        planner="graph",
        targets=targets,
        route=route,
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace={
            "n_headings": N_HEADINGS,
            "n_targets": len(targets),
            "tsp_length_m": tour.euclidean_length_m,
            "dubins_length_m": tour.length_m,
            "order": np.asarray(tour.order).tolist(),
        },
    )
