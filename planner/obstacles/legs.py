"""Obstacle-free straight moves for the behavioral planner (thesis Algorithms 7-11).

* :func:`plan_leg` / :func:`obstacle_free_leg` -- Algorithm 10 "ComputeObstacleFreePath" for
  one straight move:
  collision check, salient points of the first obstacle hit, then either straight to a salient
  point (robot outside the obstacle's grid) or the lattice graph + A* to it (inside the grid),
  repeated until the move's end is in sight. As printed, Algorithm 10 steps back to
  ``P_c[-1]`` -- the pose it is already at -- and retries for ever. Here a failed search first
  retries with shorter steps (``step_reductions``), then steps back to *earlier, distinct*
  poses of the route (at most ``step_back_retries``; the caller re-queues the poses it gave
  up), and finally falls back to the visibility-graph detour. Every outcome is counted in
  ``ctx.trace``.
* :func:`route_tail` -- Algorithm 11 "PathAroundObstaclesAlgorithm": the points left after
  behavior 2 (near obstacles) are grouped by nearest obstacle and visited obstacle by obstacle,
  nearest first, along visibility-graph polylines, instead of the plain DOTSP.
* :func:`avoid_route` -- the behavioral route post-processed leg by leg with
  :func:`plan_leg` (the integration that needs no change in planner/behavioral).

The poses produced are straight-move waypoints, as in the thesis; their Dubins joins can still
cut corners, which :func:`planner.obstacles.clearance.clear_route` repairs afterwards.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import shapely

from planner.obstacles import lattice
from planner.obstacles.collision import first_collision, salient_points
from planner.obstacles.cspace import ObstacleSpace
from planner.obstacles.detour import JoinPlanner
from planner.obstacles.grid import ObstacleGrid, dynamic_grids
from planner.obstacles.sight import SightLines
from planner.obstacles.visibility import polyline_poses
from planner.params import PlanParams
from planner.types import Problem

MAX_OBSTACLES_PER_LEG = 8  # salient-point hops on one straight move before the fallback
LATTICE_EXPANSIONS = 800  # bound on one lattice search (a binary tree 18 deep, de-duplicated)
LEG_SEARCH_BUDGET = 4  # lattice searches for a move's first attempt
STEP_BACK_SEARCH_BUDGET = 2  # ... and for each step-back attempt


@dataclass
class ObstacleContext:
    """Per-problem obstacle data shared by all legs: grids, visibility graphs, counters."""

    space: ObstacleSpace
    params: PlanParams
    grids: list[ObstacleGrid]
    joins: JoinPlanner
    trace: dict[str, int] = field(default_factory=dict)
    budget: int = LEG_SEARCH_BUDGET  # lattice searches left for the current straight move

    @classmethod
    def of(cls, problem: Problem, params: PlanParams) -> ObstacleContext:
        space = ObstacleSpace.of(problem, params)
        return cls(space, params, dynamic_grids(space, params), JoinPlanner(space, params))

    def count(self, key: str, n: int = 1) -> None:
        self.trace[key] = self.trace.get(key, 0) + n

    def line_of_sight(self, x: float, y: float, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """(N,) bool: the straight moves (x, y) -> (px[k], py[k]) miss every extended obstacle.

        The vision-cone hook for the behaviors (Algorithms 8/9): a point behind an obstacle, or
        inside one, is not "visible". Tested against the obstacles grown by the margin with
        coarse corners (a cone heuristic, not the clearance rule), fully vectorised
        (:class:`~planner.obstacles.sight.SightLines`): moves that cannot reach an obstacle's
        bounding circle are clear at once, the rest are crossed with the polygon edges.
        """
        if not self.grids:
            return np.ones(np.size(px), dtype=bool)
        return self._sight.clear(x, y, px, py)

    @property
    def _sight(self) -> SightLines:
        if "_sight_lines" not in self.__dict__:
            # A coarse outline (2 segments per quarter circle, inside the true keep-out's
            # arcs by up to 7.6 % of the margin) keeps the vision-cone test cheap; it is not the
            # keep-out rule (grow): clear_route enforces that on the final path.
            coarse = self.space.raw.buffer(self.params.obstacles.safe_margin_m, quad_segs=2)
            self.__dict__["_sight_lines"] = SightLines.of(coarse)
        return self.__dict__["_sight_lines"]


@dataclass(frozen=True)
class Leg:
    poses: np.ndarray  # (K, 3) waypoints after the start, the move's end last
    stepped_back: int = 0  # poses of the history given up (the caller re-queues them)
    how: str = "straight"  # "straight" | "salient" | "lattice" | "visibility" | "unresolved"


def _heading(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))


def obstacle_free_leg(p0: np.ndarray, p1: np.ndarray, ctx: ObstacleContext) -> np.ndarray:
    """Poses (K, 3) to drive the straight move p0 -> p1 round the obstacles, p1 last (the
    per-move hook for the behaviors; :func:`plan_leg` with no history, hence no step-back)."""
    return plan_leg(p0, p1, ctx).poses


def plan_leg(
    p0: np.ndarray,
    p1: np.ndarray,
    ctx: ObstacleContext,
    history: np.ndarray | Sequence[np.ndarray] | None = None,
) -> Leg:
    """Waypoints for the straight move p0 -> p1 around the obstacles (Algorithm 10, bounded).

    ``history`` (H, 3) are the route poses already driven, ``history[-1]`` == p0; step-backs
    start from ``history[-1 - k]``. p1 keeps its heading. A list of poses will do: it is only
    read (and stacked) when a step-back is needed.
    """
    p0 = np.asarray(p0, dtype=float).reshape(3)
    p1 = np.asarray(p1, dtype=float).reshape(3)
    ctx.count("legs")
    if first_collision(p0, p1, ctx.grids) is None:
        return Leg(p1[None, :])
    ctx.count("collisions")
    ctx.budget = LEG_SEARCH_BUDGET
    out = _around(p0, p1, ctx)
    if out is not None:
        return Leg(np.vstack(out[0] + [p1]), 0, out[1])
    # Step back to earlier, distinct poses: each retry starts farther from the obstacle.
    hist = np.zeros((0, 3)) if history is None else np.asarray(history, dtype=float).reshape(-1, 3)
    tried = [p0[:2]]
    k = 0
    for back in range(1, len(hist)):
        if k >= ctx.params.obstacles.step_back_retries:
            break
        h = hist[-1 - back]
        if any(np.hypot(*(h[:2] - t)) < 1e-6 for t in tried):
            continue  # the thesis's endless loop: stepping back to where it already is
        tried.append(h[:2])
        k += 1
        ctx.count("step_backs")
        ctx.budget = STEP_BACK_SEARCH_BUDGET
        out = _around(h, p1, ctx)
        if out is not None:
            return Leg(np.vstack(out[0] + [p1]), back, "step_back_" + out[1])
    # Fallback: the shortest obstacle-free polyline (visibility graph).
    poly = ctx.joins.polyline(p0, p1)
    if poly is not None:
        ctx.count("visibility_fallbacks")
        return Leg(np.vstack([polyline_poses(poly, p0[2], p1[2])[1:-1], p1]), 0, "visibility")
    ctx.count("unresolved")
    return Leg(p1[None, :], 0, "unresolved")


def _around(p0: np.ndarray, p1: np.ndarray, ctx: ObstacleContext):
    """Salient-point hops from p0 until p1 is in sight: (waypoints, how), or None on failure."""
    out: list[np.ndarray] = []
    cur = p0
    how = "salient"
    for _ in range(MAX_OBSTACLES_PER_LEG):
        k = first_collision(cur, p1, ctx.grids)
        if k is None:
            return out, how
        g = ctx.grids[k]
        toward = np.array([cur[0], cur[1], _heading(cur, p1)])
        sps = salient_points(g, toward)
        cost = np.hypot(*(sps - cur[:2]).T) + np.hypot(*(sps - p1[:2]).T)
        reached = None
        for sp in sps[np.argsort(cost)]:
            if np.hypot(*(sp - cur[:2])) < 1e-6:
                continue
            if not g.contains(cur) and first_collision(cur, sp, ctx.grids) is None:
                reached = [np.array([sp[0], sp[1], _heading(cur, sp)])]
                break
            res = _lattice_to(cur, sp, ctx)
            if res is not None:
                reached = list(res.poses[1:])
                how = "lattice"
                break
        if reached is None:
            return None
        out.extend(reached)
        cur = reached[-1]
    return None


def _lattice_to(p0: np.ndarray, goal: np.ndarray, ctx: ObstacleContext):
    """Algorithm 10's lattice graph + A* from p0 to a salient point, with step reductions."""
    o = ctx.params.obstacles
    theta = math.radians(o.graph_angle_deg)
    r = ctx.params.robot.turning_radius_m
    step = lattice.auto_step(float(np.hypot(*(goal - p0[:2]))), o)
    goals = np.array([[goal[0], goal[1], 0.0]])
    for k in range(o.step_reductions + 1):
        if ctx.budget <= 0:
            ctx.count("search_budget_exhausted")
            return None
        ctx.budget -= 1
        s = max(o.min_step_m, step * (1.0 - k / (o.step_reductions + 1)), r * theta)
        ctx.count("lattice_searches")
        spec = lattice.LatticeSpec(
            radius=r,
            curvatures=(theta / s, -theta / s),  # the cone's two extreme angles
            step=s,
            cell=o.grid_cell_m,
            max_expansions=LATTICE_EXPANSIONS,
            max_generations=o.max_generations,
            goal_tol=max(0.5 * s, o.grid_cell_m),
            shot=False,
        )
        res = lattice.search(p0, goals, ctx.space, spec)
        if res is not None:
            return res
        if s <= o.min_step_m:
            break
    return None


