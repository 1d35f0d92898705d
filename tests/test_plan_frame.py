"""The plan frame (docs/geometry.md): an exact 2-D map of latitude/longitude, heights aside.

Issue 14, part 3: weed lat/lon(/alt) -> plan frame -> waypoint lat/lon within 1 mm anywhere
within 20 km of the origin, at any height from -400 m to 5000 m; a point without a height lies
at the origin's height; surveys far from their origin are warned about or refused. Part 4:
negative numbers after --origin and --start. pyproj's own topocentric pipeline and geodesic
are the independent references.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from pyproj import Geod, Transformer

from mission.cli import build_parser, join_number_lists
from mission.cli import main as mission
from mission.errors import InputError
from mission.geo import FRAME_RADIUS_M, EnuFrame, Origin, check_extent
from mission.survey import read_survey

GEOD = Geod(ellps="WGS84")
ORIGINS = [
    Origin(48.1374, 11.5755, 520.0),  # Munich
    Origin(-37.81, 144.96, 31.0),  # Melbourne: south and east
    Origin(-12.05, -77.04, 3800.0),  # south and west, high
    Origin(64.15, -21.94, -400.0),  # far north, below the ellipsoid
]


def _random_points(origin: Origin, n: int, radius: float, seed: int):
    """Points up to ``radius`` m (geodesic) from the origin, heights -400..5000 m."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-180.0, 180.0, n)
    dist = radius * np.sqrt(rng.uniform(0.0, 1.0, n))
    lon, lat, _ = GEOD.fwd(np.full(n, origin.lon), np.full(n, origin.lat), az, dist)
    return np.asarray(lat), np.asarray(lon), rng.uniform(-400.0, 5000.0, n)


def _csv(path, lat, lon, alt=None):
    head = "id,lat,lon" + (",alt" if alt is not None else "")
    rows = [
        f"W{i},{lat[i]:.12f},{lon[i]:.12f}" + (f",{alt[i]:.3f}" if alt is not None else "")
        for i in range(len(lat))
    ]
    path.write_text(head + "\n" + "\n".join(rows) + "\n")
    return path


def _miss_m(lat0, lon0, lat1, lon1) -> np.ndarray:
    _, _, d = GEOD.inv(lon0, lat0, lon1, lat1)
    return np.asarray(d)


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"{o.lat},{o.lon},{o.alt}")
def test_survey_to_frame_to_waypoint_latlon_within_1_mm_within_20_km(tmp_path, origin):
    lat, lon, alt = _random_points(origin, 400, FRAME_RADIUS_M, seed=int(abs(origin.lat)))
    survey = read_survey(_csv(tmp_path / "s.csv", lat, lon, alt), origin=origin)
    frame = EnuFrame(origin)
    wlat, wlon, _ = frame.to_geodetic(survey.xy[:, 0], survey.xy[:, 1])  # as build_plan does
    # plan.json rounds waypoint degrees to 1e-9 (0.1 mm)
    miss = _miss_m(lat, lon, np.round(wlat, 9), np.round(wlon, 9))
    assert miss.max() < 1e-3, miss.max()
    assert _miss_m(lat, lon, wlat, wlon).max() < 1e-6  # the map itself: micrometres


@pytest.mark.parametrize("origin", ORIGINS[:2], ids=lambda o: f"{o.lat},{o.lon}")
def test_frame_is_pyproj_topocentric_at_the_origin_height(tmp_path, origin):
    """x, y are the topocentric east/north of (lat, lon, origin height): with or without a
    height in the survey (the issue: survey.py passed 0 for a missing height)."""
    lat, lon, alt = _random_points(origin, 200, 5_000.0, seed=7)
    ref = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
        f" +lat_0={origin.lat} +lon_0={origin.lon} +h_0={origin.alt}"
    )
    rx, ry, _ = ref.transform(lon, lat, np.full(lat.shape, origin.alt))
    for heights in (alt, None):
        s = read_survey(_csv(tmp_path / "s.csv", lat, lon, heights), origin=origin)
        assert np.abs(s.xy[:, 0] - rx).max() < 1e-6 and np.abs(s.xy[:, 1] - ry).max() < 1e-6
    assert np.all(s.alt == origin.alt)  # no height: the origin's


