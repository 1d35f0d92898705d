"""Field boundary and keep-out obstacles: GeoJSON (WGS84 lon/lat) in, ENU shapely polygons out.

Shapefile, GeoPackage and KML/KMZ layers (by extension) are read by ``mission.gisio`` into the
same GeoJSON-like features, out of their own CRS, and checked here the same way.

Boundary files come from farm GIS tools and hand-drawn maps, so obstacles are repaired where
that is safe (self-intersections, overlaps) and rejected with the feature named where it is not.
Positions without a height are placed at the frame origin's height, the same reference the
survey's default origin uses, so 2-D boundaries and 3-D weed fixes share one horizontal frame.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import GeometryCollection, MultiPolygon, Polygon, box
from shapely.geometry.base import BaseGeometry
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from mission.errors import InputError
from mission.geo import EnuFrame
from mission.jsonio import parse_json
from mission.survey import MAX_HEIGHT_M, Survey, check_geojson_crs

#: A boundary vertex this far from the survey's origin is no part of the field being planned.
FAR_FROM_SURVEY_M = 50_000.0
#: Narrower than this on average (2 area / perimeter), a polygon is a line: it has no area.
MIN_WIDTH_M = 1e-3


def read_field(
    path: str | Path,
    frame: EnuFrame,
    warnings: list[str] | None = None,
    *,
    layer: str | None = None,
) -> Polygon:
    """The operational area: a Polygon, or a Feature / FeatureCollection holding exactly one
    (or a GIS file's ``layer`` holding one polygon feature).

    Notes on what was accepted but not as written (an unclosed ring) go to ``warnings``.
    """
    source = str(path)
    notes = warnings if warnings is not None else []
    gis = _gis_features(path, layer, "--field-layer")
    if gis is not None and len(gis[0]) != 1:
        raise InputError(
            f"a field boundary is one Polygon, but layer {gis[2]!r} has {len(gis[0])} features",
            file=source,
        )
    doc = {"type": "FeatureCollection", "features": gis[0]} if gis else _load_json(path)
    if isinstance(doc, dict):
        check_geojson_crs(doc, source)
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        features = _features(doc, source)
        if len(features) != 1:
            raise InputError(
                f"a field boundary is one Polygon, but the FeatureCollection has "
                f"{len(features)} features",
                file=source,
            )
        geom, where = _feature_geometry(features[0], 0, source), _label(gis, 0)
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        geom, where = _feature_geometry(doc, None, source), "the Feature"
    else:
        geom, where = doc, "the file"
    gtype = geom.get("type") if isinstance(geom, dict) else type(geom).__name__
    coords = geom.get("coordinates") if isinstance(geom, dict) else None
    if gtype == "MultiPolygon" and isinstance(coords, list) and len(coords) == 1:
        gtype, coords = "Polygon", coords[0]  # a one-part MultiPolygon is a Polygon
    if gtype != "Polygon":
        raise InputError(
            f"{where} has geometry {gtype!r}; the field boundary must be one Polygon",
            file=source,
            column="geometry",
        )
    poly = _polygon(coords, frame, source, where, notes)
    if not poly.is_valid:
        raise InputError(
            f"{where}: the field boundary is not a valid polygon ({explain_validity(poly)}); "
            "fix it in the source file (an automatic repair could change the area you drive)",
            file=source,
            column="geometry",
        )
    _check_area(poly, coords[0], source, where, "the field boundary")
    return orient(poly, 1.0)


def default_field(xy: np.ndarray, margin_m: float) -> Polygon:
    """Bounding box of the weeds grown by ``margin_m`` (room for the turns at the headland)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        raise InputError("cannot build a default field without any weed")
    if not math.isfinite(margin_m) or margin_m < 0:
        raise InputError(f"field.headland_margin_m must be >= 0, got {margin_m}")
    lo = xy.min(axis=0) - margin_m
    hi = xy.max(axis=0) + margin_m
    return box(lo[0], lo[1], hi[0], hi[1])


@dataclass(frozen=True)
class Obstacles:
    """Keep-out zones in ENU metres.

    ``polygons[k]`` came from the feature named ``names[k]`` (a MultiPolygon feature gives one
    entry per part, all with the feature's name). ``geometry`` is their union.
    """

    geometry: BaseGeometry
    polygons: tuple[Polygon, ...]
    names: tuple[str, ...]
    warnings: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.polygons)


