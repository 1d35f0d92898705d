"""`mission export --format gpkg|kml`, read back with pyogrio (GDAL), as QGIS and Google
Earth would read them; and the round trip GeoPackage survey -> plan -> GeoPackage export."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pyogrio
import pytest
import shapely
from _gis import points, project, write_layer
from _plans import path_poses
from pyogrio import raw
from shapely.geometry import Polygon

from mission.cli import main as mission

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "pasture"
LAYERS = ["field", "obstacles", "path", "waypoints", "weeds", "unreachable"]


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> tuple[Path, dict]:
    """The example pasture's survey as UTM 33N points in a GeoPackage, planned around its
    obstacles (one weed lies inside one: an unreachable weed with a reason)."""
    tmp = tmp_path_factory.mktemp("gisplan")
    with (EXAMPLE / "survey.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    lat = np.array([float(r["lat"]) for r in rows])
    lon = np.array([float(r["lon"]) for r in rows])
    x, y = project(lon, lat, 32633)
    survey = write_layer(
        tmp / "survey.gpkg",
        points(x, y),
        {"id": [r["id"] for r in rows], "sigma": [float(r["sigma"]) for r in rows]},
        crs="EPSG:32633",
        layer="weeds",
    )
    out = tmp / "plan.json"
    code = mission(
        [
            "plan",
            str(survey),
            "--field",
            str(EXAMPLE / "field.geojson"),
            "--obstacles",
            str(EXAMPLE / "obstacles.geojson"),
            # R008 (sigma 0.2) stays an unreachable weed, not an area target (test_areas.py)
            "--set",
            "robot.area_confidence=0",
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 0
    return out, json.loads(out.read_text())


def read_layer(path: Path, layer: str):
    meta, _, wkb, values = raw.read(str(path), layer=layer)
    geoms = shapely.from_wkb(wkb) if wkb is not None else np.array([])
    return geoms, dict(zip(meta["fields"], values, strict=True)), meta


def export(plan_file: Path, fmt: str, out: Path) -> Path:
    assert mission(["export", "--plan", str(plan_file), "--format", fmt, "-o", str(out)]) == 0
    return out


def test_geopackage_round_trip_keeps_the_waypoints(planned, tmp_path):
    plan_file, plan = planned
    gpkg = export(plan_file, "gpkg", tmp_path / "plan.gpkg")
    assert pyogrio.list_layers(gpkg)[:, 0].tolist() == LAYERS
    geoms, fields, meta = read_layer(gpkg, "waypoints")
    assert meta["crs"] == "EPSG:4326" and meta["geometry_type"] == "Point"
    wps = plan["waypoints"]
    assert len(geoms) == len(wps)
    lonlat = shapely.get_coordinates(geoms)
    np.testing.assert_allclose(lonlat[:, 1], [w["lat"] for w in wps], rtol=0, atol=1e-9)
    np.testing.assert_allclose(lonlat[:, 0], [w["lon"] for w in wps], rtol=0, atol=1e-9)
    assert fields["seq"].tolist() == [w["seq"] for w in wps]
    assert fields["speed_mps"].tolist() == [w["speed_mps"] for w in wps]
    assert fields["curved"].tolist() == [w["curved"] for w in wps]
    np.testing.assert_allclose(fields["x"], [w["x"] for w in wps], rtol=0, atol=1e-12)


def test_geopackage_unreachable_weeds_and_obstacles(planned, tmp_path):
    plan_file, plan = planned
    gpkg = export(plan_file, "gpkg", tmp_path / "plan.gpkg")
    assert plan["unreachable"], "the fixture should have an unreachable weed"
    geoms, fields, _ = read_layer(gpkg, "unreachable")
    weeds = {w["id"]: w for w in plan["weeds"]}
    assert fields["name"].tolist() == [u["id"] for u in plan["unreachable"]]
    assert fields["reason"].tolist() == [u["reason"] for u in plan["unreachable"]]
    for g, u in zip(geoms, plan["unreachable"], strict=True):
        assert g.x == pytest.approx(weeds[u["id"]]["lon"], abs=1e-9)
        assert g.y == pytest.approx(weeds[u["id"]]["lat"], abs=1e-9)
    geoms, fields, _ = read_layer(gpkg, "weeds")
    assert len(geoms) == len(plan["weeds"])
    lost = {u["id"] for u in plan["unreachable"]}
    assert [not c for c in fields["covered"]] == [w["id"] in lost for w in plan["weeds"]]
    geoms, fields, _ = read_layer(gpkg, "obstacles")
    assert fields["name"].tolist() == [o["name"] for o in plan["obstacles"]]
    for g, ob in zip(geoms, plan["obstacles"], strict=True):
        expected = Polygon(ob["wgs84"], ob.get("holes_wgs84", []))  # [lon, lat]
        assert g.symmetric_difference(expected).area < 1e-14  # deg^2: about 1e-4 m^2


def test_geopackage_path_follows_the_plan(planned, tmp_path):
    plan_file, plan = planned
    gpkg = export(plan_file, "gpkg", tmp_path / "plan.gpkg")
    geoms, fields, _ = read_layer(gpkg, "path")
    assert len(geoms) == 1 and fields["planner"].tolist() == [plan["planner"]]
    assert len(shapely.get_coordinates(geoms[0])) == len(path_poses(plan))
    # The waypoints lie on the exported path (to the 9-decimal rounding of the waypoints).
    line = geoms[0]
    wp = shapely.points([[w["lon"], w["lat"]] for w in plan["waypoints"]])
    assert float(np.max(shapely.distance(line, wp))) < 1e-7  # degrees: ~1 cm


def test_field_with_hole_exported(tmp_path):
    """A plan whose field has a hole: the field layer keeps it."""
    from mission.geo import EnuFrame, Origin

    frame = EnuFrame(Origin(45.8040, 15.9650, 0.0))
    outer = [(-5.0, -5.0), (120.0, -5.0), (120.0, 90.0), (-5.0, 90.0)]
    hole = [(50.0, 50.0), (70.0, 50.0), (70.0, 70.0), (50.0, 70.0)]

    def lonlat(ring):
        xy = np.asarray(ring, dtype=float)
        la, lo, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
        return np.column_stack([lo, la])

    field = write_layer(tmp_path / "f.gpkg", [Polygon(lonlat(outer), [lonlat(hole)])])
    xy = np.array([[10.0, 10.0], [100.0, 20.0], [30.0, 80.0], [90.0, 75.0]])
    la, lo, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
    survey = write_layer(tmp_path / "w.gpkg", points(lo, la), {"id": ["a", "b", "c", "d"]})
    plan_file = tmp_path / "plan.json"
    args = ["plan", str(survey), "--field", str(field), "-o", str(plan_file), "-q"]
    assert mission(args + ["--origin", "45.8040,15.9650"]) == 0
    gpkg = export(plan_file, "gpkg", tmp_path / "plan.gpkg")
    geoms, _, _ = read_layer(gpkg, "field")
    assert len(geoms) == 1 and len(geoms[0].interiors) == 1
    exported_hole = Polygon(geoms[0].interiors[0])
    assert exported_hole.symmetric_difference(Polygon(lonlat(hole))).area < 1e-14  # deg^2


def test_kml_reads_back(planned, tmp_path):
    plan_file, plan = planned
    out = export(plan_file, "kml", tmp_path / "plan.kml")
    assert b"<kml" in out.read_bytes()[:200]
    assert pyogrio.list_layers(out)[:, 0].tolist() == LAYERS
    geoms, fields, meta = read_layer(out, "waypoints")
    assert meta["crs"] == "EPSG:4326"
    lonlat = shapely.get_coordinates(geoms)
    np.testing.assert_allclose(lonlat[:, 1], [w["lat"] for w in plan["waypoints"]], atol=1e-9)
    np.testing.assert_allclose(lonlat[:, 0], [w["lon"] for w in plan["waypoints"]], atol=1e-9)
    assert fields["Name"].tolist() == [str(w["seq"]) for w in plan["waypoints"]]
    _, fields, _ = read_layer(out, "unreachable")
    assert fields["Name"].tolist() == [u["id"] for u in plan["unreachable"]]
    assert fields["reason"].tolist() == [u["reason"] for u in plan["unreachable"]]


def test_export_is_atomic(planned, tmp_path, capsys):
    plan_file, _ = planned
    target = tmp_path / "plan.gpkg"
    target.write_bytes(b"old")
    export(plan_file, "gpkg", target)
    assert target.read_bytes()[:16] == b"SQLite format 3\x00"
    # A directory where the file should go: refused, nothing left behind.
    (tmp_path / "dir.gpkg").mkdir()
    args = [
        "export",
        "--plan",
        str(plan_file),
        "--format",
        "gpkg",
        "-o",
        str(tmp_path / "dir.gpkg"),
    ]
    assert mission(args) == 2
    assert "dir.gpkg" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gpkg", "plan.gpkg"]
    # A plan that cannot be read: the old export stays as it was.
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    before = target.read_bytes()
    assert mission(["export", "--plan", str(bad), "--format", "kml", "-o", str(target)]) == 2
    assert target.read_bytes() == before


def test_an_older_plan_without_seq_and_with_integer_ids(planned, tmp_path):
    """Waypoints without ``seq`` are numbered by their order (not all 0, named "None"), and
    integer weed ids are written as text like any other id (one column type)."""
    _, plan = planned
    old = json.loads(json.dumps(plan))
    for w in old["waypoints"]:
        del w["seq"]
    ids = {w["id"]: k for k, w in enumerate(old["weeds"])}
    for w in old["weeds"]:
        w["id"] = ids[w["id"]]
    for u in old["unreachable"]:
        u["id"] = ids[u["id"]]
    plan_file = tmp_path / "old.json"
    plan_file.write_text(json.dumps(old))
    gpkg = export(plan_file, "gpkg", tmp_path / "old.gpkg")
    _, fields, _ = read_layer(gpkg, "waypoints")
    n = len(old["waypoints"])
    assert fields["seq"].tolist() == list(range(n))
    assert fields["name"].tolist() == [str(k) for k in range(n)]
    _, fields, _ = read_layer(gpkg, "weeds")
    assert fields["name"].tolist() == [str(k) for k in range(len(old["weeds"]))]
    assert [not c for c in fields["covered"]] == [
        w["id"] in {u["id"] for u in old["unreachable"]} for w in old["weeds"]
    ]
    _, fields, _ = read_layer(gpkg, "unreachable")
    assert fields["name"].tolist() == [str(u["id"]) for u in old["unreachable"]]


def test_the_command_line_names_the_gis_formats_the_exporter_writes():
    """`mission export` lists the GIS formats without importing pyogrio at start-up."""
    from mission.commands import export
    from mission.gisexport import GIS_FORMATS

    assert export.GIS_FORMATS == GIS_FORMATS
