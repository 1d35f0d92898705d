"""Shapefile, GeoPackage and KML/KMZ inputs (mission.gisio), on files written here with pyogrio.

The same weeds read from a GIS file in a projected CRS and from a lat/lon CSV must give the same
plan-frame metres; every bad file is an exit-2 error naming the file, layer, feature and field.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from _gis import (
    points,
    project,
    shapefile_parts,
    unproject,
    write_csv,
    write_layer,
    zip_files,
)
from shapely.geometry import Polygon

from mission.cli import main as mission
from mission.errors import InputError
from mission.fieldio import check_weeds_in_field, read_field, read_obstacles
from mission.geo import EnuFrame, Origin
from mission.survey import read_survey

MM = 1e-3
# Weeds on a few hectares at each CRS's home: (lat, lon) of the south-west corner.
PLACES = {
    4326: (45.8040, 15.9650),  # the example pasture (Croatia)
    32633: (45.8040, 15.9650),  # UTM 33N there
    27700: (52.2000, -1.1000),  # British National Grid, England
    2193: (-43.5000, 172.6000),  # NZTM 2000, Canterbury
}


def weeds(epsg: int, n: int = 12) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Ids, lat, lon, sigma of n weeds within about 200 m of PLACES[epsg]."""
    rng = np.random.default_rng(epsg)
    lat0, lon0 = PLACES[epsg]
    lat = lat0 + rng.uniform(0.0002, 0.0018, n)
    lon = lon0 + rng.uniform(0.0002, 0.0025, n)
    sigma = rng.uniform(0.0, 0.2, n)
    return [f"W{k:03d}" for k in range(n)], lat, lon, sigma


def grid_survey(tmp_path: Path, epsg: int, suffix: str = ".gpkg", **fields):
    """The weeds as points in EPSG:epsg, and the lat/lon CSV of the same points.

    The file's coordinates come first (as a GIS tool would hold them); the CSV gets the
    lat/lon pyproj gives for them, so both files describe the very same positions.
    """
    ids, lat, lon, sigma = weeds(epsg)
    x, y = project(lon, lat, epsg) if epsg != 4326 else (lon, lat)
    lon, lat = unproject(x, y, epsg) if epsg != 4326 else (lon, lat)
    gis = write_layer(
        tmp_path / f"weeds{suffix}",
        points(x, y),
        {"id": ids, "sigma": list(sigma), **fields},
        crs=f"EPSG:{epsg}",
        layer="weeds",
    )
    return gis, write_csv(tmp_path / "weeds.csv", ids, lat, lon, sigma)


@pytest.mark.parametrize("epsg", sorted(PLACES))
def test_gis_survey_gives_the_csv_weeds(tmp_path, epsg):
    gis, csv = grid_survey(tmp_path, epsg)
    a, b = read_survey(csv), read_survey(gis)
    assert b.format == "gis" and b.layer == "weeds"
    assert b.ids == a.ids
    assert b.origin.lat == pytest.approx(a.origin.lat, abs=1e-11)
    assert b.origin.lon == pytest.approx(a.origin.lon, abs=1e-11)
    assert np.abs(b.xy - a.xy).max() < MM
    np.testing.assert_allclose(b.sigma, a.sigma, rtol=0, atol=1e-12)
    assert np.all(b.xy > -MM)  # the default origin is the south-west corner, as for the CSV


def test_utm_points_land_where_pyproj_puts_them(tmp_path):
    """Independent of the reader: UTM 33N x, y written, the lat/lon they stand for expected."""
    ids, lat, lon, sigma = weeds(32633)
    x, y = project(lon, lat, 32633)
    gis = write_layer(tmp_path / "w.gpkg", points(x, y), {"id": ids}, crs="EPSG:32633")
    s = read_survey(gis)
    assert np.abs(s.lat - lat).max() < 1e-9 and np.abs(s.lon - lon).max() < 1e-9