def read_obstacles(
    path: str | Path,
    frame: EnuFrame,
    field: Polygon | None = None,
    *,
    layer: str | None = None,
) -> Obstacles:
    """Polygon / MultiPolygon features; an empty FeatureCollection (or GIS ``layer``) means no
    obstacles."""
    source = str(path)
    gis = _gis_features(path, layer, "--obstacles-layer")
    doc = {"type": "FeatureCollection", "features": gis[0]} if gis else _load_json(path)
    if isinstance(doc, dict):
        check_geojson_crs(doc, source)
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        features = _features(doc, source)
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        features = [doc]
    else:
        kind = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(
            f"expected a GeoJSON FeatureCollection of Polygons, got {kind!r}", file=source
        )

    polygons: list[Polygon] = []
    names: list[str] = []
    warnings: list[str] = []
    for i, feat in enumerate(features):
        geom = _feature_geometry(feat, i, source)
        given = _feature_name(feat)
        name = given if given is not None else f"obstacle {i + 1}"
        label = _label(gis, i) + (f" ({given!r})" if given is not None else "")
        gtype = geom.get("type")
        if gtype == "Polygon":
            parts = [geom.get("coordinates")]
        elif gtype == "MultiPolygon" and isinstance(geom.get("coordinates"), list):
            parts = geom["coordinates"]
        else:
            raise InputError(
                f"{label} has geometry {gtype!r}; obstacles must be Polygon or MultiPolygon",
                file=source,
                column="geometry",
            )
        if not parts:
            raise InputError(f"{label} has an empty geometry", file=source, column="geometry")
        first = len(polygons)
        for coords in parts:
            poly = _polygon(coords, frame, source, label, warnings)
            if not poly.is_valid:
                reason = explain_validity(poly)
                repaired = [
                    part
                    for part in _polygonal_parts(shapely.make_valid(poly))
                    if 2.0 * part.area / part.length >= MIN_WIDTH_M  # slivers of the repair
                ]
                if not repaired:
                    raise InputError(
                        f"{label} is not a valid polygon ({reason}) and has no area "
                        "left after repair",
                        file=source,
                        column="geometry",
                    )
                warnings.append(
                    f"{label} was invalid ({reason}): repaired with make_valid, "
                    f"{len(repaired)} polygon(s) kept"
                )
            else:
                _check_area(poly, coords[0], source, label, "the obstacle")
                repaired = [poly]
            for part in repaired:
                polygons.append(orient(part, 1.0))
                names.append(name)
        if field is not None:
            _field_warning(polygons[first:], field, label, warnings)

    warnings.extend(_overlap_warnings(polygons, names))
    geometry = shapely.union_all(polygons) if polygons else GeometryCollection()
    return Obstacles(
        geometry=geometry,
        polygons=tuple(polygons),
        names=tuple(names),
        warnings=tuple(warnings),
    )


def check_weeds_in_field(survey: Survey, field: Polygon, field_source: str) -> None:
    """Every weed must lie inside (or on) the field boundary; name the first that does not."""
    xy = np.asarray(survey.xy, dtype=float).reshape(-1, 2)
    inside = shapely.covers(field, shapely.points(xy)) if len(xy) else np.ones(0, bool)
    outside = np.flatnonzero(~inside)
    if outside.size == 0:
        return
    i = int(outside[0])
    location = {"line": survey.lines[i]} if survey.format == "csv" else {}
    prefix = "" if survey.format == "csv" else f"{survey.where(i)}: "
    distance = field.distance(shapely.Point(xy[i]))  # to the nearest ring, holes included
    raise InputError(
        f"{prefix}weed {survey.ids[i]!r} at x={xy[i, 0]:.2f} m, y={xy[i, 1]:.2f} m lies "
        f"{distance:.2f} m outside the field boundary {field_source} "
        f"({outside.size} of {len(xy)} weeds are outside)",
        file=survey.source,
        **location,
    )


def polygon_to_lonlat(poly: Polygon, frame: EnuFrame) -> list[list[list[float]]]:
    """GeoJSON Polygon ``coordinates``: exterior counter-clockwise first, then the holes."""
    poly = orient(poly, 1.0)  # RFC 7946: exterior CCW, holes CW
    rings = []
    for ring in (poly.exterior, *poly.interiors):
        xy = np.asarray(ring.coords, dtype=float)[:, :2]
        # The exact inverse of read_field's conversion (the 2-D plan frame, docs/geometry.md).
        lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
        rings.append([[float(a), float(b)] for a, b in zip(lon, lat, strict=True)])
    return rings


