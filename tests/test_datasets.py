"""planner.datasets and `mission datasets`: the regenerated thesis benchmarks."""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, shape
from shapely.ops import unary_union

from planner import datasets as ds
from planner.obstacles.cspace import mark_unreachable_in_grown
from planner.params import PlanParams

PARAMS = PlanParams()
ROOT = Path(__file__).resolve().parents[1]


def test_determinism():
    for n, case in [(250, 1), (2000, 3), (10000, 4)]:
        a, b = ds.generate(n, case), ds.generate(n, case)
        np.testing.assert_array_equal(a, b)
        assert ds.sha256_of_points(a) == ds.sha256_of_points(b)
    np.testing.assert_array_equal(ds.obstacle_weeds(), ds.obstacle_weeds())


def test_sizes_field_and_distinct_datasets():
    hashes = set()
    for n, case in itertools.product(ds.SIZES, ds.CASES):
        xy = ds.generate(n, case)
        assert xy.shape == (n, 2)
        assert np.all(np.isfinite(xy))
        assert np.all((xy >= 0) & (xy <= ds.FIELD_SIZE_M))
        hashes.add(ds.sha256_of_points(xy))
    assert len(hashes) == len(ds.SIZES) * len(ds.CASES)
    assert len(set(ds.SEEDS.values())) == len(ds.SEEDS) == 24
    with pytest.raises(ValueError):
        ds.generate(300, 1)


@pytest.mark.parametrize("case", [2, 3, 4])
def test_cluster_shares_and_parameters(case):
    clusters = ds.CLUSTERS[case]
    assert len(clusters) == {2: 4, 3: 6, 4: 10}[case]
    assert len({(mx, my) for mx, my, _ in clusters}) == len(clusters)  # distinct means
    assert len({s for _, _, s in clusters}) == len(clusters)  # distinct variances
    for n in ds.SIZES:
        xy, label = ds.generate_with_labels(n, case)
        assert np.sum(label == -1) == round(0.2 * n)
        counts = np.bincount(label[label >= 0], minlength=len(clusters))
        assert counts.sum() == n - round(0.2 * n) and counts.max() - counts.min() <= 1
    xy, label = ds.generate_with_labels(10000, case)
    for k, (mx, my, sigma) in enumerate(clusters):
        p = xy[label == k]
        assert np.linalg.norm(p.mean(axis=0) - [mx, my]) < 0.3 * sigma
        assert 0.85 < p.std(axis=0).mean() / sigma < 1.15
    u = xy[label == -1]
    assert np.all(np.abs(u.mean(axis=0) - 60.0) < 5.0)  # the uniform part covers the field


def test_case1_is_uniform():
    xy, label = ds.generate_with_labels(10000, 1)
    assert np.all(label == -1)
    hist, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=4, range=[[0, 120], [0, 120]])
    assert hist.min() > 0.8 * 10000 / 16


def test_docs_hash_table_matches_generator():
    text = (ROOT / "docs" / "datasets.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| (\d+) \| (\d) \| (\d+) \| `([0-9a-f]{64})` \|$", text, re.M)
    assert len(rows) == 24
    for n, case, seed, digest in rows:
        assert ds.SEEDS[(int(n), int(case))] == int(seed)
        assert ds.sha256_of_points(ds.generate(int(n), int(case))) == digest
    obstacle = re.search(r"^\| obstacle weeds \| - \| (\d+) \| `([0-9a-f]{64})` \|$", text, re.M)
    assert obstacle and int(obstacle[1]) == ds.OBSTACLE_SEED
    assert ds.sha256_of_points(ds.obstacle_weeds()) == obstacle[2]


def test_sha256_of_points_is_canonical():
    xy = np.array([[1.0, 2.5], [0.0, -0.0]])
    expected = hashlib.sha256(b"1.000000,2.500000\n0.000000,0.000000\n").hexdigest()
    assert ds.sha256_of_points(xy) == expected
    assert ds.sha256_of_points(xy + 1e-9) == expected  # below the micrometre


def test_thesis_problem():
    problem = ds.thesis_problem(500, 2, PARAMS)
    assert problem.weeds.ids == tuple(str(i) for i in range(1, 501))
    np.testing.assert_array_equal(problem.weeds.xy, ds.generate(500, 2))
    assert np.all(problem.weeds.sigma == 0) and problem.unreachable == ()
    assert problem.start == ds.THESIS_START
    assert math.isclose(math.degrees(problem.start.yaw), 120.0)
    assert problem.field.bounds == (-6.0, -6.0, 126.0, 126.0)
    assert problem.field.contains(Point(problem.start.x, problem.start.y))
    assert ds.thesis_field(0.0).area == 120.0 * 120.0


