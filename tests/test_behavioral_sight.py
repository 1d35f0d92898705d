"""Line of sight in the rollouts: memoised answers and shared rollouts change nothing."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from planner.behavioral.config import Settings
from planner.behavioral.rollout import best_rollout, rollout, sample_orientations
from planner.behavioral.sight import SightMemo
from planner.obstacles.sight import SightLines
from planner.params import PlanParams

S = Settings.from_params(PlanParams())


class CountingHook:
    """A line-of-sight hook that records every (apex, point) pair it is asked about."""

    def __init__(self, hook):
        self.hook = hook
        self.asked: list[tuple[float, float, float, float]] = []

    def __call__(self, x, y, px, py):
        self.asked += [(x, y, a, b) for a, b in zip(px.tolist(), py.tolist(), strict=True)]
        return self.hook(x, y, px, py)


BOX = box(30.0, 30.0, 45.0, 40.0)


def _blocker():
    return SightLines.of(BOX).clear


def test_memo_returns_the_hooks_answers_and_asks_each_pair_once():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0.0, 80.0, (300, 2))
    hook = CountingHook(_blocker())
    memo = SightMemo(hook, xy)
    truth = _blocker()
    for _ in range(40):
        x, y = (float(v) for v in xy[rng.integers(0, 5)])  # a few apexes, asked repeatedly
        ids = np.sort(rng.choice(len(xy), size=int(rng.integers(1, 60)), replace=False))
        got = memo.clear(x, y, ids)
        np.testing.assert_array_equal(got, truth(x, y, xy[ids, 0], xy[ids, 1]))
    assert len(hook.asked) == len(set(hook.asked))
    assert not memo.clear(0.0, 0.0, np.zeros(0, dtype=np.intp)).size


@pytest.mark.parametrize("seed", range(4))
def test_shared_rollouts_equal_independent_ones(seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 80.0, (int(rng.integers(100, 400)), 2))
    x, y = (float(v) for v in rng.uniform(0.0, 80.0, 2))
    shared: dict = {}
    for o in sample_orientations(float(rng.uniform(-math.pi, math.pi)), S):
        alone = rollout(pts[:, 0], pts[:, 1], x, y, o, S)
        together = rollout(pts[:, 0], pts[:, 1], x, y, o, S, lines_from=shared)
        np.testing.assert_array_equal(together.indices, alone.indices)
        np.testing.assert_array_equal(together.yaws, alone.yaws)
    assert shared  # some first steps were recorded


@pytest.mark.parametrize("seed", range(4))
def test_memoised_sight_gives_the_same_line_as_the_plain_hook(seed):
    rng = np.random.default_rng(10 + seed)
    pts = rng.uniform(0.0, 80.0, (300, 2))
    pool = np.sort(rng.choice(len(pts), size=200, replace=False))
    s = replace(S, line_of_sight=_blocker())
    pose = np.array([5.0, 5.0, math.radians(45.0)])
    plain = best_rollout(pts[pool, 0], pts[pool, 1], pose, s)
    memo = SightMemo(s.line_of_sight, pts)
    cached = best_rollout(pts[pool, 0], pts[pool, 1], pose, s, (memo, pool))
    np.testing.assert_array_equal(cached.indices, plain.indices)
    np.testing.assert_array_equal(cached.yaws, plain.yaws)
    # and the line goes round the box: no cone move (start -> point) crosses it
    xy = np.vstack([pose[:2], pts[pool][cached.indices]])
    moves = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))
    assert len(cached) > 0 and not shapely.intersects(BOX, moves).any()


def test_memo_keeps_only_the_most_recent_apexes():
    xy = np.array([[10.0, 35.0], [60.0, 35.0], [37.0, 10.0]])
    hook = CountingHook(_blocker())
    memo = SightMemo(hook, xy, max_rows=2)
    ids = np.arange(3)
    first = memo.clear(0.0, 35.0, ids)
    memo.clear(37.0, 60.0, ids)
    memo.clear(0.0, 35.0, ids)  # still kept: nothing asked
    assert len(hook.asked) == 6
    memo.clear(80.0, 35.0, ids)  # evicts (37, 60), the least recently used
    memo.clear(37.0, 60.0, ids)
    assert len(hook.asked) == 12
    np.testing.assert_array_equal(memo.clear(0.0, 35.0, ids), first)
    assert first.tolist() == [True, False, True]  # (60, 35) is behind the box
