"""planner.geometry: lengths, discrete curvature and exact point-to-polyline distance."""

from __future__ import annotations

import numpy as np
import pytest
from _paths import build_path

from planner.geometry import (
    discrete_curvature,
    distance_to_polyline,
    distance_to_segments,
    segment_lengths,
    turning_angles,
    vertex_curvature,
    wrap_angle,
)


def _brute_distance(points: np.ndarray, xy: np.ndarray) -> np.ndarray:
    a, b = xy[:-1], xy[1:]
    out = []
    for p in points:
        ab = b - a
        t = np.clip(
            np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300),
            0,
            1,
        )
        out.append(np.hypot(*(p - (a + t[:, None] * ab)).T).min())
    return np.array(out)


def test_segment_lengths_and_wrap():
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 5.0]])
    np.testing.assert_allclose(segment_lengths(xy), [5.0, 0.0, 1.0])
    assert segment_lengths(xy[:1]).shape == (0,)
    np.testing.assert_allclose(
        wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi / 2])), [-np.pi, -np.pi, -np.pi / 2]
    )


@pytest.mark.parametrize("radius", [0.5, 2.0, 7.0])
def test_curvature_of_circle_is_one_over_r_even_with_uneven_spacing(radius):
    rng = np.random.default_rng(1)
    s = np.sort(rng.uniform(0.0, 3.0 * radius, 400))
    s = np.concatenate(([0.0], s))
    xy = np.c_[radius * np.sin(s / radius), radius * (1 - np.cos(s / radius))]  # left turn
    k = vertex_curvature(xy)[1:-1]
    # Conservative: never below 1/R; above it by at most (h/R)^2/24 relative.
    assert np.all(k >= 1 / radius * (1 - 1e-12))
    h = np.diff(s).max()
    assert np.all(k <= 1 / radius * (1 + (h / radius) ** 2 / 24 + 1e-9))
    kp = discrete_curvature(xy)
    assert kp.shape == (len(xy) - 1,)
    np.testing.assert_allclose(kp, 1 / radius, rtol=1e-3)


def test_right_turn_is_negative_and_straight_is_zero():
    right = build_path([("R", 3.0)])
    assert np.all(discrete_curvature(right.poses) < 0)
    line = build_path([("S", 3.0)], start=(1.0, 2.0, 0.7))
    np.testing.assert_allclose(discrete_curvature(line.poses), 0.0, atol=1e-9)


def test_line_arc_transition_classifies_each_piece_correctly():
    p = build_path([("S", 2.0), ("L", 2.0), ("S", 2.0)], radius=2.0)
    k = discrete_curvature(p.poses)
    # Pieces 0..39 are the first straight, 40..79 the arc (sampling hits the joins exactly).
    np.testing.assert_allclose(k[:40], 0.0, atol=1e-9)
    assert np.all(k[40:80] > 0.4 * 0.5)  # arc pieces read at least half of 1/R ...
    np.testing.assert_allclose(k[41:79], 0.5, rtol=1e-3)  # ... and 1/R inside
    np.testing.assert_allclose(k[80:], 0.0, atol=1e-9)


def test_duplicated_samples_do_not_invent_or_hide_bends():
    p = build_path([("L", 3.0)])
    dup = np.insert(p.poses, [10, 10, 30], p.poses[[10, 10, 30]], axis=0)
    k = vertex_curvature(dup)
    assert np.all(np.abs(k[1:-1]) <= 0.5 * (1 + 1e-4))
    assert np.all(k[2:-2] > 0.49)
    kp = discrete_curvature(dup)
    h = segment_lengths(dup)
    assert np.all(kp[h > 0][1:-1] > 0.49)
    # Total turning is unaffected by duplicates.
    ta = turning_angles(p.poses).sum()
    assert ta == pytest.approx(3.0 / 2.0 - 0.05 / 2.0, abs=1e-3)


def test_kink_reads_as_large_vertex_curvature():
    xy = np.array(
        [[x, 0.0] for x in np.arange(0, 1.0, 0.05)] + [[0.95, y] for y in np.arange(0.05, 1, 0.05)]
    )
    k = vertex_curvature(xy)
    j = int(np.argmax(np.abs(k)))
    assert j == 19
    assert k[j] == pytest.approx((np.pi / 2) / 0.05)


