"""One verdict on a plan file: the planned path, the mission as it is sent, and the file itself.

`mission validate`, `mission upload` and `mission run` all call :func:`certify` (issue 14).
It judges three things, each documented with its tolerance in docs/metrics.md:

1. **The planned path** (``path.poses``): ``planner.validate``, as before.
2. **The executed mission**: the MAVLink mission items the uploader sends
   (``mission_items.plan_mission_items``, latitude/longitude as the wire's int32 degrees x 1e7),
   decoded the way the autopilot runs them (DO_SET_REVERSE per leg, with ArduPilot's and
   PX4's different DO-item timing), converted back to the plan frame by an independent
   closed-form conversion (:func:`independent_enu`, not PROJ), and judged as straight legs
   with corner cutting by ``planner.legs``.
3. **Consistency of the file**: every weed's lat/lon against its x, y; the field's and the
   obstacles' WGS84 rings against their ENU rings; waypoint lat/lon against x, y; the
   waypoints against ``path.poses``; the items against the waypoints; the origin near the
   weeds. An edit to any one of them is a named violation.
"""

from __future__ import annotations

import math
import sys
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from link.mavlink.items import Cmd, MissionItem
from mission.errors import MissionError
from mission.geo import FAR_LIMIT_M, FRAME_RADIUS_M, SPAN_WARN_M, Origin, farthest
from planner.legs import (
    DEFAULT_ACCEPTANCE_RADIUS_M,
    LegReport,
    max_acceptance_radius,
    validate_legs,
)
from planner.plandoc import PlanDocument, PlanPolygon, as_plan
from planner.validate import ValidationReport, Violation
from planner.waypoints import MAX_CHORD_ERROR_M

LATLON_TOL_M = 1e-3  # a stored lat/lon and its x, y must agree to this
PATH_TOL_M = 1e-3  # waypoints on path.poses (arc between samples, rounding: < 0.3 mm)
LEG_PATH_TOL_M = MAX_CHORD_ERROR_M + PATH_TOL_M  # legs vs path.poses, both ways
LEG_SAMPLE_M = 0.05  # legs are sampled this finely to measure their distance to the path
E7_SLACK_DEG = 0.5e-7 + 1e-12  # a sent item may differ from its waypoint by the rounding only
CONSISTENCY_KINDS = (
    "origin",
    "weed_latlon",
    "field_latlon",
    "obstacle_latlon",
    "waypoint_latlon",
    "waypoint_path",
    "mission_items",
)

# WGS84 (NIMA TR8350.2): the independent conversion's only constants.
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat: np.ndarray, lon: np.ndarray, h: float) -> np.ndarray:
    phi, lam = np.radians(lat), np.radians(lon)
    n = _A / np.sqrt(1.0 - _E2 * np.sin(phi) ** 2)
    return np.stack(
        [
            (n + h) * np.cos(phi) * np.cos(lam),
            (n + h) * np.cos(phi) * np.sin(lam),
            (n * (1.0 - _E2) + h) * np.sin(phi),
        ],
        axis=-1,
    )


def independent_enu(origin: Origin, lat: Any, lon: Any) -> tuple[np.ndarray, np.ndarray]:
    """Plan-frame x, y of (lat, lon): the point at the origin's height, east/north of the
    origin in its tangent plane. Closed form (geodetic -> ECEF -> ENU), written apart from
    geodesy.TopocentricFrame (PROJ) so that the two check each other; they agree to
    micrometres (tests/test_certify.py)."""
    lat_a = np.asarray(lat, dtype=float)
    lon_a = np.asarray(lon, dtype=float)
    d = _ecef(lat_a, lon_a, origin.alt) - _ecef(
        np.array(origin.lat), np.array(origin.lon), origin.alt
    )
    phi, lam = math.radians(origin.lat), math.radians(origin.lon)
    east = -math.sin(lam) * d[..., 0] + math.cos(lam) * d[..., 1]
    north = (
        -math.sin(phi) * math.cos(lam) * d[..., 0]
        - math.sin(phi) * math.sin(lam) * d[..., 1]
        + math.cos(phi) * d[..., 2]
    )
    return east, north


