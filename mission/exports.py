"""Plan exports for other tools: QGroundControl ``.plan``, QGC WPL 110 ``.waypoints``, GeoJSON.

* ``.plan`` (QGroundControl; firmware type ArduPilot or PX4): mission items without home,
  ``plannedHomePosition`` = the plan origin, ``geoFence`` with the same polygons
  ``mission upload --fence`` sends.
* ``.waypoints`` (QGC WPL 110, read by Mission Planner, MAVProxy ``wp load`` and QGC): one
  tab-separated line per item, line 0 the home position as those tools expect.
* GeoJSON (RFC 7946, lon/lat): path, waypoints, weeds (with coverage status), field, obstacles.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from link.mavlink.items import Cmd, Frame, MissionItem
from mission.geo import EnuFrame
from mission.mission_items import (
    DEFAULT_FENCE_MARGIN_M,
    fence_geometry,
    fence_latlon,
    home_item,
    plan_mission_items,
    plan_origin,
)

FIRMWARE = {"ardupilot": 3, "px4": 12}  # MAV_AUTOPILOT
MAV_TYPE_GROUND_ROVER = 10
_NAV_COMMANDS = {Cmd.NAV_WAYPOINT}


def _param(v: float) -> float | None:
    return None if math.isnan(v) else v


def qgc_plan(
    plan: dict[str, Any], *, firmware: str = "ardupilot", fence_margin_m: float = DEFAULT_FENCE_MARGIN_M
) -> dict[str, Any]:
    """The QGroundControl ``.plan`` document (a dict; ``json.dumps`` it)."""
    items = plan_mission_items(plan, ardupilot=False)  # QGC adds home itself
    o = plan["origin"]
    qitems = []
    for i, it in enumerate(items):
        entry: dict[str, Any] = {
            "autoContinue": bool(it.autocontinue),
            "command": int(it.command),
            "doJumpId": i + 1,
            "frame": int(it.frame),
            "params": [_param(it.param1), _param(it.param2), _param(it.param3), _param(it.param4),
                       it.lat if it.frame != Frame.MISSION else 0,
                       it.lon if it.frame != Frame.MISSION else 0, it.z],
            "type": "SimpleItem",
        }
        if it.command in _NAV_COMMANDS:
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
    speeds = [float(w["speed_mps"]) for w in plan["waypoints"]]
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
            "plannedHomePosition": [float(o["lat"]), float(o["lon"]), float(o.get("alt", 0.0))],
            "vehicleType": MAV_TYPE_GROUND_ROVER,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def _wpl_line(it: MissionItem, current: int) -> str:
    lat = it.lat if it.frame != Frame.MISSION else 0.0
    lon = it.lon if it.frame != Frame.MISSION else 0.0
    fields = [str(it.seq), str(current), str(int(it.frame)), str(int(it.command)),
              *(f"{v:.8f}" for v in (it.param1, it.param2, it.param3, it.param4)),
              f"{lat:.8f}", f"{lon:.8f}", f"{it.z:.6f}", str(int(it.autocontinue))]
    return "\t".join(fields)


def items_wpl(items: list[MissionItem]) -> str:
    """QGC WPL 110 text for items whose seq 0 is the home position."""
    lines = ["QGC WPL 110"]
    lines += [_wpl_line(it, 1 if it.seq == 0 else 0) for it in items]
    return "\n".join(lines) + "\n"


def waypoints_wpl(plan: dict[str, Any]) -> str:
    """QGC WPL 110 text: home at line 0 (the plan origin), then the mission."""
    items = plan_mission_items(plan, ardupilot=True)
    items[0] = home_item(plan)
    return items_wpl(items)


def _ring_lonlat(entry: dict[str, Any], frame: EnuFrame) -> list[list[float]]:
    if "wgs84" in entry:
        ring = [[float(a), float(b)] for a, b in entry["wgs84"]]
    else:
        xs, ys = np.asarray(entry["enu"], dtype=float).T
        lat, lon, _ = frame.to_geodetic(xs, ys)
        ring = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
    if ring[0] != ring[-1]:
        ring.append(ring[0])  # GeoJSON rings are closed
    return ring


def _feature(kind: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}


def geojson(plan: dict[str, Any]) -> dict[str, Any]:
    """A FeatureCollection of path, waypoints, weeds, field and obstacles (lon, lat)."""
    frame = EnuFrame(plan_origin(plan))
    features = [_feature("field", {"type": "Polygon", "coordinates": [_ring_lonlat(plan["field"], frame)]})]
    for i, ob in enumerate(plan.get("obstacles", [])):
        features.append(_feature(
            "obstacle", {"type": "Polygon", "coordinates": [_ring_lonlat(ob, frame)]},
            name=ob.get("name") or f"obstacle {i + 1}",
        ))
    poses = np.asarray((plan.get("path") or {}).get("poses") or [], dtype=float).reshape(-1, 3)
    if len(poses) >= 2:
        lat, lon, _ = frame.to_geodetic(poses[:, 0], poses[:, 1])
        features.append(_feature("path", {"type": "LineString", "coordinates": [
            [round(float(a), 9), round(float(b), 9)] for a, b in zip(lon, lat, strict=True)
        ]}, planner=plan.get("planner")))
    for w in plan["waypoints"]:
        features.append(_feature(
            "waypoint", {"type": "Point", "coordinates": [float(w["lon"]), float(w["lat"])]},
            seq=w.get("seq"), speed_mps=w.get("speed_mps"), curved=w.get("curved"),
        ))
    unreachable = {u.get("id"): u.get("reason") for u in plan.get("unreachable", [])}
    for weed in plan.get("weeds", []):
        features.append(_feature(
            "weed", {"type": "Point", "coordinates": [float(weed["lon"]), float(weed["lat"])]},
            id=weed.get("id"), sigma=weed.get("sigma"),
            covered=weed.get("id") not in unreachable, unreachable=unreachable.get(weed.get("id")),
        ))
    return {"type": "FeatureCollection", "features": features}


def render(plan: dict[str, Any], fmt: str, **options: Any) -> str:
    """The export as text, for ``fmt`` in ``qgc``, ``waypoints``, ``geojson``."""
    if fmt == "qgc":
        return json.dumps(qgc_plan(plan, **options), indent=4) + "\n"
    if fmt == "waypoints":
        return waypoints_wpl(plan)
    if fmt == "geojson":
        return json.dumps(geojson(plan), indent=1) + "\n"
    raise ValueError(f"unknown export format {fmt!r}")
