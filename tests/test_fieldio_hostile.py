"""Field and obstacle GeoJSON that lies about itself: crs members, swapped axes, no area,
unclosed rings."""

from __future__ import annotations

import pytest
from test_fieldio import FRAME, SQUARE, collection, feature, lonlat_ring, polygon, write

from mission.errors import InputError
from mission.fieldio import read_field, read_obstacles
from mission.survey import read_survey

BIG = [(-10, -10), (60, -10), (60, 60), (-10, 60)]


def _crs(name: str) -> dict:
    return {"type": "name", "properties": {"name": name}}


def _latlon_polygon(points) -> dict:
    """A Polygon written the wrong way round: [lat, lon] positions."""
    return {"type": "Polygon", "coordinates": [[[b, a] for a, b in lonlat_ring(points)]]}


@pytest.mark.parametrize(
    "name",
    ["EPSG:4326", "urn:ogc:def:crs:EPSG::4326", "urn:ogc:def:crs:OGC:1.3:CRS84", "OGC:CRS84"],
)
def test_wgs84_crs_members_are_honoured_as_lon_lat(tmp_path, name):
    doc = collection(feature(polygon(SQUARE), name="shed")) | {"crs": _crs(name)}
    obs = read_obstacles(write(tmp_path, doc), FRAME)
    assert obs.polygons[0].area == pytest.approx(900, rel=1e-4)
    field = write(tmp_path, feature(polygon(BIG)) | {"crs": _crs(name)}, "field.geojson")
    assert read_field(field, FRAME).area == pytest.approx(4900, rel=1e-4)


@pytest.mark.parametrize(
    ("where", "reader"),
    [("doc", "obstacles"), ("feature", "obstacles"), ("geometry", "obstacles"), ("doc", "field")],
)
def test_other_crs_is_refused_naming_file_and_feature(tmp_path, where, reader):
    geom = polygon(SQUARE)
    feat = feature(geom, name="pond")
    doc = collection(feat)
    {"doc": doc, "feature": feat, "geometry": geom}[where]["crs"] = _crs("EPSG:32633")
    path = write(tmp_path, doc)
    read = read_obstacles if reader == "obstacles" else read_field
    with pytest.raises(InputError) as err:
        read(path, FRAME)
    msg = str(err.value)
    assert err.value.exit_code == 2 and str(path) in msg and "EPSG:32633" in msg
    assert err.value.column == "crs"
    if where != "doc":
        assert "features[0]" in msg


def test_malformed_crs_member_is_refused(tmp_path):
    for bad in ("EPSG:4326", {"type": "name", "properties": "EPSG:4326"}, {"type": "link"}):
        path = write(tmp_path, collection(feature(polygon(SQUARE))) | {"crs": bad})
        with pytest.raises(InputError, match="crs"):
            read_obstacles(path, FRAME)


@pytest.mark.parametrize("tag", [None, "EPSG:4326", "urn:ogc:def:crs:EPSG::4326"])
def test_obstacle_in_lat_lon_order_is_refused_not_moved_3000_km(tmp_path, tag):
    doc = collection(feature(_latlon_polygon(SQUARE), name="barn"))
    if tag:
        doc["crs"] = _crs(tag)
    path = write(tmp_path, doc)
    with pytest.raises(InputError) as err:
        read_obstacles(path, FRAME)
    msg = str(err.value)
    assert "features[0] ('barn')" in msg and "latitude first" in msg and "km from the survey" in msg
    assert str(path) in msg


def test_field_in_lat_lon_order_is_refused(tmp_path):
    path = write(tmp_path, feature(_latlon_polygon(BIG)))
    with pytest.raises(InputError, match="latitude first"):
        read_field(path, FRAME)


def test_obstacle_far_away_but_not_swapped_is_still_only_a_warning(tmp_path):
    far = [(x + 200_000, y) for x, y in SQUARE]
    field = read_field(write(tmp_path, feature(polygon(BIG)), "field.geojson"), FRAME)
    obs = read_obstacles(write(tmp_path, collection(feature(polygon(far)))), FRAME, field)
    assert any("outside the field" in w for w in obs.warnings)


@pytest.mark.parametrize(
    "ring",
    [
        [(0, 0), (500, 0), (1000, 0)],  # collinear in ENU: invalid, nothing left after repair
        "parallel",  # collinear in lon/lat along a parallel: valid in ENU, but a sliver
    ],
)
def test_zero_area_obstacle_is_an_error(tmp_path, ring):
    if ring == "parallel":
        a, _ = lonlat_ring([(0, 0), (1, 0), (1, 1)])[:2]
        lat = a[1]
        coords = [[a[0], lat], [a[0] + 0.005, lat], [a[0] + 0.01, lat], [a[0], lat]]
        geom = {"type": "Polygon", "coordinates": [coords]}
    else:
        geom = polygon(ring)
    path = write(tmp_path, collection(feature(geom, name="line")))
    with pytest.raises(InputError) as err:
        read_obstacles(path, FRAME)
    assert "features[0] ('line')" in str(err.value)
    assert "no area" in str(err.value)


def test_zero_area_field_is_an_error(tmp_path):
    a = lonlat_ring([(0, 0)])[0]
    coords = [[a[0], a[1]], [a[0] + 0.005, a[1]], [a[0] + 0.01, a[1]], [a[0], a[1]]]
    path = write(tmp_path, {"type": "Polygon", "coordinates": [coords]})
    with pytest.raises(InputError, match="no area"):
        read_field(path, FRAME)


def test_thin_but_real_obstacle_is_kept(tmp_path):
    fence = [(0, 0), (100, 0), (100, 0.05), (0, 0.05)]  # 5 cm x 100 m
    obs = read_obstacles(write(tmp_path, collection(feature(polygon(fence)))), FRAME)
    assert obs.polygons[0].area == pytest.approx(5.0, rel=1e-3)


def test_unclosed_rings_are_reported(tmp_path):
    open_ring = {"type": "Polygon", "coordinates": [lonlat_ring(SQUARE)[:-1]]}
    obs = read_obstacles(write(tmp_path, collection(feature(open_ring, name="open"))), FRAME)
    assert obs.polygons[0].area == pytest.approx(900, rel=1e-4)
    assert any("features[0] ('open') ring 0 is not closed" in w for w in obs.warnings)
    notes: list[str] = []
    big_open = {"type": "Polygon", "coordinates": [lonlat_ring(BIG)[:-1]]}
    read_field(write(tmp_path, big_open, "field.geojson"), FRAME, notes)
    assert notes and "is not closed" in notes[0]
    closed: list[str] = []
    read_field(write(tmp_path, polygon(BIG), "closed.geojson"), FRAME, closed)
    assert closed == []


def test_survey_honours_and_refuses_crs_on_features_too(tmp_path):
    lon, lat = lonlat_ring([(5, 5)])[0]
    point = {"type": "Point", "coordinates": [lon, lat]}
    ok = collection(feature(point, id="w1") | {"crs": _crs("urn:ogc:def:crs:OGC:1.3:CRS84")})
    assert len(read_survey(write(tmp_path, ok, "ok.geojson"))) == 1
    bad = collection(feature(point | {"crs": _crs("EPSG:3857")}, id="w1"))
    with pytest.raises(InputError) as err:
        read_survey(write(tmp_path, bad, "bad.geojson"))
    assert "features[0].geometry" in str(err.value) and "EPSG:3857" in str(err.value)
    weird = collection(feature(point, id="w1")) | {"crs": {"type": "name", "properties": 3}}
    with pytest.raises(InputError, match="crs"):
        read_survey(write(tmp_path, weird, "weird.geojson"))