# --- helpers --------------------------------------------------------------------------------


def _gis_features(
    path: str | Path, layer: str | None, option: str
) -> tuple[list[dict], list[str], str] | None:
    """A GIS file's polygon features, their labels and the layer (``mission.gisio``); None for
    GeoJSON."""
    from mission.gisio import is_gis_path, read_polygons

    if is_gis_path(path):
        return read_polygons(path, layer=layer, option=option)
    if layer is not None:
        raise InputError(
            f"{option} applies to Shapefile, GeoPackage and KML/KMZ files only", file=str(path)
        )
    return None


def _label(gis: tuple[list[dict], list[str], str] | None, i: int) -> str:
    """Feature i in messages: ``features[i]`` (GeoJSON), else the GIS layer and feature."""
    return gis[1][i] if gis else f"features[{i}]"


def _load_json(path: str | Path) -> Any:
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", file=source) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not valid UTF-8 text (byte {exc.start})", file=source) from None
    return parse_json(text, source)


def _features(doc: dict, source: str) -> list:
    features = doc.get("features")
    if not isinstance(features, list):
        raise InputError("FeatureCollection has no 'features' array", file=source)
    return features


def _feature_geometry(feat: Any, i: int | None, source: str) -> dict:
    where = "the Feature" if i is None else f"features[{i}]"
    if not isinstance(feat, dict) or feat.get("type") != "Feature":
        raise InputError(f"{where} is not a GeoJSON Feature", file=source)
    check_geojson_crs(feat, source, where)
    geom = feat.get("geometry")
    if not isinstance(geom, dict):
        name = _feature_name(feat)
        label = where + (f" ({name!r})" if name is not None else "")
        raise InputError(f"{label} has no geometry", file=source, column="geometry")
    check_geojson_crs(geom, source, f"{where}.geometry")
    return geom


def _feature_name(feat: dict) -> str | None:
    """``properties.name``, else the feature ``id``, else None."""
    props = feat.get("properties") if isinstance(feat.get("properties"), dict) else {}
    name = props.get("name", feat.get("id"))
    return None if name is None else str(name)


def _polygon(coords: Any, frame: EnuFrame, source: str, where: str, notes: list[str]) -> Polygon:
    """GeoJSON Polygon coordinates (rings of [lon, lat(, alt)]) -> ENU Polygon."""
    if not isinstance(coords, list) or not coords:
        raise InputError(f"{where} has an empty polygon", file=source, column="coordinates")
    rings = [
        _ring(ring, frame, source, f"{where} ring {k}", notes) for k, ring in enumerate(coords)
    ]
    return Polygon(rings[0], rings[1:])


def _lonlat_plane(ring: list) -> Polygon:
    """The ring in the plane where GeoJSON draws its edges straight (RFC 7946: lon/lat as
    Cartesian), scaled to metres near the ring. Positions on one parallel have no area here,
    though the parallel's curve gives them some on the ENU tangent plane."""
    lon = np.array([p[0] for p in ring], dtype=float)
    lat = np.array([p[1] for p in ring], dtype=float)
    k_lat = math.pi / 180.0 * 6_371_000.0
    k_lon = k_lat * math.cos(math.radians(float(np.mean(lat))))
    return Polygon(np.column_stack([(lon - lon[0]) * k_lon, (lat - lat[0]) * k_lat]))