def test_issue_field_at_3800_m_without_heights_is_exact(tmp_path):
    """A 600 m x 400 m field at 3800 m surveyed without heights, origin given with its height:
    on main x, y were 40 cm off an independent conversion; now to micrometres."""
    origin = Origin(-16.5, -68.15, 3800.0)
    frame = EnuFrame(origin)
    gx, gy = np.meshgrid(np.linspace(0, 600, 7), np.linspace(0, 400, 5))
    lat, lon, _ = frame.to_geodetic(gx.ravel(), gy.ravel())
    s = read_survey(_csv(tmp_path / "s.csv", lat, lon), origin=origin)
    ref = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84"
        f" +lat_0={origin.lat} +lon_0={origin.lon} +h_0={origin.alt}"
    )
    rx, ry, _ = ref.transform(lon, lat, np.full(lat.shape, 3800.0))
    assert np.hypot(s.xy[:, 0] - rx, s.xy[:, 1] - ry).max() < 1e-6


def test_heights_do_not_move_a_point_sideways(tmp_path):
    origin = ORIGINS[0]
    lat, lon, _ = _random_points(origin, 50, FRAME_RADIUS_M, seed=3)
    low = read_survey(_csv(tmp_path / "a.csv", lat, lon, np.full(50, -400.0)), origin=origin)
    high = read_survey(_csv(tmp_path / "b.csv", lat, lon, np.full(50, 5000.0)), origin=origin)
    assert np.array_equal(low.xy, high.xy)


def test_frame_metres_are_ground_metres_to_5e_6_within_20_km():
    """The documented scale error: 1 m steps in any direction anywhere within 20 km."""
    origin = Origin(48.1374, 11.5755, 0.0)
    frame = EnuFrame(origin)
    rng = np.random.default_rng(11)
    n = 2000
    r = FRAME_RADIUS_M * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    b = rng.uniform(0, 2 * np.pi, n)
    x0, y0 = r * np.cos(a), r * np.sin(a)
    x1, y1 = x0 + np.cos(b), y0 + np.sin(b)
    la0, lo0, _ = frame.to_geodetic(x0, y0)
    la1, lo1, _ = frame.to_geodetic(x1, y1)
    ground = _miss_m(la0, lo0, la1, lo1)
    assert np.abs(ground - 1.0).max() < 5e-6


def test_a_survey_kilometres_wide_is_warned_about_naming_the_farthest_weeds():
    origin = ORIGINS[0]
    lat, lon, _ = _random_points(origin, 30, 1_500.0, seed=5)
    lon = np.append(lon, GEOD.fwd(origin.lon, origin.lat, 90.0, 7_000.0)[0])
    lat = np.append(lat, origin.lat)
    ids = [f"W{i}" for i in range(len(lat))]
    (w,) = check_extent(origin, lat, lon, ids)
    assert "W30 7.00 km" in w and "1 weed lies more than 2 km" in w
    assert check_extent(origin, lat[:-1], lon[:-1], ids[:-1]) == []


def test_origin_far_from_the_weeds_is_an_error_naming_the_option(tmp_path, capsys):
    origin = ORIGINS[0]
    lat, lon, _ = _random_points(origin, 5, 30.0, seed=9)
    survey = _csv(tmp_path / "s.csv", lat + 0.3, lon)  # ~33 km north of the origin
    out = tmp_path / "plan.json"
    argv = ["plan", str(survey), "--origin", "48.1374,11.5755", "-o", str(out), "-q"]
    assert mission(argv) == 2
    err = capsys.readouterr().err
    assert "5 weeds lie more than 20 km from the origin" in err and "--far-origin" in err
    assert re.search(r"W\d 33\.\d\d km", err), err  # the farthest, by name and distance
    assert not out.exists()
    assert mission([*argv, "--far-origin", "--planner", "graph"]) == 0
    err = capsys.readouterr().err
    assert "--far-origin" in err and "warning" in err
    plan = json.loads(out.read_text())
    assert plan["origin"]["far_origin"] is True
    assert any("--far-origin" in w for w in plan["warnings"])


def test_origin_0_0_is_refused_even_with_far_origin(tmp_path, capsys):
    """The issue: `--origin 0,0` put the waypoints ~1257 km from the weeds, plan "valid"."""
    origin = ORIGINS[0]
    lat, lon, _ = _random_points(origin, 5, 30.0, seed=9)
    survey = _csv(tmp_path / "s.csv", lat, lon)
    for extra in ([], ["--far-origin"]):
        argv = ["plan", str(survey), "--origin", "0,0", "-o", str(tmp_path / "p.json"), *extra]
        assert mission(argv) == 2
        assert "more than 200 km from the origin" in capsys.readouterr().err
    with pytest.raises(InputError, match="200 km"):
        check_extent(Origin(0.0, 0.0), lat, lon, [f"W{i}" for i in range(5)], allow_far=True)


