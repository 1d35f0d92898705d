"""Obstacles: configuration space, unreachable weeds, target adjustment and final-path clearance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from planner.geometry import distance_to_polyline
from planner.obstacles import ObstacleSpace, adjust_targets, clear_route, mark_unreachable
from planner.params import PlanParams
from planner.path import path_through
from planner.preprocess import make_targets
from planner.problem import make_problem
from planner.types import Pose, Route
from planner.validate import validate

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m
MARGIN = PARAMS.obstacles.safe_margin_m
FIELD = box(0.0, 0.0, 60.0, 40.0)
SQUARE = box(25.0, 15.0, 35.0, 25.0)  # grown: [23.6, 36.4] x [13.6, 26.4]


START = Pose(5.0, 20.0, 0.0)


def _problem(xy, obstacles=SQUARE, field=FIELD, start=START):
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    p = make_problem(
        [f"w{i}" for i in range(len(xy))], xy, None, field, start, PARAMS.robot, obstacles
    )
    return mark_unreachable(p, PARAMS)


def _reasons(problem):
    return {u.weed_index: u.reason for u in problem.unreachable}


def test_weed_deep_inside_is_unreachable_with_reason():
    p = _problem([[30.0, 20.0], [24.0, 20.0], [10.0, 10.0]])
    assert _reasons(p) == {0: "inside_obstacle", 1: "inside_obstacle"}
    assert "inside the obstacles grown" in p.unreachable[0].detail


def test_weed_inside_margin_within_reach_of_the_grown_edge_stays_reachable():
    r = PARAMS.robot.tool_half_width_m - PARAMS.robot.tracking_margin_m
    inside = 23.6 + 0.6 * r  # inside the grown square, 0.6 r from its west edge
    p = _problem([[inside, 20.0]])
    assert p.unreachable == ()


def test_weed_outside_the_field_reason():
    p = _problem([[-1.0, 20.0], [0.1, 20.0]])
    assert _reasons(p) == {0: "outside_field"}


def test_validator_accepts_the_unreachable_verdicts():
    p = _problem([[30.0, 20.0], [-1.0, 20.0], [10.0, 20.0]])
    path = path_through(np.array([[5.0, 20.0, 0.0], [15.0, 20.0, 0.0]]), R)
    report = validate(path, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()


def test_grow_is_the_one_keepout_rule():
    from planner.obstacles.cspace import grow, grown_obstacles

    # shapely's default resolution at the corners, as the validator always grew obstacles (a
    # coarser outline would cut the arcs and let a path the validator rejects through)
    assert grow(SQUARE, MARGIN).equals_exact(SQUARE.buffer(MARGIN, quad_segs=16), 0.0)
    p = _problem([[10.0, 10.0]])
    grown = grown_obstacles(p, PARAMS)
    assert grown is not None and grown.equals_exact(grow(SQUARE, MARGIN), 0.0)
    assert ObstacleSpace.of(p, PARAMS).grown.equals_exact(grown, 0.0)
    assert grown_obstacles(_problem([[10.0, 10.0]], obstacles=None), PARAMS) is None


def test_mark_unreachable_keeps_existing_entries_and_matches_the_grown_rule():
    from planner.obstacles.cspace import mark_unreachable_in_grown

    xy = np.array([[30.0, 20.0], [10.0, 10.0]])
    p = make_problem(
        ["a", "b"],
        xy,
        np.array([0.0, 0.5]),
        FIELD,
        Pose(5, 20, 0),
        replace(PARAMS.robot, area_confidence=0.0),  # weed b unreachable, not an area target
        SQUARE,
    )
    out = mark_unreachable(p, PARAMS)
    assert [(u.weed_index, u.reason) for u in out.unreachable] == [
        (0, "inside_obstacle"),
        (1, "uncertainty"),
    ]
    direct = mark_unreachable_in_grown(p, SQUARE.buffer(MARGIN))
    assert direct.unreachable == out.unreachable


def test_adjust_targets_moves_targets_out_of_the_keepout_and_keeps_coverage():
    r = PARAMS.robot.tool_half_width_m - PARAMS.robot.tracking_margin_m
    xy = np.array([[23.6 + 0.5 * r, 20.0], [23.6 + 0.5 * r, 20.1], [10.0, 10.0]])
    p = _problem(xy)
    targets = adjust_targets(make_targets(p.weeds, p.reachable_mask), p, PARAMS)
    space = ObstacleSpace.of(p, PARAMS)
    assert space.admissible(targets.xy).all()
    covered = sorted(j for m in targets.members for j in m)
    assert covered == [0, 1, 2]
    for k, members in enumerate(targets.members):
        for j in members:
            d = np.hypot(*(targets.xy[k] - p.weeds.xy[j]))
            assert d + targets.radius[k] <= p.weeds.radius[j] + 1e-9


def _check_admissible(path, problem):
    grown = problem.obstacles.buffer(MARGIN)
    xy = path.poses[:, :2]
    assert not shapely.contains_xy(grown, xy[:, 0], xy[:, 1]).any()
    assert shapely.intersects_xy(problem.field.buffer(1e-6), xy[:, 0], xy[:, 1]).all()


def test_clear_route_detours_a_straight_line_through_an_obstacle():
    weeds = [[10.0, 20.0], [50.0, 20.0], [30.0, 12.0]]
    p = _problem(weeds)
    poses = np.array([[5.0, 20.0, 0.0], [10.0, 20.0, 0.0], [30.0, 12.0, 0.0], [50.0, 20.0, 0.0]])
    path = path_through(poses, R)
    assert not ObstacleSpace.of(p, PARAMS).admissible(path.xy).all()  # the route cuts the keep-out
    route2, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    _check_admissible(path2, p)
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()
    assert sum(trace["pieces"].values()) >= 1
    # every route pose lies on the new path
    assert distance_to_polyline(route2.poses[:, :2], path2.xy).max() < 1e-6


def test_clear_route_keeps_an_admissible_path_unchanged():
    p = _problem([[10.0, 5.0]])
    poses = np.array([[5.0, 20.0, 0.0], [10.0, 5.0, -1.0]])
    path = path_through(poses, R)
    route2, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    assert path2 is path and route2.poses is poses
    assert trace["pieces"] == {}


def test_clear_route_brings_a_turn_back_inside_the_field():
    # a pose at the field edge facing out: its join must turn inside
    p = _problem([[10.0, 38.5], [20.0, 38.5]], obstacles=None, start=Pose(5.0, 20.0, np.pi / 2))
    poses = np.array([[5.0, 20.0, np.pi / 2], [10.0, 38.5, np.pi / 2], [20.0, 38.5, -np.pi / 2]])
    path = path_through(poses, R)
    assert not ObstacleSpace.of(p, PARAMS).admissible(path.xy).all()
    _, path2, _ = clear_route(Route(poses), path, p, PARAMS)
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()


def test_clear_route_covers_a_weed_inside_the_margin_near_the_grown_edge():
    r = PARAMS.robot.tool_half_width_m - PARAMS.robot.tracking_margin_m
    weed = [23.6 + 0.7 * r, 20.0]  # inside the grown square, coverable from its west edge
    p = _problem([weed, [10.0, 30.0]])
    assert p.unreachable == ()
    poses = np.array([[5.0, 20.0, 0.0], [*weed, 0.0], [10.0, 30.0, np.pi]])
    path = path_through(poses, R)
    _, path2, _ = clear_route(Route(poses), path, p, PARAMS)
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()


def test_concave_obstacle_detour():
    u_shape = Polygon(
        [(20, 5), (40, 5), (40, 35), (35, 35), (35, 12), (25, 12), (25, 35), (20, 35)]
    )
    p = _problem([[10.0, 20.0], [50.0, 20.0], [30.0, 30.0]], obstacles=u_shape)
    poses = np.array([[5.0, 20.0, 0.0], [10.0, 20.0, 0.0], [30.0, 30.0, 0.0], [50.0, 20.0, 0.0]])
    path = path_through(poses, R)
    _, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()
    assert Point(30.0, 30.0).distance(shapely.linestrings(path2.xy)) <= p.weeds.radius[2]


@pytest.mark.parametrize("seed", [0, 1])
def test_obstacle_space_project_lands_in_the_admissible_region(seed):
    rng = np.random.default_rng(seed)
    p = _problem([[10.0, 10.0]])
    space = ObstacleSpace.of(p, PARAMS)
    pts = rng.uniform([20, 10], [40, 30], size=(200, 2))
    moved = space.project(pts)
    assert space.admissible(moved).all()
    ok = space.admissible(pts)
    assert np.array_equal(moved[ok], pts[ok])


def test_clear_route_keeps_out_of_a_hole_in_the_field():
    # a field with a pond cut out of it: the hole is "outside the field"
    field = box(0.0, 0.0, 60.0, 40.0).difference(box(25.0, 15.0, 35.0, 25.0))
    p = _problem([[10.0, 20.0], [50.0, 20.0]], obstacles=None, field=field)
    poses = np.array([[5.0, 20.0, 0.0], [10.0, 20.0, 0.0], [50.0, 20.0, 0.0]])
    path = path_through(poses, R)
    _, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()
    assert trace["pieces"]
