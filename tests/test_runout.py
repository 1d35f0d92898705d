"""The straight run-out past the last pose (planner/runout.py) and its place in the pipeline."""

from __future__ import annotations

import numpy as np
import pytest
from _paths import build_path
from shapely.geometry import box

from planner.geometry import segment_lengths
from planner.params import PlanParams, RobotParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.runout import add_run_out
from planner.types import Path, Pose, Route
from planner.validate import validate

PARAMS = PlanParams()
FIELD = box(-10, -10, 20, 10)


def _problem(field=FIELD, weeds=((4.9, 0.1),), obstacles=None, params=PARAMS):
    xy = np.asarray(weeds, dtype=float).reshape(-1, 2)
    ids = [f"w{i}" for i in range(len(xy))]
    return make_problem(ids, xy, None, field, Pose(0, 0, 0), params.robot, obstacles)


def _route_of(path: Path) -> Route:
    return Route(np.asarray(path.poses)[[0, -1]])


def _extend(path, problem, params=PARAMS):
    return add_run_out(_route_of(path), path, problem, params)


def test_the_path_runs_on_straight_past_its_end_and_stays_valid():
    path = build_path([("S", 5.0)])
    problem = _problem()
    route, out, trace = _extend(path, problem)
    assert trace["length_m"] == pytest.approx(0.6)
    assert "cut_by" not in trace
    np.testing.assert_allclose(out.poses[-1], [5.6, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(out.poses[: len(path.poses)], path.poses)
    assert segment_lengths(out.xy).max() <= 0.05 + 1e-9
    np.testing.assert_allclose(route.poses[-1], out.poses[-1])  # the last waypoint moves too
    assert len(out.curvature) == len(out.poses) and not out.curvature[len(path.poses) - 1 :].any()
    assert validate(out, problem, PARAMS, []).ok


def test_the_run_out_stops_at_the_field_edge():
    path = build_path([("S", 5.0)])
    problem = _problem(field=box(-10, -10, 5.3, 10))
    _, out, trace = _extend(path, problem)
    assert trace["cut_by"] == "boundary"
    assert 0.2 < trace["length_m"] < 0.3
    assert out.poses[-1, 0] < 5.3
    assert validate(out, problem, PARAMS, []).ok


def test_the_run_out_keeps_the_safe_margin_from_an_obstacle_ahead():
    path = build_path([("S", 5.0)])
    margin = PARAMS.obstacles.safe_margin_m
    obstacle = box(5.0 + margin + 0.2, -1.0, 8.0, 1.0)  # the grown obstacle begins 0.2 m ahead
    problem = _problem(obstacles=obstacle)
    _, out, trace = _extend(path, problem)
    assert trace["cut_by"] == "boundary"
    assert 0.1 <= trace["length_m"] <= 0.2
    assert validate(out, problem, PARAMS, []).ok
    assert validate(out, problem, PARAMS, []).min_clearance_m >= margin - 1e-9


def test_no_room_ahead_leaves_the_path_as_it_is():
    path = build_path([("S", 5.0)])
    problem = _problem(field=box(-10, -10, 5.02, 10))
    route, out, trace = _extend(path, problem)
    assert out is path and trace["length_m"] == 0.0 and trace["cut_by"] == "boundary"
    np.testing.assert_allclose(route.poses, _route_of(path).poses)


def test_after_a_reverse_spur_the_run_out_is_driven_backwards():
    fwd = build_path([("S", 5.0)])
    back = fwd.poses[::-1][1:].copy()  # back down the same line, body still facing +x
    poses = np.vstack([fwd.poses, back])
    reverse = np.r_[np.zeros(len(fwd.poses) - 1, bool), np.ones(len(back) + 1, bool)]
    path = Path(poses=poses, curvature=np.zeros(len(poses)), reverse=reverse)
    problem = _problem(weeds=((4.0, 0.0),))
    _, out, trace = _extend(path, problem)
    assert trace["length_m"] == pytest.approx(0.6)
    np.testing.assert_allclose(out.poses[-1], [-0.6, 0.0, 0.0], atol=1e-9)  # yaw unchanged
    assert len(out.reverse) == len(out.poses) and out.reverse[len(poses) - 1 :].all()
    assert validate(out, problem, PARAMS, []).ok


def test_zero_turns_it_off():
    params = PlanParams(robot=RobotParams(end_run_out_m=0.0))
    path = build_path([("S", 5.0)])
    _, out, trace = _extend(path, _problem(params=params), params)
    assert out is path and trace["length_m"] == 0.0


@pytest.mark.parametrize("planner", ["behavioral", "graph", "lawnmower", "optimized"])
def test_every_planner_leaves_its_last_weed_a_run_out_before_the_end(planner):
    """The autopilot may stop WP_RADIUS short of the last waypoint: no covered weed may lie in
    the path's final stretch, or the tool never reaches it."""
    rng = np.random.default_rng(7)
    weeds = rng.uniform([5, 5], [35, 35], size=(30, 2))
    problem = make_problem(
        [f"w{i}" for i in range(30)],
        weeds,
        None,
        box(0, 0, 40, 40),
        Pose(20, 1, np.pi / 2),
        PARAMS.robot,
    )
    out = run_planner(problem, PARAMS, planner)
    assert out.validation.ok and out.metrics.coverage == 1.0
    xy = out.result.path.xy
    s = np.concatenate([[0.0], np.cumsum(segment_lengths(xy))])
    # along-track position of each weed: where the path passes closest to it
    d = np.linalg.norm(xy[None, :, :] - weeds[:, None, :], axis=2)
    last = s[d.argmin(axis=1)].max()
    assert out.result.trace["run_out"]["length_m"] == pytest.approx(0.6)
    assert s[-1] - last >= 0.6 - 1e-6
    end = out.waypoints[-1]
    np.testing.assert_allclose((end.x, end.y), xy[-1], atol=1e-6)  # the last waypoint is past it
