"""Independent validator: is a sampled path drivable, safe, inside the field and complete?

It judges only the sampled geometry (``path.poses``, and ``path.reverse``, the direction the
path says each piece is driven in) against the problem, so it can check any planner,
including the ones that claim too much. Each check and its tolerance is documented in
``docs/metrics.md``. Sample-level findings are merged into runs of consecutive samples, so
one excursion is one violation however many samples it has.

Reverse pieces: the motion there is yaw + pi, and each run of one direction is judged as its
own curve (curvature, heading). A direction change (cusp) must be a stop on a straight: the
path folds back on itself there and bends by at most CUSP_CURVATURE_FRACTION / R at the cusp
and on either side of it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

from planner.areacheck import check_regions, region_samples
from planner.geometry import (
    BLOCK_POINTS,
    COVER_EPS_M,
    DEGENERATE_M,
    SegmentIndex,
    chord_headings,
    distance_to_polyline,
    grown_for_parts,
    segment_lengths,
    vertex_curvature,
    within_reach,
    wrap_angle,
)
from planner.motion import cusp_samples, direction_runs, reverse_pieces
from planner.obstacles.cspace import grow
from planner.params import PlanParams
from planner.types import Path, Problem, Unreachable

CURVATURE_TOL = 0.01  # relative slack on 1/R for the discrete estimate
HEADING_TOL_RAD = 0.02  # absolute slack on yaw vs chord, on top of the h/R a curve allows
FIELD_EPS_M = 1e-6  # samples may sit this far outside the field polygon
CLEARANCE_EPS_M = 1e-6  # floating-point slack on the safe margin
NEAR_ZONE_M = (
    0.1  # candidates for the exact clearance test: within margin + this (buffer error ~3 cm)
)
SPACING_EPS_M = 1e-9  # floating-point slack on max_spacing_m
GAP_FACTOR = 5.0  # a piece longer than GAP_FACTOR * max_spacing is a jump ("gap")
# Samples closer than this to the last one kept are skipped by the curvature estimate: a
# chord that short has no direction at the coordinates' precision (planner.geometry._apart).
# At 0.1 mm and coordinates within 10 km the rounding moves kappa by at most ~5e-4 1/m (0.1 % of
# 1/R at R = 2 m); a kink stays a kink (its turn moves to the neighbouring kept sample).
CURVATURE_MIN_CHORD_M = 1e-4
CUSP_CURVATURE_FRACTION = 0.05  # a cusp's straight: |kappa| <= this / R (the metrics' "curved")
KINDS = (
    "gap",
    "spacing",
    "curvature",
    "heading",
    "cusp",
    "uncovered",
    "unswept",
    "clearance",
    "outside_field",
    "bad_unreachable",
)


@dataclass(frozen=True)
class Violation:
    kind: str  # one of KINDS
    index: int  # sample index (first of the run) or weed index
    detail: str


@dataclass
class ValidationReport:
    violations: list[Violation]
    uncovered: list[int]  # weed indices neither covered nor justifiably unreachable
    min_clearance_m: float | None  # path to the raw obstacles; None without obstacles
    max_curvature: float  # max |discrete curvature| over the samples, 1/m
    max_spacing_m: float  # longest piece between consecutive samples

    @property
    def ok(self) -> bool:
        return not self.violations

    def counts(self) -> dict[str, int]:
        return dict(Counter(v.kind for v in self.violations))

    def summary(self, examples: int = 3) -> str:
        """Short human text: the headline numbers, counts per kind, a few examples."""
        clr = "-" if self.min_clearance_m is None else f"{self.min_clearance_m:.3f} m"
        head = (
            f"max spacing {self.max_spacing_m:.3f} m, max curvature {self.max_curvature:.4f} 1/m, "
            f"min clearance {clr}"
        )
        if self.ok:
            return f"valid: {head}"
        counts = self.counts()
        lines = [
            f"INVALID ({len(self.violations)} violations: "
            + ", ".join(f"{k} {counts[k]}" for k in KINDS if k in counts)
            + f"); {head}"
        ]
        for kind in KINDS:
            shown = [v for v in self.violations if v.kind == kind][:examples]
            lines += [f"  {v.kind} @{v.index}: {v.detail}" for v in shown]
        return "\n".join(lines)


def weeds_to_cover(problem: Problem, unreachable: Sequence[Unreachable]) -> np.ndarray:
    """Mask of the point weeds a path must cover: reachable ones the plan does not list
    unreachable (area targets are swept instead: :func:`areas_to_sweep`)."""
    expected = problem.reachable_mask & ~problem.weeds.area_mask
    for u in unreachable:
        if 0 <= u.weed_index < len(problem.weeds):
            expected[u.weed_index] = False
    return expected


def areas_to_sweep(problem: Problem, unreachable: Sequence[Unreachable]) -> np.ndarray:
    """Mask of the area targets whose regions the path must sweep."""
    expected = problem.reachable_mask & problem.weeds.area_mask
    for u in unreachable:
        if 0 <= u.weed_index < len(problem.weeds):
            expected[u.weed_index] = False
    return expected


def _area_violations(
    poses: np.ndarray, problem: Problem, params: PlanParams, unreachable: Sequence[Unreachable]
) -> list[Violation]:
    """Each area target's region swept by the tool and seen by the camera (planner.areacheck)."""
    weeds = problem.weeds
    check = check_regions(poses, weeds, params.robot, areas_to_sweep(problem, unreachable))
    out: list[Violation] = []
    for n, i in enumerate(check.index.tolist()):
        what = []
        if check.tool_missed[n] > 0:
            what.append(
                f"{100 * check.tool_missed[n]:.1f} % of its region beyond the tool's reach "
                f"(farthest point {check.worst_m[n]:.3f} m from the path)"
            )
        if check.camera_missed[n] > 0:
            what.append(f"{100 * check.camera_missed[n]:.1f} % never in the camera footprint")
        if what:
            rho = float(weeds.region[i])
            out.append(
                Violation(
                    "unswept", i, f"weed {weeds.ids[i]} (region {rho:.3f} m): " + "; ".join(what)
                )
            )
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[first, last] index of each run of True in a boolean array."""
    if not mask.any():
        return []
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(
        zip(np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist(), strict=True)
    )


def _sample_violations(kind: str, mask: np.ndarray, describe) -> list[Violation]:
    return [Violation(kind, s, describe(s, e)) for s, e in _runs(mask)]


def _span(s: int, e: int) -> str:
    return f"sample {s}" if s == e else f"samples {s}..{e}"


def _segments(geom: BaseGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Boundary segments of any geometry (points become zero-length segments)."""
    a, b = [], []
    for part in shapely.get_parts(geom):
        if isinstance(part, shapely.Polygon):
            rings = [part.exterior, *part.interiors]
        else:
            rings = [part]
        for ring in rings:
            c = shapely.get_coordinates(ring)
            if len(c) == 0:
                continue
            if len(c) == 1:
                c = np.vstack([c, c])
            a.append(c[:-1])
            b.append(c[1:])
    if not a:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(a), np.vstack(b)


