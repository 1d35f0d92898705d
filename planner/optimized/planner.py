"""The optimized planner: choose an order, then poses, then drop what the path covers anyway.

1. Targets from the shared preprocessing (disks: centre + slack).
2. Candidate orders -- a Euclidean open TSP and strips of several widths and directions --
   are each priced by a coarse pose DP (:mod:`.headings`) with the real join cost
   (energy + turn penalty); the cheapest wins.
3. The winner gets the full pose DP (pass-by points and more headings).
4. Targets that the path already covers elsewhere are dropped and the poses re-planned;
   targets that the new path misses come back (:mod:`.prune`).
5. The route is joined by shortest Dubins paths; the pipeline's coverage repair and
   validator judge it like any other planner's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planner import dubins
from planner.optimized.candidates import candidate_poses
from planner.optimized.headings import FieldGuard, JoinCost, choose_poses
from planner.optimized.localsearch import DubinsLocalSearch
from planner.optimized.orders import strip_order, tsp_order
from planner.optimized.params import OptimizedParams
from planner.optimized.prune import covered_elsewhere, uncovered_targets
from planner.params import PlanParams
from planner.preprocess import make_targets
from planner.types import Path, PlanResult, Problem, Route, Targets

_RESTORE_ROUNDS = 3  # re-plans allowed to put back dropped targets the new path misses
_SLIVER_M = 1e-6  # pieces shorter than this are merged into their neighbour


@dataclass(frozen=True)
class _Sequence:
    name: str
    order: np.ndarray  # target indices
    axis: np.ndarray  # preferred heading per visited target (NaN: none)


class _Planner:
    def __init__(self, problem: Problem, params: PlanParams, opt: OptimizedParams) -> None:
        self.problem = problem
        self.opt = opt
        self.radius = params.robot.turning_radius_m
        self.start = problem.start.as_array()
        self.guard = FieldGuard(problem.field)
        self.cost = JoinCost(
            radius=self.radius,
            curved_weight=opt.curved_weight,
            turn_penalty=opt.turn_penalty_m,
            turn_min_rad=math.radians(opt.turn_min_deg),
        )

    def poses(self, targets: Targets, seq: _Sequence, *, fine: bool) -> tuple[np.ndarray, float]:
        xy = targets.xy[seq.order]
        axis = seq.axis if np.all(np.isfinite(seq.axis)) and len(seq.axis) else None
        if fine:
            deltas = tuple(math.radians(d) for d in self.opt.heading_deltas_deg)
            cand, valid = candidate_poses(
                self.start[:2], xy, targets.radius[seq.order], deltas_rad=deltas,
                grid=self.opt.heading_grid, offset_fraction=self.opt.offset_fraction,
                offsets=True, axis=axis,
            )
        else:
            cand, valid = candidate_poses(
                self.start[:2], xy, targets.radius[seq.order], deltas_rad=(),
                grid=4, offset_fraction=0.0, offsets=False, axis=axis,
            )
        return choose_poses(self.start, cand, valid, self.cost, self.guard)

    def sequences(self, targets: Targets) -> list[_Sequence]:
        out = []
        if self.opt.try_tsp or not self.opt.strip_widths_m:
            order, axis = tsp_order(targets.xy, self.start[:2])
            out.append(_Sequence("tsp", order, axis))
        for ang in self.opt.strip_angles_deg:
            for w in self.opt.strip_widths_m:
                order, axis = strip_order(
                    targets.xy, self.start[:2], math.radians(ang), w, 2.0 * self.radius
                )
                out.append(_Sequence(f"strips {w:g} m @ {ang:g} deg", order, axis))
        return out

    def improve(
        self, targets: Targets, seq: _Sequence, route: np.ndarray, cost: float, deadline: float
    ) -> tuple[_Sequence, np.ndarray, float, list]:
        """Alternate local search (order, fixed poses) and pose DP (poses, fixed order)."""
        stats = []
        if not self.opt.local_search:
            return seq, route, cost, stats
        axis_of = np.full(len(targets), np.nan)
        axis_of[seq.order] = seq.axis
        for _ in range(self.opt.local_search_rounds):
            if time.perf_counter() > deadline:
                break
            ls = DubinsLocalSearch(route, seq.order, targets.xy, targets.radius, self.cost,
                                   self.guard, offset_fraction=self.opt.offset_fraction,
                                   n_neighbours=self.opt.n_neighbours)
            moves = ls.run(deadline=deadline)
            if moves == 0:
                break
            new_seq = _Sequence(seq.name, ls.order, axis_of[ls.order])
            poses, new_cost = self.poses(targets, new_seq, fine=True)
            stats.append((moves, round(cost - ls.total(), 1), round(ls.total() - new_cost, 1)))
            if new_cost < ls.total():
                route = np.vstack([self.start, poses])
            else:
                route, new_cost = ls.q, ls.total()
            seq, cost = new_seq, new_cost
        return seq, route, cost, stats

    def sample(self, poses: np.ndarray) -> tuple[Path, np.ndarray]:
        """Dubins-join the route; also the first sample index of every join."""
        sol = dubins.shortest(poses[:-1], poses[1:], self.radius)
        xy, curv, first = dubins.sample_many(
            poses[:-1], sol.word, sol.segments, self.radius, self.opt.sample_step_m
        )
        # A sliver piece (a round-off arc of nanometres) has no reliable direction and would
        # read as a kink; drop the sample before it, keeping the route pose that follows.
        h = np.hypot(*np.diff(xy[:, :2], axis=0).T)
        sliver = np.flatnonzero(h < _SLIVER_M)
        sliver = sliver[sliver > 0]
        if len(sliver):
            keep = np.ones(len(xy), dtype=bool)
            keep[sliver] = False
            new_index = np.cumsum(keep) - 1
            first = new_index[np.minimum(first, len(xy) - 1)] + (first >= len(xy))
            xy, curv = xy[keep], curv[keep]
        return Path(poses=xy, curvature=curv), first


def plan(
    problem: Problem, params: PlanParams, opt: OptimizedParams | None = None
) -> PlanResult:
    t0 = time.perf_counter()
    opt = opt or OptimizedParams()
    targets = make_targets(problem.weeds, problem.reachable_mask)
    pl = _Planner(problem, params, opt)
    trace: dict = {"n_targets": len(targets)}
    if len(targets) == 0:
        route = pl.start[None, :]
        path = Path(poses=route.copy(), curvature=np.zeros(1))
        return PlanResult("optimized", targets, Route(route), path, list(problem.unreachable),
                          time.perf_counter() - t0, trace)

    # 2. price every candidate order coarsely, keep the cheapest
    priced = []
    for seq in pl.sequences(targets):
        _, c = pl.poses(targets, seq, fine=False)
        priced.append((c, seq))
    trace["orders"] = {seq.name: round(c, 1) for c, seq in priced}
    best_cost, seq = min(priced, key=lambda t: t[0])
    trace["order"] = seq.name

    # 3. full pose DP, then alternate Dubins local search on the order and the pose DP
    poses, c = pl.poses(targets, seq, fine=True)
    route = np.vstack([pl.start, poses])
    seq, route, c, stats = pl.improve(targets, seq, route, c, deadline=t0 + opt.local_search_budget_s)
    trace["local_search"] = stats
    # 4. drop what is covered anyway
    path, first = pl.sample(route)
    weeds = problem.weeds
    # ``active`` marks the visited positions of the full order; dropped ones stay in place so
    # that a target the new path misses can be put back exactly where it was.
    full = seq
    active = np.ones(len(full.order), dtype=bool)
    for _ in range(opt.prune_rounds):
        drop = covered_elsewhere(seq.order, first, path, targets, weeds)
        if not drop.any():
            break
        trial = active.copy()
        trial[np.flatnonzero(active)[drop]] = False
        for _attempt in range(_RESTORE_ROUNDS):
            kept = _Sequence(full.name, full.order[trial], full.axis[trial])
            new_poses, _ = pl.poses(targets, kept, fine=True)
            new_route = np.vstack([pl.start, new_poses])
            new_path, new_first = pl.sample(new_route)
            gone = np.flatnonzero(~trial)
            back = uncovered_targets(full.order[gone], new_path, targets, weeds)
            if not back.any():
                break
            trial[gone[back]] = True  # put the missed ones back where they were, plan again
        else:
            break  # could not settle: keep the previous, complete plan
        active = trial
        seq, route, path, first = kept, new_route, new_path, new_first
    trace["dropped_targets"] = int((~active).sum())
    trace["visited_targets"] = len(seq.order)
    return PlanResult(
        planner="optimized",
        targets=targets,
        route=Route(poses=route),
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace=trace,
    )
