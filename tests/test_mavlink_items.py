"""plan.json -> mission and fence items; fence geometry checked with shapely."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from shapely.geometry import LineString, Polygon

from link.mavlink.fence import fence_polygons
from link.mavlink.items import (
    GLOBAL_FRAMES,
    Cmd,
    Frame,
    MissionItem,
    MissionType,
    deg_e7,
    item_differences,
    unstored_fields,
)
from mission.errors import InputError, MissionError
from mission.geo import EnuFrame, Origin
from mission.mission_items import (
    fence_geometry,
    plan_fence_items,
    plan_mission_items,
    read_plan,
    simplify_outward,
)

ORIGIN = Origin(45.0, 7.0, 200.0)


def _lawnmower() -> np.ndarray:
    """Straight rows at y = 5, 12 and 35 joined by half-circle turns (x, y, curved)."""
    pts: list[tuple[float, float, bool]] = []
    rows = [(5.0, 1), (12.0, -1), (35.0, 1)]
    for k, (y, d) in enumerate(rows):
        xs = np.linspace(5, 55, 11) if d > 0 else np.linspace(55, 5, 11)
        pts += [(float(x), y, False) for x in xs]
        if k + 1 < len(rows):
            y2 = rows[k + 1][0]
            cx, r = (55.0 if d > 0 else 5.0), (y2 - y) / 2
            for a in np.linspace(-math.pi / 2, math.pi / 2, 7)[1:-1]:
                pts.append((cx + d * r * math.cos(a), y + r + r * math.sin(a), True))
    return np.array(pts, dtype=object)


def make_plan(obstacle_vertices: int = 120, waypoint_count: int | None = None) -> dict:
    """A minimal plan.json in the lead's format, geometry consistent in ENU and WGS84."""
    frame = EnuFrame(ORIGIN)
    pts = _lawnmower()
    xy = np.array([[p[0], p[1]] for p in pts], dtype=float)
    curved = [bool(p[2]) for p in pts]
    if waypoint_count is not None:
        reps = waypoint_count // len(xy) + 1
        xy = np.tile(xy, (reps, 1))[:waypoint_count]
        curved = (curved * reps)[:waypoint_count]
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])

    def entry(ring):
        r = np.asarray(ring, dtype=float)
        la, lo, _ = frame.to_geodetic(r[:, 0], r[:, 1])
        return {
            "enu": r.tolist(),
            "wgs84": [[float(b), float(a)] for a, b in zip(la, lo, strict=True)],
        }

    field = [[0, 0], [60, 0], [60, 40], [0, 40], [0, 0]]  # closed ring
    square = [[28, 18], [34, 18], [34, 24], [28, 24]]  # open ring
    ang = np.linspace(0, 2 * math.pi, obstacle_vertices, endpoint=False)
    circle = np.c_[40 + 3 * np.cos(ang), 25 + 3 * np.sin(ang)]
    return {
        "format": "weed-mission-plan",
        "version": 1,
        "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon, "alt": ORIGIN.alt},
        "planner": "test",
        "robot": {},
        "start": {"x": 5.0, "y": 5.0, "yaw": 0.0},
        "field": entry(field),
        "obstacles": [{"name": "shed", **entry(square)}, {"name": "tree", **entry(circle)}],
        "weeds": [
            {
                "id": "w1",
                "lat": float(lat[1]),
                "lon": float(lon[1]),
                "x": 10.0,
                "y": 5.0,
                "sigma": 0.02,
                "radius": 0.2,
            }
        ],
        "unreachable": [],
        "metrics": {},
        "path": {"poses": [[float(x), float(y), 0.0] for x, y in xy]},
        "waypoints": [
            {
                "seq": i,
                "lat": float(lat[i]),
                "lon": float(lon[i]),
                "x": float(xy[i, 0]),
                "y": float(xy[i, 1]),
                "speed_mps": 0.4 if curved[i] else 0.8,
                "curved": curved[i],
            }
            for i in range(len(xy))
        ],
    }


def write_plan(tmp_path, plan: dict, name: str = "plan.json"):
    p = tmp_path / name
    p.write_text(json.dumps(plan))
    return p


