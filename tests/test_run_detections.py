"""The camera's detections in the run: placement, matching and the per-weed estimate."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _plans import plan_document

from link.can.protocol import CameraDetection
from mission.run.detections import DetectionBook, on_detection
from mission.run.triggers import ToolReach, TriggerScheduler
from planner.params import RobotParams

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
        assert on_detection(book, det, (4.0, 0.0, 0.0), sched, None, 0.0) == 1
    assert np.hypot(*(book.est[1] - true)) < 0.02  # the fix was 0.36 m off
    assert math.sqrt(book.var[1]) < 0.01
    np.testing.assert_allclose(sched.xy[1], book.est[1])
    assert sched.candidates((5.3, -0.2), 0.1).tolist() == [1]
    assert book.not_detected() == []


def test_a_point_weed_is_matched_but_keeps_its_fix_and_far_detections_match_nothing():
    book = _book()
    sched = TriggerScheduler(book.prior.copy(), ToolReach(0.6, 0.3))
    near_rtk = CameraDetection(1, 1.0, 0.03, 0.9, 0.02)  # tool at (-1, 0): (0, 0.03)
    assert on_detection(book, near_rtk, (-1.0, 0.0, 0.0), sched, None, 0.0) is None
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
