"""Area targets -> sweep points every planner already covers, and the plan mapped back.

A drone-surveyed weed whose fix one pass of the tool cannot cover (``Weeds.region`` > 0, see
:func:`planner.problem.area_mask`) must be found by the camera and extracted by the tool
wherever in its confidence disk (radius rho) it really is. So the path must bring the tool
within r = tool half-width - tracking margin of *every point* of the disk; the camera, wider
than the tool and ahead of it, then sees each point before the tool reaches it (the validator
checks both, :mod:`planner.areacheck`, without trusting this module).

The disk is cut into n parallel strips of width w = 2 rho / n along one sweep direction (the
field's long axis, so the strips of neighbouring weeds line up into long passes). On the
centre line of each strip lie *sweep points* at most a apart (``robot.area_station_m``),
spanning the disk's chord over the strip. Each is a synthetic weed of radius

    r_s = r - hypot(w / 2, a / 2)

so that a path within r_s of every sweep point is within r of every point of the disk: a
disk point q in strip j lies within w/2 across and a/2 along of a sweep point g, so
|q - path| <= |q - g| + r_s <= r. n is the fewest strips that leave r_s >= ``_MIN_SLACK_M``:
as few passes as the tool's width allows.

:func:`expand_areas` builds the planning problem (the original weeds first, with the area
weeds set aside, then the sweep points); :func:`collapse` maps the plan back onto the
original weeds: a target covering sweep points covers their area weed, and a sweep point the
plan lists unreachable makes its area weed unreachable (``area_blocked``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import shapely
import shapely.affinity

from planner.params import PlanParams, RobotParams
from planner.types import PlanResult, Problem, Route, Targets, Unreachable, Weeds

_MIN_SLACK_M = 0.01  # least slack r_s a sweep point keeps (the planners' pass-by tolerance)
_GUARD_M = 1e-9  # float rounding of the distance sums


@dataclass(frozen=True)
class Expansion:
    """The planning problem for a survey with area targets, and how to map it back."""

    problem: Problem  # original weeds (area weeds set aside) + sweep points
    n_weeds: int  # original weeds are indices 0 .. n_weeds - 1
    owner: np.ndarray  # (P,) original index of the area weed of each sweep point
    rows: int  # lattice rows holding sweep points
    regions: dict[int, list[int]]  # area weed -> the sweep points (0-based) it needs
    cells: np.ndarray  # (P, 2) lattice cell (row j, station k) of each sweep point
    origin: np.ndarray  # lattice frame: world = origin + x u + y v
    angle: float  # sweep direction (u), radians CCW from east
    strip_m: float  # w
    station_m: float  # a

    def _axes(self) -> tuple[np.ndarray, np.ndarray]:
        u = np.array([math.cos(self.angle), math.sin(self.angle)])
        return u, np.array([-u[1], u[0]])

    def world(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        u, v = self._axes()
        return self.origin + np.asarray(x)[:, None] * u + np.asarray(y)[:, None] * v

    def local(self, xy: np.ndarray) -> np.ndarray:
        u, v = self._axes()
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - self.origin
        return np.stack([d @ u, d @ v], axis=1)


def sweep_angle(problem: Problem) -> float:
    """The sweep direction: the long axis of the field's minimum rotated rectangle."""
    rect = shapely.minimum_rotated_rectangle(problem.field)
    c = shapely.get_coordinates(rect)
    if len(c) < 4:
        return 0.0
    e1, e2 = c[1] - c[0], c[2] - c[1]
    e = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    return float(math.atan2(e[1], e[0])) % math.pi


def lattice(robot: RobotParams) -> tuple[float, float, float]:
    """(strip width w, station spacing a, sweep-point slack r_s) of the sweep lattice."""
    reach = robot.tool_half_width_m - robot.tracking_margin_m
    a = min(robot.area_station_m, reach)
    slack = min(_MIN_SLACK_M, 0.1 * reach)
    w = 2.0 * math.sqrt((reach - slack) ** 2 - (a / 2.0) ** 2)
    return w, a, reach - math.hypot(w / 2.0, a / 2.0) - _GUARD_M


def lattice_cells(cx: float, cy: float, rho: float, w: float, a: float) -> list[tuple[int, int]]:
    """Lattice cells (row j, station k) whose sweep points cover the disk at (cx, cy) in the
    lattice frame (x along the sweep): row j is the centre line y = (j + 0.5) w of the strip
    [j w, (j + 1) w], station k is x = k a. A disk point q lies in some strip j, and within
    the disk's chord over that strip, so the station nearest to it, round(q_x / a), is among
    those taken: |q - sweep point| <= hypot(w / 2, a / 2)."""
    out = []
    for j in range(math.floor((cy - rho) / w), math.floor((cy + rho) / w) + 1):
        lo, hi = j * w, (j + 1) * w
        near = 0.0 if lo <= cy <= hi else min(abs(cy - lo), abs(cy - hi))
        if near > rho:
            continue
        c = math.sqrt(rho * rho - near * near)
        out += [(j, k) for k in range(round((cx - c) / a), round((cx + c) / a) + 1)]
    return out


