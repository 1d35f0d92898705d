"""Dubins open TSP: heading DP optimality, comparison with heading heuristics, tour shape."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.dotsp import (
    dubins_open_tour,
    dubins_tour,
    heading_candidates,
    optimise_headings,
    tour_length,
)
from planner.dubins import distance
from planner.tsp import open_tour

R = 2.0


def _length(start: np.ndarray, xy: np.ndarray, yaw: np.ndarray, radius: float = R) -> float:
    return tour_length(np.vstack([start, np.column_stack([xy, yaw])]), radius)


def _instance(seed: int, k: int, span: float = 12.0):
    rng = np.random.default_rng(seed)
    start = np.array([*rng.uniform(0, span, 2), rng.uniform(-np.pi, np.pi)])
    return start, rng.uniform(0, span, (k, 2))


@pytest.mark.parametrize("seed", range(6))
def test_heading_dp_is_exactly_optimal_over_its_candidates(seed: int) -> None:
    start, xy = _instance(seed, k=4)
    cand = heading_candidates(start[:2], xy, n_headings=4)  # (4, 6): 6^4 combinations
    combos = np.array(list(itertools.product(range(cand.shape[1]), repeat=len(xy))))
    yaws = cand[np.arange(len(xy)), combos]  # (C, K)
    seq = np.empty((len(combos), len(xy) + 1, 3))
    seq[:, 0] = start
    seq[:, 1:, :2] = xy
    seq[:, 1:, 2] = yaws
    brute = distance(seq[:, :-1], seq[:, 1:], R).sum(axis=1).min()
    dp = _length(start, xy, optimise_headings(start, xy, R, n_headings=4))
    assert dp == pytest.approx(brute, rel=1e-12, abs=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_heading_dp_beats_every_heading_heuristic(seed: int) -> None:
    start, xy = _instance(100 + seed, k=25, span=30.0)
    xy = xy[open_tour(xy, start[:2])]
    dp = _length(start, xy, optimise_headings(start, xy, R))
    seq = np.vstack([start[:2], xy])
    chord = np.arctan2(*np.diff(seq, axis=0)[:, ::-1].T)  # direction of the edge into each point
    toward_next = np.append(chord[1:], chord[-1])
    # alternating algorithm (Savla, Frazzoli & Bullo): every second edge driven straight, i.e.
    # both its end points take its direction
    alternating = chord.copy()
    odd = np.arange(1, len(xy), 2)
    alternating[odd - 1] = chord[odd]
    heuristics = {
        "arrive_straight": chord,
        "toward_next": toward_next,
        "alternating": alternating,
        **{f"const_{h:.2f}": np.full(len(xy), h) for h in np.linspace(-np.pi, np.pi, 16, False)},
    }
    rng = np.random.default_rng(seed)
    cand = heading_candidates(start[:2], xy, 16)
    for i in range(20):
        heuristics[f"random_{i}"] = cand[np.arange(len(xy)), rng.integers(0, 18, len(xy))]
    for name, yaw in heuristics.items():
        assert dp <= _length(start, xy, yaw) + 1e-9, name


def test_finer_heading_grid_is_never_worse_when_it_contains_the_coarser() -> None:
    start, xy = _instance(9, k=30, span=25.0)
    coarse = _length(start, xy, optimise_headings(start, xy, R, n_headings=8))
    fine = _length(start, xy, optimise_headings(start, xy, R, n_headings=16))
    assert fine <= coarse + 1e-9


def test_open_tour_shape_and_content() -> None:
    start, xy = _instance(3, k=40, span=40.0)
    poses = dubins_open_tour(start, xy, R)
    assert poses.shape == (41, 3)
    np.testing.assert_array_equal(poses[0], start)
    # every point exactly once, in some order
    rows = {tuple(p) for p in np.round(poses[1:, :2], 12)}
    assert rows == {tuple(p) for p in np.round(xy, 12)}
    assert np.all(np.abs(poses[1:, 2]) <= np.pi)


def test_tour_by_products_are_consistent() -> None:
    start, xy = _instance(4, k=60, span=50.0)
    tour = dubins_tour(start, xy, R)
    np.testing.assert_array_equal(tour.poses[1:, :2], xy[tour.order])
    assert tour.length_m == pytest.approx(tour_length(tour.poses, R), rel=1e-12)
    assert tour.length_m >= tour.euclidean_length_m - 1e-9


def test_tiny_radius_tends_to_the_euclidean_tour() -> None:
    start, xy = _instance(5, k=30, span=50.0)
    tour = dubins_tour(start, xy, 1e-4, n_headings=8)
    assert tour.length_m == pytest.approx(tour.euclidean_length_m, rel=1e-3)


def test_dubins_tour_is_shorter_than_heading_toward_next_on_a_dense_field() -> None:
    # The baseline's purpose: on dense points the heading choice matters a lot.
    rng = np.random.default_rng(11)
    xy = rng.uniform(0, 30, (150, 2))
    start = np.array([15.0, 0.0, np.pi / 2])
    tour = dubins_tour(start, xy, R)
    pts = tour.poses[1:, :2]
    seq = np.vstack([start[:2], pts])
    toward_next = np.arctan2(*np.diff(seq, axis=0)[:, ::-1].T)
    toward_next = np.append(toward_next[1:], toward_next[-1])
    assert tour.length_m < 0.9 * _length(start, pts, toward_next)


def test_empty_and_single_point() -> None:
    start = np.array([1.0, 2.0, 0.0])
    np.testing.assert_array_equal(dubins_open_tour(start, np.zeros((0, 2)), R), start[None])
    poses = dubins_open_tour(start, np.array([[10.0, 2.0]]), R)
    assert poses.shape == (2, 3)
    # dead ahead: the arriving-edge heading makes it one straight of 9 m
    assert tour_length(poses, R) == pytest.approx(9.0, abs=1e-9)


def test_rejects_bad_heading_count() -> None:
    with pytest.raises(ValueError):
        optimise_headings(np.zeros(3), np.ones((2, 2)), R, n_headings=0)
