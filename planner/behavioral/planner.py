"""``plan(problem, params)`` for the behavioral planner: targets -> behaviors -> DOTSP -> path."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planner import dubins
from planner.behavioral.algorithm import behavioral_order
from planner.behavioral.boundary import keep_inside
from planner.behavioral.config import Settings
from planner.dotsp import dubins_open_tour
from planner.params import PlanParams
from planner.path import concat, path_length, path_through
from planner.preprocess import make_targets
from planner.types import Path, PlanResult, Problem, Route

DOTSP = "dotsp"
# Steps shorter than this are split-off remnants of Dubins segments (down to 1e-8 m of
# round-off arc); at the plan file's 1e-6 m their chord heading and curvature are noise.
MIN_SAMPLE_STEP_M = 0.025
SAMPLE_STEP_M = 0.05  # path sampling step (as planner.path.path_through's default)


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
    targets = make_targets(problem.weeds, problem.reachable_mask)
    start = problem.start.as_array()
    order = behavioral_order(targets.xy, start, s, slack=targets.radius)

    stages = [(st.name, st.pose_array, s.turning_radius, st.steps) for st in order.stages]
    tail = targets.xy[order.remaining]
    last = start
    pieces: list[_Piece] = []
    outside = 0
    for name, poses, radius, steps in [*stages, (DOTSP, None, s.dotsp_radius, 0)]:
        if poses is None:  # the DOTSP tail starts where the behaviors ended, as fixed so far
            poses = dubins_open_tour(last, tail, radius)[1:] if len(tail) else np.zeros((0, 3))
        fixed, n_out = keep_inside(np.vstack([last, poses]), radius, problem.field)
        outside += n_out
        pieces.append(_Piece(name, fixed, radius, steps))
        last = fixed[-1]

    sampled = [sampled_piece(p.poses, p.radius) for p in pieces]
    paths = [pp for pp, _ in sampled]
    offsets = np.cumsum([0] + [len(pp.poses) - 1 for pp in paths[:-1]])
    at_pose = np.concatenate([at + off for (_, at), off in zip(sampled, offsets, strict=True)])
    path = drop_tiny_steps(concat(paths), at_pose, MIN_SAMPLE_STEP_M)
    route = np.vstack([start] + [p.poses[1:] for p in pieces])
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


def sampled_piece(poses: np.ndarray, radius: float) -> tuple[Path, np.ndarray]:
    """``path_through(poses, radius)`` plus the sample index of every pose on it."""
    if len(poses) == 1:
        return path_through(poses, radius), np.zeros(1, dtype=np.intp)
    sol = dubins.shortest(poses[:-1], poses[1:], radius)
    xy, curv, first = dubins.sample_many(poses[:-1], sol.word, sol.segments, radius, SAMPLE_STEP_M)
    at = np.append(first[:-1], len(xy) - 1).astype(np.intp)
    return Path(poses=xy, curvature=curv), at


def drop_tiny_steps(path: Path, keep: np.ndarray, min_step: float) -> Path:
    """Remove samples that start a step shorter than ``min_step``, never those in ``keep``
    (route poses: a target with no slack must stay exactly on the path).

    At a kept sample the sample after it goes instead. Every remaining sample is on the
    original path, and the dropped piece is negligible, so the previous piece's curvature
    still describes the merged one. The first and last samples always stay.
    """
    n = len(path.poses)
    if n < 3:
        return path
    short = np.flatnonzero(np.hypot(*np.diff(path.poses[:, :2], axis=0).T) < min_step)
    if short.size == 0:
        return path
    protected = np.zeros(n, dtype=bool)
    protected[keep] = True
    protected[[0, -1]] = True
    drop = np.zeros(n, dtype=bool)
    drop[short[~protected[short]]] = True
    after = short[protected[short]] + 1
    drop[after[~protected[after]]] = True
    return Path(poses=path.poses[~drop], curvature=path.curvature[~drop])
