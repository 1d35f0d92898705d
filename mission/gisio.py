"""Survey points, field boundaries and keep-out polygons from Shapefile, GeoPackage and KML/KMZ.

Farm management systems and drone software export these, often in a projected CRS (UTM, a
national grid). GDAL (through pyogrio, whose wheels ship it) reads the file; pyproj takes its
coordinates from the file's CRS to WGS84 longitude/latitude, so the rest of the mission sees what
a lat/lon CSV of the same points would give. Errors name the file, the layer, the feature (its
0-based index and the fid GIS tools show) and the field, as the CSV/GeoJSON readers do; the
formats are described in ``docs/survey-format.md``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyogrio
import pyogrio.errors
import shapely
import shapely.errors
from pyogrio import raw
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from mission.errors import InputError
from mission.survey import ALIASES

#: File name endings read through GDAL; ``.zip`` is a zipped Shapefile.
GIS_SUFFIXES = (".shp", ".zip", ".gpkg", ".kml", ".kmz")
_KML_SUFFIXES = (".kml", ".kmz")
#: A coordinate this far (degrees) beyond its CRS's area of use means the file names the wrong
#: CRS; a little beyond is how fields near a zone edge are often kept.
AREA_MARGIN_DEG = 1.0
#: Default attribute names (compared case-insensitively): the CSV reader's column names.
ID_NAMES = ALIASES["id"]
SIGMA_NAMES = ALIASES["sigma"]
#: Where LIBKML puts a Placemark's XML ``id``, so that an ExtendedData ``id`` stays ``id``.
KML_ID_FIELD = "placemark_id"
_TYPE_IDS = {"Point": 0, "Polygon": 3, "MultiPolygon": 6}
_READ_ERRORS = (pyogrio.errors.DataSourceError, pyogrio.errors.DataLayerError, OSError)


def is_gis_path(path: str | Path) -> bool:
    """True for a file name this module reads (by extension, as ``mission plan`` chooses)."""
    return Path(path).suffix.lower() in GIS_SUFFIXES


@dataclass(frozen=True)
class GisLayer:
    """One layer's features, geometries in WGS84 lon/lat (2-D for polygons)."""

    source: str  # the file as given
    name: str  # the layer read
    crs: str  # the file's CRS (or --crs), as named
    fids: np.ndarray  # (N,) feature ids as GDAL reports them
    geometry: np.ndarray  # (N,) shapely geometries, lon/lat
    fields: dict[str, np.ndarray]  # attribute name -> (N,) values

    def __len__(self) -> int:
        return len(self.fids)

    def where(self, i: int) -> str:
        """Feature i in messages: ``layer 'weeds', feature 3 (fid 4)``."""
        return feature_label(self.name, self.fids, i)


def feature_label(layer: str, fids: np.ndarray, i: int) -> str:
    """How messages name feature i: its layer, 0-based index and fid (as QGIS shows it)."""
    return f"layer {layer!r}, feature {i} (fid {int(fids[i])})"


@dataclass(frozen=True)
class GisPoints:
    """Survey points of one layer, ready for the survey reader's checks."""

    layer: GisLayer
    lon: np.ndarray
    lat: np.ndarray
    height: np.ndarray  # ellipsoidal m (the Z of the file, transformed); NaN when 2-D or KML
    ids: list[str]
    id_name: str  # the attribute the ids came from ("" for positions)
    sigma: np.ndarray
    sigma_name: str  # the attribute sigma came from ("" when none)
    attributes: list[dict[str, Any]]