@dataclass(frozen=True)
class SentMission:
    """The NAV waypoints of a mission item list, as the autopilot will drive them."""

    lat: np.ndarray  # degrees, exactly as sent (int32 / 1e7)
    lon: np.ndarray
    reverse: np.ndarray  # (K - 1,) leg k (NAV k -> NAV k+1) driven backwards


def wire_rounding_m(lat: Any) -> float:
    """The farthest the wire's 1e-7 degree rounding can move a point at these latitudes:
    half a step north and east (6.8 mm at 45 degrees, 7.9 mm at the equator)."""
    lat_a = np.radians(np.atleast_1d(np.asarray(lat, dtype=float)))
    if lat_a.size == 0:
        return 0.0
    w = 1.0 - _E2 * np.sin(lat_a) ** 2
    north = _A * (1.0 - _E2) / w**1.5  # metres per radian of latitude
    east = _A / np.sqrt(w) * np.cos(lat_a)  # ... of longitude
    step = math.radians(0.5e-7)
    return float(np.max(np.hypot(north, east)) * step) + 1e-6


def decode_mission(items: Sequence[MissionItem], *, ardupilot: bool) -> SentMission:
    """NAV_WAYPOINT positions and each leg's direction, replaying the DO items the way the
    autopilot runs them. ArduPilot keeps home at seq 0 (not driven) and starts the DO items
    after NAV j when NAV j becomes the target, i.e. for the leg into NAV j; PX4 runs them
    after reaching NAV j, for the leg out of it (mission_items.plan_mission_items)."""
    body = list(items[1:] if ardupilot and items else items)
    lat: list[float] = []
    lon: list[float] = []
    after: list[bool] = []  # direction in force once the DO items after NAV j have run
    state = False
    for it in body:
        if it.command == Cmd.NAV_WAYPOINT:
            lat.append(it.lat)
            lon.append(it.lon)
            after.append(state)
        elif it.command == Cmd.DO_SET_REVERSE:
            state = it.param1 >= 0.5
            if after:
                after[-1] = state
    if ardupilot:
        rev = after[1:]  # the DO items after NAV k+1 govern the leg k -> k+1
    else:
        rev = after[:-1]  # the DO items after NAV k govern the leg k -> k+1
    return SentMission(np.array(lat), np.array(lon), np.array(rev, dtype=bool))


@dataclass
class Certificate:
    """The three verdicts on one plan (see the module docstring)."""

    path: ValidationReport
    executed: LegReport
    consistency: list[Violation]
    autopilot: str
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.path.ok and self.executed.ok and not self.consistency

    @property
    def violations(self) -> list[Violation]:
        return [*self.path.violations, *self.executed.violations, *self.consistency]

    def counts(self) -> dict[str, int]:
        return dict(Counter(v.kind for v in self.violations))

    def summary(self, examples: int = 3) -> str:
        """The verdict: one line when valid; otherwise counts per part and a few examples."""
        sent = f"executed mission ({self.autopilot} items as sent): {self.executed.headline()}"
        if self.ok:
            return f"{self.path.summary()}\n  {sent}; file consistent"
        parts = [
            ("path", self.path.violations),
            ("executed", self.executed.violations),
            ("consistency", self.consistency),
        ]
        head = ", ".join(
            f"{name} {len(vs)} ["
            + ", ".join(f"{k} {n}" for k, n in Counter(x.kind for x in vs).items())
            + "]"
            for name, vs in parts
            if vs
        )
        lines = [f"INVALID ({len(self.violations)} violations: {head})"]
        lines.append("  path: " + self.path.summary(examples).replace("\n", "\n  "))
        lines.append(f"  {sent}")
        for kind in dict.fromkeys(v.kind for v in self.executed.violations):
            shown = [v for v in self.executed.violations if v.kind == kind][:examples]
            lines += [f"    {v.kind} @{v.index}: {v.detail}" for v in shown]
        if self.consistency:
            lines.append("  file consistency:")
            for kind in CONSISTENCY_KINDS:
                these = [v for v in self.consistency if v.kind == kind]
                lines += [f"    {v.kind}: {v.detail}" for v in these[:examples]]
                if len(these) > examples:
                    lines.append(f"    {kind}: … and {len(these) - examples} more")
        return "\n".join(lines)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    if not mask.any():
        return []
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(d == 1).tolist(), (np.flatnonzero(d == -1) - 1).tolist()
    return list(zip(starts, ends, strict=True))


