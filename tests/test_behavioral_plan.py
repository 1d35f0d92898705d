"""Planner-level invariants of the behavioral planner on small datasets."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from planner.behavioral import plan
from planner.datasets import thesis_problem
from planner.params import PlanParams
from planner.problem import make_problem
from planner.registry import get_planner
from planner.types import Pose
from planner.validate import validate

PARAMS = PlanParams()
# point weeds only: sigma 1 m is then unreachable, not an area target (those: test_areas)
POINT_ROBOT = replace(PARAMS.robot, area_confidence=0.0)


def uniform_problem(
    n: int, seed: int, sigma: np.ndarray | None = None, margin: float = 8.0, robot=None
):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, 60.0, (n, 2))
    return make_problem(
        [f"w{i}" for i in range(n)],
        xy,
        sigma,
        box(-margin, -margin, 60 + margin, 60 + margin),
        Pose(30.0, 0.5, math.radians(100)),
        robot or PARAMS.robot,
    )


PROBLEMS = {
    "uniform-120": lambda: uniform_problem(120, seed=3),
    "thesis-250-case2": lambda: thesis_problem(250, 2, PARAMS),
    "tight-field-150": lambda: uniform_problem(150, seed=11, margin=1.0),
    "thesis-2000-case3": lambda: thesis_problem(2000, 3, PARAMS),
}


@pytest.fixture(scope="module", params=sorted(PROBLEMS))
def planned(request):
    problem = PROBLEMS[request.param]()
    return problem, plan(problem, PARAMS)


def test_every_target_is_a_route_pose_or_covered_at_the_start(planned):
    problem, result = planned
    poses = result.route.poses
    assert np.allclose(poses[0], problem.start.as_array())
    t = result.targets
    # Each target appears exactly once among the route poses after the start ...
    d = np.hypot(*(t.xy[:, None, :] - poses[None, 1:, :2]).transpose(2, 0, 1))
    hits = (d < 1e-9).sum(axis=1)
    at_start = np.hypot(*(t.xy - poses[0, :2]).T) <= t.radius
    assert np.all(hits[~at_start] == 1)
    assert len(poses) - 1 == int((~at_start).sum())
    # ... and the drivable path passes within its slack.
    from scipy.spatial import cKDTree

    tree = cKDTree(result.path.xy)
    gap, _ = tree.query(t.xy)
    assert np.all(gap <= t.radius + 1e-9)
    # The path goes exactly through every route pose, so even a target with no slack is hit.
    at_pose, _ = tree.query(poses[:, :2])
    assert at_pose.max() < 1e-9


def test_path_is_continuous_and_respects_the_turning_radius(planned):
    _, result = planned
    step = np.hypot(*np.diff(result.path.xy, axis=0).T)
    assert step.max() <= 0.05 + 1e-9  # the sampling step
    assert step.min() > 0.0  # no duplicated samples
    assert np.abs(result.path.curvature).max() <= 1.0 / PARAMS.robot.turning_radius_m + 1e-9


def test_plan_passes_the_independent_validator(planned):
    problem, result = planned
    report = validate(result.path, problem, PARAMS, result.unreachable)
    assert report.ok, report.summary()
    assert result.trace["joins_outside_field"] == 0


def test_trace_accounts_for_every_target_and_the_route(planned):
    _, result = planned
    tr = result.trace
    names = [b["name"] for b in tr["behaviors"]]
    assert names == ["centroid_seeking", "circumferential", "dotsp"]
    assert sum(b["targets"] for b in tr["behaviors"]) + tr["targets_at_start"] == len(
        result.targets
    )
    assert sum(b["route_m"] for b in tr["behaviors"]) == pytest.approx(result.path.length, rel=1e-3)
    b1 = tr["behaviors"][0]["targets"] + tr["targets_at_start"]
    if tr["behaviors"][1]["targets"]:  # behavior 2 only starts once the shift coverage is reached
        assert 100.0 * b1 / len(result.targets) >= tr["shift_percentage"]
    assert tr["shift_percentage"] in np.linspace(
        PARAMS.behavioral.shift_pct_inner,
        PARAMS.behavioral.shift_pct_outer,
        PARAMS.behavioral.shift_rings,
    )
    assert result.planner == "behavioral"
    assert result.compute_time_s > 0


def test_same_input_gives_identical_output(planned):
    problem, result = planned
    again = plan(problem, PARAMS)
    assert np.array_equal(again.route.poses, result.route.poses)
    assert np.array_equal(again.path.poses, result.path.poses)
    assert again.trace == result.trace


def test_registry_resolves_the_behavioral_planner():
    assert get_planner("behavioral") is plan


def test_unreachable_weeds_are_passed_through_and_not_visited():
    sigma = np.zeros(40)
    sigma[[3, 7]] = 1.0  # r_i <= 0
    problem = uniform_problem(40, seed=5, sigma=sigma, robot=POINT_ROBOT)
    result = plan(problem, PARAMS)
    assert [u.weed_index for u in result.unreachable] == [3, 7]
    members = {m for ms in result.targets.members for m in ms}
    assert members.isdisjoint({3, 7})
    assert len(members) == 38


def test_no_targets_gives_the_start_pose_only():
    problem = uniform_problem(3, seed=1, sigma=np.ones(3), robot=POINT_ROBOT)
    result = plan(problem, PARAMS)
    assert len(result.targets) == 0
    assert result.route.poses.shape == (1, 3)
    assert result.path.length == 0.0


def test_target_at_the_start_costs_nothing():
    problem = make_problem(
        ["a", "b"],
        np.array([[30.0, 0.5], [30.0, 20.0]]),
        None,
        box(-8, -8, 68, 68),
        Pose(30.0, 0.5, math.radians(90)),
        PARAMS.robot,
    )
    result = plan(problem, PARAMS)
    assert result.trace["targets_at_start"] == 1
    assert len(result.route.poses) == 2
    assert result.path.length == pytest.approx(19.5, abs=1e-6)  # straight ahead to b


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(
        st.tuples(st.floats(0.0, 40.0), st.floats(0.0, 40.0)).map(
            lambda p: (round(p[0], 1), round(p[1], 1))  # coarse grid: duplicates, collinear rows
        ),
        min_size=1,
        max_size=40,
    ),
    yaw=st.floats(-math.pi, math.pi),
    tight=st.booleans(),
    direction=st.sampled_from(["auto", "ccw", "cw"]),
)
def test_any_small_field_is_covered_by_a_valid_path(pts, yaw, tight, direction):
    # Tight: weeds up to 2.5 m from the edge, the start facing into the field (as the CLI's
    # default start); otherwise a roomy field and any start heading.
    field = box(-2.5, -7, 42.5, 42.5) if tight else box(-10, -10, 50, 50)
    start = Pose(20.0, -5.0, math.pi / 2 if tight else yaw)
    params = replace(PARAMS, behavioral=replace(PARAMS.behavioral, behavior2_direction=direction))
    problem = make_problem(
        [str(i) for i in range(len(pts))], np.array(pts), None, field, start, params.robot
    )
    result = plan(problem, params)
    report = validate(result.path, problem, params, result.unreachable)
    assert report.ok, report.summary()
    tr = result.trace
    assert tr["joins_outside_field"] == 0
    visited = sum(b["targets"] for b in tr["behaviors"]) + tr["targets_at_start"]
    assert visited == len(result.targets)
