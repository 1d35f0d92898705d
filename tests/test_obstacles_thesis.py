"""The thesis's obstacle algorithms: dynamic grids (Alg. 6), salient points, the lattice graph
with automatic step length and the bounded step-back (Alg. 10), the tail around obstacles
(Alg. 11) and the behavioral wrapper (Alg. 7)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from planner.obstacles import lattice
from planner.obstacles.collision import first_collision, salient_points
from planner.obstacles.cspace import ObstacleSpace, mark_unreachable
from planner.obstacles.grid import dynamic_grids, turn_extent
from planner.obstacles.legs import (
    ObstacleContext,
    avoid_route,
    obstacle_free_leg,
    plan_leg,
    route_tail,
)
from planner.params import PlanParams
from planner.problem import make_problem
from planner.types import Pose

PARAMS = PlanParams()
FIELD = box(0.0, 0.0, 60.0, 40.0)
SQUARE = box(25.0, 15.0, 35.0, 25.0)


def _ctx(obstacles=SQUARE, params=PARAMS, field=FIELD):
    p = make_problem(
        ["a"], np.array([[5.0, 5.0]]), None, field, Pose(5, 20, 0), params.robot, obstacles
    )
    return ObstacleContext.of(mark_unreachable(p, params), params)


def test_turn_extent_is_a_quarter_turn_of_extreme_angle_steps():
    dx, dy = turn_extent(PARAMS)
    theta = math.radians(PARAMS.obstacles.graph_angle_deg)
    n = math.ceil(math.pi / 2 / theta)
    # a quarter turn never tighter than R moves at least R both ways, at most n steps
    assert PARAMS.robot.turning_radius_m <= dy <= n * PARAMS.obstacles.min_step_m
    assert 0.0 < dx <= n * PARAMS.obstacles.min_step_m


def test_dynamic_grid_cells_and_buffer_points():
    ctx = _ctx()
    (g,) = ctx.grids
    _, dy = turn_extent(PARAMS)
    xmin, ymin, xmax, ymax = g.bounds
    gx0, gy0, gx1, gy1 = g.polygon.bounds
    assert np.allclose([gx0 - xmin, gy0 - ymin, xmax - gx1, ymax - gy1], 1.5 * dy)
    inside = shapely.contains_xy(g.polygon, g.centres[:, 0], g.centres[:, 1])
    assert np.array_equal(inside, g.occupied)
    d = shapely.distance(g.polygon, shapely.points(g.buffer_points))
    assert len(g.buffer_points) > 0
    assert (d > 0).all() and (d <= PARAMS.obstacles.buffer_distance_m + 1e-9).all()


def test_salient_points_lie_either_side_of_the_move():
    ctx = _ctx()
    g = ctx.grids[0]
    sp = salient_points(g, np.array([10.0, 20.0, 0.0]))
    assert sp[0, 1] > 20.0 > sp[1, 1]  # left (north) and right (south) of an eastward move
    assert first_collision(np.array([10.0, 20.0]), np.array([50.0, 20.0]), ctx.grids) == 0
    assert first_collision(np.array([10.0, 5.0]), np.array([50.0, 5.0]), ctx.grids) is None


def test_auto_step_grows_with_distance_and_respects_the_minimum():
    o = PARAMS.obstacles
    assert lattice.auto_step(1.0, o) == o.min_step_m
    assert lattice.auto_step(100.0, o) > lattice.auto_step(50.0, o) > o.min_step_m


def test_lattice_search_reaches_a_goal_round_an_obstacle():
    ctx = _ctx()
    r = PARAMS.robot.turning_radius_m
    spec = lattice.LatticeSpec(
        radius=r, curvatures=(1 / r, 0.0, -1 / r), step=1.0, cell=0.4, max_expansions=5000
    )
    res = lattice.search(
        np.array([15.0, 20.0, 0.0]), np.array([[45.0, 20.0, 0.0]]), ctx.space, spec
    )
    assert res is not None
    assert np.allclose(res.samples[-1], [45.0, 20.0, 0.0], atol=1e-6)
    assert ctx.space.admissible(res.samples[:, :2]).all()
    assert np.hypot(*np.diff(res.samples[:, :2], axis=0).T).max() <= 0.05 + 1e-9


def test_lattice_search_with_a_via_point_passes_within_its_reach():
    ctx = _ctx()
    r = PARAMS.robot.turning_radius_m
    spec = lattice.LatticeSpec(
        radius=r, curvatures=(1 / r, 0.0, -1 / r), step=1.0, cell=0.4, max_expansions=5000
    )
    start, goal = np.array([15.0, 20.0, 0.0]), np.array([[45.0, 20.0, 0.0]])
    south = np.array([30.0, 8.0])  # the square's far side from the plain search's way round
    plain = lattice.search(start, goal, ctx.space, spec)
    res = lattice.search(start, goal, ctx.space, spec, via=(south, 0.5))
    assert plain is not None and res is not None
    assert np.hypot(*(plain.samples[:, :2] - south).T).min() > 0.5
    assert np.hypot(*(res.samples[:, :2] - south).T).min() <= 0.5
    assert np.allclose(res.samples[-1], goal[0], atol=1e-6)
    assert ctx.space.admissible(res.samples[:, :2]).all()


def test_lattice_search_without_shots_stops_within_goal_tol():
    ctx = _ctx()
    r = PARAMS.robot.turning_radius_m
    spec = lattice.LatticeSpec(
        radius=r, curvatures=(0.3, -0.3), step=1.5, cell=0.4, goal_tol=0.75, shot=False
    )
    goal = np.array([[45.0, 20.0, 0.0]])
    res = lattice.search(np.array([15.0, 20.0, 0.0]), goal, ctx.space, spec)
    assert res is not None
    gap = float(np.hypot(*(res.samples[-1, :2] - goal[0, :2])))
    assert 1e-6 < gap <= 0.75  # a lattice node near the goal, no Dubins shot onto it
    assert ctx.space.admissible(res.samples[:, :2]).all()


def test_lattice_primitives_must_not_turn_tighter_than_the_radius():
    r = PARAMS.robot.turning_radius_m
    spec = lattice.LatticeSpec(radius=r, curvatures=(1.01 / r, 0.0), step=1.0, cell=0.4)
    with pytest.raises(ValueError, match="tighter than the turning radius"):
        lattice.search(np.zeros(3), np.ones((1, 3)), _ctx().space, spec)


def test_obstacle_free_leg_goes_round_the_obstacle():
    ctx = _ctx()
    p0, p1 = np.array([10.0, 20.0, 0.0]), np.array([50.0, 20.0, 0.0])
    poses = obstacle_free_leg(p0, p1, ctx)
    assert np.allclose(poses[-1], p1)
    line = shapely.LineString(np.vstack([p0[:2], poses[:, :2]]))
    assert not line.intersects(SQUARE)
    assert ctx.trace["collisions"] == 1


def _dead_end_ctx():
    # A slot 3 m wide, closed at its east end: the thesis lattice (turns no tighter than
    # step / angle ~ 6 m) cannot turn inside it, and the goal lies beyond the closed end.
    slot = Polygon(
        [(10, 10), (40, 10), (40, 30), (10, 30), (10, 22.9), (34, 22.9), (34, 17.1), (10, 17.1)]
    )
    return _ctx(obstacles=slot, field=box(0, 0, 60, 40))


def test_step_back_is_bounded_and_ends_on_a_dead_end():
    ctx = _dead_end_ctx()
    history = np.column_stack([np.linspace(1.0, 8.0, 8), np.full(8, 20.0), np.zeros(8)])
    leg = plan_leg(history[-1], np.array([50.0, 20.0, 0.0]), ctx, history)
    # more earlier poses than retries: the bound, not the history, ends the loop
    assert ctx.trace["step_backs"] == PARAMS.obstacles.step_back_retries
    assert leg.how in ("visibility", "unresolved") or leg.how.startswith("step_back")
    assert np.allclose(leg.poses[-1], [50.0, 20.0, 0.0])


def test_step_back_never_retries_the_pose_it_is_at():
    # The printed Algorithm 10 steps back to P_c[-1], i.e. where it already is, for ever.
    ctx = _dead_end_ctx()
    same = np.repeat([[8.0, 20.0, 0.0]], 6, axis=0)
    # the largest bound allowed, well above the 6 poses of history
    params = replace(PARAMS, obstacles=replace(PARAMS.obstacles, step_back_retries=20))
    ctx = replace(ctx, params=params)
    plan_leg(same[-1], np.array([50.0, 20.0, 0.0]), ctx, same)
    assert ctx.trace.get("step_backs", 0) == 0


def test_avoid_route_requeues_what_a_step_back_gave_up():
    ctx = _ctx()
    poses = np.array([[5.0, 20.0, 0.0], [20.0, 20.0, 0.0], [50.0, 20.0, 0.0], [55.0, 5.0, 0.0]])
    out, requeued = avoid_route(poses, ctx)
    assert np.allclose(out[0], poses[0]) and np.allclose(out[-1], poses[-1])
    kept = {tuple(np.round(p[:2], 6)) for p in np.vstack([out, requeued])}
    assert all(tuple(np.round(p[:2], 6)) in kept for p in poses)
    # every straight move of the new route misses the obstacle
    for a, b in zip(out[:-1], out[1:], strict=True):
        assert not shapely.LineString([a[:2], b[:2]]).intersects(SQUARE)


def test_route_tail_visits_points_obstacle_by_obstacle():
    second = box(45.0, 5.0, 50.0, 12.0)
    ctx = _ctx(obstacles=shapely.union(SQUARE, second))
    pts = np.array([[24.0, 14.0], [36.0, 26.0], [44.0, 4.0], [51.0, 13.0], [36.0, 14.0]])
    tail = route_tail(np.array([5.0, 20.0, 0.0]), pts, ctx)
    visited = {tuple(p) for p in np.round(tail[:, :2], 9)}
    assert all(tuple(p) in visited for p in np.round(pts, 9))
    # the square's three points come before the second obstacle's two
    order = [int(np.flatnonzero(np.all(np.isclose(tail[:, :2], p), axis=1))[0]) for p in pts]
    assert max(order[0], order[1], order[4]) < min(order[2], order[3])
    line = shapely.LineString(np.vstack([[5.0, 20.0], tail[:, :2]]))
    assert not line.intersects(shapely.union(SQUARE, second))


def test_grid_and_space_without_obstacles():
    ctx = _ctx(obstacles=None)
    assert ctx.grids == [] and dynamic_grids(ctx.space, PARAMS) == []
    leg = plan_leg(np.array([5.0, 5.0, 0.0]), np.array([50.0, 30.0, 0.0]), ctx)
    assert leg.how == "straight"
    assert isinstance(ctx.space, ObstacleSpace)
