"""The typed plan document (planner.plandoc) reads and writes plan.json exactly.

``to_dict(from_dict(d)) == d`` with keys in the same order and values of the same types, and
the text written from the document is the text the dict writer (main's ``dumps_plan`` of
the plan dict) gives: re-writing a plan through the document changes no byte.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _plans import plan_dict

from mission.cli import main as mission
from mission.geo import Origin
from mission.planfile import dumps_plan, load_plan
from planner.datasets import OBSTACLE_AREA, OBSTACLE_START, obstacle_sets, obstacle_weeds
from planner.obstacles import mark_unreachable
from planner.params import PlanParams
from planner.pipeline import run_planner
from planner.plandoc import PlanDocError, PlanDocument, PlanPath, Waypoint, as_plan
from planner.problem import make_problem

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "examples" / "pasture"


def _assert_round_trip(d: dict, text: str | None = None) -> PlanDocument:
    doc = PlanDocument.from_dict(d)
    back = doc.to_dict()
    assert back == d
    # same keys in the same order and the same types (1 stays 1, 1.0 stays 1.0), everywhere
    assert json.dumps(back) == json.dumps(d)
    expected = dumps_plan(d)  # the dict writer: what main writes for this plan
    assert dumps_plan(doc) == expected
    if text is not None:
        assert text == expected
    return doc


def test_the_example_plan_round_trips_byte_for_byte(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    code = mission(
        [
            "plan",
            str(EXAMPLE / "survey.csv"),
            "--field",
            str(EXAMPLE / "field.geojson"),
            "--obstacles",
            str(EXAMPLE / "obstacles.geojson"),
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 0
    text = out.read_text(encoding="utf-8")
    doc = _assert_round_trip(json.loads(text), text)
    loaded = load_plan(out)
    assert dumps_plan(loaded) == text
    assert loaded.obstacles and loaded.autopilot is not None
    assert loaded.robot == doc.robot and len(loaded.waypoints) == len(doc.waypoints)


def test_a_thesis_like_plan_with_obstacles_round_trips() -> None:
    """A part of the thesis's obstacle scenario (chapter 7, set 3): unreachable weeds with
    their reasons, named obstacles, the behavioral planner's trace in the metrics."""
    params = PlanParams()
    obstacles = obstacle_sets()[3]
    xy = obstacle_weeds()[::20]
    from shapely.ops import unary_union

    problem = make_problem(
        [f"w{i}" for i in range(len(xy))],
        xy,
        None,
        OBSTACLE_AREA,
        OBSTACLE_START,
        params.robot,
        unary_union(obstacles),
    )
    problem = mark_unreachable(problem, params)
    outcome = run_planner(problem, params, "behavioral")
    d = plan_dict(outcome, problem, params, Origin(45.8, 16.0, 120.0), obstacles=obstacles)
    doc = _assert_round_trip(d)
    assert doc.unreachable and {u.reason for u in doc.unreachable} <= {
        "uncertainty",
        "inside_obstacle",
        "outside_field",
        "disconnected",
        "no_turn_room",
    }
    assert len(doc.obstacles) == len(obstacles)
    assert doc.robot == params


def test_a_plan_with_reverse_spurs_round_trips() -> None:
    from test_planfile import _spur_plan

    d, _ = _spur_plan()
    doc = _assert_round_trip(d)
    assert doc.path.reverse_runs and any(w.reverse for w in doc.waypoints)


def test_a_plan_written_by_main_round_trips(capsys) -> None:
    f = ROOT / "tests" / "data" / "main_plan_pasture_tab_ids.json"
    text = f.read_text(encoding="utf-8")
    _assert_round_trip(json.loads(text), text)
    assert dumps_plan(load_plan(f)) == text
    capsys.readouterr()  # its odd ids are warned about


def _minimal() -> dict:
    return {
        "format": "weed-mission-plan",
        "version": 1,
        "origin": {"lat": 45.0, "lon": 7.0},
        "robot": {"robot": {"turning_radius_m": 3}},
        "start": {"x": 0, "y": 0, "yaw": 0},
        "field": {"enu": [[0, 0], [10, 0], [10, 10]], "note": "kept"},
        "weeds": [{"id": "a", "lat": 45.0, "lon": 7.0, "x": 1, "y": 2}],
        "path": {"poses": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]},
        "waypoints": [{"lat": 45.0, "lon": 7.0, "x": 0, "y": 0, "speed_mps": 0.8}],
        "custom": {"a": [1, 2]},
    }


