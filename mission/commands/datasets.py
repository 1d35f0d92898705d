"""`mission datasets DIR`: write the thesis benchmark datasets as WGS84 files.

The points come from :mod:`planner.datasets` (frozen generator, ENU metres); here they are
placed on the globe around ``--origin`` (the ENU origin is the field's south-west corner) and
written as ``id,lat,lon`` CSV and GeoJSON that ``mission plan`` reads. Each file's SHA-256 is
printed in ``sha256sum`` format and collected in ``DIR/SHA256SUMS``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

if TYPE_CHECKING:
    from mission.geo import EnuFrame

# Arbitrary reference point in Zagreb (the thesis's university); the data are synthetic, so
# the origin only decides where on the map they appear. Pass --origin for a real field.
DEFAULT_ORIGIN = "45.8150,15.9819"
_DEG_DECIMALS = 9  # 1e-9 degree is about 0.1 mm


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "datasets",
        help="write the thesis benchmark datasets (CSV + GeoJSON)",
        description="Write the 24 obstacle-free thesis datasets (thesis_<N>_case<C>.csv, "
        "id,lat,lon) and field.geojson, and with --obstacles the obstacle scenario "
        "(obstacle_weeds.csv, obstacle_area.geojson, obstacle_set<K>.geojson). "
        "See docs/datasets.md.",
    )
    p.add_argument("directory", metavar="DIR", help="output directory (created if missing)")
    p.add_argument(
        "--origin",
        default=DEFAULT_ORIGIN,
        help=f"WGS84 position LAT,LON[,ALT] of the ENU origin, the field's south-west "
        f"corner (default: {DEFAULT_ORIGIN}, Zagreb)",
    )
    p.add_argument(
        "--obstacles",
        action="store_true",
        help="also write the five obstacle sets of thesis chapter 7",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mission.geo import EnuFrame, Origin
    from planner import datasets
    from planner.params import FieldParams

    frame = EnuFrame(Origin.parse(args.origin))
    out = Path(args.directory)
    files: dict[str, str] = {}
    for n in datasets.SIZES:
        for case in datasets.CASES:
            files[f"thesis_{n}_case{case}.csv"] = weeds_csv(frame, datasets.generate(n, case))
    field = datasets.thesis_field(FieldParams().headland_margin_m)
    files["field.geojson"] = polygons_geojson(frame, [field], [{"kind": "field"}])
    if args.obstacles:
        files["obstacle_weeds.csv"] = weeds_csv(frame, datasets.obstacle_weeds())
        files["obstacle_area.geojson"] = polygons_geojson(
            frame, [datasets.OBSTACLE_AREA], [{"kind": "field"}]
        )
        for set_id, polygons in datasets.obstacle_sets().items():
            props = [
                {"kind": "obstacle", "set": set_id, "index": i + 1} for i in range(len(polygons))
            ]
            files[f"obstacle_set{set_id}.geojson"] = polygons_geojson(frame, polygons, props)

    # All files or none: a failure half-way must not leave a directory whose SHA256SUMS lies.
    from mission.atomic import write_files

    blobs = {name: text.encode("utf-8") for name, text in files.items()}  # no newline translation
    sums = [f"{hashlib.sha256(data).hexdigest()}  {name}\n" for name, data in blobs.items()]
    blobs["SHA256SUMS"] = "".join(sums).encode("utf-8")
    write_files([(out / name, data) for name, data in blobs.items()])
    print("".join(sums), end="")
    return 0


def weeds_csv(frame: EnuFrame, xy: np.ndarray) -> str:
    """``id,lat,lon`` rows, ids "1".."N" in the generator's order."""
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    rows = [
        f"{i + 1},{la:.{_DEG_DECIMALS}f},{lo:.{_DEG_DECIMALS}f}\n"
        for i, (la, lo) in enumerate(zip(lat, lon, strict=True))
    ]
    return "id,lat,lon\n" + "".join(rows)


def polygons_geojson(frame: EnuFrame, polygons: list[Polygon], properties: list[dict]) -> str:
    """A FeatureCollection of WGS84 Polygons, exterior rings counter-clockwise (RFC 7946)."""
    features = []
    for poly, props in zip(polygons, properties, strict=True):
        poly = orient(poly, 1.0)
        rings = [_ring(frame, poly.exterior.coords)]
        rings += [_ring(frame, hole.coords) for hole in poly.interiors]
        features.append(
            {
                "type": "Feature",
                "properties": props,
                "geometry": {"type": "Polygon", "coordinates": rings},
            }
        )
    body = ",\n".join(json.dumps(f) for f in features)  # one feature per line
    return '{"type": "FeatureCollection", "features": [\n' + body + "\n]}\n"


def _ring(frame: EnuFrame, coords: Iterable) -> list[list[float]]:
    xy = np.asarray(coords, dtype=float)
    lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    return [
        [round(float(lo), _DEG_DECIMALS), round(float(la), _DEG_DECIMALS)]
        for la, lo in zip(lat, lon, strict=True)
    ]