def _ring_check(
    kind: str, what: str, enu: Any, wgs84: Any, origin: Origin, out: list[Violation]
) -> None:
    """A polygon ring stored twice ([x, y] and [lon, lat]) must be the same ring."""
    a = np.asarray(enu, dtype=float).reshape(-1, 2)
    try:
        b = np.asarray(wgs84, dtype=float)[:, :2].reshape(-1, 2)
    except (TypeError, ValueError, IndexError):
        out.append(Violation(kind, 0, f"{what}: the WGS84 ring is not a list of [lon, lat]"))
        return
    if len(a) != len(b):
        out.append(
            Violation(kind, 0, f"{what}: {len(b)} WGS84 vertices against {len(a)} ENU vertices")
        )
        return
    x, y = independent_enu(origin, b[:, 1], b[:, 0])
    d = np.hypot(x - a[:, 0], y - a[:, 1])
    if d.size and float(d.max()) > LATLON_TOL_M:
        j = int(np.argmax(d))
        out.append(
            Violation(kind, j, f"{what}: WGS84 vertex {j} is {d[j]:.3f} m from its ENU vertex")
        )


# The legs and the path are measured against each other in both directions, exactly
# wherever it matters: a cheap upper bound first (the distance to the leg or path pieces the
# order of the two suggests: a waypoint's nearest piece, and the pieces in between), then the
# exact distance (planner.geometry.distance_to_polyline) for every point that bound does not
# clear. Any pieces give an upper bound, so a file whose waypoints are out of order or off
# the path is judged as exactly, only with more points measured the slow way.


def _waypoint_pieces(poses: np.ndarray, wxy: np.ndarray) -> np.ndarray:
    """A path piece near each waypoint, non-decreasing along the waypoints."""
    from planner.geometry import pieces_in_order

    return pieces_in_order(wxy, poses, LEG_PATH_TOL_M)