def read_points(
    path: str | Path,
    *,
    layer: str | None = None,
    id_field: str | None = None,
    sigma_field: str | None = None,
    crs: str | None = None,
) -> GisPoints:
    """Weed points of ``layer``: ids from ``id_field`` (default: an ``id`` attribute, else
    1, 2, … by feature), sigma from ``sigma_field`` (default: ``sigma``/``h_acc``/``accuracy``,
    else 0). ``crs`` is used when the file has none, and must agree with it when it has one."""
    src = _read(path, layer, "--layer", crs)
    if len(src.fids) == 0:
        raise InputError(f"no weeds: layer {src.name!r} has no features", file=src.source)
    _check_types(src.fids, src.geometry, src.source, src.name, ("Point",), "points")
    geoms = _geometry(src, points=True)
    coords = shapely.get_coordinates(geoms, include_z=True)
    lon, lat, height = coords[:, 0], coords[:, 1], coords[:, 2]
    gis = GisLayer(src.source, src.name, src.crs, src.fids, geoms, src.fields)
    id_name = _choose_field(gis, id_field, ID_NAMES, "--id-field", "id")
    kml_ids = gis.fields.get(KML_ID_FIELD)
    if not id_name and id_field is None and kml_ids is not None:
        if all(_plain(v) is not None for v in kml_ids):
            id_name = KML_ID_FIELD  # <Placemark id="…">, as GDAL writes an "id" attribute
    sigma_name = _choose_field(gis, sigma_field, SIGMA_NAMES, "--sigma-field", "sigma")
    n = len(gis)
    ids = (
        [_id_text(gis, i, id_name, v) for i, v in enumerate(gis.fields[id_name])]
        if id_name
        else [str(i + 1) for i in range(n)]
    )
    sigma = _numbers(gis, sigma_name) if sigma_name else np.zeros(n)
    others = [k for k in gis.fields if k not in (id_name, sigma_name, KML_ID_FIELD)]
    columns = {k: [_plain(v) for v in gis.fields[k]] for k in others}
    attributes = [{k: c[i] for k, c in columns.items() if c[i] is not None} for i in range(n)]
    return GisPoints(gis, lon, lat, height, ids, id_name, sigma, sigma_name, attributes)


def read_polygons(
    path: str | Path, *, layer: str | None = None, option: str = "--obstacles-layer"
) -> tuple[list[dict[str, Any]], list[str], str]:
    """GeoJSON-like Features (lon/lat Polygon or MultiPolygon, ``properties.name`` from a
    ``name`` attribute) of ``layer``, each feature's label for messages, and the layer's name;
    an empty layer gives no feature. The field and obstacle readers check the polygons as they
    check GeoJSON's."""
    src = _read(path, layer, option, None)
    _check_types(
        src.fids, src.geometry, src.source, src.name, ("Polygon", "MultiPolygon"), "polygons"
    )
    geoms = _geometry(src, points=False)
    gis = GisLayer(src.source, src.name, src.crs, src.fids, geoms, src.fields)
    name_field = next((k for k in gis.fields if k.lower() == "name"), None)
    features = []
    for i, geom in enumerate(geoms):
        props: dict[str, Any] = {}
        if name_field is not None:
            value = _plain(gis.fields[name_field][i])
            if value is not None and str(value).strip():
                props["name"] = str(value)
        features.append({"type": "Feature", "geometry": _geojson(geom), "properties": props})
    return features, [gis.where(i) for i in range(len(gis))], gis.name


# --- reading --------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Raw:
    source: str
    name: str
    crs: str
    fids: np.ndarray
    geometry: np.ndarray  # shapely, in the file's CRS (None for a feature without geometry)
    fields: dict[str, np.ndarray]
    transformer: Transformer
    area: tuple[float, float, float, float] | None
    kml: bool


@contextlib.contextmanager
def _kml_ids() -> Iterator[None]:
    """LIBKML names a Placemark's XML id ``id`` and renames an ExtendedData ``id`` to ``id2``;
    while reading, the XML id goes to ``placemark_id`` instead, so ``id`` is the user's."""
    old = pyogrio.get_gdal_config_option("LIBKML_ID_FIELD")
    pyogrio.set_gdal_config_options({"LIBKML_ID_FIELD": KML_ID_FIELD})
    try:
        yield
    finally:
        pyogrio.set_gdal_config_options({"LIBKML_ID_FIELD": old})


