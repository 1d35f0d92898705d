"""planner.legs: every executed-leg check can fail and can pass, on hand-built legs."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from planner.legs import max_corner_rad, round_corners, validate_legs
from planner.params import PlanParams
from planner.problem import make_problem
from planner.types import Pose

PARAMS = PlanParams()  # R = 2 m, safe margin 1.4 m, tracking margin 0.05 m
R = PARAMS.robot.turning_radius_m


START = Pose(0.0, 0.0, 0.0)


def _problem(weeds=(), field=None, obstacles=None, start=START):
    xy = np.asarray(weeds, dtype=float).reshape(-1, 2)
    field = box(-5, -10, 40, 10) if field is None else field
    ids = [f"w{i}" for i in range(len(xy))]
    return make_problem(ids, xy, None, field, start, PARAMS.robot, obstacles)


def _arc_waypoints(n: int = 8, spacing: float = 0.85) -> np.ndarray:
    """A straight to x = 10, then a left arc of radius R sampled like planner.waypoints."""
    pts = [(0.0, 0.0), (10.0, 0.0)]
    step = spacing / R
    for k in range(1, n + 1):
        a = k * step
        pts.append((10.0 + R * np.sin(a), R * (1 - np.cos(a))))
    return np.array(pts)


def _kinds(rep):
    return {v.kind for v in rep.violations}


def test_straight_legs_and_an_arc_sampled_like_the_planner_pass():
    xy = _arc_waypoints()
    weeds = [(5.0, 0.1), xy[4] + [0.0, 0.0]]
    rep = validate_legs(xy, np.zeros(len(xy) - 1, bool), _problem(weeds), PARAMS, [])
    assert rep.ok, rep.violations
    assert rep.max_turn_deg == pytest.approx(np.degrees(0.85 / R), rel=1e-6)
    assert 0 < rep.max_corner_cut_m < PARAMS.robot.tracking_margin_m


def test_a_corner_sharper_than_the_arc_sampling_allows_is_a_turn_violation():
    xy = np.array([(0.0, 0.0), (5.0, 0.0), (5.0 + 0.8, 0.8 * np.tan(np.radians(40)))])
    rep = validate_legs(xy, np.zeros(2, bool), _problem(), PARAMS, [])
    assert _kinds(rep) == {"leg_turn"} and rep.violations[0].index == 1
    # the same corner, a little under the limit, passes
    ok = np.degrees(max_corner_rad(R)) - 1.0
    xy[2] = (5.0 + 0.8, 0.8 * np.tan(np.radians(ok)))
    assert validate_legs(xy, np.zeros(2, bool), _problem(), PARAMS, []).ok


def test_start_must_be_where_the_robot_is_and_along_its_heading():
    xy = np.array([(0.5, 0.0), (10.0, 0.0)])
    assert _kinds(validate_legs(xy, np.zeros(1, bool), _problem(), PARAMS, [])) == {"leg_start"}
    xy = np.array([(0.0, 0.0), (10.0, 10.0)])
    assert _kinds(validate_legs(xy, np.zeros(1, bool), _problem(), PARAMS, [])) == {"leg_start"}
    assert validate_legs(
        xy, np.zeros(1, bool), _problem(start=Pose(0, 0, np.pi / 4)), PARAMS, []
    ).ok


def test_reverse_spur_folds_back_and_a_flip_without_a_fold_is_a_cusp_violation():
    xy = np.array([(0.0, 0.0), (6.0, 0.0), (3.0, 0.0)])
    rev = np.array([False, True])  # in, then straight back out: a cusp on a straight
    assert validate_legs(xy, rev, _problem(), PARAMS, []).ok
    # the same geometry without the flag: a 180 degree corner
    assert "leg_turn" in _kinds(validate_legs(xy, np.zeros(2, bool), _problem(), PARAMS, []))
    # a flag flip where the legs go on straight: no stop, not a cusp
    xy = np.array([(0.0, 0.0), (6.0, 0.0), (9.0, 0.0)])
    assert _kinds(validate_legs(xy, rev, _problem(), PARAMS, [])) >= {"leg_cusp"}


def test_weed_off_the_legs_is_uncovered_within_the_wire_slack_it_is_not():
    xy = np.array([(0.0, 0.0), (10.0, 0.0)])
    prob = _problem([(5.0, 0.25)])  # r_i = 0.3 - 0.05 = 0.25: on the edge
    assert validate_legs(xy, np.zeros(1, bool), prob, PARAMS, []).ok
    prob = _problem([(5.0, 0.255)])
    rep = validate_legs(xy, np.zeros(1, bool), prob, PARAMS, [])
    assert _kinds(rep) == {"leg_uncovered"} and rep.uncovered == [0]
    assert validate_legs(xy, np.zeros(1, bool), prob, PARAMS, [], wire_slack_m=0.006).ok


def test_a_leg_through_an_obstacle_is_caught_between_waypoints_that_are_clear():
    ob = box(4.0, -0.5, 6.0, 0.5)
    xy = np.array([(0.0, 0.0), (10.0, 0.0)])  # both ends 4 m from it, the leg crosses it
    rep = validate_legs(xy, np.zeros(1, bool), _problem(obstacles=ob), PARAMS, [])
    assert "leg_clearance" in _kinds(rep) and rep.min_clearance_m == 0.0
    far = box(4.0, 1.5, 6.0, 3.0)  # 1.5 m off the leg: clear of the 1.4 m margin
    rep = validate_legs(xy, np.zeros(1, bool), _problem(obstacles=far), PARAMS, [])
    assert rep.ok and rep.min_clearance_m == pytest.approx(1.5)


def test_the_turn_at_a_corner_must_keep_the_margin_too():
    """The modelled turn (the arc tangent to both legs from the acceptance circle) is judged,
    not only the legs: an obstacle inside a corner, clear of both legs, can be too close to
    the turn a large acceptance radius makes."""
    turn = 0.4
    w = np.array([10.0, 0.0])
    u_out = np.array([np.cos(turn), np.sin(turn)])
    xy = np.array([(0.0, 0.0), tuple(w), tuple(w + 10.0 * u_out)])
    rev = np.zeros(2, bool)
    p1, leg = round_corners(xy, rev, 5.0)
    np.testing.assert_allclose(p1[1], w - [5.0, 0.0])  # the turn starts 5 m before
    np.testing.assert_allclose(p1[-2], w + 5.0 * u_out, atol=1e-9)  # ... and ends 5 m after
    assert set(leg.tolist()) == {0, 1}
    bis = (u_out - [1.0, 0.0]) / np.linalg.norm(u_out - [1.0, 0.0])  # into the corner
    c = w + 1.8 * bis  # 1.76 m from both legs; the turn from 5 m passes 1.29 m from it
    ob = box(c[0] - 0.01, c[1] - 0.01, c[0] + 0.01, c[1] + 0.01)
    rep = validate_legs(xy, rev, _problem(obstacles=ob), PARAMS, [], acceptance_radius_m=0.0)
    assert rep.ok and rep.min_clearance_m > 1.7
    rep = validate_legs(xy, rev, _problem(obstacles=ob), PARAMS, [], acceptance_radius_m=5.0)
    assert "leg_clearance" in _kinds(rep) and rep.min_clearance_m < 1.35


def test_clearance_allows_the_chord_tolerance_and_no_more():
    """Legs are chords of a path planned at the margin: they may come the chord tolerance
    (0.05 m) plus the wire's rounding inside it."""
    xy = np.array([(0.0, 0.0), (10.0, 0.0)])
    margin = PARAMS.obstacles.safe_margin_m
    for gap, ok in ((margin - 0.049, True), (margin - 0.051, False)):
        ob = box(4.0, gap, 6.0, gap + 1.0)
        rep = validate_legs(xy, np.zeros(1, bool), _problem(obstacles=ob), PARAMS, [])
        assert rep.ok is ok, rep.violations
    ob = box(4.0, margin - 0.055, 6.0, margin + 1.0)
    assert validate_legs(
        xy, np.zeros(1, bool), _problem(obstacles=ob), PARAMS, [], wire_slack_m=0.007
    ).ok


