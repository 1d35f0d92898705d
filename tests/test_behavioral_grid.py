"""The cone grid (planner.behavioral.grid): a superset of what a rollout step looks at, so the
rollouts and the whole behavioral order are the ones the plain scan over the pool gives."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

import planner.behavioral.behaviors as behaviors
from planner.behavioral.algorithm import behavioral_order
from planner.behavioral.config import Settings
from planner.behavioral.grid import ConeGrid
from planner.behavioral.rollout import best_rollout, rollout, sample_orientations
from planner.datasets import generate_scale
from planner.params import BehavioralParams, PlanParams

S = Settings.from_params(PlanParams())


def _in_reach(pts: np.ndarray, x: float, y: float, yaw: float, s: Settings) -> np.ndarray:
    """Points in the vision cone from (x, y, yaw) or within max_offset of a segment from
    (x, y) to a point of it: every point a step can look at."""
    dx, dy = pts[:, 0] - x, pts[:, 1] - y
    c, sn = math.cos(yaw), math.sin(yaw)
    along, lat = dx * c + dy * sn, dy * c - dx * sn
    d = np.hypot(dx, dy)
    in_cone = (np.abs(lat) <= along * s.cone_tan) & (d <= s.cone_max_range)
    # distance to the cone (a convex sector with apex (x, y)): sample its boundary finely
    t = np.linspace(0.0, s.cone_max_range, 2001)
    ang = np.linspace(-s.cone_half_angle, s.cone_half_angle, 401)
    edge = np.concatenate(
        [
            np.column_stack([t * math.cos(a), t * math.sin(a)])
            for a in (-s.cone_half_angle, s.cone_half_angle)
        ]
        + [s.cone_max_range * np.column_stack([np.cos(ang), np.sin(ang)])]
    )
    local = np.column_stack([along, lat])
    dist = np.min(np.hypot(*(local[:, None, :] - edge[None, :, :]).transpose(2, 0, 1)), axis=1)
    return in_cone | (dist <= s.max_offset)


@pytest.mark.parametrize("yaw_deg", [0.0, 17.0, 45.0, 90.0, 133.0, 180.0, -101.0, -45.0])
def test_near_holds_every_point_of_the_cone_and_its_offset_strip(yaw_deg):
    rng = np.random.default_rng(int(yaw_deg) + 500)
    pts = rng.uniform(-60.0, 160.0, size=(6000, 2))
    grid = ConeGrid(pts, S)
    pool = np.flatnonzero(rng.random(len(pts)) < 0.8)
    grid.use_pool(pool)
    x, y, yaw = 50.0, 40.0, math.radians(yaw_deg)
    got = grid.near(x, y, yaw)
    assert np.all(np.diff(got) > 0)  # ascending pool positions, no repeats
    want = np.flatnonzero(_in_reach(pts[pool], x, y, yaw, S))
    assert want.size > 50
    assert set(want.tolist()) <= set(got.tolist())
    assert len(got) < 0.5 * len(pool)  # and far from the whole pool


def test_rollouts_over_the_grid_are_the_rollouts_over_the_whole_pool():
    xy = generate_scale(6000, seed=3, side_m=120.0)
    grid = ConeGrid(xy, S)
    pool = np.flatnonzero(np.random.default_rng(1).random(len(xy)) < 0.9)
    grid.use_pool(pool)
    px, py = xy[pool, 0], xy[pool, 1]
    for k in range(0, len(pool), 397):
        x, y = float(px[k]), float(py[k])
        for o in sample_orientations(k * 0.37, S):
            plain = rollout(px, py, x, y, o, S)
            fast = rollout(px, py, x, y, o, S, near=grid.near)
            assert np.array_equal(plain.indices, fast.indices)
            assert np.array_equal(plain.yaws, fast.yaws)  # bit for bit
        pose = np.array([x, y, k * 0.37])
        a, b = best_rollout(px, py, pose, S), best_rollout(px, py, pose, S, near=grid.near)
        assert np.array_equal(a.indices, b.indices) and np.array_equal(a.yaws, b.yaws)


@pytest.mark.parametrize("behavioral", [{}, {"cone_half_angle_deg": 40.0}])
def test_the_behavioral_order_is_the_same_with_and_without_the_grid(monkeypatch, behavioral):
    s = Settings.from_params(PlanParams(behavioral=replace(BehavioralParams(), **behavioral)))
    xy = generate_scale(5000, seed=18, side_m=100.0)
    start = np.array([50.0, -1.0, math.pi / 2])
    monkeypatch.setattr(behaviors, "MIN_POOL", 10**9)
    plain = behavioral_order(xy, start, s)
    monkeypatch.setattr(behaviors, "MIN_POOL", 1000)
    fast = behavioral_order(xy, start, s)
    for a, b in zip(plain.stages, fast.stages, strict=True):
        assert np.array_equal(a.index_array, b.index_array)
        assert np.array_equal(a.pose_array, b.pose_array)
        assert a.steps == b.steps
    assert np.array_equal(plain.remaining, fast.remaining)
    assert np.array_equal(plain.end_pose, fast.end_pose)