def test_distance_matches_brute_force_including_long_segments_and_far_points():
    rng = np.random.default_rng(7)
    # Dense part, then one 80 m jump, then a sparse zig-zag.
    dense = np.cumsum(rng.normal(0, 0.05, (500, 2)), axis=0)
    sparse = dense[-1] + np.array([80.0, 0.0]) + np.cumsum(rng.normal(0, 5.0, (20, 2)), axis=0)
    xy = np.vstack([dense, sparse])
    pts = rng.uniform(xy.min(0) - 30, xy.max(0) + 30, (300, 2))
    np.testing.assert_allclose(distance_to_polyline(pts, xy), _brute_distance(pts, xy), atol=1e-12)


def test_distance_when_nearest_sample_is_far_from_nearest_point():
    xy = np.array([[-100.0, 0.0], [100.0, 0.0], [100.0, 0.05]])
    d = distance_to_polyline(np.array([[0.0, 1.0], [0.0, -2.5], [200.0, 0.0]]), xy)
    np.testing.assert_allclose(d, [1.0, 2.5, np.hypot(100.0, 0.0)])


def test_distance_with_many_equidistant_samples():
    a = np.linspace(0, 2 * np.pi * 20, 20 * 250)  # 20 loops round the same circle
    xy = np.c_[2 * np.cos(a), 2 * np.sin(a)]
    pts = np.array([[0.0, 0.0], [0.5, 0.0]])
    np.testing.assert_allclose(distance_to_polyline(pts, xy), _brute_distance(pts, xy), atol=1e-12)


def test_distance_degenerate_inputs():
    assert distance_to_polyline(np.zeros((0, 2)), np.zeros((5, 2))).shape == (0,)
    assert np.isinf(distance_to_polyline(np.array([[1.0, 1.0]]), np.zeros((0, 2)))).all()
    np.testing.assert_allclose(
        distance_to_polyline(np.array([[3.0, 4.0]]), np.zeros((1, 2))), [5.0]
    )
    # Zero-length segments are points.
    a = np.array([[0.0, 0.0], [5.0, 5.0]])
    np.testing.assert_allclose(distance_to_segments(np.array([[0.0, 1.0]]), a, a), [1.0])


def test_distance_on_a_path_with_nearly_even_spacing():
    # Sampled like a planner's path: steps a little under and over the median, so the index
    # keeps one sub-piece per step; distances must stay exact.
    rng = np.random.default_rng(11)
    step = rng.uniform(0.045, 0.05, 4000)
    heading = np.cumsum(rng.normal(0.0, 0.05, 4000))
    xy = np.vstack(
        [[0.0, 0.0], np.cumsum(np.c_[step * np.cos(heading), step * np.sin(heading)], 0)]
    )
    pts = rng.uniform(xy.min(0) - 3, xy.max(0) + 3, (400, 2))
    np.testing.assert_allclose(distance_to_polyline(pts, xy), _brute_distance(pts, xy), atol=1e-12)


def test_a_long_polylines_index_is_kept_and_answers_as_a_fresh_one():
    """distance_to_polyline keeps the index of the last path of >= 1e6 samples (issue 18):
    the same answers as a new index, and a changed polyline is indexed anew."""
    import numpy as np

    from planner import geometry as g

    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.random((g._CACHE_MIN_VERTICES + 10, 2)) * 0.03, axis=0)
    pts = xy[::5000] + rng.normal(size=(len(xy[::5000]), 2)) * 0.3
    g.clear_polyline_cache()
    fresh = g.SegmentIndex(xy[:-1], xy[1:]).distance(pts)
    assert np.array_equal(g.distance_to_polyline(pts, xy), fresh)
    assert np.array_equal(g.distance_to_polyline(pts, xy.copy()), fresh)  # found again
    xy[: len(xy) // 2] += 5.0  # the caller edits its array: not the kept index's coordinates
    moved = g.SegmentIndex(xy[:-1], xy[1:]).distance(pts)
    assert np.array_equal(g.distance_to_polyline(pts, xy), moved)
    assert not np.array_equal(moved, fresh)
    g.clear_polyline_cache()
