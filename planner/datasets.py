"""The reference thesis's benchmark datasets, regenerated from its description.

The thesis never published its points, only how they were made (chapter 6 "Dataset
Description", chapter 7 "Simulation Setup"): a 120 m x 120 m field; 250 ... 10 000 points;
case 1 uniform, cases 2/3/4 20 % uniform + 80 % in 4/6/10 Gaussian clusters of distinct
means and variances; five obstacle sets of growing complexity over one shared distribution.
Every parameter below is frozen so that the same (size, case) always yields the same points,
on any machine: only ``Generator.random`` (PCG64 doubles) is used, normals come from an
explicit Box-Muller transform, and coordinates are rounded to the micrometre.
Hashes of the canonical serialisation (:func:`sha256_of_points`) are listed in
docs/datasets.md.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from shapely import affinity
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from planner.obstacles.cspace import mark_unreachable
from planner.params import PlanParams
from planner.problem import make_problem
from planner.types import Pose, Problem

# --- the 24 obstacle-free datasets (thesis chapter 6) ---------------------------------------

FIELD_SIZE_M = 120.0  # the field is [0, 120] x [0, 120] m
SIZES: tuple[int, ...] = (250, 500, 2000, 4000, 6000, 10000)
CASES: tuple[int, ...] = (1, 2, 3, 4)  # 1 uniform; 2/3/4: 4/6/10 clusters
UNIFORM_SHARE = 0.2  # cases 2-4: this share uniform, the rest split evenly over the clusters

# Gaussian clusters per case: (mean x, mean y, sigma) in metres, isotropic, distinct sigmas.
CLUSTERS: dict[int, tuple[tuple[float, float, float], ...]] = {
    1: (),
    2: (
        (28.0, 32.0, 4.0),
        (90.0, 28.0, 7.0),
        (32.0, 90.0, 10.0),
        (88.0, 86.0, 5.5),
    ),
    3: (
        (20.0, 24.0, 3.5),
        (62.0, 30.0, 6.0),
        (100.0, 20.0, 4.5),
        (24.0, 82.0, 8.0),
        (64.0, 96.0, 5.0),
        (98.0, 74.0, 9.0),
    ),
    4: (
        (15.0, 15.0, 2.5),
        (50.0, 18.0, 4.0),
        (95.0, 15.0, 3.0),
        (28.0, 50.0, 5.5),
        (70.0, 45.0, 3.5),
        (105.0, 52.0, 6.5),
        (18.0, 95.0, 4.5),
        (52.0, 82.0, 7.5),
        (85.0, 100.0, 3.25),
        (108.0, 108.0, 5.0),
    ),
}

# One seed per (size, case): 10 * size + case.
SEEDS: dict[tuple[int, int], int] = {
    (250, 1): 2501, (250, 2): 2502, (250, 3): 2503, (250, 4): 2504,
    (500, 1): 5001, (500, 2): 5002, (500, 3): 5003, (500, 4): 5004,
    (2000, 1): 20001, (2000, 2): 20002, (2000, 3): 20003, (2000, 4): 20004,
    (4000, 1): 40001, (4000, 2): 40002, (4000, 3): 40003, (4000, 4): 40004,
    (6000, 1): 60001, (6000, 2): 60002, (6000, 3): 60003, (6000, 4): 60004,
    (10000, 1): 100001, (10000, 2): 100002, (10000, 3): 100003, (10000, 4): 100004,
}  # fmt: skip

THESIS_START = Pose(60.0, 1.0, math.radians(120.0))  # chapter 6 Table 1
OBSTACLE_START = Pose(60.0, 1.0, math.radians(45.0))  # chapter 7 Table 1

_DECIMALS = 6  # coordinates are rounded to the micrometre
_MAX_REDRAWS = 1000  # bound on the rejection loop for points outside the field


def generate_with_labels(n: int, case: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 2) of dataset (n, case) and each point's cluster (-1: uniform part)."""
    if (n, case) not in SEEDS:
        raise ValueError(
            f"no thesis dataset ({n} points, case {case}); sizes {SIZES}, cases {CASES}"
        )
    lo, hi = np.zeros(2), np.full(2, FIELD_SIZE_M)
    return _sample(
        np.random.default_rng(SEEDS[(n, case)]),
        n,
        CLUSTERS[case],
        lo,
        hi,
        UNIFORM_SHARE if CLUSTERS[case] else 1.0,
    )


def generate(n: int, case: int) -> np.ndarray:
    """Weeds of the thesis dataset with ``n`` points and distribution ``case``, ENU metres."""
    return generate_with_labels(n, case)[0]


def thesis_field(margin_m: float = 6.0) -> Polygon:
    """The 120 m square grown by a headland margin: turns at the edge rows need the room."""
    return box(-margin_m, -margin_m, FIELD_SIZE_M + margin_m, FIELD_SIZE_M + margin_m)


