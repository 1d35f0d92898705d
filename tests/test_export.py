"""Exports parsed back: .waypoints by pymavlink's mavwp, .plan as QGC JSON, GeoJSON."""

from __future__ import annotations

import json

import pytest
from pymavlink import mavwp
from shapely.geometry import Point, Polygon, shape
from test_mavlink_items import _reverse_plan, make_plan, write_plan

from link.mavlink.items import Cmd, MissionItem, item_differences
from mission.cli import main
from mission.mission_items import plan_mission_items


@pytest.fixture
def plan_file(tmp_path):
    return write_plan(tmp_path, make_plan())


def test_waypoints_load_in_mavwp(tmp_path, plan_file):
    out = tmp_path / "mission.waypoints"
    assert main(["export", "--plan", str(plan_file), "--format", "waypoints", "-o", str(out)]) == 0
    assert out.read_text().startswith("QGC WPL 110\n")
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(out))
    plan = make_plan()
    expected = plan_mission_items(plan, ardupilot=True)
    assert n == len(expected)
    home = loader.wp(0)
    assert home.x == pytest.approx(plan["origin"]["lat"]) and home.current == 1
    for i, it in enumerate(expected[1:], start=1):
        wp = loader.wp(i)
        assert wp.command == it.command and wp.seq == i
        if it.command == Cmd.NAV_WAYPOINT:
            assert wp.x == pytest.approx(it.lat, abs=1e-8) and wp.y == pytest.approx(
                it.lon, abs=1e-8
            )
        else:
            assert wp.param2 == pytest.approx(it.param2)


