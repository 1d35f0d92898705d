"""Reverse spurs (planner.spurs): weeds in concave corners and narrow pockets covered by
driving straight in and reversing out, judged by the independent validator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
import shapely.affinity
from _paths import build_path
from shapely.geometry import Polygon, box

from planner.geometry import COVER_EPS_M, distance_to_polyline
from planner.motion import cusp_samples, direction_runs, reverse_pieces
from planner.obstacles import ObstacleSpace, mark_unreachable
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.spurs import (
    CUSP_SPARE_M,
    PAD_M,
    Anchor,
    add_spurs,
    cusp_offsets,
    spur_anchors,
    spur_samples,
)
from planner.types import Pose, Route

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m
MARGIN = PARAMS.obstacles.safe_margin_m
OVERSHOOT = PARAMS.obstacles.spur_overshoot_m
FIELD = box(0.0, 0.0, 40.0, 40.0)
L_SHAPE = Polygon([(10, 10), (30, 10), (30, 16), (16, 16), (16, 34), (10, 34)])
# a dead-end slot 6 m wide (3.2 m after the margin, narrower than 2R), 8 m deep, open north
U_SHAPE = Polygon([(8, 8), (28, 8), (28, 24), (21, 24), (21, 16), (15, 16), (15, 24), (8, 24)])
CORNER_WEED = (17.6, 17.65)  # 0.2 / 0.25 m from the grown L's inner corner (17.4, 17.4)
SLOT_WEED = (18.0, 17.5)  # at the bottom of the slot (grown floor at y = 17.4)
OTHERS = [(25, 25), (35, 5), (5, 38), (20, 30), (33, 20), (17.5, 30), (28, 17.8)]


def _problem(obstacle, pocket_weed):
    xy = np.array([pocket_weed, *OTHERS], dtype=float)
    problem = make_problem(
        [f"w{i}" for i in range(len(xy))],
        xy,
        None,
        FIELD,
        Pose(35.0, 2.0, np.pi / 2),
        PARAMS.robot,
        obstacle,
    )
    return mark_unreachable(problem, PARAMS)


def _params(spurs: bool) -> PlanParams:
    return dataclasses.replace(
        PARAMS, obstacles=dataclasses.replace(PARAMS.obstacles, reverse_spurs=spurs)
    )


def _in_tip_frame(weed_xy, back):
    """The weed's (along, lateral) offsets from a reverse run's first sample, the tip B."""
    x, y, th = back[0]
    dx, dy = np.asarray(weed_xy, dtype=float) - (x, y)
    return dx * np.cos(th) + dy * np.sin(th), -dx * np.sin(th) + dy * np.cos(th)


def _reverse_runs(path):
    rev = reverse_pieces(path)
    return [path.poses[s0 : s1 + 1] for s0, s1, r in direction_runs(rev, len(path.poses)) if r]


def _pocket_is_out_of_turn_room(problem):
    room = ObstacleSpace.of(problem, PARAMS).turn_room(R)
    return room.distance(shapely.Point(problem.weeds.xy[0])) > problem.weeds.radius[0]


@pytest.mark.parametrize(
    ("obstacle", "weed"), [(L_SHAPE, CORNER_WEED), (U_SHAPE, SLOT_WEED)], ids=["corner", "slot"]
)
@pytest.mark.parametrize("planner", ["behavioral", "optimized"])
def test_pocket_weed_is_covered_by_a_reverse_spur(obstacle, weed, planner):
    problem = _problem(obstacle, weed)
    assert 0 not in {u.weed_index for u in problem.unreachable}  # reachable by issue #3's rule
    assert _pocket_is_out_of_turn_room(problem)  # ... but by no forward turn
    out = run_planner(problem, PARAMS, planner)
    assert out.validation.ok, out.validation.summary()
    assert out.result.unreachable == list(problem.unreachable)  # no no_turn_room
    spurs = out.result.trace["spurs"]
    # the pocket weed is covered by a spur (a weed the clearance step lost may be, too)
    assert 0 in spurs["weeds"] and spurs["spurs"] >= 1 and spurs["failed"] == []
    path = out.result.path
    rev = reverse_pieces(path)
    assert out.metrics.cusps == 2 * spurs["spurs"] == len(cusp_samples(rev))
    assert out.metrics.reverse_length_m > 0
    backs = [path.poses[s0 : s1 + 1] for s0, s1, r in direction_runs(rev, len(path.poses)) if r]
    assert len(backs) == spurs["spurs"]
    for back in backs:
        # straight, yaw unchanged, clearance kept on every sample
        assert np.ptp(back[:, 2]) == 0.0
        assert shapely.distance(obstacle, shapely.points(back[:, :2])).min() >= MARGIN
    # a spur's far end is what covers the pocket weed: the tool centre drove over it, at
    # least the overshoot before the stop, and it lies within r_i of the spur's line
    assert spurs["at_cusp"] == []
    (back,) = [b for b in backs if distance_to_polyline(problem.weeds.xy[:1], b[:, :2])[0] <= 0.25]
    along, lateral = _in_tip_frame(problem.weeds.xy[0], back)
    assert along <= -OVERSHOOT + 1e-9
    assert abs(lateral) <= problem.weeds.radius[0] - COVER_EPS_M
    assert along >= -np.hypot(*(back[-1, :2] - back[0, :2]))  # ... passed on this spur
    # each B is a waypoint starting a slow reverse leg (a long one split every
    # waypoint_distance_m), and every reverse waypoint lies on a reverse run
    rev_wps = [w for w in out.waypoints if w.reverse]
    assert all(w.speed_mps == PARAMS.robot.v_curved_mps for w in rev_wps)
    for back in backs:
        assert min(np.hypot(w.x - back[0, 0], w.y - back[0, 1]) for w in rev_wps) < 1e-9
    for w in rev_wps:
        assert min(distance_to_polyline(np.array([[w.x, w.y]]), b[:, :2])[0] for b in backs) < 1e-6


def test_spurs_off_leave_the_pocket_weed_no_turn_room_and_valid():
    problem = _problem(L_SHAPE, CORNER_WEED)
    out = run_planner(problem, _params(False), "behavioral")
    assert out.validation.ok, out.validation.summary()
    assert [(u.weed_index, u.reason) for u in out.result.unreachable] == [(0, "no_turn_room")]
    assert "no reverse spur" not in out.result.unreachable[0].detail
    assert "spurs" not in out.result.trace and out.result.path.reverse is None
    assert out.metrics.cusps == 0 and out.metrics.reverse_length_m == 0.0
    assert not any(w.reverse for w in out.waypoints)


def test_weed_no_spur_reaches_is_reported_failed_and_the_path_kept():
    """A slot 3.2 m wide (after the margin) and 26 m deep: longer than any spur."""
    deep = Polygon([(8, 4), (28, 4), (28, 36), (21, 36), (21, 8), (15, 8), (15, 36), (8, 36)])
    problem = make_problem(
        ["deep"], np.array([(18.0, 9.5)]), None, FIELD, Pose(35, 2, np.pi), PARAMS.robot, deep
    )
    assert mark_unreachable(problem, PARAMS).unreachable == ()
    assert _pocket_is_out_of_turn_room(problem)
    path = build_path([("S", 33.0)], start=(35.0, 2.0, np.pi))  # along the south edge
    route = Route(path.poses[[0, -1]])
    out_route, out_path, trace = add_spurs(route, path, problem, PARAMS, np.array([0]))
    assert trace["failed"] == [0] and trace["spurs"] == 0
    assert out_path is path and out_route is route


def test_pipeline_lists_weeds_no_spur_reaches_as_no_turn_room(monkeypatch):
    def no_spur(route, path, problem, params, weeds):
        return route, path, {"spurs": 0, "weeds": [], "failed": list(weeds), "length_m": 0.0}

    monkeypatch.setattr("planner.pipeline.add_spurs", no_spur)
    out = run_planner(_problem(L_SHAPE, CORNER_WEED), PARAMS, "behavioral")
    (u,) = out.result.unreachable
    assert u.reason == "no_turn_room" and "no reverse spur" in u.detail
    assert out.validation.ok, out.validation.summary()


def test_anchors_keep_clearance_reach_the_weed_and_can_turn_both_ways():
    problem = _problem(L_SHAPE, CORNER_WEED)
    space = ObstacleSpace.of(problem, PARAMS)
    w, r = problem.weeds.xy[0], float(problem.weeds.radius[0])
    anchors = spur_anchors(w, r, space, R, weed_along_m=[-OVERSHOOT])
    assert anchors
    lengths = [a.length_m for a in anchors]
    assert lengths == sorted(lengths)
    centres = space.turn_centres(R)
    for a in anchors:
        poses, rev = spur_samples(a)
        assert space.admissible(poses[:, :2]).all()
        # the weed lies the overshoot behind B, within r_i of the line, ahead of S
        along, lateral = _in_tip_frame(w, poses[int(np.argmax(rev)) :])
        assert along == pytest.approx(-OVERSHOOT) == pytest.approx(a.weed_along_m)
        assert lateral == pytest.approx(a.weed_lateral_m, abs=1e-12)
        assert abs(lateral) <= r - COVER_EPS_M
        assert a.length_m + along >= PAD_M
        th = a.pose[2]
        n = np.array([-np.sin(th), np.cos(th)])
        for c in (a.pose[:2] + R * n, a.pose[:2] - R * n):
            assert centres.contains(shapely.Point(c))
        # straight out, straight back over the same samples, then the forward pad
        k = int(np.argmax(rev))
        assert np.allclose(poses[: k + 1][::-1, :2], poses[k : 2 * k + 1, :2])
        assert np.hypot(*(poses[-1, :2] - a.pose[:2])) == pytest.approx(PAD_M, abs=0.05)
    # no anchor for a weed whose disk no straight line reaches (deep in the grown corner)
    assert spur_anchors(np.array([16.5, 16.5]), r, space, R, weed_along_m=[-OVERSHOOT]) == []


def test_cusp_offsets_keep_the_weed_inside_the_footprint():
    half = 0.15 - CUSP_SPARE_M
    a = cusp_offsets(0.3, OVERSHOOT)
    assert a[0] == pytest.approx(-half) and a[-1] == pytest.approx(half)
    assert (np.diff(a) > 0).all()  # most overshoot first
    assert (cusp_offsets(0.3, 0.04) > -0.04).all()  # past the overshoot: a first choice
    assert cusp_offsets(2 * CUSP_SPARE_M, OVERSHOOT).tolist() == [0.0]
    assert len(cusp_offsets(2 * CUSP_SPARE_M - 0.01, OVERSHOOT)) == 0


def _floor_problem(weed_y: float, tool_length_m: float = PARAMS.robot.tool_length_m):
    """A weed at the bottom of the U's slot, ``weed_y`` - 17.4 m off its grown floor."""
    robot = dataclasses.replace(PARAMS.robot, tool_length_m=tool_length_m)
    xy = np.array([(18.0, weed_y), *OTHERS], dtype=float)
    ids = [f"w{i}" for i in range(len(xy))]
    problem = make_problem(ids, xy, None, FIELD, Pose(35.0, 2.0, np.pi / 2), robot, U_SHAPE)
    params = dataclasses.replace(PARAMS, robot=robot)
    return mark_unreachable(problem, params), params