def _path_to_legs(poses: np.ndarray, wxy: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Distance of each path sample to the legs (the polyline through ``wxy``), exact
    wherever it exceeds LEG_PATH_TOL_M (below it, an upper bound); ``at``: the waypoints'
    pieces (:func:`_waypoint_pieces`)."""
    from planner.geometry import BLOCK_POINTS, distance_to_polyline, point_segment_distance

    m, last = len(poses), len(wxy) - 2
    d = np.empty(m)
    for s in range(0, m, BLOCK_POINTS):
        j = np.arange(s, min(s + BLOCK_POINTS, m))
        # sample j lies after waypoint k's piece: on leg k (the leg starting at waypoint k)
        leg = np.clip(np.searchsorted(at, j, side="left") - 1, 0, last)
        d[j[0] : j[-1] + 1] = point_segment_distance(poses[j], wxy[leg], wxy[leg + 1])
    far = np.flatnonzero(d > LEG_PATH_TOL_M)
    if len(far):
        d[far] = distance_to_polyline(poses[far], wxy)
    return d


def _legs_to_path(poses: np.ndarray, wxy: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For each leg, the largest distance of its samples (every LEG_SAMPLE_M, and the last
    waypoint) to the path polyline (>= 2 samples), exact wherever it exceeds
    LEG_PATH_TOL_M; ``at``: the waypoints' pieces."""
    from planner.geometry import BLOCK_POINTS, point_segment_distance, polyline_index

    seg = np.diff(wxy, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / LEG_SAMPLE_M), 1).astype(int)
    first = np.cumsum(n) - n
    total = int(n.sum()) + 1  # the legs' samples, then the last waypoint
    at = at.astype(float)
    top = len(poses) - 2
    worst = np.zeros(len(seg))
    index = None
    for s in range(0, total, BLOCK_POINTS):
        j = np.arange(s, min(s + BLOCK_POINTS, total))
        leg = np.minimum(np.searchsorted(first, j, side="right") - 1, len(seg) - 1)
        t = np.where(j < total - 1, (j - first[leg]) / n[leg], 1.0)
        pts = wxy[leg] + seg[leg] * t[:, None]
        pts[j == total - 1] = wxy[-1]
        # the path pieces about as far along as the sample is along its leg, and either side
        near = np.floor(at[leg] + t * (at[np.minimum(leg + 1, len(at) - 1)] - at[leg]))
        near = near.astype(np.intp)
        d = np.full(len(j), np.inf)
        for off in (-1, 0, 1):
            c = np.clip(near + off, 0, top)
            d = np.minimum(d, point_segment_distance(pts, poses[c], poses[c + 1]))
        far = np.flatnonzero(d > LEG_PATH_TOL_M)
        if len(far):
            index = polyline_index(poses) if index is None else index  # once, not per block
            d[far] = index.distance(pts[far])
        # leg is non-decreasing: the largest d of each leg in the block
        cut = np.flatnonzero(np.diff(leg)) + 1
        starts = np.concatenate(([0], cut))
        legs = leg[starts]
        worst[legs] = np.maximum(worst[legs], np.maximum.reduceat(d, starts))
    return worst


def _holes_check(
    kind: str, what: str, entry: PlanPolygon, origin: Origin, out: list[Violation]
) -> None:
    enu, wgs = entry.holes_enu, entry.given("holes_wgs84")
    if wgs is None:
        return
    if not isinstance(wgs, Sequence) or isinstance(wgs, str):  # check_plan reads only holes_enu
        out.append(Violation(kind, 0, f"{what}: the WGS84 holes are not a list of rings"))
        return
    if len(enu) != len(wgs):
        out.append(Violation(kind, 0, f"{what}: {len(wgs)} WGS84 holes against {len(enu)} ENU"))
        return
    for j, (he, hw) in enumerate(zip(enu, wgs, strict=True)):
        _ring_check(kind, f"{what} hole {j}", he, hw, origin, out)


