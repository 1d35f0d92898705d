"""One step of behavior 1 (centroid seeking, Algorithm 2) or behavior 2 (circumferential
traversal, Algorithm 3): the best straight line from the current pose, then one turn.

Both behaviors share the line; they differ only in the turn: behavior 1 points the robot at the
centroid of all targets, behavior 2 at the next point in the turn's rotational sense.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from planner.behavioral.config import Settings
from planner.behavioral.grid import MIN_POOL, ConeGrid
from planner.behavioral.rollout import best_rollout
from planner.behavioral.sight import SightHook, SightMemo
from planner.behavioral.turns import (
    CCW,
    CW,
    heading_next_in_sense,
    heading_towards,
    select_turn_point,
    turn_sense,
)

CENTROID_SEEKING = "centroid_seeking"
CIRCUMFERENTIAL = "circumferential"


@dataclass
class Coverage:
    """The targets and which of them are still to be visited (mutated as the plan grows)."""

    xy: np.ndarray  # (K, 2)
    alive: np.ndarray  # (K,) bool, True = not yet visited
    tree: cKDTree
    centroid: np.ndarray  # (2,) of all targets
    sight: SightMemo | None = None  # line of sight between targets, with obstacles
    grid: ConeGrid | None = None  # for the cone queries of a large pool (made when first needed)

    @classmethod
    def of(cls, xy: np.ndarray, line_of_sight: SightHook | None = None) -> Coverage:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        centroid = xy.mean(axis=0) if len(xy) else np.zeros(2)
        sight = SightMemo(line_of_sight, xy) if line_of_sight is not None else None
        return cls(
            xy=xy,
            alive=np.ones(len(xy), dtype=bool),
            tree=cKDTree(xy),
            centroid=centroid,
            sight=sight,
        )

    @property
    def covered_pct(self) -> float:
        n = len(self.alive)
        return 100.0 * (n - int(np.count_nonzero(self.alive))) / n if n else 100.0


@dataclass(frozen=True)
class Step:
    """Targets visited by one behavior step, in order, and the poses at them."""

    indices: np.ndarray  # (m,) target indices
    poses: np.ndarray  # (m, 3)
    line_points: int  # how many of them the straight line took (the rest is the turn)

    def __len__(self) -> int:
        return len(self.indices)


def behavior_step(cov: Coverage, pose: np.ndarray, behavior: str, s: Settings) -> Step:
    """Run one step from ``pose``, marking the visited targets in ``cov``."""
    if behavior not in (CENTROID_SEEKING, CIRCUMFERENTIAL):
        raise ValueError(f"unknown behavior {behavior!r}")
    pool = np.flatnonzero(cov.alive)
    sight = (cov.sight, pool) if cov.sight is not None else None
    near = None
    if len(pool) >= MIN_POOL:  # field scale: each cone query over the cells near the pose
        if cov.grid is None or cov.grid.settings is not s:
            cov.grid = ConeGrid(cov.xy, s)
        cov.grid.use_pool(pool)
        near = cov.grid.near
    line = best_rollout(cov.xy[pool, 0], cov.xy[pool, 1], pose, s, sight, near)
    idx = pool[line.indices]
    cov.alive[idx] = False
    poses = np.column_stack([cov.xy[idx], line.yaws]) if len(idx) else np.zeros((0, 3))
    end = poses[-1] if len(poses) else np.asarray(pose, dtype=float)

    side = 0
    if behavior == CIRCUMFERENTIAL and s.behavior2_direction != "auto":
        side = CCW if s.behavior2_direction == "ccw" else CW
    tu = select_turn_point(cov.xy, cov.alive, cov.tree, end, s, side=side)
    if tu is None:
        return Step(idx, poses, len(idx))
    cov.alive[tu] = False
    p = cov.xy[tu]
    arrive = math.atan2(p[1] - end[1], p[0] - end[0])
    if behavior == CENTROID_SEEKING:
        yaw = heading_towards(p, cov.centroid, fallback=arrive)
    else:
        sense = turn_sense(end, p, s.behavior2_direction)
        yaw = heading_next_in_sense(cov.xy, cov.alive, cov.tree, p, float(end[2]), sense, s)
    return Step(
        np.append(idx, tu).astype(np.intp),
        np.vstack([poses, [p[0], p[1], yaw]]),
        len(idx),
    )