def test_a_weed_too_near_the_wall_to_pass_is_reached_under_the_tool_at_the_cusp():
    """5 cm off the slot's grown floor no tip 0.1 m past the weed is admissible: the spur
    stops with the weed inside the footprint (within tool_length_m / 2 - CUSP_SPARE_M)."""
    problem, params = _floor_problem(17.45)
    assert 0 not in {u.weed_index for u in problem.unreachable}
    out = run_planner(problem, params, "behavioral")
    assert out.validation.ok, out.validation.summary()
    assert out.result.unreachable == list(problem.unreachable)
    spurs = out.result.trace["spurs"]
    assert spurs["at_cusp"] == [0] and 0 in spurs["weeds"]
    (back,) = [
        b
        for b in _reverse_runs(out.result.path)
        if distance_to_polyline(problem.weeds.xy[:1], b[:, :2])[0] <= problem.weeds.radius[0]
    ]
    along, lateral = _in_tip_frame(problem.weeds.xy[0], back)
    assert -OVERSHOOT < along and abs(along) <= params.robot.tool_length_m / 2 - CUSP_SPARE_M
    assert abs(lateral) <= problem.weeds.radius[0] - COVER_EPS_M


def test_no_tip_passes_the_weed_and_the_footprint_is_too_short_then_no_turn_room():
    problem, params = _floor_problem(17.45, tool_length_m=2 * CUSP_SPARE_M - 0.01)
    out = run_planner(problem, params, "behavioral")
    assert out.validation.ok, out.validation.summary()
    spurs = out.result.trace["spurs"]
    assert spurs["failed"] == [0] and spurs["at_cusp"] == []
    (u,) = [u for u in out.result.unreachable if u.weed_index == 0]
    assert u.reason == "no_turn_room" and "no reverse spur" in u.detail


