"""planner.metrics on hand-built paths with closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest
from _paths import build_path
from shapely.geometry import box

from mission.reference import behavioral_table
from planner.metrics import compute_metrics, curved_runs, run_turns
from planner.params import RobotParams
from planner.problem import make_problem
from planner.types import Path, Pose

ROBOT = RobotParams(area_confidence=0.0)  # point weeds only (area targets: test_areas)
STEP = 0.05


def _problem(xy=(), sigma=None):
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    ids = [f"w{i}" for i in range(len(xy))]
    return make_problem(ids, xy, sigma, box(-100, -100, 100, 100), Pose(0, 0, 0), ROBOT)


def _metrics(path, problem=None, robot=ROBOT):
    return compute_metrics(
        path, problem or _problem(), robot, n_targets=3, n_unreachable=1, compute_time_s=0.25
    )


def test_straight_then_quarter_circle():
    R = ROBOT.turning_radius_m
    m = _metrics(build_path([("S", 10.0), ("L", np.pi * R / 2)], radius=R))
    arc = np.pi * R / 2
    # Chords fall short of the arc by (h/R)^2/24 relative: 8e-5 m here.
    assert m.route_length_m == pytest.approx(10.0 + arc, abs=2e-4)
    assert m.straight_length_m == pytest.approx(10.0, abs=1e-9)
    assert m.curved_length_m == pytest.approx(arc, abs=2e-4)
    assert m.turns == 1
    assert m.turns_thesis == 0  # 90 deg: a turn, but not one of the thesis's (>= 120 deg)
    assert m.field_time_s == pytest.approx(10.0 / 0.8 + arc / 0.4, abs=1e-3)
    assert m.energy == pytest.approx(10.0 + 4.0 * arc, abs=1e-3)
    assert m.energy_thesis == pytest.approx(m.route_length_m)
    assert m.field_time_thesis_s == pytest.approx(m.route_length_m / 0.8)


def test_a_u_turn_is_a_thesis_turn():
    R = ROBOT.turning_radius_m
    m = _metrics(build_path([("S", 5.0), ("L", np.pi * R), ("S", 5.0)], radius=R))
    assert (m.turns, m.turns_thesis) == (1, 1)
    assert m.energy_thesis == pytest.approx(m.route_length_m + 3 * 7.85 * 1)
    assert m.field_time_thesis_s == pytest.approx(m.route_length_m / 0.8 + 1.25 * 7.85)
    assert (m.targets, m.unreachable, m.compute_time_s, m.weeds) == (3, 1, 0.25, 0)
    assert m.coverage == 1.0  # no weeds at all
    assert set(m.as_dict()) >= {"route_length_m", "turns", "coverage", "energy_thesis"}


def test_ignores_the_planners_curvature_claim():
    p = build_path([("S", 5.0), ("R", 3.0), ("S", 5.0)])
    lying = Path(poses=p.poses, curvature=np.full(len(p.poses), 10.0))
    assert _metrics(lying) == _metrics(p)
    assert _metrics(p).curved_length_m == pytest.approx(3.0, abs=STEP)


def test_arc_misaligned_with_samples_is_within_one_piece():
    m = _metrics(build_path([("S", 10.013), ("L", 4.0), ("S", 6.0)]))
    assert m.curved_length_m == pytest.approx(4.0, abs=STEP)
    assert m.straight_length_m == pytest.approx(16.013, abs=STEP)
    assert m.turns == 1


@pytest.mark.parametrize(
    ("segments", "turns", "thesis_turns"),
    [
        ([("S", 5.0)], 0, 0),
        ([("S", 3), ("L", np.pi / 2), ("R", np.pi / 2), ("S", 3)], 2, 0),  # S-curve: 45 deg each
        ([("S", 3), ("L", 2.0), ("L", 2.0), ("S", 3)], 1, 0),  # two arcs one way: 115 deg
        ([("S", 3), ("L", 2.2), ("L", 2.2), ("S", 3)], 1, 1),  # ... 126 deg
        ([("S", 3), ("L", 0.4), ("S", 3)], 0, 0),  # 11.5 deg: a wiggle, not a turn
        ([("S", 3), ("L", 0.6), ("S", 3)], 1, 0),  # 17.2 deg
        ([("S", 3), ("L", 0.6), ("R", 0.4), ("S", 3)], 1, 0),  # 17 deg then 11 deg
        ([("S", 1), ("L", 4 * np.pi), ("S", 1)], 1, 1),  # a full loop is one turn
        ([("S", 2), ("L", np.pi), ("S", 2), ("R", np.pi), ("S", 2)], 2, 0),
        ([("S", 2), ("L", 2 * np.pi), ("S", 2), ("R", 2 * np.pi), ("S", 2)], 2, 2),  # U-turns
        ([("S", 2), ("L", np.pi), ("R", np.pi), ("L", np.pi), ("S", 2)], 3, 0),  # no 120 in one run
    ],
)
def test_turn_count(segments, turns, thesis_turns):
    path = build_path(segments)
    m = _metrics(path)
    assert (m.turns, m.turns_thesis) == (turns, thesis_turns)
    turned = np.degrees(run_turns(path, ROBOT.turning_radius_m))  # what the counts are made of
    assert int(np.sum(turned >= 15 - 1e-9)) == turns
    assert int(np.sum(turned >= 120 - 1e-9)) == thesis_turns


def test_run_heading_change_is_the_change_between_straights():
    runs, dtheta = curved_runs(build_path([("S", 4), ("L", 1.3), ("S", 4)]).xy, 2.0)
    assert len(runs) == 1
    assert dtheta[0] == pytest.approx(1.3 / 2.0, abs=1e-9)
    runs, dtheta = curved_runs(build_path([("S", 3), ("R", 3.0), ("L", 1.0), ("S", 3)]).xy, 2.0)
    np.testing.assert_allclose(dtheta, [-1.5, 0.5], atol=0.05 / 2.0)


def test_zero_and_single_sample_paths():
    for poses in (np.zeros((0, 3)), np.zeros((1, 3))):
        m = _metrics(Path(poses=poses, curvature=np.zeros(len(poses))))
        assert (m.route_length_m, m.curved_length_m, m.turns) == (0.0, 0.0, 0)


def test_coverage_counts_reachable_weeds_within_their_radius():
    p = build_path([("S", 10.0)])  # along y = 0
    # r_i = 0.3 - 0.05 - 2 sigma: 0.25 (sigma 0), 0.05 (sigma 0.1), <= 0 (sigma 0.2)
    weeds = [(2.0, 0.2), (4.0, 0.249), (6.0, 0.06), (8.0, 0.0), (-1.0, 0.0)]
    sigma = [0.0, 0.0, 0.1, 0.2, 0.0]
    prob = _problem(weeds, sigma)
    assert prob.reachable_mask.tolist() == [True, True, True, False, True]
    m = _metrics(p, prob)
    # covered: w0, w1; not: w2 (0.06 > 0.05), w4 (1 m behind the start); w3 is not counted.
    assert m.coverage == pytest.approx(2 / 4)
    assert m.weeds == 5


def test_speeds_and_energy_factor_come_from_the_robot():
    robot = RobotParams(
        v_straight_mps=1.0, v_curved_mps=0.5, curved_energy_factor=2.0, thesis_turn_curve_m=5.0
    )
    m = _metrics(build_path([("S", 6.0), ("L", 2 * np.pi), ("S", 6.0)]), robot=robot)
    assert m.turns_thesis == 1
    assert m.field_time_s == pytest.approx(m.straight_length_m / 1.0 + m.curved_length_m / 0.5)
    assert m.energy == pytest.approx(m.straight_length_m + 2.0 * m.curved_length_m)
    assert m.energy_thesis == pytest.approx(m.route_length_m + 1.0 * 5.0 * 1)
    assert m.field_time_thesis_s == pytest.approx(m.route_length_m + (2.0 - 1.0) * 5.0 * 1)


# Chapter 6 Table 2 of the thesis, every row (points, case, field time s, route m, turns, energy).
THESIS_ROWS = [
    (r.points, r.case, r.field_time_s, r.route_m, r.turns, r.energy)
    for r in behavioral_table().values()
]


@pytest.mark.parametrize(("points", "case", "field_time", "route", "turns", "energy"), THESIS_ROWS)
def test_thesis_model_reproduces_the_published_table(
    points, case, field_time, route, turns, energy
):
    """The thesis cost model, fed by a real path's turn count, reproduces the table."""
    # A zig-zag with exactly `turns` U-turns (length 2 pi at R = 2) between straights.
    n = turns
    straight = 1.0
    segs = []
    for i in range(n):
        segs += [("S", straight), ("L" if i % 2 == 0 else "R", 2 * np.pi)]
    segs.append(("S", straight))
    m = _metrics(build_path(segs))
    assert m.turns == m.turns_thesis == n
    # Same model, scaled to the table's route: the energy fits every row to 1e-3 ...
    e = m.energy_thesis - m.route_length_m + route
    assert e == pytest.approx(energy, abs=1e-3)
    # ... the field time only to 0.25 % (an unexplained thesis residual; see docs/metrics.md).
    t = m.field_time_thesis_s - m.route_length_m / 0.8 + route / 0.8
    assert t == pytest.approx(field_time, rel=2.5e-3)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_thesis_turns_reproduce_the_thesis_counts_on_our_behavioral_paths(case):
    """THESIS_TURN_MIN_DEG is calibrated on the thesis's own table (benchmarks/turn_calibration.py):
    our behavioral planner follows its algorithm, so counted at that threshold its turns land
    near the published ones, where every >= 15 deg bend counts about twice as many."""
    from planner.datasets import thesis_problem
    from planner.params import PlanParams
    from planner.pipeline import run_planner

    params = PlanParams()
    published = behavioral_table()[(250, case)].turns
    m = run_planner(thesis_problem(250, case, params), params, "behavioral").metrics
    assert abs(np.log(m.turns_thesis / published)) < 0.3, (m.turns_thesis, published)
    assert m.turns > 1.8 * published
