"""Waypoints follow the sampled path within the chord error, and carry the right speeds."""

from __future__ import annotations

import numpy as np
import pytest

from planner.params import RobotParams
from planner.path import path_through
from planner.types import Path
from planner.waypoints import Waypoint, waypoints_from_path


def xy_of(wps: list[Waypoint]) -> np.ndarray:
    return np.array([[w.x, w.y] for w in wps])


def distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest segment of the polyline."""
    a, b = poly[:-1][None], poly[1:][None]
    ab = b - a
    den = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    t = np.clip(np.sum((points[:, None] - a) * ab, axis=-1) / den, 0.0, 1.0)
    foot = a + t[..., None] * ab
    return np.min(np.hypot(*(points[:, None] - foot).transpose(2, 0, 1)), axis=1)


def random_route(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    xy = np.cumsum(rng.uniform(-spread, spread, (n, 2)), axis=0)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])


@pytest.mark.parametrize(
    ("radius", "error", "seed", "n"),
    [(2.0, 0.05, 0, 40), (2.0, 0.05, 1, 40), (0.5, 0.05, 2, 40), (8.0, 0.01, 3, 8)],
)
def test_polyline_stays_within_chord_error(radius: float, error: float, seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    path = path_through(random_route(rng, n, 4 * radius), radius, 0.05)
    robot = RobotParams(turning_radius_m=radius)
    wps = waypoints_from_path(path, robot, max_chord_error_m=error)
    poly = xy_of(wps)
    assert np.max(distance_to_polyline(path.xy, poly)) <= error
    np.testing.assert_array_equal(poly[0], path.xy[0])
    np.testing.assert_array_equal(poly[-1], path.xy[-1])
    assert np.all(np.hypot(*np.diff(poly, axis=0).T) <= 10.0 + 1e-9)
    assert np.all(np.hypot(*np.diff(poly, axis=0).T) > 0.0)
    # Not just every sample: waypoints are far sparser than the 5 cm path samples.
    assert len(wps) < len(path.poses) / 5


def test_arc_spacing_follows_the_sagitta_bound() -> None:
    radius, error = 2.0, 0.05
    theta = np.linspace(0.0, 2 * np.pi, 2001)
    circle = Path(
        np.column_stack([radius * np.sin(theta), radius - radius * np.cos(theta), theta]),
        np.full(theta.size, 1 / radius),
    )
    wps = waypoints_from_path(circle, RobotParams(turning_radius_m=radius), max_chord_error_m=error)
    poly = xy_of(wps)
    gaps = np.hypot(*np.diff(poly, axis=0).T)
    # Chord of the longest admissible arc: 2 r sin(acos(1 - e / r)).
    longest = 2 * radius * np.sin(np.arccos(1 - error / radius))
    assert np.all(gaps <= longest + 1e-9)
    # ... and the spacing is not much tighter than needed.
    assert len(wps) <= int(np.ceil(2 * np.pi * radius / (longest))) + 2
    assert np.max(distance_to_polyline(circle.xy, poly)) <= error
    assert all(w.curved for w in wps)


def test_long_straight_spacing() -> None:
    robot = RobotParams()
    straight = path_through(
        np.array([[0.0, 0.0, 0.3], [95 * np.cos(0.3), 95 * np.sin(0.3), 0.3]]),
        robot.turning_radius_m,
        0.05,
    )
    wps = waypoints_from_path(straight, robot, max_spacing_m=10.0)
    gaps = np.hypot(*np.diff(xy_of(wps), axis=0).T)
    assert np.all(gaps <= 10.0 + 1e-9)
    assert len(wps) == 11  # ceil(95 / 10) legs, evenly spread
    assert all(not w.curved and w.speed_mps == robot.v_straight_mps for w in wps)
    # A straight given by its two end samples only is subdivided too.
    sparse = Path(np.array([[0.0, 0.0, 0.0], [35.0, 0.0, 0.0]]), np.zeros(2))
    xs = [w.x for w in waypoints_from_path(sparse, robot, max_spacing_m=10.0)]
    assert np.all(np.diff(xs) <= 10.0 + 1e-9) and xs[0] == 0.0 and xs[-1] == 35.0


def test_speeds_switch_where_curvature_switches() -> None:
    robot = RobotParams(turning_radius_m=2.0, v_straight_mps=0.9, v_curved_mps=0.3)
    rng = np.random.default_rng(4)
    path = path_through(random_route(rng, 25, 9.0), robot.turning_radius_m, 0.05)
    wps = waypoints_from_path(path, robot)
    poly = xy_of(wps)
    curved_piece = np.abs(path.curvature) > 0.05 / robot.turning_radius_m
    for w in wps:
        assert w.speed_mps == (robot.v_curved_mps if w.curved else robot.v_straight_mps)
    # Every sample where the kind of piece changes is a waypoint, with the new kind.
    switch = np.flatnonzero(np.diff(np.sign(path.curvature[:-1]) * curved_piece[:-1]) != 0) + 1
    assert switch.size > 10
    for j in switch:
        d = np.hypot(*(poly - path.xy[j]).T)
        i = int(np.argmin(d))
        assert d[i] < 1e-9
        assert wps[i].curved == bool(curved_piece[j])
    # Each waypoint's kind is that of the path piece it starts on.
    idx = [int(np.argmin(np.hypot(*(path.xy - p).T))) for p in poly[:-1]]
    assert [w.curved for w in wps[:-1]] == [bool(curved_piece[i]) for i in idx]


def test_varying_curvature_is_refined_by_measurement() -> None:
    # A spiral whose stored curvature understates the real one: the sagitta spacing alone is
    # too coarse, the measuring step must add waypoints.
    s = np.linspace(0.0, 40.0, 4001)
    k_true = 0.1 + 0.02 * s
    yaw = np.cumsum(np.concatenate([[0.0], k_true[:-1] * np.diff(s)]))
    xy = np.cumsum(np.column_stack([np.cos(yaw), np.sin(yaw)]) * 0.01, axis=0)
    path = Path(np.column_stack([xy, yaw]), 0.5 * k_true)
    robot = RobotParams(turning_radius_m=1.0)
    wps = waypoints_from_path(path, robot, max_chord_error_m=0.02)
    assert np.max(distance_to_polyline(path.xy, xy_of(wps))) <= 0.02


def test_single_sample_and_bad_arguments() -> None:
    robot = RobotParams()
    one = Path(np.array([[1.0, 2.0, 0.0]]), np.zeros(1))
    assert waypoints_from_path(one, robot) == [Waypoint(1.0, 2.0, robot.v_straight_mps, False)]
    with pytest.raises(ValueError):
        waypoints_from_path(Path(np.zeros((0, 3)), np.zeros(0)), robot)
    with pytest.raises(ValueError):
        waypoints_from_path(one, robot, max_chord_error_m=0.0)


def test_duplicate_samples_do_not_duplicate_waypoints() -> None:
    robot = RobotParams()
    poses = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [5.0, 0.0, 0.0], [9.0, 0.0, 0.0]])
    path = Path(poses, np.array([0.0, 0.5, 0.0, 0.0]))
    wps = waypoints_from_path(path, robot)
    poly = xy_of(wps)
    assert np.all(np.hypot(*np.diff(poly, axis=0).T) > 0.0)
    assert not wps[1].curved  # the zero-length "curved" piece at x = 5 does not slow the robot


def test_listed_samples_become_waypoints() -> None:
    route = np.array([[0.0, 0.0, 0.0], [6.0, 2.0, 1.2], [3.0, 7.0, 2.8], [-2.0, 4.0, -1.0]])
    path = path_through(route, 2.0)
    idx = [int(np.argmin(np.hypot(*(path.xy - p[:2]).T))) for p in route]
    without = waypoints_from_path(path, RobotParams())
    with_route = waypoints_from_path(path, RobotParams(), through=np.array(idx))
    pts = np.array([[w.x, w.y] for w in with_route])
    for p in route:
        assert np.min(np.hypot(*(pts - p[:2]).T)) < 1e-9
    assert len(with_route) >= len(without)
