"""plan.json writing helpers: readable layout that round-trips exactly, and strict reading."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mission.errors import InputError
from mission.planfile import dumps_plan, load_plan, write_plan
from planner.plandoc import PlanDocument


def test_dumps_round_trips_and_puts_each_pose_on_one_line() -> None:
    plan = {
        "format": "weed-mission-plan",
        "version": 1,
        "path": {"poses": [[0.0, 1.5, 0.25], [0.05, 1.5, 0.25]]},
        "weeds": [{"id": "a", "x": 1.0}],
        "empty": [],
        "names": ["x", "y"],
        "nan": float("nan"),
    }
    text = dumps_plan(plan)
    back = json.loads(text)
    assert back["path"] == plan["path"] and back["weeds"] == plan["weeds"] and back["nan"] is None
    lines = [line.strip() for line in text.splitlines()]
    assert "[0.0,1.5,0.25]," in lines  # one pose per line
    assert '{"id": "a", "x": 1.0}' in lines  # one record per line


def test_write_plan_is_atomic(tmp_path: Path, monkeypatch) -> None:
    """A failure after the new bytes were written (at the rename) keeps the old plan whole."""
    target = tmp_path / "plan.json"
    target.write_text("old")

    def fail_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr("mission.atomic.os.replace", fail_replace)
    with pytest.raises(InputError, match="disk gone"):  # exit 2, naming the file
        write_plan(target, {"format": "weed-mission-plan", "version": 1})
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]  # no temp file left


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("{not json", "not valid JSON"),
        ('{"format": "other"}', "not a weed-mission plan"),
        ('{"format": "weed-mission-plan", "version": 9}', "version"),
        ('{"format": "weed-mission-plan", "version": 1, "origin": {}}', "robot"),
    ],
)
def test_load_plan_rejects_bad_files_naming_them(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "p.json"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        load_plan(f)
    assert needle in str(err.value) and "p.json" in str(err.value)
    assert err.value.exit_code == 2


def _spur_plan() -> tuple[dict, object]:
    """plan.json dict of the L-corner problem of test_spurs (one reverse spur)."""
    from _plans import plan_dict
    from test_spurs import CORNER_WEED, L_SHAPE, PARAMS, _problem

    from mission.geo import Origin
    from planner.pipeline import run_planner

    problem = _problem(L_SHAPE, CORNER_WEED)
    outcome = run_planner(problem, PARAMS, "behavioral")
    plan = plan_dict(outcome, problem, PARAMS, Origin(45.0, 7.0, 100.0), obstacles=[L_SHAPE])
    return plan, outcome


def test_plan_with_reverse_spurs_round_trips_and_revalidates(tmp_path: Path) -> None:
    import numpy as np

    from mission.planfile import plan_path, plan_problem
    from planner.validate import validate

    plan, outcome = _spur_plan()
    runs = plan["path"]["reverse_runs"]
    assert len(runs) == outcome.metrics.cusps // 2 >= 1
    assert plan["metrics"]["cusps"] == outcome.metrics.cusps
    assert [w["reverse"] for w in plan["waypoints"]] == [w.reverse for w in outcome.waypoints]
    f = tmp_path / "plan.json"
    write_plan(f, plan)
    back = load_plan(f)
    path = plan_path(back)
    assert np.array_equal(path.reverse, outcome.result.path.reverse)
    problem, unreachable = plan_problem(back)
    report = validate(path, problem, back.robot, unreachable)
    assert report.ok, report.summary()
    # the same file without its directions folds back on itself: the validator notices
    raw = back.to_dict()
    del raw["path"]["reverse_runs"]
    stripped = PlanDocument.from_dict(raw)
    assert not validate(plan_path(stripped), problem, stripped.robot, unreachable).ok


def test_plans_without_directions_load_as_all_forward(tmp_path: Path) -> None:
    from test_mavlink_items import make_plan

    from mission.planfile import plan_path

    plan = make_plan()
    assert "reverse_runs" not in plan["path"] and "reverse" not in plan["waypoints"][0]
    f = tmp_path / "old.json"
    f.write_text(json.dumps(plan))
    assert plan_path(load_plan(f)).reverse is None


@pytest.mark.parametrize(
    ("mutate", "column"),
    [
        (lambda p: p["path"].__setitem__("reverse_runs", [[5, 3]]), "path.reverse_runs[0]"),
        (lambda p: p["path"].__setitem__("reverse_runs", [[1, 4], [4, 6]]), "path.reverse_runs[1]"),
        (lambda p: p["path"].__setitem__("reverse_runs", [[1, 10**6]]), "path.reverse_runs[0]"),
        (lambda p: p["path"].__setitem__("reverse_runs", [[1.5, 3]]), "path.reverse_runs[0]"),
        (lambda p: p["path"].__setitem__("reverse_runs", {"a": 1}), "path.reverse_runs"),
        (lambda p: p["waypoints"][2].__setitem__("reverse", "yes"), "waypoints[2].reverse"),
    ],
)
def test_bad_directions_are_rejected_naming_the_field(tmp_path: Path, mutate, column) -> None:
    from test_mavlink_items import make_plan

    plan = make_plan()
    mutate(plan)
    f = tmp_path / "p.json"
    f.write_text(json.dumps(plan))
    with pytest.raises(InputError) as err:
        load_plan(f)
    assert column in str(err.value)


def test_build_plan_makes_the_document_its_own_dict_reads_back() -> None:
    """build_plan constructs the typed parts directly (no dict round trip, issue 18): the
    document equals, part for part, the one from_dict reads from its dict, and re-writing
    it changes no byte."""
    import numpy as np
    from _plans import plan_dict
    from test_spurs import CORNER_WEED, L_SHAPE, PARAMS, _problem

    from mission.config import params_to_dict
    from mission.geo import EnuFrame, Origin
    from mission.planfile import build_plan
    from planner.pipeline import run_planner

    problem = _problem(L_SHAPE, CORNER_WEED)
    outcome = run_planner(problem, PARAMS, "behavioral")
    origin = Origin(45.0, 7.0, 100.0)
    xy = problem.weeds.xy
    lat, lon, _ = EnuFrame(origin).to_geodetic(xy[:, 0], xy[:, 1])
    doc = build_plan(
        outcome,
        problem,
        origin=origin,
        weed_lat=lat,
        weed_lon=lon,
        params_dict=params_to_dict(PARAMS),
        survey_source="test",
        obstacle_polygons=[L_SHAPE],
        warnings=["a note"],
    )
    back = PlanDocument.from_dict(json.loads(dumps_plan(doc)))
    for part in ("origin", "survey", "start", "field", "obstacles", "weeds", "unreachable"):
        assert getattr(back, part) == getattr(doc, part), part
    for part in ("targets", "waypoints", "validation", "warnings", "omitted"):
        assert getattr(back, part) == getattr(doc, part), part
    assert back.path.reverse_runs == doc.path.reverse_runs and back.path.reverse_runs
    assert back.path.omitted == doc.path.omitted
    assert np.array_equal(back.path.poses, doc.path.poses)
    assert np.array_equal(back.route, doc.route)
    assert back.robot == doc.robot and dict(back.metrics) == dict(doc.metrics)
    assert dumps_plan(back) == dumps_plan(doc)
    assert plan_dict(outcome, problem, PARAMS, origin, obstacles=[L_SHAPE])["weeds"] == [
        w.to_dict() for w in doc.weeds
    ]
