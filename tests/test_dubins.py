"""Dubins solver checked against OMPL's DubinsStateSpace and against its own sampled geometry."""

from __future__ import annotations

import numpy as np
import pytest
from ompl import base as ob

from planner import dubins
from planner.dubins import WORDS

PI = np.pi


def ompl_distances(q0: np.ndarray, q1: np.ndarray, radius: float) -> np.ndarray:
    space = ob.DubinsStateSpace(radius, False)
    a, b = space.allocState(), space.allocState()
    out = np.empty(len(q0))
    for i, (p, q) in enumerate(zip(q0, q1, strict=True)):
        a.setX(float(p[0]))
        a.setY(float(p[1]))
        a.setYaw(float(p[2]))
        b.setX(float(q[0]))
        b.setY(float(q[1]))
        b.setYaw(float(q[2]))
        out[i] = space.distance(a, b)
    return out


def random_pairs(rng: np.random.Generator, n: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Half the pairs within a few R (where CCC words and infeasible CSC words live), half far."""
    dist = rng.uniform(0.0, 25.0, n) * radius
    dist[: n // 2] /= 8.0
    q0 = np.column_stack([rng.uniform(-5.0, 5.0, (n, 2)), rng.uniform(-PI, PI, n)])
    ang = rng.uniform(-PI, PI, n)
    q1 = np.column_stack(
        [
            q0[:, 0] + dist * np.cos(ang),
            q0[:, 1] + dist * np.sin(ang),
            rng.uniform(-3 * PI, 3 * PI, n),
        ]
    )
    return q0, q1


@pytest.mark.parametrize("radius", [1.0, 2.0, 0.37, 13.0])
def test_matches_ompl_on_random_pairs(radius: float) -> None:
    rng = np.random.default_rng(1234 + int(radius * 100))
    q0, q1 = random_pairs(rng, 10_000, radius)
    ref = ompl_distances(q0, q1, radius)
    sol = dubins.shortest(q0, q1, radius)
    np.testing.assert_allclose(sol.length, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(sol.segments.sum(axis=1), sol.length, rtol=1e-12)
    assert np.all(sol.segments >= 0.0)
    # Arc segments are shorter than a full turn: a shortest path never loops.
    arcs = np.array([[c != "S" for c in w] for w in WORDS])[sol.word]
    assert np.all(sol.segments[arcs] < 2 * PI * radius)
    # Every word is exercised, so every branch of the solver is compared with OMPL.
    assert set(np.unique(sol.word)) == set(range(len(WORDS)))
    # Every solution, driven out (one sample per segment), ends on q1.
    ends = np.array(
        [
            dubins.sample(p, int(w), g, radius, 1e9)[0][-1]
            for p, w, g in zip(q0, sol.word, sol.segments, strict=True)
        ]
    )
    assert np.max(np.hypot(*(ends[:, :2] - q1[:, :2]).T)) < 1e-6 * max(1.0, radius)
    assert np.max(np.abs(dubins.wrap_angle(ends[:, 2] - q1[:, 2]))) < 1e-6


R = 2.0
DEGENERATE = [
    pytest.param((0, 0, 0), (0, 0, 0), id="coincident-same"),
    pytest.param((1, 2, 0.3), (1, 2, 0.3 + 2 * PI), id="coincident-same-mod-2pi"),
    pytest.param((3, -1, 1), (3, -1, 1 - 4 * PI), id="coincident-same-mod-4pi"),
    pytest.param((0, 0, 0), (0, 0, PI), id="coincident-opposite"),
    pytest.param((0, 0, 0), (0, 0, -PI), id="coincident-opposite-neg"),
    pytest.param((3, -1, 1), (3, -1, 1 + PI), id="coincident-opposite-rotated"),
    pytest.param((0, 0, 0), (5, 0, 0), id="straight-ahead"),
    pytest.param((0, 0, 0), (5, 0, PI), id="ahead-heading-pi"),
    pytest.param((0, 0, PI), (5, 0, 0), id="start-heading-pi"),
    pytest.param((0, 0, 0), (-1, 0, 0), id="just-behind"),
    pytest.param((0, 0, 0), (1, 0, 0), id="closer-than-2R-ahead"),
    pytest.param((0, 0, 0), (0, 1, PI), id="closer-than-2R-beside-opposite"),
    pytest.param((0, 0, 0), (0.5, 0.5, 0.7), id="closer-than-2R-oblique"),
    pytest.param((0, 0, 0), (0, 2 * R, PI), id="half-turn-left"),
    pytest.param((0, 0, 0), (0, -2 * R, PI), id="half-turn-right"),
    pytest.param((0, 0, 0), (R, R, PI / 2), id="quarter-turn-left"),
    pytest.param((0, 0, 0), (-R, R, -PI / 2), id="three-quarter-turn-left"),
    pytest.param((0, 0, 0), (R * np.sin(2), -R * (1 - np.cos(2)), -2), id="arc-right-2rad"),
    pytest.param((0, 0, 0), (0, 4 * R, 0), id="tangent-circles-4R"),
    pytest.param((0, 0, 0), (1e-12, 0, 0), id="tiny-ahead"),
    pytest.param((0, 0, 0), (0, 0, 1e-13), id="tiny-heading"),
    pytest.param((0, 0, 0), (1e4, 3, 1), id="far"),
]


@pytest.mark.parametrize(("p", "q"), DEGENERATE)
def test_degenerate_pairs_match_ompl_and_sample_to_the_goal(p: tuple, q: tuple) -> None:
    q0, q1 = np.array(p, dtype=float), np.array(q, dtype=float)
    sol = dubins.shortest(q0, q1, R)
    assert sol.length.shape == ()
    assert float(sol.length) == pytest.approx(ompl_distances(q0[None], q1[None], R)[0], rel=1e-9)
    poses, _ = dubins.sample(q0, int(sol.word), sol.segments, R, 0.1)
    assert np.hypot(*(poses[-1, :2] - q1[:2])) < 1e-6
    assert abs(dubins.wrap_angle(poses[-1, 2] - q1[2])) < 1e-6


def test_coincident_same_heading_is_zero_and_opposite_is_finite() -> None:
    assert float(dubins.distance(np.array([1.0, 2.0, 0.3]), np.array([1.0, 2.0, 0.3]), R)) == 0.0
    opposite = float(dubins.distance(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, PI]), R))
    # Reversing in place needs a three-arc manoeuvre: longer than a half circle, shorter than
    # the RLR bound of three full arcs; exact value is 7 pi R / 3 (arcs pi/3, 5pi/3, pi/3).
    assert opposite == pytest.approx(7 * PI * R / 3, rel=1e-12)


def test_half_turn_is_a_single_arc() -> None:
    sol = dubins.shortest(np.array([0.0, 0.0, 0.0]), np.array([0.0, 2 * R, PI]), R)
    assert float(sol.length) == pytest.approx(PI * R, rel=1e-12)
    assert np.count_nonzero(sol.segments > 1e-9) == 1


def test_far_points_approach_euclidean() -> None:
    rng = np.random.default_rng(7)
    n = 500
    q0 = np.column_stack([rng.uniform(-1, 1, (n, 2)), rng.uniform(-PI, PI, n)])
    ang = rng.uniform(-PI, PI, n)
    dist = 1e5 * R
    q1 = np.column_stack(
        [q0[:, 0] + dist * np.cos(ang), q0[:, 1] + dist * np.sin(ang), rng.uniform(-PI, PI, n)]
    )
    length = dubins.distance(q0, q1, R)
    euclid = np.hypot(*(q1[:, :2] - q0[:, :2]).T)
    assert np.all(length >= euclid - 1e-9 * euclid)
    # Two arcs of at most a full turn each, and the straight no longer than euclid + 2R.
    assert np.all(length <= euclid + 4 * PI * R + 2 * R)
    np.testing.assert_allclose(length, ompl_distances(q0, q1, R), rtol=1e-9)


def test_scale_invariance() -> None:
    rng = np.random.default_rng(3)
    q0, q1 = random_pairs(rng, 2000, 1.0)
    base = dubins.distance(q0, q1, 1.0)
    k = 3.7
    s0, s1 = q0.copy(), q1.copy()
    s0[:, :2] *= k
    s1[:, :2] *= k
    np.testing.assert_allclose(dubins.distance(s0, s1, k), k * base, rtol=1e-9, atol=1e-12)


def test_broadcasting_and_distance_matrix(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    a, b = random_pairs(rng, 37, R)
    b = b[:23]
    full = dubins.distance(a[:, None, :], b[None, :, :], R)
    assert full.shape == (37, 23)
    assert dubins.shortest(a[:, None, :], b[None, :, :], R).segments.shape == (37, 23, 3)
    np.testing.assert_array_equal(dubins.distance(a[0], b, R), full[0])
    np.testing.assert_array_equal(dubins.distance_matrix(a, b, R), full)
    monkeypatch.setattr(dubins, "_DM_CHUNK", 50)  # force several row chunks, incl. a ragged one
    np.testing.assert_array_equal(dubins.distance_matrix(a, b, R), full)
    assert dubins.distance_matrix(a[:0], b, R).shape == (0, 23)
    assert dubins.shortest(a[:0], b[:0], R).segments.shape == (0, 3)


def test_rejects_bad_radius_and_shapes() -> None:
    z = np.zeros(3)
    for bad in (0.0, -1.0, np.nan, np.inf):
        with pytest.raises(ValueError):
            dubins.shortest(z, z, bad)
    with pytest.raises(ValueError):
        dubins.shortest(np.zeros(2), z, 1.0)
    with pytest.raises(ValueError):
        dubins.sample(z, 0, np.array([1.0, 1.0, 1.0]), 1.0, 0.0)


def piece_arc_lengths(poses: np.ndarray, curvature: np.ndarray, radius: float) -> np.ndarray:
    """Arc length of each sampled piece: chord on straights, |heading change| * R on arcs."""
    chord = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    turn = np.abs(dubins.wrap_angle(np.diff(poses[:, 2])))
    return np.where(curvature[:-1] == 0.0, chord, turn * radius)


@pytest.mark.parametrize("radius", [1.0, 2.0, 0.5])
def test_sample_geometry(radius: float) -> None:
    rng = np.random.default_rng(11)
    q0, q1 = random_pairs(rng, 300, radius)
    sol = dubins.shortest(q0, q1, radius)
    step = 0.13 * radius
    for i in range(len(q0)):
        poses, curv = dubins.sample(q0[i], int(sol.word[i]), sol.segments[i], radius, step)
        assert poses.shape == (len(curv), 3)
        # Starts at q0, ends at q1.
        np.testing.assert_allclose(poses[0, :2], q0[i, :2], atol=1e-12)
        assert np.hypot(*(poses[-1, :2] - q1[i, :2])) < 1e-6
        assert abs(dubins.wrap_angle(poses[-1, 2] - q1[i, 2])) < 1e-6
        assert np.all((poses[:, 2] >= -PI) & (poses[:, 2] < PI))
        # Spacing and total arc length.
        arcs = piece_arc_lengths(poses, curv, radius)
        assert np.all(arcs <= step * (1 + 1e-9))
        assert arcs.sum() == pytest.approx(float(sol.length[i]), rel=1e-9, abs=1e-9)
        # Arc pieces are consistent with their curvature: chord = 2 R sin(arc / 2R).
        chord = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        on_arc = curv[:-1] != 0
        np.testing.assert_allclose(
            chord[on_arc], 2 * radius * np.sin(arcs[on_arc] / (2 * radius)), atol=1e-9
        )
        # Curvature sequence spells the word (zero-length segments drop out).
        assert set(np.unique(curv)) <= {1 / radius, 0.0, -1 / radius}
        letters = {1 / radius: "L", 0.0: "S", -1 / radius: "R"}
        runs = [letters[c] for j, c in enumerate(curv[:-1]) if j == 0 or c != curv[j - 1]]
        expected = [c for c, s in zip(WORDS[sol.word[i]], sol.segments[i], strict=True) if s > 1e-9]
        assert runs == expected
        assert curv[-1] == curv[-2]
        # Segment joints are samples: cumulative arc length hits each joint.
        cum = np.concatenate([[0.0], np.cumsum(arcs)])
        for joint in np.cumsum(sol.segments[i])[:2]:
            assert np.min(np.abs(cum - joint)) < 1e-9


def test_sample_zero_length_path_is_one_sample() -> None:
    q = np.array([1.0, 2.0, 3.0])
    poses, curv = dubins.sample(q, 0, np.zeros(3), R, 0.1)
    assert poses.shape == (1, 3) and curv.shape == (1,)
    np.testing.assert_allclose(poses[0], q)


def test_sample_many_matches_sample_and_skips_joint_duplicates() -> None:
    rng = np.random.default_rng(2)
    q0, q1 = random_pairs(rng, 20, R)
    sol = dubins.shortest(q0, q1, R)
    poses, curv, start = dubins.sample_many(q0, sol.word, sol.segments, R, 0.2)
    assert start[0] == 0 and start[-1] == len(poses)
    for i in range(20):
        one, c1 = dubins.sample(q0[i], int(sol.word[i]), sol.segments[i], R, 0.2)
        # Only the last path keeps its end sample; the others end where the next one starts.
        keep = len(one) if i == 19 else len(one) - 1
        np.testing.assert_allclose(poses[start[i] : start[i + 1]], one[:keep], atol=1e-12)
        np.testing.assert_array_equal(curv[start[i] : start[i + 1]], c1[:keep])


@pytest.mark.parametrize("stride", [2, 8])
def test_sample_many_stride_is_an_exact_subset_of_each_segment(stride: int) -> None:
    """The screening subset (planner.behavioral.boundary) must be bit-identical to samples of
    the full sampling, so a sample found outside there is outside in the full test too."""
    rng = np.random.default_rng(5)
    q0, q1 = random_pairs(rng, 30, R)
    sol = dubins.shortest(q0, q1, R)
    full, _, fs = dubins.sample_many(q0, sol.word, sol.segments, R, 0.05, include_end=False)
    sub, _, ss = dubins.sample_many(
        q0, sol.word, sol.segments, R, 0.05, include_end=False, stride=stride
    )
    for i in range(30):
        counts = np.where(sol.segments[i] > 1e-12 * R, np.ceil(sol.segments[i] / 0.05), 0)
        firsts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
        want = np.concatenate(
            [np.arange(f, f + int(c), stride) for f, c in zip(firsts, counts, strict=True)]
        )
        np.testing.assert_array_equal(sub[ss[i] : ss[i + 1]], full[fs[i] : fs[i + 1]][want])
