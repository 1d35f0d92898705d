"""mission.certify, and `mission validate | upload | run` refusing what it refuses (issue 14).

Each scenario of the issue's "Tried as a new user would" list is here: the edit that used to
pass must now be a named violation, and the executed mission must reach the weeds, measured
independently (pyproj, in a frame centred on each weed).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from _plans import path_poses, set_path_poses
from pyproj import Geod, Transformer

from geodesy import TopocentricFrame
from link.mavlink.items import Cmd, MissionItem
from mission.certify import certify, decode_mission, independent_enu, wire_rounding_m
from mission.cli import main as mission
from mission.geo import EnuFrame, Origin
from mission.mission_items import plan_mission_items

ORIGIN = Origin(45.8, 15.96, 0.0)
GEOD = Geod(ellps="WGS84")


def _write_survey(path, lat, lon, alt=None):
    head = "id,lat,lon,sigma" + (",alt" if alt is not None else "")
    rows = [
        f"W{i},{lat[i]:.10f},{lon[i]:.10f},0.02" + (f",{alt[i]:.3f}" if alt is not None else "")
        for i in range(len(lat))
    ]
    path.write_text(head + "\n" + "\n".join(rows) + "\n")
    return path


def _obstacle_geojson(path, frame, ring_xy):
    lat, lon, _ = frame.to_geodetic(ring_xy[:, 0], ring_xy[:, 1])
    coords = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
    coords.append(coords[0])
    path.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "properties": {"name": "tree"},
                        "geometry": {"type": "Polygon", "coordinates": [coords]},
                    }
                ],
            }
        )
    )
    return path


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A small real plan: 8 weeds along a row, an obstacle north of it."""
    tmp = tmp_path_factory.mktemp("certify")
    frame = EnuFrame(ORIGIN)
    x = 2.0 + 2.5 * np.arange(8)
    lat, lon, _ = frame.to_geodetic(x, 0.15 * np.sin(np.arange(8)))
    survey = _write_survey(tmp / "survey.csv", lat, lon)
    obst = _obstacle_geojson(
        tmp / "obstacles.geojson",
        frame,
        np.array([[8.0, 3.4], [11.0, 3.4], [11.0, 5.0], [8.0, 5.0]]),
    )
    out = tmp / "plan.json"
    argv = ["plan", str(survey), "--obstacles", str(obst), "--planner", "graph"]
    assert mission([*argv, "--origin", "45.8,15.96,0", "-o", str(out), "-q"]) == 0
    return json.loads(out.read_text())


def _kinds(cert):
    return set(cert.counts())


def _save(tmp_path, plan, name="plan.json"):
    p = tmp_path / name
    p.write_text(json.dumps(plan))
    return p


def _no_link(monkeypatch):
    import mission.commands.upload as upload

    def refuse(*a, **kw):
        raise AssertionError("a link was opened")

    monkeypatch.setattr(upload, "MavLink", refuse)


def test_the_real_plan_is_valid_for_both_autopilots(base):
    for ardupilot in (True, False):
        cert = certify(base, ardupilot=ardupilot)
        assert cert.ok, cert.summary()
    assert "executed mission" in cert.summary() and cert.executed.min_clearance_m > 1.4


def test_independent_conversion_agrees_with_the_plan_frame_to_micrometres():
    for origin in (ORIGIN, Origin(-37.81, 144.96, 30.0), Origin(64.1, -21.9, 2500.0)):
        f = TopocentricFrame(origin.lat, origin.lon, origin.alt)
        rng = np.random.default_rng(1)
        x, y = rng.uniform(-20_000, 20_000, (2, 300))
        lat, lon, _ = f.to_geodetic(x, y)
        ix, iy = independent_enu(origin, lat, lon)
        assert np.abs(ix - x).max() < 1e-6 and np.abs(iy - y).max() < 1e-6


