"""Coverage repair: misses are patched cheaply and locally, covered plans are left alone."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planner import repair
from planner.datasets import thesis_problem
from planner.dubins import distance
from planner.geometry import distance_to_polyline
from planner.graph import plan as graph_plan
from planner.params import PlanParams
from planner.path import concat, path_through
from planner.preprocess import make_targets
from planner.problem import make_problem
from planner.repair import repair_coverage
from planner.types import Pose, Route

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m


def _problem(xy: np.ndarray, sigma: np.ndarray | None = None):
    # (point weeds only: a sigma-1 m weed is listed unreachable, not swept; test_areas)
    return make_problem(
        ids=[str(i) for i in range(len(xy))],
        xy=xy,
        sigma=sigma,
        field=box(-20, -20, 90, 20),
        start=Pose(0.0, 0.0, 0.0),
        robot=replace(PARAMS.robot, area_confidence=0.0),
    )


def _straight_route() -> np.ndarray:
    x = np.array([0.0, 10.0, 20.0, 30.0, 40.0, 50.0])
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def _covered(problem, path_xy) -> np.ndarray:
    d = distance_to_polyline(problem.weeds.xy, path_xy)
    return d <= problem.weeds.radius


def _setup(weeds_xy: np.ndarray, sigma: np.ndarray | None = None):
    problem = _problem(weeds_xy, sigma)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    poses = _straight_route()
    return problem, targets, Route(poses), path_through(poses, R)


def test_route_missing_two_weeds_is_repaired() -> None:
    # like a planner's route: a pose at every target it visits, and two weeds it misses
    on_path = np.column_stack([np.arange(2.0, 50.0, 4.0), np.zeros(12)])
    off = np.array([[22.0, 6.0], [37.0, -5.0]])
    problem = _problem(np.vstack([on_path, off]))
    targets = make_targets(problem.weeds, problem.reachable_mask)
    poses = np.vstack([[0.0, 0.0, 0.0], np.column_stack([on_path, np.zeros(12)])])
    route, path = Route(poses), path_through(poses, R)
    assert _covered(problem, path.xy).tolist() == [True] * 12 + [False, False]

    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)

    assert sorted(repaired) == [12, 13]
    assert _covered(problem, new_path.xy).all()
    assert added == pytest.approx(new_path.length - path.length, abs=1e-9)
    assert added > 0
    assert len(new_route.poses) == len(route.poses) + 2
    # still drivable and continuous, still through every original route pose, in order
    assert np.max(np.abs(new_path.curvature)) <= 1 / R + 1e-12
    assert np.max(np.hypot(*np.diff(new_path.xy, axis=0).T)) <= 0.05 + 1e-9
    d = np.hypot(*(new_path.xy[None] - route.poses[:, None, :2]).transpose(2, 0, 1))
    hits = np.argmin(d, axis=1)
    assert np.all(d[np.arange(len(hits)), hits] < 1e-9) and np.all(np.diff(hits) > 0)
    # the path is the Dubins chain of the new route
    joins = distance(new_route.poses[:-1], new_route.poses[1:], R).sum()
    assert new_path.length == pytest.approx(joins, rel=1e-4)


def test_weeds_uncovered_by_a_patch_are_caught_in_the_next_round() -> None:
    # weeds covered only in passing by a long gap that the first patch re-routes
    on_path = np.column_stack([np.arange(2.0, 50.0, 4.0), np.zeros(12)])
    off = np.array([[22.0, 6.0]])
    problem, targets, route, path = _setup(np.vstack([on_path, off]))
    assert _covered(problem, path.xy).tolist() == [True] * 12 + [False]
    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert repaired == [12]  # only the weed that was missed to begin with
    assert _covered(problem, new_path.xy).all()
    assert len(new_route.poses) > len(route.poses) + 1
    assert added == pytest.approx(new_path.length - path.length, abs=1e-9)


def test_covered_route_is_returned_unchanged() -> None:
    weeds = np.column_stack([np.arange(1.0, 50.0, 3.0), np.full(17, 0.1)])
    problem, targets, route, path = _setup(weeds)
    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert new_route is route and new_path is path
    assert repaired == [] and added == 0.0


def test_unreachable_weeds_are_not_chased() -> None:
    weeds = np.array([[10.0, 0.0], [25.0, 8.0]])
    sigma = np.array([0.0, 1.0])  # the far one has r_i <= 0: listed unreachable
    problem, targets, route, path = _setup(weeds, sigma)
    assert [u.weed_index for u in problem.unreachable] == [1]
    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert new_route is route and repaired == [] and added == 0.0


def test_weed_beyond_the_end_is_appended() -> None:
    problem, targets, route, path = _setup(np.array([[5.0, 0.0], [65.0, 0.0]]))
    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert repaired == [1]
    np.testing.assert_allclose(new_route.poses[-1, :2], [65.0, 0.0])
    assert added == pytest.approx(15.0, abs=1e-6)  # straight on


@pytest.mark.parametrize("seed", range(4))
def test_cheapest_insertion_is_exact_over_gaps_and_headings(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xy = np.cumsum(rng.uniform(-8, 8, (40, 2)), axis=0)
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, 40)])
    state = repair._Patchable(poses, path_through(poses, R), R)
    x = xy.mean(axis=0) + rng.uniform(-5, 5, 2)
    gap, yaw = state._ranked(x)[0]

    grid = np.arange(repair.N_HEADINGS) * (2 * np.pi / repair.N_HEADINGS)
    best = np.inf
    for i in range(len(poses) - 1):
        chord = np.arctan2(*(poses[i + 1, :2] - poses[i, :2])[::-1])
        for h in np.append(grid, chord):
            p = np.array([x[0], x[1], h])
            added = distance(poses[i], p, R) + distance(p, poses[i + 1], R)
            best = min(best, float(added - distance(poses[i], poses[i + 1], R)))
    for h in np.append(grid, np.arctan2(*(x - xy[-1])[::-1])):
        best = min(best, float(distance(poses[-1], np.array([x[0], x[1], h]), R)))

    p = np.array([x[0], x[1], yaw])
    if gap == len(poses) - 1:
        got = float(distance(poses[-1], p, R))
    else:
        got = float(
            distance(poses[gap], p, R)
            + distance(p, poses[gap + 1], R)
            - distance(poses[gap], poses[gap + 1], R)
        )
    # piece lengths are measured on the samples (chords), hence the small tolerance
    assert got == pytest.approx(best, abs=1e-3)


def test_path_made_of_concatenated_pieces_is_patched_in_place() -> None:
    poses = _straight_route()
    path = concat([path_through(poses[:3], R), path_through(poses[2:], R)])
    problem = _problem(np.array([[15.0, 4.0], [45.0, 0.0]]))
    targets = make_targets(problem.weeds, problem.reachable_mask)
    new_route, new_path, repaired, added = repair_coverage(
        Route(poses), path, problem, targets, PARAMS
    )
    assert repaired == [0]
    assert _covered(problem, new_path.xy).all()
    # the part of the path after the patch is untouched
    np.testing.assert_array_equal(new_path.poses[-200:], path.poses[-200:])


def test_path_not_through_the_route_is_rejected() -> None:
    problem, targets, route, path = _setup(np.array([[25.0, 6.0]]))
    shifted = Route(route.poses + np.array([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="not on the path"):
        repair_coverage(shifted, path, problem, targets, PARAMS)


def test_graph_plan_with_dropped_targets_is_fully_repaired() -> None:
    problem = thesis_problem(250, 3, PARAMS)
    result = graph_plan(problem, PARAMS)
    keep = np.ones(len(result.route.poses), dtype=bool)
    keep[[15, 40, 41, 120, 200]] = False  # route rows 1.. are targets
    poses = result.route.poses[keep]
    route, path = Route(poses), path_through(poses, R)
    reach = problem.reachable_mask
    missed = np.flatnonzero(reach & ~_covered(problem, path.xy))
    assert len(missed) > 0
    new_route, new_path, repaired, added = repair_coverage(
        route, path, problem, result.targets, PARAMS
    )
    assert _covered(problem, new_path.xy)[reach].all()
    assert sorted(repaired) == missed.tolist()
    assert added == pytest.approx(new_path.length - path.length, abs=1e-9)


def test_patch_avoids_grown_obstacles_and_stays_in_the_field() -> None:
    poses = _straight_route()
    weeds = np.array([[25.0, 6.0]])
    obstacle = box(23.0, 2.5, 27.0, 3.5)  # between the route and the weed
    problem = make_problem(
        ids=["w"],
        xy=weeds,
        sigma=None,
        field=box(-20, -20, 90, 20),
        start=Pose(0.0, 0.0, 0.0),
        robot=PARAMS.robot,
        obstacles=obstacle,
    )
    targets = make_targets(problem.weeds, problem.reachable_mask)
    route, path = Route(poses), path_through(poses, R)
    grown = obstacle.buffer(PARAMS.obstacles.safe_margin_m)

    free = replace(problem, obstacles=None)  # the cheapest patch ignoring the obstacle hits it
    _, blind, _, _ = repair_coverage(route, path, free, targets, PARAMS)
    assert shapely.contains_xy(grown, blind.xy[:, 0], blind.xy[:, 1]).any()

    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert repaired == [0]
    assert not shapely.contains_xy(grown, new_path.xy[:, 0], new_path.xy[:, 1]).any()
    assert shapely.contains_xy(problem.field, new_path.xy[:, 0], new_path.xy[:, 1]).all()
    assert added > blind.length - path.length  # the detour costs more than the blind patch


def test_weed_without_an_admissible_patch_is_left_uncovered() -> None:
    poses = _straight_route()
    problem = make_problem(
        ids=["w"],
        xy=np.array([[25.0, 6.3]]),
        sigma=None,
        field=box(-1, -1, 60, 6.2),
        start=Pose(0.0, 0.0, 0.0),
        robot=PARAMS.robot,
    )  # a weed just outside the field: every patch through it leaves the field
    targets = make_targets(problem.weeds, problem.reachable_mask)
    route, path = Route(poses), path_through(poses, R)
    new_route, new_path, repaired, added = repair_coverage(route, path, problem, targets, PARAMS)
    assert repaired == []
    np.testing.assert_array_equal(new_path.poses, path.poses)
    assert added == 0.0