def avoid_route(poses: np.ndarray, ctx: ObstacleContext) -> tuple[np.ndarray, np.ndarray]:
    """The route with every colliding straight move replaced by its obstacle-free waypoints.

    Returns ``(poses, requeued)``: the new route (starting with the same pose) and the route
    poses given up by step-backs (to be visited by the tail, :func:`route_tail`).
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    out = [poses[0]]
    requeued: list[np.ndarray] = []
    for p in poses[1:]:
        leg = plan_leg(out[-1], p, ctx, out)  # not stacked per leg: quadratic in the route
        if leg.stepped_back:
            requeued.extend(out[-leg.stepped_back :])
            del out[-leg.stepped_back :]
        out.extend(leg.poses)
    return np.vstack(out), np.vstack(requeued) if requeued else np.zeros((0, 3))


def route_tail(start: np.ndarray, points: np.ndarray, ctx: ObstacleContext) -> np.ndarray:
    """Algorithm 11: poses (K, 3) visiting ``points`` from ``start`` obstacle by obstacle.

    Each point belongs to its nearest extended obstacle; the robot serves the group of the
    obstacle nearest to it, point by point (the nearest by obstacle-free distance next), then
    moves on to the obstacle nearest to where it is, until no group is left. Moves that would
    cross an obstacle follow the visibility-graph polyline.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    cur = np.asarray(start, dtype=float).reshape(3)
    if len(pts) == 0:
        return np.zeros((0, 3))
    if ctx.grids:
        polys = [g.polygon for g in ctx.grids]
        d = np.column_stack([shapely.distance(p, shapely.points(pts)) for p in polys])
        owner = np.argmin(d, axis=1)
    else:
        polys, owner = [], np.zeros(len(pts), dtype=int)
    left = {int(g): list(np.flatnonzero(owner == g)) for g in np.unique(owner)}
    out: list[np.ndarray] = []
    for _ in range(len(left)):
        here = shapely.Point(cur[:2])
        g = min(left, key=lambda k: polys[k].distance(here) if polys else 0.0)
        group = left.pop(g)
        while group:
            cand = pts[group]
            dist = np.hypot(*(cand - cur[:2]).T)
            vis = ctx.joins.graph(ctx.joins.offsets()[0]).visible(
                np.broadcast_to(cur[:2], cand.shape), cand
            )
            dist = np.where(vis, dist, 3.0 * dist)  # hidden points cost a detour
            j = int(np.argmin(dist))
            nxt = cand[j]
            group.pop(j)
            if vis[j]:
                yaw = _heading(cur, nxt)
                out.append(np.array([nxt[0], nxt[1], yaw]))
            else:
                poly = ctx.joins.polyline(cur, np.array([nxt[0], nxt[1], 0.0]))
                if poly is None:
                    poly = np.vstack([cur[:2], nxt])
                out.extend(polyline_poses(poly, cur[2], None)[1:])
            cur = out[-1]
    return np.vstack(out)
