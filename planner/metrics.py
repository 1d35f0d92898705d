"""Plan metrics, measured on the sampled path: the same ruler for every planner.

Everything is computed from ``path.poses`` positions (never ``path.curvature`` or planner
claims). Definitions and the thesis cost model are documented in ``docs/metrics.md``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from planner.areacheck import check_regions
from planner.geometry import (
    DEGENERATE_M,
    discrete_curvature,
    segment_lengths,
    turning_angles,
    within_reach,
)
from planner.motion import cusp_samples, direction_runs, reverse_pieces
from planner.params import RobotParams
from planner.types import Path, Problem

CURVED_FRACTION = 0.05  # a piece is curved when |kappa| > CURVED_FRACTION / R
TURN_MIN_DEG = 15.0  # a curved run is a turn when it changes heading by at least this
# The thesis never defines its turn. Counting the curved runs of at least this heading change
# in our behavioral planner's paths reproduces its published turn counts (chapter 6, 24 rows,
# rms log error 0.13) and its lawnmower's; a >= 15 deg count is 2-3.4 x them (docs/metrics.md).
THESIS_TURN_MIN_DEG = 120.0


@dataclass(frozen=True)
class Metrics:
    route_length_m: float
    straight_length_m: float
    curved_length_m: float
    turns: int  # curved runs turning >= TURN_MIN_DEG
    turns_thesis: int  # curved runs turning >= THESIS_TURN_MIN_DEG: the thesis's turns
    field_time_s: float
    energy: float  # straight-metre equivalents: straight + curved_energy_factor * curved
    energy_thesis: float  # thesis: route + (curved_energy_factor - 1) * turn curve * turns_thesis
    field_time_thesis_s: float
    coverage: float  # fraction of reachable weeds within r_i of the path
    weeds: int
    targets: int
    unreachable: int
    compute_time_s: float
    reverse_length_m: float = 0.0  # driven backwards (reverse spurs), part of the straight length
    cusps: int = 0  # direction changes, each a stop

    def as_dict(self) -> dict:
        return asdict(self)


def _dedup(xy: np.ndarray) -> np.ndarray:
    """Drop duplicated samples so that zero-length pieces neither split nor join runs."""
    if len(xy) < 2:
        return xy
    keep = np.concatenate(([True], segment_lengths(xy) > DEGENERATE_M))
    return xy if keep.all() else xy[keep]  # no copy of a path without duplicates


def curved_runs(xy: np.ndarray, turning_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Maximal runs of curved pieces bending the same way, and each run's heading change.

    Returns ``(runs, dtheta)``: runs is (K, 2) of [first, last] piece index (inclusive) in
    the deduplicated polyline, dtheta (K,) the signed heading change of each run. A run's
    heading change sums the chord turns at its interior samples and at its two end samples;
    an end sample shared with an opposite-bending run counts half to each. For an arc between
    two straights this is exactly the heading change between those straights.
    """
    xy = _dedup(np.asarray(xy, dtype=float)[:, :2])
    if len(xy) < 3:
        return np.zeros((0, 2), dtype=int), np.zeros(0)
    return _curved_runs(xy, discrete_curvature(xy), turning_radius_m)