def test_spur_samples_fold_back_exactly():
    a = Anchor(np.array([1.0, 2.0, 0.3]), 1.0, -0.1, 0.0)
    poses, rev = spur_samples(a, step=0.05)
    assert len(rev) == len(poses) - 1
    assert rev.sum() == 20 and not rev[:20].any() and rev[20:40].all() and not rev[40:].any()
    assert np.allclose(poses[20, :2], a.tip[:2]) and np.allclose(poses[40, :2], a.pose[:2])
    assert (poses[:, 2] == 0.3).all()


def _rotated_pocket_field(case: int):
    """An L or a U, rotated and shifted, with weeds spread over the field and up to three in
    its pockets (free space out of the turning room)."""
    rng = np.random.default_rng(case)
    shape = (
        Polygon([(0, 0), (12, 0), (12, 5), (5, 5), (5, 14), (0, 14)])
        if case % 2 == 0
        else Polygon([(0, 0), (14, 0), (14, 12), (9.5, 12), (9.5, 4), (4.5, 4), (4.5, 12), (0, 12)])
    )
    g = shapely.affinity.rotate(shape, rng.uniform(0, 360), origin="centroid")
    g = shapely.affinity.translate(g, 30 - g.centroid.x, 20 - g.centroid.y)
    field = box(0, 0, 60, 40)
    start = Pose(2.5, 2.5, 0.0)
    space = ObstacleSpace.of(
        make_problem(["a"], np.ones((1, 2)), None, field, start, PARAMS.robot, g), PARAMS
    )
    cand = rng.uniform([1, 1], [59, 39], size=(4000, 2))
    room = space.turn_room(R)
    pocket = shapely.contains_xy(space.free, cand[:, 0], cand[:, 1])
    pocket &= shapely.distance(room, shapely.points(cand)) > 0.3
    xy = np.vstack([rng.uniform([1, 1], [59, 39], size=(15, 2)), cand[pocket][:3]])
    problem = make_problem(
        [str(i) for i in range(len(xy))], xy, None, field, start, PARAMS.robot, g
    )
    return mark_unreachable(problem, PARAMS)


@pytest.mark.slow
@pytest.mark.parametrize("case", range(40))
def test_random_pockets_are_covered_and_every_cusp_is_valid(case):
    # cases 5 and 17 end their route on a weed deep in the U's slot (clear_route must drive
    # straight in there: the path ends, so no way out is needed)
    problem = _rotated_pocket_field(case)
    out = run_planner(problem, PARAMS, "behavioral" if case % 4 < 2 else "optimized")
    assert out.result.trace["clearance"]["failed"] == 0  # every piece cleared
    assert out.validation.ok, out.validation.summary()
    assert not [u for u in out.result.unreachable if u.reason == "no_turn_room"]