def expand_areas(problem: Problem, robot: RobotParams) -> Expansion | None:
    """The planning problem with each area target replaced by its sweep points (None: the
    survey has no area target, and is planned exactly as before).

    All area targets share one lattice, aligned with the field's long axis: the sweep points
    of overlapping or neighbouring regions coincide or line up, so the planners can cover
    several regions with one long pass."""
    weeds = problem.weeds
    area = weeds.area_mask
    if not area.any():
        return None
    angle = sweep_angle(problem)
    u = np.array([math.cos(angle), math.sin(angle)])
    v = np.array([-u[1], u[0]])
    origin = (
        np.asarray(problem.field.centroid.coords[0]) if not problem.field.is_empty else np.zeros(2)
    )
    w, a, r_s = lattice(robot)
    cells: dict[tuple[int, int], int] = {}  # cell -> owner (its first area weed)
    for i in np.flatnonzero(area).tolist():
        d = weeds.xy[i] - origin
        for cell in lattice_cells(float(d @ u), float(d @ v), float(weeds.region[i]), w, a):
            cells.setdefault(cell, i)
    jk = np.array(list(cells), dtype=float).reshape(-1, 2)
    own = np.array(list(cells.values()), dtype=int)
    sxy = origin + (jk[:, 1:2] * a) * u[None, :] + ((jk[:, 0:1] + 0.5) * w) * v[None, :]
    n = len(weeds)
    ids = weeds.ids + tuple(f"{weeds.ids[i]}~s{k}" for k, i in enumerate(own.tolist()))
    # The area weeds themselves are set aside (r_i <= 0: no planner aims at them).
    planning = Weeds(
        ids=ids,
        xy=np.vstack([weeds.xy, sxy]),
        sigma=np.concatenate([weeds.sigma, np.zeros(len(sxy))]),
        radius=np.concatenate([weeds.radius, np.full(len(sxy), r_s)]),
    )
    aside = tuple(
        Unreachable(int(i), weeds.ids[i], "uncertainty", "area target (swept)")
        for i in np.flatnonzero(area)
    )
    expanded = replace(problem, weeds=planning, unreachable=problem.unreachable + aside)
    rows = len({j for j, _ in cells})
    return Expansion(
        problem=expanded,
        n_weeds=n,
        owner=own,
        rows=rows,
        regions=_regions(weeds, origin, u, v, w, a, cells),
        cells=jk.astype(int),
        origin=origin,
        angle=angle,
        strip_m=w,
        station_m=a,
    )


def _regions(weeds, origin, u, v, w, a, cells) -> dict[int, list[int]]:
    """Area weed -> indices of every sweep point its region needs (shared ones included)."""
    index = {cell: k for k, cell in enumerate(cells)}
    out: dict[int, list[int]] = {}
    for i in np.flatnonzero(weeds.area_mask).tolist():
        d = weeds.xy[i] - origin
        out[i] = [
            index[c]
            for c in lattice_cells(float(d @ u), float(d @ v), float(weeds.region[i]), w, a)
        ]
    return out


SWEPT = "swept by the area rows"


def planning_view(exp: Expansion, p: Problem) -> Problem:
    """What a planner is given (``p``: the expanded problem, marked as the pipeline marks it):
    the point weeds only, the sweep points set aside; the rows that cover them are added by
    :func:`add_sweeps`."""
    aside = tuple(
        Unreachable(exp.n_weeds + k, p.weeds.ids[exp.n_weeds + k], "uncertainty", SWEPT)
        for k in range(len(exp.owner))
    )
    return replace(p, unreachable=p.unreachable + aside)


