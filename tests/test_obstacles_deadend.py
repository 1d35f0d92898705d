"""clear_route at the end of the path: a last route pose in a dead-end slot is driven into (it
needs no way out), and a last pose no path reaches ends the path early instead of leaving an
inadmissible piece (issue #3: no sample of the final path inside a grown obstacle)."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from planner.obstacles import ObstacleSpace, clear_route, mark_unreachable
from planner.params import PlanParams
from planner.path import path_through
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.types import Pose, Route
from planner.validate import validate

PARAMS = PlanParams()
R = PARAMS.robot.turning_radius_m
FIELD = box(0.0, 0.0, 40.0, 40.0)
START = Pose(35.0, 2.0, np.pi / 2)
# a dead-end slot 6 m wide (3.2 m after the margin, narrower than 2R), 8 m deep, open north
U_SHAPE = Polygon([(8, 8), (28, 8), (28, 24), (21, 24), (21, 16), (15, 16), (15, 24), (8, 24)])
SLOT_WEED = (18.0, 17.6)  # at the bottom of the slot (grown floor at y = 17.4)
# a ring: the free island inside it (3.2 m square after the margin) is cut off from the field
RING = box(20.0, 10.0, 40.0, 30.0).difference(box(27.0, 17.0, 33.0, 23.0))
ISLAND_WEED = (30.0, 20.0)


def _problem(xy, obstacle, field=FIELD, start=START):
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    p = make_problem(
        [f"w{i}" for i in range(len(xy))], xy, None, field, start, PARAMS.robot, obstacle
    )
    return mark_unreachable(p, PARAMS)


def _admissible(path, problem) -> bool:
    return bool(ObstacleSpace.of(problem, PARAMS).admissible(path.poses[:, :2]).all())


@pytest.mark.parametrize("yaw_out", [np.pi / 2, 1.2, 2.0])
def test_last_pose_in_a_dead_end_slot_is_driven_into(yaw_out):
    """The planner left the last pose facing out of the slot (its U-turn cuts the walls): the
    path ends there, so any heading that reaches it will do -- straight in."""
    p = _problem([(18.0, 30.0), SLOT_WEED], U_SHAPE)
    assert p.unreachable == ()
    poses = np.array([[*START.as_array()], [18.0, 30.0, -np.pi / 2], [*SLOT_WEED, yaw_out]])
    path = path_through(poses, R)
    assert not _admissible(path, p)  # the turn onto yaw_out does not fit in the slot
    route2, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    assert trace["failed"] == 0
    report = validate(path2, p, PARAMS, p.unreachable)
    assert report.ok, report.summary()
    assert np.allclose(route2.poses[-1, :2], SLOT_WEED) and np.allclose(path2.xy[-1], SLOT_WEED)
    assert np.sin(path2.poses[-1, 2]) < -0.9  # it ends heading into the slot (south)
    assert trace.get("skipped_poses", 0) == 0  # no route pose was given up on the way


@pytest.mark.parametrize("last", [True, False])
def test_pose_no_path_reaches_is_given_up_not_driven_through(last):
    """A route pose on a free island inside a ring obstacle: no admissible path reaches it, so
    clear_route gives it up (its weed uncovered and diagnosed) and keeps every sample
    admissible; the other weeds stay covered."""
    others = [(10.0, 20.0), (10.0, 35.0)]
    xy = [*others, ISLAND_WEED] if last else [others[0], ISLAND_WEED, others[1]]
    p = _problem(xy, RING)
    island = 2 if last else 1
    assert p.unreachable == ()  # by issue #3's rule its disk touches the drivable region
    yaws = [0.0, np.pi / 2, 0.0]
    poses = np.array(
        [[*START.as_array()], *[[x, y, t] for (x, y), t in zip(xy, yaws, strict=True)]]
    )
    path = path_through(poses, R)
    _, path2, trace = clear_route(Route(poses), path, p, PARAMS)
    assert trace["failed"] == 0 and _admissible(path2, p)
    assert trace["uncovered_weeds"] == [island] and trace["no_turn_room_weeds"] == [island]
    report = validate(path2, p, PARAMS, p.unreachable)
    assert [(v.kind, v.index) for v in report.violations] == [("uncovered", island)], (
        report.summary()
    )


def test_pipeline_lists_an_island_weed_unreachable_and_the_plan_valid():
    """End to end: the island is a part of the free space of its own, so its weed is listed
    ``disconnected`` before planning (which the validator re-checks), not served by an
    inadmissible piece. (Without that step clear_route gives the pose up, as above, and the
    weed would be ``no_turn_room``.)"""
    p = _problem([(10.0, 20.0), ISLAND_WEED, (10.0, 35.0), (35.0, 35.0)], RING)
    out = run_planner(p, PARAMS, "behavioral")
    assert out.result.trace["clearance"]["failed"] == 0
    assert out.validation.ok, out.validation.summary()
    assert [(u.weed_index, u.reason) for u in out.result.unreachable] == [(1, "disconnected")]
