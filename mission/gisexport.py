"""The plan as GIS layers: a GeoPackage for QGIS, KML for Google Earth (EPSG:4326).

One layer each for the field, the obstacles, the path, the waypoints, the weeds (with their
coverage) and the unreachable weeds (with the reason), written through pyogrio (GDAL). GDAL
writes to a named file and picks the format details by its name, so each export is rendered in a
private temporary directory and returned as bytes; the command writes those atomically like every
other output (``mission.atomic``). (No KMZ: GDAL's KMZ reader does not find the attributes of a
zipped multi-layer KML, so such an export could not be checked the way users would read it.)
Layers and attributes are listed in ``docs/survey-format.md``.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyogrio import raw
from shapely.geometry import Polygon

from mission.fieldio import polygon_to_lonlat
from mission.geo import EnuFrame
from mission.mission_items import plan_origin

#: ``mission export --format`` values written here.
GIS_FORMATS = ("gpkg", "kml")
_DRIVERS = {"gpkg": "GPKG", "kml": "LIBKML"}


@dataclass(frozen=True)
class Layer:
    """One output layer: geometries (lon/lat) and attribute columns of equal length."""

    name: str
    geometry_type: str
    geometries: list[shapely.Geometry]
    fields: dict[str, list[Any]]


def plan_layers(plan: dict[str, Any]) -> list[Layer]:
    """field, obstacles, path, waypoints, weeds, unreachable: the plan in WGS84 lon/lat."""
    frame = EnuFrame(plan_origin(plan))
    layers = [
        Layer("field", "Polygon", [_lonlat_polygon(plan["field"], frame)], {"name": ["field"]})
    ]
    obstacles = plan.get("obstacles", [])
    layers.append(
        Layer(
            "obstacles",
            "Polygon",
            [_lonlat_polygon(ob, frame) for ob in obstacles],
            {"name": [ob.get("name") or f"obstacle {i + 1}" for i, ob in enumerate(obstacles)]},
        )
    )
    poses = np.asarray((plan.get("path") or {}).get("poses") or [], dtype=float).reshape(-1, 3)
    path = []
    if len(poses) >= 2:
        lat, lon, _ = frame.to_geodetic(poses[:, 0], poses[:, 1])
        path = [shapely.LineString(np.column_stack([lon, lat]))]
    layers.append(
        Layer(
            "path",
            "LineString",
            path,
            {
                "name": ["path"] * len(path),
                "planner": [str(plan.get("planner"))] * len(path),
                "reverse_runs": [len((plan.get("path") or {}).get("reverse_runs") or [])]
                * len(path),
            },
        )
    )
    waypoints = plan["waypoints"]
    fields: dict[str, list[Any]] = {
        "name": [str(w.get("seq")) for w in waypoints],
        "seq": [int(w["seq"]) for w in waypoints],
        "x": [float(w["x"]) for w in waypoints],
        "y": [float(w["y"]) for w in waypoints],
        "speed_mps": [float(w["speed_mps"]) for w in waypoints],
        "curved": [bool(w.get("curved")) for w in waypoints],
    }
    if any("reverse" in w for w in waypoints):
        fields["reverse"] = [bool(w.get("reverse")) for w in waypoints]
    layers.append(Layer("waypoints", "Point", _points(waypoints), fields))
    weeds = plan.get("weeds", [])
    unreachable = {str(u.get("id")): u for u in plan.get("unreachable", [])}
    layers.append(
        Layer(
            "weeds",
            "Point",
            _points(weeds),
            {
                "name": [str(w.get("id")) for w in weeds],
                "sigma": [float(w.get("sigma") or 0.0) for w in weeds],
                "covered": [str(w.get("id")) not in unreachable for w in weeds],
                "reason": [(unreachable.get(str(w.get("id"))) or {}).get("reason") for w in weeds],
            },
        )
    )
    where = {str(w.get("id")): w for w in weeds}
    lost = [u for u in unreachable.values() if u.get("id") is not None and str(u["id"]) in where]
    layers.append(
        Layer(
            "unreachable",
            "Point",
            _points([where[str(u["id"])] for u in lost]),
            {
                "name": [str(u["id"]) for u in lost],
                "reason": [str(u.get("reason")) for u in lost],
                "detail": [None if u.get("detail") is None else str(u["detail"]) for u in lost],
            },
        )
    )
    return layers


def render_gis(plan: dict[str, Any], fmt: str) -> bytes:
    """The plan as the bytes of a GeoPackage (``gpkg``) or a KML file (``kml``)."""
    if fmt not in GIS_FORMATS:
        raise ValueError(f"unknown GIS export format {fmt!r}")
    with tempfile.TemporaryDirectory(prefix="mission-export-") as tmp:
        target = Path(tmp) / f"plan.{fmt}"
        for k, layer in enumerate(plan_layers(plan)):
            _write_layer(target, layer, _DRIVERS[fmt], append=k > 0)
        return target.read_bytes()


def _write_layer(target: Path, layer: Layer, driver: str, *, append: bool) -> None:
    geoms = np.empty(len(layer.geometries), dtype=object)
    geoms[:] = [shapely.to_wkb(g) for g in layer.geometries]
    names = list(layer.fields)
    columns = [_column(layer.fields[k]) for k in names]
    masks = [np.array([v is None for v in layer.fields[k]], dtype=bool) for k in names]
    raw.write(
        str(target),
        geoms,
        columns,
        names,
        field_mask=[m if m.any() else None for m in masks],
        layer=layer.name,
        driver=driver,
        crs="EPSG:4326",
        geometry_type=layer.geometry_type,
        append=append,
    )


def _column(values: list[Any]) -> np.ndarray:
    """A typed column (bool, int64, float64) when every value has that type, else text."""
    known = [v for v in values if v is not None]
    for kind, dtype in ((bool, bool), (int, np.int64), (float, np.float64)):
        if known and all(type(v) is kind for v in known):
            return np.array([kind() if v is None else v for v in values], dtype=dtype)
    out = np.empty(len(values), dtype=object)
    out[:] = [None if v is None else str(v) for v in values]
    return out


def _points(entries: list[dict[str, Any]]) -> list[shapely.Geometry]:
    return [shapely.Point(float(e["lon"]), float(e["lat"])) for e in entries]


def _lonlat_polygon(entry: dict[str, Any], frame: EnuFrame) -> Polygon:
    rings = polygon_to_lonlat(Polygon(entry["enu"], entry.get("holes_enu", [])), frame)
    return Polygon(rings[0], rings[1:])