def sweep_segments(exp: Expansion, problem: Problem, params: PlanParams) -> np.ndarray:
    """(S, 5) straight passes (y, x0, x1, piece start, piece end) in the lattice frame: each
    lattice row's sweep points, runs closer than a U-turn's length (2 pi R) merged, clipped to
    the field less the grown obstacles (the drivable piece of the row is kept for the lead)."""
    from planner.lawnmower import _row_pieces
    from planner.obstacles.cspace import grown_obstacles

    R = params.robot.turning_radius_m
    w, a = exp.strip_m, exp.station_m
    drivable = problem.field
    grown = grown_obstacles(problem, params)
    if grown is not None:
        drivable = drivable.difference(grown)
    c = exp.origin
    local = shapely.affinity.rotate(
        shapely.affinity.translate(drivable, -c[0], -c[1]),
        -exp.angle,
        origin=(0, 0),
        use_radians=True,
    )
    xmin, _, xmax, _ = local.bounds
    out = []
    for j in np.unique(exp.cells[:, 0]).tolist():
        ks = np.sort(exp.cells[exp.cells[:, 0] == j, 1])
        split = np.flatnonzero(np.diff(ks) * a > 2 * math.pi * R)
        y = (j + 0.5) * w
        pieces = _row_pieces(local, y, xmin, xmax)
        for run in np.split(ks, split + 1):
            x0, x1 = float(run[0] * a), float(run[-1] * a)
            for pa, pb in pieces:
                lo, hi = max(x0, pa), min(x1, pb)
                if hi >= lo:
                    out.append((y, lo, max(hi, lo + 0.05), pa, pb))
    return np.array(out, dtype=float).reshape(-1, 5)


def add_sweeps(raw: PlanResult, exp: Expansion, problem: Problem, params: PlanParams) -> PlanResult:
    """The planner's path for the point weeds, then the area rows as straight passes in
    boustrophedon order (the lawnmower's row order, from where the planner's path ends),
    each entered ``camera_offset_m + camera_length_m / 2`` early (the camera, ahead of the
    tool, must see a row's first weeds before the tool gets there), Dubins-joined."""
    from planner.lawnmower import order_rows
    from planner.path import concat, path_through

    robot = params.robot
    R = robot.turning_radius_m
    lead = max(robot.camera_offset_m + robot.camera_length_m / 2.0, 0.0)
    seg = sweep_segments(exp, problem, params)
    unreachable = [u for u in raw.unreachable if u.detail != SWEPT]
    if len(seg) == 0:
        return replace(raw, unreachable=unreachable)
    end = raw.path.poses[-1]
    end_local = exp.local(end[None, :2])[0]
    order = order_rows(seg[:, :3], float(end_local[1]), 2.0 * R)
    xs, ys, yaws = [], [], []
    for idx, ltr in order:
        y, x0, x1, pa, pb = seg[idx]
        xs += [max(x0 - lead, pa), x1] if ltr else [min(x1 + lead, pb), x0]
        ys += [y, y]
        yaws += [exp.angle if ltr else exp.angle + math.pi] * 2
    xy = exp.world(np.array(xs), np.array(ys))
    yaw = np.mod(np.array(yaws) + math.pi, 2 * math.pi) - math.pi
    poses = np.column_stack([xy, yaw])
    sweep = path_through(np.vstack([end[None, :], poses]), R)
    path = concat([raw.path, sweep])
    route = Route(np.vstack([raw.route.poses, poses]))
    trace = {**raw.trace, "area_passes": len(order), "area_length_m": path.length - raw.path.length}
    return replace(raw, route=route, path=path, unreachable=unreachable, trace=trace)


def _owner_of(exp: Expansion, j: int) -> int:
    return j if j < exp.n_weeds else int(exp.owner[j - exp.n_weeds])


def collapse(result: PlanResult, exp: Expansion, original: Problem) -> PlanResult:
    """The plan in terms of the original weeds (see the module docstring)."""
    n = exp.n_weeds
    area = original.weeds.area_mask
    members = tuple(
        tuple(sorted({_owner_of(exp, j) for j in mem})) for mem in result.targets.members
    )
    targets = Targets(xy=result.targets.xy, radius=result.targets.radius, members=members)
    unreachable: list[Unreachable] = []
    blocked: dict[int, list[str]] = {}
    lost: dict[int, str] = {}  # sweep point -> why it is unreachable
    for u in result.unreachable:
        if u.weed_index < n:
            if not area[u.weed_index]:  # an area weed is planned by its sweep points only
                unreachable.append(u)
        else:
            lost[u.weed_index - n] = u.reason
    for i, need in exp.regions.items():
        reasons = [lost[k] for k in need if k in lost]
        if reasons:
            blocked[i] = reasons
    for i, reasons in sorted(blocked.items()):
        total = len(exp.regions[i])
        why = ", ".join(sorted(set(reasons)))
        unreachable.append(
            Unreachable(
                i,
                original.weeds.ids[i],
                "area_blocked",
                f"{len(reasons)} of {total} sweep points of its region unreachable ({why})",
            )
        )
    repaired = sorted({_owner_of(exp, j) for j in result.repaired_weeds})
    trace = {
        **result.trace,
        "areas": {
            "weeds": int(area.sum()),
            "sweep_points": len(exp.owner),
            "rows": exp.rows,
            "passes": int(result.trace.get("area_passes", 0)),
            "extra_length_m": float(result.trace.get("area_length_m", 0.0)),
        },
    }
    return replace(
        result, targets=targets, unreachable=unreachable, repaired_weeds=repaired, trace=trace
    )