def thesis_problem(n: int, case: int, params: PlanParams) -> Problem:
    xy = generate(n, case)
    return make_problem(
        ids=[str(i + 1) for i in range(len(xy))],
        xy=xy,
        sigma=None,
        field=thesis_field(params.field.headland_margin_m),
        start=THESIS_START,
        robot=params.robot,
    )


# --- the obstacle scenario (thesis chapter 7) -------------------------------------------------

OBSTACLE_AREA: Polygon = box(-2.0, 0.0, 90.0, 120.0)  # chapter 7 Table 1 "Total operational area"
OBSTACLE_WEED_BOX = (0.0, 2.0, 88.0, 118.0)  # weeds kept 2 m inside the area's edges
OBSTACLE_N_WEEDS = 2000
OBSTACLE_UNIFORM_SHARE = 0.4  # thesis: "approximately 60 percent ... clustered"
OBSTACLE_CLUSTERS: tuple[tuple[float, float, float], ...] = (
    (20.0, 30.0, 5.0),
    (62.0, 28.0, 7.0),
    (45.0, 60.0, 4.0),
    (25.0, 95.0, 8.0),
    (72.0, 92.0, 6.0),
)
OBSTACLE_SEED = 72000


def _regular(cx: float, cy: float, radius: float, sides: int, phase_deg: float = 0.0) -> Polygon:
    a = np.radians(phase_deg) + 2.0 * np.pi * np.arange(sides) / sides
    return Polygon(np.column_stack([cx + radius * np.cos(a), cy + radius * np.sin(a)]))


def _bar(cx: float, cy: float, length: float, width: float, angle_deg: float) -> Polygon:
    rect = box(cx - length / 2.0, cy - width / 2.0, cx + length / 2.0, cy + width / 2.0)
    return affinity.rotate(rect, angle_deg, origin=(cx, cy))


def obstacle_sets() -> dict[int, list[Polygon]]:
    """The five obstacle sets (raw keep-out polygons), frozen coordinates in ENU metres.

    All lie at least 4 m (two turning radii) inside the area and apart from each other once
    grown by the 1.4 m safe margin, and stay clear of the start (60, 1).
    """
    square10 = box(40.0, 55.0, 50.0, 65.0)
    square4 = box(18.0, 88.0, 22.0, 92.0)
    hexagon = _regular(62.0, 30.0, 6.0, 6)
    triangle = Polygon([(12.0, 60.0), (26.0, 58.0), (18.0, 72.0)])
    slab = _bar(45.0, 95.0, 12.0, 5.0, 25.0)
    pentagon = _regular(75.0, 80.0, 5.0, 5, 90.0)
    quad = Polygon([(10.0, 18.0), (22.0, 15.0), (25.0, 26.0), (13.0, 29.0)])
    diamond = _regular(40.0, 55.0, 4.0 * math.sqrt(2.0), 4)  # 8 m square turned 45 degrees
    long_bar = box(8.0, 74.0, 70.0, 76.5)  # 62 m x 2.5 m
    diagonal = _bar(55.0, 45.0, 45.0, 2.0, 35.0)  # 45 m x 2 m
    l_shape = Polygon(
        [(10.0, 20.0), (30.0, 20.0), (30.0, 26.0), (16.0, 26.0), (16.0, 45.0), (10.0, 45.0)]
    )
    u_shape = Polygon(
        [
            (30.0, 92.0),
            (50.0, 92.0),
            (50.0, 110.0),
            (45.0, 110.0),
            (45.0, 98.0),
            (35.0, 98.0),
            (35.0, 110.0),
            (30.0, 110.0),
        ]
    )
    chevron = Polygon([(70.0, 12.0), (84.0, 20.0), (70.0, 28.0), (74.0, 20.0)])
    pentagon5 = _regular(78.0, 100.0, 5.0, 5, 90.0)
    return {
        1: [square10],
        2: [square10, square4],
        3: [hexagon, triangle, slab],
        4: [hexagon, triangle, slab, pentagon, quad, diamond],
        5: [long_bar, diagonal, l_shape, u_shape, chevron, pentagon5],
    }


def obstacle_weeds_with_labels() -> tuple[np.ndarray, np.ndarray]:
    """The shared obstacle-scenario weeds (2000, 2) and their cluster (-1: uniform part)."""
    lo, hi = np.array(OBSTACLE_WEED_BOX[:2]), np.array(OBSTACLE_WEED_BOX[2:])
    return _sample(
        np.random.default_rng(OBSTACLE_SEED),
        OBSTACLE_N_WEEDS,
        OBSTACLE_CLUSTERS,
        lo,
        hi,
        OBSTACLE_UNIFORM_SHARE,
    )