def _read(path: str | Path, layer: str | None, option: str, crs: str | None) -> _Raw:
    source = str(path)
    if not Path(path).is_file():
        reason = "no such file" if not Path(path).exists() else "not a regular file"
        raise InputError(f"cannot read: {reason}", file=source)
    kml = Path(path).suffix.lower() in _KML_SUFFIXES
    try:
        with _kml_ids():
            layers = [(str(n), str(t)) for n, t in pyogrio.list_layers(source)]
            name = _choose_layer(layers, layer, source, option)
            meta, fids, wkb, values = raw.read(source, layer=name, return_fids=True, force_2d=kml)
    except _READ_ERRORS as exc:
        raise InputError(
            f"cannot read as Shapefile, GeoPackage or KML/KMZ: {_gdal_message(exc)}", file=source
        ) from None
    file_crs = _file_crs(meta.get("crs"), crs, source, name)
    try:
        geometry = shapely.from_wkb(wkb) if wkb is not None else np.full(len(fids), None)
    except shapely.errors.GEOSException as exc:
        raise InputError(
            f"layer {name!r} holds an unreadable geometry: {exc}", file=source, column="geometry"
        ) from None
    fields = {str(k): np.asarray(v) for k, v in zip(meta["fields"], values, strict=True)}
    horizontal = file_crs.sub_crs_list[0] if file_crs.is_compound else file_crs
    if not (horizontal.is_geographic or horizontal.is_projected):
        raise InputError(
            f"layer {name!r}: CRS {_crs_name(file_crs)} is neither geographic nor projected",
            file=source,
            column="crs",
        )
    area = horizontal.area_of_use
    return _Raw(
        source=source,
        name=name,
        crs=_crs_name(file_crs),
        fids=np.asarray(fids, dtype=np.int64),
        geometry=np.asarray(geometry, dtype=object),
        fields=fields,
        transformer=Transformer.from_crs(horizontal, CRS.from_epsg(4326), always_xy=True),
        area=area.bounds if area is not None else None,
        kml=kml,
    )


def _gdal_message(exc: BaseException) -> str:
    text = str(exc).split("; It might help", 1)[0]
    return text or type(exc).__name__


def _choose_layer(
    layers: list[tuple[str, str]], layer: str | None, source: str, option: str
) -> str:
    listed = ", ".join(f"{n!r} ({t})" for n, t in layers) or "(none)"
    if layer is not None:
        if layer in (n for n, _ in layers):
            return layer
        raise InputError(f"no layer {layer!r} ({option}); the file's layers: {listed}", file=source)
    if not layers:
        raise InputError("the file has no layers", file=source)
    if len(layers) > 1:
        raise InputError(
            f"the file has {len(layers)} layers: {listed}; choose one with {option} NAME",
            file=source,
        )
    return layers[0][0]


def _file_crs(named: str | None, given: str | None, source: str, layer: str) -> CRS:
    """The file's CRS; ``given`` (``--crs``) stands in for a missing one and must agree."""
    user = None
    if given is not None:
        try:
            user = CRS.from_user_input(given)
        except CRSError as exc:
            raise InputError(f"unknown crs {given!r}: {exc}", file=source, column="crs") from None
    if named is None:
        if user is None:
            raise InputError(
                f"layer {layer!r} has no CRS (a Shapefile keeps it in its .prj file); "
                "give it with --crs EPSG:… or save the file with its CRS",
                file=source,
                column="crs",
            )
        return user
    try:
        crs = CRS.from_user_input(named)
    except CRSError as exc:
        raise InputError(
            f"layer {layer!r}: unreadable CRS {named!r:.80}: {exc}", file=source, column="crs"
        ) from None
    if user is not None and not crs.equals(user, ignore_axis_order=True):
        raise InputError(
            f"--crs {given!r} disagrees with layer {layer!r}'s CRS {_crs_name(crs)}; "
            "leave --crs out (the file's CRS is used) or fix the file",
            file=source,
            column="crs",
        )
    return crs


def _crs_name(crs: CRS) -> str:
    auth = crs.to_authority()
    return f"{auth[0]}:{auth[1]}" if auth else repr(crs.name)


