"""Free space split by obstacles: weeds the start cannot reach are listed ``disconnected``
(planner.obstacles.components), every planner covers the rest, and the validator accepts the
reason only where it is true."""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest
import shapely
from _paths import build_path
from _plans import path_poses
from shapely.geometry import Polygon, box

from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from planner.obstacles import ObstacleSpace, mark_unreachable, weed_targets
from planner.obstacles.components import mark_disconnected
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.problem import make_problem
from planner.registry import PLANNERS
from planner.types import Pose, Unreachable
from planner.validate import validate

PARAMS = PlanParams()
FIELD = box(0.0, 0.0, 60.0, 40.0)
WALL = box(-5.0, 19.5, 65.0, 20.5)  # across the field's full width and beyond
SOUTH = [(8.0, 6.0), (20.0, 12.0), (33.0, 5.0), (45.0, 14.0), (54.0, 8.0)]
NORTH = [(8.0, 30.0), (21.0, 26.0), (34.0, 35.0), (47.0, 24.0), (53.0, 33.0)]
START = Pose(30.0, 2.0, np.pi / 2)
# a closed ring round the start: a 11.2 m square pocket after the margin
RING = box(20.0, 10.0, 40.0, 30.0).difference(box(23.0, 13.0, 37.0, 27.0))
POCKET = [(28.0, 20.0), (33.0, 23.0)]
POCKET_START = Pose(30.0, 16.0, 0.0)


def _problem(xy, obstacles, start):
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    p = make_problem(
        [f"w{i}" for i in range(len(xy))], xy, None, FIELD, start, PARAMS.robot, obstacles
    )
    return mark_unreachable(p, PARAMS)


def _reasons(unreachable) -> dict[int, str]:
    return {u.weed_index: u.reason for u in unreachable}


def test_wall_lists_the_far_side_and_nothing_else():
    p = mark_disconnected(_problem(SOUTH + NORTH, WALL, START), PARAMS)
    far = set(range(len(SOUTH), len(SOUTH) + len(NORTH)))
    assert _reasons(p.unreachable) == dict.fromkeys(far, "disconnected")
    assert "start cannot reach" in p.unreachable[0].detail
    # the same weeds with the start beyond the wall: the other side is cut off
    q = mark_disconnected(_problem(SOUTH + NORTH, WALL, Pose(30.0, 38.0, 0.0)), PARAMS)
    assert set(_reasons(q.unreachable)) == set(range(len(SOUTH)))


def test_no_split_no_change():
    gap_wall = box(-5.0, 19.5, 50.0, 20.5)  # a 10 m gap at the east edge: one free part
    p = _problem(SOUTH + NORTH, gap_wall, START)
    assert mark_disconnected(p, PARAMS) is p
    p = _problem(SOUTH + NORTH, None, START)
    assert mark_disconnected(p, PARAMS) is p


def test_weeds_with_another_reason_keep_it():
    inside = (30.0, 20.0)  # in the wall itself: inside_obstacle, not disconnected
    p = mark_disconnected(_problem([*SOUTH, inside, NORTH[0]], WALL, START), PARAMS)
    assert _reasons(p.unreachable) == {5: "inside_obstacle", 6: "disconnected"}


def _crosses(path, obstacle) -> bool:
    line = shapely.LineString(path.xy)
    return bool(line.intersects(obstacle))


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_every_planner_covers_the_start_side_of_a_wall(planner):
    p = _problem(SOUTH + NORTH, WALL, START)
    t0 = time.process_time()  # CPU, not wall: a busy machine slows the clock, not the work
    out = run_planner(p, PARAMS, planner)
    assert time.process_time() - t0 < 30.0
    assert out.validation.ok, out.validation.summary()
    far = set(range(len(SOUTH), len(SOUTH) + len(NORTH)))
    assert _reasons(out.result.unreachable) == dict.fromkeys(far, "disconnected")
    assert not _crosses(out.result.path, WALL.buffer(PARAMS.obstacles.safe_margin_m - 1e-3))
    assert out.result.path.xy[:, 1].max() < 19.5 - PARAMS.obstacles.safe_margin_m + 1e-3


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_a_start_ringed_in_reaches_only_its_pocket(planner):
    p = _problem(SOUTH + NORTH + POCKET, RING, POCKET_START)
    out = run_planner(p, PARAMS, planner)
    assert out.validation.ok, out.validation.summary()
    reasons = _reasons(out.result.unreachable)
    pocket = {len(SOUTH) + len(NORTH) + k for k in range(len(POCKET))}
    outside = set(range(len(SOUTH) + len(NORTH)))
    in_ring = {u.weed_index for u in p.unreachable}  # (20, 12), (21, 26): inside_obstacle
    assert in_ring == {1, 6}
    assert {i for i, why in reasons.items() if why == "disconnected"} == outside - in_ring
    assert not pocket & set(reasons)  # the pocket's own weeds are covered
    inner = box(23.0, 13.0, 37.0, 27.0).buffer(-PARAMS.obstacles.safe_margin_m + 1e-3)
    assert shapely.contains_xy(inner, *out.result.path.xy.T).all()


