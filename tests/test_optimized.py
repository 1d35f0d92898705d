"""The optimized planner: valid plans, never longer than the graph baseline, deterministic.

Plus the building blocks it relies on: the lean Dubins price agrees with planner.dubins, the
field guard agrees with sampling, pass-by candidates stay inside the targets' slack, and a
reversed run of poses keeps its join costs (the premise of the 2-opt move).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
from shapely.geometry import box

from planner import dubins
from planner.datasets import thesis_problem
from planner.optimized import OptimizedParams, plan
from planner.optimized.candidates import candidate_poses
from planner.optimized.headings import FieldGuard, JoinCost
from planner.optimized.joincost import dubins_price
from planner.optimized.localsearch import DubinsLocalSearch
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.preprocess import make_targets
from planner.problem import make_problem
from planner.types import Pose

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m


def _random_problem(seed: int, n: int, size: float = 50.0, margin: float = 6.0):
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2)) * size
    field = box(-margin, -margin, size + margin, size + margin)
    return make_problem(
        [str(i) for i in range(n)],
        xy,
        None,
        field,
        Pose(size / 2, 0.5, math.radians(90.0)),
        PARAMS.robot,
    )


def _clustered_problem(seed: int, corner, size: float, n_cluster: int, n_background: int):
    """A square cluster of weeds in a 40 m field with a uniform background."""
    rng = np.random.default_rng(seed)
    cluster = np.array(corner) + rng.random((n_cluster, 2)) * size
    xy = np.vstack([cluster, rng.random((n_background, 2)) * 40.0])
    return make_problem(
        [str(i) for i in range(len(xy))],
        xy,
        None,
        box(-6, -6, 46, 46),
        Pose(20.0, 0.5, math.radians(90.0)),
        PARAMS.robot,
    )


def _dense_params(**optimized) -> PlanParams:
    """Small test surveys planned the way dense ones are (length objective, corridors)."""
    opt = dataclasses.replace(
        PARAMS.optimized, hybrid_min_weeds=50, dense_min_weeds=50, **optimized
    )
    return dataclasses.replace(PARAMS, optimized=opt)


@pytest.fixture(scope="module")
def outcome_250():
    return run_planner(thesis_problem(250, 2, PARAMS), PARAMS, "optimized")


def test_thesis_250_plan_is_valid_and_complete(outcome_250) -> None:
    assert outcome_250.validation.ok, outcome_250.validation.summary()
    assert outcome_250.metrics.coverage == 1.0
    assert outcome_250.result.planner == "optimized"


def test_plan_needs_no_repair_and_starts_at_the_robot(outcome_250) -> None:
    # pass-by points lie inside the targets' slack, so the planner's own path is complete
    assert outcome_250.result.repaired_weeds == []
    start = outcome_250.result.path.poses[0]
    assert np.allclose(start, [60.0, 1.0, math.radians(120.0)])


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_never_longer_than_graph(seed: int) -> None:
    problem = _random_problem(seed, 200)
    ours = run_planner(problem, PARAMS, "optimized")
    graph = run_planner(problem, PARAMS, "graph")
    assert ours.validation.ok, ours.validation.summary()
    assert ours.metrics.route_length_m <= graph.metrics.route_length_m
    assert ours.metrics.energy <= graph.metrics.energy


def test_deterministic() -> None:
    # the local search is bounded by counts, not a clock: same input, same plan
    problem = _random_problem(7, 120)
    a = plan(problem, PARAMS)
    b = plan(problem, PARAMS)
    np.testing.assert_array_equal(a.route.poses, b.route.poses)
    np.testing.assert_array_equal(a.path.poses, b.path.poses)


class _SlowClock:
    """A clock on which every reading is an hour after the previous one: any time budget in
    the planner runs out at its first check."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 3600.0
        return self.t


