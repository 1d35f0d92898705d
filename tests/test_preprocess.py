"""planner.preprocess: weeds -> targets with a per-member coverage guarantee."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from planner.preprocess import (
    _weighted_centre_exact,
    _weighted_centre_iterative,
    make_targets,
)
from planner.types import Targets, Weeds


def _weeds(xy, radius) -> Weeds:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (len(xy),)).copy()
    return Weeds(tuple(str(i) for i in range(len(xy))), xy, np.zeros(len(xy)), radius)


def assert_valid(weeds: Weeds, targets: Targets, mask: np.ndarray, min_slack: float = 0.0):
    """The Targets contract: partition of the masked weeds, and |c - w| + slack <= r."""
    assert targets.xy.shape == (len(targets), 2)
    assert targets.radius.shape == (len(targets),)
    seen = np.zeros(len(weeds), dtype=int)
    for k, members in enumerate(targets.members):
        m = np.asarray(members)
        assert len(m) >= 1
        assert list(m) == sorted(m)
        seen[m] += 1
        d = np.linalg.norm(weeds.xy[m] - targets.xy[k], axis=1)
        assert targets.radius[k] >= 0
        assert np.all(d + targets.radius[k] <= weeds.radius[m]), (k, members)
        if len(m) > 1:
            assert targets.radius[k] >= min_slack
    np.testing.assert_array_equal(seen, mask.astype(int))
    firsts = [m[0] for m in targets.members]
    assert firsts == sorted(firsts)


def _layout(kind: str, n: int, rng: np.random.Generator, scale: float) -> np.ndarray:
    if kind == "uniform":
        return rng.uniform(0, scale, (n, 2))
    if kind == "clustered":
        centres = rng.uniform(0, scale, (3, 2))
        return centres[rng.integers(0, 3, n)] + rng.normal(0, scale / 20, (n, 2))
    if kind == "chain":  # a random walk with steps shorter than a disk diameter
        steps = rng.normal(0, 1, (n, 2))
        steps *= (rng.uniform(0.2, 0.45, n) / np.linalg.norm(steps, axis=1))[:, None]
        return np.cumsum(steps, axis=0)
    if kind == "duplicates":
        base = rng.uniform(0, scale, (max(n // 3, 1), 2))
        return base[rng.integers(0, len(base), n)]
    raise AssertionError(kind)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["uniform", "clustered", "chain", "duplicates"]),
    n=st.integers(1, 300),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1.0, 5.0, 30.0]),
    radius_mode=st.sampled_from(["equal", "varying", "with_unreachable"]),
    offset=st.sampled_from([0.0, 5.0e5]),  # UTM-sized coordinates must not break the proof
    min_slack=st.sampled_from([0.0, 0.0, 0.05]),
)
def test_guarantee_and_partition(kind, n, seed, scale, radius_mode, offset, min_slack):
    rng = np.random.default_rng(seed)
    xy = _layout(kind, n, rng, scale) + offset
    if radius_mode == "equal":
        radius = np.full(n, 0.25)
    elif radius_mode == "varying":
        radius = rng.uniform(0.01, 0.6, n)
    else:
        radius = rng.uniform(-0.2, 0.5, n)
    weeds = _weeds(xy, radius)
    targets = make_targets(weeds, min_slack_m=min_slack)
    assert_valid(weeds, targets, weeds.radius > 0, min_slack)


def test_chain_where_the_centroid_fails():
    # Eleven weeds 0.4 m apart: neighbours overlap (r = 0.25), the chain is one overlap
    # component, and its centroid is 2 m from the end weeds.
    xy = np.column_stack([np.arange(11) * 0.4, np.zeros(11)])
    weeds = _weeds(xy, 0.25)
    centroid = xy.mean(axis=0)
    assert np.linalg.norm(xy - centroid, axis=1).max() > 0.25  # the thesis's merge misses
    targets = make_targets(weeds)
    assert_valid(weeds, targets, np.ones(11, bool))
    assert 1 < len(targets) <= 6  # pairs at best: three weeds span 0.8 m > 2 r


def test_isolated_weeds_map_to_themselves():
    xy = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 7.5], [100.0, 100.0]])
    radius = np.array([0.25, 0.1, 0.3, 0.2])
    weeds = _weeds(xy, radius)
    targets = make_targets(weeds)
    assert targets.members == ((0,), (1,), (2,), (3,))
    np.testing.assert_array_equal(targets.xy, xy)
    np.testing.assert_array_equal(targets.radius, radius)


def test_overlapping_pair_meets_at_the_best_point():
    weeds = _weeds([[0.0, 0.0], [0.3, 0.0]], [0.25, 0.15])
    targets = make_targets(weeds)
    assert targets.members == ((0, 1),)
    # Equal slack to both: |c| = 0.25 - s, 0.3 - |c| = 0.15 - s  ->  s = 0.05, c = 0.2.
    np.testing.assert_allclose(targets.xy[0], [0.2, 0.0], atol=1e-9)
    np.testing.assert_allclose(targets.radius[0], 0.05, atol=1e-8)


def test_mask_selects_members():
    rng = np.random.default_rng(3)
    weeds = _weeds(rng.uniform(0, 3, (60, 2)), 0.25)
    mask = rng.random(60) < 0.5
    targets = make_targets(weeds, mask)
    assert_valid(weeds, targets, mask)


def test_default_mask_drops_unreachable_and_rejects_negative_radius():
    weeds = _weeds([[0, 0], [0.1, 0], [3, 3]], [0.25, -0.1, 0.0])
    targets = make_targets(weeds)
    assert targets.members == ((0,),)
    with pytest.raises(ValueError, match="r_j >= 0"):
        make_targets(weeds, np.array([True, True, False]))
    with pytest.raises(ValueError, match="mask"):
        make_targets(weeds, np.array([True, False]))


def test_empty_selection():
    targets = make_targets(_weeds(np.zeros((0, 2)), 0.25))
    assert len(targets) == 0 and targets.xy.shape == (0, 2)


def test_deterministic_and_merges_dense_data():
    from planner.datasets import generate

    xy = generate(10000, 2)
    weeds = _weeds(xy, 0.25)
    a, b = make_targets(weeds), make_targets(weeds)
    assert a.members == b.members
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.radius, b.radius)
    assert_valid(weeds, a, np.ones(len(xy), bool))
    assert len(a) < 0.65 * len(xy)  # dense clusters: far fewer targets than weeds


def _brute_force_slack(w: np.ndarray, r: np.ndarray) -> float:
    """max_c min_j r_j - |c - w_j| by Nelder-Mead from every weed and the centroid."""

    def f(c):
        return np.max(np.linalg.norm(w - c, axis=1) - r)

    starts = np.vstack([w, w.mean(axis=0)])
    best = min(
        minimize(f, s, method="Nelder-Mead", options={"xatol": 1e-10, "fatol": 1e-12}).fun
        for s in starts
    )
    return -best


@settings(max_examples=60, deadline=None)
@given(m=st.integers(2, 9), seed=st.integers(0, 2**32 - 1), equal=st.booleans())
def test_exact_centre_is_optimal(m, seed, equal):
    rng = np.random.default_rng(seed)
    w = rng.normal(0, 0.2, (1, m, 2))
    r = np.full((1, m), 0.3) if equal else rng.uniform(0.05, 0.5, (1, m))
    c = _weighted_centre_exact(w, r)[0]
    got = np.min(r[0] - np.linalg.norm(w[0] - c, axis=1))
    assert got >= _brute_force_slack(w[0], r[0]) - 1e-7


def test_iterative_centre_approaches_the_exact_one():
    rng = np.random.default_rng(11)
    w = rng.normal(0, 0.2, (20, 15, 2))
    r = rng.uniform(0.2, 0.5, (20, 15))
    exact = _weighted_centre_exact(w, r)
    approx = _weighted_centre_iterative(w, r, w.mean(axis=1))

    def slack(c):
        return np.min(r - np.linalg.norm(w - c[:, None, :], axis=2), axis=1)

    assert np.all(slack(approx) >= slack(exact) - 0.01)
    assert np.all(slack(approx) <= slack(exact) + 1e-9)


def test_large_group_uses_the_iterative_centre():
    # 42 weeds in three bunches at the corners of an acute triangle inscribed in a 0.1 m
    # circle: one group, larger than the exact solver takes. The best point is the circle's
    # centre (slack 0.25 - 0.1); centroids and pair midpoints leave less.
    corners = np.radians([90.0, 200.0, 330.0])
    shrink = np.linspace(0.9, 1.0, 14)
    xy = 1.0 + 0.1 * np.concatenate(
        [np.column_stack([s * np.cos(corners), s * np.sin(corners)]) for s in shrink]
    )
    weeds = _weeds(xy, 0.25)
    targets = make_targets(weeds)
    assert len(targets) == 1
    assert_valid(weeds, targets, np.ones(len(xy), bool))
    np.testing.assert_allclose(targets.radius[0], 0.15, atol=5e-4)