def test_points_with_height_keep_it(tmp_path):
    ids, lat, lon, _ = weeds(4326, 3)
    pts = list(shapely.points(np.column_stack([lon, lat, [120.0, 121.0, 122.0]])))
    gis = write_layer(tmp_path / "z.gpkg", pts, {"id": ids})
    s = read_survey(gis)
    np.testing.assert_allclose(s.alt, [120.0, 121.0, 122.0])
    assert s.origin.alt == pytest.approx(121.0)  # the weeds' median height, as for a CSV


def test_compound_crs_uses_its_horizontal_part(tmp_path):
    """EPSG:5555 is ETRS89 / UTM 32N + DHHN92 height: x, y are read as UTM 32N (EPSG:25832)."""
    lat = np.array([50.000, 50.001, 50.002])
    lon = np.array([9.000, 9.001, 9.003])
    x, y = project(lon, lat, 25832)
    pts = list(shapely.points(np.column_stack([x, y, [100.0, 101.0, 102.0]])))
    s = read_survey(write_layer(tmp_path / "c.gpkg", pts, {"id": ["a", "b", "c"]}, crs="EPSG:5555"))
    assert np.abs(s.lat - lat).max() < 1e-9 and np.abs(s.lon - lon).max() < 1e-9


def test_shapefile_and_zipped_shapefile(tmp_path):
    gis, csv = grid_survey(tmp_path, 32633, suffix=".shp")
    assert gis.with_suffix(".prj").exists()
    zipped = zip_files(tmp_path / "weeds.zip", shapefile_parts(gis))
    a = read_survey(csv)
    for path in (gis, zipped):
        s = read_survey(path)
        assert s.ids == a.ids and np.abs(s.xy - a.xy).max() < MM
        assert s.where(0) == "layer 'weeds', feature 0 (fid 0)"  # a Shapefile's fids start at 0


def test_kml_and_kmz_ids_from_extended_data_or_name(tmp_path):
    ids, lat, lon, sigma = weeds(4326, 5)
    a = read_survey(write_csv(tmp_path / "w.csv", ids, lat, lon, sigma))
    fields = {
        "name": [f"Dock {i}" for i in ids],
        "id": ids,
        "sigma": [repr(float(v)) for v in sigma],
    }
    for suffix in (".kml", ".kmz"):
        path = write_layer(tmp_path / f"w{suffix}", points(lon, lat), fields, layer="Weeds")
        s = read_survey(path)
        assert s.ids == a.ids  # ExtendedData "id", though a Placemark has an XML id too
        assert np.abs(s.xy - a.xy).max() < MM
        np.testing.assert_allclose(s.sigma, a.sigma, rtol=0, atol=1e-12)  # text in KML
        named = read_survey(path, id_field="Name")
        assert named.ids == tuple(f"Dock {i}" for i in ids)


def test_kml_placemark_ids(tmp_path):
    """GDAL writes an "id" attribute as <Placemark id="…">; without an ExtendedData id, those
    are the weed ids; without either, weeds are numbered."""
    ids, lat, lon, _ = weeds(4326, 3)
    kml = tmp_path / "w.kml"
    kml.write_text(
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
        + "".join(
            f'<Placemark id="{i}"><name>weed</name><Point><coordinates>{b!r},{a!r},0'
            "</coordinates></Point></Placemark>"
            for i, a, b in zip(ids, lat.tolist(), lon.tolist(), strict=True)
        )
        + "</Document></kml>"
    )
    s = read_survey(kml)
    assert s.ids == tuple(ids) and s.attributes[0].get("Name") == "weed"
    assert np.abs(s.lat - lat).max() < 1e-12
    kml.write_text(kml.read_text().replace(' id="W001"', ""))
    assert read_survey(kml).ids == ("1", "2", "3")


def test_without_id_attribute_weeds_are_numbered(tmp_path):
    _, lat, lon, _ = weeds(4326, 4)
    s = read_survey(write_layer(tmp_path / "w.gpkg", points(lon, lat), {"kind": ["dock"] * 4}))
    assert s.ids == ("1", "2", "3", "4")
    assert s.sigma.tolist() == [0.0] * 4
    assert s.attributes[0] == {"kind": "dock"}