def _check_types(
    fids: np.ndarray,
    geometry: np.ndarray,
    source: str,
    layer: str,
    allowed: tuple[str, ...],
    what: str,
) -> None:
    """Every feature has a non-empty geometry of an allowed type (a one-point MultiPoint
    counts as a Point, a GeometryCollection of polygons as a MultiPolygon)."""
    types = shapely.get_type_id(geometry)  # -1: no geometry
    ok = np.isin(types, [_TYPE_IDS[t] for t in allowed]) & ~shapely.is_empty(geometry)
    for i in map(int, np.flatnonzero(~ok)):  # these may still pass as _kind reads them
        geom = geometry[i]
        where = feature_label(layer, fids, i)
        if geom is None:
            raise InputError(f"{where} has no geometry", file=source, column="geometry")
        kind = _kind(geom)
        if kind not in allowed:
            raise InputError(
                f"{where} has geometry {geom.geom_type!r}; {what} expected "
                f"({' or '.join(allowed)})",
                file=source,
                column="geometry",
            )
        if geom.is_empty:
            raise InputError(f"{where} has an empty geometry", file=source, column="geometry")


def _kind(geom: shapely.Geometry) -> str:
    gtype = geom.geom_type
    if gtype == "MultiPoint" and len(geom.geoms) == 1:
        return "Point"
    if gtype == "GeometryCollection" and geom.geoms:
        if all(g.geom_type in ("Polygon", "MultiPolygon") for g in geom.geoms):
            return "MultiPolygon"
    return gtype


def _geometry(src: _Raw, *, points: bool) -> np.ndarray:
    """The geometries in WGS84 lon/lat, after the area-of-use and transform checks."""
    geoms = []
    for geom in src.geometry:
        if geom.geom_type == "MultiPoint":
            geom = geom.geoms[0]
        elif geom.geom_type == "GeometryCollection":
            parts = [p for g in geom.geoms for p in getattr(g, "geoms", [g])]
            geom = shapely.MultiPolygon(parts)
        geoms.append(geom)
    arr = np.empty(len(geoms), dtype=object)
    arr[:] = geoms
    coords, index = shapely.get_coordinates(arr, include_z=points, return_index=True)
    z = coords[:, 2] if points and not src.kml else np.full(len(coords), math.nan)
    lon, lat, alt = _transform(src, coords[:, 0], coords[:, 1], z)
    _check_transformed(src, index, coords, lon, lat)
    out = np.empty(len(arr), dtype=object)
    if points:
        out[:] = shapely.points(np.column_stack([lon, lat, alt]))
        return out
    moved = np.column_stack([lon, lat])
    out[:] = shapely.set_coordinates(shapely.force_2d(arr), moved)
    return out


def _transform(
    src: _Raw, x: np.ndarray, y: np.ndarray, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    known = np.isfinite(z)
    lon, lat, alt = src.transformer.transform(x, y, np.where(known, z, 0.0), errcheck=False)
    lon, lat, alt = (np.asarray(v, dtype=float) for v in (lon, lat, alt))
    return lon, lat, np.where(known, alt, math.nan)


def _check_transformed(
    src: _Raw, index: np.ndarray, coords: np.ndarray, lon: np.ndarray, lat: np.ndarray
) -> None:
    bad = np.flatnonzero(~(np.isfinite(lon) & np.isfinite(lat)))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{feature_label(src.name, src.fids, int(index[k]))}: x {coords[k, 0]:.10g}, "
            f"y {coords[k, 1]:.10g} cannot be taken from {src.crs} to WGS84 (is the layer's CRS "
            "right?)",
            file=src.source,
            column="geometry",
        )
    if src.area is None:
        return
    west, south, east, north = src.area
    m = AREA_MARGIN_DEG
    if west <= east:
        lon_out = np.maximum(west - lon, lon - east)
    else:  # an area across the antimeridian
        lon_out = np.minimum(np.mod(west - lon, 360.0), np.mod(lon - east, 360.0))
        lon_out = np.where((lon >= west) | (lon <= east), 0.0, lon_out)
    out = np.maximum(np.maximum(lon_out, np.maximum(south - lat, lat - north)), 0.0)
    far = np.flatnonzero(out > m)
    if far.size:
        k = int(far[0])
        raise InputError(
            f"{feature_label(src.name, src.fids, int(index[k]))}: x {coords[k, 0]:.10g}, "
            f"y {coords[k, 1]:.10g} in {src.crs} is lon {lon[k]:.6f}, lat {lat[k]:.6f}, "
            f"{out[k]:.1f}° outside the CRS's area of use (lon {west:g}..{east:g}, "
            f"lat {south:g}..{north:g}); the layer's CRS is probably not the one its coordinates "
            "were written in",
            file=src.source,
            column="geometry",
        )