def obstacle_weeds() -> np.ndarray:
    """One clustered distribution of 2000 weeds shared by all five obstacle sets."""
    return obstacle_weeds_with_labels()[0]


def obstacle_problem(set_id: int, params: PlanParams) -> Problem:
    """Obstacle set ``set_id`` (1-5); weeds whose disk lies in a grown obstacle are unreachable."""
    sets = obstacle_sets()
    if set_id not in sets:
        raise ValueError(f"no obstacle set {set_id}; sets are {sorted(sets)}")
    obstacles = unary_union(sets[set_id])
    xy = obstacle_weeds()
    problem = make_problem(
        ids=[str(i + 1) for i in range(len(xy))],
        xy=xy,
        sigma=None,
        field=OBSTACLE_AREA,
        start=OBSTACLE_START,
        robot=params.robot,
        obstacles=obstacles,
    )
    return mark_unreachable(problem, params)


# --- shared ------------------------------------------------------------------------------------


# --- field scale (issue 18): a 10 ha pasture, far beyond the thesis's 1.44 ha ---------------

SCALE_SIDE_M = 316.23  # a square of 10 ha
SCALE_CLUSTERS = 40  # Gaussian patches of 3-12 m sigma, like the thesis's cases 2-4 at field size
SCALE_SEED = 18


def scale_clusters(seed: int = SCALE_SEED, side_m: float = SCALE_SIDE_M):
    """The patches of :func:`generate_scale` for ``seed``: (mean x, mean y, sigma), metres."""
    rng = np.random.default_rng(seed)
    u = rng.random((SCALE_CLUSTERS, 3))
    return tuple(
        (round(10.0 + a * (side_m - 20.0), 3), round(10.0 + b * (side_m - 20.0), 3), 3.0 + 9.0 * c)
        for a, b, c in u
    )


def generate_scale(n: int, seed: int = SCALE_SEED, side_m: float = SCALE_SIDE_M) -> np.ndarray:
    """``n`` clustered weeds on a ``side_m`` square (default 10 ha), ENU metres: 20 % uniform,
    80 % in :func:`scale_clusters` patches. The patches depend on ``seed`` only, so the
    10 000 ... 200 000-weed surveys of one seed are one field at growing infestation."""
    lo, hi = np.zeros(2), np.full(2, side_m)
    rng = np.random.default_rng([seed, n])
    return _sample(rng, n, scale_clusters(seed, side_m), lo, hi, UNIFORM_SHARE)[0]


def sha256_of_points(xy: np.ndarray) -> str:
    """SHA-256 of the canonical text ``"x,y\\n"`` per point, fixed 6 decimals (micrometres)."""
    xy = np.round(np.asarray(xy, dtype=float).reshape(-1, 2), _DECIMALS) + 0.0  # no "-0"
    text = "".join(f"{x:.{_DECIMALS}f},{y:.{_DECIMALS}f}\n" for x, y in xy)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _normal(rng: np.random.Generator, k: int) -> np.ndarray:
    """k standard-normal 2-vectors by Box-Muller (Generator.normal's algorithm may change)."""
    u = rng.random((k, 2))
    rad = np.sqrt(-2.0 * np.log1p(-u[:, 0]))  # 1 - u in (0, 1]: log never sees 0
    ang = 2.0 * np.pi * u[:, 1]
    return np.column_stack([rad * np.cos(ang), rad * np.sin(ang)])


def _sample(
    rng: np.random.Generator,
    n: int,
    clusters: tuple[tuple[float, float, float], ...],
    lo: np.ndarray,
    hi: np.ndarray,
    uniform_share: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform part first, then each cluster; cluster points outside [lo, hi] are re-drawn."""
    n_uniform = n if not clusters else int(round(uniform_share * n))
    parts = [lo + rng.random((n_uniform, 2)) * (hi - lo)]
    labels = [np.full(n_uniform, -1)]
    counts = np.full(len(clusters), (n - n_uniform) // max(len(clusters), 1))
    counts[: (n - n_uniform) - int(counts.sum())] += 1
    for k, ((mx, my, sigma), count) in enumerate(zip(clusters, counts, strict=True)):
        got: list[np.ndarray] = []
        missing = int(count)
        for _ in range(_MAX_REDRAWS):
            if missing == 0:
                break
            p = np.array([mx, my]) + sigma * _normal(rng, missing)
            p = p[np.all((p >= lo) & (p <= hi), axis=1)]
            got.append(p)
            missing -= len(p)
        if missing:
            raise RuntimeError(f"cluster {k} at ({mx}, {my}) keeps falling outside the field")
        parts.extend(got)
        labels.append(np.full(int(count), k))
    xy = np.round(np.concatenate(parts), _DECIMALS)
    xy = np.clip(xy, lo, hi)  # rounding cannot push a point out of the field
    return xy, np.concatenate(labels)
