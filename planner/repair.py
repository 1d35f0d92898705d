"""Coverage repair: patch the few weeds a planner's path misses, without re-planning.

A planner's path can pass a weed farther than its r_i (smoothing, shortcuts, a planner bug).
Rather than fail the plan, each such weed gets one extra route pose -- its target's centre, which
covers it by construction (:class:`planner.types.Targets`), or the weed itself -- inserted where it
costs the least: for a pose x with heading h inserted between route poses q_i and q_{i+1}, the
path piece between them is replaced by the Dubins joins q_i -> (x, h) -> q_{i+1}, and nothing
else of the path changes. The best (i, h) is exact over all route gaps (plus appending after the
path's end) and a few headings: route gaps are priced in order of a Euclidean lower bound of the
added length, and pricing stops when that bound cannot beat the best found. A patch must keep
every new sample inside the field and outside the obstacles grown by the safety margin (the
validator's rules); otherwise the next-cheapest gap is tried, up to ``N_CANDIDATES``.

Replacing a piece can uncover a weed the old piece covered only in passing, so coverage is
checked again after each round. A weed patched through its target centre (or itself) stays
covered by every later patch, since patches keep all route poses on the path; so each round
fixes its weeds for good and the rounds only chase such knock-on misses, up to ``MAX_ROUNDS``.
What is still uncovered after that is left as is; the caller reports it.
"""

from __future__ import annotations

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry.base import BaseGeometry

from geodesy.angles import wrap_angle
from planner.dubins import distance
from planner.geometry import distance_to_polyline, within_reach
from planner.obstacles.cspace import ObstacleSpace, grown_obstacles, weed_targets
from planner.params import PlanParams
from planner.path import path_through
from planner.types import Path, Problem, Route, Targets

MAX_ROUNDS = 5
N_HEADINGS = 8  # grid of candidate headings for an inserted pose (plus the gap's chord direction)
N_CANDIDATES = 8  # cheapest insertion gaps tried per weed before it is given up
_LOCATE_TOL = 1e-6  # metres / radians: a route pose "is" a path sample this close to it
_BATCH = 64  # route gaps priced per vectorised Dubins call


def repair_coverage(
    route: Route, path: Path, problem: Problem, targets: Targets, params: PlanParams
) -> tuple[Route, Path, list[int], float]:
    """Return ``(route, path, repaired weed indices, added length in metres)``.

    When nothing is missed the inputs come back unchanged (same objects, ``[]``, ``0.0``).
    The added length is ``new path.length - old path.length``. Raises ``ValueError`` if the path
    does not pass through the route's poses in order (then it is not a join of the route, and
    patching it piecewise would be meaningless).
    """
    weeds = problem.weeds
    reach = np.flatnonzero(problem.reachable_mask & (weeds.radius > 0))
    missed = _missed(weeds.xy[reach], weeds.radius[reach], path.xy, reach)
    if len(missed) == 0:
        return route, path, [], 0.0

    radius = params.robot.turning_radius_m
    target_of = {w: k for k, members in enumerate(targets.members) for w in members}
    state = _Patchable(route.poses, path, radius, _admissible_region(problem, params))
    first_missed = missed
    split = (
        problem.obstacles is not None
        and not problem.obstacles.is_empty
        and ObstacleSpace.of(problem, params).home_region is not None
    )
    for _ in range(MAX_ROUNDS):
        pending = list(missed)
        while pending:
            w = pending.pop(0)
            k = target_of.get(w)
            x = targets.xy[k] if k is not None else weeds.xy[w]
            piece = state.insert(np.asarray(x, dtype=float))
            if piece is None and split:
                # Obstacles split the free space and the target (a planner that does not
                # adjust its targets: the lawnmower's raw weed) lies in the keep-out or beyond
                # a wall: aim at the weed's nearest point in the start's part instead. Only
                # then: elsewhere the clearance step and spurs handle such weeds, as before.
                piece = state.insert(weed_targets(problem, params, np.array([w]))[0])
            # other pending weeds the new piece happens to cover need no pose of their own
            if pending and piece is not None:
                p = np.array(pending)
                hit = distance_to_polyline(weeds.xy[p], piece) <= weeds.radius[p]
                pending = [int(v) for v in p[~hit]]
        new_path = state.path()
        missed = _missed(weeds.xy[reach], weeds.radius[reach], new_path.xy, reach)
        if len(missed) == 0:
            break
    new_path = state.path()
    still = set(missed.tolist())
    repaired = [int(w) for w in first_missed if w not in still]
    return Route(poses=state.poses), new_path, repaired, new_path.length - path.length