def test_id_and_sigma_fields_are_chosen(tmp_path):
    ids, lat, lon, sigma = weeds(4326, 4)
    path = write_layer(
        tmp_path / "w.gpkg",
        points(lon, lat),
        {"tag": ids, "hacc_m": list(sigma), "id": [1, 2, 3, 4]},
    )
    s = read_survey(path, id_field="tag", sigma_field="HACC_M")  # case-insensitive fallback
    assert s.ids == tuple(ids)
    np.testing.assert_allclose(s.sigma, sigma)
    assert read_survey(path).ids == ("1", "2", "3", "4")  # integer ids print as integers
    with pytest.raises(InputError, match=r"no attribute 'nope' \(--sigma-field\).*tag, hacc_m, id"):
        read_survey(path, sigma_field="nope")


def test_two_layer_geopackage_needs_layer(tmp_path):
    gis, _ = grid_survey(tmp_path, 32633)
    ids, lat, lon, _ = weeds(4326, 3)
    write_layer(gis, points(lon, lat), {"id": ids}, layer="old_survey", append=True)
    with pytest.raises(InputError) as err:
        read_survey(gis)
    msg = str(err.value)
    assert msg.startswith(str(gis)) and "2 layers" in msg
    assert "'weeds' (Point)" in msg and "'old_survey' (Point)" in msg and "--layer" in msg
    assert len(read_survey(gis, layer="weeds")) == 12
    assert read_survey(gis, layer="old_survey").ids == tuple(ids)
    with pytest.raises(InputError, match=r"no layer 'x' \(--layer\).*'weeds'.*'old_survey'"):
        read_survey(gis, layer="x")


# --- field and obstacles ------------------------------------------------------------------


FRAME = EnuFrame(Origin(45.8040, 15.9650, 0.0))
FRAME_UK = EnuFrame(Origin(52.2000, -1.1000, 0.0))
OUTER = [(-5.0, -5.0), (205.0, -5.0), (205.0, 155.0), (-5.0, 155.0)]
HOLE = [(80.0, 60.0), (120.0, 60.0), (120.0, 90.0), (80.0, 90.0)]


def enu_to(poly: Polygon, epsg: int, frame: EnuFrame = FRAME) -> Polygon:
    """An ENU polygon in EPSG:epsg (the vertices mapped exactly, edges straight there)."""

    def ring(coords):
        xy = np.asarray(coords, dtype=float)
        lat, lon, _ = frame.to_geodetic(xy[:, 0], xy[:, 1])
        return np.column_stack(project(lon, lat, epsg) if epsg != 4326 else (lon, lat))

    return Polygon(ring(poly.exterior.coords), [ring(r.coords) for r in poly.interiors])


def geojson_of(polys: list[Polygon], path: Path, names=None) -> Path:
    feats = [
        {
            "type": "Feature",
            "properties": {"name": names[k]} if names else {},
            "geometry": shapely.geometry.mapping(enu_to(p, 4326)),
        }
        for k, p in enumerate(polys)
    ]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def same_polygon(a: Polygon, b: Polygon) -> bool:
    return a.symmetric_difference(b).area < 1e-3 and len(a.interiors) == len(b.interiors)


@pytest.mark.parametrize("epsg", [4326, 32633])
def test_field_with_a_hole(tmp_path, epsg):
    field = Polygon(OUTER, [HOLE])
    gis = write_layer(tmp_path / "field.gpkg", [enu_to(field, epsg)], crs=f"EPSG:{epsg}")
    ref = read_field(geojson_of([field], tmp_path / "field.geojson"), FRAME)
    got = read_field(gis, FRAME)
    assert len(got.interiors) == 1
    assert same_polygon(got, ref)
    assert np.abs(np.asarray(got.exterior.coords) - np.asarray(ref.exterior.coords)).max() < MM


def test_weed_in_the_field_hole_names_its_feature(tmp_path):
    field = read_field(
        write_layer(tmp_path / "f.gpkg", [enu_to(Polygon(OUTER, [HOLE]), 32633)], crs="EPSG:32633"),
        FRAME,
    )
    lat, lon, _ = FRAME.to_geodetic(np.array([10.0, 100.0]), np.array([10.0, 75.0]))
    survey = read_survey(
        write_layer(tmp_path / "w.gpkg", points(lon, lat), {"id": ["ok", "in_hole"]}, layer="w"),
        origin=FRAME.origin,
    )
    with pytest.raises(InputError, match=r"layer 'w', feature 1 \(fid 2\): weed 'in_hole'"):
        check_weeds_in_field(survey, field, "f.gpkg")


