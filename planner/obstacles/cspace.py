"""Configuration space: obstacles grown by the safe margin, the drivable region, and what the
tool can still reach (thesis chapter 5 §3.1, "ExtendPolygonForSafeMargin").

The tool centre is the reference point, so the robot body is accounted for by growing every
obstacle by ``safe_margin_m``: a path keeps the clearance iff no sample lies inside the grown
obstacles. The validator (:mod:`planner.validate`) grows ``problem.obstacles`` with shapely's
default buffer; here the keep-out is grown by ``EPS_M`` more with the same resolution, which
contains the validator's polygon (same arc angles, larger radius), so anything admissible here
is admissible there. The field is shrunk by ``EPS_M`` the same way.

A weed is reachable iff some admissible tool position lies within its r_i, i.e. its distance to
the drivable region (field minus grown obstacles) is at most r_i -- the validator's definition.
Targets of reachable weeds that lie inside the margin are moved onto the drivable side, within
r_i of the weed (:func:`adjust_targets`), so planners never aim into the keep-out; where the
obstacles split the drivable region, onto the start's part of it (a weed straddling a wall is
aimed at from the start's side).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from planner.geometry import COVER_EPS_M
from planner.params import PlanParams
from planner.types import Problem, Targets, Unreachable

EPS_M = 1e-4  # extra growth of the keep-out (and shrink of the field) over the validator's rule
# A polygonal buffer is inscribed in the true rounded one; a fine one (chord sag
# margin * (1 - cos(pi / 256)) ~ 1e-4 m at 1.4 m) lies within EPS_M of the exact Minkowski sum.
_FINE_QUAD_SEGS = 64
_PUSH_M = 1e-3  # how far a projected target is pushed into the drivable region, at most


def grow(obstacles: BaseGeometry, margin_m: float) -> BaseGeometry:
    """Obstacles grown by the safe margin: THE keep-out rule, at shapely's default buffer
    resolution (16 segments per quarter circle); the validator, the planners, ``mission plan``'s
    start check and the plot all grow obstacles here, so they agree on every corner."""
    return obstacles.buffer(margin_m, quad_segs=16)


def grown_obstacles(problem: Problem, params: PlanParams) -> BaseGeometry | None:
    """The problem's obstacles grown by ``params.obstacles.safe_margin_m``; None without any."""
    raw = problem.obstacles
    if raw is None or raw.is_empty:
        return None
    return grow(raw, params.obstacles.safe_margin_m)