def test_mission_items_follow_waypoints_and_speed_changes():
    plan = make_plan()
    px4 = plan_mission_items(plan, ardupilot=False)
    assert [it.seq for it in px4] == list(range(len(px4)))
    nav = [it for it in px4 if it.command == Cmd.NAV_WAYPOINT]
    assert len(nav) == len(plan["waypoints"])
    for it, w in zip(nav, plan["waypoints"], strict=True):
        assert it.x == round(w["lat"] * 1e7) and it.y == round(w["lon"] * 1e7)
    # Replay the list as an autopilot would: DO_ items after NAV k set the speed of leg k -> k+1.
    speed, leg_speeds = None, []
    for it in px4:
        if it.command == Cmd.DO_CHANGE_SPEED:
            assert it.param1 == 1.0 and it.param3 == -1.0 and it.param2 != speed
            speed = it.param2
        else:
            leg_speeds.append(speed)  # speed in force when leaving for this waypoint
    wp_speeds = [w["speed_mps"] for w in plan["waypoints"]]
    assert leg_speeds[0] == wp_speeds[0]
    assert leg_speeds[1:] == wp_speeds[:-1]  # the leg into waypoint k+1 runs at waypoint k's speed
    changes = [it for it in px4 if it.command == Cmd.DO_CHANGE_SPEED]
    flips = sum(
        a["speed_mps"] != b["speed_mps"]
        for a, b in zip(plan["waypoints"][:-1], plan["waypoints"][1:], strict=True)
    )
    assert len(changes) == 1 + flips and {c.param2 for c in changes} == {0.4, 0.8}


def test_ardupilot_speed_changes_fire_one_nav_item_later():
    """ArduPilot starts the DO items after a NAV item when that NAV item becomes the target."""
    plan = make_plan()
    items = plan_mission_items(plan, ardupilot=True)[1:]  # drop home
    speed, leg_speeds = None, []
    for i, it in enumerate(items):
        if it.command != Cmd.NAV_WAYPOINT:
            if not leg_speeds:  # DO items before the first NAV run at mission start
                speed = it.param2
            continue
        for follower in items[i + 1 :]:  # this NAV becomes the target: its DO items start now
            if follower.command == Cmd.NAV_WAYPOINT:
                break
            speed = follower.param2
        leg_speeds.append(speed)
    wp_speeds = [w["speed_mps"] for w in plan["waypoints"]]
    assert leg_speeds[0] == wp_speeds[0]
    assert leg_speeds[1:] == wp_speeds[:-1]


def test_ardupilot_gets_home_at_seq0_px4_does_not():
    plan = make_plan()
    ap = plan_mission_items(plan, ardupilot=True)
    px4 = plan_mission_items(plan, ardupilot=False)
    assert len(ap) == len(px4) + 1
    assert ap[0].command == Cmd.NAV_WAYPOINT and ap[0].x == round(ORIGIN.lat * 1e7)
    assert px4[0].command == Cmd.DO_CHANGE_SPEED
    # The origin's altitude is ellipsoidal: home is 0 relative to home, not an AMSL altitude.
    assert ap[0].frame == Frame.GLOBAL_RELATIVE_ALT and ap[0].z == 0.0


def test_deg_e7_is_the_one_rounding():
    assert deg_e7(45.12345678) == 451234568 and deg_e7(-7.00000004) == -70000000
    it = MissionItem.at(45.5, -7.25, Cmd.NAV_WAYPOINT, seq=3)
    assert (it.x, it.y, it.seq) == (455000000, -72500000, 3) and it.has_position
    assert MissionType.ALL == 255 and 0 in GLOBAL_FRAMES and Frame.MISSION not in GLOBAL_FRAMES