def test_obstacles_from_a_layer_of_the_farm_geopackage(tmp_path):
    farm = tmp_path / "farm.gpkg"
    write_layer(farm, [enu_to(Polygon(OUTER), 27700, FRAME_UK)], crs="EPSG:27700", layer="boundary")
    shapes = [
        Polygon([(20, 20), (40, 20), (40, 40), (20, 40)], [[(25, 25), (35, 25), (35, 35)]]),
        Polygon([(150, 100), (170, 100), (160, 130)]),
    ]
    multi = shapely.MultiPolygon([enu_to(s, 27700, FRAME_UK) for s in shapes])
    single = enu_to(Polygon([(60, 120), (70, 120), (70, 130), (60, 130)]), 27700, FRAME_UK)
    write_layer(
        farm,
        [multi, single],
        {"Name": ["trees", "trough"]},
        crs="EPSG:27700",
        layer="exclusions",
        append=True,
        geometry_type="MultiPolygon",
    )
    frame = FRAME_UK
    with pytest.raises(InputError, match="--obstacles-layer NAME"):
        read_obstacles(farm, frame)
    obs = read_obstacles(farm, frame, layer="exclusions")
    assert obs.names == ("trees", "trees", "trough")
    assert len(obs.polygons[0].interiors) == 1
    field = read_field(farm, frame, layer="boundary")
    assert field.area == pytest.approx(Polygon(OUTER).area, rel=1e-3)


def test_obstacle_polygons_match_geojson(tmp_path):
    shapes = [
        Polygon([(20, 20), (40, 20), (40, 40), (20, 40)]),
        Polygon([(60, 60), (80, 60), (70, 80)]),
    ]
    gis = write_layer(
        tmp_path / "o.gpkg",
        [enu_to(s, 32633) for s in shapes],
        {"name": ["a", "b"]},
        crs="EPSG:32633",
    )
    ref = read_obstacles(geojson_of(shapes, tmp_path / "o.geojson", ["a", "b"]), FRAME)
    got = read_obstacles(gis, FRAME)
    assert got.names == ref.names == ("a", "b")
    for p, q in zip(got.polygons, ref.polygons, strict=True):
        assert np.abs(np.asarray(p.exterior.coords) - np.asarray(q.exterior.coords)).max() < MM


def test_empty_obstacle_layer_means_none(tmp_path):
    gis = write_layer(tmp_path / "o.gpkg", [], {"name": []}, geometry_type="Polygon")
    assert len(read_obstacles(gis, FRAME)) == 0


def test_invalid_gis_obstacle_is_repaired_with_its_label(tmp_path):
    bowtie = Polygon([(20, 20), (40, 40), (40, 20), (20, 40)])
    gis = write_layer(tmp_path / "o.gpkg", [enu_to(bowtie, 4326)], {"name": ["bow"]}, layer="ob")
    obs = read_obstacles(gis, FRAME)
    assert len(obs.polygons) == 2
    assert any("layer 'ob', feature 0 (fid 1) ('bow') was invalid" in w for w in obs.warnings)


# --- errors -------------------------------------------------------------------------------


def test_shapefile_without_prj_needs_crs(tmp_path):
    gis, csv = grid_survey(tmp_path, 32633, suffix=".shp")
    gis.with_suffix(".prj").unlink()
    with pytest.raises(InputError) as err:
        read_survey(gis)
    assert str(err.value).startswith(f"{gis}, column 'crs': layer 'weeds' has no CRS")
    assert "--crs" in str(err.value)
    s = read_survey(gis, crs="EPSG:32633")
    assert np.abs(s.xy - read_survey(csv).xy).max() < MM


