"""The camera's detections in the run: placement, matching and the per-weed estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _plans import plan_dict, plan_document
from shapely.geometry import box

from link.can.protocol import CameraDetection
from mission.geo import EnuFrame, Origin
from mission.replan import plan_rest
from mission.run.detections import DetectionBook, on_detection
from mission.run.triggers import ToolReach, TriggerScheduler
from planner.geometry import distance_to_polyline
from planner.params import PlanParams, RobotParams
from planner.pipeline import run_planner
from planner.plandoc import PlanDocument
from planner.problem import make_problem
from planner.types import Pose

ROBOT = RobotParams()


def _book():
    plan = plan_document(
        {
            "robot": {"robot": {"area_confidence": 0.99}},
            "weeds": [
                {"id": "rtk", "x": 0.0, "y": 0.0, "sigma": 0.02},
                {"id": "drone", "x": 5.0, "y": 0.0, "sigma": 0.3},
            ],
        }
    )
    return DetectionBook(plan, ROBOT)


def test_detections_refine_the_drone_fix_and_release_it():
    book = _book()
    assert book.area.tolist() == [False, True]
    sched = TriggerScheduler(book.prior.copy(), ToolReach(0.6, 0.3))
    sched.held[book.area] = True
    assert len(sched.candidates((5.0, 0.0), 1.0)) == 0  # held until seen
    true = np.array([5.3, -0.2])
    rng = np.random.default_rng(0)
    for _ in range(20):  # tool at (4, 0) heading east: the weed 1.3 m ahead, 0.2 m right
        n = rng.normal(0, 0.02, 2)
        det = CameraDetection(1, 1.3 + n[0], -0.2 + n[1], 0.9, 0.02)
        assert on_detection(book, det, (4.0, 0.0, 0.0), sched, None, 0.0) == [1]
    assert np.hypot(*(book.est[1] - true)) < 0.02  # the fix was 0.36 m off
    assert math.sqrt(book.var[1]) < 0.01
    np.testing.assert_allclose(sched.xy[1], book.est[1])
    assert sched.candidates((5.3, -0.2), 0.1).tolist() == [1]
    assert book.not_detected() == []


def test_a_point_weed_is_matched_but_keeps_its_fix_and_far_detections_match_nothing():
    book = _book()
    sched = TriggerScheduler(book.prior.copy(), ToolReach(0.6, 0.3))
    near_rtk = CameraDetection(1, 1.0, 0.03, 0.9, 0.02)  # tool at (-1, 0): (0, 0.03)
    assert on_detection(book, near_rtk, (-1.0, 0.0, 0.0), sched, None, 0.0) == []
    assert book.seen[0] == 1 and book.est[0].tolist() == [0.0, 0.0]
    far = book.update(CameraDetection(1, 1.0, 0.0, 0.9, 0.02), (10.0, 10.0, 0.0))
    assert far.index == -1 and book.unmatched == 1
    low = book.update(CameraDetection(1, 1.0, 0.0, 0.3, 0.02), (4.0, 0.0, 0.0))
    assert low is None  # below the confidence threshold
    assert book.not_detected() == ["drone"]


def test_placement_turns_with_the_heading():
    book = _book()
    x, y = book.place(CameraDetection(0, 1.0, 0.5, 1.0, 0.0), (2.0, 3.0, math.pi / 2))
    assert (x, y) == pytest.approx((1.5, 4.0))


def test_a_refined_weed_keeps_its_detections_from_an_unseen_neighbour():
    plan = plan_document(
        {
            "robot": {"robot": {"area_confidence": 0.99}},
            "weeds": [
                {"id": "a", "x": 5.0, "y": 0.0, "sigma": 0.3},
                {"id": "b", "x": 5.6, "y": 0.0, "sigma": 0.3},
            ],
        }
    )
    book = DetectionBook(plan, ROBOT)
    for _ in range(10):  # weed a really at (5.3, 0): refined there
        book.update(CameraDetection(1, 1.3, 0.0, 0.9, 0.02), (4.0, 0.0, 0.0))
    assert book.seen.tolist() == [10, 0]
    # 4 cm from a's estimate, 0.26 m from b's unrefined fix: still a's
    m = book.update(CameraDetection(1, 1.34, 0.0, 0.9, 0.02), (4.0, 0.0, 0.0))
    assert m.index == 0
    # b itself, at its fix: b's
    assert book.update(CameraDetection(1, 1.6, 0.0, 0.9, 0.02), (4.0, 0.0, 0.0)).index == 1


def test_a_revisit_plans_a_refined_weed_as_a_point_at_its_estimate():
    """The revisit pass's plan (mission.run.revisit) is made from the refined plan: the weed
    the camera saw is a point target where it was seen, the one never seen is swept again."""

    origin = Origin(45.0, 7.0, 0.0)
    params = PlanParams()
    xy = np.array([[5.0, 0.0], [12.0, 2.0], [20.0, -3.0]])
    problem = make_problem(
        ["seen", "rtk", "unseen"],
        xy,
        np.array([0.3, 0.02, 0.3]),
        box(-12, -12, 32, 12),
        Pose(0.0, 0.0, 0.0),
        params.robot,
    )
    plan = PlanDocument.from_dict(
        plan_dict(run_planner(problem, params, "graph"), problem, params, origin)
    )
    book = DetectionBook(plan, params.robot)
    assert book.area.tolist() == [True, False, True]
    for _ in range(5):  # weed "seen" really at (5.3, -0.2)
        book.update(CameraDetection(1, 1.3, -0.2, 0.9, 0.02), (4.0, 0.0, 0.0))
    assert book.refined(params.robot).tolist() == [0]
    frame = EnuFrame(origin)
    refined = book.refined_plan(plan, params.robot, frame)
    w = refined.weeds[0]
    assert (w.x, w.y) == pytest.approx((5.3, -0.2), abs=0.02) and w.sigma < 0.02
    e, n, _ = frame.to_enu(w.lat, w.lon)
    assert (float(e), float(n)) == pytest.approx((w.x, w.y), abs=1e-6)
    assert refined.weeds[1:] == plan.weeds[1:]
    rest = plan_rest(refined, set(), Pose(0.0, 0.0, 0.0))
    assert not rest.unreachable
    assert rest.metrics["areas"]["weeds"] == 1  # only "unseen" is swept again
    d = distance_to_polyline(np.array([[w.x, w.y]]), rest.path.poses[:, :2])[0]
    assert rest.weeds[0].radius > 0 and d <= rest.weeds[0].radius


def test_a_cluster_is_matched_jointly_not_first_come():
    """Weed a (fix A 0.35 m off) is seen first and lies nearer B's fix; weed b, seen later,
    sits 0.1 m from B. One at a time, a would take B and b be left with A (both estimates
    swapped, both triggers off); the joint assignment gives each track its own fix, and
    moves B from a to b when b's track appears."""
    plan = plan_document(
        {
            "robot": {"robot": {"area_confidence": 0.99}},
            "weeds": [
                {"id": "A", "x": 4.95, "y": 0.0, "sigma": 0.3},
                {"id": "B", "x": 5.6, "y": 0.0, "sigma": 0.3},
            ],
        }
    )
    book = DetectionBook(plan, ROBOT)
    sched = TriggerScheduler(book.prior.copy(), ToolReach(0.6, 0.3))
    sched.held[book.area] = True
    tool = (4.0, 0.0, 0.0)
    for _ in range(5):  # a at (5.3, 0): alone, B's fix is the nearer
        on_detection(book, CameraDetection(1, 1.3, 0.0, 0.9, 0.02), tool, sched, None, 0.0)
    assert book.track_of.tolist() == [-1, 0]
    moved = on_detection(book, CameraDetection(2, 1.7, 0.0, 0.9, 0.02), tool, sched, None, 0.0)
    assert sorted(moved) == [0, 1]
    assert book.est[0] == pytest.approx([5.3, 0.0], abs=0.01)
    assert book.est[1] == pytest.approx([5.7, 0.0], abs=0.02)
    np.testing.assert_allclose(sched.xy, book.est)
    assert not sched.held.any() and book.not_detected() == []


