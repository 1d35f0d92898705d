"""mission.fieldio: field boundary and obstacles from GeoJSON into the ENU frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from mission.errors import InputError
from mission.fieldio import (
    check_weeds_in_field,
    default_field,
    polygon_to_lonlat,
    read_field,
    read_obstacles,
)
from mission.geo import EnuFrame, Origin
from mission.survey import read_survey

DATA = Path(__file__).parent / "data"
FRAME = EnuFrame(Origin(45.8040, 15.9650, 120.0))  # the fixtures' origin, see data/README.md
TOL = 2e-3  # fixtures are written to 1e-9 degrees (~0.1 mm)


def lonlat_ring(points, frame=FRAME):
    pts = np.asarray(points, dtype=float)
    lat, lon, _ = frame.to_geodetic(pts[:, 0], pts[:, 1])
    ring = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
    return ring + [ring[0]]


def feature(geometry, **props):
    return {"type": "Feature", "properties": props, "geometry": geometry}


def polygon(*rings):
    return {"type": "Polygon", "coordinates": [lonlat_ring(r) for r in rings]}


def write(tmp_path: Path, doc, name="f.geojson") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc), encoding="utf-8")
    return path


def collection(*features):
    return {"type": "FeatureCollection", "features": list(features)}


SQUARE = [(0, 0), (30, 0), (30, 30), (0, 30)]


# --- field ---------------------------------------------------------------------------------


def test_field_fixture():
    field = read_field(DATA / "field.geojson", FRAME)
    assert isinstance(field, Polygon)
    assert field.symmetric_difference(box(0, 0, 30, 30)).area < 30 * 4 * TOL
    np.testing.assert_allclose(field.bounds, (0, 0, 30, 30), atol=TOL)
    assert field.exterior.is_ccw


@pytest.mark.parametrize(
    "doc",
    [
        polygon(SQUARE),
        feature(polygon(SQUARE)),
        collection(feature(polygon(SQUARE), name="home")),
        {"type": "MultiPolygon", "coordinates": [polygon(SQUARE)["coordinates"]]},
    ],
)
def test_field_container_forms(tmp_path, doc):
    field = read_field(write(tmp_path, doc), FRAME)
    np.testing.assert_allclose(field.bounds, (0, 0, 30, 30), atol=1e-6)


def test_field_with_hole_and_clockwise_ring(tmp_path):
    hole = [(10, 10), (10, 12), (12, 12), (12, 10)]
    field = read_field(write(tmp_path, polygon(SQUARE[::-1], hole)), FRAME)
    assert field.area == pytest.approx(900 - 4, abs=1e-4)
    assert field.exterior.is_ccw and len(field.interiors) == 1


@pytest.mark.parametrize(
    ("doc", "fragment"),
    [
        (collection(feature(polygon(SQUARE)), feature(polygon(SQUARE))), "has 2 features"),
        (collection(), "has 0 features"),
        (feature({"type": "Point", "coordinates": [15.96, 45.8]}), "geometry 'Point'"),
        (feature(None), "has no geometry"),
        (polygon([(0, 0), (10, 10), (10, 0), (0, 10)]), "not a valid polygon"),
        ({"type": "Polygon", "coordinates": []}, "empty polygon"),
        (
            {"type": "Polygon", "coordinates": [[[15.9, 45.8], [15.91, 45.8], [15.9, 45.8]]]},
            "fewer than 3 distinct",
        ),
        (
            {"type": "Polygon", "coordinates": [[[200, 45], [201, 45], [201, 46], [200, 45]]]},
            "out of range",
        ),
        (
            {"type": "Polygon", "coordinates": [[[15.9, "45.8"], [15.91, 45.8], [15.9, 45.81]]]},
            "not a finite number",
        ),
        ([1, 2, 3], "'list'"),
    ],
)
def test_bad_field(tmp_path, doc, fragment):
    path = write(tmp_path, doc)
    with pytest.raises(InputError) as err:
        read_field(path, FRAME)
    assert err.value.file == str(path)
    assert fragment in str(err.value)


def test_bad_json_names_line(tmp_path):
    path = write(tmp_path, '{\n  "type": "Polygon",\n  "coordinates": [[1, 2],,]\n}\n')
    with pytest.raises(InputError) as err:
        read_field(path, FRAME)
    assert err.value.file == str(path) and err.value.line == 3


def test_default_field():
    xy = np.array([[5.0, 4.0], [20.0, 15.0], [8.0, 22.0]])
    field = default_field(xy, 6.0)
    assert field.bounds == (-1.0, -2.0, 26.0, 28.0)
    with pytest.raises(InputError):
        default_field(np.zeros((0, 2)), 6.0)
    with pytest.raises(InputError):
        default_field(xy, -1.0)


# --- obstacles -----------------------------------------------------------------------------


def test_obstacles_fixture_repairs_merges_and_warns():
    field = read_field(DATA / "field.geojson", FRAME)
    obs = read_obstacles(DATA / "obstacles.geojson", FRAME, field)
    # L shed 1, bow-tie repaired into 2 triangles, 2 tanks, far tree 1.
    assert obs.names == (
        "concave shed",
        "bow-tie pond",
        "bow-tie pond",
        "tank A",
        "tank B",
        "far tree",
    )
    assert len(obs) == 6 and all(p.is_valid for p in obs.polygons)
    shed = obs.polygons[0]
    assert shed.area == pytest.approx(7.0, abs=0.01)
    assert shed.convex_hull.area > shed.area + 1.0  # concave, kept as drawn
    assert obs.polygons[1].area + obs.polygons[2].area == pytest.approx(2.0, abs=0.01)
    # Union: 7 + 2 + (16 + 16 - 4 overlap) + 4.
    assert obs.geometry.area == pytest.approx(41.0, abs=0.05)
    assert obs.geometry.is_valid
    text = "\n".join(obs.warnings)
    assert "features[1] ('bow-tie pond') was invalid" in text and "make_valid" in text
    assert "'tank A' and 'tank B' overlap" in text
    assert "features[4] ('far tree') lies outside the field" in text
    assert len(obs.warnings) == 3


def test_obstacles_without_field_do_not_warn_outside():
    obs = read_obstacles(DATA / "obstacles.geojson", FRAME)
    assert not any("outside" in w for w in obs.warnings)


def test_multipolygon_crossing_the_field_edge(tmp_path):
    doc = collection(
        feature(
            {
                "type": "MultiPolygon",
                "coordinates": [
                    polygon([(1, 1), (3, 1), (3, 3), (1, 3)])["coordinates"],
                    polygon([(28, 10), (33, 10), (33, 12), (28, 12)])["coordinates"],
                ],
            },
            name="rocks",
        )
    )
    obs = read_obstacles(write(tmp_path, doc), FRAME, box(0, 0, 30, 30))
    assert obs.names == ("rocks", "rocks")
    assert obs.geometry.area == pytest.approx(4 + 10, abs=1e-4)
    assert obs.warnings == ("features[0] ('rocks') extends beyond the field boundary",)


def test_empty_obstacle_collection(tmp_path):
    obs = read_obstacles(write(tmp_path, collection()), FRAME)
    assert len(obs) == 0 and obs.geometry.is_empty and obs.warnings == ()


@pytest.mark.parametrize(
    ("bad", "fragment"),
    [
        (
            feature(
                {"type": "LineString", "coordinates": [[15.9, 45.8], [15.91, 45.8]]}, name="fence"
            ),
            "features[1] ('fence') has geometry 'LineString'",
        ),
        (feature(None, name="ghost"), "features[1] ('ghost') has no geometry"),
        (feature({"type": "Polygon", "coordinates": []}), "features[1] has an empty polygon"),
        (feature({"type": "MultiPolygon", "coordinates": []}), "features[1] has an empty geometry"),
        (feature(polygon([(0, 0), (1, 1), (2, 0), (1, 1)])), "no area left after repair"),
        ("not a feature", "features[1] is not a GeoJSON Feature"),
    ],
)
def test_bad_obstacle_feature(tmp_path, bad, fragment):
    path = write(tmp_path, collection(feature(polygon([(1, 1), (2, 1), (2, 2)])), bad))
    with pytest.raises(InputError) as err:
        read_obstacles(path, FRAME)
    assert err.value.file == str(path)
    assert fragment in str(err.value)


# --- weeds in field, back to lon/lat -------------------------------------------------------


def test_weeds_inside_field_pass():
    survey = read_survey(DATA / "survey_latlon.csv", origin=FRAME.origin)
    check_weeds_in_field(survey, read_field(DATA / "field.geojson", FRAME), "field.geojson")


def test_weed_outside_field_names_survey_line():
    survey = read_survey(DATA / "survey_latlon.csv", origin=FRAME.origin)
    small = box(0, 0, 15, 20)  # R3 (20, 15) is east of it, R4 (8, 22) north of it
    with pytest.raises(InputError) as err:
        check_weeds_in_field(survey, small, "small.geojson")
    e = err.value
    assert e.file == survey.source and e.line == 4
    assert "'R3'" in str(e) and "small.geojson" in str(e) and "2 of 4 weeds" in str(e)
    assert "5.00 m outside" in str(e)


def test_weed_in_a_field_hole_is_outside(tmp_path):
    survey = read_survey(DATA / "survey_latlon.csv", origin=FRAME.origin)
    holed = Polygon([(0, 0), (30, 0), (30, 30), (0, 30)], [[(11, 6), (14, 6), (14, 9), (11, 9)]])
    with pytest.raises(InputError) as err:
        check_weeds_in_field(survey, holed, "holed.geojson")
    assert err.value.line == 3 and "'R2'" in str(err.value)  # R2 (12.5, 7.25)
    assert "1.25 m outside" in str(err.value) and "1 of 4" in str(err.value)


def test_unnamed_obstacles_get_numbered_names(tmp_path):
    doc = collection(
        feature(polygon([(1, 1), (2, 1), (2, 2)])),
        {
            "type": "Feature",
            "id": 7,
            "properties": {},
            "geometry": polygon([(5, 5), (6, 5), (6, 6)]),
        },
    )
    assert read_obstacles(write(tmp_path, doc), FRAME).names == ("obstacle 1", "7")


def test_weed_outside_field_geojson_survey():
    survey = read_survey(DATA / "survey_points.geojson", origin=FRAME.origin)
    with pytest.raises(InputError) as err:
        check_weeds_in_field(survey, box(0, 0, 10, 30), "f.geojson")
    assert err.value.file == survey.source and "features[1]" in str(err.value)


def test_polygon_to_lonlat_round_trip(tmp_path):
    hole = [(10, 10), (10, 12), (12, 12), (12, 10)]
    doc = polygon(SQUARE, hole)
    field = read_field(write(tmp_path, doc), FRAME)
    rings = polygon_to_lonlat(field, FRAME)
    assert len(rings) == 2 and rings[0][0] == rings[0][-1]
    back = read_field(
        write(tmp_path, {"type": "Polygon", "coordinates": rings}, "b.geojson"), FRAME
    )
    assert back.symmetric_difference(field).area < 1e-6
    # RFC 7946 winding: exterior counter-clockwise in lon/lat.
    assert shapely.LinearRing(rings[0]).is_ccw and not shapely.LinearRing(rings[1]).is_ccw
    original = {tuple(np.round(p, 9)) for p in doc["coordinates"][0]}
    assert {tuple(np.round(p, 9)) for p in rings[0]} == original