def test_crs_that_disagrees_with_the_file(tmp_path):
    gis, _ = grid_survey(tmp_path, 32633)
    with pytest.raises(InputError, match=r"--crs 'EPSG:32634' disagrees with .*EPSG:32633"):
        read_survey(gis, crs="EPSG:32634")
    assert len(read_survey(gis, crs="EPSG:32633")) == 12  # the same CRS is fine


def test_coordinates_outside_the_crs_area_of_use(tmp_path):
    """Degrees written into a file labelled UTM 33N land 500 km west of the zone."""
    ids, lat, lon, _ = weeds(4326, 3)
    gis = write_layer(tmp_path / "w.gpkg", points(lon, lat), {"id": ids}, crs="EPSG:32633")
    with pytest.raises(InputError) as err:
        read_survey(gis)
    msg = str(err.value)
    assert msg.startswith(f"{gis}, column 'geometry': layer 'w', feature 0 (fid 1): x 15.96")
    assert "outside the CRS's area of use (lon 12..18" in msg


def test_points_that_cannot_be_transformed(tmp_path):
    """pyproj gives inf for x, y the projection cannot invert: named as such (the area-of-use
    check would also refuse inf, but with a misleading 'inf° outside')."""
    gis = write_layer(tmp_path / "w.gpkg", points([1e9], [1e9]), {"id": ["a"]}, crs="EPSG:27700")
    with pytest.raises(
        InputError,
        match=r"layer 'w', feature 0 \(fid 1\): x 1000000000, y 1000000000 cannot be taken "
        r"from EPSG:27700 to WGS84",
    ):
        read_survey(gis)


def test_a_field_just_past_its_zone_edge_is_read(tmp_path):
    """Within AREA_MARGIN_DEG of the area of use (UTM 33N: 12..18 deg E) is how fields near a
    zone edge are kept; beyond it is refused."""
    lat = np.array([45.80, 45.81])
    for lon0, ok in ((18.6, True), (11.3, True), (19.2, False), (10.7, False)):
        lon = np.array([lon0, lon0 + 0.001])
        x, y = project(lon, lat, 32633)
        gis = write_layer(
            tmp_path / f"w{lon0}.gpkg", points(x, y), {"id": ["a", "b"]}, crs="EPSG:32633"
        )
        if ok:
            s = read_survey(gis)
            assert np.abs(s.lon - lon).max() < 1e-9 and np.abs(s.lat - lat).max() < 1e-9
        else:
            with pytest.raises(InputError, match=r"outside the CRS's area of use \(lon 12\.\.18"):
                read_survey(gis)


def test_area_of_use_across_the_antimeridian(tmp_path):
    """Fiji Map Grid (EPSG:3460): its area of use runs from 176.81 deg E across 180 to
    178.15 deg W. Points on either side of the antimeridian are inside; 2 deg east or west
    of it are not."""
    lat = np.array([-17.80, -17.81])
    for lon0, ok in (
        (178.0, True),
        (-179.5, True),
        (-177.6, True),
        (-176.0, False),
        (174.7, False),
    ):
        lon = np.array([lon0, lon0 + 0.001])
        x, y = project(lon, lat, 3460)
        gis = write_layer(
            tmp_path / f"f{lon0}.gpkg", points(x, y), {"id": ["a", "b"]}, crs="EPSG:3460"
        )
        if ok:
            s = read_survey(gis)
            assert np.abs(s.lon - lon).max() < 1e-9 and np.abs(s.lat - lat).max() < 1e-9
        else:
            with pytest.raises(
                InputError, match=r"outside the CRS's area of use \(lon 176\.81\.\.-178\.15"
            ):
                read_survey(gis)


@pytest.mark.parametrize(
    ("geoms", "reader", "expected"),
    [
        ([shapely.box(15.96, 45.80, 15.97, 45.81)], "survey", r"'Polygon'; points expected"),
        ([shapely.Point(15.965, 45.805)], "field", r"'Point'; polygons expected"),
        ([shapely.LineString([(15.96, 45.80), (15.97, 45.81)])], "obstacles", "'LineString'"),
    ],
)
def test_wrong_geometry_type(tmp_path, geoms, reader, expected):
    gis = write_layer(tmp_path / "x.gpkg", geoms, {"id": ["a"]}, layer="lyr")
    read = {
        "survey": lambda: read_survey(gis),
        "field": lambda: read_field(gis, FRAME),
        "obstacles": lambda: read_obstacles(gis, FRAME),
    }[reader]
    with pytest.raises(InputError) as err:
        read()
    msg = str(err.value)
    assert msg.startswith(f"{gis}, column 'geometry': layer 'lyr', feature 0 (fid 1) has geometry")
    assert __import__("re").search(expected, msg)


