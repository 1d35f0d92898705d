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
from collections.abc import Mapping, Sequence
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
from planner.plandoc import PlanDocument, PlanPolygon, PlanWeed, Waypoint, as_plan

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


def plan_layers(plan: PlanDocument | Mapping[str, Any]) -> list[Layer]:
    """field, obstacles, path, waypoints, weeds, unreachable: the plan in WGS84 lon/lat."""
    plan = as_plan(plan)
    frame = EnuFrame(plan_origin(plan))
    layers = [Layer("field", "Polygon", [_lonlat_polygon(plan.field, frame)], {"name": ["field"]})]
    obstacles = plan.obstacles
    layers.append(
        Layer(
            "obstacles",
            "Polygon",
            [_lonlat_polygon(ob, frame) for ob in obstacles],
            {"name": [ob.name or f"obstacle {i + 1}" for i, ob in enumerate(obstacles)]},
        )
    )
    poses = plan.path.poses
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
                "planner": [str(plan.given("planner"))] * len(path),
                "reverse_runs": [len(plan.path.reverse_runs)] * len(path),
            },
        )
    )
    waypoints = plan.waypoints
    # An older plan may not number its waypoints: their order in the file is the sequence.
    seqs = [i if "seq" in w.omitted else int(w.seq) for i, w in enumerate(waypoints)]
    fields: dict[str, list[Any]] = {
        "name": [str(k) for k in seqs],
        "seq": seqs,
        "x": [float(w.x) for w in waypoints],
        "y": [float(w.y) for w in waypoints],
        "speed_mps": [float(w.speed_mps) for w in waypoints],
        "curved": [bool(w.curved) for w in waypoints],
    }
    if any("reverse" not in w.omitted for w in waypoints):
        fields["reverse"] = [bool(w.reverse) for w in waypoints]
    layers.append(Layer("waypoints", "Point", _points(waypoints), fields))
    weeds = plan.weeds
    # Ids as text, whatever the plan holds (an older plan may have integer ids): one column type.
    unreachable = {str(u.id): u for u in plan.unreachable}
    layers.append(
        Layer(
            "weeds",
            "Point",
            _points(weeds),
            {
                "name": [str(w.id) for w in weeds],
                "sigma": [float(w.sigma or 0.0) for w in weeds],
                "covered": [str(w.id) not in unreachable for w in weeds],
                "reason": [u.reason if (u := unreachable.get(str(w.id))) else None for w in weeds],
            },
        )
    )
    where = {str(w.id): w for w in weeds}
    lost = [u for u in unreachable.values() if str(u.id) in where]
    layers.append(
        Layer(
            "unreachable",
            "Point",
            _points([where[str(u.id)] for u in lost]),
            {
                "name": [str(u.id) for u in lost],
                "reason": [str(u.reason) for u in lost],
                "detail": [None if u.given("detail") is None else str(u.detail) for u in lost],
            },
        )
    )
    return layers


def render_gis(plan: PlanDocument | Mapping[str, Any], fmt: str) -> bytes:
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


def _points(entries: Sequence[PlanWeed | Waypoint]) -> list[shapely.Geometry]:
    return [shapely.Point(float(e.lon), float(e.lat)) for e in entries]


def _lonlat_polygon(entry: PlanPolygon, frame: EnuFrame) -> Polygon:
    rings = polygon_to_lonlat(Polygon(entry.enu, entry.holes_enu), frame)
    return Polygon(rings[0], rings[1:])