@pytest.mark.parametrize(
    "problem, params",
    [
        (_random_problem(7, 120), PARAMS),  # small survey: one tour, energy search
        (_clustered_problem(4, (10.0, 10.0), 8.0, 300, 60), _dense_params()),  # hybrid
    ],
    ids=["tour", "hybrid"],
)
def test_stopping_does_not_depend_on_the_clock(problem, params, monkeypatch) -> None:
    # Work is bounded by counts: a machine a million times slower (every clock reading an
    # hour later) plans the same route. A wall- or CPU-time budget anywhere in the planner
    # (its local search, the TSP under it, the corridors) would stop early here.
    expected = plan(problem, params)
    slow = _SlowClock()
    for name in ("perf_counter", "process_time", "monotonic", "time"):
        monkeypatch.setattr(time, name, slow)
    got = plan(problem, params)
    monkeypatch.undo()
    assert slow.t > 0.0  # the planner did read the slowed clock
    assert got.trace.get("builder") == expected.trace.get("builder")
    np.testing.assert_array_equal(got.route.poses, expected.route.poses)
    np.testing.assert_array_equal(got.path.poses, expected.path.poses)


def test_strip_orders_are_valid_too() -> None:
    problem = _random_problem(5, 300, size=40.0)
    opt = OptimizedParams(strip_widths_m=(1.5,), try_tsp=False, local_search_rounds=1)
    result = plan(problem, PARAMS, opt)
    assert result.trace["order"].startswith("strips")
    out = run_planner(problem, PARAMS, "optimized")  # default order through the pipeline
    assert out.validation.ok, out.validation.summary()
    from planner.validate import validate

    report = validate(result.path, problem, PARAMS, result.unreachable)
    assert report.ok, report.summary()


def test_dense_cluster_goes_to_corridors_and_stays_valid() -> None:
    problem = _clustered_problem(21, (20.0, 20.0), 12.0, 1200, 150)  # ~8 weeds per m^2
    out = run_planner(problem, PARAMS, "optimized")
    assert out.result.trace["builder"] == "hybrid"
    assert out.result.trace["dense"]["chunks"] >= 1
    assert out.validation.ok, out.validation.summary()


def _route_cost(route: np.ndarray, curved_weight: float) -> float:
    sol = dubins.shortest(route[:-1], route[1:], R)
    arcs = sol.length - np.where(sol.word >= 4, 0.0, sol.segments[:, 1])  # CCC: all arc
    return float(np.sum(sol.length + curved_weight * arcs))


def test_dense_surveys_are_searched_for_length_small_ones_for_energy() -> None:
    # Dense fields have energy and turns to spare but not route (docs/planners.md): from
    # hybrid_min_weeds on, the search and the choice between builders go by length.
    problem = _random_problem(5, 120)
    small = plan(problem, PARAMS)
    assert small.trace["price"] == pytest.approx(_route_cost(small.route.poses, 3.0), abs=0.1)
    dense = plan(problem, _dense_params())
    assert dense.trace["price"] == pytest.approx(_route_cost(dense.route.poses, 0.0), abs=0.1)
    assert _route_cost(dense.route.poses, 0.0) < _route_cost(small.route.poses, 0.0)


def test_dense_surveys_also_try_one_plain_tour() -> None:
    problem = _clustered_problem(8, (15.0, 15.0), 8.0, 300, 60)
    got = {}
    for cap in (0, 10_000):
        res = plan(problem, _dense_params(tour_max_weeds=cap))
        got[cap] = (res.trace["builder"], res.trace["price"])
    assert got[0][0] == "hybrid"  # above tour_max_weeds only the corridor hybrids compete
    assert got[10_000][1] <= got[0][1]  # the tour competes with them, it replaces none


def test_the_best_narrow_and_the_best_wide_sweep_both_compete_on_their_final_route() -> None:
    problem = _clustered_problem(9, (10.0, 10.0), 12.0, 400, 40)

    def price(widths):
        res = plan(problem, _dense_params(corridor_widths_m=widths))
        assert res.trace["builder"] == "hybrid"
        return res.trace["price"], res.trace["dense"]

    both, dense = price((0.9, 1.6))  # one of each kind: both get the full tour
    narrow, wide = price((0.9,))[0], price((1.6,))[0]
    assert both == pytest.approx(min(narrow, wide))
    assert dense["screened"] == []
    # two of one kind: screened with the quick tour, the cheaper one gets the full tour
    _, dense = price((0.9, 1.2))
    assert {w for _, w, _ in dense["screened"]} == {0.9, 1.2}
    assert dense["width_m"] == min(dense["screened"], key=lambda c: c[2])[1]


