"""The complete behavioral algorithm (thesis §2.2, Algorithm 1) on target positions.

Behavior 1 runs until the coverage reaches the automatic shift percentage (Algorithm 5), then
behavior 2 until a step finds nothing (no point in any sampled cone and none in the largest turn
annulus); what is left goes to the Dubins open TSP. This module only orders targets and fixes
headings; :mod:`planner.behavioral.planner` turns that into a drivable path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from planner.behavioral.autoshift import ShiftDecision, auto_shift
from planner.behavioral.behaviors import CENTROID_SEEKING, CIRCUMFERENTIAL, Coverage, behavior_step
from planner.behavioral.config import Settings


@dataclass
class Stage:
    """What one behavior contributed: visited targets (in order), poses, number of steps."""

    name: str
    indices: list[np.ndarray] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    steps: int = 0  # behavior steps = lines + turns (the thesis counts one turn per step)

    @property
    def index_array(self) -> np.ndarray:
        return np.concatenate(self.indices) if self.indices else np.zeros(0, dtype=np.intp)

    @property
    def pose_array(self) -> np.ndarray:
        return np.vstack(self.poses) if self.poses else np.zeros((0, 3))


@dataclass(frozen=True)
class BehavioralOrder:
    shift: ShiftDecision
    stages: tuple[Stage, Stage]  # behavior 1, behavior 2
    remaining: np.ndarray  # target indices left for the DOTSP tail, ascending
    end_pose: np.ndarray  # (3,) pose where the DOTSP tail starts
    at_start: int = 0  # targets already covered at the start position


def behavioral_order(
    xy: np.ndarray, start: np.ndarray, s: Settings, slack: np.ndarray | None = None
) -> BehavioralOrder:
    """Algorithm 1 without the Dubins joins: behaviors 1 and 2, then the leftover set.

    Targets within their ``slack`` of the start position are covered before the robot moves
    (the path begins there) and are left out of every stage.
    """
    cov = Coverage.of(xy, s.line_of_sight)
    pose = np.asarray(start, dtype=float).reshape(3)
    if slack is not None and len(cov.xy):
        at_start = np.hypot(*(cov.xy - pose[:2]).T) <= np.asarray(slack, dtype=float)
        cov.alive[at_start] = False
    at_start_count = len(cov.xy) - int(np.count_nonzero(cov.alive))
    shift = auto_shift(
        cov.xy,
        s.shift_threshold_pct,
        s.shift_pct_inner,
        s.shift_pct_outer,
        s.shift_rings,
        centroid=cov.centroid,
    )
    stages = (Stage(CENTROID_SEEKING), Stage(CIRCUMFERENTIAL))
    for _ in range(len(cov.xy) + 1):  # every productive step visits >= 1 target
        stage = stages[0] if cov.covered_pct < shift.percentage else stages[1]
        step = behavior_step(cov, pose, stage.name, s)
        if len(step) == 0:
            break
        stage.indices.append(step.indices)
        stage.poses.append(step.poses)
        stage.steps += 1
        pose = step.poses[-1]
    return BehavioralOrder(shift, stages, np.flatnonzero(cov.alive), pose, at_start_count)
