"""SightLines: the vectorised straight-move test against obstacle edges."""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

from planner.obstacles.sight import SightLines

SHAPES = MultiPolygon(
    [
        box(20.0, 20.0, 30.0, 28.0),
        Polygon([(50, 10), (70, 12), (60, 30)]),
        Polygon(
            [(5, 50), (25, 50), (25, 70), (5, 70)], holes=[[(10, 55), (20, 55), (20, 65), (10, 65)]]
        ),
    ]
)


def _reference(x, y, px, py, geom):
    """A move is blocked when it touches any polygon boundary (shapely)."""
    lines = shapely.linestrings(
        np.stack([np.broadcast_to([x, y], (len(px), 2)), np.column_stack([px, py])], axis=1)
    )
    return ~shapely.intersects(geom.boundary, lines)


def test_matches_shapely_on_random_moves():
    sight = SightLines.of(SHAPES)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x, y = rng.uniform(0.0, 80.0, 2)
        px, py = rng.uniform(-5.0, 85.0, (2, 200))
        np.testing.assert_array_equal(
            sight.clear(float(x), float(y), px, py), _reference(x, y, px, py, SHAPES)
        )


def test_far_obstacles_are_skipped_and_edge_cases():
    sight = SightLines.of(box(100.0, 100.0, 110.0, 110.0))
    assert sight.clear(0.0, 0.0, np.array([10.0, 20.0]), np.array([0.0, 5.0])).all()
    assert sight.clear(0.0, 0.0, np.zeros(0), np.zeros(0)).shape == (0,)
    # through the square, to a point inside it, and past it
    got = sight.clear(90.0, 105.0, np.array([120.0, 105.0, 95.0]), np.array([105.0, 105.0, 120.0]))
    assert got.tolist() == [False, False, True]
    empty = SightLines.of(None)
    assert empty.empty and empty.clear(0.0, 0.0, np.ones(3), np.ones(3)).all()