def _min_clearance(xy: np.ndarray, raw: BaseGeometry) -> float:
    """Exact minimum distance from the path polyline to the raw obstacles (0 if it touches).

    Two segments that do not cross are nearest at an endpoint of one of them, so the minimum
    is over path samples to obstacle edges and obstacle vertices to path pieces. Cheap
    nearest-centre bounds pick the few samples that can hold the minimum.
    """
    if raw.is_empty or len(xy) == 0:
        return float("inf")
    shapely.prepare(raw)
    if shapely.intersects_xy(raw, xy[:, 0], xy[:, 1]).any():
        return 0.0
    a, b = _segments(raw)
    index = SegmentIndex(a, b)
    lower, upper = index.bounds(xy)
    cand = np.flatnonzero(lower <= upper.min())
    best = float(index.distance(xy[cand]).min())
    if len(xy) >= 2:
        verts = np.unique(np.vstack([a, b]), axis=0)
        best = min(best, float(distance_to_polyline(verts, xy).min()))
        # A piece can cross an edge only if one of its ends is within its length of it.
        h = segment_lengths(xy)
        near = np.flatnonzero(np.minimum(lower[:-1], lower[1:]) <= h)
        if len(near):
            pieces = shapely.linestrings(np.stack([xy[near], xy[near + 1]], axis=1))
            if shapely.intersects(raw, pieces).any():
                return 0.0
    return best


