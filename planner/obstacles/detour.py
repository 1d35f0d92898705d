"""Dubins-feasible, clearance-keeping joins between two poses.

A join from pose a to pose b is tried in order of cost, each candidate sampled and checked
against the configuration space (:class:`~planner.obstacles.cspace.ObstacleSpace`), so every
join returned keeps the clearance and stays in the field on its *sampled arcs*, not only on its
straight chords (the thesis's known weakness):

1. the shortest Dubins path a -> b;
2. a visibility-graph detour: the shortest obstacle-free polyline a -> b around the obstacles
   grown by an offset >= max(R, margin), poses at its vertices heading along the bisectors,
   Dubins-joined (rounding a grown corner on a circle of radius >= R, which the vehicle can
   drive); then the obstacles grown by margin + 0.25 m (narrow passages);
3. when b's heading is free: b with other headings (shortest Dubins first), direct and by the
   visibility detour;
4. a hard quarter or half turn first ("lead-in"), then 1.-2. from there;
5. the lattice A* (:mod:`planner.obstacles.lattice`) with the tightest turns, ending on b by an
   obstacle-free Dubins shot (to any allowed heading of b).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from planner import dubins
from planner.obstacles import lattice
from planner.obstacles.cspace import ObstacleSpace
from planner.obstacles.visibility import VisibilityGraph, polyline_poses
from planner.params import PlanParams
from planner.path import PATH_STEP_M, path_through

COARSE_STEP_M = 0.4  # first-pass sampling of a candidate join
N_HEADINGS = 16  # alternative headings for a free-heading end pose
LATTICE_EXPANSIONS = 800
LATTICE_MAX_M = 15.0  # longer joins are split along their visibility polyline instead
N_END_YAWS = 3  # end headings tried per visibility polyline


@dataclass(frozen=True)
class Join:
    poses: np.ndarray  # (K, 3) a, via poses, b (b's heading may differ from the one asked for)
    samples: np.ndarray  # (M, 3) sampled path from a to b inclusive
    curvature: np.ndarray  # (M,)
    how: str  # "direct" | "heading" | "visibility" | "lead_in" | "lattice" | "recover"


@dataclass
class JoinPlanner:
    """Plans joins for one problem; caches visibility graphs per offset."""

    space: ObstacleSpace
    params: PlanParams
    graphs: dict[float, VisibilityGraph] = field(default_factory=dict)
    polylines: dict[tuple, np.ndarray | None] = field(default_factory=dict)
    lattice_failed: set[tuple] = field(default_factory=set)
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def radius(self) -> float:
        return self.params.robot.turning_radius_m

    def offsets(self) -> list[float]:
        """Visibility-graph offsets: corners rounded at >= R first (drivable), then just
        outside the margin (narrow passages)."""
        m, r = self.params.obstacles.safe_margin_m, self.radius
        first, tight = round(max(r, m + 0.25), 6), round(m + 0.25, 6)
        return [first] if first == tight else [first, tight]

    def graph(self, offset: float) -> VisibilityGraph:
        g = self.graphs.get(offset)
        if g is None:
            g = self.graphs[offset] = VisibilityGraph(self.space, offset)
        return g

    def check(self, samples: np.ndarray) -> bool:
        return bool(self.space.admissible(samples[:, :2]).all())

    def through(self, poses: np.ndarray, how: str) -> Join | None:
        """The Dubins chain through ``poses`` if it is admissible (a coarse sampling rejects
        most candidates cheaply: any of its points is a point of the path)."""
        poses = np.asarray(poses, dtype=float)
        if len(poses) < 2:
            if not self.check(path_through(poses, self.radius, COARSE_STEP_M).poses):
                return None
            path = path_through(poses, self.radius, PATH_STEP_M)
            if self.check(path.poses):
                return Join(poses, path.poses, path.curvature, how)
            return None
        # one Dubins solve for both samplings (what path_through does, twice)
        sol = dubins.shortest(poses[:-1], poses[1:], self.radius)
        coarse, _, _ = dubins.sample_many(
            poses[:-1], sol.word, sol.segments, self.radius, COARSE_STEP_M
        )
        if not self.check(coarse):
            return None
        samples, curvature, _ = dubins.sample_many(
            poses[:-1], sol.word, sol.segments, self.radius, PATH_STEP_M
        )
        if self.check(samples):
            return Join(poses, samples, curvature, how)
        return None

    def join_fixed(self, a: np.ndarray, b: np.ndarray) -> Join | None:
        """Direct Dubins or visibility detour, keeping both end headings."""
        a = np.asarray(a, dtype=float).reshape(3)
        b = np.asarray(b, dtype=float).reshape(3)
        found = self.through(np.vstack([a, b]), "direct") or self._visibility(a, b)
        if found is not None:
            self._count(found.how)
        return found

    def pair(
        self,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray | None,
        tries: int = 8,
        *,
        detours: bool = False,
        skip_own: bool = False,
        stop: bool = False,
    ) -> tuple[Join, Join | None] | None:
        """Joins a -> b -> c with b's heading chosen to make both admissible (shortest total
        Dubins length first); with ``c`` None only a -> b counts. Direct joins only, or with
        ``detours`` also visibility detours; ``skip_own`` leaves out b's current heading;
        ``stop``: the path ends at b (see :meth:`heading_candidates`)."""
        join = self._fixed if detours else self._direct
        yaws = self.heading_candidates(a, b, c, stop=stop)
        if skip_own:
            yaws = yaws[np.abs(dubins.wrap_angle(yaws - b[2])) > 1e-6]
        goals = np.column_stack([np.broadcast_to(b[:2], (len(yaws), 2)), yaws])
        cost = dubins.distance(np.broadcast_to(a, goals.shape), goals, self.radius)
        if c is not None:
            cost = cost + dubins.distance(goals, np.broadcast_to(c, goals.shape), self.radius)
        order = np.argsort(cost, kind="stable")[:tries]
        if not detours:
            # one vectorised coarse check of all candidate joins weeds most of them out
            ok = self.coarse_ok(np.broadcast_to(a, goals[order].shape), goals[order])
            if c is not None:
                ok &= self.coarse_ok(goals[order], np.broadcast_to(c, goals[order].shape))
            order = order[ok]
        for g in order:
            first = join(a, goals[g])
            if first is None:
                continue
            if c is None:
                self._count(first.how)
                return first, None
            second = join(goals[g], c)
            if second is not None:
                self._count(first.how)
                return first, second
        return None

    def coarse_ok(self, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
        """(N,) bool: the shortest Dubins joins q0[k] -> q1[k], sampled coarsely, are admissible
        (a necessary condition, checked for all N in one vectorised pass)."""
        q0 = np.asarray(q0, dtype=float).reshape(-1, 3)
        q1 = np.asarray(q1, dtype=float).reshape(-1, 3)
        if len(q0) == 0:
            return np.zeros(0, dtype=bool)
        sol = dubins.shortest(q0, q1, self.radius)
        xy, _, first = dubins.sample_many(
            q0, sol.word, sol.segments, self.radius, COARSE_STEP_M, include_end=False
        )
        bad = ~self.space.admissible(xy[:, :2]) if len(xy) else np.zeros(0, dtype=bool)
        counts = np.diff(first)
        n_bad = np.zeros(len(q0), dtype=np.int64)
        if len(xy):
            has = counts > 0
            n_bad[has] = np.add.reduceat(bad.astype(np.int64), first[:-1][has])
        end_ok = self.space.admissible(q1[:, :2])
        return (n_bad == 0) & end_ok

    def _direct(self, a: np.ndarray, b: np.ndarray) -> Join | None:
        return self.through(np.vstack([a, b]), "heading")

    def _fixed(self, a: np.ndarray, b: np.ndarray) -> Join | None:
        return self.through(np.vstack([a, b]), "heading") or self._visibility(a, b)

    def trapped(self, pose: np.ndarray) -> bool:
        """True when no hard-left, straight or hard-right quarter turn out of ``pose`` is
        admissible: its heading faces the keep-out or the field edge too closely."""
        return bool(self.trapped_many(np.asarray(pose, dtype=float).reshape(1, 3))[0])

    def trapped_many(self, poses: np.ndarray) -> np.ndarray:
        """(N,) :meth:`trapped` for many poses in one vectorised check."""
        r = self.radius
        # fine near the pose, where a heading a few degrees into a boundary it sits on shows
        s = np.concatenate([np.linspace(0.02, 0.4, 10), np.linspace(0.5, 0.5 * np.pi * r, 8)])
        kappa = np.array([1.0 / r, 0.0, -1.0 / r])
        p = np.asarray(poses, dtype=float).reshape(-1, 1, 1, 3)
        arcs = dubins.advance(p, kappa[None, :, None], s[None, None, :])  # (N, 3, S, 3)
        ok = self.space.admissible(arcs[..., :2].reshape(-1, 2)).reshape(arcs.shape[:3])
        return ~ok.all(axis=2).any(axis=1)

    def join(
        self,
        a: np.ndarray,
        b: np.ndarray,
        *,
        free_heading: bool = False,
        skip_own: bool = False,
        stop: bool = False,
    ) -> Join | None:
        """An admissible join a -> b (see the module docstring); None when every try failed.
        ``skip_own`` (with ``free_heading``) never keeps b's current heading; ``stop``: the path
        ends at b, so b may face a boundary (see :meth:`heading_candidates`)."""
        a = np.asarray(a, dtype=float).reshape(3)
        b = np.asarray(b, dtype=float).reshape(3)
        skip_own = skip_own and free_heading
        found = None
        if not skip_own:
            found = self.through(np.vstack([a, b]), "direct") or self._visibility(a, b)
        if found is None and free_heading:
            yaws = self.heading_candidates(a, b, None, stop=stop)[1:]
            ends = np.column_stack([np.broadcast_to(b[:2], (len(yaws), 2)), yaws])
            ok = self.coarse_ok(np.broadcast_to(a, ends.shape), ends)
            for end in ends[ok]:
                found = self.through(np.vstack([a, end]), "heading")
                if found is not None:
                    break
            if found is None:
                found = self._visibility(a, b, yaws=yaws, stop=stop)
        if found is None:
            found = self._lead_in(a, b, free_heading, skip_own, stop)
        if found is None and np.hypot(*(a[:2] - b[:2])) <= LATTICE_MAX_M:
            found = self._lattice(a, b, free_heading, skip_own, stop)
        self._count("failed" if found is None else found.how)
        return found

    def _lead_in(
        self, a: np.ndarray, b: np.ndarray, free_heading: bool, skip_own: bool, stop: bool = False
    ) -> Join | None:
        """Start with a hard turn (a quarter or half circle either way) and join from there:
        the shortest Dubins word may turn towards an obstacle that another word avoids."""
        r = self.radius
        ends = [b]
        if free_heading:
            yaws = self.heading_candidates(a, b, None, stop=stop)[1:4]
            ends = [np.array([b[0], b[1], y]) for y in yaws]
            if not skip_own:
                ends.insert(0, b)
        for s_len in (0.5 * np.pi * r, np.pi * r):
            for k in (1.0 / r, -1.0 / r):
                s = np.linspace(0.0, s_len, int(np.ceil(s_len / PATH_STEP_M)) + 1)
                arc = dubins.advance(a, np.full_like(s, k), s)
                if not self.check(arc):
                    continue
                via = arc[-1].copy()
                via[2] = float(dubins.wrap_angle(via[2]))
                for end in ends:
                    rest = self.through(np.vstack([via, end]), "lead_in") or self._visibility(
                        via, end
                    )
                    if rest is None:
                        continue
                    curv = np.concatenate([np.full(len(arc) - 1, k), rest.curvature])
                    arc_s = arc[:-1].copy()
                    arc_s[:, 2] = dubins.wrap_angle(arc_s[:, 2])
                    return Join(
                        np.vstack([a, rest.poses]),
                        np.vstack([arc_s, rest.samples]),
                        curv,
                        "lead_in",
                    )
        return None

    def join_via(self, a: np.ndarray, via: np.ndarray, slack: float, c: np.ndarray) -> Join | None:
        """A join a -> c passing within ``slack`` of the point ``via`` (the lattice with a
        coverage constraint): for a route pose that cannot be driven through with any heading,
        e.g. near a concave corner, but whose weeds must still be passed. c keeps its heading."""
        via = np.asarray(via, dtype=float)[:2]
        if slack <= 0.0:
            return None
        if np.hypot(*(a[:2] - via)) + np.hypot(*(via - c[:2])) > 2.0 * LATTICE_MAX_M:
            return None
        r = self.radius
        room = self.space.turn_room(r)
        if room.is_empty or room.distance(shapely.Point(via)) > slack:
            return None  # no radius-R turn passes within reach (a pocket): futile
        spec = lattice.LatticeSpec(
            radius=r,
            curvatures=(1.0 / r, 0.0, -1.0 / r),
            step=max(0.25 * r, self.params.obstacles.grid_cell_m),
            cell=self.params.obstacles.grid_cell_m,
            max_expansions=2 * LATTICE_EXPANSIONS,
        )
        res = lattice.search(
            a, np.asarray(c, dtype=float).reshape(1, 3), self.space, spec, via=(via, slack)
        )
        self._count("failed" if res is None else "lattice_via")
        if res is None:
            return None
        return Join(res.poses, res.samples, res.curvature, "lattice_via")

    def polyline(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """Shortest obstacle-free polyline a -> b around the obstacles (first offset)."""
        return self._shortest(self.offsets()[0], a, b)

    def _shortest(self, off: float, a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
        """Visibility-graph polyline, cached: many headings are tried between the same points."""
        key = (off, *np.round(np.asarray(a)[:2], 9), *np.round(np.asarray(b)[:2], 9))
        if key not in self.polylines:
            self.polylines[key] = self.graph(off).shortest_path(a[:2], b[:2])
        return self.polylines[key]

    def _count(self, how: str) -> None:
        self.stats[how] = self.stats.get(how, 0) + 1

    def heading_candidates(
        self, a: np.ndarray, b: np.ndarray, c: np.ndarray | None, *, stop: bool = False
    ) -> np.ndarray:
        """Headings worth trying at b: its own, the chords a->b and b->c, the tangents of the
        nearest keep-out boundary when it is near, and an even grid; b's own first, the rest
        by Dubins length from a. Near a boundary, headings that cannot drive on ("trapped")
        are left out -- unless ``stop``: the path ends at b, and the heading that drives into a
        dead-end slot is often the only one that reaches it."""
        extra = [np.arctan2(b[1] - a[1], b[0] - a[0])]
        if c is not None:
            extra.append(np.arctan2(c[1] - b[1], c[0] - b[0]))
        extra.extend(self.space.boundary_tangents(b[:2], 2.0 * self.radius))
        grid = np.arange(N_HEADINGS) * (2.0 * np.pi / N_HEADINGS)
        yaws = np.concatenate([np.asarray(extra, dtype=float), grid])
        goals = np.column_stack([np.broadcast_to(b[:2], (len(yaws), 2)), yaws])
        if not stop and not self.space.admissible_within(b[None, :2], 2.0 * self.radius)[0]:
            # near a boundary: a heading that cannot drive on is no use, whatever leads to it
            free = ~self.trapped_many(goals)
            if free.any():
                yaws, goals = yaws[free], goals[free]
        cost = dubins.distance(np.broadcast_to(a, goals.shape), goals, self.radius)
        return np.concatenate([[b[2]], yaws[np.argsort(cost, kind="stable")]])

    def _visibility(
        self, a: np.ndarray, b: np.ndarray, yaws: np.ndarray | None = None, stop: bool = False
    ) -> Join | None:
        """Dubins chain through the visibility polyline's vertex poses; with ``yaws`` b may end
        on any of them (tried: the last edge's direction, unless trapped and not ``stop``, then
        ``yaws`` in order, at most ``N_END_YAWS``), else on its own heading."""
        for off in self.offsets():
            poly = self._shortest(off, a, b)
            if poly is None or len(poly) < 3:
                continue
            if yaws is None:
                ends = [b[2]]
            else:
                last = float(np.arctan2(*(poly[-1] - poly[-2])[::-1]))
                ends = list(yaws[:N_END_YAWS])
                if stop or not self.trapped(np.array([b[0], b[1], last])):
                    ends.insert(0, last)
            for end in ends:
                poses = polyline_poses(poly, a[2], end)
                found = self.through(poses, "visibility")
                if found is not None:
                    return found
                # Vertices closer than R to their predecessor force loops: drop them.
                keep = [0]
                for k in range(1, len(poses) - 1):
                    if np.hypot(*(poses[k, :2] - poses[keep[-1], :2])) >= self.radius:
                        keep.append(k)
                keep.append(len(poses) - 1)
                if len(keep) < len(poses):
                    found = self.through(poses[keep], "visibility")
                    if found is not None:
                        return found
        return None

    def _lattice(
        self,
        a: np.ndarray,
        b: np.ndarray,
        free_heading: bool,
        skip_own: bool = False,
        stop: bool = False,
    ) -> Join | None:
        r = self.radius
        key = (*np.round(a, 6), *np.round(b, 6), free_heading, skip_own, stop)
        if key in self.lattice_failed:
            return None
        goals = b[None, :]
        if free_heading:
            yaws = self.heading_candidates(a, b, None, stop=stop)[1 if skip_own else 0 :]
            goals = np.column_stack([np.broadcast_to(b[:2], (len(yaws), 2)), yaws])
        # Out of the turning room (a concave corner's pocket, a slot narrower than 2R) a search
        # rarely succeeds: give it a small budget.
        room = self.space.turn_room(r)
        inside = shapely.intersects_xy(room, [a[0], b[0]], [a[1], b[1]]).all()
        spec = lattice.LatticeSpec(
            radius=r,
            curvatures=(1.0 / r, 0.0, -1.0 / r),
            step=max(0.5 * r, self.params.obstacles.grid_cell_m),
            cell=self.params.obstacles.grid_cell_m,
            max_expansions=LATTICE_EXPANSIONS if inside else LATTICE_EXPANSIONS // 5,
        )
        res = lattice.search(a, goals, self.space, spec)
        if res is None:
            self.lattice_failed.add(key)
            return None
        return Join(res.poses, res.samples, res.curvature, "lattice")
