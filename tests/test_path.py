"""Dubins joins of a route into one sampled path, concatenation and arc length."""

from __future__ import annotations

import numpy as np
import pytest

from planner import dubins
from planner.path import concat, path_length, path_through
from planner.types import Path

R = 2.0


def random_route(rng: np.random.Generator, n: int) -> np.ndarray:
    xy = np.cumsum(rng.uniform(-6.0, 6.0, (n, 2)), axis=0)
    return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])


def sample_indices_of(path: Path, poses: np.ndarray) -> np.ndarray:
    """Index of the path sample nearest to each pose (position and heading)."""
    d = np.hypot(*(path.poses[None, :, :2] - poses[:, None, :2]).transpose(2, 0, 1))
    d += np.abs(dubins.wrap_angle(path.poses[None, :, 2] - poses[:, None, 2]))
    idx = np.argmin(d, axis=1)
    assert np.all(d[np.arange(len(poses)), idx] < 1e-6)
    return idx


def test_path_through_visits_every_pose_in_order() -> None:
    rng = np.random.default_rng(0)
    route = random_route(rng, 60)
    step = 0.1
    path = path_through(route, R, step)
    assert path.poses.shape == (len(path.curvature), 3)
    idx = sample_indices_of(path, route)
    assert idx[0] == 0 and idx[-1] == len(path.poses) - 1
    assert np.all(np.diff(idx) > 0)
    # Length is the sum of the per-pair Dubins lengths; spacing is bounded by step.
    expected = dubins.distance(route[:-1], route[1:], R).sum()
    assert path_length(path) == pytest.approx(float(expected), rel=1e-9)
    chord = np.hypot(*np.diff(path.poses[:, :2], axis=0).T)
    assert np.all(chord <= step * (1 + 1e-9))
    # No duplicated samples, in particular at the joints.
    assert np.all(chord > 1e-9)
    assert set(np.unique(path.curvature)) <= {1 / R, 0.0, -1 / R}


def test_path_through_is_continuous_in_heading() -> None:
    rng = np.random.default_rng(1)
    path = path_through(random_route(rng, 30), R, 0.05)
    dyaw = np.abs(dubins.wrap_angle(np.diff(path.poses[:, 2])))
    # A piece of arc length <= step turns by at most step / R.
    assert dyaw.max() <= 0.05 / R * (1 + 1e-9)


def test_path_through_single_and_repeated_poses() -> None:
    one = path_through(np.array([[1.0, 2.0, 7.0]]), R)
    assert one.poses.shape == (1, 3) and one.curvature.shape == (1,)
    assert one.poses[0, 2] == pytest.approx(dubins.wrap_angle(7.0))
    assert path_length(one) == 0.0
    same = path_through(np.array([[1.0, 2.0, 0.5]] * 4), R)
    assert len(same.poses) == 1
    route = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [5.0, 0.0, 0.0], [9.0, 0.0, 0.0]])
    path = path_through(route, R, 0.5)
    assert np.all(np.hypot(*np.diff(path.poses[:, :2], axis=0).T) > 1e-9)
    assert path_length(path) == pytest.approx(9.0)
    with pytest.raises(ValueError):
        path_through(np.zeros((0, 3)), R)


def test_path_through_many_pairs_matches_pairwise_sampling() -> None:
    rng = np.random.default_rng(2)
    route = random_route(rng, 400)
    path = path_through(route, R, 0.2)
    sol = dubins.shortest(route[:-1], route[1:], R)
    parts = []
    for i in range(len(route) - 1):
        poses, curv = dubins.sample(route[i], int(sol.word[i]), sol.segments[i], R, 0.2)
        parts.append(Path(poses, curv))
    joined = concat(parts)
    np.testing.assert_allclose(path.poses, joined.poses, atol=1e-9)
    np.testing.assert_array_equal(path.curvature, joined.curvature)


def test_concat_round_trips_a_split_path() -> None:
    rng = np.random.default_rng(3)
    route = random_route(rng, 9)
    whole = path_through(route, R, 0.1)
    halves = [path_through(route[:5], R, 0.1), path_through(route[4:], R, 0.1)]
    joined = concat(halves)
    np.testing.assert_allclose(joined.poses, whole.poses, atol=1e-9)
    np.testing.assert_array_equal(joined.curvature, whole.curvature)
    # Empty paths are skipped; a single path is returned as is.
    empty = Path(np.zeros((0, 3)), np.zeros(0))
    np.testing.assert_array_equal(concat([empty, whole, empty]).poses, whole.poses)


def test_concat_rejects_gaps() -> None:
    a = path_through(np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]]), R)
    b = path_through(np.array([[5.1, 0.0, 0.0], [9.0, 0.0, 0.0]]), R)
    with pytest.raises(ValueError):
        concat([a, b])
    with pytest.raises(ValueError):
        concat([])


def test_path_length_is_exact_on_arcs() -> None:
    # A full circle sampled with only 8 pieces: chords underestimate, arc length does not.
    theta = np.linspace(0.0, 2 * np.pi, 9)
    poses = np.column_stack([R * np.sin(theta), R - R * np.cos(theta), theta])
    circle = Path(poses, np.full(9, 1 / R))
    assert path_length(circle) == pytest.approx(2 * np.pi * R, rel=1e-12)
    assert circle.length < 0.98 * 2 * np.pi * R
    straight = Path(np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]]), np.zeros(2))
    assert path_length(straight) == pytest.approx(5.0)


@pytest.mark.parametrize("tail_repeats", [0, 5])
def test_path_through_in_slices_is_the_one_pass_result_bit_for_bit(monkeypatch, tail_repeats):
    """A long route is sampled a slice of joins at a time (issue 18: memory); the samples
    and curvatures are exactly those of one pass, also when the last slice joins a pose to
    itself only."""
    import planner.path as path_mod

    rng = np.random.default_rng(5)
    poses = np.column_stack(
        [np.cumsum(rng.random(60) * 6), rng.random(60) * 10, rng.random(60) * 6.3]
    )
    poses = np.vstack([poses, np.repeat(poses[-1:], tail_repeats, axis=0)])
    whole = path_through(poses, 2.0)
    monkeypatch.setattr(path_mod, "_JOINS_PER_PASS", 7 if tail_repeats == 0 else 5)
    sliced = path_mod.path_through(poses, 2.0)
    assert np.array_equal(sliced.poses, whole.poses)
    assert np.array_equal(sliced.curvature, whole.curvature)
