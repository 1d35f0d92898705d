"""Graph-search baseline: coverage, drivability, determinism, result contents."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import box

from planner.datasets import thesis_problem
from planner.dubins import distance
from planner.geometry import distance_to_polyline, vertex_curvature
from planner.graph import plan
from planner.params import PlanParams
from planner.path import path_length
from planner.problem import make_problem
from planner.registry import get_planner
from planner.types import Pose

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m


@pytest.fixture(scope="module")
def problem_250():
    return thesis_problem(250, 2, PARAMS)


@pytest.fixture(scope="module")
def result_250(problem_250):
    return plan(problem_250, PARAMS)


def test_every_reachable_weed_is_within_its_radius(problem_250, result_250) -> None:
    weeds = problem_250.weeds
    reach = problem_250.reachable_mask
    d = distance_to_polyline(weeds.xy[reach], result_250.path.xy)
    assert np.all(d <= weeds.radius[reach] + 1e-9)


def test_path_respects_the_turning_radius(result_250) -> None:
    path = result_250.path
    assert np.max(np.abs(path.curvature)) <= 1.0 / R + 1e-12
    # geometric check, independent of the reported curvature (vertex_curvature overestimates
    # a true arc by (h/R)^2/24 at most)
    assert np.max(np.abs(vertex_curvature(path.poses))) <= (1.0 / R) * (1 + 1e-3)
    steps = np.hypot(*np.diff(path.xy, axis=0).T)
    assert np.max(steps) <= 0.05 + 1e-9


def test_path_starts_at_the_robot_and_follows_the_route(problem_250, result_250) -> None:
    route = result_250.route.poses
    np.testing.assert_allclose(route[0], problem_250.start.as_array())
    np.testing.assert_allclose(result_250.path.poses[0, :2], route[0, :2])
    # the path is exactly the chain of shortest Dubins joins through the route
    joins = float(np.sum(distance(route[:-1], route[1:], R)))
    assert path_length(result_250.path) == pytest.approx(joins, rel=1e-9)


def test_route_visits_every_target_once(result_250) -> None:
    targets = result_250.targets
    assert len(result_250.route.poses) == len(targets) + 1
    order = np.array(result_250.trace["order"])
    np.testing.assert_array_equal(np.sort(order), np.arange(len(targets)))
    np.testing.assert_array_equal(result_250.route.poses[1:, :2], targets.xy[order])


def test_result_fields(problem_250, result_250) -> None:
    assert result_250.planner == "graph"
    assert result_250.unreachable == list(problem_250.unreachable)
    assert result_250.compute_time_s > 0
    assert result_250.trace["n_headings"] >= 1
    # straight-line TSP length is a lower bound of the Dubins tour
    assert 0 < result_250.trace["tsp_length_m"] <= path_length(result_250.path) + 1e-6


def test_deterministic(problem_250, result_250) -> None:
    again = plan(problem_250, PARAMS)
    np.testing.assert_array_equal(again.route.poses, result_250.route.poses)
    np.testing.assert_array_equal(again.path.poses, result_250.path.poses)


def test_unreachable_weeds_are_left_out_and_reported() -> None:
    rng = np.random.default_rng(4)
    xy = rng.uniform(0, 40, (60, 2))
    sigma = np.zeros(60)
    sigma[[3, 17, 42]] = 1.0  # r_i = 0.3 - 0.05 - 2 <= 0 (point weeds only: no area targets)
    problem = make_problem(
        ids=[f"w{i}" for i in range(60)],
        xy=xy,
        sigma=sigma,
        field=box(-6, -6, 46, 46),
        start=Pose(20.0, -2.0, np.pi / 2),
        robot=replace(PARAMS.robot, area_confidence=0.0),
    )
    result = plan(problem, PARAMS)
    assert sorted(u.weed_index for u in result.unreachable) == [3, 17, 42]
    members = {m for t in result.targets.members for m in t}
    assert members == set(range(60)) - {3, 17, 42}
    reach = problem.reachable_mask
    d = distance_to_polyline(xy[reach], result.path.xy)
    assert np.all(d <= problem.weeds.radius[reach] + 1e-9)


def test_registered_under_graph() -> None:
    assert get_planner("graph") is plan