def _curved_runs(
    xy: np.ndarray, kappa: np.ndarray, turning_radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`curved_runs` of a deduplicated polyline of >= 3 samples and its
    ``discrete_curvature``."""
    sign = np.where(np.abs(kappa) > CURVED_FRACTION / turning_radius_m, np.sign(kappa), 0.0)
    # Run boundaries: where the (curved-and-signed) state changes.
    change = np.flatnonzero(np.diff(sign) != 0) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change - 1, [len(sign) - 1]))
    curved = sign[starts] != 0
    starts, ends = starts[curved], ends[curved]
    if len(starts) == 0:
        return np.zeros((0, 2), dtype=int), np.zeros(0)
    turn = turning_angles(xy)  # per sample; piece i spans samples i and i+1
    csum = np.concatenate(([0.0], np.cumsum(turn)))
    interior = csum[ends + 1] - csum[starts + 1]  # samples starts+1 .. ends
    n = len(sign)
    before = np.where(starts > 0, sign[np.maximum(starts - 1, 0)], 0.0)
    after = np.where(ends < n - 1, sign[np.minimum(ends + 1, n - 1)], 0.0)
    w_start = np.where(before != 0, 0.5, 1.0)
    w_end = np.where(after != 0, 0.5, 1.0)
    dtheta = interior + w_start * turn[starts] + w_end * turn[ends + 1]
    return np.stack([starts, ends], axis=1), dtheta


def covered_mask(path_xy: np.ndarray, problem: Problem) -> np.ndarray:
    """Weeds (all of them) whose distance to the path polyline is within r_i."""
    return within_reach(problem.weeds.xy, problem.weeds.radius, path_xy)[0]


def _curved_and_turned(xy: np.ndarray, turning_radius_m: float) -> tuple[float, np.ndarray]:
    """Curved length and |heading change| of each curved run, for one run of one direction."""
    xy = _dedup(xy)
    if len(xy) < 3:
        return 0.0, np.zeros(0)
    h = segment_lengths(xy)
    kappa = discrete_curvature(xy)
    curved = float(h[np.abs(kappa) > CURVED_FRACTION / turning_radius_m].sum())
    del h
    _, dtheta = _curved_runs(xy, kappa, turning_radius_m)  # the same curvature, once
    return curved, np.abs(dtheta)


def run_turns(path: Path, turning_radius_m: float) -> np.ndarray:
    """|heading change| (rad) of every curved run of the path, each direction run on its own:
    what ``turns`` and ``turns_thesis`` count against their thresholds."""
    poses = np.asarray(path.poses, dtype=float)
    out = [
        _curved_and_turned(poses[s0 : s1 + 1, :2], turning_radius_m)[1]
        for s0, s1, _ in direction_runs(reverse_pieces(path), len(poses))
    ]
    return np.concatenate(out) if out else np.zeros(0)


def _count_at_least(turned: np.ndarray, min_deg: float) -> int:
    return int(np.sum(turned >= np.radians(min_deg) - 1e-12))


def compute_metrics(
    path: Path,
    problem: Problem,
    robot: RobotParams,
    *,
    n_targets: int,
    n_unreachable: int,
    compute_time_s: float,
) -> Metrics:
    """Measure a path. Curvature, turns and coverage come from the samples alone.

    With reverse pieces (``path.reverse``) each run of one direction is measured on its own
    (a cusp is a stop, not a bend); reverse metres are driven at ``v_curved_mps`` and every
    cusp adds ``cusp_stop_s`` to the field time (docs/metrics.md).
    """
    poses = np.asarray(path.poses, dtype=float)
    rev = reverse_pieces(path)
    h_all = segment_lengths(poses[:, :2])
    route = float(h_all.sum())
    R = robot.turning_radius_m
    curved, reverse_curved, turned = 0.0, 0.0, []
    for s0, s1, backwards in direction_runs(rev, len(poses)):
        c, t = _curved_and_turned(poses[s0 : s1 + 1, :2], R)
        curved += c
        reverse_curved += c if backwards else 0.0
        turned.append(t)
    turned = np.concatenate(turned) if turned else np.zeros(0)
    turns = _count_at_least(turned, TURN_MIN_DEG)
    turns_thesis = _count_at_least(turned, THESIS_TURN_MIN_DEG)
    straight = route - curved
    reverse = float(h_all[rev].sum()) if len(rev) else 0.0
    cusps = int(len(cusp_samples(rev)))

    xy = _dedup(poses[:, :2])
    reach = problem.reachable_mask
    if reach.any():
        covered = covered_mask(xy, problem)
        if problem.weeds.area_mask.any():  # area targets: their regions swept (areacheck)
            check = check_regions(poses, problem.weeds, robot, reach)
            covered[check.index] = check.swept
        coverage = float(covered[reach].mean())
    else:
        coverage = 1.0

    vs, vc = robot.v_straight_mps, robot.v_curved_mps
    turn_curve = robot.thesis_turn_curve_m * turns_thesis
    return Metrics(
        route_length_m=route,
        straight_length_m=straight,
        curved_length_m=curved,
        turns=turns,
        turns_thesis=turns_thesis,
        # forward straight at v_straight, forward curved and all reverse at v_curved
        field_time_s=(straight - (reverse - reverse_curved)) / vs
        + (curved - reverse_curved) / vc
        + reverse / vc
        + cusps * robot.cusp_stop_s,
        energy=straight + robot.curved_energy_factor * curved,
        energy_thesis=route + (robot.curved_energy_factor - 1.0) * turn_curve,
        field_time_thesis_s=route / vs + (1.0 / vc - 1.0 / vs) * turn_curve,
        coverage=coverage,
        weeds=len(problem.weeds),
        targets=int(n_targets),
        unreachable=int(n_unreachable),
        compute_time_s=float(compute_time_s),
        reverse_length_m=reverse,
        cusps=cusps,
    )
