"""Headings re-chosen so that the Dubins joins of a behavioral route stay inside the field."""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely.geometry import box

from planner.behavioral.boundary import keep_inside
from planner.path import path_through

R = 2.0


def outside_samples(poses, field):
    xy = path_through(poses, R).xy
    return int(np.count_nonzero(~shapely.contains_xy(field, xy[:, 0], xy[:, 1])))


def test_turn_at_the_field_edge_gets_headings_that_stay_inside():
    field = box(-1.0, -6.0, 16.0, 6.0)
    # A line ending 1 m from the east edge, heading east, then a turn point back west.
    poses = np.array([[2.0, 0.0, 0.0], [15.0, 0.0, 0.0], [10.0, 3.0, math.pi]])
    assert outside_samples(poses, field) > 0
    fixed, left = keep_inside(poses, R, field)
    assert left == 0
    assert outside_samples(fixed, field) == 0
    np.testing.assert_array_equal(fixed[:, :2], poses[:, :2])  # positions never move
    assert fixed[0, 2] == poses[0, 2]  # nor does the first heading


def test_route_already_inside_is_unchanged():
    field = box(-10.0, -10.0, 50.0, 10.0)
    poses = np.array([[0.0, 0.0, 0.0], [10.0, 0.5, 0.05], [20.0, 0.0, -0.05]])
    fixed, left = keep_inside(poses, R, field)
    assert left == 0
    np.testing.assert_array_equal(fixed, poses)


def test_unfixable_join_is_reported():
    field = box(-1.0, -1.0, 5.0, 1.0)  # 2 m wide: heading north, no turn fits
    poses = np.array([[0.0, 0.0, math.pi / 2], [4.0, 0.0, 0.0]])
    _, left = keep_inside(poses, R, field)
    assert left == 1