def test_obstacle_sets_follow_the_thesis():
    sets = ds.obstacle_sets()
    assert sorted(sets) == [1, 2, 3, 4, 5]
    assert [len(sets[k]) for k in range(1, 6)] == [1, 2, 3, 6, 6]

    def is_rect(p: Polygon, a: float, b: float) -> bool:
        return math.isclose(p.area, a * b) and math.isclose(p.minimum_rotated_rectangle.area, a * b)

    def convex(p: Polygon) -> bool:
        return math.isclose(p.convex_hull.area, p.area)

    def elongation(p: Polygon) -> float:
        x, y = p.minimum_rotated_rectangle.exterior.coords.xy
        sides = sorted(math.dist((x[i], y[i]), (x[i + 1], y[i + 1])) for i in range(2))
        return sides[1] / sides[0]

    assert is_rect(sets[1][0], 10, 10)
    assert is_rect(sets[2][0], 10, 10) and is_rect(sets[2][1], 4, 4)
    for k in (3, 4):
        assert all(convex(p) for p in sets[k])
        assert len({round(p.area, 3) for p in sets[k]}) == len(sets[k])  # distinct sizes
    assert sum(not convex(p) for p in sets[5]) >= 2
    assert max(elongation(p) for p in sets[5]) > 15


@pytest.mark.parametrize("set_id", [1, 2, 3, 4, 5])
def test_obstacle_set_geometry_is_plannable(set_id):
    polys = ds.obstacle_sets()[set_id]
    margin = PARAMS.obstacles.safe_margin_m
    turn = PARAMS.robot.turning_radius_m
    grown = [p.buffer(margin) for p in polys]
    assert all(p.is_valid and not p.is_empty for p in polys)
    area_core = ds.OBSTACLE_AREA.buffer(-2 * turn)
    assert all(area_core.contains(g) for g in grown)
    for a, b in itertools.combinations(grown, 2):
        assert a.distance(b) >= 2 * turn
    # Start clear: both turning circles of the start pose and some room beyond.
    start = ds.OBSTACLE_START
    assert math.isclose(math.degrees(start.yaw), 45.0) and (start.x, start.y) == (60.0, 1.0)
    assert unary_union(grown).distance(Point(start.x, start.y)) > 3 * turn
    # Free space (grown obstacles grown again by R) stays in one piece.
    free = ds.OBSTACLE_AREA.difference(unary_union(grown).buffer(turn))
    assert free.geom_type == "Polygon"


def test_obstacle_weeds():
    xy, label = ds.obstacle_weeds_with_labels()
    assert xy.shape == (2000, 2)
    assert np.all(shapely.contains_xy(ds.OBSTACLE_AREA, xy[:, 0], xy[:, 1]))
    assert np.sum(label >= 0) == round(0.6 * 2000)


@pytest.mark.parametrize("set_id", [1, 3, 5])
def test_obstacle_problem_marks_weeds_inside_obstacles(set_id):
    problem = ds.obstacle_problem(set_id, PARAMS)
    raw = ds.obstacle_sets()[set_id]
    assert math.isclose(problem.obstacles.area, sum(p.area for p in raw))  # raw, not grown
    assert problem.field.equals(ds.OBSTACLE_AREA) and problem.start == ds.OBSTACLE_START
    np.testing.assert_array_equal(problem.weeds.xy, ds.obstacle_weeds())
    grown = problem.obstacles.buffer(PARAMS.obstacles.safe_margin_m)
    assert problem.unreachable, "the clusters are chosen to put weeds under obstacles"
    marked = {u.weed_index for u in problem.unreachable}
    assert len(marked) == len(problem.unreachable)
    for u in problem.unreachable:
        assert u.reason == "inside_obstacle" and u.weed_id == problem.weeds.ids[u.weed_index]
        disk = Point(problem.weeds.xy[u.weed_index]).buffer(problem.weeds.radius[u.weed_index])
        assert disk.difference(grown).area < 1e-9
    # A weed whose centre lies outside the grown obstacles is never marked.
    outside = ~shapely.contains_xy(grown, problem.weeds.xy[:, 0], problem.weeds.xy[:, 1])
    assert not marked & set(np.flatnonzero(outside).tolist())
    assert problem.reachable_mask.sum() == 2000 - len(marked)