def _consistency(
    plan: PlanDocument, sent: SentMission, warnings: list[str], ardupilot: bool
) -> list[Violation]:
    from mission.planfile import plan_origin
    from planner.geometry import distance_to_polyline

    out: list[Violation] = []
    origin = plan_origin(plan)
    weeds = plan.weeds
    wps = plan.waypoints

    # Origin: the frame is certified within FRAME_RADIUS_M of it (docs/geometry.md).
    from mission.geo import origin_distances

    names = [f"{w.id}" for w in weeds] + [f"waypoints[{k}]" for k in range(len(wps))]
    lat_all = [float(w.lat) for w in weeds] + [float(w.lat) for w in wps]
    lon_all = [float(w.lon) for w in weeds] + [float(w.lon) for w in wps]
    dist = origin_distances(origin, lat_all, lon_all)
    far_ok = plan.origin.far_origin is True
    if dist.size:
        dmax = float(dist.max())
        if dmax > FAR_LIMIT_M or (dmax > FRAME_RADIUS_M and not far_ok):
            limit = FAR_LIMIT_M if dmax > FAR_LIMIT_M else FRAME_RADIUS_M
            out.append(
                Violation(
                    "origin",
                    0,
                    f"origin ({origin.lat:.6f}, {origin.lon:.6f}): "
                    + farthest(names, dist, limit).replace("weeds lie", "points lie")
                    + f"; the plan frame is certified within {limit / 1000:g} km",
                )
            )
        elif dmax > SPAN_WARN_M:
            warnings.append(farthest(names, dist, SPAN_WARN_M).replace("weeds lie", "points lie"))

    # Weeds: stored lat/lon against x, y through the plan's origin.
    if weeds:
        lat = np.array([float(w.lat) for w in weeds])
        lon = np.array([float(w.lon) for w in weeds])
        xy = np.array([[float(w.x), float(w.y)] for w in weeds])
        x, y = independent_enu(origin, lat, lon)
        d = np.hypot(x - xy[:, 0], y - xy[:, 1])
        for i in np.flatnonzero(d > LATLON_TOL_M).tolist():
            out.append(
                Violation(
                    "weed_latlon",
                    i,
                    f"weeds[{i}] ({weeds[i].id}) lat/lon is {d[i]:.3f} m from its x, y",
                )
            )

    # Field and obstacles: both stored rings describe the same polygon.
    f = plan.field
    if "wgs84" not in f.omitted:
        _ring_check("field_latlon", "field", f.enu, f.wgs84, origin, out)
    _holes_check("field_latlon", "field", f, origin, out)
    for i, ob in enumerate(plan.obstacles):
        name = f"obstacles[{i}] ({ob.name})"
        if "wgs84" not in ob.omitted:
            _ring_check("obstacle_latlon", name, ob.enu, ob.wgs84, origin, out)
        _holes_check("obstacle_latlon", name, ob, origin, out)

    # Waypoints: lat/lon against x, y; x, y on path.poses; the legs and the path within the
    # waypoints' chord tolerance of each other.
    wlat = np.array([float(w.lat) for w in wps])
    wlon = np.array([float(w.lon) for w in wps])
    wxy = plan.waypoint_xy()
    x, y = independent_enu(origin, wlat, wlon)
    d = np.hypot(x - wxy[:, 0], y - wxy[:, 1])
    for s, e in _runs(d > LATLON_TOL_M):
        where = f"waypoints[{s}]" if s == e else f"waypoints[{s}..{e}]"
        out.append(
            Violation(
                "waypoint_latlon",
                s,
                f"{where} lat/lon is {float(d[s : e + 1].max()):.3f} m from its x, y",
            )
        )
    poses = plan.path.poses[:, :2]
    if len(poses) and len(wxy):
        d_wp = distance_to_polyline(wxy, poses)
        for s, e in _runs(d_wp > PATH_TOL_M):
            where = f"waypoints[{s}]" if s == e else f"waypoints[{s}..{e}]"
            out.append(
                Violation(
                    "waypoint_path",
                    s,
                    f"{where} {float(d_wp[s : e + 1].max()):.3f} m from path.poses",
                )
            )
        ends = (
            float(np.hypot(*(wxy[0] - poses[0]))),
            float(np.hypot(*(wxy[-1] - poses[-1]))),
        )
        for name, gap in zip(("first", "last"), ends, strict=True):
            if gap > PATH_TOL_M:
                out.append(
                    Violation(
                        "waypoint_path",
                        0 if name == "first" else len(wxy) - 1,
                        f"the {name} waypoint is {gap:.3f} m from the {name} path sample",
                    )
                )
        if len(wxy) >= 2 and len(poses) >= 2:
            at = _waypoint_pieces(poses, wxy)
            d_path = _path_to_legs(poses, wxy, at)
            for s, e in _runs(d_path > LEG_PATH_TOL_M):
                out.append(
                    Violation(
                        "waypoint_path",
                        s,
                        f"path.poses[{s}..{e}] up to {float(d_path[s : e + 1].max()):.3f} m from "
                        f"the legs (> {LEG_PATH_TOL_M:.3f} m)",
                    )
                )
            d_leg = _legs_to_path(poses, wxy, at)  # per leg: the farthest of its 5 cm samples
            for s, e in _runs(d_leg > LEG_PATH_TOL_M):
                out.append(
                    Violation(
                        "waypoint_path",
                        s,
                        f"the legs from waypoints[{s}] to waypoints[{e + 1}] stray "
                        f"{float(d_leg[s : e + 1].max()):.3f} m from path.poses "
                        f"(> {LEG_PATH_TOL_M:.3f} m)",
                    )
                )

    # The items: one NAV per waypoint, at its lat/lon (to the wire's rounding), with its
    # direction.
    if len(sent.lat) != len(wps):
        out.append(
            Violation(
                "mission_items", 0, f"{len(sent.lat)} NAV items for {len(wps)} plan waypoints"
            )
        )
    else:
        off = np.maximum(np.abs(sent.lat - wlat), np.abs(sent.lon - wlon))
        for s, e in _runs(off > E7_SLACK_DEG):
            out.append(
                Violation("mission_items", s, f"NAV items {s}..{e} are not at their waypoints")
            )
        want = plan.waypoint_reverse()[:-1]
        if len(want) == len(sent.reverse) and not np.array_equal(want, sent.reverse):
            k = int(np.flatnonzero(want != sent.reverse)[0])
            out.append(
                Violation(
                    "mission_items",
                    k,
                    f"the {'ArduPilot' if ardupilot else 'PX4'} items drive leg {k} "
                    f"{'backwards' if sent.reverse[k] else 'forwards'}; the plan says otherwise",
                )
            )
    return out