def test_decoded_directions_follow_each_autopilots_do_item_timing():
    from test_mavlink_items import _reverse_plan

    plan = _reverse_plan()
    want = [bool(w.get("reverse", False)) for w in plan["waypoints"][:-1]]
    sent = decode_mission(plan_mission_items(plan, ardupilot=True), ardupilot=True)
    assert sent.reverse.tolist() == want and any(want)
    assert len(sent.lat) == len(plan["waypoints"])
    # The same items read with each autopilot's timing (PX4 itself refuses reverse legs).
    nav = [MissionItem.at(45.8, 15.96 + 1e-5 * k, Cmd.NAV_WAYPOINT) for k in range(4)]
    flip = [MissionItem(seq=0, command=Cmd.DO_SET_REVERSE, param1=v) for v in (1.0, 0.0)]
    seq = [nav[0], nav[1], flip[0], nav[2], flip[1], nav[3]]
    assert decode_mission([nav[0], *seq], ardupilot=True).reverse.tolist() == [True, False, False]
    assert decode_mission(seq, ardupilot=False).reverse.tolist() == [False, True, False]
    # items without their DO_SET_REVERSE drive the spur forwards: the check says so
    items = plan_mission_items(plan, ardupilot=True)
    stripped = [it for it in items if it.command != Cmd.DO_SET_REVERSE]
    assert not decode_mission(stripped, ardupilot=True).reverse.any()
    cert = certify(plan, items=stripped)
    assert "mission_items" in cert.counts()
    assert "drive leg" in cert.summary()


def test_waypoint_moved_into_the_obstacle_lat_lon_only_is_caught(base, tmp_path, monkeypatch):
    """The issue: waypoints[10] edited into an obstacle, `validate` said valid and
    `upload --verify` sent it."""
    plan = copy.deepcopy(base)
    k = 10
    lat, lon, _ = EnuFrame(ORIGIN).to_geodetic(9.5, 4.2)  # inside the tree
    plan["waypoints"][k]["lat"], plan["waypoints"][k]["lon"] = float(lat), float(lon)
    cert = certify(plan)
    assert {"leg_clearance", "waypoint_latlon"} <= _kinds(cert)
    assert "waypoints[10] lat/lon is" in cert.summary()
    path = _save(tmp_path, plan)
    assert mission(["validate", "--plan", str(path)]) == 1
    _no_link(monkeypatch)
    assert mission(["upload", "udpout:127.0.0.1:9", "--plan", str(path), "--verify"]) == 1


def test_waypoint_moved_into_the_obstacle_consistently_is_caught(base):
    plan = copy.deepcopy(base)
    k = 10
    lat, lon, _ = EnuFrame(ORIGIN).to_geodetic(9.5, 4.2)
    plan["waypoints"][k].update(lat=float(lat), lon=float(lon), x=9.5, y=4.2)
    kinds = _kinds(certify(plan))
    assert {"leg_clearance", "waypoint_path"} <= kinds and "waypoint_latlon" not in kinds


def test_weed_lat_lon_edit_is_named(base):
    plan = copy.deepcopy(base)
    plan["weeds"][3]["lat"] += 0.5 / 111_000  # half a metre north
    cert = certify(plan)
    assert _kinds(cert) == {"weed_latlon"}
    assert "weeds[3] (W3) lat/lon is 0.50" in cert.summary()


def test_obstacle_enu_ring_edit_is_named(base):
    plan = copy.deepcopy(base)
    plan["obstacles"][0]["enu"] = [[x, y - 1.0] for x, y in plan["obstacles"][0]["enu"]]
    cert = certify(plan)
    assert "obstacle_latlon" in _kinds(cert)
    assert "obstacles[0] (tree)" in cert.summary()


def test_field_ring_edit_is_named(base):
    plan = copy.deepcopy(base)
    plan["field"]["wgs84"][1][0] += 2e-5
    assert "field_latlon" in _kinds(certify(plan))


def test_origin_edit_is_caught(base):
    plan = copy.deepcopy(base)
    plan["origin"]["lat"] += 1e-5  # 1.1 m
    kinds = _kinds(certify(plan))
    assert {"weed_latlon", "waypoint_latlon", "field_latlon", "obstacle_latlon"} <= kinds
    plan = copy.deepcopy(base)
    plan["origin"].update(lat=0.0, lon=0.0)  # the issue's --origin 0,0, as a file edit
    cert = certify(plan)
    assert "origin" in _kinds(cert) and "more than 200 km" in cert.summary()


def test_path_shifted_3_m_is_refused_by_validate_upload_and_run(base, tmp_path, monkeypatch):
    """The issue: `validate` and `upload` refused it, `run` drove it without a word."""
    plan = copy.deepcopy(base)
    set_path_poses(plan, [[x + 3.0, y, yaw] for x, y, yaw in path_poses(plan)])
    cert = certify(plan)
    assert "waypoint_path" in _kinds(cert) and not cert.path.ok
    path = _save(tmp_path, plan)
    assert mission(["validate", "--plan", str(path)]) == 1
    _no_link(monkeypatch)
    assert mission(["upload", "udpout:127.0.0.1:9", "--plan", str(path)]) == 1
    log = tmp_path / "run.mcap"
    argv = ["run", "udpout:127.0.0.1:9", "--plan", str(path), "--can", "virtual:c", "--log"]
    assert mission([*argv, str(log)]) == 1
    assert not log.exists()