def test_a_leg_leaving_a_concave_field_is_caught():
    field = Polygon([(-5, -5), (20, -5), (20, 5), (12, 5), (12, -1), (8, -1), (8, 5), (-5, 5)])
    xy = np.array([(0.0, 0.0), (18.0, 0.0)])  # both ends inside, the leg crosses the notch
    rep = validate_legs(xy, np.zeros(1, bool), _problem(field=field), PARAMS, [])
    assert _kinds(rep) == {"leg_outside_field"}
    xy = np.array([(0.0, -3.0), (18.0, -3.0)])
    rep = validate_legs(
        xy, np.zeros(1, bool), _problem(field=field, start=Pose(0, -3, 0)), PARAMS, []
    )
    assert rep.ok


def test_corner_cut_from_a_large_acceptance_radius_exceeds_the_tracking_margin():
    xy = _arc_waypoints()
    rev = np.zeros(len(xy) - 1, bool)
    q = 0.007  # the wire's rounding at mid latitudes, as mission.certify passes it
    kw = {"wire_slack_m": q}
    assert validate_legs(xy, rev, _problem(), PARAMS, [], acceptance_radius_m=0.25, **kw).ok
    rep = validate_legs(xy, rev, _problem(), PARAMS, [], acceptance_radius_m=2.0, **kw)
    assert _kinds(rep) == {"leg_corner_cut"}
    # the cut is a_k tan(turn / 4), a_k = half the chord of 0.85 m of arc
    half_chord = R * np.sin(0.85 / (2 * R))
    assert rep.max_corner_cut_m == pytest.approx(half_chord * np.tan(0.85 / R / 4), rel=1e-9)