def plan_acceptance_radius(plan: PlanDocument | Mapping[str, Any]) -> float:
    """The acceptance radius the plan was certified for (``autopilot.acceptance_radius_m``,
    written by ``mission plan``); older plans: the default."""
    value = as_plan(plan).acceptance_radius_m
    return DEFAULT_ACCEPTANCE_RADIUS_M if value is None else float(value)


def fit_acceptance_radius(
    plan: PlanDocument | Mapping[str, Any],
    budget_m: float | None = None,
    items: Sequence[MissionItem] | None = None,
    sent: SentMission | None = None,
) -> float | None:
    """The largest acceptance radius, floored to the millimetre, at which the mission as sent
    keeps every corner cut within the tracking margin (inf: no corner binds; None: the wire's
    rounding alone exceeds the margin, so no radius does). ``mission plan`` uses it to
    lower the default radius instead of refusing a plan it can make valid; ``items``: the
    plan's ArduPilot mission items when the caller has built them, or ``sent``, those items
    decoded (:func:`decode_mission`)."""
    from mission.mission_items import plan_mission_items
    from mission.planfile import plan_origin

    plan = as_plan(plan)
    if budget_m is None:
        budget_m = plan.robot.robot.tracking_margin_m
    if sent is None:
        if items is None:
            items = plan_mission_items(plan, ardupilot=True)
        sent = decode_mission(items, ardupilot=True)
    x, y = independent_enu(plan_origin(plan), sent.lat, sent.lon)
    if len(sent.reverse) != max(len(x) - 1, 0):
        return None
    rho = max_acceptance_radius(
        np.column_stack([x, y]), sent.reverse, budget_m, wire_rounding_m(sent.lat)
    )
    if rho is None or math.isinf(rho):
        return rho
    return math.floor(rho * 1000.0) / 1000.0


