"""Plan exports for other tools: QGroundControl ``.plan``, QGC WPL 110 ``.waypoints``, GeoJSON.

* ``.plan`` (QGroundControl; firmware type ArduPilot or PX4): the items ``mission upload`` sends
  to that firmware (DO_SET_REVERSE around reverse spurs; PX4 refuses plans that have them),
  without ArduPilot's home item (QGC adds it), ``plannedHomePosition`` = the plan origin at
  altitude 0 (the origin's altitude is ellipsoidal, QGC's is AMSL; every item is relative to
  home), ``geoFence`` with the same polygons ``mission upload --fence`` sends.
* ``.waypoints`` (QGC WPL 110, read by Mission Planner, MAVProxy ``wp load`` and QGC): one
  tab-separated line per item, line 0 the home position as those tools expect.
* GeoJSON (RFC 7946, lon/lat): path, waypoints, weeds (with coverage status), field, obstacles;
  drawn by :func:`replay.geojson.plan_feature_collection`, the home of both GeoJSON drawings of a
  plan (the run log's ``/plan/geojson`` is the other).
"""

from __future__ import annotations

import json
import math
from typing import Any

from link.mavlink.items import Cmd, Frame, MissionItem, renumber
from mission.mission_items import (
    DEFAULT_FENCE_MARGIN_M,
    fence_geometry,
    fence_latlon,
    plan_mission_items,
    plan_origin,
)
from planner.plandoc import PlanDocument, as_plan
from replay.geojson import plan_feature_collection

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


def render(plan: PlanDocument | dict[str, Any], fmt: str, **options: Any) -> str:
    """The export as text, for ``fmt`` in ``qgc``, ``waypoints``, ``geojson``."""
    plan = as_plan(plan)
    if fmt == "qgc":
        return json.dumps(qgc_plan(plan, **options), indent=4) + "\n"
    if fmt == "waypoints":
        return waypoints_wpl(plan)
    if fmt == "geojson":
        return json.dumps(plan_feature_collection(plan), indent=1) + "\n"
    raise ValueError(f"unknown export format {fmt!r}")
