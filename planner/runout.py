"""A short straight past the end of the path, so that the last weed is not lost at the finish.

An autopilot counts a waypoint as reached as soon as the vehicle is within its acceptance
radius (ArduPilot's WP_RADIUS, PX4's NAV_ACC_RAD), and it stops at the last one. A weed whose
along-track position lies in the final WP_RADIUS of the path is then never passed by the tool:
the vehicle halts short of it. Driving on straight for ``robot.end_run_out_m`` after the last
pose puts the final waypoint beyond every target. The run-out follows the last piece's
direction of motion (backwards after a reverse spur) and is cut short where it would leave the
admissible region; the validator judges it like every other sample.
"""

from __future__ import annotations

import numpy as np

from planner.motion import reverse_pieces
from planner.obstacles.cspace import ObstacleSpace
from planner.params import PlanParams
from planner.path import PATH_STEP_M
from planner.types import Path, Problem, Route

MIN_RUN_OUT_M = 0.05  # shorter than this (no room ahead) and the path is left as it is


def add_run_out(
    route: Route, path: Path, problem: Problem, params: PlanParams
) -> tuple[Route, Path, dict]:
    """Extend ``path`` (and ``route``, by its new end pose) straight ahead of its last pose.

    Returns the new route and path and a trace: ``length_m`` (added, 0 when none fitted),
    ``requested_m`` and, when the run-out was cut short, ``cut_by`` = "boundary".
    """
    wanted = float(params.robot.end_run_out_m)
    trace: dict = {"length_m": 0.0, "requested_m": wanted}
    poses = np.asarray(path.poses, dtype=float)
    if wanted < MIN_RUN_OUT_M or len(poses) == 0:
        return route, path, trace
    rev = reverse_pieces(path)
    backwards = bool(rev[-1]) if len(rev) else False
    x, y, yaw = poses[-1]
    direction = yaw + np.pi if backwards else yaw
    n = int(np.ceil(wanted / PATH_STEP_M - 1e-9))
    s = np.minimum(np.arange(1, n + 1) * PATH_STEP_M, wanted)
    xy = np.column_stack([x + s * np.cos(direction), y + s * np.sin(direction)])
    space = ObstacleSpace.of(problem, params)
    ok = space.admissible(xy)
    keep = n if ok.all() else int(np.argmin(ok))  # the free prefix
    # Samples alone could straddle a thin corner of the keep-out: check the pieces too.
    while keep > 0 and not space.segment_admissible(np.vstack([poses[-1, :2], xy[keep - 1]])):
        keep -= 1
    if keep == 0 or s[keep - 1] < MIN_RUN_OUT_M:
        trace["cut_by"] = "boundary"
        return route, path, trace
    if keep < n:
        trace["cut_by"] = "boundary"
    added = np.column_stack([xy[:keep], np.full(keep, yaw)])
    curvature = np.asarray(path.curvature, dtype=float).copy()
    curvature[-1] = 0.0  # the piece leaving the old last sample is now the straight
    reverse = None
    if path.reverse is not None:
        reverse = np.concatenate([rev, np.full(keep + 1, backwards)])
    out = Path(
        poses=np.vstack([poses, added]),
        curvature=np.concatenate([curvature, np.zeros(keep)]),
        reverse=reverse,
    )
    route_poses = np.vstack([np.asarray(route.poses, dtype=float).reshape(-1, 3), added[-1]])
    trace["length_m"] = round(float(s[keep - 1]), 4)
    return Route(route_poses), out, trace
