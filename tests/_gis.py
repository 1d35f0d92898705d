"""Small GIS files written by the tests themselves, with pyogrio (GDAL), as farm software would."""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pyogrio import raw
from pyproj import Transformer

DRIVERS = {".gpkg": "GPKG", ".shp": "ESRI Shapefile", ".kml": "LIBKML", ".kmz": "LIBKML"}


def write_layer(
    path: Path,
    geometries: Sequence[shapely.Geometry | None],
    fields: dict[str, Sequence[Any]] | None = None,
    *,
    crs: str | None = "EPSG:4326",
    layer: str | None = None,
    append: bool = False,
    geometry_type: str | None = None,
) -> Path:
    """One layer of ``geometries`` (in ``crs``) with attribute columns ``fields``."""
    fields = fields or {}
    geoms = np.empty(len(geometries), dtype=object)
    geoms[:] = [None if g is None else shapely.to_wkb(g) for g in geometries]
    columns = []
    for values in fields.values():
        if all(isinstance(v, str) or v is None for v in values):
            col = np.empty(len(values), dtype=object)
            col[:] = list(values)
        else:
            col = np.asarray(values)
        columns.append(col)
    kinds = {g.geom_type for g in geometries if g is not None}
    gtype = geometry_type or (kinds.pop() if len(kinds) == 1 else "Unknown")
    if any(g is not None and g.has_z for g in geometries) and not gtype.endswith(" Z"):
        gtype += " Z"
    raw.write(
        str(path),
        geoms,
        columns,
        list(fields),
        layer=layer,
        driver=DRIVERS[path.suffix.lower()],
        crs=crs,
        geometry_type=gtype,
        append=append,
    )
    return path


def zip_files(target: Path, files: Sequence[Path]) -> Path:
    """A zip holding ``files`` by their names (a zipped Shapefile)."""
    with zipfile.ZipFile(target, "w") as z:
        for f in files:
            z.write(f, f.name)
    return target


def shapefile_parts(shp: Path) -> list[Path]:
    return sorted(p for p in shp.parent.glob(shp.stem + ".*") if p.suffix != ".zip")


def project(lon: np.ndarray, lat: np.ndarray, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 lon/lat to ``EPSG:epsg`` x, y (pyproj, traditional GIS axis order)."""
    x, y = Transformer.from_crs(4326, epsg, always_xy=True).transform(lon, lat)
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float)


def unproject(x: np.ndarray, y: np.ndarray, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    lon, lat = Transformer.from_crs(epsg, 4326, always_xy=True).transform(x, y)
    return np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)


def points(x: Sequence[float], y: Sequence[float]) -> list[shapely.Geometry]:
    return list(shapely.points(np.column_stack([x, y])))


def write_csv(path: Path, ids: Sequence[str], lat, lon, sigma) -> Path:
    """The same weeds as a lat/lon CSV (floats written with repr: exact)."""
    lines = ["id,lat,lon,sigma"]
    lines += [
        f"{i},{float(a)!r},{float(b)!r},{float(s)!r}"
        for i, a, b, s in zip(ids, lat, lon, sigma, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path