def test_absent_keys_stay_absent_and_unknown_keys_are_carried() -> None:
    d = _minimal()
    doc = _assert_round_trip(d)
    assert doc.origin.alt == 0.0 and "alt" in doc.origin.omitted
    assert doc.weeds[0].sigma == 0.0 and doc.weeds[0].given("radius") is None
    assert doc.robot.robot.turning_radius_m == 3.0  # typed, while the block is kept as written
    assert doc.autopilot is None and doc.acceptance_radius_m is None
    assert doc.waypoints[0] == Waypoint(lat=45.0, lon=7.0, x=0, y=0, speed_mps=0.8)
    assert np.array_equal(doc.waypoint_xy(), [[0.0, 0.0]])
    assert as_plan(doc) is doc


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d.__setitem__("version", 3), "version"),
        (lambda d: d.pop("waypoints"), "waypoints"),
        (lambda d: d["waypoints"][0].pop("speed_mps"), "waypoints[0].speed_mps"),
        (lambda d: d["robot"].__setitem__("robto", {}), "robto"),
        (lambda d: d["robot"]["robot"].__setitem__("turning_radius_m", "big"), None),
    ],
)
def test_from_dict_refuses_what_it_cannot_type(mutate, field) -> None:
    d = _minimal()
    mutate(d)
    with pytest.raises(PlanDocError) as err:
        PlanDocument.from_dict(d)
    if field is not None:
        assert err.value.field == field


def test_the_document_is_frozen() -> None:
    doc = PlanDocument.from_dict(_minimal())
    with pytest.raises(AttributeError):
        doc.planner = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        doc.path.poses[0, 0] = 5.0
    with pytest.raises(TypeError):
        doc.extra["custom"]["a"] = 1  # type: ignore[index]


def test_a_missing_robot_block_is_named() -> None:
    d = _minimal()
    del d["robot"]
    with pytest.raises(PlanDocError) as err:
        PlanDocument.from_dict(d)
    assert err.value.field == "robot" and "missing" in str(err.value)


def test_pose_arrays_are_the_documents_own() -> None:
    """A caller's array is copied, and the document's read-only flag cannot be turned back."""
    given = np.zeros((2, 3))
    d = _minimal()
    d["path"]["poses"] = given
    doc = PlanDocument.from_dict(d)
    given[0, 0] = 9.0
    assert doc.path.poses[0, 0] == 0.0
    with pytest.raises(ValueError):
        doc.path.poses.flags.writeable = True
    built = PlanPath(poses=given)  # a constructor copies and freezes too
    given[1, 1] = 7.0
    assert built.poses[1, 1] == 0.0 and not built.poses.flags.writeable
    with pytest.raises(ValueError):
        doc.route.flags.writeable = True


def test_mappings_given_to_a_constructor_are_copied_read_only() -> None:
    doc = PlanDocument.from_dict(_minimal())
    metrics = {"behaviors": [1, 2]}
    extra = {"custom": {"a": 1}}
    built = replace(doc, metrics=metrics, extra=extra, omitted=doc.omitted - {"metrics"})
    metrics["behaviors"].append(3)
    extra["custom"]["a"] = 2
    assert built.to_dict()["metrics"] == {"behaviors": [1, 2]}
    assert built.to_dict()["custom"] == {"a": 1}
    with pytest.raises(TypeError):
        built.metrics["x"] = 1  # type: ignore[index]


@pytest.mark.parametrize(
    ("key", "value", "field"),
    [
        ("route", [[1.0, 2.0]], "route"),
        ("route", "x", "route"),
        ("path", {"poses": [[0.0, "a", 0.0]]}, "path.poses"),
        ("targets", [{"x": 1.0, "y": 2.0, "radius": 0.1, "weeds": 5}], "targets[0].weeds"),
    ],
)
def test_a_part_that_cannot_be_read_is_named(key, value, field) -> None:
    d = _minimal()
    d[key] = value
    with pytest.raises(PlanDocError) as err:
        PlanDocument.from_dict(d)
    assert err.value.field == field


@pytest.mark.parametrize("holes", [5, "ring", {"a": 1}])
def test_wgs84_holes_that_are_not_rings_are_judged_not_a_crash(holes) -> None:
    """The document keeps ``holes_wgs84`` as written (check_plan reads ``holes_enu`` only):
    the plan check names it as a field inconsistency instead of failing with a TypeError."""
    from test_planfile import _spur_plan

    from mission.certify import certify

    d, _ = _spur_plan()
    d["field"]["holes_wgs84"] = holes
    cert = certify(PlanDocument.from_dict(d))
    assert set(cert.counts()) == {"field_latlon"}
    assert "field: the WGS84 holes are not a list of rings" in cert.summary()