def test_validator_accepts_disconnected_only_beyond_the_split():
    p = _problem(SOUTH + NORTH, WALL, START)
    path = build_path([("S", 1.0)], start=(START.x, START.y, START.yaw))
    far = Unreachable(len(SOUTH), p.weeds.ids[len(SOUTH)], "disconnected")
    near = Unreachable(0, p.weeds.ids[0], "disconnected")
    bad = {
        v.index
        for v in validate(path, p, PARAMS, [far, near]).violations
        if v.kind == "bad_unreachable"
    }
    assert bad == {0}
    # without the wall nothing is cut off, so the claim is refused
    open_p = _problem(SOUTH + NORTH, None, START)
    report = validate(path, open_p, PARAMS, [far])
    assert [v.index for v in report.violations if v.kind == "bad_unreachable"] == [len(SOUTH)]


def _write_inputs(tmp_path: Path, obstacles: list[Polygon], xy) -> tuple[Path, Path, Path, str]:
    origin = Origin.parse("45.80,15.96")
    frame = EnuFrame(origin)

    def wgs(poly: Polygon) -> dict:
        x, y = np.asarray(poly.exterior.coords).T
        lat, lon, _ = frame.to_geodetic(x, y)
        return {"type": "Polygon", "coordinates": [[[a, b] for a, b in zip(lon, lat, strict=True)]]}

    field = tmp_path / "field.geojson"
    field.write_text(json.dumps({"type": "Feature", "properties": {}, "geometry": wgs(FIELD)}))
    obs = tmp_path / "obstacles.geojson"
    feats = [{"type": "Feature", "properties": {"name": f"o{k}"}, "geometry": wgs(g)}
             for k, g in enumerate(obstacles)]  # fmt: skip
    obs.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    survey = tmp_path / "survey.csv"
    xy = np.asarray(xy, dtype=float)
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    with open(survey, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("id", "lat", "lon"))
        w.writerows(
            (f"w{k}", f"{a:.10f}", f"{b:.10f}")
            for k, (a, b) in enumerate(zip(lat, lon, strict=True))
        )
    return survey, field, obs, "45.80,15.96"


def test_cli_plans_the_start_side_of_a_wall_and_validate_agrees(tmp_path: Path, capsys):
    wall = box(-5.0, 19.5, 65.0, 20.5).intersection(FIELD.buffer(1.0))
    survey, field, obs, origin = _write_inputs(tmp_path, [wall], SOUTH + NORTH)
    out = tmp_path / "plan.json"
    args = ["plan", str(survey), "--field", str(field), "--obstacles", str(obs)]
    args += ["--origin", origin, "--start=30,2,90", "-o", str(out)]
    assert mission(args) == 0, capsys.readouterr().err
    assert "disconnected" in capsys.readouterr().out
    plan = json.loads(out.read_text())
    listed = {u["id"]: u["reason"] for u in plan["unreachable"]}
    assert listed == {f"w{k}": "disconnected" for k in range(len(SOUTH), len(SOUTH) + len(NORTH))}
    assert plan["validation"]["ok"]
    assert not shapely.LineString(np.asarray(path_poses(plan))[:, :2]).intersects(wall)
    assert mission(["validate", "--plan", str(out)]) == 0
    # a plan that claims a start-side weed is cut off fails re-validation
    plan["unreachable"].append({"id": "w0", "reason": "disconnected", "detail": ""})
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(plan))
    capsys.readouterr()
    assert mission(["validate", "--plan", str(tampered)]) == 1
    assert "bad_unreachable" in capsys.readouterr().out


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_nothing_reachable_is_a_valid_empty_plan(planner):
    """A start ringed in with no weed inside: every weed is listed, the path is the run-out."""
    p = _problem(SOUTH + NORTH, RING, POCKET_START)
    out = run_planner(p, PARAMS, planner)
    assert out.validation.ok, out.validation.summary()
    listed = {i for i, why in _reasons(out.result.unreachable).items() if why == "disconnected"}
    assert listed == set(range(len(SOUTH) + len(NORTH))) - {1, 6}  # 1, 6: inside_obstacle
    assert out.result.path.length <= PARAMS.robot.end_run_out_m + 1e-6


