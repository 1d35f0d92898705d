"""The executed-path check: the straight legs an autopilot drives, judged against the problem.

``planner.validate`` judges the planned, densely sampled path. An autopilot in a mission
drives something else: straight legs between the waypoints it was sent, each in the direction
DO_SET_REVERSE says, and it cuts each corner once it is within its acceptance radius of the
waypoint (ArduPilot Rover WP_RADIUS, PX4 NAV_ACC_RAD). This module judges those legs, in
plan-frame metres, with the validator's own primitives. The model and every tolerance are
in docs/metrics.md ("The executed mission"):

- the legs as sent (P0), and the modelled turns (P1): each corner turned on the arc tangent
  to both legs at a_k = min(rho, h_in / 2, h_out / 2) before and after waypoint k, where
  the rover enters the acceptance circle and where it is back on the next leg (no turn where
  the direction changes: the rover stops there);
- coverage: every reachable weed within r_i + q of P0 (q the wire's 1e-7 degree rounding);
  the turn's depth inside the corner, a_k tan(|turn| / 4), plus q must fit in the tracking
  margin the weeds' radius already leaves;
- clearance and field: every segment of P0 and P1 at least the safe margin, less the chord
  tolerance (the legs are chords of a path planned at the margin) and q, from the raw
  obstacles, and inside the field, measured exactly on segments;
- turns: no waypoint asks for a sharper corner than an arc of radius R sampled at the
  waypoints' chord tolerance gives, 2 acos(1 - e (1 + 1 %) / R), and the first leg leaves
  the start pose within that of its heading; at a direction change the legs fold back on a
  straight (a stop), as planner.validate requires of the path's cusps.

Pure: numpy and shapely, no I/O; the caller (mission/certify.py) decodes the legs from the
mission items and converts them to the plan frame.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import shapely

from geodesy.angles import wrap_angle
from planner.areacheck import region_samples
from planner.dubins import advance
from planner.geometry import COVER_EPS_M, distance_to_polyline, within_reach
from planner.params import PlanParams
from planner.types import Problem, Unreachable
from planner.validate import (
    CLEARANCE_EPS_M,
    CURVATURE_TOL,
    CUSP_CURVATURE_FRACTION,
    FIELD_EPS_M,
    Violation,
    _min_clearance,
    _runs,
    areas_to_sweep,
    weeds_to_cover,
)
from planner.waypoints import MAX_CHORD_ERROR_M

DEFAULT_ACCEPTANCE_RADIUS_M = 0.25  # WP_RADIUS of `mission sim`; set the rover's to this or less
TURN_MERGE_M = 0.04  # corners are measured over legs at least this long (see validate_legs)
TURN_SLACK_RAD = 0.008  # on the corner limit: 0.1 mm rounding over a 4 cm leg, at both ends
START_TOL_M = 0.10  # the first waypoint may be this far from the start pose (the path's rule)
DUPLICATE_M = 1e-6  # consecutive waypoints closer than this are one point
ARC_SAMPLE_M = 0.02  # the modelled turns are sampled this finely (their chords: < 0.1 mm off)
LEG_KINDS = (
    "leg_start",
    "leg_turn",
    "leg_cusp",
    "leg_corner_cut",
    "leg_uncovered",
    "leg_unswept",
    "leg_clearance",
    "leg_outside_field",
)


@dataclass
class LegReport:
    """Verdict on the executed legs; ``index`` of a violation is a waypoint or weed index."""

    violations: list[Violation]
    uncovered: list[int]  # weed indices the executed legs miss
    min_clearance_m: float | None  # executed legs (both extremes) to the raw obstacles
    max_turn_deg: float  # sharpest corner at a waypoint (not counting direction changes)
    legs: int
    acceptance_radius_m: float
    max_corner_cut_m: float  # deepest corner cut (a_k tan(|turn| / 4)) from the circle

    @property
    def ok(self) -> bool:
        return not self.violations

    def counts(self) -> dict[str, int]:
        return dict(Counter(v.kind for v in self.violations))

    def headline(self) -> str:
        clr = "-" if self.min_clearance_m is None else f"{self.min_clearance_m:.3f} m"
        return (
            f"{self.legs} legs, sharpest corner {self.max_turn_deg:.1f} deg, min clearance "
            f"{clr}, corner cut up to {self.max_corner_cut_m:.3f} m (acceptance radius "
            f"{self.acceptance_radius_m:g} m)"
        )


def max_corner_rad(turning_radius_m: float, chord_error_m: float = MAX_CHORD_ERROR_M) -> float:
    """The corner between two chords of an arc of radius R whose sagitta is ``chord_error_m``
    (the waypoints' spacing rule), for the validator's 1 % curvature slack on R."""
    r = turning_radius_m / (1.0 + CURVATURE_TOL)
    return 2.0 * float(np.arccos(max(-1.0, 1.0 - min(chord_error_m / r, 2.0))))


def _dedup(
    xy: np.ndarray, reverse: np.ndarray, min_step: float = DUPLICATE_M, *, keep_flips: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop waypoints within ``min_step`` of the one kept before (a leg that short carries no
    motion, or no direction worth the name).

    ``keep_flips`` keeps every waypoint where the direction changes. The last waypoint is
    always kept (in place of the one before it if those two are too close). Returns the kept
    positions, the direction of each kept leg and the original index of each kept waypoint.
    """
    n = len(xy)
    flip = np.zeros(n, dtype=bool)
    if keep_flips and n >= 3:
        flip[1:-1] = reverse[1:] != reverse[:-1]
    keep = [0]
    for k in range(1, n):
        if flip[k] or float(np.hypot(*(xy[k] - xy[keep[-1]]))) > min_step:
            keep.append(k)
    if keep[-1] != n - 1 and n > 1:
        if len(keep) > 1 and not flip[keep[-1]]:
            keep[-1] = n - 1
        elif float(np.hypot(*(xy[n - 1] - xy[keep[-1]]))) > DUPLICATE_M:
            keep.append(n - 1)
    idx = np.asarray(keep)
    # the kept leg from idx[j] to idx[j+1] is driven like the last original leg into idx[j+1]
    rev = reverse[idx[1:] - 1] if len(idx) > 1 else np.zeros(0, dtype=bool)
    return xy[idx], rev.astype(bool), idx


def _directions(xy: np.ndarray, rev: np.ndarray) -> np.ndarray:
    """Heading of the body on each leg: the chord, turned by pi where the leg is reversed."""
    d = np.diff(xy, axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    return np.where(rev, wrap_angle(th + np.pi), th)


def corner_cuts(xy: np.ndarray, rev: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn (signed, rad) and cut length a_k = min(rho, h_in / 2, h_out / 2) at each interior
    waypoint: where the autopilot, entering its acceptance circle, starts its turn onto the
    next leg. No cut where the direction changes: the rover stops on that waypoint."""
    d = np.diff(xy, axis=0)
    h = np.hypot(d[:, 0], d[:, 1])
    turn = wrap_angle(np.diff(np.arctan2(d[:, 1], d[:, 0])))
    a = np.minimum(rho, 0.5 * np.minimum(h[:-1], h[1:]))
    return turn, np.where(rev[:-1] != rev[1:], 0.0, a)


def max_acceptance_radius(
    xy: np.ndarray, reverse: np.ndarray, budget_m: float, wire_slack_m: float = 0.0
) -> float | None:
    """The largest acceptance radius whose corner cuts (:func:`corner_cuts`) all pass the
    ``leg_corner_cut`` check of :func:`validate_legs` on these legs: inf when no corner
    binds, None when none does (the wire's rounding alone exceeds the tracking margin)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    reverse = np.asarray(reverse, dtype=bool).reshape(-1)
    room = budget_m - wire_slack_m
    if room < -1e-9:
        return None
    pts, rev, _ = _dedup(xy, reverse)
    if len(pts) < 3:
        return float("inf")
    turn, a = corner_cuts(pts, rev, float("inf"))
    tq = np.tan(np.minimum(np.abs(turn), np.pi * 0.999) / 4.0)
    binding = a * tq > room + 1e-9
    if not binding.any():
        return float("inf")
    return float(np.min(max(room, 0.0) / tq[binding]))


def _turn_samples(
    xy: np.ndarray, rev: np.ndarray, rho: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every corner's modelled turn sampled <= ARC_SAMPLE_M apart, in one vectorised pass:
    the points, the corner (= the leg into it) each belongs to, and whether it lies on an arc
    (a corner without one, at a cusp or a straight, is its waypoint)."""
    turn, a = corner_cuts(xy, rev, rho)
    mag = np.abs(turn)
    arc = (a > 0.0) & (mag >= 1e-9) & (mag <= np.pi - 1e-6)
    r = np.where(arc, a / np.tan(np.where(arc, mag, 1.0) / 2.0), 0.0)
    n = np.where(arc, np.maximum(2, np.ceil(r * mag / ARC_SAMPLE_M).astype(int) + 1), 1)
    corner = np.repeat(np.arange(len(turn)), n)
    j = np.arange(len(corner)) - np.repeat(np.cumsum(n) - n, n)
    d = np.diff(xy, axis=0)
    th = np.arctan2(d[:, 1], d[:, 0])
    u = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    on_arc = arc[corner]
    c = corner[on_arc]
    start = np.column_stack([xy[c + 1] - a[c, None] * u[c], th[c]])
    s_arc = r[c] * mag[c] * j[on_arc] / (n[c] - 1)
    pts = xy[corner + 1].copy()
    pts[on_arc] = advance(start, np.sign(turn[c]) / r[c], s_arc)[:, :2]
    return pts, corner, on_arc


def round_corners(xy: np.ndarray, rev: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """P1, the modelled turns: each corner replaced by the arc tangent to both legs at the
    points a_k before and after it (:func:`corner_cuts`), where the autopilot enters its
    acceptance circle and where it is back on the next leg; sampled <= ARC_SAMPLE_M apart.

    Returns the points and the leg each belongs to (a corner's arc: the leg into it).
    """
    if len(xy) < 3 or rho <= 0.0:
        return xy.copy(), np.minimum(np.arange(len(xy)), max(len(xy) - 2, 0))
    pts, corner, _ = _turn_samples(xy, rev, rho)
    return (
        np.vstack([xy[:1], pts, xy[-1:]]),
        np.concatenate([[0], corner, [len(xy) - 2]]),
    )


def turn_segments(xy: np.ndarray, rev: np.ndarray, rho: float) -> tuple[np.ndarray, np.ndarray]:
    """The pieces of P1 that are not on P0: the chords of each modelled arc, (M, 2, 2), and
    the leg each belongs to. (Between two arcs P1 runs on a leg, which P0 already holds.)"""
    if len(xy) < 3 or rho <= 0.0:
        return np.zeros((0, 2, 2)), np.zeros(0, dtype=int)
    pts, corner, on_arc = _turn_samples(xy, rev, rho)
    pair = on_arc[:-1] & on_arc[1:] & (corner[:-1] == corner[1:])
    return np.stack([pts[:-1][pair], pts[1:][pair]], axis=1), corner[:-1][pair]


# Segments made into shapely geometries at a time: a field-scale mission has a million
# (its legs and the chords of its modelled turns), some 200 bytes each as geometries.
SEGMENT_BLOCK = 1 << 16


def _clearance_and_field(
    p0: np.ndarray, segs: np.ndarray | None, obstacles, field
) -> tuple[np.ndarray | None, np.ndarray]:
    """Each segment's distance to the obstacles (None without them) and whether it leaves
    the prepared ``field``; ``segs`` (N, 2, 2), or None: the single point ``p0``. In blocks
    of segments; each segment's answer is its own, so blocks change no value."""
    if segs is None:
        geoms = shapely.points(p0)
        dist = shapely.distance(obstacles, geoms) if obstacles is not None else None
        return dist, ~shapely.covers(field, geoms)
    dist = np.empty(len(segs)) if obstacles is not None else None
    out = np.empty(len(segs), dtype=bool)
    for s in range(0, len(segs), SEGMENT_BLOCK):
        geoms = shapely.linestrings(segs[s : s + SEGMENT_BLOCK])
        if dist is not None:
            dist[s : s + SEGMENT_BLOCK] = shapely.distance(obstacles, geoms)
        out[s : s + SEGMENT_BLOCK] = ~shapely.covers(field, geoms)
    return dist, out


def validate_legs(
    xy: np.ndarray,
    reverse: np.ndarray,
    problem: Problem,
    params: PlanParams,
    unreachable: list[Unreachable],
    *,
    turn_xy: np.ndarray | None = None,
    acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M,
    wire_slack_m: float = 0.0,
    chord_error_m: float = MAX_CHORD_ERROR_M,
) -> LegReport:
    """Judge the legs through waypoints ``xy`` (K, 2), leg k driven backwards if
    ``reverse[k]``. Corners are judged on ``turn_xy`` (default ``xy``): the caller passes the
    planned positions when ``xy`` holds the quantised ones (1e-7 deg moves a waypoint by up
    to 6 mm, a zig-zag no controller follows but which would swamp a corner on a 5 cm leg)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    reverse = np.asarray(reverse, dtype=bool).reshape(-1)
    R = params.robot.turning_radius_m
    v: list[Violation] = []
    if len(xy) == 0 or len(reverse) != max(len(xy) - 1, 0) or not np.isfinite(xy).all():
        v.append(Violation("leg_start", 0, f"{len(xy)} waypoints, {len(reverse)} leg flags"))
        return LegReport(v, [], None, float("nan"), 0, acceptance_radius_m, float("nan"))
    txy = xy if turn_xy is None else np.asarray(turn_xy, dtype=float).reshape(-1, 2)
    pts, rev, idx = _dedup(xy, reverse)
    # Corners are measured over legs of at least TURN_MERGE_M: shorter ones (a route pose a
    # millimetre from a waypoint) have no direction at the 0.1 mm the plan stores.
    tpts, trev, tidx = _dedup(txy, reverse, TURN_MERGE_M, keep_flips=True)

    # Start: the mission begins where the robot stands and leaves along its heading.
    st = problem.start
    d0 = float(np.hypot(pts[0, 0] - st.x, pts[0, 1] - st.y))
    if d0 > START_TOL_M:
        v.append(Violation("leg_start", 0, f"waypoint 0 is {d0:.3f} m from the start pose"))
    limit = max_corner_rad(R) + TURN_SLACK_RAD
    max_turn = 0.0
    if len(tpts) >= 2:
        th = _directions(tpts, trev)
        e0 = abs(float(wrap_angle(th[0] - st.yaw)))
        if e0 > limit:
            v.append(
                Violation(
                    "leg_start",
                    0,
                    f"the first leg leaves {np.degrees(e0):.1f} deg off the start heading "
                    f"(> {np.degrees(limit):.1f})",
                )
            )
        # Corners at interior waypoints; a direction change is a cusp, judged apart.
        if len(th) >= 2:
            turn = np.abs(wrap_angle(np.diff(th)))
            cusp = trev[1:] != trev[:-1]
            plain = np.where(cusp, 0.0, turn)
            max_turn = float(np.degrees(plain.max()))
            sharp = ~cusp & (turn > limit)
            for s, e in _runs(sharp):
                k0, k1 = int(tidx[s + 1]), int(tidx[e + 1])
                where = f"waypoint {k0}" if k0 == k1 else f"waypoints {k0}..{k1}"
                v.append(
                    Violation(
                        "leg_turn",
                        k0,
                        f"{where}: corner {np.degrees(turn[s : e + 1].max()):.1f} deg > "
                        f"{np.degrees(limit):.1f} deg (an arc of R = {R:g} m sampled at the "
                        f"waypoints' {MAX_CHORD_ERROR_M:g} m chord error)",
                    )
                )
            h = np.hypot(*np.diff(tpts, axis=0).T)
            for j in np.flatnonzero(cusp).tolist():
                # The body keeps its heading through a stop: the legs fold back exactly when
                # the heading (chord, turned by pi on reverse legs) does not change there.
                fold = float(turn[j])
                mean_h = 0.5 * (h[j] + h[j + 1])
                if fold / mean_h > CUSP_CURVATURE_FRACTION / R:
                    v.append(
                        Violation(
                            "leg_cusp",
                            int(tidx[j + 1]),
                            f"waypoint {int(tidx[j + 1])}: the direction changes but the legs "
                            f"meet at {np.degrees(np.pi - fold):.1f} deg, not folding back",
                        )
                    )

    # The two extremes of the executed path: the legs (P0) and the modelled turns (P1; only
    # its arcs are measured, the rest of it runs on P0).
    p0 = pts
    arcs, arc_leg = turn_segments(pts, rev, acceptance_radius_m)

    # Corner cutting: turning onto the next leg from the acceptance circle along the arc
    # tangent to both legs there takes the rover a_k tan(|turn| / 4) inside the corner. That,
    # with the wire's rounding, is charged to the tracking margin in r_i (docs/metrics.md).
    budget = params.robot.tracking_margin_m
    if len(pts) >= 3:
        turn_q, a = corner_cuts(pts, rev, acceptance_radius_m)
        cut = a * np.tan(np.minimum(np.abs(turn_q), np.pi * 0.999) / 4.0)
        over = cut + wire_slack_m > budget + 1e-9
        for s, e in _runs(over):
            k0, k1 = int(idx[s + 1]), int(idx[e + 1])
            where = f"waypoint {k0}" if k0 == k1 else f"waypoints {k0}..{k1}"
            v.append(
                Violation(
                    "leg_corner_cut",
                    k0,
                    f"{where}: turning from the {acceptance_radius_m:g} m acceptance circle "
                    f"cuts {float(cut[s : e + 1].max()):.3f} m inside the corner; with the "
                    f"wire's {wire_slack_m * 1000:.1f} mm rounding that exceeds the "
                    f"{budget:g} m tracking margin (a smaller acceptance radius, or a "
                    "waypoint that is not where the plan put it)",
                )
            )
        max_cut = float(cut.max())
    else:
        max_cut = 0.0

    # Coverage on the legs as sent; the wire's rounding is the only slack (its share of the
    # tracking margin is accounted for above).
    weeds = problem.weeds
    expected = weeds_to_cover(problem, unreachable)
    uncovered: list[int] = []
    if expected.any():
        wi = np.flatnonzero(expected)
        hit, dist_w = within_reach(weeds.xy[wi], weeds.radius[wi] + wire_slack_m, p0)
        for j in np.flatnonzero(~hit).tolist():
            i = int(wi[j])
            uncovered.append(i)
            v.append(
                Violation(
                    "leg_uncovered",
                    i,
                    f"weed {weeds.ids[i]}: the legs pass {dist_w[j]:.3f} m away > r_i "
                    f"{weeds.radius[i]:.3f} m (+ {wire_slack_m * 1000:.1f} mm wire rounding)",
                )
            )

    # Area targets: every sample of each region within the tool's reach of the legs (the
    # camera's footprint is the path's check: the legs' few vertices carry no pose samples).
    area = areas_to_sweep(problem, unreachable)
    if area.any():
        reach = params.robot.tool_half_width_m - params.robot.tracking_margin_m + wire_slack_m
        for i in np.flatnonzero(area).tolist():
            q = region_samples(weeds.xy[i], float(weeds.region[i]))
            d = distance_to_polyline(q, p0)
            if float(d.max()) > reach + COVER_EPS_M:
                v.append(
                    Violation(
                        "leg_unswept",
                        i,
                        f"weed {weeds.ids[i]}: {100 * float(np.mean(d > reach + COVER_EPS_M)):.1f} % "
                        f"of its region beyond the tool's reach of the legs (farthest "
                        f"{float(d.max()):.3f} m)",
                    )
                )
                uncovered.append(i)

    # Clearance and field, exactly, on every segment of both extremes.
    if len(p0) >= 2:
        segs = np.concatenate([np.stack([p0[:-1], p0[1:]], axis=1), arcs.reshape(-1, 2, 2)])
        leg_of = np.concatenate([np.arange(len(p0) - 1), arc_leg])
    else:
        segs, leg_of = None, np.zeros(len(p0), dtype=int)
    obstacles = problem.obstacles
    has_obstacles = obstacles is not None and not obstacles.is_empty
    field = problem.field.buffer(FIELD_EPS_M)
    shapely.prepare(field)
    dist, out = _clearance_and_field(p0, segs, obstacles if has_obstacles else None, field)
    min_clearance = None
    if has_obstacles:
        margin = params.obstacles.safe_margin_m
        # The legs are chords of a path planned at the margin: up to the chord tolerance (and
        # the wire's rounding) inside its arcs. That, not the full margin, is what the
        # executed mission keeps (docs/metrics.md).
        keep = margin - chord_error_m - wire_slack_m
        close = np.zeros(max(len(p0) - 1, 1), dtype=bool)
        close[np.clip(leg_of[dist < keep - CLEARANCE_EPS_M], 0, len(close) - 1)] = True
        for s, e in _runs(close):
            k0, k1 = int(idx[s]), int(idx[min(e + 1, len(idx) - 1)])
            v.append(
                Violation(
                    "leg_clearance",
                    k0,
                    f"legs between waypoints {k0} and {k1}: "
                    f"{float(dist[(leg_of >= s) & (leg_of <= e)].min()):.3f} m from an "
                    f"obstacle < {keep:.3f} m (the {margin:g} m margin less the "
                    f"{chord_error_m:g} m chord tolerance and the wire's rounding)",
                )
            )
        min_clearance = min(_min_clearance(p0, problem.obstacles), float(dist.min()))
    outside = np.zeros(max(len(p0) - 1, 1), dtype=bool)
    outside[np.clip(leg_of[out], 0, len(outside) - 1)] = True
    for s, e in _runs(outside):
        k0, k1 = int(idx[s]), int(idx[min(e + 1, len(idx) - 1)])
        v.append(
            Violation(
                "leg_outside_field", k0, f"legs between waypoints {k0} and {k1} leave the field"
            )
        )
    return LegReport(
        v, uncovered, min_clearance, max_turn, max(len(p0) - 1, 0), acceptance_radius_m, max_cut
    )