def test_a_miss_at_a_track_hands_it_to_the_neighbour_and_a_lone_miss_changes_nothing():
    """The most likely assignment can still be wrong in a cluster: the tool's ``missed`` at
    a track says the weed is not there, so the pair is taken the other way round. A weed
    alone with its track was there (the tool just missed it): nothing changes. A weed the
    tool extracted keeps its track."""
    plan = plan_document(
        {
            "robot": {"robot": {"area_confidence": 0.99}},
            "weeds": [
                {"id": "A", "x": 5.0, "y": 0.0, "sigma": 0.3},
                {"id": "B", "x": 5.4, "y": 0.0, "sigma": 0.3},
                {"id": "C", "x": 9.0, "y": 0.0, "sigma": 0.3},
            ],
        }
    )
    book = DetectionBook(plan, ROBOT)
    tool = (4.0, 0.0, 0.0)
    for along in (1.3, 1.05, 5.0):  # tracks at 5.3, 5.05 and 9.0
        book.update(CameraDetection(1, along, 0.0, 0.9, 0.02), tool)
    assert book.track_of.tolist() == [1, 0, 2]  # the likelier way: A at 5.05, B at 5.3
    book.changed.clear()
    assert book.on_missed(0)  # A is not at 5.05
    assert book.track_of.tolist() == [0, 1, 2] and book.changed == {0, 1}
    assert book.est[0] == pytest.approx([5.3, 0.0], abs=0.01)
    assert not book.on_missed(2)  # C alone: missed where it is, stays
    assert book.track_of[2] == 2
    book.on_extracted(1)  # B extracted at 5.05: a miss of A cannot take B's track
    assert not book.on_missed(0) and book.track_of.tolist() == [0, 1, 2]