THIN_WALL = box(-1.0, 19.99, 61.0, 20.01)  # 0.02 m thick, across the field
STRADDLE = [(30.0, 20.08), (10.0, 8.0), (45.0, 12.0)]  # weed 0: inside the grown wall


def _straddle_problem():
    params = PlanParams(obstacles=dataclasses.replace(PARAMS.obstacles, safe_margin_m=0.1))
    xy = np.asarray(STRADDLE, dtype=float)
    p = make_problem(["s", "a", "b"], xy, None, FIELD, START, params.robot, THIN_WALL)
    return mark_unreachable(p, params), params


def test_a_weed_straddling_a_wall_is_aimed_at_from_the_start_side():
    """Its disk reaches both parts; the nearest admissible point lies beyond the wall, but the
    target must lie in the start's part (y < 20 - margin), still within r_i."""
    p, params = _straddle_problem()
    assert mark_disconnected(p, params).unreachable == ()
    (t,) = weed_targets(p, params, np.array([0]))
    assert t[1] < 19.99 - 0.1 and np.hypot(*(t - STRADDLE[0])) <= p.weeds.radius[0]
    space = ObstacleSpace.of(p, params)
    assert space.reachable(t)[0] and not space.reachable(np.array([30.0, 20.2]))[0]
    assert space.admissible(np.array([30.0, 20.2]))[0]  # beyond the wall: admissible, cut off


@pytest.mark.parametrize("planner", sorted(PLANNERS))
def test_every_planner_covers_a_weed_straddling_a_wall_from_the_start_side(planner):
    p, params = _straddle_problem()
    out = run_planner(p, params, planner)
    assert out.validation.ok, out.validation.summary()
    assert out.result.unreachable == [] and out.metrics.coverage == 1.0
    assert np.asarray(out.result.path.xy)[:, 1].max() < 19.99 - 0.1 + 1e-6  # never beyond


def test_a_corner_gap_just_under_twice_the_margin_splits_the_free_space():
    """Two corners 2 x 1.4 m - 2 mm apart, facing along a chord middle of shapely's default
    buffer (where it lies 1.7 mm inside the exact offset): the exact-distance clearance test
    finds the gap closed, so the parts must too; the validator accepts the claim."""
    d, a = 2.0 * PARAMS.obstacles.safe_margin_m - 0.002, np.radians(2.8125)
    west = box(-5.0, 15.0, 30.0, 20.0)
    east = box(30.0 + d * np.cos(a), 20.0 + d * np.sin(a), 65.0, 25.0)
    wall = shapely.union(west, east)
    assert west.distance(east) == pytest.approx(d)
    assert len(shapely.get_parts(FIELD.difference(wall.buffer(1.4)))) == 1  # looks open
    p = mark_disconnected(_problem(SOUTH + NORTH, wall, START), PARAMS)
    far = set(range(len(SOUTH), len(SOUTH) + len(NORTH)))
    reasons = _reasons(p.unreachable)
    assert set(reasons) == far and set(reasons.values()) == {"disconnected", "inside_obstacle"}
    assert list(reasons.values()).count("disconnected") == 4  # one north weed is in the wall
    path = build_path([("S", 5.0)], start=(START.x, START.y, START.yaw))
    report = validate(path, p, PARAMS, list(p.unreachable))
    assert "bad_unreachable" not in {v.kind for v in report.violations}, report.summary()
