"""Each step of the behavioral planner (thesis §2, Algorithms 2-5) pinned on constructed scenes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.behavioral.autoshift import auto_shift
from planner.behavioral.behaviors import (
    CENTROID_SEEKING,
    CIRCUMFERENTIAL,
    Coverage,
    behavior_step,
)
from planner.behavioral.cone import choose_next, closest_candidates, visible
from planner.behavioral.config import Settings, annulus_outer_radii
from planner.behavioral.intermediate import intermediate_points
from planner.behavioral.rollout import best_rollout, rollout, sample_orientations
from planner.behavioral.turns import (
    CCW,
    CW,
    heading_next_in_sense,
    select_turn_point,
    turn_sense,
)
from planner.params import BehavioralParams, PlanParams

S = Settings.from_params(PlanParams())


def settings(**behavioral) -> Settings:
    return Settings.from_params(PlanParams(behavioral=replace(BehavioralParams(), **behavioral)))


def rel(points, x=0.0, y=0.0):
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    dx, dy = p[:, 0] - x, p[:, 1] - y
    return dx, dy, dx * dx + dy * dy


# --- orientations -------------------------------------------------------------------------


def test_thirteen_orientations_four_degrees_apart_leftmost_first():
    yaw = math.radians(120.0)
    o = sample_orientations(yaw, S)
    assert len(o) == 13
    np.testing.assert_allclose(np.degrees(np.diff(o)), -4.0)
    np.testing.assert_allclose(math.degrees(o[0] - yaw), 24.0)
    np.testing.assert_allclose(math.degrees(o[-1] - yaw), -24.0)
    assert o[6] == pytest.approx(yaw)


# --- vision cone and candidates -------------------------------------------------------------


def test_cone_keeps_only_points_within_angle_and_range():
    pts = [
        [10.0, 0.0],  # dead ahead
        [10.0, 10.0 * math.tan(math.radians(10.9))],  # just inside 11 deg
        [10.0, 10.0 * math.tan(math.radians(11.2))],  # just outside
        [1.0, 0.0],  # closer than cone_min_range 1.25
        [99.0, 0.0],  # inside max range
        [101.0, 0.0],  # beyond cone_max_range 100
        [-10.0, 0.0],  # behind
    ]
    mask = visible(*rel(pts), yaw=0.0, s=S)
    assert mask.tolist() == [True, True, False, False, True, False, False]


def test_five_closest_visible_points_are_the_candidates_nearest_first():
    xs = np.array([9.0, 3.0, 7.0, 2.0, 8.0, 4.0, 6.0, 5.0])
    dx, dy, d2 = rel(np.column_stack([xs, np.zeros_like(xs)]))
    cand = closest_candidates(np.arange(len(xs)), d2, S.n_candidates)
    assert len(cand) == 5
    assert xs[cand].tolist() == [2.0, 3.0, 4.0, 5.0, 6.0]


def test_candidate_that_splits_the_cone_evenly_beats_an_equally_near_one():
    # Two candidates at the same distance; all far points lie around the +y one's ray.
    a = [5.0, 0.5]  # left of the heading
    b = [5.0, -0.5]  # right of the heading
    for side, expect in ((1.0, 0), (-1.0, 1)):
        band = [[40.0, side * (4.0 + 0.1 * k)] for k in range(-5, 6)]  # straddles a's or b's ray
        dx, dy, d2 = rel(np.array([a, b] + band))
        vis = np.flatnonzero(visible(dx, dy, d2, 0.0, S))
        assert len(vis) == 13
        assert choose_next(vis, dx, dy, d2, S) == expect


def test_nearer_candidate_wins_when_the_cone_is_balanced_for_both():
    pts = np.array([[3.0, 0.0], [6.0, 0.0], [50.0, 2.0], [50.0, -2.0]])
    dx, dy, d2 = rel(pts)
    vis = np.flatnonzero(visible(dx, dy, d2, 0.0, S))
    assert choose_next(vis, dx, dy, d2, S) == 0


# --- intermediate points -----------------------------------------------------------------------


def test_intermediate_points_respect_offset_end_distance_and_spacing():
    end = (20.0, 0.0)
    pts = np.array(
        [
            [1.0, 0.1],  # too close to the start (< 2.7 m)
            [4.0, 0.5],  # taken
            [5.0, -0.3],  # within 2 m of the previous one
            [8.0, 0.7],  # too far from the segment (> 0.6 m)
            [9.0, -0.6],  # taken (offset exactly at the threshold)
            [12.0, 0.0],  # taken
            [18.0, 0.0],  # too close to the end (< 2.7 m)
            [25.0, 0.0],  # beyond the end
        ]
    )
    dx, dy, d2 = rel(pts)
    alive = np.ones(len(pts), dtype=bool)
    idx = intermediate_points(dx, dy, d2, alive, *end, S)
    assert idx.tolist() == [1, 4, 5]
    alive[4] = False
    assert intermediate_points(dx, dy, d2, alive, *end, S).tolist() == [1, 5]


def test_short_segment_has_no_intermediate_points():
    dx, dy, d2 = rel([[2.5, 0.0]])
    assert intermediate_points(dx, dy, d2, np.ones(1, bool), 5.0, 0.0, S).size == 0


# --- rollouts ----------------------------------------------------------------------------------


def test_rollout_drives_a_straight_row_in_order_and_stops_when_the_cone_is_empty():
    row = np.column_stack([np.arange(1, 11) * 4.0, np.zeros(10)])
    off = np.array([[20.0, 30.0], [-10.0, 0.0]])  # outside every cone of the row
    pts = np.vstack([row, off])
    line = rollout(pts[:, 0], pts[:, 1], 0.0, 0.0, 0.0, S)
    assert line.indices.tolist() == list(range(10))
    np.testing.assert_allclose(line.yaws, 0.0, atol=1e-12)


def test_best_rollout_picks_the_orientation_covering_most_points():
    # A long row 16 deg to the right of the heading, a short one straight ahead.
    h = math.radians(-16.0)
    long_row = np.column_stack([np.cos(h), np.sin(h)]) * (np.arange(1, 13)[:, None] * 5.0)
    short_row = np.array([[30.0, 20.0], [34.0, 20.0]])  # out of the long row's cones
    pts = np.vstack([long_row, short_row])
    line = best_rollout(pts[:, 0], pts[:, 1], np.array([0.0, 0.0, 0.0]), S)
    assert sorted(line.indices.tolist()) == list(range(12))


# --- turns -------------------------------------------------------------------------------------


def test_annulus_outer_radii_grow_from_3R_by_2m_to_the_largest():
    assert S.turn_inner == pytest.approx(3.0)  # 1.5 R
    assert annulus_outer_radii(6.0, 2.0, 20.0) == (6, 8, 10, 12, 14, 16, 18, 20)
    assert S.turn_outers == (
        6,
        8,
        10,
        12,
        14,
        16,
        18,
        20,
        22,
        24,
        26,
        28,
        30,
    )  # default largest: 30 m
    assert annulus_outer_radii(6.0, 2.0, 11.0) == (6, 8, 10, 11.0)
    assert annulus_outer_radii(6.0, 2.0, 5.0) == (5.0,)


def make_cov(points) -> Coverage:
    return Coverage.of(np.asarray(points, dtype=float))


def test_turn_point_skips_the_inner_disc_and_takes_the_first_non_empty_annulus():
    cov = make_cov([[2.0, 0.0], [9.0, 0.5], [11.5, 0.0], [35.0, 0.0]])
    pose = np.array([0.0, 0.0, 0.0])
    # 2 m is inside 1.5 R; the first annulus holding a point is [3, 10] -> only the 9 m one.
    assert select_turn_point(cov.xy, cov.alive, cov.tree, pose, S) == 1
    cov.alive[1] = False
    assert select_turn_point(cov.xy, cov.alive, cov.tree, pose, S) == 2
    cov.alive[2] = False
    assert select_turn_point(cov.xy, cov.alive, cov.tree, pose, S) is None  # 35 m > 30 m


def test_turn_point_prefers_small_heading_deviation_at_similar_distance():
    cov = make_cov([[0.0, 5.0], [5.0, 0.3]])  # 90 deg off vs nearly ahead
    assert select_turn_point(cov.xy, cov.alive, cov.tree, np.array([0.0, 0.0, 0.0]), S) == 1


def test_behavior1_turn_heads_towards_the_centroid():
    # A row ahead; a turn point beside its end, outside every cone of the row; a far cluster
    # to the upper left that pulls the centroid there.
    row = [[4.0 * k, 0.0] for k in range(1, 6)]
    turn = [[20.0, 12.0]]
    cluster = [[-30.0 + k, 60.0] for k in range(10)]
    pts = np.array(row + turn + cluster)
    cov = make_cov(pts)
    step = behavior_step(cov, np.array([0.0, 0.0, 0.0]), CENTROID_SEEKING, S)
    last = step.poses[-1]
    expect = math.atan2(cov.centroid[1] - last[1], cov.centroid[0] - last[0])
    assert step.indices.tolist() == [0, 1, 2, 3, 4, 5]  # the row, then the turn point
    assert step.line_points == 5
    assert last[2] == pytest.approx(expect)
    assert not cov.alive[step.indices].any()


def test_turn_sense_auto_follows_the_side_of_the_turn_point():
    pose = np.array([0.0, 0.0, 0.0])
    assert turn_sense(pose, np.array([5.0, 2.0]), "auto") == CCW
    assert turn_sense(pose, np.array([5.0, -2.0]), "auto") == CW
    assert turn_sense(pose, np.array([5.0, -2.0]), "ccw") == CCW
    assert turn_sense(pose, np.array([5.0, 2.0]), "cw") == CW


def test_behavior2_heading_goes_to_the_next_point_in_the_turn_sense():
    # From p heading east: one neighbour 30 deg to the left, one 30 deg to the right.
    p = np.array([0.0, 0.0])
    left = [8.0 * math.cos(math.radians(30)), 8.0 * math.sin(math.radians(30))]
    right = [left[0], -left[1]]
    cov = make_cov([left, right])
    ccw = heading_next_in_sense(cov.xy, cov.alive, cov.tree, p, 0.0, CCW, S)
    cw = heading_next_in_sense(cov.xy, cov.alive, cov.tree, p, 0.0, CW, S)
    assert math.degrees(ccw) == pytest.approx(30.0)
    assert math.degrees(cw) == pytest.approx(-30.0)


def test_behavior2_fixed_direction_turns_to_its_side():
    # The end of a row with one candidate turn point on each side, the right one straighter.
    row = [[4.0 * k, 0.0] for k in range(1, 4)]
    left, right = [20.0, 7.0], [20.0, -5.0]
    beyond = [[15.0, 40.0], [15.0, -40.0]]
    pts = np.array(row + [left, right] + beyond)
    for mode, expect in (("ccw", 3), ("cw", 4), ("auto", 4)):
        cov = make_cov(pts)
        step = behavior_step(
            cov, np.array([0.0, 0.0, 0.0]), CIRCUMFERENTIAL, settings(behavior2_direction=mode)
        )
        assert step.indices[:3].tolist() == [0, 1, 2]
        assert step.indices[-1] == expect


# --- Algorithm 5 -------------------------------------------------------------------------------


def ring_points(rng, n, r_lo, r_hi):
    r = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
    t = rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([60 + r * np.cos(t), 60 + r * np.sin(t)])


def test_auto_shift_dense_centre_keeps_behavior1_longer_than_dense_rim():
    rng = np.random.default_rng(1)
    # Symmetric layouts keep the centroid at (60, 60).
    centre = np.vstack([ring_points(rng, 900, 0, 8), ring_points(rng, 100, 50, 60)])
    rim = np.vstack([ring_points(rng, 100, 0, 8), ring_points(rng, 900, 56, 60)])
    b = BehavioralParams()
    args = (b.shift_threshold_pct, b.shift_pct_inner, b.shift_pct_outer, b.shift_rings)
    dense_centre = auto_shift(centre, *args)
    dense_rim = auto_shift(rim, *args)
    assert dense_centre.ring_index == 0
    assert dense_centre.percentage == b.shift_pct_inner
    assert dense_rim.ring_index == b.shift_rings - 1
    assert dense_rim.percentage == b.shift_pct_outer
    assert sum(dense_centre.ring_share_pct) == pytest.approx(100.0)
    assert dense_centre.radii[-1] == pytest.approx(np.hypot(*(centre - centre.mean(0)).T).max())


def test_auto_shift_uses_the_ring_where_the_cumulative_share_passes_the_threshold():
    # Rings of width 10 (N = 6, R_max = 60): 30 % in ring 0, 15 % in ring 1, 55 % in ring 5.
    pts = np.array([[60.0 + r, 60.0] for r in [5.0] * 30 + [15.0] * 15 + [60.0] * 55])
    centre = np.array([60.0, 60.0])
    d = auto_shift(pts, 50.0, 80.0, 30.0, 6, centroid=centre)
    assert d.ring_share_pct[:2] == pytest.approx((30.0, 15.0))
    assert d.ring_index == 5
    d = auto_shift(pts, 40.0, 80.0, 30.0, 6, centroid=centre)
    assert d.ring_index == 1
    assert d.percentage == pytest.approx(70.0)  # linspace(80, 30, 6)[1]


def reference_rollout(px, py, x, y, yaw, s):
    """The rollout without the wedge restriction: every cone query over all points."""
    alive = np.ones(len(px), dtype=bool)
    taken = []
    while True:
        dx, dy = px - x, py - y
        d2 = dx * dx + dy * dy
        vis = np.flatnonzero(visible(dx, dy, d2, yaw, s) & alive)
        if vis.size == 0:
            return taken
        j = choose_next(vis, dx, dy, d2, s)
        inter = intermediate_points(dx, dy, d2, alive, float(dx[j]), float(dy[j]), s)
        taken += inter.tolist() + [j]
        alive[inter] = False
        alive[j] = False
        x, y, yaw = float(px[j]), float(py[j]), math.atan2(dy[j], dx[j])


@pytest.mark.parametrize("seed", range(6))
def test_wedge_restricted_rollout_equals_the_unrestricted_one(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(50, 400))
    pts = rng.uniform(0.0, 80.0, (n, 2))
    x, y = rng.uniform(0.0, 80.0, 2)
    yaw = float(rng.uniform(-math.pi, math.pi))
    line = rollout(pts[:, 0], pts[:, 1], float(x), float(y), yaw, S)
    assert line.indices.tolist() == reference_rollout(pts[:, 0], pts[:, 1], x, y, yaw, S)
