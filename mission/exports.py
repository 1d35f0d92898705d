"""Plan exports for other tools: QGroundControl ``.plan``, QGC WPL 110 ``.waypoints``, GeoJSON.

* ``.plan`` (QGroundControl; firmware type ArduPilot or PX4): the items ``mission upload`` sends
  to that firmware (DO_SET_REVERSE around reverse spurs; PX4 refuses plans that have them),
  without ArduPilot's home item (QGC adds it), ``plannedHomePosition`` = the plan origin at
  altitude 0 (the origin's altitude is ellipsoidal, QGC's is AMSL; every item is relative to
  home), ``geoFence`` with the same polygons ``mission upload --fence`` sends.
* ``.waypoints`` (QGC WPL 110, read by Mission Planner, MAVProxy ``wp load`` and QGC): one
  tab-separated line per item, line 0 the home position as those tools expect.
* GeoJSON (RFC 7946, lon/lat): path, waypoints, weeds (with coverage status), field, obstacles.
"""

from __future__ import annotations

import json
import math
from typing import Any

from shapely.geometry import Polygon

from link.mavlink.items import Cmd, Frame, MissionItem, renumber
from mission.fieldio import polygon_to_lonlat
from mission.geo import EnuFrame
from mission.mission_items import (
    DEFAULT_FENCE_MARGIN_M,
    fence_geometry,
    fence_latlon,
    plan_mission_items,
    plan_origin,
)
from planner.plandoc import PlanDocument, PlanPolygon, as_plan

FIRMWARE = {"ardupilot": 3, "px4": 12}  # MAV_AUTOPILOT
MAV_TYPE_GROUND_ROVER = 10


def _param(v: float) -> float | None:
    return None if math.isnan(v) else v


def qgc_plan(
    plan: PlanDocument | dict[str, Any],
    *,
    firmware: str = "ardupilot",
    fence_margin_m: float = DEFAULT_FENCE_MARGIN_M,
) -> dict[str, Any]:
    """The QGroundControl ``.plan`` document (a dict; ``json.dumps`` it).

    The items are placed for ``firmware`` (DO_CHANGE_SPEED one NAV item later for ArduPilot,
    see plan_mission_items), so a mission uploaded through QGC changes speed where ours does.
    """
    if firmware not in FIRMWARE:
        raise ValueError(f"firmware must be one of {sorted(FIRMWARE)}, got {firmware!r}")
    ardupilot = firmware == "ardupilot"
    plan = as_plan(plan)
    items = plan_mission_items(plan, ardupilot=ardupilot)
    if ardupilot:
        items = renumber(items[1:])  # QGC adds the home item itself
    o = plan.origin
    qitems = []
    for i, it in enumerate(items):
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": int(it.command),
            "doJumpId": i + 1,
            "frame": int(it.frame),
            "params": [
                _param(it.param1),
                _param(it.param2),
                _param(it.param3),
                _param(it.param4),
                it.lat if it.frame != Frame.MISSION else 0,
                it.lon if it.frame != Frame.MISSION else 0,
                it.z,
            ],
            "type": "SimpleItem",
        }
        if it.command == Cmd.NAV_WAYPOINT:
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": it.z, "AltitudeMode": 1})
        qitems.append(entry)
    inclusions, exclusions = fence_latlon(
        fence_geometry(plan, margin_m=fence_margin_m), plan_origin(plan)
    )
    polygons = [
        {"inclusion": inc, "polygon": [[lat, lon] for lat, lon in ring], "version": 1}
        for inc, rings in ((True, inclusions), (False, exclusions))
        for ring in rings
    ]
    speeds = [float(w.speed_mps) for w in plan.waypoints]
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": max(speeds),
            "firmwareType": FIRMWARE[firmware],
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": max(speeds),
            "items": qitems,
            "plannedHomePosition": [float(o.lat), float(o.lon), 0.0],
            "vehicleType": MAV_TYPE_GROUND_ROVER,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _wpl_line(it: MissionItem, current: int) -> str:
    lat = it.lat if it.frame != Frame.MISSION else 0.0
    lon = it.lon if it.frame != Frame.MISSION else 0.0
    fields = [
        str(it.seq),
        str(current),
        str(int(it.frame)),
        str(int(it.command)),
        *(f"{v:.8f}" for v in (it.param1, it.param2, it.param3, it.param4)),
        f"{lat:.8f}",
        f"{lon:.8f}",
        f"{it.z:.6f}",
        str(int(it.autocontinue)),
    ]
    return "\t".join(fields)


