"""Lawnmower baseline: complete, drivable, rows skipped so no U-turn is tighter than 2R."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from planner.lawnmower import order_rows, plan, plan_rows
from planner.params import PlanParams
from planner.problem import make_problem
from planner.types import Pose
from planner.validate import validate


def problem_with(xy: np.ndarray, sigma=None, field=None):
    params = PlanParams()
    field = field or box(-6, -6, 126, 126)
    return make_problem(
        [str(i) for i in range(len(xy))],
        xy,
        sigma,
        field,
        Pose(60, 1, math.radians(120)),
        params.robot,
    ), params


@pytest.mark.parametrize("seed", [0, 1])
def test_lawnmower_passes_the_validator(seed: int) -> None:
    rng = np.random.default_rng(seed)
    problem, params = problem_with(rng.uniform(0, 120, (300, 2)))
    result = plan(problem, params)
    report = validate(result.path, problem, params, result.unreachable)
    assert report.ok, report.summary()


def test_rows_skip_empty_rows_and_row_ends() -> None:
    xy = np.array([[10.0, 20.0], [30.0, 20.1], [50.0, 80.0], [55.0, 80.0]])
    problem, params = problem_with(xy, field=box(0, 0, 200, 100))  # rows along x (longer side)
    rows = plan_rows(problem, params)
    assert abs(rows.angle) < 1e-9 and rows.pitch == pytest.approx(0.5)
    assert len(rows.segments) == 2  # two occupied rows, nothing in between
    np.testing.assert_allclose(rows.segments[:, 1:], [[10.0, 30.0], [50.0, 55.0]], atol=1e-9)


def test_row_order_keeps_u_turns_at_least_2r_apart_while_it_can() -> None:
    ys = np.arange(0, 10, 0.5)
    segments = np.column_stack([ys, np.zeros_like(ys), np.full_like(ys, 50.0)])
    order = order_rows(segments, start_y=-1.0, min_gap=4.0)
    assert sorted(i for i, _ in order) == list(range(len(ys)))
    gaps = np.abs(np.diff([ys[i] for i, _ in order]))
    # a pitch of 0.5 m with 2R = 4 m: the greedy sweep keeps >= 4 m for most turns
    assert np.mean(gaps >= 4.0 - 1e-9) > 0.6
    assert [ltr for _, ltr in order][:4] == [True, False, True, False]


def test_uncertain_weeds_narrow_the_swath_and_stay_covered() -> None:
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 60, (200, 2))
    sigma = np.full(200, 0.05)
    problem, params = problem_with(xy, sigma=sigma, field=box(-6, -6, 66, 66))
    result = plan(problem, params)
    assert result.trace["row_pitch_m"] == pytest.approx(2 * (0.3 - 0.05 - 0.1))
    assert validate(result.path, problem, params, result.unreachable).ok