def test_feature_without_geometry(tmp_path):
    gis = write_layer(
        tmp_path / "w.gpkg",
        [shapely.Point(15.965, 45.805), None],
        {"id": ["a", "b"]},
        layer="w",
        geometry_type="Point",
    )
    with pytest.raises(InputError, match=r"layer 'w', feature 1 \(fid 2\) has no geometry"):
        read_survey(gis)


def test_empty_layers(tmp_path):
    pts = write_layer(tmp_path / "w.gpkg", [], {"id": []}, geometry_type="Point", layer="w")
    with pytest.raises(InputError, match=r"w.gpkg: no weeds: layer 'w' has no features"):
        read_survey(pts)
    poly = write_layer(tmp_path / "f.gpkg", [], {"id": []}, geometry_type="Polygon", layer="f")
    with pytest.raises(InputError, match=r"one Polygon, but layer 'f' has 0 features"):
        read_field(poly, FRAME)


@pytest.mark.parametrize(
    ("field", "values", "expected"),
    [
        ("sigma", ["0.1", "abc"], r"column 'sigma': layer 'w', feature 1 \(fid 2\): 'abc' is not"),
        ("sigma", ["0.1", "0,2"], r"'0,2' is not a number \(use '.' as the decimal separator\)"),
        ("sigma", [0.1, -0.5], r"column 'sigma': layer 'w', feature 1 \(fid 2\): sigma -0.5 m is"),
        ("sigma", ["0.1", None], r"feature 1 \(fid 2\): no value \(a number is required\)"),
        ("id", ["a", "a"], r"column 'id': layer 'w', feature 1 \(fid 2\): duplicate id 'a' "),
        ("id", ["a", " "], r"column 'id': layer 'w', feature 1 \(fid 2\): empty id"),
        ("id", ["a", "b\nc"], r"feature 1 \(fid 2\): id 'b\\nc' contains the control"),
    ],
)
def test_bad_attribute_values(tmp_path, field, values, expected):
    fields = {"id": ["a", "b"], "sigma": [0.1, 0.2]}
    fields[field] = values
    gis = write_layer(
        tmp_path / "w.gpkg", points([15.965, 15.966], [45.805, 45.806]), fields, layer="w"
    )
    with pytest.raises(InputError, match=expected) as err:
        read_survey(gis)
    assert str(err.value).startswith(str(gis))


def test_two_attributes_giving_sigma(tmp_path):
    gis = write_layer(
        tmp_path / "w.gpkg", points([15.965], [45.805]), {"sigma": [0.1], "h_acc": [0.2]}
    )
    with pytest.raises(InputError, match="'sigma' and 'h_acc' both give sigma; .*--sigma-field"):
        read_survey(gis)
    assert read_survey(gis, sigma_field="h_acc").sigma.tolist() == [0.2]


@pytest.mark.parametrize("content", [b"", b"hello, not a geopackage", b"PK\x03\x04broken zip"])
@pytest.mark.parametrize("suffix", [".gpkg", ".kml", ".zip", ".shp"])
def test_unreadable_files(tmp_path, content, suffix):
    bad = tmp_path / f"bad{suffix}"
    bad.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_survey(bad)
    assert str(err.value).startswith(str(bad))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="nothere.gpkg: cannot read: no such file"):
        read_survey(tmp_path / "nothere.gpkg")


def test_gis_options_with_csv_are_refused(tmp_path):
    _, csv = grid_survey(tmp_path, 4326)
    with pytest.raises(InputError, match="--layer applies to Shapefile, GeoPackage and KML/KMZ"):
        read_survey(csv, layer="weeds")
    with pytest.raises(InputError, match="--field-layer applies"):
        read_field(geojson_of([Polygon(OUTER)], tmp_path / "f.geojson"), FRAME, layer="x")