def items_wpl(items: list[MissionItem]) -> str:
    """QGC WPL 110 text for items whose seq 0 is the home position."""
    lines = ["QGC WPL 110"]
    lines += [_wpl_line(it, 1 if it.seq == 0 else 0) for it in items]
    return "\n".join(lines) + "\n"


def downloaded_wpl(items: list[MissionItem], *, has_home: bool) -> str:
    """QGC WPL 110 for a downloaded mission; ``has_home`` False (PX4) adds a home line.

    The readers take line 0 as home, so a PX4 mission (no home item) would lose its first
    waypoint. The added home is the first item with a position (or 0, 0 if none), altitude 0.
    """
    if has_home:
        return items_wpl(renumber(items))
    first = next((it for it in items if it.has_position), None)
    home = MissionItem(
        0,
        Cmd.NAV_WAYPOINT,
        frame=Frame.GLOBAL_RELATIVE_ALT,
        x=first.x if first else 0,
        y=first.y if first else 0,
    )
    return items_wpl(renumber([home, *items]))


def waypoints_wpl(plan: PlanDocument | dict[str, Any]) -> str:
    """QGC WPL 110 text: home at line 0 (the plan origin), then the mission.

    The tools that read it (Mission Planner, MAVProxy) are ArduPilot's: ArduPilot placement.
    """
    return items_wpl(plan_mission_items(plan, ardupilot=True))


def _polygon_lonlat(entry: PlanPolygon, frame: EnuFrame) -> list[list[list[float]]]:
    """GeoJSON Polygon coordinates of a plan polygon, holes included (RFC 7946 orientation)."""
    return polygon_to_lonlat(Polygon(entry.enu, entry.holes_enu), frame)


def _feature(kind: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}


def geojson(plan: PlanDocument | dict[str, Any]) -> dict[str, Any]:
    """A FeatureCollection of path, waypoints, weeds, field and obstacles (lon, lat)."""
    plan = as_plan(plan)
    frame = EnuFrame(plan_origin(plan))
    features = [
        _feature("field", {"type": "Polygon", "coordinates": _polygon_lonlat(plan.field, frame)})
    ]
    for i, ob in enumerate(plan.obstacles):
        features.append(
            _feature(
                "obstacle",
                {"type": "Polygon", "coordinates": _polygon_lonlat(ob, frame)},
                name=ob.name or f"obstacle {i + 1}",
            )
        )
    poses = plan.path.poses
    if len(poses) >= 2:
        lat, lon, _ = frame.to_geodetic(poses[:, 0], poses[:, 1])
        features.append(
            _feature(
                "path",
                {
                    "type": "LineString",
                    "coordinates": [
                        [round(float(a), 9), round(float(b), 9)]
                        for a, b in zip(lon, lat, strict=True)
                    ],
                },
                planner=plan.given("planner"),
                **(
                    {"reverse_runs": _plain_runs(plan.path.reverse_runs)}
                    if plan.path.reverse_runs
                    else {}
                ),
            )
        )
    for w in plan.waypoints:
        features.append(
            _feature(
                "waypoint",
                {"type": "Point", "coordinates": [float(w.lon), float(w.lat)]},
                seq=w.given("seq"),
                speed_mps=w.speed_mps,
                curved=w.given("curved"),
                **({"reverse": w.reverse} if "reverse" not in w.omitted else {}),
            )
        )
    unreachable = {u.id: u.reason for u in plan.unreachable}
    for weed in plan.weeds:
        features.append(
            _feature(
                "weed",
                {"type": "Point", "coordinates": [float(weed.lon), float(weed.lat)]},
                id=weed.id,
                sigma=weed.given("sigma"),
                covered=weed.id not in unreachable,
                unreachable=unreachable.get(weed.id),
            )
        )
    return {"type": "FeatureCollection", "features": features}


def _plain_runs(runs: tuple[tuple[int, int], ...]) -> list[list[int]]:
    return [list(r) for r in runs]


def render(plan: PlanDocument | dict[str, Any], fmt: str, **options: Any) -> str:
    """The export as text, for ``fmt`` in ``qgc``, ``waypoints``, ``geojson``."""
    plan = as_plan(plan)
    if fmt == "qgc":
        return json.dumps(qgc_plan(plan, **options), indent=4) + "\n"
    if fmt == "waypoints":
        return waypoints_wpl(plan)
    if fmt == "geojson":
        return json.dumps(geojson(plan), indent=1) + "\n"
    raise ValueError(f"unknown export format {fmt!r}")