def test_negative_numbers_after_origin_and_start_are_values():
    argv = ["plan", "s.csv", "--origin", "-37.81,144.96", "--start", "-5,3,-90", "-q"]
    args = build_parser().parse_args(join_number_lists(argv))
    assert args.origin == "-37.81,144.96" and args.start == "-5,3,-90"
    args = build_parser().parse_args(join_number_lists(["plan", "s.csv", "--origin", "-1e-3,2"]))
    assert args.origin == "-1e-3,2"
    # an option after them is still an option, `--` still ends the options
    assert join_number_lists(["plan", "--origin", "--force"]) == ["plan", "--origin", "--force"]
    assert join_number_lists(["--", "--origin", "-1,2"]) == ["--", "--origin", "-1,2"]


def test_plan_with_negative_origin_and_start_as_written(tmp_path, capsys):
    origin = Origin(-37.81, 144.96, 0.0)
    frame = EnuFrame(origin)
    x = np.array([-4.0, 0.0, 4.0, 8.0, 12.0])
    lat, lon, _ = frame.to_geodetic(x, 0.2 * np.sin(x))
    survey = _csv(tmp_path / "s.csv", lat, lon)
    out = tmp_path / "plan.json"
    argv = ["plan", str(survey), "--origin", "-37.81,144.96", "--start", "-5,3,-90"]
    assert mission([*argv, "--planner", "graph", "-o", str(out), "-q"]) == 0, (
        capsys.readouterr().err
    )
    plan = json.loads(out.read_text())
    assert plan["origin"]["lat"] == -37.81 and plan["origin"]["lon"] == 144.96
    assert plan["start"]["x"] == -5.0 and plan["start"]["y"] == 3.0
    assert plan["start"]["yaw"] == pytest.approx(-np.pi / 2)


@pytest.mark.parametrize("lat0", [0.0, 30.0, 48.1374, 70.0, -45.0])
def test_scale_error_is_radial_d2_over_2r2_and_none_across(lat0):
    """The documented metric, at several latitudes incl. the equator (where the meridian's
    radius of curvature, a(1 - e^2), is smallest and the radial error largest): 1 m steps at
    20 km, radial within d^2 / 2 M_min^2 and near it; across, 1 to 1e-8."""
    origin = Origin(lat0, 11.5755, 0.0)
    frame = EnuFrame(origin)
    a_axis, f = 6378137.0, 1 / 298.257223563
    m_min = a_axis * (1 - f * (2 - f))
    bound = FRAME_RADIUS_M**2 / (2 * m_min**2)
    ang = np.linspace(0, 2 * np.pi, 360, endpoint=False)
    x0, y0 = FRAME_RADIUS_M * np.cos(ang), FRAME_RADIUS_M * np.sin(ang)
    la0, lo0, _ = frame.to_geodetic(x0, y0)
    err = {}
    for name, b in (("radial", ang), ("across", ang + np.pi / 2)):
        la1, lo1, _ = frame.to_geodetic(x0 + np.cos(b), y0 + np.sin(b))
        err[name] = np.abs(_miss_m(la0, lo0, la1, lo1) - 1.0)
    assert err["radial"].max() < bound * 1.001 + 1e-8
    assert err["radial"].max() > 0.95 * FRAME_RADIUS_M**2 / (2 * 6400e3**2)
    assert err["across"].max() < 1e-8


def test_origin_without_alt_takes_the_weeds_median_height(tmp_path):
    origin = Origin(46.5, 8.0, 0.0)
    lat, lon, _ = _random_points(origin, 20, 500.0, seed=8)
    path = _csv(tmp_path / "high.csv", lat, lon, np.full(20, 3800.0))
    assert read_survey(path, origin=origin, origin_alt_from_weeds=True).origin.alt == 3800.0
    assert read_survey(path, origin=origin).origin.alt == 0.0  # ALT given as 0: kept
    out = tmp_path / "plan.json"
    argv = ["plan", str(path), "-o", str(out), "-q", "--origin"]
    assert mission([*argv, "46.5,8.0"]) == 0
    assert json.loads(out.read_text())["origin"]["alt"] == 3800.0
    assert mission([*argv, "46.5,8.0,100"]) == 0
    assert json.loads(out.read_text())["origin"]["alt"] == 100.0
