"""End to end with obstacles: the five bundled sets and randomised obstacle fields.

Plans go through the pipeline (planner -> coverage repair -> clear_route -> reverse spurs ->
validation); the thesis variant through the same steps by hand.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import box

from planner.behavioral.thesis import plan as thesis_obstacle_plan
from planner.datasets import obstacle_problem
from planner.geometry import distance_to_polyline
from planner.obstacles import clear_route, mark_unreachable
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.repair import repair_coverage
from planner.types import Pose
from planner.validate import validate

PARAMS = PlanParams()
MARGIN = PARAMS.obstacles.safe_margin_m


def _plan(problem, plan_fn):
    raw = plan_fn(problem, PARAMS)
    route, path, _, _ = repair_coverage(raw.route, raw.path, problem, raw.targets, PARAMS)
    route, path, trace = clear_route(route, path, problem, PARAMS)
    return raw, path, trace


def _no_turn_room(outcome) -> set[int]:
    return {u.weed_index for u in outcome.result.unreachable if u.reason == "no_turn_room"}


def test_set_5_pockets_are_covered_by_reverse_spurs():
    """Set 5's L and U have inner corners no forward turn reaches (weeds 962, 984, 1658):
    reverse spurs cover them, and the validator accepts the whole plan."""
    problem = obstacle_problem(5, PARAMS)
    out = run_planner(problem, PARAMS, "behavioral")
    assert out.validation.ok, out.validation.summary()
    assert _no_turn_room(out) == set()
    spurs = out.result.trace["spurs"]
    pockets = {problem.weeds.ids.index(i) for i in ("962", "984", "1658")}
    assert pockets <= set(spurs["weeds"]) and spurs["failed"] == []
    assert out.metrics.cusps == 2 * spurs["spurs"] and out.metrics.coverage == 1.0
    assert out.validation.min_clearance_m >= MARGIN - 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("set_id", [1, 2, 3, 4])
def test_behavioral_on_the_obstacle_sets(set_id):
    problem = obstacle_problem(set_id, PARAMS)
    out = run_planner(problem, PARAMS, "behavioral")
    assert out.validation.ok, out.validation.summary()
    assert _no_turn_room(out) == set()  # sets 1-4 have no concave corners


@pytest.mark.slow
def test_set_5_without_spurs_lists_the_pockets_no_turn_room():
    params = dataclasses.replace(
        PARAMS, obstacles=dataclasses.replace(PARAMS.obstacles, reverse_spurs=False)
    )
    problem = obstacle_problem(5, params)
    out = run_planner(problem, params, "behavioral")
    assert out.validation.ok, out.validation.summary()  # the validator re-checks each reason
    assert {problem.weeds.ids[i] for i in _no_turn_room(out)} == {"962", "984", "1658"}
    assert out.result.path.reverse is None


@pytest.mark.slow
def test_thesis_obstacle_variant_on_set_2():
    problem = obstacle_problem(2, PARAMS)
    raw, path, trace = _plan(problem, thesis_obstacle_plan)
    assert validate(path, problem, PARAMS, raw.unreachable).ok
    assert raw.trace["obstacles"]["collisions"] > 0  # Algorithm 10 did run


@st.composite
def obstacle_fields(draw):
    n_obs = draw(st.integers(1, 3))
    polys = []
    for _ in range(n_obs):
        cx = draw(st.floats(10.0, 50.0))
        cy = draw(st.floats(8.0, 32.0))
        w = draw(st.floats(1.0, 8.0))
        h = draw(st.floats(1.0, 8.0))
        ang = draw(st.floats(0.0, 180.0))
        polys.append(affinity.rotate(box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), ang))
    seed = draw(st.integers(0, 2**31 - 1))
    n_weeds = draw(st.integers(5, 25))
    return shapely.union_all(polys), seed, n_weeds


@settings(
    max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(obstacle_fields())
def test_random_obstacle_fields_keep_clearance_and_cover(case):
    obstacles, seed, n_weeds = case
    field = box(0.0, 0.0, 60.0, 40.0)
    start = Pose(2.5, 2.5, 0.0)
    if obstacles.buffer(MARGIN + PARAMS.robot.turning_radius_m).contains(shapely.Point(2.5, 2.5)):
        return  # the start must be drivable
    rng = np.random.default_rng(seed)
    xy = rng.uniform([1.0, 1.0], [59.0, 39.0], size=(n_weeds, 2))
    problem = make_problem(
        [str(i) for i in range(n_weeds)], xy, None, field, start, PARAMS.robot, obstacles
    )
    problem = mark_unreachable(problem, PARAMS)
    out = run_planner(problem, PARAMS, "behavioral")
    path = out.result.path
    grown = obstacles.buffer(MARGIN)
    where = f"obstacles {obstacles.wkt}, seed {seed}, {n_weeds} weeds, trace {out.result.trace}"
    assert not shapely.contains_xy(grown, path.xy[:, 0], path.xy[:, 1]).any(), where
    assert shapely.intersects_xy(field.buffer(1e-6), path.xy[:, 0], path.xy[:, 1]).all(), where
    reach = np.flatnonzero(problem.reachable_mask)
    d = distance_to_polyline(problem.weeds.xy[reach], path.xy)
    missed = set(reach[d > problem.weeds.radius[reach] + 1e-6].tolist())
    assert missed <= _no_turn_room(out), where
    assert out.validation.ok, f"{out.validation.summary()}\n{where}"
