"""The plan drawn as GeoJSON (RFC 7946, lon/lat): the one home of both drawings of a plan.

* :func:`plan_geojson`: the run log's ``/plan/geojson`` for Foxglove's Map panel; compact,
  from the plan's stored WGS84 rings and waypoints (no geodetic conversion).
* :func:`plan_feature_collection`: the ``mission export --format geojson`` file (and
  ``mission plan --geojson``): polygons with their holes and the sampled path converted from
  the plan's ENU, waypoints with their speeds, weeds with their coverage.

Both draw each part as a Feature whose ``properties.kind`` says what it is. They live in
replay/ because the log writer needs one and replay/ may not import mission/;
mission/exports.py renders the other from here.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from geodesy import TopocentricFrame
from planner.plandoc import PlanDocument, PlanPolygon, as_plan


def feature(kind: str, geometry: dict[str, Any], **props: Any) -> dict[str, Any]:
    """A Feature with ``properties.kind`` first, then ``props``."""
    return {"type": "Feature", "geometry": geometry, "properties": {"kind": kind, **props}}


def plan_geojson(plan: dict[str, Any]) -> str:
    """The plan for Foxglove's Map panel: field, obstacles, path (via waypoints), weeds.

    The path is drawn through the plan's waypoints, which stay within 0.05 m of the sampled
    path (docs/plan-format.md), so no geodetic conversion is needed here.
    """
    features: list[dict[str, Any]] = []
    fld = plan.get("field", {}).get("wgs84")
    if fld:
        features.append(feature("field", {"type": "Polygon", "coordinates": [fld]}, name="field"))
    for ob in plan.get("obstacles", []):
        if ob.get("wgs84"):
            features.append(
                feature(
                    "obstacle",
                    {"type": "Polygon", "coordinates": [ob["wgs84"]]},
                    name=ob.get("name", ""),
                )
            )
    wps = plan.get("waypoints", [])
    if len(wps) >= 2:
        features.append(
            feature(
                "path",
                {"type": "LineString", "coordinates": [[w["lon"], w["lat"]] for w in wps]},
                name="planned path",
            )
        )
    for w in plan.get("weeds", []):
        features.append(
            feature(
                "weed", {"type": "Point", "coordinates": [w["lon"], w["lat"]]}, name=str(w["id"])
            )
        )
    return json.dumps({"type": "FeatureCollection", "features": features}, separators=(",", ":"))


def _plan_frame(plan: PlanDocument) -> TopocentricFrame:
    """The plan's ENU frame, as mission.planfile.plan_origin + EnuFrame build it."""
    o = plan.origin
    return TopocentricFrame(float(o.lat), float(o.lon), float(o.alt))


def _polygon(entry: PlanPolygon, frame: TopocentricFrame) -> dict[str, Any]:
    """A plan polygon (``enu``, ``holes_enu``) as a GeoJSON Polygon: exterior CCW, holes CW,
    converted exactly as mission.fieldio.polygon_to_lonlat converts (the plan's 2-D frame)."""
    poly = orient(Polygon(entry.enu, entry.holes_enu), 1.0)
    coordinates = []
    for ring in (poly.exterior, *poly.interiors):
        xy = np.asarray(ring.coords, dtype=float)[:, :2]
        lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
        coordinates.append([[float(a), float(b)] for a, b in zip(lon, lat, strict=True)])
    return {"type": "Polygon", "coordinates": coordinates}


def _path(plan: PlanDocument, frame: TopocentricFrame) -> dict[str, Any] | None:
    """The sampled path (lon, lat to 1e-9 degrees) as a path Feature, or None under 2 poses."""
    poses = plan.path.poses
    if len(poses) < 2:
        return None
    lat, lon, _ = frame.to_geodetic(poses[:, 0], poses[:, 1])
    line = [[round(float(a), 9), round(float(b), 9)] for a, b in zip(lon, lat, strict=True)]
    runs = [list(r) for r in plan.path.reverse_runs]
    return feature(
        "path",
        {"type": "LineString", "coordinates": line},
        planner=plan.given("planner"),
        **({"reverse_runs": runs} if runs else {}),
    )


def plan_feature_collection(plan: PlanDocument | Mapping[str, Any]) -> dict[str, Any]:
    """A FeatureCollection of field, obstacles, path, waypoints and weeds (lon, lat)."""
    plan = as_plan(plan)
    frame = _plan_frame(plan)
    features = [feature("field", _polygon(plan.field, frame))]
    for i, ob in enumerate(plan.obstacles):
        features.append(
            feature("obstacle", _polygon(ob, frame), name=ob.name or f"obstacle {i + 1}")
        )
    path = _path(plan, frame)
    if path is not None:
        features.append(path)
    for w in plan.waypoints:
        features.append(
            feature(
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
            feature(
                "weed",
                {"type": "Point", "coordinates": [float(weed.lon), float(weed.lat)]},
                id=weed.id,
                sigma=weed.given("sigma"),
                covered=weed.id not in unreachable,
                unreachable=unreachable.get(weed.id),
            )
        )
    return {"type": "FeatureCollection", "features": features}
