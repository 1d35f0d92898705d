"""planner.validate: every violation kind can fail and can pass, on hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest
from _paths import build_path
from shapely.geometry import Point, Polygon, box

from planner.geometry import vertex_curvature
from planner.params import ObstacleParams, PlanParams, RobotParams
from planner.pathcodec import decode
from planner.problem import make_problem
from planner.types import Path, Pose, Unreachable
from planner.validate import validate

PARAMS = PlanParams()
FIELD = box(-10, -10, 40, 30)


def _problem(xy=(), sigma=None, obstacles=None, field=FIELD, start=None):
    start = Pose(0.0, 0.0, 0.0) if start is None else start
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    ids = [f"w{i}" for i in range(len(xy))]
    # point weeds only (r_i <= 0 is "uncertainty"); area targets: tests/test_areas.py
    return make_problem(ids, xy, sigma, field, start, RobotParams(area_confidence=0.0), obstacles)


def _kinds(report):
    return {v.kind for v in report.violations}


def _check(path, problem, unreachable=(), params=PARAMS):
    return validate(path, problem, params, list(unreachable))


def test_good_path_is_valid():
    p = build_path([("S", 10.0), ("L", np.pi), ("S", 5.0), ("R", 2.0)])
    weeds = [p.poses[100, :2] + [0.0, 0.2], p.poses[180, :2], p.poses[-1, :2]]
    r = _check(p, _problem(weeds))
    assert r.ok, r.summary()
    assert r.uncovered == []
    assert r.min_clearance_m is None
    assert r.max_curvature == pytest.approx(0.5, rel=1e-3)
    assert r.max_spacing_m == pytest.approx(0.05, abs=1e-9)
    assert r.summary().startswith("valid")


def test_gap_and_spacing():
    p = build_path([("S", 10.0)])
    jump = Path(np.delete(p.poses, np.s_[50:80], axis=0), np.zeros(len(p.poses) - 30))
    r = _check(jump, _problem())
    assert _kinds(r) == {"gap"} and r.violations[0].index == 49
    sparse = build_path([("S", 10.0)], step=0.2)
    r = _check(sparse, _problem())
    assert _kinds(r) == {"spacing"}
    assert len(r.violations) == 1  # one run of consecutive pieces, not 50 violations
    assert validate(sparse, _problem(), PARAMS, [], max_spacing_m=0.25).ok


def test_path_must_start_at_the_start_pose():
    p = build_path([("S", 10.0)], start=(1.0, 0.0, 0.0))
    assert _kinds(_check(p, _problem())) == {"gap"}
    p = build_path([("S", 10.0)], start=(0.0, 0.0, 0.3))
    assert _kinds(_check(p, _problem())) == {"heading"}
    assert _check(p, _problem(start=Pose(0.0, 0.0, 0.3))).ok


@pytest.mark.parametrize(("radius", "ok"), [(2.0, True), (1.99, True), (1.96, False), (1.5, False)])
def test_curvature_limit_with_one_percent_tolerance(radius, ok):
    p = build_path([("S", 3.0), ("L", 3.0), ("S", 3.0)], radius=radius)
    r = _check(p, _problem())
    assert r.ok is ok, r.summary()
    assert r.max_curvature == pytest.approx(1 / radius, rel=1e-3)
    if not ok:
        assert _kinds(r) == {"curvature"}


def test_kink_is_a_curvature_and_heading_violation():
    a = build_path([("S", 5.0)])
    b = build_path([("S", 5.0)], start=(5.0, 0.0, np.pi / 2))
    kink = Path(np.vstack([a.poses, b.poses[1:]]), np.zeros(len(a.poses) + len(b.poses) - 1))
    r = _check(kink, _problem())
    assert _kinds(r) == {"curvature", "heading"}
    assert [v.index for v in r.violations if v.kind == "curvature"] == [100]


def test_heading_must_follow_the_motion_and_wraps_around():
    west = build_path([("S", 10.0)], start=(20.0, 0.0, np.pi))
    poses = west.poses.copy()
    poses[::2, 2] -= 2 * np.pi  # same heading, written as -pi
    assert _check(Path(poses, west.curvature), _problem(start=Pose(20.0, 0.0, np.pi))).ok
    backwards = west.poses.copy()
    backwards[40:60, 2] += np.pi
    r = _check(Path(backwards, west.curvature), _problem(start=Pose(20.0, 0.0, np.pi)))
    assert _kinds(r) == {"heading"} and len(r.violations) == 1
    assert r.violations[0].index == 40 and "samples 40..59" in r.violations[0].detail


def test_uncovered_weeds_and_listed_unreachable():
    p = build_path([("S", 10.0)])
    prob = _problem([(3.0, 0.24), (6.0, 0.3), (8.0, 0.0)], sigma=[0.0, 0.0, 0.5])
    r = _check(p, prob)
    assert _kinds(r) == {"uncovered"} and r.uncovered == [1]  # w2 is r_i <= 0, pre-listed
    # Listing w1 as unreachable without a valid reason moves the fault to bad_unreachable.
    r = _check(p, prob, [Unreachable(1, "w1", "uncertainty")])
    assert _kinds(r) == {"bad_unreachable"} and r.uncovered == []
    # Listing the pre-decided one again is fine.
    assert _kinds(_check(p, prob, [Unreachable(2, "w2", "uncertainty")])) == {"uncovered"}


def test_clearance_against_grown_obstacles_and_min_clearance():
    p = build_path([("S", 20.0)])
    far = box(8.0, 3.0, 12.0, 5.0)  # 3 m from the path, margin 1.4 m
    r = _check(p, _problem(obstacles=far))
    assert r.ok and r.min_clearance_m == pytest.approx(3.0)
    near = box(8.0, 1.0, 12.0, 5.0)  # 1 m: inside the grown obstacle
    r = _check(p, _problem(obstacles=near))
    assert _kinds(r) == {"clearance"} and len(r.violations) == 1
    assert r.min_clearance_m == pytest.approx(1.0)
    through = box(8.0, -1.0, 12.0, 5.0)
    r = _check(p, _problem(obstacles=through))
    assert r.min_clearance_m == 0.0
    # A smaller margin makes the near obstacle legal.
    small = PlanParams(obstacles=ObstacleParams(safe_margin_m=0.9))
    assert _check(p, _problem(obstacles=near), params=small).ok


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_a_path_through_an_obstacle_is_a_clearance_violation_at_any_margin(margin: float):
    """At margin 0 no sample is 'closer than the margin'; a sample inside the wall, or a piece
    across a wall thinner than the sample spacing, must still fail."""
    params = PlanParams(obstacles=ObstacleParams(safe_margin_m=margin))
    p = build_path([("S", 20.0)], step=0.05)  # samples at x = 10.00, 10.05, ...
    wall = box(9.99, -5.0, 10.01, 5.0)  # holds the sample at x = 10
    r = _check(p, _problem(obstacles=wall), params=params)
    assert _kinds(r) == {"clearance"} and r.min_clearance_m == 0.0, r.summary()
    thin = box(10.024, -5.0, 10.026, 5.0)  # between two samples, each 0.024 m from it
    r = _check(p, _problem(obstacles=thin), params=params)
    assert _kinds(r) == {"clearance"} and r.min_clearance_m == 0.0, r.summary()
    assert "crosses" in r.violations[0].detail
    beside = box(9.0, 0.3, 11.0, 5.0)  # 0.3 m off the path: fine at these margins
    assert _check(p, _problem(obstacles=beside), params=params).ok


def test_min_clearance_to_an_obstacle_corner_between_samples():
    p = build_path([("S", 20.0)], step=0.1)  # samples at x = 10.0 and 10.1 ...
    spike = Polygon([(10.05, 0.5), (9.0, 5.0), (11.1, 5.0)])  # ... a corner at x = 10.05
    small = PlanParams(obstacles=ObstacleParams(safe_margin_m=0.2))
    r = _check(p, _problem(obstacles=spike), params=small)
    assert r.ok
    assert r.min_clearance_m == pytest.approx(0.5, abs=1e-12)  # not the 0.5025 of the samples


def test_outside_field():
    p = build_path([("S", 45.0)])  # the field ends at x = 40
    r = _check(p, _problem())
    assert _kinds(r) == {"outside_field"}
    assert r.violations[0].index == 801
    assert _check(p, _problem(field=box(-10, -10, 45.0, 30))).ok  # boundary is inside


def test_unreachable_justifications():
    p = build_path([("S", 10.0)])
    obstacle = box(20.0, 10.0, 30.0, 20.0)  # grown by 1.4 m
    weeds = [
        (25.0, 15.0),  # 0: deep inside the obstacle
        (18.7, 15.0),  # 1: 0.1 m inside the grown obstacle, r_i 0.25 m: its disk reaches out
        (60.0, 0.0),  # 2: far outside the field
        (40.1, 0.0),  # 3: 0.1 m outside the field edge: its disk reaches inside
        (5.0, 0.2),  # 4: on the path
    ]
    prob = _problem(weeds, obstacles=obstacle)

    def bad(u):
        return {v.index for v in _check(p, prob, u).violations if v.kind == "bad_unreachable"}

    good = [
        Unreachable(0, "w0", "inside_obstacle"),
        Unreachable(2, "w2", "outside_field"),
    ]
    assert bad(good) == set()
    assert bad([Unreachable(1, "w1", "inside_obstacle")]) == {1}
    assert bad([Unreachable(3, "w3", "outside_field")]) == {3}
    assert bad([Unreachable(0, "w0", "outside_field")]) == {0}  # wrong reason
    assert bad([Unreachable(2, "w2", "inside_obstacle")]) == {2}  # wrong reason
    assert bad([Unreachable(4, "w4", "uncertainty")]) == {4}  # r_i > 0
    assert bad([Unreachable(4, "w4", "too_far")]) == {4}  # unknown reason
    assert bad([Unreachable(4, "w9", "uncertainty")]) == {4}  # wrong id
    assert bad([Unreachable(99, "w99", "uncertainty")]) == {99}
    # Weeds 1 and 3 can be reached, so without a listing they are uncovered by this path.
    r = _check(p, prob, good)
    assert set(r.uncovered) == {1, 3}


def test_non_finite_and_empty_paths_are_gaps():
    p = build_path([("S", 2.0)])
    poses = p.poses.copy()
    poses[5, 1] = np.nan
    r = _check(Path(poses, p.curvature), _problem())
    assert [(v.kind, v.index) for v in r.violations] == [("gap", 5)]
    assert _kinds(_check(Path(np.zeros((0, 3)), np.zeros(0)), _problem())) == {"gap"}


def test_summary_counts_each_kind():
    p = build_path([("S", 45.0)], step=0.2)
    s = _check(p, _problem([(20.0, 3.0)])).summary()
    assert s.startswith("INVALID")
    for word in ("spacing 1", "uncovered 1", "outside_field 1"):
        assert word in s


@pytest.mark.slow
def test_million_sample_path_validates():
    loops = [("S", 100.0), ("L", 2 * np.pi), ("S", 100.0), ("R", 2 * np.pi)] * 240
    p = build_path(loops, start=(0.0, 0.0, 0.0))
    assert len(p.poses) > 1_000_000
    rng = np.random.default_rng(3)
    weeds = p.poses[rng.integers(0, len(p.poses), 5000), :2]
    field = box(*(p.poses[:, :2].min(0) - 5), *(p.poses[:, :2].max(0) + 5))
    r = _check(p, _problem(weeds, field=field, obstacles=box(50.0, -30.0, 51.0, -20.0)))
    assert r.ok, r.summary()


def test_clearance_is_exact_at_obstacle_corners() -> None:
    """A line passing a box corner 1.399 m away (margin 1.4 m) is too close, although it lies
    outside shapely's buffered polygon (16 segments a quarter circle, inscribed in the true
    offset curve: 1.7 mm inside it half-way between its vertices, where this line passes)."""
    obstacle = box(10.0, 10.0, 12.0, 12.0)
    theta = np.radians(45.0 + 90.0 / 32.0)  # half-way between two buffer vertices

    def passing(gap: float):
        near = np.array([12.0, 12.0]) + gap * np.array([np.cos(theta), np.sin(theta)])
        heading = theta - np.pi / 2  # tangent to the circle round the corner
        start = (*(near - 5.0 * np.array([np.cos(heading), np.sin(heading)])), heading)
        problem = _problem(obstacles=obstacle, start=Pose(*start))
        return validate(build_path([("S", 10.0)], start=start), problem, PARAMS, [])

    close = passing(1.399)
    assert close.min_clearance_m == pytest.approx(1.399, abs=1e-6)
    assert "clearance" in _kinds(close)
    nearest = Point(12 + 1.399 * np.cos(theta), 12 + 1.399 * np.sin(theta))
    assert not obstacle.buffer(1.4).contains(nearest)  # a buffer-based check would pass it
    assert "clearance" not in _kinds(passing(1.4005))


def test_no_turn_room_is_accepted_only_where_no_turning_circle_fits() -> None:
    field = box(0.0, 0.0, 30.0, 30.0)
    corner, open_field = (0.05, 0.05), (15.0, 15.0)  # a corner pocket and the middle
    problem = _problem(xy=[corner, open_field], field=field, start=Pose(15.0, 2.0, 0.0))
    path = build_path([("S", 1.0)], start=(15.0, 2.0, 0.0))
    pocket = Unreachable(0, problem.weeds.ids[0], "no_turn_room")
    middle = Unreachable(1, problem.weeds.ids[1], "no_turn_room")
    report = validate(path, problem, PARAMS, [pocket])
    assert "bad_unreachable" not in _kinds(report)
    report = validate(path, problem, PARAMS, [pocket, middle])
    assert [v.index for v in report.violations if v.kind == "bad_unreachable"] == [1]


# ---------------------------------------------------------------- reverse pieces and cusps


def _line(x0: float, x1: float, step: float = 0.05) -> np.ndarray:
    """Samples along y = 0 from x0 to x1 (either way), yaw 0 (the body faces east)."""
    n = int(round(abs(x1 - x0) / step))
    x = np.linspace(x0, x1, n + 1)
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def _chain(*legs: tuple[np.ndarray, bool]) -> Path:
    """Concatenate legs (samples, reverse), each starting where the previous one ended."""
    poses = [legs[0][0][:1]]
    rev: list[bool] = []
    for samples, backwards in legs:
        poses.append(samples[1:])
        rev += [backwards] * (len(samples) - 1)
    poses = np.vstack(poses)
    flags = np.array([*rev, rev[-1]])
    return Path(poses, np.zeros(len(poses)), reverse=flags)


def _spur() -> Path:
    """Forward 5 m, reverse 2 m (yaw unchanged), forward 3 m: two cusps on a straight."""
    return _chain((_line(0, 5), False), (_line(5, 3), True), (_line(3, 6), False))


def test_reverse_spur_on_a_straight_is_valid_and_covers():
    p = _spur()
    r = _check(p, _problem([(5.2, 0.0)]))
    assert r.ok, r.summary()
    # the same samples read as all forward fold back on themselves: kinks
    kinds = _kinds(_check(Path(p.poses, p.curvature), _problem([(5.2, 0.0)])))
    assert {"curvature", "heading"} <= kinds and "cusp" not in kinds


def test_cusp_with_curvature_is_rejected():
    straight = build_path([("S", 3.0)])
    arc = build_path([("L", 1.0)], start=tuple(straight.poses[-1]))
    back = arc.poses[::-1]  # retrace the arc in reverse, yaw as it was: a curve through the cusp
    p = _chain((straight.poses, False), (arc.poses, False), (back, True))
    r = _check(p, _problem())
    assert _kinds(r) == {"cusp"}, r.summary()
    assert "on a curve" in r.violations[0].detail


def test_reverse_piece_that_cuts_an_obstacle_is_rejected():
    obstacle = box(-6.0, -1.0, -4.0, 1.0)  # grown by 1.4 m it reaches x = -2.6
    p = _chain((_line(0, 5), False), (_line(5, -3), True), (_line(-3, -2), False))
    r = _check(p, _problem(obstacles=obstacle))
    assert _kinds(r) == {"clearance"}, r.summary()
    assert r.min_clearance_m == pytest.approx(1.0)
    ok = _chain((_line(0, 5), False), (_line(5, -2), True), (_line(-2, -1), False))
    assert _check(ok, _problem(obstacles=obstacle)).ok


@pytest.mark.parametrize("flip_yaw", [False, True])
def test_direction_flip_not_at_a_stop_is_rejected(flip_yaw):
    """Flags that say 'reverse' on a path that keeps driving the same way."""
    poses = _line(0, 10)
    rev = np.zeros(len(poses), dtype=bool)
    rev[100:] = True
    if flip_yaw:  # the yaw turned round to match: then it jumps by pi at the flip
        poses[101:, 2] = np.pi
    r = _check(Path(poses, np.zeros(len(poses)), reverse=rev), _problem())
    cusps = [v for v in r.violations if v.kind == "cusp"]
    assert len(cusps) == 1 and cusps[0].index == 100 and "without a stop" in cusps[0].detail
    assert "heading" in _kinds(r)


def test_malformed_reverse_flags_are_reported():
    p = _spur()
    bad = Path(p.poses, p.curvature, reverse=p.reverse[:-5])
    r = _check(bad, _problem())
    assert any(v.kind == "cusp" and "reverse flags" in v.detail for v in r.violations)


@pytest.mark.parametrize("block", [1, 2, 5, 64, 1 << 17])
def test_heading_check_in_blocks_of_pieces_is_the_whole_answer(monkeypatch, block):
    """The heading check runs over blocks of pieces (planner.geometry.BLOCK_POINTS): the same
    runs and the same worst errors as one pass, with block boundaries on and between the
    bad samples, a reverse piece and a duplicated sample."""
    import planner.validate as pv

    p = build_path([("S", 3.0), ("L", 1.0), ("S", 2.0), ("R", 1.5), ("S", 2.0)])
    poses = p.poses.copy()
    poses[[7, 8, 9, 40, 63, 64, 120, len(poses) - 1], 2] += [
        0.3,
        -0.4,
        0.1,
        0.05,
        1.0,
        0.2,
        -3.0,
        0.5,
    ]
    poses = np.insert(poses, 90, poses[90], axis=0)  # a zero-length piece
    curv = np.zeros(len(poses))
    rev = np.zeros(len(poses), dtype=bool)
    rev[30:31] = True  # one piece flagged reverse: its heading is off by pi
    path = Path(poses, curv, rev)
    monkeypatch.setattr(pv, "BLOCK_POINTS", 1 << 30)
    whole = _check(path, _problem())
    assert len([v for v in whole.violations if v.kind == "heading"]) >= 5
    monkeypatch.setattr(pv, "BLOCK_POINTS", block)
    parts = _check(path, _problem())
    assert parts.violations == whole.violations
    assert parts.summary() == whole.summary()


# Issue 18: the 200 000-weed plan's samples 151 481 .. 151 583, as its pieces [x, y, yaw, kappa,
# ds, n] (planner.pathcodec): a straight, the 3e-8 m end of one Dubins join's right arc, the
# 4.8e-4 m start of the next join's right arc (radius 2 m), a straight. The arc is exact; the
# 3e-8 m chord's direction, 300 m from the origin, is rounding noise (1.5e-6 rad), which read
# |kappa| 0.5062 > 0.505 there.
FIELD_SCALE_PIECES = [
    [303.2513505358818, 288.4899044300265, -0.033052549655238295, 0.0, 0.04991370897872011, 40],
    [305.2468084086832, 288.42392543113556, -0.033052549655238295, -0.5, 3.039212968648553e-08, 1],
    [305.2468084390587, 288.42392543013125, -0.033052564851316024, -0.5, 0.00047655300590307675, 1],
    [305.24728472989716, 288.4239096249554, -0.03329084135427074, 0.0, 0.04996014863159696, 60],
    [308.2432327060178, 288.32413513409153, -0.03329084135427074, 0.0, 0.0, 1],
]


def _field_scale_path(pieces=FIELD_SCALE_PIECES):
    poses = decode(np.array(pieces, dtype=float))
    return Path(poses, np.zeros(len(poses))), _problem(
        field=box(300, 280, 320, 300), start=Pose(*poses[0])
    )


def test_nanometre_chord_at_a_join_is_no_curvature_violation():
    path, problem = _field_scale_path()
    h = np.hypot(*np.diff(path.poses[:, :2], axis=0).T)
    assert h.min() < 1e-7  # the construct: a chord of a few nanometres beside a short arc
    assert np.abs(vertex_curvature(path.poses)).max() > 0.505  # the raw estimate's noise
    r = _check(path, problem)
    assert r.ok, r.summary()
    assert r.max_curvature <= 0.5 * (1 + 1e-4)


def test_a_kink_behind_a_near_duplicate_sample_is_still_a_violation():
    a = build_path([("S", 5.0)])
    b = build_path([("S", 5.0)], start=(5.0 + 5e-5, 0.0, np.pi / 2))
    kink = np.vstack([a.poses, b.poses])  # 0.05 mm east, then north: the corner is still there
    r = _check(Path(kink, np.zeros(len(kink))), _problem())
    assert "curvature" in _kinds(r)
    assert r.max_curvature > 10.0


def test_short_chords_on_an_arc_still_read_at_least_one_over_r():
    p = build_path([("S", 1.0), ("L", 1.0), ("S", 1.0)], start=(300.0, 300.0, 0.3))
    # extra samples 1e-8 .. 5e-5 m along the arc after some of its samples
    s = np.array([25, 26, 30, 31, 32])
    extra = np.array([1e-8, 3e-6, 5e-5, 2e-5, 1e-7])
    kappa, yaw = 0.5, p.poses[s, 2]
    chord = 2 * np.sin(kappa * extra / 2) / kappa
    add = np.column_stack(
        [
            p.poses[s, 0] + chord * np.cos(yaw + kappa * extra / 2),
            p.poses[s, 1] + chord * np.sin(yaw + kappa * extra / 2),
            yaw + kappa * extra,
        ]
    )
    poses = np.insert(p.poses, s + 1, add, axis=0)
    prob = _problem(field=box(290, 290, 320, 320), start=Pose(300.0, 300.0, 0.3))
    r = _check(Path(poses, np.zeros(len(poses))), prob)
    assert r.ok, r.summary()
    assert r.max_curvature == pytest.approx(0.5, rel=1e-3)