def test_verify_ignores_what_ardupilot_does_not_store():
    speed = MissionItem(
        5, Cmd.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0, param2=0.4, param3=-1.0
    )
    back = MissionItem(5, Cmd.DO_CHANGE_SPEED, frame=0, param1=1.0, param2=0.4, param3=-1.0)
    assert item_differences(speed, back) == ["frame 2 != 0"]
    assert item_differences(speed, back, ignore=unstored_fields(speed, ardupilot=True)) == []
    vertex = plan_fence_items(make_plan())[0]
    assert vertex.autocontinue == 0  # a vertex is never executed; ArduPilot stores none
    stored = MissionItem(
        0,
        vertex.command,
        frame=0,
        param1=vertex.param1,
        x=vertex.x,
        y=vertex.y,
        mission_type=MissionType.FENCE,
        autocontinue=0,
    )
    assert item_differences(vertex, stored, ignore=unstored_fields(vertex, ardupilot=True)) == []
    moved = MissionItem(
        0,
        vertex.command,
        frame=0,
        param1=vertex.param1,
        x=vertex.x + 1,
        y=vertex.y,
        mission_type=MissionType.FENCE,
    )
    assert item_differences(vertex, moved, ignore=unstored_fields(vertex, ardupilot=True))


def test_fence_contains_path_and_exclusions_keep_clear():
    plan = make_plan(obstacle_vertices=150)
    margin = 0.5
    geo = fence_geometry(plan, margin_m=margin)
    path = LineString([p[:2] for p in plan["path"]["poses"]])
    assert geo.inclusion.contains(path)
    assert geo.inclusion.exterior.distance(path) >= margin - 1e-6
    assert geo.inclusion.covers(Polygon(plan["field"]["enu"]))
    assert len(geo.exclusions) == 2
    for ex, ob in zip(geo.exclusions, plan["obstacles"], strict=True):
        assert len(ex.exterior.coords) - 1 <= 70
        assert ex.distance(path) >= margin - 1e-6
        assert ex.covers(Polygon(ob["enu"]))  # simplification only enlarges


def test_fence_shrinks_an_obstacle_the_path_grazes():
    plan = make_plan()
    # Move the shed so the row at y = 12 passes 0.2 m from it.
    plan["obstacles"][0]["enu"] = [[28, 12.2], [34, 12.2], [34, 16], [28, 16]]
    geo = fence_geometry(plan, margin_m=0.5)
    path = LineString([p[:2] for p in plan["path"]["poses"]])
    shed = geo.exclusions[0]
    assert shed.distance(path) >= 0.5 - 1e-6
    assert Polygon(plan["obstacles"][0]["enu"]).covers(shed)


def test_simplify_outward_only_grows():
    ang = np.linspace(0, 2 * math.pi, 400, endpoint=False)
    star = Polygon(np.c_[(5 + np.sin(7 * ang)) * np.cos(ang), (5 + np.sin(7 * ang)) * np.sin(ang)])
    s = simplify_outward(star, 70)
    assert len(s.exterior.coords) - 1 <= 70 and s.covers(star) and s.is_valid


def test_simplify_outward_refuses_to_cover_the_path():
    ang = np.linspace(0, 2 * math.pi, 300, endpoint=False)
    blob = Polygon(np.c_[3 * np.cos(ang) + 0.3 * np.cos(40 * ang), 3 * np.sin(ang)])
    line = LineString([(-10, 3.31), (10, 3.31)])
    with pytest.raises(MissionError, match="12 vertices"):
        simplify_outward(blob, 12, keep_clear_of=line, clearance_m=0.3, name="blob")


def test_fence_items_round_trip_polygons():
    items = plan_fence_items(make_plan())
    assert all(it.mission_type == MissionType.FENCE for it in items)
    polys = fence_polygons(items)
    assert [inc for inc, _ in polys] == [True, False, False]
    for inc, ring in polys:
        assert 3 <= len(ring) <= 70
        cmd = (
            Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION
            if inc
            else Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        )
        run = [it for it in items if it.command == cmd and it.param1 == len(ring)]
        assert run