def _heading_errors(
    xy: np.ndarray, yaw: np.ndarray, h: np.ndarray, rev: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: is its yaw off the motion of a piece it ends (beyond h/R + the tolerance),
    and the larger of its two errors. In blocks of pieces (planner.geometry.BLOCK_POINTS):
    the half-dozen per-piece temporaries of a field-scale path were each its length; every
    value is computed per piece, and a sample's error is the maximum of its two pieces'
    (both >= 0), so blocks change nothing."""
    m = len(xy)
    off = np.zeros(m, dtype=bool)
    err = np.zeros(m)
    for s in range(0, m - 1, BLOCK_POINTS):
        t = min(s + BLOCK_POINTS, m - 1)  # pieces s .. t - 1: samples s .. t
        th = chord_headings(xy[s : t + 1])
        th = np.where(rev[s:t], wrap_angle(th + np.pi), th)  # NaN (degenerate) stays NaN
        hb = h[s:t]
        ok_piece = hb > DEGENERATE_M
        tol = hb / radius + HEADING_TOL_RAD
        err0 = np.abs(wrap_angle(yaw[s:t] - th))
        err1 = np.abs(wrap_angle(yaw[s + 1 : t + 1] - th))
        off[s:t] |= ok_piece & (err0 > tol)
        off[s + 1 : t + 1] |= ok_piece & (err1 > tol)
        err[s:t] = np.maximum(err[s:t], np.where(ok_piece, err0, 0.0))
        err[s + 1 : t + 1] = np.maximum(err[s + 1 : t + 1], np.where(ok_piece, err1, 0.0))
    return off, err


def _cusp_violations(
    xy: np.ndarray, h: np.ndarray, rev: np.ndarray, kv: np.ndarray, radius: float
) -> list[Violation]:
    """Each direction change must be a stop on a straight: the pieces meeting there are
    antiparallel (the path folds back; a flag flip on a path that drives on is no stop), and
    the samples beside it do not bend (no steering through a cusp)."""
    out: list[Violation] = []
    if len(rev) < 2:
        return out
    limit = CUSP_CURVATURE_FRACTION / radius
    th = chord_headings(xy)
    for j in cusp_samples(rev).tolist():
        if not (h[j - 1] > DEGENERATE_M and h[j] > DEGENERATE_M):
            out.append(
                Violation("cusp", j, f"sample {j}: direction changes on a zero-length piece")
            )
            continue
        fold = abs(float(wrap_angle(th[j] - th[j - 1] - np.pi)))
        k_fold = fold / (0.5 * (h[j - 1] + h[j]))
        if k_fold > limit:
            out.append(
                Violation(
                    "cusp",
                    j,
                    f"sample {j}: direction changes without a stop (the path turns by "
                    f"{np.degrees(np.pi - fold):.1f} deg there, a cusp folds back by 180)",
                )
            )
            continue
        side = max(abs(float(kv[j - 1])), abs(float(kv[min(j + 1, len(kv) - 1)])))
        if side > limit:
            out.append(
                Violation(
                    "cusp",
                    j,
                    f"sample {j}: direction changes on a curve (|kappa| {side:.4f} > "
                    f"{limit:.4f} 1/m beside it); a cusp must be on a straight",
                )
            )
    return out


def turn_room(free: BaseGeometry, radius: float) -> BaseGeometry:
    """Where a vehicle of turning radius R can turn round: the points of the free space that
    lie on some circle of radius R inside it (its morphological opening by R)."""
    if free.is_empty:
        return free
    return free.buffer(-radius).buffer(radius)


def _start_part(free: BaseGeometry, start) -> BaseGeometry:
    """The connected part(s) of the free space nearest the start (holding it when it is in F);
    parts meeting in a point are apart."""
    parts = [g for g in shapely.get_parts(free) if g.area > 0.0]
    if not parts:
        return shapely.Polygon()
    d = [g.distance(shapely.Point(start.x, start.y)) for g in parts]
    return shapely.union_all([g for g, dg in zip(parts, d, strict=True) if dg <= min(d) + 1e-9])


def _check_unreachable(
    unreachable: Sequence[Unreachable],
    problem: Problem,
    grown: BaseGeometry | None,
    turning_radius: float,
    margin: float = 0.0,
    robot_reach: float = 0.0,
) -> list[Violation]:
    """Each listed weed must be unreachable for the stated reason (see docs/metrics.md)."""
    weeds = problem.weeds
    out: list[Violation] = []
    if not unreachable:
        return out
    free = problem.field if grown is None else problem.field.difference(grown)
    room = home = None
    for u in unreachable:
        i = u.weed_index
        if not 0 <= i < len(weeds):
            out.append(Violation("bad_unreachable", i, f"weed index {i} out of range"))
            continue
        if u.weed_id != weeds.ids[i]:
            out.append(
                Violation("bad_unreachable", i, f"id {u.weed_id!r} != weed {i} id {weeds.ids[i]!r}")
            )
            continue
        r = float(weeds.radius[i])
        p = shapely.Point(weeds.xy[i])
        why = None
        if u.reason == "extracted":
            pass  # an earlier run's tool reported it extracted: its logs say so, not geometry
        elif u.reason == "uncertainty":
            if r > 0:
                why = f"r_i = {r:.3f} m > 0"
            elif weeds.area_mask[i]:
                why = "an area target: its region must be swept"
        elif u.reason == "area_blocked":
            if not weeds.area_mask[i]:
                why = "not an area target"
            else:
                reach = robot_reach
                q = region_samples(weeds.xy[i], float(weeds.region[i]))
                d = (
                    np.full(len(q), np.inf)
                    if free.is_empty
                    else shapely.distance(free, shapely.points(q))
                )
                if float(np.max(d)) <= reach + COVER_EPS_M:
                    why = f"the free field is within the tool's reach ({reach:.3f} m) of all its region"
        elif u.reason in ("inside_obstacle", "outside_field"):
            d_free = float("inf") if free.is_empty else float(free.distance(p))
            if d_free <= r + COVER_EPS_M:
                why = f"free field within r_i ({d_free:.3f} m <= {r:.3f} m)"
            elif u.reason == "inside_obstacle" and (grown is None or grown.distance(p) >= r):
                why = "r_i-disk does not reach any grown obstacle"
            elif u.reason == "outside_field" and (
                problem.field.contains(p) and problem.field.boundary.distance(p) >= r
            ):
                why = "r_i-disk lies inside the field"
        elif u.reason == "no_turn_room":
            # A forward-only vehicle must turn round somewhere near the weed to leave again;
            # no radius-R circle in the free space comes within r_i of it (a concave pocket).
            room = turn_room(free, turning_radius) if room is None else room
            d_room = float("inf") if room.is_empty else float(room.distance(p))
            if d_room <= r + COVER_EPS_M:
                why = f"a radius-R turn fits within r_i ({d_room:.3f} m <= {r:.3f} m)"
        elif u.reason == "disconnected":
            # Every path is a curve in F from the start: the disk must miss the start's part
            # (parts cut with a keep-out that contains the exact offset, as clearance has it).
            if home is None:
                split = free
                if problem.obstacles is not None and not problem.obstacles.is_empty:
                    split = problem.field.difference(grown_for_parts(problem.obstacles, margin))
                home = _start_part(split, problem.start)
            d_home = float("inf") if home.is_empty else float(home.distance(p))
            if d_home <= r + COVER_EPS_M:
                why = f"the start's part of the free space is within r_i ({d_home:.3f} m)"
        else:
            why = f"unknown reason {u.reason!r}"
        if why is not None:
            out.append(Violation("bad_unreachable", i, f"weed {weeds.ids[i]} ({u.reason}): {why}"))
    return out


def validate(
    path: Path,
    problem: Problem,
    params: PlanParams,
    unreachable: Sequence[Unreachable],
    *,
    max_spacing_m: float = 0.10,
) -> ValidationReport:
    """Check a sampled path: continuity, curvature, heading, coverage, clearance, field."""
    poses = np.asarray(path.poses, dtype=float).reshape(-1, 3)
    R = params.robot.turning_radius_m
    v: list[Violation] = []
    m = len(poses)

    bad = ~np.isfinite(poses).all(axis=1)
    if m == 0 or bad.any():
        if m == 0:
            v.append(Violation("gap", 0, "empty path"))
        v += _sample_violations("gap", bad, lambda s, e: f"{_span(s, e)}: non-finite pose")
        return ValidationReport(v, [], None, float("nan"), float("nan"))

    xy = poses[:, :2]
    yaw = poses[:, 2]
    h = segment_lengths(xy)
    max_spacing = float(h.max()) if len(h) else 0.0

    # Start: the path begins where the robot is, facing the way it faces.
    st = problem.start
    d0 = float(np.hypot(xy[0, 0] - st.x, xy[0, 1] - st.y))
    if d0 > max_spacing_m:
        v.append(Violation("gap", 0, f"first sample {d0:.3f} m from the start pose"))
    e0 = abs(float(wrap_angle(yaw[0] - st.yaw)))
    if e0 > HEADING_TOL_RAD:
        v.append(Violation("heading", 0, f"first yaw {np.degrees(e0):.2f} deg off the start yaw"))

    # Continuity and spacing (piece i joins samples i and i+1).
    gap = h > GAP_FACTOR * max_spacing_m
    spacing = (h > max_spacing_m + SPACING_EPS_M) & ~gap
    v += _sample_violations(
        "gap", gap, lambda s, e: f"{_span(s, e)}: jump of {h[s : e + 1].max():.3f} m"
    )
    v += _sample_violations(
        "spacing",
        spacing,
        lambda s, e: f"{_span(s, e)}: spacing {h[s : e + 1].max():.3f} m > {max_spacing_m:.3f} m",
    )

    # Direction of each piece; a malformed flag array is reported and read as all forward.
    try:
        rev = reverse_pieces(path)
    except ValueError as exc:
        v.append(Violation("cusp", 0, f"reverse flags: {exc}"))
        rev = np.zeros(max(m - 1, 0), dtype=bool)

    # Curvature: the turn of the chords at each sample over the local arc length, per run of
    # one direction (run ends read 0; the cusps between runs are judged below).
    kv = np.zeros(m)
    for s0, s1, _ in direction_runs(rev, m):
        k_run = vertex_curvature(xy[s0 : s1 + 1], min_chord_m=CURVATURE_MIN_CHORD_M)
        kv[s0 : s1 + 1] = np.where(np.abs(k_run) > np.abs(kv[s0 : s1 + 1]), k_run, kv[s0 : s1 + 1])
    max_curv = float(np.abs(kv).max()) if m else 0.0
    limit = (1.0 + CURVATURE_TOL) / R
    v += _sample_violations(
        "curvature",
        np.abs(kv) > limit,
        lambda s, e: f"{_span(s, e)}: |kappa| {np.abs(kv[s : e + 1]).max():.4f} > {1 / R:.4f} 1/m",
    )

    # Heading: yaw along the chord (against it on reverse pieces); a curve of radius >= R
    # allows h/R between the two.
    if m >= 2:
        off, err = _heading_errors(xy, yaw, h, rev, R)
        v += _sample_violations(
            "heading",
            off,
            lambda s, e: (
                f"{_span(s, e)}: yaw {np.degrees(err[s : e + 1].max()):.1f} deg off the motion"
            ),
        )
        del off, err  # a path's length each: gone before coverage

    v += _cusp_violations(xy, h, rev, kv, R)

    # Coverage of every reachable weed the plan does not list as unreachable.
    weeds = problem.weeds
    expected = weeds_to_cover(problem, unreachable)
    uncovered: list[int] = []
    if expected.any():
        idx = np.flatnonzero(expected)
        hit, d = within_reach(weeds.xy[idx], weeds.radius[idx], xy)
        miss = ~hit
        for j, dist in zip(idx[miss].tolist(), d[miss].tolist(), strict=True):
            uncovered.append(j)
            v.append(
                Violation(
                    "uncovered",
                    j,
                    f"weed {weeds.ids[j]}: path {dist:.3f} m away > r_i {weeds.radius[j]:.3f} m",
                )
            )

    # Clearance: every sample at least the safe margin from the raw obstacles, measured exactly
    # (a buffered polygon is inscribed in the true offset curve and would let corners pass).
    grown = None
    min_clearance = None
    if problem.obstacles is not None and not problem.obstacles.is_empty:
        margin = params.obstacles.safe_margin_m
        grown = grow(problem.obstacles, margin)
        near_zone = problem.obstacles.buffer(margin + NEAR_ZONE_M)
        shapely.prepare(near_zone)
        near = np.flatnonzero(shapely.contains_xy(near_zone, xy[:, 0], xy[:, 1]))
        too_close = np.zeros(len(xy), dtype=bool)
        if len(near):
            d = shapely.distance(problem.obstacles, shapely.points(xy[near]))
            # touching or inside an obstacle is a violation whatever the margin (even 0)
            too_close[near] = (d < margin - CLEARANCE_EPS_M) | (d <= 0.0)
        # A piece between two clear samples can still cross a thin obstacle (at a small
        # margin): test the pieces that start or end near one, and every long one.
        crossing = np.zeros(len(xy), dtype=bool)
        if len(xy) >= 2:
            near_end = np.zeros(len(xy), dtype=bool)
            near_end[near] = True
            cand = np.flatnonzero(near_end[:-1] | near_end[1:] | (h > NEAR_ZONE_M))
            if len(cand):
                pieces = shapely.linestrings(np.stack([xy[cand], xy[cand + 1]], axis=1))
                hit = cand[shapely.intersects(problem.obstacles, pieces)]
                crossing[hit] = True
                crossing[hit + 1] = True
        v += _sample_violations(
            "clearance",
            too_close | crossing,
            lambda s, e: (
                f"{_span(s, e)}: closer than {margin:.2f} m to an obstacle"
                + (" (the path crosses it)" if crossing[s : e + 1].any() else "")
            ),
        )
        min_clearance = _min_clearance(xy, problem.obstacles)

    # Field: every sample inside the operational area.
    field = problem.field.buffer(FIELD_EPS_M)
    shapely.prepare(field)
    outside = ~shapely.intersects_xy(field, xy[:, 0], xy[:, 1])
    v += _sample_violations(
        "outside_field", outside, lambda s, e: f"{_span(s, e)}: outside the field"
    )

    v += _area_violations(poses, problem, params, unreachable)
    uncovered += [x.index for x in v if x.kind == "unswept"]

    robot = params.robot
    v += _check_unreachable(
        unreachable,
        problem,
        grown,
        robot.turning_radius_m,
        params.obstacles.safe_margin_m,
        robot.tool_half_width_m - robot.tracking_margin_m,
    )
    return ValidationReport(v, uncovered, min_clearance, max_curv, max_spacing)