def test_refusal_names_force(base, tmp_path, monkeypatch, capsys):
    plan = copy.deepcopy(base)
    set_path_poses(plan, [[x + 3.0, y, yaw] for x, y, yaw in path_poses(plan)])
    path = _save(tmp_path, plan)
    _no_link(monkeypatch)
    argv = ["run", "udpout:127.0.0.1:9", "--plan", str(path), "--can", "virtual:c", "--log"]
    assert mission([*argv, str(tmp_path / "r.mcap")]) == 1
    err = capsys.readouterr().err
    assert "fails validation" in err and "--force" in err and "INVALID" in err


def _executed_miss(plan, items, *, ardupilot=True):
    """Each weed's distance (m) to the sent legs, measured in a frame centred on the weed
    (pyproj topocentric: no plan frame involved)."""
    sent = decode_mission(items, ardupilot=ardupilot)
    miss = []
    for w in plan["weeds"]:
        t = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
            f" +lat_0={w['lat']} +lon_0={w['lon']} +h_0={plan['origin']['alt']}"
        )
        x, y, _ = t.transform(sent.lon, sent.lat, np.full(len(sent.lat), plan["origin"]["alt"]))
        a = np.column_stack([x, y])[:-1]
        b = np.column_stack([x, y])[1:]
        ab = b - a
        tt = np.clip(-np.einsum("ij,ij->i", a, ab) / np.maximum((ab**2).sum(1), 1e-18), 0, 1)
        miss.append(float(np.hypot(*(a + tt[:, None] * ab).T).min()))
    return np.array(miss)


def _planned_far(tmp_path, north_m, *, alt=None, origin_alt=0.0):
    """A survey ``north_m`` north of its origin (planned with --far-origin if needed)."""
    far = EnuFrame(ORIGIN)
    x = 2.0 + 2.5 * np.arange(6)
    lat, lon, _ = far.to_geodetic(x, north_m + 0.15 * np.sin(np.arange(6)))
    heights = None if alt is None else np.full(6, alt)
    survey = _write_survey(tmp_path / "far.csv", lat, lon, heights)
    out = tmp_path / "far.json"
    origin = f"{ORIGIN.lat},{ORIGIN.lon},{origin_alt}"
    argv = ["plan", str(survey), "--origin", origin, "--planner", "graph", "-o", str(out), "-q"]
    if north_m > 20_000:
        argv.append("--far-origin")
    assert mission(argv) == 0
    return json.loads(out.read_text())


def test_weeds_50_km_from_the_origin_are_reached_by_the_sent_legs(tmp_path):
    """The issue: the uploaded path missed them by 0.94-1.47 m (coverage radius 0.21 m)."""
    plan = _planned_far(tmp_path, 50_000.0)
    assert plan["origin"]["far_origin"] is True
    cert = certify(plan)
    assert cert.ok, cert.summary()
    items = plan_mission_items(plan, ardupilot=True)
    radius = np.array([w["radius"] for w in plan["weeds"]])
    miss = _executed_miss(plan, items)
    assert np.all(miss <= radius + wire_rounding_m([w["lat"] for w in plan["weeds"]])), miss
    # without the option, the plan file is refused by the check as well
    plan["origin"].pop("far_origin")
    assert "origin" in _kinds(certify(plan))


def test_field_at_731_m_with_the_origin_20_km_south_is_reached(tmp_path):
    """The issue: origin 20 km from a field at 731 m: a weed 2.39 m from the waypoints."""
    plan = _planned_far(tmp_path, 19_900.0, alt=731.0)
    cert = certify(plan)
    assert cert.ok, cert.summary()
    assert any("more than 2 km" in w for w in cert.warnings)
    miss = _executed_miss(plan, plan_mission_items(plan, ardupilot=True))
    radius = np.array([w["radius"] for w in plan["weeds"]])
    assert np.all(miss <= radius + 0.008), miss


def test_validate_prints_the_executed_verdict_and_autopilot(base, tmp_path, capsys):
    path = _save(tmp_path, base)
    assert mission(["validate", "--plan", str(path), "--autopilot", "px4"]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "PX4 items as sent" in out
    assert mission(["validate", "--plan", str(path), "--acceptance-radius", "-1"]) == 2