def test_mark_unreachable_keeps_existing_entries():
    from planner.params import RobotParams
    from planner.problem import make_problem

    xy = np.array([[5.0, 5.0], [5.1, 5.0], [20.0, 20.0]])
    problem = make_problem(
        ["a", "b", "c"],
        xy,
        np.array([0.0, 0.2, 0.0]),
        ds.OBSTACLE_AREA,
        ds.OBSTACLE_START,
        RobotParams(area_confidence=0.0),  # weed b unreachable, not an area target
    )
    assert [u.reason for u in problem.unreachable] == ["uncertainty"]
    out = mark_unreachable_in_grown(problem, Point(5, 5).buffer(3))
    assert [(u.weed_index, u.reason) for u in out.unreachable] == [
        (0, "inside_obstacle"),
        (1, "uncertainty"),
    ]


# --- `mission datasets` end to end ------------------------------------------------------------


def _run(argv, capsys):
    from mission.cli import main

    rc = main(argv)
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def test_command_writes_hashed_files(tmp_path, capsys):
    from mission.geo import EnuFrame, Origin

    origin = "47.5,8.25"
    rc, out, _ = _run(["datasets", str(tmp_path), "--origin", origin, "--obstacles"], capsys)
    assert rc == 0
    printed = dict(reversed(line.split("  ")) for line in out.splitlines())
    expected = {f"thesis_{n}_case{c}.csv" for n in ds.SIZES for c in ds.CASES}
    expected |= {"field.geojson", "obstacle_weeds.csv", "obstacle_area.geojson"}
    expected |= {f"obstacle_set{k}.geojson" for k in range(1, 6)}
    assert set(printed) == expected
    for name, digest in printed.items():
        assert hashlib.sha256((tmp_path / name).read_bytes()).hexdigest() == digest
    sums = (tmp_path / "SHA256SUMS").read_text().splitlines()
    assert sorted(sums) == sorted(out.splitlines())

    frame = EnuFrame(Origin.parse(origin))
    for name, xy in [
        ("thesis_2000_case3.csv", ds.generate(2000, 3)),
        ("obstacle_weeds.csv", ds.obstacle_weeds()),
    ]:
        with open(tmp_path / name, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert list(rows[0]) == ["id", "lat", "lon"]
        assert [r["id"] for r in rows] == [str(i) for i in range(1, len(xy) + 1)]
        x, y, _ = frame.to_enu([float(r["lat"]) for r in rows], [float(r["lon"]) for r in rows])
        np.testing.assert_allclose(np.column_stack([x, y]), xy, atol=2e-4)

    def polygons(name):
        data = json.loads((tmp_path / name).read_text())
        assert data["type"] == "FeatureCollection"
        out = []
        for f in data["features"]:
            ring = np.array(f["geometry"]["coordinates"][0])
            assert np.array_equal(ring[0], ring[-1])
            x, y, _ = frame.to_enu(ring[:, 1], ring[:, 0])
            poly = Polygon(np.column_stack([x, y]))
            assert shape(f["geometry"]).exterior.is_ccw
            out.append(poly)
        return out

    (field,) = polygons("field.geojson")
    assert field.hausdorff_distance(ds.thesis_field()) < 1e-3
    (area,) = polygons("obstacle_area.geojson")
    assert area.hausdorff_distance(ds.OBSTACLE_AREA) < 1e-3
    for k, raw in ds.obstacle_sets().items():
        got = polygons(f"obstacle_set{k}.geojson")
        assert len(got) == len(raw)
        for a, b in zip(got, raw, strict=True):
            assert a.hausdorff_distance(b) < 1e-3


def test_command_default_origin_without_obstacles(tmp_path, capsys):
    rc, out, _ = _run(["datasets", str(tmp_path)], capsys)
    assert rc == 0 and len(out.splitlines()) == 25
    assert not list(tmp_path.glob("obstacle*"))
    first = (tmp_path / "thesis_250_case1.csv").read_text().splitlines()[1].split(",")
    assert abs(float(first[1]) - 45.8150) < 0.01 and abs(float(first[2]) - 15.9819) < 0.01


def test_command_rejects_bad_origin(tmp_path, capsys):
    rc, _, err = _run(["datasets", str(tmp_path / "d"), "--origin", "north"], capsys)
    assert rc == 2 and "origin" in err
    assert not (tmp_path / "d").exists()