@dataclass(frozen=True)
class ObstacleSpace:
    """The keep-out and drivable region of one problem, prepared for fast point queries."""

    field: Polygon  # operational area
    raw: BaseGeometry | None  # obstacles as given
    margin: float  # safe margin, metres
    start: tuple[float, float] | None = None  # the robot's start: targets go to its part

    @classmethod
    def of(cls, problem: Problem, params: PlanParams) -> ObstacleSpace:
        raw = problem.obstacles
        if raw is not None and raw.is_empty:
            raw = None
        start = (float(problem.start.x), float(problem.start.y))
        return cls(field=problem.field, raw=raw, margin=params.obstacles.safe_margin_m, start=start)

    @cached_property
    def grown(self) -> BaseGeometry:
        """The keep-out as the validator has it (obstacles grown by the margin)."""
        if self.raw is None:
            return shapely.Polygon()
        return _prepared(grow(self.raw, self.margin))

    @cached_property
    def keepout(self) -> BaseGeometry:
        """The stricter keep-out used for planning: the validator's polygon grown by EPS_M, united
        with a fine buffer that holds the exact margin-grown obstacles to within ~EPS_M."""
        if self.raw is None:
            return shapely.Polygon()
        fine = self.raw.buffer(self.margin + EPS_M, quad_segs=_FINE_QUAD_SEGS)
        return _prepared(shapely.union(self.grown.buffer(EPS_M), fine))

    @cached_property
    def keepout_boundary(self) -> BaseGeometry | None:
        return None if self.raw is None else _prepared(self.keepout.boundary)

    @cached_property
    def field_boundary(self) -> BaseGeometry:
        return _prepared(self.field.boundary)  # holes included

    @cached_property
    def inner_field(self) -> BaseGeometry:
        return _prepared(self.field.buffer(-EPS_M))

    @cached_property
    def free(self) -> BaseGeometry:
        """Drivable region as the validator has it: field minus grown obstacles."""
        return _prepared(self.field.difference(self.grown) if self.raw is not None else self.field)

    @cached_property
    def admissible_region(self) -> BaseGeometry:
        """Drivable region used for planning (stricter than :attr:`free` by EPS_M)."""
        region = self.inner_field
        if self.raw is not None:
            region = region.difference(self.keepout)
        return _prepared(region)

    @cached_property
    def home_region(self) -> BaseGeometry | None:
        """The part(s) of the admissible region nearest the start when obstacles split it,
        else None (the whole region is the start's). A path from the start stays in this
        part, so a target is moved into it (:meth:`project`): a weed whose disk straddles a
        wall is aimed at from the start's side, not beyond the wall."""
        if self.raw is None or self.start is None:
            return None
        parts = [g for g in shapely.get_parts(self.admissible_region) if g.area > 0.0]
        if len(parts) < 2:
            return None
        d = shapely.distance(np.asarray(parts, dtype=object), shapely.Point(self.start))
        near = [g for g, dg in zip(parts, d.tolist(), strict=True) if dg <= float(d.min()) + 1e-9]
        return _prepared(shapely.union_all(near))

    def reachable(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: admissible and in the start's part of the admissible region."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ok = self.admissible(xy)
        home = self.home_region
        if home is not None and ok.any():
            ok &= shapely.intersects_xy(home, xy[:, 0], xy[:, 1])
        return ok

    def turn_centres(self, radius: float) -> BaseGeometry:
        """Centres of the disks of ``radius`` inside the admissible region (its erosion):
        a pose whose turning circles are centred here can turn either way. Cached.

        Polygonal: near a convex obstacle corner its chords cut the true offset arc by the
        sagitta (~2 mm at R = 2 m), so it is a prefilter; paths are still checked sample by
        sample."""
        key = round(float(radius), 9)
        cache = self.__dict__.setdefault("_turn_centres", {})
        if key not in cache:
            cache[key] = _prepared(self.admissible_region.buffer(-radius))
        return cache[key]

    def turn_room(self, radius: float) -> BaseGeometry:
        """Points on some circle of ``radius`` inside the admissible region (its morphological
        opening): where a vehicle of that turning radius can at least turn round. Cached."""
        key = round(float(radius), 9)
        cache = self.__dict__.setdefault("_turn_room", {})
        if key not in cache:
            cache[key] = _prepared(self.turn_centres(radius).buffer(radius))
        return cache[key]

    def admissible(self, xy: np.ndarray) -> np.ndarray:
        """(N,) bool: the points are inside the field and outside the keep-out."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ok = shapely.contains_xy(self.inner_field, xy[:, 0], xy[:, 1])
        if self.raw is not None and ok.any():
            ok &= ~shapely.intersects_xy(self.keepout, xy[:, 0], xy[:, 1])
        return ok

    def segment_admissible(self, xy: np.ndarray) -> bool:
        """The polyline through ``xy`` lies wholly in the admissible region, pieces included."""
        line = shapely.linestrings(np.asarray(xy, dtype=float).reshape(-1, 2))
        return bool(shapely.contains(self.admissible_region, line))

    def project(self, xy: np.ndarray, limit: np.ndarray | None = None) -> np.ndarray:
        """Nearest admissible point in the start's part to each point (such points come back
        unchanged; without a split, the nearest admissible point).

        Points are projected onto the region and pushed ``_PUSH_M`` into it; with ``limit``
        the push never takes a point farther than ``limit`` from where it started (so a
        target stays within r_i of its weed).
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2).copy()
        bad = np.flatnonzero(~self.reachable(xy))
        home = self.home_region
        region = self.admissible_region if home is None else home
        if len(bad) == 0 or region.is_empty:
            return xy
        pts = shapely.points(xy[bad])
        near = shapely.get_coordinates(shapely.shortest_line(pts, region))[1::2]
        d = np.hypot(*(near - xy[bad]).T)
        u = np.divide(near - xy[bad], d[:, None], out=np.zeros_like(near), where=d[:, None] > 0)
        push = np.full(len(bad), _PUSH_M)
        if limit is not None:
            lim = np.asarray(limit, dtype=float).reshape(-1)[bad]
            push = np.clip(np.minimum(push, 0.5 * (lim - d)), 0.0, None)
        out = near + u * push[:, None]
        # The push follows the projection direction; if that left the region, keep the foot.
        still = ~self.reachable(out)
        out[still] = near[still]
        xy[bad] = out
        return xy

    def admissible_within(self, xy: np.ndarray, distance: float) -> np.ndarray:
        """(N,) bool: the disk of ``distance`` around each point is wholly admissible (a cheap
        "far from every boundary" test)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        pts = shapely.points(xy)
        ok = shapely.distance(self.field_boundary, pts) > distance
        ok &= shapely.contains_xy(self.inner_field, xy[:, 0], xy[:, 1])
        if self.raw is not None:
            ok &= shapely.distance(self.keepout, pts) > distance
        return ok

    def boundary_tangents(self, xy: np.ndarray, within: float) -> list[float]:
        """The two tangent headings of the nearest keep-out or field boundary, if within reach."""
        p = shapely.Point(np.asarray(xy, dtype=float).reshape(2))
        out: list[float] = []
        for geom in (self.keepout_boundary, self.field_boundary):
            if geom is None or geom.is_empty or geom.distance(p) > within:
                continue
            q = shapely.get_coordinates(shapely.shortest_line(p, geom))[1]
            n = np.asarray(p.coords[0]) - q
            if np.hypot(*n) < 1e-12:
                continue
            base = float(np.arctan2(n[1], n[0]))
            out += [base + np.pi / 2.0, base - np.pi / 2.0]
        return out

    def distance_to_free(self, xy: np.ndarray) -> np.ndarray:
        """(N,) distance of each point to the validator's drivable region (0 inside)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.free.is_empty:
            return np.full(len(xy), np.inf)
        return shapely.distance(self.free, shapely.points(xy))