def certify(
    plan: PlanDocument | Mapping[str, Any],
    *,
    ardupilot: bool = True,
    items: Sequence[MissionItem] | None = None,
    acceptance_radius_m: float | None = None,
    path_report: ValidationReport | None = None,
    sent: SentMission | None = None,
) -> Certificate:
    """Judge the plan, the mission items it becomes (built here unless ``items`` are given:
    the list the caller will send) and the file's agreement with itself.

    ``acceptance_radius_m`` defaults to the plan's own (:func:`plan_acceptance_radius`);
    ``path_report`` is the path validator's verdict when the caller has just computed it
    on this very plan (``mission plan``); ``sent``: the items the caller will send, already
    decoded (:func:`decode_mission`, for ``ardupilot``), so that a caller need not keep a
    field-scale item list alive through the check."""
    from mission.mission_items import plan_mission_items
    from mission.planfile import plan_origin, plan_path, plan_problem
    from planner.validate import validate

    plan = as_plan(plan)
    if acceptance_radius_m is None:
        acceptance_radius_m = plan_acceptance_radius(plan)
    params = plan.robot
    problem, unreachable = plan_problem(plan)
    if path_report is None:
        path_report = validate(plan_path(plan), problem, params, unreachable)
    if sent is None:
        if items is None:
            items = plan_mission_items(plan, ardupilot=ardupilot)
        sent = decode_mission(items, ardupilot=ardupilot)
    warnings: list[str] = []
    consistency = _consistency(plan, sent, warnings, ardupilot)
    from planner.geometry import clear_polyline_cache

    clear_polyline_cache()  # the path's index (validator, file check): the legs need none
    x, y = independent_enu(plan_origin(plan), sent.lat, sent.lon)
    wxy = plan.waypoint_xy()
    executed = validate_legs(
        np.column_stack([x, y]),
        sent.reverse,
        problem,
        params,
        unreachable,
        turn_xy=wxy if len(wxy) == len(x) else None,
        acceptance_radius_m=acceptance_radius_m,
        wire_slack_m=wire_rounding_m(sent.lat),
    )
    return Certificate(
        path_report,
        executed,
        consistency,
        "ArduPilot" if ardupilot else "PX4",
        warnings,
    )


def require_valid(
    plan: PlanDocument | Mapping[str, Any],
    where: str,
    *,
    force: bool,
    action: str,
    ardupilot: bool = True,
    items: Sequence[MissionItem] | None = None,
    acceptance_radius_m: float | None = None,
) -> Certificate:
    """Certify; refuse an invalid plan (MissionError naming --force) unless ``force``.

    ``action`` says what --force lets happen ("uploading", "driving"). The verdict and any
    warning go to stderr; the caller logs a forced run.
    """
    cert = certify(plan, ardupilot=ardupilot, items=items, acceptance_radius_m=acceptance_radius_m)
    for w in cert.warnings:
        print(f"warning: {where}: {w}", file=sys.stderr)
    if cert.ok:
        return cert
    print(cert.summary(), file=sys.stderr)
    if not force:
        raise MissionError(f"{where} fails validation (see above); fix the plan, or --force")
    print(f"warning: {where} fails validation; {action} anyway (--force)", file=sys.stderr)
    return cert


