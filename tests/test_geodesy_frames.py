"""geodesy.frames.along_lateral: the one along-track / lateral formula every layer uses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from geodesy.frames import along_lateral


@pytest.mark.parametrize(
    "pose, point, expected",
    [
        ((0.0, 0.0, 0.0), (1.0, 0.0), (1.0, 0.0)),  # heading east, point ahead
        ((0.0, 0.0, 0.0), (0.0, 1.0), (0.0, 1.0)),  # north of an east-bound pose: left
        ((0.0, 0.0, math.pi / 2), (1.0, 0.0), (0.0, -1.0)),  # east of a north-bound pose: right
        ((2.0, 3.0, math.pi), (1.0, 3.0), (1.0, 0.0)),  # heading west, point to the west: ahead
        ((1.0, 1.0, -math.pi / 4), (2.0, 0.0), (math.sqrt(2.0), 0.0)),
    ],
)
def test_signs_follow_the_frame_convention(pose, point, expected) -> None:
    along, lateral = along_lateral(pose, point)
    assert (float(along), float(lateral)) == pytest.approx(expected, abs=1e-12)


def test_broadcasts_one_pose_against_many_points_and_pose_per_point() -> None:
    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 5, (20, 2))
    poses = np.column_stack([rng.uniform(-5, 5, (20, 2)), rng.uniform(-4, 4, 20)])
    a1, l1 = along_lateral(poses[0], pts)
    assert a1.shape == l1.shape == (20,)
    a2, l2 = along_lateral(poses, pts)
    for k in range(20):
        ak, lk = along_lateral(poses[k], pts[k])
        assert (a2[k], l2[k]) == pytest.approx((float(ak), float(lk)), abs=1e-12)
        ak, lk = along_lateral(poses[0], pts[k])
        assert (a1[k], l1[k]) == pytest.approx((float(ak), float(lk)), abs=1e-12)


@given(
    st.floats(-50, 50), st.floats(-50, 50), st.floats(-7, 7), st.floats(-10, 10), st.floats(-10, 10)
)
def test_going_back_to_enu_gives_the_point(
    x: float, y: float, yaw: float, a: float, lat: float
) -> None:
    """A point built `a` ahead and `lat` to the left of the pose is read back as (a, lat)."""
    px = x + a * math.cos(yaw) - lat * math.sin(yaw)
    py = y + a * math.sin(yaw) + lat * math.cos(yaw)
    along, lateral = along_lateral((x, y, yaw), (px, py))
    assert float(along) == pytest.approx(a, abs=1e-9)
    assert float(lateral) == pytest.approx(lat, abs=1e-9)


def test_rejects_misshapen_input() -> None:
    with pytest.raises(ValueError, match="poses"):
        along_lateral((0.0, 0.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="poses"):
        along_lateral((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