def _prepared(geom: BaseGeometry) -> BaseGeometry:
    shapely.prepare(geom)
    return geom


def mark_unreachable(problem: Problem, params: PlanParams) -> Problem:
    """The problem with every weed no admissible tool position can cover listed unreachable.

    A weed is unreachable iff its r_i-disk misses the drivable region (field minus obstacles
    grown by the safe margin, as :mod:`planner.validate` grows them). The reason is
    "inside_obstacle" when the disk reaches a grown obstacle, else "outside_field" -- the two
    codes the validator checks. Weeds already listed (e.g. "uncertainty") keep their entry.
    Every other weed must be covered.
    """
    return mark_unreachable_in_grown(problem, grown_obstacles(problem, params))


def mark_unreachable_in_grown(problem: Problem, grown: BaseGeometry | None) -> Problem:
    """:func:`mark_unreachable` with the grown obstacles given (``None``: no obstacles)."""
    weeds = problem.weeds
    # An area target (planner.areas) has r_i <= 0 and is planned by its sweep points: the
    # pipeline judges those, and lists the target "area_blocked" where they cannot be reached.
    cand = np.flatnonzero(problem.reachable_mask & ~weeds.area_mask)
    if len(cand) == 0:
        return problem
    if grown is not None and grown.is_empty:
        grown = None
    free = problem.field if grown is None else problem.field.difference(grown)
    shapely.prepare(free)
    pts = shapely.points(weeds.xy[cand])
    d_free = np.full(len(cand), np.inf) if free.is_empty else shapely.distance(free, pts)
    lost = d_free > weeds.radius[cand] + COVER_EPS_M  # the shared coverage slack
    if not lost.any():
        return problem
    idx = cand[lost]
    d_obs = shapely.distance(grown, pts[lost]) if grown is not None else np.full(len(idx), np.inf)
    added = []
    for i, dob, dfr in zip(idx.tolist(), d_obs.tolist(), d_free[lost].tolist(), strict=True):
        ri = float(weeds.radius[i])
        if dob < ri:
            reason = "inside_obstacle"
            detail = (
                f"coverage disk (r = {ri:.3f} m) inside the obstacles grown by the safe margin "
                f"({dfr:.3f} m from the drivable region)"
            )
        else:
            reason = "outside_field"
            detail = f"coverage disk (r = {ri:.3f} m) outside the field ({dfr:.3f} m away)"
        added.append(Unreachable(weed_index=i, weed_id=weeds.ids[i], reason=reason, detail=detail))
    merged = tuple(sorted(problem.unreachable + tuple(added), key=lambda u: u.weed_index))
    return dataclasses.replace(problem, unreachable=merged)