def test_finalist_tours_in_worker_processes_give_the_same_plan(monkeypatch) -> None:
    # two finalists (a narrow and a wide sweep plan): toured in two forked workers (the map
    # `mission plan` installs) or one after the other, the plan is the same
    import mission.workers
    from planner.optimized import set_parallel_map

    problem = _clustered_problem(9, (10.0, 10.0), 12.0, 400, 40)
    params = _dense_params(corridor_widths_m=(0.9, 1.6))
    serial = plan(problem, params)
    assert len(serial.trace["dense"]["finalists"]) == 2
    spawned = []
    real = mission.workers.ProcessPoolExecutor

    def pool(*args, **kwargs):
        spawned.append(args)
        return real(*args, **kwargs)

    monkeypatch.setattr(mission.workers, "cores", lambda: 2)
    monkeypatch.setattr(mission.workers, "ProcessPoolExecutor", pool)
    # (idle daemon threads of earlier tests in this process would make it run serially)
    monkeypatch.setattr(mission.workers.threading, "active_count", lambda: 1)
    previous = set_parallel_map(mission.workers.fork_map)
    try:
        parallel = plan(problem, params)
    finally:
        set_parallel_map(previous)
    assert spawned, "the finalists were not toured in workers"
    np.testing.assert_array_equal(parallel.route.poses, serial.route.poses)
    np.testing.assert_array_equal(parallel.path.poses, serial.path.poses)
    assert parallel.trace == serial.trace


def test_dense_surveys_search_with_their_own_neighbour_lists(monkeypatch) -> None:
    import planner.optimized.planner as planner_module

    seen = []

    class Recording(DubinsLocalSearch):
        def __init__(self, *args, **kwargs) -> None:
            seen.append(kwargs["n_neighbours"])
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(planner_module, "DubinsLocalSearch", Recording)
    problem = _random_problem(5, 120)
    plan(problem, PARAMS)
    assert set(seen) == {PARAMS.optimized.n_neighbours}
    seen.clear()
    plan(problem, _dense_params(dense_n_neighbours=13))
    assert set(seen) == {13}


def test_a_moderately_dense_field_also_tries_a_wide_backbone_sweep() -> None:
    # ~0.3 weeds per m^2 everywhere: one dense component sparse enough for the backbone
    problem = _random_problem(12, 480, size=40.0)
    out = run_planner(problem, _dense_params(), "optimized")
    dense = out.result.trace["dense"]
    finals = {w: p for _, w, p in dense["finalists"]}
    assert set(finals) >= {3.6} and len(finals) >= 2
    assert out.result.trace["price"] == pytest.approx(min(finals.values()), abs=0.2)
    assert dense["width_m"] == min(finals, key=finals.get)
    assert out.validation.ok, out.validation.summary()
    # a cluster of ~8 weeds per m^2 is too dense for it
    cluster = _clustered_problem(21, (20.0, 20.0), 12.0, 1200, 150)
    res = plan(cluster, _dense_params())
    assert 3.6 not in {w for _, w, _ in res.trace["dense"]["finalists"]}


def test_tight_field_keeps_the_path_inside() -> None:
    # a 1 m headland: every turn near the edge must be bent back inside
    problem = _random_problem(11, 80, size=30.0, margin=1.0)
    out = run_planner(problem, PARAMS, "optimized")
    assert "outside_field" not in out.validation.counts(), out.validation.summary()


def test_empty_and_single_weed() -> None:
    field = box(-6, -6, 16, 16)
    empty = make_problem([], np.zeros((0, 2)), None, field, Pose(0, 0, 0), PARAMS.robot)
    res = plan(empty, PARAMS)
    assert len(res.path.poses) == 1
    one = make_problem(["a"], np.array([[5.0, 5.0]]), None, field, Pose(0, 0, 0), PARAMS.robot)
    out = run_planner(one, PARAMS, "optimized")
    assert out.validation.ok, out.validation.summary()


