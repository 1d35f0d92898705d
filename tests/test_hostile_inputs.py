"""Small hostile inputs: deep JSON, huge numbers, NUL in ids, a robot block's real file name,
impossible positions read back from a vehicle."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_fieldio import FRAME
from test_mavlink_items import make_plan, write_plan

from mission.cli import main as mission
from mission.errors import InputError
from mission.fieldio import read_field, read_obstacles
from mission.planfile import load_plan
from mission.survey import read_survey
from planner.params import RobotParams
from planner.problem import make_problem
from planner.types import Pose

DEEP = "[" * 100_000 + "]" * 100_000


@pytest.mark.parametrize(
    ("name", "read"),
    [
        ("s.geojson", read_survey),
        ("f.geojson", lambda p: read_field(p, FRAME)),
        ("o.geojson", lambda p: read_obstacles(p, FRAME)),
        ("plan.json", load_plan),
    ],
)
@pytest.mark.parametrize("text", [DEEP, '{"type": ' * 50_000, "[" + "9" * 5000 + "]"])
def test_deep_or_huge_json_is_exit_2_naming_the_file(tmp_path: Path, name, read, text):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(InputError) as err:
        read(f)
    assert err.value.exit_code == 2 and err.value.file == str(f)
    if text != "[" + "9" * 5000 + "]":  # that one is valid JSON: refused by what it holds
        assert "not valid JSON" in str(err.value)


def test_sigma_1e308_gives_a_sane_message():
    with np.errstate(all="raise"):  # no overflow on the way
        problem = make_problem(
            ["a", "b"],
            np.array([[0.0, 0.0], [1.0, 1.0]]),
            np.array([1e308, 0.02]),
            __import__("shapely").geometry.box(-5, -5, 5, 5),
            Pose(0.0, 0.0, 0.0),
            RobotParams(),
        )
    assert np.isfinite(problem.weeds.radius).all()
    (u,) = problem.unreachable
    assert u.weed_id == "a" and u.reason == "uncertainty"
    assert len(u.detail) < 100 and "1e+308" in u.detail, u.detail
    small = make_problem(
        ["c"],
        np.zeros((1, 2)),
        np.array([0.2]),
        problem.field,
        Pose(0, 0, 0),
        RobotParams(area_confidence=0.0),  # else an area target (test_areas)
    )
    assert small.unreachable[0].detail == "r_i = -0.150 m <= 0 (sigma 0.200 m)"


def test_sigma_1e308_plans_and_prints_a_short_line(tmp_path: Path, capsys):
    survey = tmp_path / "s.csv"
    survey.write_text("id,lat,lon,sigma\na,45.8,15.9,1e308\nb,45.8001,15.9001,0.01\n")
    code = mission(["plan", str(survey), "-o", str(tmp_path / "plan.json")])
    out = capsys.readouterr().out
    assert code == 0
    line = next(ln for ln in out.splitlines() if "unreachable a:" in ln)
    assert len(line) < 120, line
    json.loads((tmp_path / "plan.json").read_text())  # still plain JSON (no Infinity)
    assert mission(["validate", "--plan", str(tmp_path / "plan.json")]) == 0


@pytest.mark.parametrize("bad", ["a\x00b", "line\nbreak", "bell\x07", "tab\there", "c\rr"])
def test_control_character_in_a_survey_id_is_refused(tmp_path: Path, bad: str):
    csv = tmp_path / "s.csv"
    quoted = '"' + bad + '"'
    csv.write_text(f"id,lat,lon\nok,45.8,15.9\n{quoted},45.8001,15.9001\n", newline="")
    with pytest.raises(InputError) as err:
        read_survey(csv)
    assert (
        err.value.line == 3 and err.value.column == "id" and "control character" in str(err.value)
    )
    gj = tmp_path / "s.geojson"
    feat = {
        "type": "Feature",
        "properties": {"id": bad},
        "geometry": {"type": "Point", "coordinates": [15.9, 45.8]},
    }
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [feat]}))
    with pytest.raises(InputError, match=r"features\[0\]: id .* control character"):
        read_survey(gj)


def test_control_character_or_odd_type_in_a_plan_id_is_refused(tmp_path: Path):
    for bad in ("w\x00", {"a": 1}, [1], None, True):
        plan = make_plan()
        plan["weeds"][0]["id"] = bad
        with pytest.raises(InputError) as err:
            load_plan(write_plan(tmp_path, plan))
        assert err.value.column == "weeds[0].id"
    plan = make_plan()
    plan["unreachable"] = [{"id": {"x": 1}, "reason": "r"}]
    with pytest.raises(InputError, match="not in 'weeds'"):
        load_plan(write_plan(tmp_path, plan))


def test_unknown_robot_key_names_the_real_plan_file(tmp_path: Path, capsys):
    plan = make_plan()
    plan["robot"] = {"robot": {"turning_radius": 2.0}}  # a typo of turning_radius_m
    f = write_plan(tmp_path, plan, name="field7-plan.json")
    with pytest.raises(InputError) as err:
        load_plan(f)
    assert err.value.file == str(f) and "turning_radius_m" in str(err.value)
    assert mission(["validate", "--plan", str(f)]) == 2
    err_text = capsys.readouterr().err
    assert "field7-plan.json" in err_text and "plan.json:" not in err_text.replace(
        "field7-plan.json", ""
    )


def test_download_flags_impossible_positions(tmp_path: Path, capsys):
    from link.mavlink.items import INT32_MAX, Cmd, Frame, MissionItem, MissionType
    from link.mavlink.mission_server import ServerConfig, ServerRunner

    with ServerRunner(ServerConfig(flavour="px4")) as vehicle:
        vehicle.server._store[MissionType.MISSION] = [
            MissionItem.at(45.8, 15.9, Cmd.NAV_WAYPOINT, seq=0),
            MissionItem(1, Cmd.NAV_WAYPOINT, Frame.GLOBAL_RELATIVE_ALT, x=2_000_000_000, y=0),
            MissionItem(2, Cmd.NAV_WAYPOINT, Frame.GLOBAL_RELATIVE_ALT, x=0, y=INT32_MAX),
            MissionItem(3, Cmd.NAV_WAYPOINT, x=458_000_000, y=159_000_000, z=float("nan")),
            MissionItem(4, Cmd.DO_CHANGE_SPEED, frame=2, x=2_000_000_000),  # params, not a place
        ]
        code = mission(["download", vehicle.address, "--no-progress"])
        out, err = capsys.readouterr()
        assert code == 1
        flagged = [ln.split()[0] for ln in out.splitlines() if "!! impossible" in ln]
        assert flagged == ["1", "2", "3"], out
        assert "item 1: latitude 200 outside [-90, 90]" in err
        assert "item 2: latitude/longitude unset or NaN" in err
        assert "item 3: altitude nan" in err
        wpl = tmp_path / "back.waypoints"
        assert mission(["download", vehicle.address, "-o", str(wpl), "--no-progress"]) == 1
        assert wpl.exists()


def test_legacy_float_item_with_nan_position_does_not_crash():
    from pymavlink.dialects.v20 import common as mavlink

    from link.mavlink.items import INT32_MAX, MissionItem

    msg = mavlink.MAVLink_mission_item_message(
        1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, float("nan"), 15.9, 0.0, 0
    )
    item = MissionItem.from_message(msg)
    assert item.x == INT32_MAX and item.y == 159_000_000


BIG_INT = "1" * 400  # parses as a Python int, yet overflows float() and math.isfinite()


def _survey_doc(sigma: str = "0.02", lon: str = "15.9") -> str:
    point = f'{{"type": "Point", "coordinates": [{lon}, 45.8]}}'
    feat = (
        f'{{"type": "Feature", "properties": {{"id": "a", "sigma": {sigma}}}, "geometry": {point}}}'
    )
    return f'{{"type": "FeatureCollection", "features": [{feat}]}}'


@pytest.mark.parametrize("digits", [BIG_INT, "-" + BIG_INT, "9" * 309, "1" * 4000])
@pytest.mark.parametrize(
    ("name", "make", "read", "where"),
    [
        ("s.geojson", lambda n: _survey_doc(sigma=n), read_survey, "sigma"),
        ("s.geojson", lambda n: _survey_doc(lon=n), read_survey, "coordinates[0]"),
        (
            "f.geojson",
            lambda n: json.dumps(
                {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]]}
            ).replace("[1, 1]", f"[{n}, 1]"),
            lambda p: read_field(p, FRAME),
            "",
        ),
        (
            "o.geojson",
            lambda n: json.dumps(
                {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]]}
            ).replace("[1, 1]", f"[{n}, 1]"),
            lambda p: read_obstacles(p, FRAME),
            "",
        ),
    ],
)
def test_integer_of_hundreds_of_digits_is_refused_not_a_crash(
    tmp_path: Path, digits, name, make, read, where
):
    f = tmp_path / name
    f.write_text(make(digits))
    with pytest.raises(InputError) as err:
        read(f)
    assert err.value.exit_code == 2 and err.value.file == str(f)
    assert where in (err.value.column or "") + str(err.value)


def test_integer_of_hundreds_of_digits_in_a_plan_is_refused(tmp_path: Path):
    for field in ("sigma", "x"):
        plan = make_plan()
        f = write_plan(tmp_path, plan)
        f.write_text(json.dumps(plan).replace(f'"{field}": ', f'"{field}": {BIG_INT}, "_": ', 1))
        with pytest.raises(InputError) as err:
            load_plan(f)
        assert err.value.exit_code == 2 and field in (err.value.column or ""), err.value


def test_integer_of_hundreds_of_digits_on_the_command_line_is_exit_2(tmp_path: Path, capsys):
    survey = tmp_path / "s.geojson"
    survey.write_text(_survey_doc(sigma=BIG_INT))
    assert mission(["plan", str(survey), "-o", str(tmp_path / "plan.json")]) == 2
    assert "not a finite number" in capsys.readouterr().err
    plan = make_plan()
    plan["weeds"][0]["sigma"] = int(BIG_INT)
    from replay.logformat import RunLogWriter

    clock = iter(range(100))
    with RunLogWriter(tmp_path / "run.mcap", plan=plan, clock=lambda: float(next(clock))) as w:
        for _ in range(5):
            w.fix(45.8, 15.9, 100.0, horizontal_accuracy_m=0.02)
    assert mission(["analyze", str(tmp_path / "run.mcap")]) == 2
    err = capsys.readouterr().err
    assert "/plan/json" in err and "weeds[0].sigma" in err, err


MAIN_PLAN = Path(__file__).parent / "data" / "main_plan_pasture_tab_ids.json"
MAIN_LOG = Path(__file__).parent / "data" / "main_run_pasture_tab_ids.mcap"


def test_plan_and_log_written_by_main_still_load(capsys):
    """Written by main's code (pasture field and obstacles, six of its weeds, two ids holding a
    tab and a CR, which main's survey reader let through): read with a warning, not refused."""
    plan = load_plan(MAIN_PLAN).to_dict()
    assert [w["id"] for w in plan["weeds"]][2:4] == ["R\t003", "R0\r04"]
    err = capsys.readouterr().err
    assert "weeds[2].id and 1 more hold control characters" in err, err
    assert mission(["validate", "--plan", str(MAIN_PLAN)]) == 0
    capsys.readouterr()
    assert mission(["analyze", str(MAIN_LOG), "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) and "control characters" in err and "error" not in err, err


@pytest.mark.parametrize(
    "text",
    [
        DEEP,
        '{"weeds": [{"id": "a", "lat": ' + BIG_INT + ', "lon": 15.9}]}',
        '{"weeds": [{"lat": 1e999, "lon": 0}]}',
    ],
)
def test_sim_true_weeds_file_that_is_hostile_is_exit_2(tmp_path: Path, text: str):
    from mission.commands.sim import _true_weeds
    from mission.geo import EnuFrame, Origin

    f = tmp_path / "truth.json"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        _true_weeds(str(f), EnuFrame(Origin(45.8, 15.9)), None)
    assert err.value.exit_code == 2 and err.value.file == str(f)