def weed_targets(problem: Problem, params: PlanParams, index: np.ndarray) -> np.ndarray:
    """(N, 2) an admissible tool position within r_i of each listed weed (the weed itself when
    admissible, else its projection onto the drivable region)."""
    index = np.asarray(index, dtype=np.intp).reshape(-1)
    space = ObstacleSpace.of(problem, params)
    weeds = problem.weeds
    return space.project(weeds.xy[index], limit=weeds.radius[index])


def adjust_targets(targets: Targets, problem: Problem, params: PlanParams) -> Targets:
    """Move every target that lies in the keep-out (or outside the field) onto the drivable side.

    A target keeps its members when the nearest admissible point still covers them all (its
    slack shrinks accordingly); otherwise it is split into one target per member, each at the
    member's own nearest admissible point within r_i. Weeds listed unreachable are dropped from
    the members. The :class:`~planner.types.Targets` coverage guarantee holds for the result.
    """
    space = ObstacleSpace.of(problem, params)
    weeds = problem.weeds
    reach = problem.reachable_mask
    xy = np.asarray(targets.xy, dtype=float).reshape(-1, 2)
    if len(xy) == 0:
        return targets
    bad = ~space.reachable(xy)
    if not bad.any() and all(reach[list(m)].all() for m in targets.members if m):
        return targets
    moved = space.project(xy)
    out_xy: list[np.ndarray] = []
    out_r: list[float] = []
    out_m: list[tuple[int, ...]] = []
    for k, members in enumerate(targets.members):
        mem = tuple(j for j in members if reach[j])
        if not mem:
            continue
        if not bad[k]:
            out_xy.append(xy[k])
            out_r.append(float(targets.radius[k]))
            out_m.append(mem)
            continue
        m = np.asarray(mem, dtype=np.intp)
        slack = weeds.radius[m] - np.hypot(*(weeds.xy[m] - moved[k]).T)
        if np.all(slack >= 0.0) and space.reachable(moved[k])[0]:
            out_xy.append(moved[k])
            out_r.append(float(max(slack.min() - 1e-9, 0.0)))
            out_m.append(mem)
            continue
        own = space.project(weeds.xy[m], limit=weeds.radius[m])
        for j, p in zip(mem, own, strict=True):
            out_xy.append(p)
            out_r.append(float(max(weeds.radius[j] - np.hypot(*(weeds.xy[j] - p)) - 1e-9, 0.0)))
            out_m.append((j,))
    order = np.argsort([min(m) for m in out_m], kind="stable")
    return Targets(
        xy=np.asarray(out_xy, dtype=float).reshape(-1, 2)[order],
        radius=np.asarray(out_r, dtype=float)[order],
        members=tuple(out_m[i] for i in order),
    )