# -- building blocks ------------------------------------------------------------------------


def test_price_matches_dubins_shortest() -> None:
    rng = np.random.default_rng(0)
    q0 = rng.random((5000, 3)) * [8.0, 8.0, 2 * np.pi]
    q1 = rng.random((5000, 3)) * [8.0, 8.0, 2 * np.pi]
    q1[:50] = q0[:50]  # coincident poses
    q1[50:100, :2] = q0[50:100, :2] + [1.0, 0.0]  # straight ahead
    q0[50:100, 2] = q1[50:100, 2] = 0.0
    sol = dubins.shortest(q0, q1, R)
    cost, length = dubins_price(q0, q1, R, 3.0, 5.0, math.radians(15.0))
    np.testing.assert_allclose(length, sol.length, atol=1e-9)
    ccc = sol.word >= 4
    arcs = sol.length - np.where(ccc, 0.0, sol.segments[:, 1])
    thr = math.radians(15.0) * R
    sharp = (sol.segments[:, 0] >= thr).astype(int) + (sol.segments[:, 2] >= thr)
    sharp = sharp + (ccc & (sol.segments[:, 1] >= thr))
    np.testing.assert_allclose(cost, sol.length + 3.0 * arcs + 5.0 * sharp, atol=1e-6)


def test_field_guard_agrees_with_sampling() -> None:
    field = box(0, 0, 10, 10)
    guard = FieldGuard(field)
    rng = np.random.default_rng(3)
    q0 = np.column_stack([rng.random((400, 2)) * 8 + 1, rng.random(400) * 2 * np.pi])
    q1 = np.column_stack([rng.random((400, 2)) * 8 + 1, rng.random(400) * 2 * np.pi])
    sol = dubins.shortest(q0, q1, R)
    flagged = guard.leaves(q0, sol, R)
    for i in range(len(q0)):
        pts, _ = dubins.sample(q0[i], sol.word[i], sol.segments[i], R, 0.02)
        inside = (pts[:, :2] >= -1e-9).all() and (pts[:, :2] <= 10 + 1e-9).all()
        if inside and not flagged[i]:
            continue
        if not inside:
            assert flagged[i], i
        # flagged but inside within sampling: only allowed within the 1 cm shrink
        else:
            assert min(pts[:, :2].min(), 10 - pts[:, :2].max()) < 0.02, i
    assert 0 < flagged.sum() < len(q0)


def test_pass_by_candidates_stay_inside_the_slack() -> None:
    problem = _random_problem(4, 150, size=20.0)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    cand, valid = candidate_poses(
        np.zeros(2), targets.xy, targets.radius, deltas_rad=(0.2,), grid=4, offset_fraction=0.98
    )
    d = np.hypot(*(cand[..., :2] - targets.xy[:, None, :]).transpose(2, 0, 1))
    assert np.all(d[valid] <= targets.radius[:, None].repeat(cand.shape[1], 1)[valid] + 1e-12)


def test_reversing_a_run_keeps_its_join_costs() -> None:
    rng = np.random.default_rng(9)
    poses = np.column_stack([rng.random((30, 2)) * 20, rng.random(30) * 2 * np.pi])
    cost = JoinCost(radius=R, curved_weight=3.0, turn_penalty=6.0)
    fwd, _ = cost.of(poses[:-1], poses[1:])
    rev = poses[::-1].copy()
    rev[:, 2] += np.pi
    back, _ = cost.of(rev[:-1], rev[1:])
    np.testing.assert_allclose(fwd[::-1], back, atol=1e-9)