def test_duplicate_waypoints_are_one_point():
    xy = _arc_waypoints()
    dup = np.insert(xy, 5, xy[4], axis=0)
    rev = np.zeros(len(dup) - 1, bool)
    rep = validate_legs(dup, rev, _problem(), PARAMS, [])
    assert rep.ok and rep.legs == len(xy) - 1


def test_mission_waypoints_put_a_leg_on_the_piece_nearest_a_weed_the_chords_miss():
    """A weed outside an arc, covered by the path at the edge of its radius, lies outside the
    chords between arc waypoints; the pipeline's waypoints then run along that piece."""
    from _paths import build_path

    from planner.geometry import distance_to_polyline
    from planner.pipeline import mission_waypoints
    from planner.types import Route
    from planner.waypoints import waypoints_from_path

    path = build_path([("S", 4.0), ("L", 3.0), ("S", 4.0)])  # 3 m of arc, R = 2 m
    r_i = PARAMS.robot.tool_width_m / 2 - PARAMS.robot.tracking_margin_m
    plain = waypoints_from_path(path, PARAMS.robot)
    wp = np.array([(w.x, w.y) for w in plain])
    # the path sample midway between two arc waypoints, and a weed just inside r_i outside it
    mid = 0.5 * (wp[3] + wp[4])
    j = int(np.argmin(np.hypot(*(path.xy - mid).T)))
    yaw = path.poses[j, 2]
    bulge = path.xy[j] + (r_i - 0.001) * np.array([np.sin(yaw), -np.cos(yaw)])
    prob = _problem([bulge], field=box(-5, -10, 20, 20))
    assert distance_to_polyline(bulge[None], path.xy)[0] <= r_i + 1e-6  # the path covers it
    route = Route(path.poses[[0, -1]])
    assert distance_to_polyline(bulge[None], wp)[0] > r_i + 0.005  # the chords do not
    fixed = mission_waypoints(path, route, prob, PARAMS, [])
    legs = np.array([(w.x, w.y) for w in fixed])
    assert distance_to_polyline(bulge[None], legs)[0] <= r_i + 1e-6
    assert len(plain) < len(fixed) <= len(plain) + 2


def test_turn_segments_are_the_arcs_of_the_modelled_turns_only():
    """The clearance and field checks measure P1 only where it leaves P0: its arcs, whose
    chords lie on P1 and add up to the arc lengths r |turn| (r = a / tan(|turn| / 2))."""
    from planner.legs import corner_cuts, turn_segments

    xy = np.array([(0.0, 0.0), (10.0, 0.0), (15.0, 4.0), (15.0, 12.0), (5.0, 12.0)])
    rev = np.zeros(4, bool)
    segs, leg = turn_segments(xy, rev, 2.0)
    p1, _ = round_corners(xy, rev, 2.0)
    line = shapely.linestrings(p1)
    assert (shapely.distance(shapely.points(segs.reshape(-1, 2)), line) < 1e-9).all()
    turn, a = corner_cuts(xy, rev, 2.0)
    r = a / np.tan(np.abs(turn) / 2)
    length = np.hypot(*(segs[:, 1] - segs[:, 0]).T)
    for k in range(3):
        np.testing.assert_allclose(length[leg == k].sum(), r[k] * abs(turn[k]), rtol=1e-4)
    assert turn_segments(xy, rev, 0.0)[0].shape == (0, 2, 2)


@pytest.mark.parametrize("block", [1, 2, 3, 7, 1 << 16])
def test_clearance_and_field_in_blocks_of_segments_are_the_whole_answer(monkeypatch, block):
    """The legs and turn chords are made into geometries a block at a time
    (planner.legs.SEGMENT_BLOCK); every verdict and distance is the one-pass answer, with a
    block boundary anywhere, also between the violations' runs."""
    import planner.legs as legs

    field = Polygon([(-5, -8), (60, -8), (60, 8), (32, 8), (32, -2), (28, -2), (28, 8), (-5, 8)])
    obstacles = shapely.union_all([box(14.0, 0.6, 16.0, 2.0), box(44.0, -2.2, 46.0, -1.0)])
    t = np.linspace(0.0, 55.0, 23)
    xy = np.column_stack([t, 0.8 * np.sin(t / 3.0)])
    rev = np.zeros(len(xy) - 1, bool)
    problem = _problem(field=field, obstacles=obstacles)
    monkeypatch.setattr(legs, "SEGMENT_BLOCK", 1 << 30)
    whole = validate_legs(xy, rev, problem, PARAMS, [], acceptance_radius_m=1.0)
    assert {"leg_clearance", "leg_outside_field"} <= _kinds(whole)
    monkeypatch.setattr(legs, "SEGMENT_BLOCK", block)
    parts = validate_legs(xy, rev, problem, PARAMS, [], acceptance_radius_m=1.0)
    assert parts.violations == whole.violations
    assert parts.min_clearance_m == whole.min_clearance_m
