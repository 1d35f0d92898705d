"""mission.geo against values computed here from the WGS84 definitions, independently of PROJ."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.errors import InputError
from mission.geo import EnuFrame, Origin

A = 6378137.0  # WGS84 semi-major axis, m
F = 1.0 / 298.257223563  # WGS84 flattening
E2 = F * (2.0 - F)  # first eccentricity squared


def prime_vertical_radius(lat_deg: float) -> float:
    s = math.sin(math.radians(lat_deg))
    return A / math.sqrt(1.0 - E2 * s * s)


def meridian_arc(lat0_deg: float, lat1_deg: float, n: int = 1000) -> float:
    """Meridian arc length by Simpson integration of M(phi) = a(1-e^2)/(1-e^2 sin^2 phi)^1.5."""
    phi = np.linspace(math.radians(lat0_deg), math.radians(lat1_deg), 2 * n + 1)
    m = A * (1.0 - E2) / (1.0 - E2 * np.sin(phi) ** 2) ** 1.5
    h = (phi[-1] - phi[0]) / (2 * n)
    return float(h / 3.0 * (m[0] + m[-1] + 4.0 * m[1:-1:2].sum() + 2.0 * m[2:-1:2].sum()))


def ecef(lat_deg, lon_deg, h):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = A / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
    return np.array(
        [
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - E2) + h) * np.sin(lat),
        ]
    )


def enu_by_rotation(origin: Origin, lat_deg, lon_deg, h) -> np.ndarray:
    """Textbook ECEF -> ENU: rotate the ECEF difference into the origin's tangent frame."""
    phi, lam = math.radians(origin.lat), math.radians(origin.lon)
    rot = np.array(
        [
            [-math.sin(lam), math.cos(lam), 0.0],
            [-math.sin(phi) * math.cos(lam), -math.sin(phi) * math.sin(lam), math.cos(phi)],
            [math.cos(phi) * math.cos(lam), math.cos(phi) * math.sin(lam), math.sin(phi)],
        ]
    )
    p = ecef(lat_deg, lon_deg, h).reshape(3, -1)
    p0 = ecef(origin.lat, origin.lon, origin.alt).reshape(3, 1)
    return (rot @ (p - p0)).squeeze()


def test_origin_maps_to_zero():
    origin = Origin(52.2, 5.9, 17.0)
    x, y, z = EnuFrame(origin).to_enu(origin.lat, origin.lon, origin.alt)
    assert abs(x) < 1e-9 and abs(y) < 1e-9 and abs(z) < 1e-9


def test_north_offset_matches_meridian_arc():
    frame = EnuFrame(Origin(45.0, 7.0))
    x, y, z = frame.to_enu(45.001, 7.0)
    expected = meridian_arc(45.0, 45.001)
    assert expected == pytest.approx(111.13, abs=0.01)  # sanity of the reference itself
    assert float(y) == pytest.approx(expected, abs=1e-6)
    assert abs(float(x)) < 1e-6
    # The chord dips below the tangent plane by about s^2 / (2 M).
    assert float(z) == pytest.approx(-(expected**2) / (2 * prime_vertical_radius(45.0)), rel=0.01)


def test_one_km_east_on_ellipsoid_has_curvature_drop():
    frame = EnuFrame(Origin(45.0, 7.0))
    lat, lon, h = frame.to_geodetic(1000.0, 0.0, 0.0)
    drop = 1000.0**2 / (2.0 * prime_vertical_radius(45.0))
    assert drop == pytest.approx(0.0783, abs=1e-4)
    assert float(h) == pytest.approx(drop, rel=1e-3)  # the tangent plane lies above the ellipsoid
    x, y, z = frame.to_enu(lat, lon, 0.0)
    assert float(x) == pytest.approx(1000.0, abs=1e-4)
    assert float(z) == pytest.approx(-drop, rel=1e-3)


@pytest.mark.parametrize(
    "origin",
    [Origin(45.0, 7.0), Origin(-33.9, 151.2, 50.0), Origin(64.1, -21.9, -10.0), Origin(0.0, 0.0)],
)
def test_matches_hand_computed_ecef_rotation(origin):
    rng = np.random.default_rng(7)
    lat = origin.lat + rng.uniform(-0.02, 0.02, 20)
    lon = origin.lon + rng.uniform(-0.02, 0.02, 20)
    h = rng.uniform(-30.0, 30.0, 20)
    x, y, z = EnuFrame(origin).to_enu(lat, lon, h)
    expected = enu_by_rotation(origin, lat, lon, h)
    np.testing.assert_allclose(np.vstack([x, y, z]), expected, atol=1e-6)