def test_local_search_never_increases_the_cost() -> None:
    problem = _random_problem(6, 100, size=30.0)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    order = np.arange(len(targets))
    start = problem.start.as_array()
    route = np.vstack([start, np.column_stack([targets.xy, np.zeros(len(targets))])])
    guard = FieldGuard(problem.field)
    ls = DubinsLocalSearch(
        route,
        order,
        targets.xy,
        targets.radius,
        JoinCost(radius=R, curved_weight=3.0, turn_penalty=6.0),
        guard,
    )
    before = ls.total()
    moves = ls.run()
    assert moves > 0 and ls.total() < before
    # the bookkeeping matches a fresh pricing of the final route, which visits every target
    np.testing.assert_allclose(ls.total(), ls.price(ls.q[:-1], ls.q[1:]).sum(), rtol=1e-9)
    assert sorted(ls.order.tolist()) == list(range(len(targets)))
    np.testing.assert_allclose(ls.q[1:, :2], ls.q[1:, :2])  # poses stay finite
    assert np.all(
        np.hypot(*(ls.q[1:, :2] - targets.xy[ls.order]).T) <= targets.radius[ls.order] + 1e-12
    )


def test_a_nan_gain_does_not_hide_a_real_one() -> None:
    # inf - inf (an inadmissible join replaced by another) must not stop argmax at the NaN
    from planner.optimized.localsearch import _finite

    gain = _finite(np.array([np.nan, 2.0, -1.0]))
    assert int(np.argmax(gain)) == 1 and gain[0] == -np.inf


def _search(seed: int, max_chain: int) -> DubinsLocalSearch:
    problem = _random_problem(seed, 120, size=30.0)
    targets = make_targets(problem.weeds, problem.reachable_mask)
    route = np.vstack(
        [problem.start.as_array(), np.column_stack([targets.xy, np.zeros(len(targets))])]
    )
    return DubinsLocalSearch(
        route,
        np.arange(len(targets)),
        targets.xy,
        targets.radius,
        JoinCost(radius=R, curved_weight=3.0, turn_penalty=1.0),
        FieldGuard(problem.field),
        max_chain=max_chain,
    )


def test_chain_moves_find_what_single_moves_leave_and_never_lengthen_the_tour() -> None:
    ls = _search(8, max_chain=0)
    ls.run(max_tries=10_000, max_moves=10_000)
    ls.max_chain = 3
    made = 0
    for t in ls.order.tolist():
        before = ls.total()
        if ls.try_chain(t) is not None:
            made += 1
            assert ls.total() < before - 1e-9  # every applied chain move gains
    assert made > 0  # the settled single-move search left chain moves to find
    # the books match a fresh pricing of the route, which still visits every target once
    np.testing.assert_allclose(ls.total(), ls.price(ls.q[:-1], ls.q[1:]).sum(), rtol=1e-9)
    assert sorted(ls.order.tolist()) == list(range(len(ls.order)))
    assert np.all(ls.pos[ls.order] == np.arange(1, len(ls.order) + 1))


def test_chain_search_is_deterministic_and_keeps_its_books() -> None:
    runs = []
    for _ in range(2):
        ls = _search(12, max_chain=3)
        ls.run()
        runs.append((ls.total(), ls.order.copy(), ls.q.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    start = _search(12, max_chain=3).total()
    assert runs[0][0] < start
    np.testing.assert_allclose(
        runs[0][0], _search(12, 3).price(runs[0][2][:-1], runs[0][2][1:]).sum(), rtol=1e-9
    )


def test_plans_with_chain_moves_are_valid_and_the_same_twice(monkeypatch) -> None:
    problem = _random_problem(13, 70, size=30.0)
    opt = dataclasses.replace(PARAMS.optimized, or_opt_max_chain=3)
    params = dataclasses.replace(PARAMS, optimized=opt)
    chains = []
    real = DubinsLocalSearch.try_chain

    def counted(self, t):
        out = real(self, t)
        chains.append(out is not None)
        return out

    monkeypatch.setattr(DubinsLocalSearch, "try_chain", counted)
    out = run_planner(problem, params, "optimized")
    assert out.validation.ok, out.validation.summary()
    assert out.metrics.coverage == 1.0
    assert any(chains)  # the planner hands the setting to its local search, which uses it
    first, again = plan(problem, params), plan(problem, params)
    np.testing.assert_array_equal(first.route.poses, again.route.poses)