@pytest.mark.parametrize("firmware, code", [("ardupilot", 3), ("px4", 12)])
def test_qgc_plan_structure(tmp_path, plan_file, firmware, code):
    out = tmp_path / "mission.plan"
    assert (
        main(
            [
                "export",
                "--plan",
                str(plan_file),
                "--format",
                "qgc",
                "--firmware",
                firmware,
                "-o",
                str(out),
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    m = doc["mission"]
    assert m["firmwareType"] == code and m["vehicleType"] == 10 and m["version"] == 2
    plan = make_plan()
    assert m["plannedHomePosition"][:2] == [plan["origin"]["lat"], plan["origin"]["lon"]]
    expected = plan_mission_items(plan, ardupilot=firmware == "ardupilot")
    if firmware == "ardupilot":
        assert expected[0].command == Cmd.NAV_WAYPOINT
        expected = expected[1:]  # the home item: QGC adds its own
    assert len(m["items"]) == len(expected)
    for i, (q, it) in enumerate(zip(m["items"], expected, strict=True)):
        assert q["type"] == "SimpleItem" and q["doJumpId"] == i + 1 and q["command"] == it.command
        assert len(q["params"]) == 7
        if it.command == Cmd.NAV_WAYPOINT:
            assert q["params"][4:6] == pytest.approx([it.lat, it.lon], abs=1e-9)
        else:
            assert q["params"][1] == pytest.approx(it.param2)  # the speed
    # The speed in force on each leg is the plan's, for this firmware's DO-item semantics:
    # PX4 runs a change after reaching the NAV item before it; ArduPilot as soon as that NAV
    # item becomes the target, i.e. when the one before it is reached.
    lag = 1 if firmware == "ardupilot" else 0
    changes, nav = [], -1  # (first leg it applies to, speed); leg i runs from waypoint i
    for q in m["items"]:
        if q["command"] == Cmd.DO_CHANGE_SPEED:
            changes.append((max(nav - lag, -1), q["params"][1]))
        else:
            nav += 1
    for i, w in enumerate(plan["waypoints"][:-1]):
        in_force = [v for leg, v in changes if leg <= i][-1]
        assert in_force == pytest.approx(w["speed_mps"]), f"leg from waypoint {i}"
    polys = doc["geoFence"]["polygons"]
    assert [p["inclusion"] for p in polys] == [True, False, False]
    field = Polygon([(lon, lat) for lon, lat in plan["field"]["wgs84"]])
    inclusion = Polygon([(lon, lat) for lat, lon in polys[0]["polygon"]])
    assert inclusion.covers(field)
    for wp in plan["waypoints"]:
        assert inclusion.contains(Point(wp["lon"], wp["lat"]))
        for p in polys[1:]:
            assert not Polygon([(lon, lat) for lat, lon in p["polygon"]]).contains(
                Point(wp["lon"], wp["lat"])
            )


def test_geojson_features(tmp_path, plan_file):
    out = tmp_path / "plan.geojson"
    assert main(["export", "--plan", str(plan_file), "--format", "geojson", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["type"] == "FeatureCollection"
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    plan = make_plan()
    assert kinds.count("field") == 1 and kinds.count("obstacle") == 2 and kinds.count("path") == 1
    assert kinds.count("weed") == len(plan["weeds"])
    assert kinds.count("waypoint") == len(plan["waypoints"])
    for f in doc["features"]:
        g = shape(f["geometry"])
        assert g.is_valid
        lon, lat = g.representative_point().coords[0]
        assert abs(lon - 7.0) < 0.01 and abs(lat - 45.0) < 0.01  # lon, lat order


def test_bad_plan_is_exit_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text('{"format": "weed-mission-plan"')
    out = tmp_path / "x.plan"
    assert main(["export", "--plan", str(bad), "--format", "qgc", "-o", str(out)]) == 2
    assert "plan.json" in capsys.readouterr().err and not out.exists()


def test_exports_carry_the_reverse_legs(tmp_path):
    from test_mavlink_items import _reverse_plan

    plan_file = write_plan(tmp_path, _reverse_plan())
    out = tmp_path / "m.waypoints"
    assert main(["export", "--plan", str(plan_file), "--format", "waypoints", "-o", str(out)]) == 0
    loader = mavwp.MAVWPLoader()
    loader.load(str(out))
    cmds = [loader.wp(i).command for i in range(loader.count())]
    assert [loader.wp(i).param1 for i in range(loader.count()) if cmds[i] == 194] == [1.0, 0.0]
    qgc = tmp_path / "m.plan"
    args = ["export", "--plan", str(plan_file), "--format", "qgc", "-o", str(qgc)]
    assert main(args) == 0
    items = json.loads(qgc.read_text())["mission"]["items"]
    assert [it["params"][0] for it in items if it["command"] == 194] == [1.0, 0.0]
    px4 = tmp_path / "px4.plan"
    assert main([*args[:-1], str(px4), "--firmware", "px4"]) == 1  # MissionError: exit 1
    assert not px4.exists()


@pytest.mark.parametrize("which", ["plan", "reverse spurs"])
def test_waypoints_in_mavwp_equal_our_items_field_by_field(tmp_path, which):
    """pymavlink's mavwp (what MAVProxy's `wp load` uses) reads back every item we meant:
    seq, current (1 on the home line only), frame, command, params, lat/lon to 1e-7 degree,
    altitude, autocontinue."""
    plan = make_plan() if which == "plan" else _reverse_plan()
    path = write_plan(tmp_path, plan)
    out = tmp_path / "m.waypoints"
    assert main(["export", "--plan", str(path), "--format", "waypoints", "-o", str(out)]) == 0
    loader = mavwp.MAVWPLoader()
    expected = plan_mission_items(plan, ardupilot=True)
    assert loader.load(str(out)) == len(expected)
    for it in expected:
        wp = loader.wp(it.seq)
        assert (wp.seq, wp.current) == (it.seq, 1 if it.seq == 0 else 0)
        got = MissionItem.from_message(wp)  # MISSION_ITEM: degrees back to degrees x 1e7
        assert item_differences(it, got) == [], it.seq
        assert wp.z == pytest.approx(it.z, abs=1e-6)
    if which == "reverse spurs":
        assert Cmd.DO_SET_REVERSE in {it.command for it in expected}