def test_item_differences_respect_float32_and_home_kind():
    a = MissionItem(0, Cmd.DO_CHANGE_SPEED, param2=0.8)
    assert item_differences(a, a.wire()) == []
    b = MissionItem(0, Cmd.NAV_WAYPOINT, x=1, y=2)
    c = MissionItem(0, Cmd.NAV_WAYPOINT, x=5, y=6)
    assert item_differences(b, c) and item_differences(b, c, by_kind=True) == []
    assert item_differences(a, b, by_kind=True)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda p: p["waypoints"][2].__setitem__("lat", "north"), "waypoints[2].lat"),
        (lambda p: p["waypoints"][0].__setitem__("speed_mps", 0), "waypoints[0].speed_mps"),
        (lambda p: p["waypoints"][1].pop("lon"), "waypoints[1].lon"),
        (lambda p: p.__setitem__("waypoints", []), "waypoints"),
        (lambda p: p["field"].__setitem__("enu", [[0, 0], [1, 1]]), "field.enu"),
        (lambda p: p["obstacles"][1].__setitem__("enu", "round"), "obstacles[1].enu"),
        (lambda p: p["origin"].__setitem__("lat", 123.0), "origin.lat"),
        (lambda p: p["path"].__setitem__("poses", [[0, 0, 0], [1, "a", 0]]), "path.poses"),
        (lambda p: p["weeds"][0].__setitem__("lon", None), "weeds[0].lon"),
    ],
)
def test_bad_plan_files_name_file_and_field(tmp_path, mutate, field):
    plan = make_plan()
    mutate(plan)
    path = write_plan(tmp_path, plan)
    with pytest.raises(InputError) as err:
        read_plan(path)
    assert err.value.exit_code == 2
    assert str(path) in str(err.value) and field in str(err.value)


def test_not_json_and_missing_file(tmp_path):
    bad = tmp_path / "plan.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="plan.json"):
        read_plan(bad)
    with pytest.raises(InputError, match="not found"):
        read_plan(tmp_path / "missing.json")


def _reverse_plan() -> dict:
    """make_plan with one spur: waypoint 3 starts a reverse leg to waypoint 4."""
    plan = make_plan()
    for i, w in enumerate(plan["waypoints"]):
        w["reverse"] = i == 3
        if i == 3:
            w["speed_mps"] = 0.4
    return plan


def _leg_states(items: list[MissionItem], *, ardupilot: bool) -> list[tuple[bool, float]]:
    """(reverse, speed) in force on the leg into each NAV item, replaying the DO items the
    way each autopilot runs them (see test_ardupilot_speed_changes_fire_one_nav_item_later)."""
    reverse, speed, legs = False, None, []

    def run(it):
        nonlocal reverse, speed
        if it.command == 194:
            reverse = it.param1 == 1.0
        elif it.command == Cmd.DO_CHANGE_SPEED:
            speed = it.param2

    for i, it in enumerate(items):
        if it.command != Cmd.NAV_WAYPOINT:
            if not legs or not ardupilot:
                run(it)
            continue
        if ardupilot:
            for follower in items[i + 1 :]:
                if follower.command == Cmd.NAV_WAYPOINT:
                    break
                run(follower)
        legs.append((reverse, speed))
    return legs


def test_ardupilot_reverse_legs_get_do_set_reverse_1_then_0():
    from pymavlink.dialects.v20 import common

    plan = _reverse_plan()
    items = plan_mission_items(plan, ardupilot=True)
    flips = [it for it in items if it.command == common.MAV_CMD_DO_SET_REVERSE]
    assert [it.param1 for it in flips] == [1.0, 0.0]
    assert all(it.frame == Frame.MISSION for it in flips)
    legs = _leg_states(items[1:], ardupilot=True)
    wps = plan["waypoints"]
    assert legs[1:] == [(w["reverse"], w["speed_mps"]) for w in wps[:-1]]
    assert legs[4] == (True, 0.4) and not legs[3][0] and not legs[5][0]


def test_px4_refuses_reverse_legs_naming_the_way_out():
    with pytest.raises(MissionError, match="reverse_spurs=false"):
        plan_mission_items(_reverse_plan(), ardupilot=False)
    plan = make_plan()  # a plan without reverse legs (or with all flags false) is fine
    for w in plan["waypoints"]:
        w["reverse"] = False
    assert not any(it.command == 194 for it in plan_mission_items(plan, ardupilot=False))
