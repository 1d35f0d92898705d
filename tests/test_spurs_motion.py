"""Reverse pieces downstream of the planner: direction runs, metrics and waypoints."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from planner.metrics import compute_metrics
from planner.motion import cusp_samples, direction_runs, flags_from_runs, reverse_runs
from planner.params import RobotParams
from planner.problem import make_problem
from planner.types import Path, Pose
from planner.waypoints import waypoints_from_path

ROBOT = RobotParams()


def _line(x0: float, x1: float, step: float = 0.05) -> np.ndarray:
    n = int(round(abs(x1 - x0) / step))
    x = np.linspace(x0, x1, n + 1)
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def _spur_path() -> Path:
    """Forward 0 -> 5 m, reverse 5 -> 3 m, forward 3 -> 6 m along y = 0, facing east."""
    legs = [(_line(0, 5), False), (_line(5, 3), True), (_line(3, 6), False)]
    poses = np.vstack([legs[0][0][:1]] + [s[1:] for s, _ in legs])
    rev = np.concatenate([np.full(len(s) - 1, r) for s, r in legs])
    return Path(poses, np.zeros(len(poses)), reverse=np.append(rev, rev[-1]))


def test_runs_cusps_and_the_compact_form_round_trip():
    p = _spur_path()
    rev = p.reverse[:-1]
    assert cusp_samples(rev).tolist() == [100, 140]
    assert direction_runs(rev, len(p.poses)) == [
        (0, 100, False),
        (100, 140, True),
        (140, 200, False),
    ]
    assert reverse_runs(rev) == [[100, 140]]
    assert np.array_equal(flags_from_runs(reverse_runs(rev), len(p.poses)), p.reverse)
    assert flags_from_runs([], 5) is None


def test_metrics_count_reverse_metres_and_cusps():
    problem = make_problem(
        ["w"], np.array([[5.2, 0.0]]), None, box(-1, -1, 7, 1), Pose(0, 0, 0), ROBOT
    )
    m = compute_metrics(
        _spur_path(), problem, ROBOT, n_targets=1, n_unreachable=0, compute_time_s=0.0
    )
    assert m.route_length_m == pytest.approx(10.0)
    assert m.reverse_length_m == pytest.approx(2.0)
    assert m.cusps == 2 and m.turns == 0 and m.curved_length_m == pytest.approx(0.0)
    expected = 8.0 / ROBOT.v_straight_mps + 2.0 / ROBOT.v_curved_mps + 2 * ROBOT.cusp_stop_s
    assert m.field_time_s == pytest.approx(expected)
    assert m.coverage == 1.0
    forward = Path(_line(0, 10), np.zeros(201))
    f = compute_metrics(forward, problem, ROBOT, n_targets=1, n_unreachable=0, compute_time_s=0)
    assert f.cusps == 0 and f.reverse_length_m == 0.0
    assert f.field_time_s == pytest.approx(10.0 / ROBOT.v_straight_mps)


def test_waypoints_stop_at_each_cusp_and_flag_the_reverse_leg():
    wps = waypoints_from_path(_spur_path(), ROBOT)
    assert [round(w.x, 9) for w in wps] == [0.0, 5.0, 3.0, 6.0]
    assert [w.reverse for w in wps] == [False, True, False, False]
    assert [w.speed_mps for w in wps[:-1]] == [
        ROBOT.v_straight_mps,
        ROBOT.v_curved_mps,
        ROBOT.v_straight_mps,
    ]
    assert not any(w.curved for w in wps)