def test_round_trip():
    frame = EnuFrame(Origin(48.1, 11.6, 520.0))
    rng = np.random.default_rng(1)
    x = rng.uniform(-3000, 3000, 200)
    y = rng.uniform(-3000, 3000, 200)
    z = rng.uniform(-50, 50, 200)
    lat, lon, h = frame.to_geodetic(x, y, z)
    x2, y2, z2 = frame.to_enu(lat, lon, h)
    np.testing.assert_allclose(np.vstack([x2, y2, z2]), np.vstack([x, y, z]), atol=1e-6)
    lat2, lon2, h2 = frame.to_geodetic(x2, y2, z2)
    np.testing.assert_allclose(lat2, lat, atol=1e-9)
    np.testing.assert_allclose(lon2, lon, atol=1e-9)
    np.testing.assert_allclose(h2, h, atol=1e-6)


def test_antimeridian_is_continuous():
    frame = EnuFrame(Origin(10.0, 179.9995))
    x, y, _ = frame.to_enu(10.0, -179.9995)
    expected = enu_by_rotation(frame.origin, 10.0, -179.9995, 0.0)
    assert float(x) == pytest.approx(expected[0], abs=1e-6)
    assert 100.0 < float(x) < 115.0  # ~0.001 deg of longitude east, not ~360 deg west


def test_vectorised_shapes_and_default_altitude():
    frame = EnuFrame(Origin(45.0, 7.0, 500.0))
    lat = np.full((3, 4), 45.0005)
    lon = np.full((3, 4), 7.0005)
    x, y, z = frame.to_enu(lat, lon)
    assert x.shape == y.shape == z.shape == (3, 4)
    x1, y1, z1 = frame.to_enu(45.0005, 7.0005, 500.0)  # default: the origin's height
    assert np.all(x == x1) and np.all(y == y1) and np.all(z == z1)
    assert lat[0, 0] == 45.0005  # inputs untouched


def test_horizontal_round_trip_without_heights_at_a_high_origin():
    """Plan (x, y) -> lat/lon -> (x, y) with no heights carried: back to micrometres, even at
    500 m and 1 km out (height 0 as the default would put it 7.8 cm off)."""
    frame = EnuFrame(Origin(45.0, 7.0, 500.0))
    lat, lon, _ = frame.to_geodetic(np.array([1000.0, 0.0, -700.0]), np.array([0.0, 1000.0, 300.0]))
    x, y, _ = frame.to_enu(lat, lon)
    np.testing.assert_allclose(x, [1000.0, 0.0, -700.0], atol=2e-5)
    np.testing.assert_allclose(y, [0.0, 1000.0, 300.0], atol=2e-5)


@pytest.mark.parametrize(
    ("text", "expected"),
    [("45,7", Origin(45.0, 7.0, 0.0)), (" -33.5 , 151.25 , 12.5 ", Origin(-33.5, 151.25, 12.5))],
)
def test_origin_parse(text, expected):
    assert Origin.parse(text) == expected


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("45", "LAT,LON"),
        ("45,7,1,2", "LAT,LON"),
        ("45,,1", "LAT,LON"),
        ("north,7", "latitude 'north'"),
        ("45,east", "longitude 'east'"),
        ("91,7", "outside [-90, 90]"),
        ("45,-181", "outside [-180, 180]"),
        ("nan,7", "finite"),
        ("45,7,inf", "finite"),
    ],
)
def test_origin_parse_rejects(text, fragment):
    with pytest.raises(InputError) as err:
        Origin.parse(text)
    assert fragment in str(err.value)


@settings(max_examples=150, deadline=None)
@given(
    lat0=st.floats(-89.0, 89.0),
    lon0=st.floats(-180.0, 180.0),
    h0=st.floats(-100.0, 3000.0),
    x=st.floats(-5000.0, 5000.0),
    y=st.floats(-5000.0, 5000.0),
    z=st.floats(-200.0, 200.0),
)
def test_property_inverse_and_rotation_agree_everywhere(lat0, lon0, h0, x, y, z):
    origin = Origin(lat0, lon0, h0)
    frame = EnuFrame(origin)
    lat, lon, h = frame.to_geodetic(x, y, z)
    assert -90.0 <= float(lat) <= 90.0 and -180.0 <= float(lon) <= 180.0
    np.testing.assert_allclose(enu_by_rotation(origin, lat, lon, h), [x, y, z], atol=1e-5)
    back = frame.to_enu(lat, lon, h)
    np.testing.assert_allclose([float(v) for v in back], [x, y, z], atol=1e-6)