def _admissible_region(problem: Problem, params: PlanParams) -> BaseGeometry:
    """Where patch samples may go: the field minus the grown obstacles (as the validator has it)."""
    region = problem.field.buffer(1e-6)
    grown = grown_obstacles(problem, params)
    if grown is not None:
        region = region.difference(grown)
    shapely.prepare(region)
    return region


def _missed(xy: np.ndarray, r: np.ndarray, path_xy: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Weed indices (from ``index``) farther than their r from the path polyline."""
    if len(index) == 0:
        return np.zeros(0, dtype=np.intp)
    return index[~within_reach(xy, r, path_xy)[0]]


class _Patchable:
    """A route with its path, kept as a sample array plus, per route pose, the index of the path
    sample at that pose -- so a gap's piece can be replaced in place."""

    def __init__(
        self, poses: np.ndarray, path: Path, radius: float, region: BaseGeometry | None = None
    ) -> None:
        self.region = region
        self.poses = np.asarray(poses, dtype=float).reshape(-1, 3).copy()
        self.samples = np.asarray(path.poses, dtype=float).copy()
        self.curv = np.asarray(path.curvature, dtype=float).copy()
        self.radius = radius
        self.at = _locate(self.poses, self.samples)
        self._update_piece_lengths()

    def _update_piece_lengths(self) -> None:
        h = np.hypot(*np.diff(self.samples[:, :2], axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(h)])
        self.piece_len = cum[self.at[1:]] - cum[self.at[:-1]]  # (N-1,) length of each gap

    def path(self) -> Path:
        return Path(poses=self.samples.copy(), curvature=self.curv.copy())

    def insert(self, x: np.ndarray) -> np.ndarray | None:
        """Insert a pose at ``x`` where it adds the least length and the patch is admissible;
        return the new piece's xy, or None (nothing changed) when no candidate is admissible."""
        for gap, yaw in self._ranked(x):
            pose = np.array([x[0], x[1], yaw])
            if gap == len(self.poses) - 1:  # append after the end of the path
                piece = path_through(np.vstack([self.samples[-1], pose]), self.radius)
            else:
                a, b = int(self.at[gap]), int(self.at[gap + 1])
                piece = path_through(
                    np.vstack([self.samples[a], pose, self.samples[b]]), self.radius
                )
            if self._admissible(piece.xy):
                self._apply(gap, pose, piece)
                return piece.xy
        return None

    def _admissible(self, xy: np.ndarray) -> bool:
        if self.region is None:
            return True
        return bool(np.all(shapely.intersects_xy(self.region, xy[:, 0], xy[:, 1])))

    def _apply(self, gap: int, pose: np.ndarray, piece: Path) -> None:
        if gap == len(self.poses) - 1:
            self.samples = np.concatenate([self.samples[:-1], piece.poses])
            self.curv = np.concatenate([self.curv[:-1], piece.curvature])
            self.poses = np.vstack([self.poses, pose])
            self.at = np.append(self.at, len(self.samples) - 1)
        else:
            a, b = int(self.at[gap]), int(self.at[gap + 1])
            # piece spans samples a..b inclusive; the sample after it keeps its own curvature
            self.samples = np.concatenate([self.samples[:a], piece.poses[:-1], self.samples[b:]])
            self.curv = np.concatenate([self.curv[:a], piece.curvature[:-1], self.curv[b:]])
            mid = a + int(np.argmin(np.hypot(*(piece.poses[:, :2] - pose[:2]).T)))
            shift = (len(piece.poses) - 1) - (b - a)
            self.poses = np.insert(self.poses, gap + 1, pose, axis=0)
            self.at = np.concatenate([self.at[: gap + 1], [mid], self.at[gap + 1 :] + shift])
        self._update_piece_lengths()

    def _ranked(self, x: np.ndarray) -> list[tuple[int, float]]:
        """Up to N_CANDIDATES (gap, heading), cheapest added Dubins length first, one heading
        per gap; gap N-1 means "append after the path's end"."""
        q = self.samples[self.at]  # route poses as the path has them
        n = len(q)
        grid = np.arange(N_HEADINGS) * (2.0 * np.pi / N_HEADINGS)
        # appending after the end of the path: always a candidate
        tail = self.samples[-1]
        end = np.column_stack([np.broadcast_to(x, (N_HEADINGS + 1, 2)), np.append(grid, 0.0)])
        end[-1, 2] = np.arctan2(x[1] - tail[1], x[0] - tail[0])
        cost_end = distance(np.broadcast_to(tail, end.shape), end, self.radius)
        found = [(float(cost_end.min()), n - 1, float(end[np.argmin(cost_end), 2]))]
        if n >= 2:
            # added length of gap i is at least |q_i x| + |x q_i+1| - piece_i (Dubins >= Euclid)
            dx = np.hypot(*(q[:, :2] - x).T)
            bound = dx[:-1] + dx[1:] - self.piece_len
            order = np.argsort(bound, kind="stable")
            for s in range(0, len(order), _BATCH):
                gaps = order[s : s + _BATCH]
                worst = sorted(c[0] for c in found)[:N_CANDIDATES][-1]
                if len(found) >= N_CANDIDATES and bound[gaps[0]] >= worst:
                    break
                chord = np.arctan2(q[gaps + 1, 1] - q[gaps, 1], q[gaps + 1, 0] - q[gaps, 0])
                yaws = np.column_stack([np.broadcast_to(grid, (len(gaps), N_HEADINGS)), chord])
                mid = np.empty(yaws.shape + (3,))
                mid[..., 0], mid[..., 1], mid[..., 2] = x[0], x[1], yaws
                cost = (
                    distance(q[gaps][:, None, :], mid, self.radius)
                    + distance(mid, q[gaps + 1][:, None, :], self.radius)
                    - self.piece_len[gaps][:, None]
                )
                h = np.argmin(cost, axis=1)
                rows = np.arange(len(gaps))
                found += zip(
                    cost[rows, h].tolist(), gaps.tolist(), yaws[rows, h].tolist(), strict=True
                )
        found.sort(key=lambda c: (c[0], c[1]))
        return [(g, float(wrap_angle(y))) for _, g, y in found[:N_CANDIDATES]]


def _locate(poses: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Index of the path sample at each route pose, non-decreasing along the route."""
    tree = cKDTree(samples[:, :2])
    near = tree.query_ball_point(poses[:, :2], r=_LOCATE_TOL)
    out = np.empty(len(poses), dtype=np.intp)
    prev = 0
    for i, cands in enumerate(near):
        cands = sorted(c for c in cands if c >= prev)
        same_yaw = [c for c in cands if abs(wrap_angle(samples[c, 2] - poses[i, 2])) <= _LOCATE_TOL]
        pick = same_yaw or cands
        if not pick:
            raise ValueError(
                f"route pose {i} at ({poses[i, 0]:.3f}, {poses[i, 1]:.3f}) is not on the path"
            )
        out[i] = prev = pick[0]
    return out
