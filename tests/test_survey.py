"""mission.survey: every input format, and every rejected input named by file, line and column."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyproj import Transformer

from mission.errors import InputError
from mission.geo import EnuFrame, Origin
from mission.survey import default_origin, read_survey

DATA = Path(__file__).parent / "data"
FIXTURE_ORIGIN = Origin(45.8040, 15.9650, 120.0)
FIXTURE_XY = np.array([[5.0, 4.0], [12.5, 7.25], [20.0, 15.0], [8.0, 22.0]])


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8", newline="")
    return path


# --- good inputs -----------------------------------------------------------------------------


def test_csv_fixture_with_aliases_and_given_origin():
    s = read_survey(DATA / "survey_latlon.csv", origin=FIXTURE_ORIGIN)
    assert s.ids == ("R1", "R2", "R3", "R4")
    assert s.lines == (2, 3, 4, 5)
    np.testing.assert_allclose(s.xy, FIXTURE_XY, atol=1e-3)
    np.testing.assert_allclose(s.sigma, [0.02, 0.05, 0.0, 0.1])
    np.testing.assert_allclose(s.alt, 120.0)
    assert s.attributes[2] == {"species": "thistle"}
    assert s.origin == FIXTURE_ORIGIN and s.format == "csv"
    assert s.source == str(DATA / "survey_latlon.csv")
    assert s.where(1) == "line 3"


def test_geojson_fixture_matches_csv():
    csv_s = read_survey(DATA / "survey_latlon.csv")
    geo_s = read_survey(DATA / "survey_points.geojson")
    assert geo_s.format == "geojson" and geo_s.lines == (0, 1, 2, 3)
    assert geo_s.ids == csv_s.ids
    assert geo_s.origin == csv_s.origin
    np.testing.assert_allclose(geo_s.xy, csv_s.xy, atol=1e-9)
    np.testing.assert_allclose(geo_s.sigma, csv_s.sigma)
    assert geo_s.attributes[0]["species"] == "rumex"
    assert geo_s.where(2) == "features[2]"


def test_default_origin_is_south_west_corner_at_median_height():
    s = read_survey(DATA / "survey_latlon.csv")
    assert s.origin.lat == pytest.approx(s.lat.min(), abs=0)
    assert s.origin.lon == pytest.approx(s.lon.min(), abs=0)
    assert s.origin.alt == 120.0
    assert np.all(s.xy >= -1e-9)
    # The south-most and the west-most weed sit on the axes (up to the frame's curvature).
    assert s.xy[:, 1].min() == pytest.approx(0.0, abs=1e-6)
    assert s.xy[:, 0].min() == pytest.approx(0.0, abs=1e-4)
    x, y, _ = EnuFrame(s.origin).to_enu(s.lat, s.lon, s.alt)
    np.testing.assert_allclose(s.xy, np.column_stack([x, y]))
    # Distances between weeds do not depend on the origin.
    ref = read_survey(DATA / "survey_latlon.csv", origin=FIXTURE_ORIGIN)
    np.testing.assert_allclose(s.xy - s.xy[0], ref.xy - ref.xy[0], atol=1e-4)


def test_default_origin_height_zero_without_heights_and_across_antimeridian():
    lat = np.array([10.0, 10.001])
    assert default_origin(lat, np.array([7.0, 7.001]), np.zeros(2)) == Origin(10.0, 7.0, 0.0)
    o = default_origin(lat, np.array([179.9995, -179.9995]), np.zeros(2))
    assert o.lon == 179.9995
    with pytest.raises(InputError):
        default_origin(np.array([]), np.array([]), np.array([]))


@pytest.mark.parametrize("lat0", [-45.0, -5.0, 0.0, 30.0, 70.0])
def test_default_origin_keeps_local_coordinates_non_negative(lat0):
    rng = np.random.default_rng(3)
    lat = lat0 + np.r_[0.0, 0.0, rng.uniform(0, 0.01, 50)]
    lon = 20.0 + np.r_[0.0, 0.015, rng.uniform(0, 0.015, 50)]  # two weeds ~1 km apart on the
    alt = rng.uniform(100, 110, 52)  # southern edge: the parallel bows off the tangent plane
    origin = default_origin(lat, lon, alt)
    x, y, _ = EnuFrame(origin).to_enu(lat, lon, alt)
    assert x.min() >= -1e-6 and y.min() >= -1e-6
    assert min(x.min(), y.min()) <= 1e-6  # and tight: a weed sits on an axis
    corner_x, corner_y, _ = EnuFrame(Origin(lat.min(), lon.min())).to_enu(origin.lat, origin.lon)
    # Still the south-west corner, moved at most by the bow of the parallel, d^2 / 2N.
    assert np.hypot(corner_x, corner_y) <= x.max() ** 2 / (2 * 6.37e6) + 1e-6
    assert origin.alt == pytest.approx(np.median(alt))


def test_bom_crlf_blank_lines_quotes_and_case(tmp_path):
    text = (
        "\ufeff\r\n"
        "LAT,Longitude,Note\r\n"
        '45.0001,7.0002,"big, red"\r\n'
        "\r\n"
        "   \r\n"
        "45.0003,7.0001,small\r\n"
        "\r\n"
    )
    s = read_survey(write(tmp_path, "s.csv", text.encode("utf-8")))
    assert s.ids == ("1", "2")  # no id column: numbered by row
    assert s.lines == (3, 6)
    assert s.attributes == ({"Note": "big, red"}, {"Note": "small"})
    np.testing.assert_allclose(s.sigma, 0.0)
    np.testing.assert_allclose(s.alt, 0.0)


@pytest.mark.parametrize("delimiter", [";", "\t"])
def test_other_delimiters(tmp_path, delimiter):
    rows = ["id", "lat", "lon"], ["a", "45.0", "7.0"], ["b", "45.001", "7.001"]
    s = read_survey(write(tmp_path, "s.csv", "\n".join(delimiter.join(r) for r in rows) + "\n"))
    assert s.ids == ("a", "b")
    assert s.xy[1, 1] == pytest.approx(111.13, abs=0.01)


def test_utf16_file(tmp_path):
    s = read_survey(write(tmp_path, "s.csv", "lat,lon\n45,7\n".encode("utf-16")))
    assert s.lat.tolist() == [45.0]


def test_local_xy_needs_origin_and_keeps_coordinates(tmp_path):
    path = write(tmp_path, "local.csv", "id,x,y,sigma\nw1,1.5,2.0,0.01\nw2,-3.0,40.0,0.02\n")
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert err.value.file == str(path) and "origin" in str(err.value)
    origin = Origin(48.0, 11.0, 500.0)
    s = read_survey(path, origin=origin)
    assert s.xy.tolist() == [[1.5, 2.0], [-3.0, 40.0]]
    x, y, _ = EnuFrame(origin).to_enu(s.lat, s.lon, s.alt)
    np.testing.assert_allclose(np.column_stack([x, y]), s.xy, atol=1e-6)


def test_projected_easting_northing(tmp_path):
    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32633", always_xy=True)
    lat = np.array([45.8040, 45.8043])
    lon = np.array([15.9650, 15.9655])
    e, n = to_utm.transform(lon, lat)
    text = "Easting,Northing\n" + "".join(f"{a:.4f},{b:.4f}\n" for a, b in zip(e, n, strict=True))
    path = write(tmp_path, "utm.csv", text)
    s = read_survey(path, crs="EPSG:32633")
    np.testing.assert_allclose(s.lat, lat, atol=1e-8)
    np.testing.assert_allclose(s.lon, lon, atol=1e-8)
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert "crs" in str(err.value) and err.value.column == "Easting"
    with pytest.raises(InputError) as err:
        read_survey(path, crs="EPSG:4326")
    assert "not projected" in str(err.value)
    with pytest.raises(InputError) as err:
        read_survey(path, crs="EPSG:nonsense")
    assert "unknown crs" in str(err.value)


def test_lat_lon_with_projected_crs_rejected(tmp_path):
    path = write(tmp_path, "s.csv", "lat,lon\n45,7\n")
    with pytest.raises(InputError, match="projected but the columns are lat/lon"):
        read_survey(path, crs="EPSG:32633")


def test_geojson_ids_from_feature_id_or_index(tmp_path):
    fc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "id": "f-1",
                "properties": {"h_acc": 0.03},
                "geometry": {"type": "Point", "coordinates": [7.0, 45.0]},
            },
            {
                "type": "Feature",
                "properties": None,
                "geometry": {"type": "Point", "coordinates": [7.001, 45.001, 3.0]},
            },
        ],
    }
    s = read_survey(write(tmp_path, "w.geojson", json.dumps(fc)))
    assert s.ids == ("f-1", "2")
    assert s.sigma.tolist() == [0.03, 0.0]
    assert s.alt.tolist() == [3.0, 3.0]  # no height: the origin's (the median of the known)


def test_geojson_detected_by_content(tmp_path):
    fc = {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": {},
                "geometry": {"type": "Point", "coordinates": [7, 45]},
            }
        ],
    }
    s = read_survey(write(tmp_path, "weeds.dat", json.dumps(fc)))
    assert s.format == "geojson"


def test_arrays_are_read_only():
    s = read_survey(DATA / "survey_latlon.csv")
    with pytest.raises(ValueError):
        s.xy[0, 0] = 1.0


# --- bad CSV: file, line, column -------------------------------------------------------------

BAD_CSV = [
    # (content, line, column, fragment)
    ("id,latitude,lng2\n1,45,7\n", 1, None, "accepted names: lon, lng, long, longitude"),
    ("id,latitud,lon\n1,45,7\n", 1, None, "did you mean 'latitude' for 'latitud'"),
    ("id,lat,lon\n1,45,7\n2,forty,7\n", 3, "lat", "'forty' is not a number"),
    ("id,lat,lon\n1,45,7\n2,45,NaN\n", 3, "lon", "finite"),
    ("id,lat,lon\n1,45,inf\n", 2, "lon", "finite"),
    ("id,Lat,lon\n1,45,7\n\n2,91,7\n", 4, "Lat", "outside [-90, 90]"),
    ("id,lat,lon\n1,45,-180.5\n", 2, "lon", "outside [-180, 180]"),
    ("id,lat,lon,h_acc\n1,45,7,0.1\n2,45,7,-0.1\n", 3, "h_acc", "negative"),
    ("id,lat,lon\n1,45,7\n2,45\n", 3, None, "2 fields but the header has 3"),
    ("id,lat,lon\n1,45,7\n2,,7\n", 3, "lat", "empty value"),
    ("id,lat,lon\n1,45,7\n,45,7\n", 3, "id", "empty id"),
    ("\n\nid,lat,lon\nA,45,7\nB,45,7\n\nA,45.1,7\n", 7, "id", "first on line 4"),
    ("id;lat;lon\n1;45,5;7\n", 2, "lat", "decimal separator"),
    ("id,lat,latitude,lon\n1,45,45,7\n", 1, "latitude", "both give lat"),
    ("id,lat,lon,lat\n1,45,7,45\n", 1, "lat", "appears twice"),
    ('id,lat,lon\n1,"45,7\n', None, None, "malformed CSV"),
]


@pytest.mark.parametrize(("content", "line", "column", "fragment"), BAD_CSV)
def test_bad_csv(tmp_path, content, line, column, fragment):
    path = write(tmp_path, "bad.csv", content)
    with pytest.raises(InputError) as err:
        read_survey(path)
    e = err.value
    assert e.file == str(path)
    if line is not None:
        assert e.line == line
    assert e.column == column
    assert fragment in str(e)
    assert str(path) in str(e)


@pytest.mark.parametrize(
    ("content", "fragment"),
    [(b"", "empty file"), (b"\xef\xbb\xbf\n\n  \n", "empty file"), (b"id,lat,lon\n\n", "no weeds")],
)
def test_empty_inputs(tmp_path, content, fragment):
    path = write(tmp_path, "empty.csv", content)
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert err.value.file == str(path) and fragment in str(err.value)


def test_not_utf8_names_line(tmp_path):
    path = write(tmp_path, "latin.csv", b"id,lat,lon\n1,45,7\nm\xfcller,45,7\n")
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert err.value.line == 3 and "UTF-8" in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError) as err:
        read_survey(tmp_path / "none.csv")
    assert err.value.file == str(tmp_path / "none.csv")


# --- bad GeoJSON ---------------------------------------------------------------------------


def point(coords, **props):
    return {
        "type": "Feature",
        "properties": props,
        "geometry": {"type": "Point", "coordinates": coords},
    }


BAD_GEOJSON = [
    # (document, column, fragment)
    (
        {
            "type": "FeatureCollection",
            "features": [
                point([7, 45]),
                {
                    "type": "Feature",
                    "properties": {},
                    "geometry": {"type": "LineString", "coordinates": [[7, 45], [7, 46]]},
                },
            ],
        },
        "geometry",
        "features[1] has geometry 'LineString'",
    ),
    (
        {"type": "FeatureCollection", "features": [point([7, 45]), point([7, 95])]},
        "coordinates[1]",
        "features[1]: latitude 95.0",
    ),
    ({"type": "FeatureCollection", "features": [point([7])]}, "coordinates", "features[0]"),
    (
        {"type": "FeatureCollection", "features": [point([7, "45"])]},
        "coordinates[1]",
        "not a finite number",
    ),
    (
        {"type": "FeatureCollection", "features": [point([7, 45], sigma=-1)]},
        "properties.sigma",
        "features[0]: sigma -1 m is negative",
    ),
    (
        {"type": "FeatureCollection", "features": [point([7, 45], id="a"), point([7, 45], id="a")]},
        "properties.id",
        "features[1]: duplicate id 'a' (first on features[0])",
    ),
    ({"type": "FeatureCollection", "features": []}, None, "no features"),
    ({"type": "Polygon", "coordinates": []}, None, "FeatureCollection of Points"),
    (
        {
            "type": "FeatureCollection",
            "features": [point([7, 45])],
            "crs": {"type": "name", "properties": {"name": "EPSG:32633"}},
        },
        "crs",
        "not supported",
    ),
]


@pytest.mark.parametrize(("doc", "column", "fragment"), BAD_GEOJSON)
def test_bad_geojson(tmp_path, doc, column, fragment):
    path = write(tmp_path, "bad.geojson", json.dumps(doc))
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert err.value.file == str(path)
    assert err.value.column == column
    assert fragment in str(err.value)


def test_invalid_json_names_line(tmp_path):
    path = write(tmp_path, "bad.geojson", '{"type": "FeatureCollection",\n "features": [\n  ,]}\n')
    with pytest.raises(InputError) as err:
        read_survey(path)
    assert err.value.file == str(path) and err.value.line == 3


def test_crs_option_with_geojson_rejected():
    with pytest.raises(InputError, match="RFC 7946"):
        read_survey(DATA / "survey_points.geojson", crs="EPSG:32633")
    assert len(read_survey(DATA / "survey_points.geojson", crs="EPSG:4326")) == 4
