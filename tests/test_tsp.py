"""Open TSP: exactness on tiny instances, near-optimality, local optimality, robustness."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from planner.tsp import open_tour, path_length


def _brute_force(points: np.ndarray, start: np.ndarray) -> float:
    perms = np.array(list(itertools.permutations(range(len(points)))))
    seq = np.concatenate([np.broadcast_to(start, (len(perms), 1, 2)), points[perms]], axis=1)
    return float(np.min(np.sum(np.linalg.norm(np.diff(seq, axis=1), axis=2), axis=1)))


def _is_permutation(order: np.ndarray, k: int) -> bool:
    return order.shape == (k,) and np.array_equal(np.sort(order), np.arange(k))


@pytest.mark.parametrize("seed", range(12))
def test_small_instances_are_solved_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 8))
    pts, start = rng.uniform(0, 20, (k, 2)), rng.uniform(0, 20, 2)
    order = open_tour(pts, start)
    assert _is_permutation(order, k)
    assert path_length(pts, start, order) == pytest.approx(_brute_force(pts, start), abs=1e-9)


def test_heuristic_is_near_optimal_on_instances_with_known_optimum() -> None:
    # The exact solver (checked against brute force above) is the reference; the heuristic
    # path (construction + local search) is forced with exact_max=0.
    rng = np.random.default_rng(7)
    ratios = []
    for _ in range(40):
        k = int(rng.integers(8, 12))
        pts, start = rng.uniform(0, 30, (k, 2)), rng.uniform(0, 30, 2)
        heur = path_length(pts, start, open_tour(pts, start, exact_max=0))
        best = path_length(pts, start, open_tour(pts, start, exact_max=12))
        assert heur >= best - 1e-9
        ratios.append(heur / best)
    assert np.mean(ratios) < 1.03
    assert np.max(ratios) < 1.15


def _neighbour_two_opt_gains(pts: np.ndarray, start: np.ndarray, order: np.ndarray, k: int):
    """Best gain of every 2-opt move whose new edge joins a node to one of its k nearest."""
    nodes = np.vstack([start, pts[order]])  # path position -> coordinates
    n = len(nodes)
    _, nb = cKDTree(nodes).query(nodes, k=k + 1)
    i = np.repeat(np.arange(n), k)
    j = nb[:, 1:].ravel()

    def dist(a, b):
        return np.linalg.norm(nodes[a] - nodes[b], axis=1)

    gains = []
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    # drop (lo, lo+1) and (hi, hi+1), add (lo, hi) and (lo+1, hi+1); hi == n-1: free end
    ok = hi > lo + 1
    lo_, hi_ = lo[ok], hi[ok]
    end = hi_ == n - 1
    nxt = np.where(end, hi_, hi_ + 1)
    g = (
        dist(lo_, lo_ + 1)
        - dist(lo_, hi_)
        + np.where(end, 0.0, dist(hi_, nxt) - dist(lo_ + 1, nxt))
    )
    gains.append(g)
    # drop (lo-1, lo) and (hi-1, hi), add (lo, hi) and (lo-1, hi-1); lo >= 1
    ok = (lo >= 1) & (hi > lo + 1)
    lo_, hi_ = lo[ok], hi[ok]
    gains.append(dist(lo_ - 1, lo_) + dist(hi_ - 1, hi_) - dist(lo_, hi_) - dist(lo_ - 1, hi_ - 1))
    return np.concatenate(gains)


@pytest.mark.parametrize("n", [300, 3000])
def test_result_is_two_opt_optimal_over_neighbour_lists(n: int) -> None:
    rng = np.random.default_rng(n)
    pts = rng.uniform(0, 120, (n, 2))
    start = np.array([60.0, 1.0])
    order = open_tour(pts, start)
    assert _is_permutation(order, n)
    assert np.max(_neighbour_two_opt_gains(pts, start, order, k=10)) <= 1e-6


def test_local_search_improves_on_nearest_neighbour_by_a_clear_margin() -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 120, (1500, 2))
    start = np.array([60.0, 1.0])
    remaining = list(range(len(pts)))
    cur = start
    nn = []
    while remaining:
        d = np.linalg.norm(pts[remaining] - cur, axis=1)
        nn.append(remaining.pop(int(np.argmin(d))))
        cur = pts[nn[-1]]
    ours = path_length(pts, start, open_tour(pts, start))
    # nearest neighbour is ~25 % above optimal, 2-opt + Or-opt ~5 %
    assert ours < 0.9 * path_length(pts, start, np.array(nn))


def test_deterministic() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(0, 20, (800, 2))
    a = open_tour(pts, np.zeros(2))
    b = open_tour(pts.copy(), np.zeros(2))
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    "pts",
    [
        np.zeros((0, 2)),
        np.array([[3.0, 4.0]]),
        np.zeros((40, 2)),  # all coincident
        np.column_stack([np.arange(60.0), np.zeros(60)]),  # collinear
        np.repeat(np.random.default_rng(0).uniform(0, 10, (30, 2)), 3, axis=0),  # duplicates
    ],
)
def test_degenerate_inputs_give_valid_orders(pts: np.ndarray) -> None:
    order = open_tour(pts, np.array([1.0, 1.0]))
    assert _is_permutation(order, len(pts))


def test_collinear_points_are_swept_in_one_direction() -> None:
    pts = np.column_stack(
        [np.random.default_rng(2).permutation(50.0 + np.arange(50)), np.zeros(50)]
    )
    order = open_tour(pts, np.array([0.0, 0.0]))
    assert path_length(pts, np.zeros(2), order) == pytest.approx(99.0)


def test_time_budget_still_returns_a_valid_order() -> None:
    pts = np.random.default_rng(3).uniform(0, 100, (2000, 2))
    order = open_tour(pts, np.zeros(2), time_budget_s=0.0)
    assert _is_permutation(order, len(pts))