class SegmentCheck:
    """:func:`check_segments` a piece at a time: the run cuts a field-scale plan into some
    thousand segments and builds and checks each only when it is about to be uploaded
    (mission.run.cutting), so the plan's waypoints are read once, here, and each segment
    costs a pass over its own items."""

    def __init__(self, plan: PlanDocument | Mapping[str, Any], *, ardupilot: bool) -> None:
        plan = as_plan(plan)
        wps = plan.waypoints
        self.n = len(wps)
        self.ardupilot = ardupilot
        self._lat = np.array([float(w.lat) for w in wps])
        self._lon = np.array([float(w.lon) for w in wps])
        self._want = plan.waypoint_reverse()[:-1]

    def seams(self, segments: Sequence[Any]) -> list[Violation]:
        """Together the segments (anything with ``index``, ``first``, ``stop``, ``seam``) run
        from the first waypoint to the last, each starting on the seam of the one before."""
        if not segments:
            return [Violation("mission_items", 0, "no segments")]
        out: list[Violation] = []
        if segments[0].first != 0 or segments[-1].stop != self.n:
            out.append(
                Violation(
                    "mission_items",
                    0,
                    f"the segments run from waypoint {segments[0].first} to "
                    f"{segments[-1].stop - 1}, not 0 to {self.n - 1}",
                )
            )
        for prev, seg in zip(segments, segments[1:], strict=False):
            if not (prev.first < seg.first == prev.seam < prev.stop):
                out.append(
                    Violation(
                        "mission_items",
                        seg.index,
                        f"segment {seg.index + 1} starts at waypoint {seg.first}, not on "
                        f"segment {prev.index + 1}'s seam {prev.seam} inside it "
                        f"({prev.first}..{prev.stop - 1})",
                    )
                )
        return out

    def items(self, seg: Any) -> list[Violation]:
        """The segment's items, decoded as sent, are exactly the NAV items of waypoints
        ``first .. stop - 1`` (to the wire's rounding) in the plan's directions."""
        name = f"segment {seg.index + 1} (waypoints {seg.first}..{seg.stop - 1})"
        sent = decode_mission(list(seg.items), ardupilot=self.ardupilot)
        k = seg.stop - seg.first
        if len(sent.lat) != k:
            return [Violation("mission_items", seg.index, f"{name}: {len(sent.lat)} NAV items")]
        out: list[Violation] = []
        off = np.maximum(
            np.abs(sent.lat - self._lat[seg.first : seg.stop]),
            np.abs(sent.lon - self._lon[seg.first : seg.stop]),
        )
        for a, b in _runs(off > E7_SLACK_DEG):
            out.append(
                Violation(
                    "mission_items",
                    seg.index,
                    f"{name}: NAV items for waypoints {seg.first + a}..{seg.first + b} are not "
                    "at those waypoints",
                )
            )
        legs = self._want[seg.first : seg.stop - 1]
        if len(legs) == len(sent.reverse) and not np.array_equal(legs, sent.reverse):
            j = int(np.flatnonzero(legs != sent.reverse)[0])
            out.append(
                Violation(
                    "mission_items",
                    seg.index,
                    f"{name}: drives the leg from waypoint {seg.first + j} "
                    f"{'backwards' if sent.reverse[j] else 'forwards'}; the plan says otherwise",
                )
            )
        return out


def check_segments(
    plan: PlanDocument | Mapping[str, Any], segments: Sequence[Any], *, ardupilot: bool
) -> list[Violation]:
    """The segments a run drives (``mission.run.segments.plan_segments``: each its own
    mission, with its home item, first speed and, for a later one, a DO_SET_REVERSE 0),
    decoded as sent: each must hold exactly the NAV items of waypoints ``first .. stop - 1``
    (to the wire's rounding) in the plan's directions, and together they must run from the
    first waypoint to the last, each starting on the seam of the one before. Then every leg
    driven is one of the certified whole mission's (:func:`certify`)."""
    check = SegmentCheck(plan, ardupilot=ardupilot)
    out = check.seams(segments)
    for seg in segments:
        out += check.items(seg)
    return out


def require_segments(
    plan: PlanDocument | Mapping[str, Any],
    segments: Sequence[Any],
    *,
    ardupilot: bool,
    force: bool,
    event: Any,
) -> None:
    """:func:`check_segments` for the run loop: refuse (MissionError) segments that are not
    the certified mission, or, when the run is forced, log each finding with ``event``
    (``event(level, text)``)."""
    bad = check_segments(plan, segments, ardupilot=ardupilot)
    refuse_segments(bad, f"the {len(segments)} mission segments are", force=force, event=event)


def refuse_segments(bad: Sequence[Violation], what: str, *, force: bool, event: Any) -> None:
    """Findings of :class:`SegmentCheck` on ``what`` ("segment 7 of 1015 is"): refuse them
    (MissionError) or, when the run is forced, log each with ``event(level, text)``."""
    if not bad:
        return
    if not force:
        raise MissionError(
            f"{what} not the validated mission: "
            + "; ".join(v.detail for v in bad[:3])
            + (f" (and {len(bad) - 3} more)" if len(bad) > 3 else "")
        )
    for v in bad:
        event("warning", f"segments differ from the validated mission (--force): {v.detail}")


__all__ = [
    "Certificate",
    "SegmentCheck",
    "SentMission",
    "certify",
    "check_segments",
    "decode_mission",
    "fit_acceptance_radius",
    "independent_enu",
    "plan_acceptance_radius",
    "refuse_segments",
    "require_segments",
    "require_valid",
]