# --- the command --------------------------------------------------------------------------


def test_plan_from_one_farm_geopackage(tmp_path, capsys):
    """Survey, boundary and exclusions as three layers of one UTM GeoPackage."""
    farm = tmp_path / "farm.gpkg"
    rng = np.random.default_rng(7)
    xy = rng.uniform([20, 20], [180, 130], (25, 2))
    lat, lon, _ = FRAME.to_geodetic(xy[:, 0], xy[:, 1])
    x, y = project(lon, lat, 32633)
    ids = [f"D{k}" for k in range(len(xy))]
    write_layer(farm, points(x, y), {"id": ids}, crs="EPSG:32633", layer="weeds")
    write_layer(
        farm, [enu_to(Polygon(OUTER), 32633)], crs="EPSG:32633", layer="boundary", append=True
    )
    keep_out = Polygon([(95, 95), (105, 95), (105, 105), (95, 105)])
    write_layer(
        farm,
        [enu_to(keep_out, 32633)],
        {"name": ["pole"]},
        crs="EPSG:32633",
        layer="keep_out",
        append=True,
    )
    out = tmp_path / "plan.json"
    base = [
        "plan",
        str(farm),
        "-o",
        str(out),
        "-q",
        "--origin",
        f"{FRAME.origin.lat},{FRAME.origin.lon}",
    ]
    assert mission(base) == 2
    assert "3 layers" in capsys.readouterr().err
    code = mission(
        base
        + ["--layer", "weeds", "--field", str(farm), "--field-layer", "boundary"]
        + ["--obstacles", str(farm), "--obstacles-layer", "keep_out"]
    )
    assert code == 0, capsys.readouterr().err
    plan = json.loads(out.read_text())
    assert [w["id"] for w in plan["weeds"]] == ids
    assert [o["name"] for o in plan["obstacles"]] == ["pole"]
    got = np.array([[w["lat"], w["lon"]] for w in plan["weeds"]])
    assert np.abs(got - np.column_stack([lat, lon])).max() < 1e-8


def test_plan_layer_option_without_its_file(tmp_path, capsys):
    gis, _ = grid_survey(tmp_path, 4326)
    assert mission(["plan", str(gis), "--field-layer", "b", "-o", str(tmp_path / "p.json")]) == 2
    assert "--field-layer needs --field FILE" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".gpkg", ".kml", ".zip"])
def test_truncated_or_corrupted_files_never_crash(tmp_path, suffix):
    """Cut or scribbled-over files: an exit-2 error naming the file (or, where GDAL still
    finds every weed, a survey), never a traceback."""
    if suffix == ".zip":
        shp, _ = grid_survey(tmp_path, 32633, suffix=".shp")
        good = zip_files(tmp_path / "weeds.zip", shapefile_parts(shp))
    else:
        ids, lat, lon, sigma = weeds(4326)
        good = write_layer(
            tmp_path / f"weeds{suffix}", points(lon, lat), {"id": ids, "sigma": list(sigma)}
        )
    data = good.read_bytes()
    rng = np.random.default_rng(3)
    bad = tmp_path / f"bad{suffix}"
    variants = [data[: int(len(data) * f)] for f in (0.1, 0.3, 0.5, 0.7, 0.9, 0.99)]
    for _ in range(6):
        scribbled = bytearray(data)
        at = rng.integers(0, len(data), 40)
        scribbled_values = rng.integers(0, 256, 40, dtype=np.uint8)
        for k, v in zip(at, scribbled_values, strict=True):
            scribbled[int(k)] = int(v)
        variants.append(bytes(scribbled))
    refused = 0
    for content in variants:
        bad.write_bytes(content)
        try:
            s = read_survey(bad)
        except InputError as exc:
            assert str(exc).startswith(str(bad))
            refused += 1
        else:
            assert len(s) >= 1 and np.all(np.isfinite(s.xy))
    assert refused >= 3  # most cuts are refused: the test does reach the error paths
