"""Corridor sweeps and the hybrid: what the strip DP claims covered is covered by the path
actually driven, fillets are true arcs, dense components are found, chunks splice in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.geometry import distance_to_polyline, vertex_curvature
from planner.optimized.corridor import CorridorSpec, _fillet_poses, _strip_dp, corridor_plan
from planner.optimized.hybrid import dense_components, reverse_chunk, splice
from planner.path import path_through

R = 2.0


def test_fillet_route_is_the_rounded_polyline() -> None:
    pts = np.array([[0.0, 0.0], [1.0, 0.1], [2.0, 0.0], [3.0, -0.15], [4.0, -0.1]])
    poses = _fillet_poses(pts, R)
    path = path_through(poses, R, step=0.01)
    # drivable, and never farther from the polyline than a 14-degree fillet cuts a corner
    assert np.abs(vertex_curvature(path.poses)).max() <= (1.0 / R) * 1.001
    dev = R * (1.0 / math.cos(math.radians(7.0)) - 1.0)
    assert distance_to_polyline(path.xy, pts).max() <= dev + 1e-6
    # no loops: the rounded polyline is shorter than the polyline itself
    assert path.length <= np.hypot(*np.diff(pts, axis=0).T).sum() + 1e-9


def test_strip_dp_coverage_claim_holds_on_the_driven_path() -> None:
    rng = np.random.default_rng(2)
    u = rng.random(60) * 30.0
    v = rng.random(60) * 1.0
    r = np.full(60, 0.25)
    spec = CorridorSpec(theta=0.0, width=1.0, du=0.7, dv=0.05, max_corner_rad=math.radians(14.0))
    us, vl, cost, covered = _strip_dp(
        u, v, r, np.full(60, 60.0), -0.3, 1.3, spec, R, 3.0, 6.0, math.radians(15.0)
    )
    assert np.isfinite(cost) and covered.sum() >= 30
    path = path_through(_fillet_poses(np.column_stack([us, vl]), R), R)
    d = distance_to_polyline(np.column_stack([u, v]), path.xy)
    assert np.all(d[covered] <= r[covered] + 1e-9)


def test_corridor_plan_misses_are_counted_honestly() -> None:
    rng = np.random.default_rng(4)
    xy = rng.random((800, 2)) * 25.0
    r = np.full(len(xy), 0.25)
    start = np.array([12.0, -1.0, math.pi / 2])
    cp = corridor_plan(
        xy,
        r,
        start,
        CorridorSpec(theta=0.0, width=0.9, du=0.7, dv=0.05, max_corner_rad=math.radians(14.0)),
        R,
        3.0,
        6.0,
        math.radians(15.0),
    )
    path = path_through(cp.route, R)
    uncovered = int((distance_to_polyline(xy, path.xy) > r).sum())
    assert uncovered <= cp.missed  # the DP's claims are conservative
    assert np.abs(vertex_curvature(path.poses)).max() <= (1.0 / R) * 1.01


def test_dense_components_separate_clusters_from_background() -> None:
    rng = np.random.default_rng(5)
    a = np.array([10.0, 10.0]) + rng.random((400, 2)) * 6
    b = np.array([40.0, 40.0]) + rng.random((400, 2)) * 6
    bg = rng.random((150, 2)) * 60
    comps = dense_components(np.vstack([a, b, bg]), cell=5.0, min_density=0.2, min_weeds=100)
    assert len(comps) == 2
    for comp in comps:
        assert np.isin(np.arange(800), comp).sum() >= 380  # (nearly) all of one cluster
        assert np.isin(np.arange(800, 950), comp).sum() <= 30  # little background


def test_splice_inserts_every_chunk_once() -> None:
    route = np.array([[0.0, 0.0, 0.0], [20.0, 0.0, 0.0], [40.0, 0.0, 0.0]])
    chunk = np.array([[25.0, 5.0, math.pi], [22.0, 5.0, math.pi]])

    def price(a, b):
        a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
        return np.hypot(*(a[..., :2] - b[..., :2]).transpose(-1, *range(a.ndim - 1)))

    out = splice(route, [chunk], price)
    assert len(out) == 5
    np.testing.assert_allclose(out[[0, -1]], route[[0, -1]])
    rev = reverse_chunk(chunk)
    inserted = out[1:-1]
    assert any(np.allclose(inserted[i : i + 2], c) for c in (chunk, rev) for i in range(2))


def _dense_strip_cost(u, v, r, penalty, v_lo, v_hi, spec, curved_weight, turn_penalty, turn_min):
    """Reference: the same DP over (previous, current) lateral index, nv^3 per station, with
    the slope limit as an inf cost instead of a band. Only its optimum is compared."""
    du = spec.du
    n_st = max(2, int(math.ceil((u.max() - u.min()) / du)) + 1)
    u0 = 0.5 * (u.min() + u.max()) - 0.5 * (n_st - 1) * du
    vs = np.linspace(v_lo, v_hi, int(round((v_hi - v_lo) / spec.dv)) + 1)
    need = r - R * (1.0 / math.cos(spec.max_corner_rad / 2.0) - 1.0) - 1e-4
    dvv = vs[None, :] - vs[:, None]
    ang = np.arctan2(dvv, du)
    length = np.where(np.abs(ang) <= spec.max_slope_rad + 1e-12, np.hypot(du, dvv), np.inf)
    k_of = np.clip(np.floor((u - u0) / du).astype(int), 0, n_st - 2)
    frac = (u - (u0 + du * k_of)) / du
    piece = np.repeat(length[None], n_st - 1, axis=0)
    for t in range(len(u)):
        at = vs[:, None] + dvv * frac[t]
        piece[k_of[t]] += np.where(np.abs(at - v[t]) > need[t], penalty[t], 0.0)
    turn = np.abs(ang[None, :, :] - ang[:, :, None])
    corner = curved_weight * R * turn + turn_penalty * (turn >= turn_min)
    corner = np.where(turn <= spec.max_corner_rad + 1e-12, corner, np.inf)
    cost = piece[0]
    for k in range(1, n_st - 1):
        cost = (cost[:, :, None] + corner).min(axis=0) + piece[k]
    return float(cost.min())


def test_banded_strip_dp_finds_the_dense_dp_optimum_and_drives_it() -> None:
    rng = np.random.default_rng(11)
    for trial in range(16):
        n = int(rng.integers(1, 40))
        width = float(rng.choice([0.6, 1.2, 1.8, 3.6]))
        u = rng.random(n) * float(rng.uniform(1.0, 20.0))
        v = rng.random(n) * width
        if trial < 4:  # weeds alternating across a wide strip: the steepest steps are used
            n, width = 6, 3.6
            u, v = 3.0 * np.arange(n), np.where(np.arange(n) % 2, width, 0.0)
        r = np.full(n, 0.25)
        pen = rng.choice([3.0, 30.0], n)
        spec = CorridorSpec(
            theta=0.0,
            width=width,
            du=float(rng.choice([0.6, 1.0])),
            dv=0.1,
            max_corner_rad=math.radians(float(rng.choice([14.9, 20.0]))),
        )
        weights = (float(rng.choice([0.0, 3.0])), float(rng.choice([0.0, 6.0])))
        args = (u, v, r, pen, -0.3, width + 0.3, spec)
        us, vl, cost, covered = _strip_dp(*args, R, *weights, math.radians(15.0))
        ref = _dense_strip_cost(*args, *weights, math.radians(15.0))
        assert cost == pytest.approx(ref, rel=1e-9, abs=1e-9), trial
        # the polyline returned costs what the DP says
        seg = np.hypot(np.diff(us), np.diff(vl))
        turn = np.abs(np.diff(np.arctan2(np.diff(vl), np.diff(us))))
        realised = (
            seg.sum()
            + (weights[0] * R * turn + weights[1] * (turn >= math.radians(15.0))).sum()
            + pen[~covered].sum()
        )
        assert realised == pytest.approx(cost, rel=1e-9, abs=1e-9), trial
        assert np.all(turn <= spec.max_corner_rad + 1e-9)


def test_a_larger_robot_gets_corners_whose_fillets_fit_between_stations() -> None:
    from planner import dubins
    from planner.optimized.corridor import fitting_corner

    radius, station = 3.0, 0.6
    rng = np.random.default_rng(5)
    xy = rng.random((400, 2)) * 20.0
    start = np.array([10.0, -1.0, math.pi / 2])

    def long_joins(corner: float) -> tuple[int, int]:
        spec = CorridorSpec(theta=0.0, width=1.8, du=station, dv=0.05, max_corner_rad=corner)
        cp = corridor_plan(xy, np.full(len(xy), 0.25), start, spec, radius, 0.0, 0.0, 1.0)
        detour = dubins.distance(cp.route[:-1], cp.route[1:], radius) - np.hypot(
            *np.diff(cp.route[:, :2], axis=0).T
        )
        return int((detour > 1.0).sum()), cp.n_strips  # loops, and the U-turns

    # 14.9 deg fillets of R = 3 m need 0.78 m: they overlap at 0.6 m stations and the route
    # doubles back in loops; the fitted corner leaves only the U-turns (and the start)
    loops, strips = long_joins(math.radians(14.9))
    assert loops > 2 * strips
    fitted = fitting_corner(station, radius, math.radians(14.9))
    assert 2.0 * radius * math.tan(fitted / 2.0) <= station - 0.05 + 1e-12
    long, strips = long_joins(fitted)
    assert long <= strips
    # the default robot is unaffected
    assert fitting_corner(station, 2.0, math.radians(14.9)) == pytest.approx(math.radians(14.9))