def _ring(ring: Any, frame: EnuFrame, source: str, where: str, notes: list[str]) -> np.ndarray:
    if not isinstance(ring, list) or any(
        not isinstance(p, list) or len(p) not in (2, 3) for p in ring
    ):
        raise InputError(
            f"{where}: positions must be [lon, lat] or [lon, lat, alt]",
            file=source,
            column="coordinates",
        )
    for p in ring:
        for v in p:
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise InputError(
                    f"{where}: {v!r} is not a finite number", file=source, column="coordinates"
                )
    lon = np.array([p[0] for p in ring], dtype=float)
    lat = np.array([p[1] for p in ring], dtype=float)
    alt = np.array([p[2] if len(p) == 3 else frame.origin.alt for p in ring], dtype=float)
    if np.any(np.abs(alt) > MAX_HEIGHT_M):
        raise InputError(
            f"{where}: a height beyond ±{MAX_HEIGHT_M:g} m is no place on the ground",
            file=source,
            column="coordinates",
        )
    if np.any(np.abs(lat) > 90) or np.any(np.abs(lon) > 180):
        raise InputError(
            f"{where}: longitude/latitude out of range (positions are [lon, lat])",
            file=source,
            column="coordinates",
        )
    # The plan frame is 2-D (docs/geometry.md): a vertex's height, if given, does not move it.
    x, y, _ = frame.to_enu(lat, lon)
    xy = np.column_stack([x, y])
    distinct = np.unique(np.round(xy, 6), axis=0)
    if len(distinct) < 3:
        raise InputError(
            f"{where} has fewer than 3 distinct positions", file=source, column="coordinates"
        )
    _check_axis_order(xy, lon, lat, frame, source, where)
    if ring[0][:2] != ring[-1][:2]:
        notes.append(
            f"{where} is not closed (RFC 7946: its first and last positions must be equal); "
            "read as closed"
        )
    return xy


def _check_axis_order(
    xy: np.ndarray, lon: np.ndarray, lat: np.ndarray, frame: EnuFrame, source: str, where: str
) -> None:
    """Refuse a ring written [lat, lon]: far from the survey as given, near it swapped.

    A legacy ``crs`` of EPSG:4326 invites this (that CRS's own axis order is lat, lon), but a
    GeoJSON position is [lon, lat] whatever the CRS; a swapped obstacle would land thousands of
    km away and silently stop keeping anything out.
    """
    near = float(np.min(np.hypot(xy[:, 0], xy[:, 1])))
    if near <= FAR_FROM_SURVEY_M or np.any(np.abs(lon) > 90):
        return
    sx, sy, _ = frame.to_enu(lon, lat, np.full_like(lat, frame.origin.alt))
    swapped = float(np.max(np.hypot(sx, sy)))
    if swapped > FAR_FROM_SURVEY_M:
        return
    raise InputError(
        f"{where}: its positions read as [lon, lat] lie {near / 1000:.0f} km from the survey, "
        f"but read as [lat, lon] within {swapped:.0f} m of it: the file gives latitude first. "
        "GeoJSON positions are [lon, lat] (RFC 7946), also under a crs of EPSG:4326; swap "
        "the first two numbers of every position",
        file=source,
        column="coordinates",
    )


def _check_area(poly: Polygon, exterior: list, source: str, where: str, what: str) -> None:
    """A valid polygon whose mean width (2 area / perimeter) is under MIN_WIDTH_M, in ENU or
    in the lon/lat plane its file draws it in, has no area: its positions lie on a line."""
    for shape in (poly, _lonlat_plane(exterior)):
        width = 2.0 * abs(shape.area) / shape.length if shape.length > 0 else 0.0
        if width < MIN_WIDTH_M:
            raise InputError(
                f"{where}: {what} has no area (its positions lie on a line, mean width "
                f"{width:.2g} m); draw a polygon around the area (a fence as a thin strip)",
                file=source,
                column="coordinates",
            )


def _polygonal_parts(geom: BaseGeometry) -> list[Polygon]:
    if isinstance(geom, Polygon):
        return [geom] if not geom.is_empty and geom.area > 0 else []
    if isinstance(geom, MultiPolygon | GeometryCollection):
        return [p for g in geom.geoms for p in _polygonal_parts(g)]
    return []  # lines and points: no area to keep out


def _field_warning(polys: list[Polygon], field: Polygon, label: str, out: list[str]) -> None:
    geom = shapely.union_all(polys)
    if not geom.intersects(field):
        out.append(f"{label} lies outside the field")
    elif not field.covers(geom):
        out.append(f"{label} extends beyond the field boundary")


def _overlap_warnings(polygons: list[Polygon], names: list[str]) -> list[str]:
    if len(polygons) < 2:
        return []
    tree = shapely.STRtree(polygons)
    a, b = tree.query(polygons, predicate="intersects")
    pairs = sorted({(int(i), int(j)) for i, j in zip(a, b, strict=True) if i < j})
    return [
        f"obstacles {names[i]!r} and {names[j]!r} overlap: merged"
        for i, j in pairs
        if polygons[i].intersection(polygons[j]).area > 0
    ]
