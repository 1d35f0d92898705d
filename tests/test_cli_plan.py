"""`mission plan` / `mission validate` end to end on the bundled example, and their failure modes."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from _plans import path_poses

from mission.cli import main as mission
from mission.planfile import load_plan

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pasture"


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plan")
    code = mission(
        [
            "plan",
            str(EXAMPLE / "survey.csv"),
            "--field",
            str(EXAMPLE / "field.geojson"),
            "-o",
            str(out / "plan.json"),
            "--plot",
            str(out / "plan.png"),
            "--geojson",
            str(out / "plan.geojson"),
            "-q",
        ]
    )
    assert code == 0
    return out


def test_geojson_output_has_path_weeds_and_field(planned: Path) -> None:
    doc = json.loads((planned / "plan.geojson").read_text())
    kinds = {f["properties"].get("kind") for f in doc["features"]}
    assert {"path", "weed", "field"} <= kinds, kinds
    path = next(f for f in doc["features"] if f["properties"].get("kind") == "path")
    lon, lat = path["geometry"]["coordinates"][0][:2]
    assert 15.9 < lon < 16.0 and 45.8 < lat < 45.81  # GeoJSON order: lon, lat


def test_plan_file_has_documented_fields(planned: Path) -> None:
    plan = load_plan(planned / "plan.json").to_dict()
    for key in (
        "origin",
        "robot",
        "planner",
        "weeds",
        "unreachable",
        "path",
        "waypoints",
        "metrics",
        "targets",
        "field",
        "start",
        "route",
    ):
        assert key in plan, key
    assert plan["planner"] == "behavioral"
    assert plan["robot"]["robot"]["turning_radius_m"] == 2.0
    m = plan["metrics"]
    for key in (
        "route_length_m",
        "curved_length_m",
        "straight_length_m",
        "turns",
        "field_time_s",
        "energy",
        "coverage",
        "compute_time_s",
        "weeds",
        "targets",
        "unreachable",
        "energy_thesis",
        "field_time_thesis_s",
        "behaviors",
        "repaired_weeds",
        "repair_length_m",
    ):
        assert key in m, key
    assert m["coverage"] == 1.0
    assert m["weeds"] == len(plan["weeds"])


def test_plan_sweeps_the_uncertain_weed_as_an_area_target(planned: Path) -> None:
    plan = load_plan(planned / "plan.json").to_dict()
    reasons = {u["id"]: u["reason"] for u in plan["unreachable"]}
    # examples/make_example.py gives weed 8 sigma 0.2 m: r_i = 0.3 - 0.05 - 0.4 < 0, one tool
    # pass cannot cover it; since area targets (issue 20) its region is swept instead
    assert "R008" not in reasons
    assert plan["metrics"]["areas"]["weeds"] == 1
    assert plan["metrics"]["areas"]["passes"] >= 1
    radius = {w["id"]: w["radius"] for w in plan["weeds"]}
    assert all(radius[i] <= 0 for i in reasons if reasons[i] == "uncertainty")


def test_path_samples_dense_and_waypoints_follow_path(planned: Path) -> None:
    plan = load_plan(planned / "plan.json").to_dict()
    poses = np.asarray(path_poses(plan))
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert steps.max() <= 0.10 + 1e-9
    wps = plan["waypoints"]
    gaps = [
        math.hypot(b["x"] - a["x"], b["y"] - a["y"]) for a, b in zip(wps, wps[1:], strict=False)
    ]
    assert max(gaps) <= 10.0 + 1e-6
    assert {w["speed_mps"] for w in wps} <= {0.8, 0.4}
    assert [w["seq"] for w in wps] == list(range(len(wps)))


def test_plot_is_a_png(planned: Path) -> None:
    data = (planned / "plan.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_validate_accepts_the_plan_and_rejects_a_tampered_one(
    planned: Path, tmp_path: Path, capsys
) -> None:
    assert mission(["validate", "--plan", str(planned / "plan.json")]) == 0
    plan = json.loads((planned / "plan.json").read_text())
    # Move one reachable weed 3 m away from everything: it is no longer covered.
    listed = {u["id"] for u in plan["unreachable"]}
    w = next(w for w in plan["weeds"] if w["id"] not in listed)
    w["x"] += 3.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(plan))
    capsys.readouterr()
    assert mission(["validate", "--plan", str(bad)]) == 1
    assert "uncovered" in capsys.readouterr().out


def test_plan_is_deterministic(planned: Path, tmp_path: Path) -> None:
    assert (
        mission(
            [
                "plan",
                str(EXAMPLE / "survey.csv"),
                "--field",
                str(EXAMPLE / "field.geojson"),
                "-o",
                str(tmp_path / "again.json"),
                "-q",
            ]
        )
        == 0
    )
    a = load_plan(planned / "plan.json").to_dict()
    b = load_plan(tmp_path / "again.json").to_dict()
    assert path_poses(a) == path_poses(b)
    assert a["waypoints"] == b["waypoints"]


def test_bad_survey_exits_2_and_keeps_existing_plan(tmp_path: Path, capsys) -> None:
    good = tmp_path / "plan.json"
    good.write_text("precious")
    bad = tmp_path / "survey.csv"
    bad.write_text("id,lat,lon\n1,45.0,15.0\n2,north,15.0\n")
    assert mission(["plan", str(bad), "-o", str(good)]) == 2
    err = capsys.readouterr().err
    assert "survey.csv" in err and "line 3" in err and "lat" in err
    assert good.read_text() == "precious"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".plan.json")] == []


def test_unknown_parameter_is_a_usage_error(tmp_path: Path, capsys) -> None:
    code = mission(
        [
            "plan",
            str(EXAMPLE / "survey.csv"),
            "-o",
            str(tmp_path / "p.json"),
            "--set",
            "robot.turning_radius=3",
        ]
    )
    assert code == 2
    assert "turning_radius" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


def test_start_outside_field_is_a_usage_error(tmp_path: Path, capsys) -> None:
    code = mission(
        [
            "plan",
            str(EXAMPLE / "survey.csv"),
            "--field",
            str(EXAMPLE / "field.geojson"),
            "-o",
            str(tmp_path / "p.json"),
            "--start=-50,-50,90",
        ]
    )
    assert code == 2
    assert "--start" in capsys.readouterr().err


def test_validate_missing_plan_is_exit_2(tmp_path: Path) -> None:
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        assert mission(["validate"]) == 2
    finally:
        os.chdir(cwd)


@pytest.mark.parametrize("planner", ["graph", "lawnmower", "optimized"])
def test_explicit_start_and_other_planners_round_trip_through_validate(
    tmp_path: Path, planner: str
) -> None:
    out = tmp_path / "g.json"
    assert (
        mission(
            [
                "plan",
                str(EXAMPLE / "survey.csv"),
                "--field",
                str(EXAMPLE / "field.geojson"),
                "--planner",
                planner,
                "--start",
                "30,3,90",
                "-o",
                str(out),
                "-q",
            ]
        )
        == 0
    )
    assert mission(["validate", "--plan", str(out)]) == 0
    plan = load_plan(out).to_dict()
    assert plan["planner"] == planner
    assert plan["start"]["x"] == 30.0 and abs(plan["start"]["yaw"] - math.pi / 2) < 1e-12
    assert path_poses(plan)[0][:2] == [30.0, 3.0]


def test_every_reachable_weed_is_within_reach_of_the_legs_the_autopilot_drives(
    planned: Path,
) -> None:
    """The autopilot drives straight legs between waypoints, not the sampled curve."""
    from planner.geometry import within_reach

    plan = load_plan(planned / "plan.json").to_dict()
    legs = np.array([[w["x"], w["y"]] for w in plan["waypoints"]])
    listed = {u["id"] for u in plan["unreachable"]}
    # (area targets, radius <= 0, are swept, not passed: tests/test_areas.py)
    weeds = [w for w in plan["weeds"] if w["id"] not in listed and w["radius"] > 0]
    ok, d = within_reach(
        np.array([[w["x"], w["y"]] for w in weeds]), np.array([w["radius"] for w in weeds]), legs
    )
    assert ok.all(), f"{(~ok).sum()} weeds off the waypoint legs, worst {d.max():.3f} m"


def test_write_invalid_keeps_a_rejected_plan_for_inspection(tmp_path: Path, capsys) -> None:
    # Starting 0.5 m from the edge of a tight field, heading straight out of it: the path must
    # leave the field, validation fails.
    import csv

    rows = [("a", 45.80420, 15.96540), ("b", 45.80420, 15.96560), ("c", 45.80440, 15.96550)]
    survey = tmp_path / "s.csv"
    with open(survey, "w", newline="") as fh:
        csv.writer(fh).writerows([("id", "lat", "lon"), *rows])
    out = tmp_path / "plan.json"
    code = mission(
        [
            "plan",
            str(survey),
            "--set",
            "field.headland_margin_m=0.3",
            "-o",
            str(out),
            "--plot",
            str(tmp_path / "p.png"),
            "--write-invalid",
            "--start=1,0.2,-90",
        ]
    )
    err = capsys.readouterr().err
    assert code == 1 and "failed validation" in err
    assert not out.exists() and (tmp_path / "plan.invalid.json").exists()
    assert (tmp_path / "p.invalid.png").exists()
    assert mission(["validate", "--plan", str(tmp_path / "plan.invalid.json")]) == 1


def test_validate_sees_holes_in_the_field(planned: Path, tmp_path: Path, capsys) -> None:
    """A hole in the field (a pond inside the boundary) that the path crosses is a violation."""
    plan = json.loads((planned / "plan.json").read_text())
    x, y = np.asarray(path_poses(plan))[len(path_poses(plan)) // 2, :2]
    plan["field"]["holes_enu"] = [
        [[x - 1, y - 1], [x - 1, y + 1], [x + 1, y + 1], [x + 1, y - 1], [x - 1, y - 1]]
    ]
    holed = tmp_path / "holed.json"
    holed.write_text(json.dumps(plan))
    capsys.readouterr()
    assert mission(["validate", "--plan", str(holed)]) == 1
    assert "outside_field" in capsys.readouterr().out


def test_validate_names_a_missing_field_in_a_broken_plan(
    planned: Path, tmp_path: Path, capsys
) -> None:
    plan = json.loads((planned / "plan.json").read_text())
    del plan["weeds"][0]["x"]
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps(plan))
    assert mission(["validate", "--plan", str(broken)]) == 2
    assert "weeds[0].x" in capsys.readouterr().err


def test_summary_names_reverse_spurs(capsys) -> None:
    import argparse

    from mission.commands.plan import print_summary
    from planner.params import PlanParams
    from planner.plandoc import PlanDocument, PlanOrigin, PlanPath, PlanPolygon, StartPose

    metrics = {
        "weeds": 3, "targets": 3, "unreachable": 0, "coverage": 1.0, "route_length_m": 80.0,
        "straight_length_m": 60.0, "curved_length_m": 20.0, "turns": 4, "field_time_s": 200.0,
        "energy": 140.0, "compute_time_s": 0.1, "cusps": 4, "reverse_length_m": 9.5,
    }  # fmt: skip

    def plan(metrics):
        return PlanDocument(
            planner="behavioral", origin=PlanOrigin(lat=48.0, lon=11.0), metrics=metrics,
            waypoints=(), unreachable=(), weeds=(), robot=PlanParams(), robot_sections={},
            start=StartPose(x=0.0, y=0.0, yaw=0.0), field=PlanPolygon(enu=()),
            path=PlanPath(poses=np.zeros((0, 3))),
        )  # fmt: skip

    print_summary(plan(metrics), Path("plan.json"), argparse.Namespace(plot=None, geojson=None))
    out = capsys.readouterr().out
    assert "reverse spurs: 2 (9.5 m backwards, 4 stops" in out
    metrics["cusps"] = 0
    print_summary(plan(metrics), Path("plan.json"), argparse.Namespace(plot=None, geojson=None))
    assert "reverse" not in capsys.readouterr().out