def _geojson(geom: shapely.Geometry) -> dict[str, Any]:
    """A lon/lat Polygon or MultiPolygon as GeoJSON ``geometry`` (lists, 2-D)."""

    def rings(poly: shapely.Polygon) -> list:
        return [
            np.asarray(r.coords, dtype=float)[:, :2].tolist()
            for r in (poly.exterior, *poly.interiors)
        ]

    if geom.geom_type == "Polygon":
        return {"type": "Polygon", "coordinates": rings(geom)}
    return {"type": "MultiPolygon", "coordinates": [rings(p) for p in geom.geoms]}


# --- attributes -----------------------------------------------------------------------------


def _choose_field(
    gis: GisLayer, given: str | None, names: tuple[str, ...], option: str, what: str
) -> str:
    """The attribute holding ``what``: ``given`` (exact, else case-insensitive), else the one
    whose name is among ``names``; "" when there is none."""
    fields = list(gis.fields)
    if given is not None:
        if given in gis.fields:
            return given
        folded = [k for k in fields if k.lower() == given.lower()]
        if len(folded) == 1:
            return folded[0]
        raise InputError(
            f"layer {gis.name!r} has no attribute {given!r} ({option}); its attributes: "
            f"{', '.join(fields) or '(none)'}",
            file=gis.source,
            column=given,
        )
    found = [k for k in fields if k.strip().lower().replace(" ", "_").replace("-", "_") in names]
    if len(found) > 1:
        raise InputError(
            f"layer {gis.name!r}: attributes {found[0]!r} and {found[1]!r} both give {what}; "
            f"choose one with {option}",
            file=gis.source,
            column=found[1],
        )
    return found[0] if found else ""


def _plain(value: Any) -> Any:
    """A numpy attribute value as plain Python (None for null / NaN / NaT)."""
    if value is None:
        return None
    if isinstance(value, np.datetime64):
        return None if np.isnat(value) else str(value)
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _id_text(gis: GisLayer, i: int, field: str, value: Any) -> str:
    value = _plain(value)
    if isinstance(value, float) and value.is_integer():
        value = int(value)  # an integer field with nulls reads as float
    text = "" if value is None else str(value).strip()
    if not text:
        raise InputError(f"{gis.where(i)}: empty id", file=gis.source, column=field)
    return text


def _numbers(gis: GisLayer, field: str) -> np.ndarray:
    """A numeric attribute column (text columns, as KML's, parsed one by one)."""
    column = gis.fields[field]
    if column.dtype.kind in "fiu":
        values = column.astype(float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:  # null (NaN) or infinite: let the one-value check word the error
            _number(gis, int(bad[0]), field, column[bad[0]])
        return values
    return np.array([_number(gis, i, field, v) for i, v in enumerate(column)], dtype=float)


def _number(gis: GisLayer, i: int, field: str, value: Any) -> float:
    value = _plain(value)
    if value is None or (isinstance(value, str) and not value.strip()):
        raise InputError(
            f"{gis.where(i)}: no value (a number is required)", file=gis.source, column=field
        )
    if isinstance(value, bool):
        raise InputError(
            f"{gis.where(i)}: {value!r} is not a number", file=gis.source, column=field
        )
    if isinstance(value, int | float):
        number = float(value)
    else:
        text = str(value).strip()
        try:
            number = float(text)
        except ValueError:
            hint = " (use '.' as the decimal separator)" if "," in text else ""
            raise InputError(
                f"{gis.where(i)}: {text!r} is not a number{hint}", file=gis.source, column=field
            ) from None
    if not math.isfinite(number):
        raise InputError(
            f"{gis.where(i)}: {value!r} is not a finite number", file=gis.source, column=field
        )
    return number
