"""Read a GNSS weed survey (CSV, GeoJSON or a GIS file) into WGS84 and local ENU coordinates.

Every rejected value is reported with the file, the physical line (CSV; the header is line 1),
``features[i]`` (GeoJSON) or the layer and feature (Shapefile, GeoPackage, KML/KMZ, read by
``mission.gisio``), and the column, so a field technician can fix the file at once.
The input formats and the default origin are described in ``docs/survey-format.md``.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from mission.errors import InputError
from mission.geo import EnuFrame, Origin
from mission.jsonio import parse_json

# Canonical column -> accepted header names (compared case-insensitively, spaces/hyphens as "_").
ALIASES: dict[str, tuple[str, ...]] = {
    "lat": ("lat", "latitude"),
    "lon": ("lon", "lng", "long", "longitude"),
    "alt": ("alt", "altitude", "height"),
    "id": ("id",),
    "sigma": ("sigma", "h_acc", "hacc", "accuracy"),
    "x": ("x",),
    "y": ("y",),
    "z": ("z",),
    "easting": ("easting",),
    "northing": ("northing",),
}
#: No survey height lies further from the ellipsoid (m); beyond, the ENU conversion overflows.
MAX_HEIGHT_M = 100_000.0
#: Characters no weed id may hold: C0/C1 controls, NUL first (C strings, logs, terminals).
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f]")
_GEOJSON_EXTENSIONS = (".geojson", ".json")
_WGS84_NAMES = ("urn:ogc:def:crs:OGC:1.3:CRS84", "urn:ogc:def:crs:EPSG::4326", "EPSG:4326")


@dataclass(frozen=True)
class Survey:
    """Surveyed weeds, row i of every array describing the same weed.

    ``lines[i]`` is the 1-based physical line of weed i in a CSV file, or its index in the
    GeoJSON ``features`` array; :meth:`where` formats it for messages.
    """

    ids: tuple[str, ...]
    lines: tuple[int, ...]
    lat: np.ndarray  # (N,) WGS84 degrees
    lon: np.ndarray  # (N,) WGS84 degrees
    alt: np.ndarray  # (N,) ellipsoidal height, m (the origin's height when absent)
    sigma: np.ndarray  # (N,) 1-sigma horizontal uncertainty, m (0 when absent)
    xy: np.ndarray  # (N, 2) plan-frame metres around ``origin`` (docs/geometry.md)
    origin: Origin
    attributes: tuple[dict, ...]  # the other CSV columns / GeoJSON properties, per weed
    source: str  # the file read
    format: str = "csv"  # "csv" | "geojson" | "gis" (then ``lines`` holds the fids)
    layer: str = ""  # the layer read from a GIS file

    def __len__(self) -> int:
        return len(self.ids)

    def where(self, i: int) -> str:
        """Location of weed i in its file: ``"line 7"``, ``"features[3]"`` or
        ``"layer 'weeds', feature 3 (fid 4)"``."""
        if self.format == "gis":
            return f"layer {self.layer!r}, feature {i} (fid {self.lines[i]})"
        return f"features[{self.lines[i]}]" if self.format == "geojson" else f"line {self.lines[i]}"


def default_origin(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> Origin:
    """South-west corner of the weeds' lat/lon bounding box, at the weeds' median height.

    The corner keeps every local coordinate >= 0, as in the thesis's field (in the southern
    hemisphere it is nudged a few centimetres south to keep that true). Heights do not move
    x, y (the plan frame maps latitude/longitude on the origin's height surface,
    docs/geometry.md); the weeds' median height (0 when the survey has none; NaN entries,
    weeds without a height, are skipped) makes that surface the field's, so frame metres are
    ground metres. A box spanning the antimeridian is handled by taking the western edge on
    the shorter side.
    """
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    if lat.size == 0:
        raise InputError("cannot choose a default origin without any weed")
    west = float(lon.min())
    if float(lon.max()) - west > 180.0:
        # The weeds straddle +-180: measure longitudes eastwards from 0..360 instead.
        shifted = np.mod(lon, 360.0)
        west = float(shifted.min())
        if west > 180.0:
            west -= 360.0
    alt = np.broadcast_to(np.asarray(alt, dtype=float), lat.shape)
    known = alt[np.isfinite(alt)]
    height = float(np.median(known)) if known.size else 0.0
    corner = Origin(float(lat.min()), west, height)
    # South of the equator the parallels bow south of the corner's tangent plane, so weeds on
    # the corner's parallel get y ~ -d^2 tan|lat| / 2N (-8 cm at 1 km, 45 S); slide the origin
    # onto the lowest of them so that x, y >= 0 holds everywhere (to micrometres).
    frame = EnuFrame(corner)
    x, y, _ = frame.to_enu(lat, lon)
    dx, dy = min(0.0, float(x.min())), min(0.0, float(y.min()))
    if dx < 0.0 or dy < 0.0:
        la, lo, _ = frame.to_geodetic(dx, dy)
        corner = Origin(float(la), float(lo), height)
    return corner


def read_survey(
    path: str | Path,
    *,
    origin: Origin | None = None,
    crs: str | None = None,
    origin_alt_from_weeds: bool = False,
    layer: str | None = None,
    id_field: str | None = None,
    sigma_field: str | None = None,
) -> Survey:
    """Read a survey file; ``origin`` defaults to :func:`default_origin` of the weeds.

    ``origin_alt_from_weeds``: the origin was given without a height (``--origin LAT,LON``);
    a survey of lat/lon (or easting/northing) with heights then puts it at the weeds' median
    height, as :func:`default_origin` does, so frame metres are ground metres there
    (docs/geometry.md, "Metric").

    ``crs`` names the CRS of the coordinate columns when they are not WGS84 (``"EPSG:…"``):
    projected ``easting``/``northing`` need it; geographic ``lat``/``lon`` may use it too.

    A Shapefile, GeoPackage or KML/KMZ (by extension) is read through ``mission.gisio`` in its
    own CRS (``crs`` only for a file without one): ``layer``, ``id_field`` and ``sigma_field``
    choose what to read, and apply to these files only.
    """
    path = Path(path)
    source = str(path)
    from mission.gisio import is_gis_path

    if is_gis_path(path):
        rows, layer_name = _gis_rows(path, layer, id_field, sigma_field, crs)
        return _build(rows, source, "gis", origin, None, origin_alt_from_weeds, layer_name)
    for option, value in (
        ("--layer", layer),
        ("--id-field", id_field),
        ("--sigma-field", sigma_field),
    ):
        if value is not None:
            raise InputError(
                f"{option} applies to Shapefile, GeoPackage and KML/KMZ surveys only",
                file=source,
            )
    text = _read_text(path)
    if _is_geojson(path, text):
        if crs is not None and _crs_is_not_wgs84(crs, source):
            raise InputError(
                f"GeoJSON coordinates are WGS84 longitude/latitude (RFC 7946); crs {crs!r} "
                "does not apply",
                file=source,
            )
        rows = _geojson_rows(text, source)
        fmt = "geojson"
    else:
        rows = _csv_rows(text, source)
        fmt = "csv"
    return _build(rows, source, fmt, origin, crs, origin_alt_from_weeds)


# --- reading -------------------------------------------------------------------------------


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read survey: {exc.strerror or exc}", file=str(path)) from None
    encoding = "utf-16" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(
            f"not valid {encoding.removesuffix('-sig').upper()} text (byte {exc.start}); "
            "save the file as UTF-8",
            file=str(path),
            line=line,
        ) from None


def _is_geojson(path: Path, text: str) -> bool:
    suffix = path.suffix.lower()
    if suffix in _GEOJSON_EXTENSIONS:
        return True
    if suffix in (".csv", ".txt", ".tsv"):
        return False
    return text.lstrip().startswith("{")


def _crs_is_not_wgs84(crs: str, source: str) -> bool:
    return not _parse_crs(crs, source).equals(CRS.from_epsg(4326), ignore_axis_order=True)


def _parse_crs(crs: str, source: str) -> CRS:
    try:
        return CRS.from_user_input(crs)
    except CRSError as exc:
        raise InputError(f"unknown crs {crs!r}: {exc}", file=source, column="crs") from None


@dataclass
class _Rows:
    """Parsed but untransformed records, columns of python values."""

    kind: str  # "geographic" (lon/lat degrees), "projected" (easting/northing), "local" (x/y)
    ids: list[str]
    lines: list[int]
    c1: list[float]  # lon | easting | x
    c2: list[float]  # lat | northing | y
    height: list[float]  # alt (geographic/projected) or z (local); NaN (alt) / 0 (z) when absent
    sigma: list[float]
    attributes: list[dict[str, Any]]
    c1_name: str  # column names as written, for messages
    c2_name: str
    sigma_name: str = "sigma"
    id_name: str = "id"


def _csv_rows(text: str, source: str) -> _Rows:
    first = next((ln for ln in text.splitlines() if ln.strip()), "")
    delimiter = max((",", ";", "\t"), key=first.count)
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter, strict=True)
    header: list[str] | None = None
    header_line = 0
    records: list[tuple[int, list[str]]] = []
    last = 0
    try:
        for row in reader:
            line, last = last + 1, reader.line_num  # first physical line of this record
            if not any(cell.strip() for cell in row):
                continue  # blank line
            if header is None:
                header, header_line = row, line
            else:
                records.append((line, row))
    except csv.Error as exc:
        raise InputError(f"malformed CSV: {exc}", file=source, line=reader.line_num) from None
    if header is None:
        raise InputError("empty file: expected a header line and one row per weed", file=source)
    columns = _map_header(header, source, header_line)
    if not records:
        raise InputError("no weeds: the file has a header but no data rows", file=source)

    if "lat" in columns or "lon" in columns:
        kind, k1, k2, kh = "geographic", "lon", "lat", "alt"
    elif "easting" in columns or "northing" in columns:
        kind, k1, k2, kh = "projected", "easting", "northing", "alt"
    elif "x" in columns or "y" in columns:
        kind, k1, k2, kh = "local", "x", "y", "z"
    else:
        kind, k1, k2, kh = "geographic", "lon", "lat", "alt"
    missing = [k for k in (k2, k1) if k not in columns]
    if missing:
        raise InputError(_missing_message(missing, header), file=source, line=header_line)

    used = {columns[k] for k in (k1, k2, kh, "sigma", "id") if k in columns}

    def name(key: str) -> str:
        return header[columns[key]].strip() if key in columns else key

    rows = _Rows(kind, [], [], [], [], [], [], [], name(k1), name(k2), name("sigma"), name("id"))
    for line, row in records:
        if len(row) != len(header):
            raise InputError(
                f"{len(row)} fields but the header has {len(header)} (delimiter {delimiter!r})",
                file=source,
                line=line,
            )

        def number(key: str, row: list[str] = row, line: int = line) -> float:
            return _number(row[columns[key]], source, line, name(key))

        rows.lines.append(line)
        rows.c1.append(number(k1))
        rows.c2.append(number(k2))
        rows.height.append(number(kh) if kh in columns else (0.0 if kind == "local" else math.nan))
        rows.sigma.append(number("sigma") if "sigma" in columns else 0.0)
        if "id" in columns:
            weed_id = row[columns["id"]].strip()
            if not weed_id:
                raise InputError("empty id", file=source, line=line, column=name("id"))
        else:
            weed_id = str(len(rows.ids) + 1)
        rows.ids.append(weed_id)
        rows.attributes.append(
            {
                header[j].strip(): row[j]
                for j in range(len(header))
                if j not in used and header[j].strip()
            }
        )
    return rows


def _map_header(header: list[str], source: str, line: int) -> dict[str, int]:
    """Canonical column -> index; rejects a column given twice (under any alias)."""
    lookup = {alias: key for key, aliases in ALIASES.items() for alias in aliases}
    columns: dict[str, int] = {}
    seen: dict[str, int] = {}
    for j, name in enumerate(header):
        norm = _norm(name)
        if not norm:
            continue
        if norm in seen:
            raise InputError(
                f"column {name.strip()!r} appears twice",
                file=source,
                line=line,
                column=name.strip(),
            )
        seen[norm] = j
        key = lookup.get(norm)
        if key is None:
            continue
        if key in columns:
            raise InputError(
                f"columns {header[columns[key]].strip()!r} and {name.strip()!r} both give {key}; "
                "keep one",
                file=source,
                line=line,
                column=name.strip(),
            )
        columns[key] = j
    return columns


def _missing_message(missing: list[str], header: list[str]) -> str:
    parts = []
    known = [a for aliases in ALIASES.values() for a in aliases]
    for key in missing:
        parts.append(f"'{key}' (accepted names: {', '.join(ALIASES[key])})")
    msg = "missing required column " + " and ".join(parts)
    msg += (
        "; coordinates are lat+lon (WGS84 degrees), easting+northing (with a crs) "
        "or x+y (local metres, with an origin)"
    )
    found = [h.strip() for h in header if h.strip()]
    msg += f"; found columns: {', '.join(found) if found else '(none)'}"
    hints = {
        h: difflib.get_close_matches(_norm(h), known, n=1, cutoff=0.6)
        for h in found
        if _norm(h) not in known
    }
    hints = {h: m[0] for h, m in hints.items() if m}
    if hints:
        msg += "; did you mean " + ", ".join(f"{m!r} for {h!r}" for h, m in hints.items()) + "?"
    return msg


def _norm(name: str) -> str:
    return name.strip().lower().replace(" ", "_").replace("-", "_")


def _number(cell: str, source: str, line: int, column: str) -> float:
    text = cell.strip()
    if not text:
        raise InputError(
            "empty value (a number is required)", file=source, line=line, column=column
        )
    try:
        value = float(text)
    except ValueError:
        hint = " (use '.' as the decimal separator)" if "," in text else ""
        raise InputError(
            f"{text!r} is not a number{hint}", file=source, line=line, column=column
        ) from None
    if "_" in text or not math.isfinite(value):
        raise InputError(f"{text!r} is not a finite number", file=source, line=line, column=column)
    return value


def _gis_rows(
    path: Path, layer: str | None, id_field: str | None, sigma_field: str | None, crs: str | None
) -> tuple[_Rows, str]:
    """A GIS layer's points as lon/lat rows (gisio has taken them out of the file's CRS)."""
    from mission.gisio import read_points

    pts = read_points(path, layer=layer, id_field=id_field, sigma_field=sigma_field, crs=crs)
    rows = _Rows(
        "geographic",
        list(pts.ids),
        [int(f) for f in pts.layer.fids],
        pts.lon.tolist(),
        pts.lat.tolist(),
        pts.height.tolist(),
        pts.sigma.tolist(),
        list(pts.attributes),
        "geometry",
        "geometry",
        pts.sigma_name or "sigma",
        pts.id_name or "id",
    )
    return rows, pts.layer.name


def _geojson_rows(text: str, source: str) -> _Rows:
    doc = parse_json(text, source)
    if isinstance(doc, dict) and doc.get("type") == "Feature":
        features = [doc]
    elif isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list):
            raise InputError("FeatureCollection has no 'features' array", file=source)
    else:
        kind = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(
            f"expected a GeoJSON FeatureCollection of Points, got {kind!r}", file=source
        )
    check_geojson_crs(doc, source)
    if not features:
        raise InputError("no weeds: the FeatureCollection has no features", file=source)

    rows = _Rows(
        "geographic",
        [],
        [],
        [],
        [],
        [],
        [],
        [],
        "coordinates[0]",
        "coordinates[1]",
        "properties.sigma",
        "properties.id",
    )
    for i, feat in enumerate(features):
        where = f"features[{i}]"
        if not isinstance(feat, dict) or feat.get("type") != "Feature":
            raise InputError(f"{where} is not a GeoJSON Feature", file=source)
        check_geojson_crs(feat, source, where)
        geom = feat.get("geometry")
        if isinstance(geom, dict):
            check_geojson_crs(geom, source, f"{where}.geometry")
        gtype = geom.get("type") if isinstance(geom, dict) else None
        if gtype != "Point":
            raise InputError(
                f"{where} has geometry {gtype!r}; each weed must be a Point",
                file=source,
                column="geometry",
            )
        coords = geom.get("coordinates")
        if not isinstance(coords, list) or len(coords) not in (2, 3):
            raise InputError(
                f"{where}: Point coordinates must be [lon, lat] or [lon, lat, alt]",
                file=source,
                column="coordinates",
            )
        for j, value in enumerate(coords):
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise InputError(
                    f"{where}: {value!r} is not a finite number",
                    file=source,
                    column=f"coordinates[{j}]",
                )
        props = feat.get("properties") or {}
        if not isinstance(props, dict):
            raise InputError(
                f"{where}: properties must be an object", file=source, column="properties"
            )
        rows.lines.append(i)
        rows.c1.append(float(coords[0]))
        rows.c2.append(float(coords[1]))
        rows.height.append(float(coords[2]) if len(coords) == 3 else math.nan)
        rows.sigma.append(_geojson_sigma(props, source, where))
        weed_id = props.get("id", feat.get("id"))
        rows.ids.append(str(i + 1) if weed_id is None else str(weed_id))
        rows.attributes.append(dict(props))
    return rows


def check_geojson_crs(obj: dict, source: str, where: str | None = None) -> str | None:
    """Old (2008) GeoJSON may name a CRS on the document, a feature or a geometry; accept only
    WGS84 (EPSG:4326, CRS84 and their URNs, as pyproj reads them), whose positions GeoJSON
    writes as [lon, lat] whatever the CRS's own axis order. Returns the name, or None.

    Any other CRS is refused (coordinates must be WGS84 lon/lat, RFC 7946) rather than guessed.
    """
    crs = obj.get("crs")
    if crs is None:
        return None
    props = crs.get("properties") if isinstance(crs, dict) else None
    name = props.get("name") if isinstance(props, dict) else None
    prefix = f"{where}: " if where else ""
    if not isinstance(name, str) or crs.get("type") != "name":
        raise InputError(
            f"{prefix}GeoJSON crs {crs!r:.80} is not supported: give none (RFC 7946: WGS84 "
            'lon/lat) or {"type": "name", "properties": {"name": "EPSG:4326"}}',
            file=source,
            column="crs",
        )
    if name not in _WGS84_NAMES and not _is_wgs84_name(name):
        raise InputError(
            f"{prefix}GeoJSON crs {name!r} is not supported: coordinates must be WGS84 lon/lat "
            "(RFC 7946); reproject the file to EPSG:4326",
            file=source,
            column="crs",
        )
    return name


def _is_wgs84_name(name: str) -> bool:
    try:
        crs = CRS.from_user_input(name)
    except CRSError:
        return False
    return crs.equals(CRS.from_epsg(4326), ignore_axis_order=True)


def _geojson_sigma(props: dict, source: str, where: str) -> float:
    found = [(k, v) for k, v in props.items() if _norm(str(k)) in ALIASES["sigma"]]
    if not found:
        return 0.0
    if len(found) > 1:
        raise InputError(
            f"{where}: properties {', '.join(k for k, _ in found)} both give sigma",
            file=source,
            column=f"properties.{found[1][0]}",
        )
    key, value = found[0]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(
            f"{where}: {value!r} is not a finite number", file=source, column=f"properties.{key}"
        )
    return float(value)


# --- transforming and validating ------------------------------------------------------------


def _build(
    rows: _Rows,
    source: str,
    fmt: str,
    origin: Origin | None,
    crs: str | None,
    origin_alt_from_weeds: bool = False,
    layer: str = "",
) -> Survey:
    c1 = np.array(rows.c1, dtype=float)
    c2 = np.array(rows.c2, dtype=float)
    height = np.array(rows.height, dtype=float)
    sigma = np.array(rows.sigma, dtype=float)

    def where(i: int) -> dict[str, Any]:
        if fmt in ("geojson", "gis"):
            return {"file": source}
        return {"file": source, "line": rows.lines[i]}

    def place(i: int) -> str:
        if fmt == "gis":
            return f"layer {layer!r}, feature {i} (fid {rows.lines[i]})"
        return f"features[{rows.lines[i]}]" if fmt == "geojson" else f"line {rows.lines[i]}"

    def prefix(i: int) -> str:
        return "" if fmt == "csv" else f"{place(i)}: "

    bad = np.flatnonzero(sigma < 0)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{prefix(i)}sigma {sigma[i]:g} m is negative", column=rows.sigma_name, **where(i)
        )

    xy_local: np.ndarray | None = None
    if rows.kind == "local":
        if crs is not None:
            raise InputError("crs does not apply to local x/y metres", file=source, column="crs")
        if origin is None:
            raise InputError(
                "local x/y coordinates need an origin (LAT,LON[,ALT]) to place them on the earth",
                file=source,
                column=rows.c1_name,
            )
        xy_local = np.column_stack([c1, c2])
        lat, lon, _ = EnuFrame(origin).to_geodetic(c1, c2)  # the 2-D plan frame
        alt = origin.alt + height
    elif rows.kind == "projected" or crs is not None:
        if crs is None:
            raise InputError(
                f"{rows.c1_name}/{rows.c2_name} are projected coordinates: give their crs "
                "(e.g. EPSG:32632)",
                file=source,
                column=rows.c1_name,
            )
        src = _parse_crs(crs, source)
        if rows.kind == "geographic" and not src.is_geographic:
            raise InputError(
                f"crs {crs!r} is projected but the columns are lat/lon", file=source, column="crs"
            )
        if rows.kind == "projected" and not src.is_projected:
            raise InputError(
                f"crs {crs!r} is not projected but the columns are easting/northing",
                file=source,
                column="crs",
            )
        transformer = Transformer.from_crs(src, CRS.from_epsg(4326), always_xy=True)
        known = np.where(np.isfinite(height), height, 0.0)
        lon, lat, alt = (np.asarray(v, dtype=float) for v in transformer.transform(c1, c2, known))
        alt = np.where(np.isfinite(height), alt, math.nan)
    else:
        lat, lon, alt = c2, c1, height

    height_col = {"geojson": "coordinates[2]", "gis": "geometry"}.get(
        fmt, "z" if rows.kind == "local" else "alt"
    )
    for values, name, lo, hi, col, may_be_absent in (
        (lat, "latitude", -90.0, 90.0, rows.c2_name, False),
        (lon, "longitude", -180.0, 180.0, rows.c1_name, False),
        # NaN: no height given (the origin's height is used below)
        (alt, "height (m)", -MAX_HEIGHT_M, MAX_HEIGHT_M, height_col, True),
    ):
        absent = np.isnan(values) if may_be_absent else np.zeros(values.shape, dtype=bool)
        bad = np.flatnonzero(~absent & (~np.isfinite(values) | (values < lo) | (values > hi)))
        if bad.size:
            i = int(bad[0])
            given = (
                f" (from {rows.c1_name} {c1[i]}, {rows.c2_name} {c2[i]})"
                if rows.kind != "geographic" or crs is not None
                else ""
            )
            raise InputError(
                f"{prefix(i)}{name} {values[i]} is outside [{lo:g}, {hi:g}]{given}",
                column=col,
                **where(i),
            )

    for i, weed_id in enumerate(rows.ids):
        bad_char = _CONTROL.search(weed_id)
        if bad_char:
            raise InputError(
                f"{prefix(i)}id {weed_id!r} contains the control character "
                f"{bad_char.group()!r}; ids are printed, logged and sent to the tool",
                column=rows.id_name,
                **where(i),
            )
    first_seen: dict[str, int] = {}
    for i, weed_id in enumerate(rows.ids):
        if weed_id in first_seen:
            other = place(first_seen[weed_id])
            raise InputError(
                f"{prefix(i)}duplicate id {weed_id!r} (first on {other})",
                column=rows.id_name,
                **where(i),
            )
        first_seen[weed_id] = i

    if origin is None:
        origin = default_origin(lat, lon, alt)
    elif origin_alt_from_weeds and xy_local is None:
        known = alt[np.isfinite(alt)]
        if known.size:
            origin = Origin(origin.lat, origin.lon, float(np.median(known)))
    # A point without a height lies at the origin's height (as geodesy.TopocentricFrame
    # says). The plan frame is 2-D: x, y come from latitude/longitude alone, on the origin's
    # height surface, so a weed's height never moves it sideways (docs/geometry.md).
    alt = np.where(np.isfinite(alt), alt, origin.alt)
    if xy_local is None:
        x, y, _ = EnuFrame(origin).to_enu(lat, lon)
        xy_local = np.column_stack([x, y])

    arrays = [np.ascontiguousarray(a, dtype=float) for a in (lat, lon, alt, sigma, xy_local)]
    for a in arrays:
        a.setflags(write=False)  # a frozen Survey should not change under its users
    return Survey(
        ids=tuple(rows.ids),
        lines=tuple(rows.lines),
        lat=arrays[0],
        lon=arrays[1],
        alt=arrays[2],
        sigma=arrays[3],
        xy=arrays[4],
        origin=origin,
        attributes=tuple(rows.attributes),
        source=source,
        format=fmt,
        layer=layer,
    )
