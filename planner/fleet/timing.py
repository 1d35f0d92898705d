"""When a robot is where along its plan: the plan metrics' speed model, sample by sample.

``field_time_s`` (planner/metrics.py, docs/metrics.md) drives a forward straight piece at
``v_straight_mps``, a forward curved piece (|kappa| > 0.05 / R) and every reverse piece at
``v_curved_mps``, and stops ``cusp_stop_s`` at each direction change. The same model, kept
per piece, gives the time at which the robot reaches each sample: what the fleet's separation
check runs on (docs/fleet.md). The last entry equals the metrics' field time up to the curved
classification of the pieces next to a deduplicated sample.
"""

from __future__ import annotations

import numpy as np

from planner.geometry import discrete_curvature, segment_lengths
from planner.metrics import CURVED_FRACTION
from planner.motion import cusp_samples, direction_runs, reverse_pieces
from planner.params import RobotParams
from planner.types import Path


def sample_times(path: Path, robot: RobotParams) -> np.ndarray:
    """(M,) seconds from the start at which each path sample is reached (0 at the first).

    A cusp's stop is spent at the cusp sample: the robot arrives, waits ``cusp_stop_s`` and
    leaves, so the time of the samples after it includes the stop.
    """
    poses = np.asarray(path.poses, dtype=float)
    m = len(poses)
    if m < 2:
        return np.zeros(m)
    h = segment_lengths(poses[:, :2])
    rev = reverse_pieces(path)
    curved = np.zeros(m - 1, dtype=bool)
    limit = CURVED_FRACTION / robot.turning_radius_m
    for s0, s1, _ in direction_runs(rev, m):
        if s1 - s0 >= 2:
            curved[s0:s1] = np.abs(discrete_curvature(poses[s0 : s1 + 1, :2])) > limit
    speed = np.where(rev | curved, robot.v_curved_mps, robot.v_straight_mps)
    dt = h / speed
    stops = cusp_samples(rev)
    if len(stops):
        dt[stops - 1] += robot.cusp_stop_s  # arriving at the cusp includes the stop there
    return np.concatenate(([0.0], np.cumsum(dt)))
