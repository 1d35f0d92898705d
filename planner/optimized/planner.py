"""The optimized planner: corridor chunks where the weeds are dense, a tour for the rest.

* **Tour** (:meth:`_Planner.tour`): Euclidean open-TSP order of the targets (disks: centre +
  slack) -> pose DP over pass-by points and headings (:mod:`.headings`) -> alternating
  Dubins-aware local search on the order (:mod:`.localsearch`) and pose DP -> drop targets the
  path covers anyway and re-plan (:mod:`.prune`).
* **Hybrid** (:meth:`_Planner.hybrid`): dense grid components (:mod:`.hybrid`) are swept by
  weaving corridors planned by DP over the weeds themselves (:mod:`.corridor`); a tour collects
  every weed no sweep covers and each sweep is spliced into it where it adds the least.

The hybrid is used when its sweeps cover at least ``tour_skip_share`` of the weeds (large
surveys try several density levels, and beside them one plain tour); routes are compared by
the search's own cost, the cheapest wins. Small surveys (below ``hybrid_min_weeds``) are
searched for energy (straight + 4 x curved metres, and a turn penalty); dense ones for length
(``dense_curved_weight`` / ``dense_turn_penalty_m``), which they can afford: their energy and
turns are far below a point-to-point tour's either way, their route is not. The pipeline's
coverage repair and validator then judge it like any other planner's. The route is plain
poses joined by shortest Dubins paths, so a later clearance step (obstacles) can act on it
without knowing how it was made.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from planner import dubins
from planner.geometry import distance_to_polyline
from planner.optimized.candidates import candidate_poses
from planner.optimized.corridor import CorridorSpec, corridor_plan, fitting_corner
from planner.optimized.headings import FieldGuard, JoinCost, choose_poses, pair_costs
from planner.optimized.hybrid import dense_components, splice
from planner.optimized.joincost import dubins_price
from planner.optimized.localsearch import DubinsLocalSearch
from planner.optimized.orders import strip_order, tsp_order
from planner.optimized.prune import covered_elsewhere, uncovered_targets
from planner.params import OptimizedParams, PlanParams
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
        self.params = params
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

    # -- pricing -------------------------------------------------------------------------------

    def price(self, route: np.ndarray) -> float:
        """The one objective routes are compared on: straight + (1 + curved_weight) x curved
        metres (energy with the small surveys' 3, length with the dense ones' 0). The turn
        penalty only shapes the search."""
        if len(route) < 2:
            return 0.0
        c, _ = dubins_price(route[:-1], route[1:], self.radius, self.opt.curved_weight, 0.0, 0.0)
        return float(c.sum())

    def poses(
        self, targets: Targets, seq: _Sequence, start: np.ndarray, *, fine: bool
    ) -> tuple[np.ndarray, float]:
        xy = targets.xy[seq.order]
        axis = seq.axis if len(seq.axis) and np.all(np.isfinite(seq.axis)) else None
        if fine:
            deltas = tuple(math.radians(d) for d in self.opt.heading_deltas_deg)
            cand, valid = candidate_poses(
                start[:2],
                xy,
                targets.radius[seq.order],
                deltas_rad=deltas,
                grid=self.opt.heading_grid,
                offset_fraction=self.opt.offset_fraction,
                offsets=True,
                axis=axis,
            )
        else:
            cand, valid = candidate_poses(
                start[:2],
                xy,
                targets.radius[seq.order],
                deltas_rad=(),
                grid=4,
                offset_fraction=0.0,
                offsets=False,
                axis=axis,
            )
        return choose_poses(start, cand, valid, self.cost, self.guard)

    # -- tour ----------------------------------------------------------------------------------

    def improve(
        self, targets: Targets, seq: _Sequence, route: np.ndarray, cost: float
    ) -> tuple[_Sequence, np.ndarray, float, list]:
        """Alternate local search (order, fixed poses) and pose DP (poses, fixed order)."""
        stats: list = []
        if not self.opt.local_search:
            return seq, route, cost, stats
        start = route[0]
        axis_of = np.full(len(targets), np.nan)
        axis_of[seq.order] = seq.axis
        for _ in range(self.opt.local_search_rounds):
            ls = DubinsLocalSearch(
                route,
                seq.order,
                targets.xy,
                targets.radius,
                self.cost,
                self.guard,
                offset_fraction=self.opt.offset_fraction,
                n_neighbours=self.opt.n_neighbours,
                max_chain=self.opt.or_opt_max_chain,
            )
            moves = ls.run(max_tries=self.opt.search_tries_per_target * len(targets))
            if moves == 0:
                break
            new_seq = _Sequence(seq.name, ls.order, axis_of[ls.order])
            poses, new_cost = self.poses(targets, new_seq, start, fine=True)
            stats.append((moves, round(cost - ls.total(), 1), round(ls.total() - new_cost, 1)))
            if new_cost < ls.total():
                route = np.vstack([start, poses])
            else:
                route, new_cost = ls.q, ls.total()
            seq, cost = new_seq, new_cost
        return seq, route, cost, stats

    def prune(
        self, targets: Targets, seq: _Sequence, route: np.ndarray
    ) -> tuple[_Sequence, np.ndarray, int]:
        """Drop visited targets the path covers elsewhere; re-plan; restore what it misses."""
        weeds = self.problem.weeds
        start = route[0]
        path, first = self.sample(route)
        # ``active`` marks the visited positions of the full order; dropped ones stay in
        # place so a target the new path misses can be put back exactly where it was.
        full = seq
        active = np.ones(len(full.order), dtype=bool)
        for _ in range(self.opt.prune_rounds):
            drop = covered_elsewhere(seq.order, first, path, targets, weeds)
            if not drop.any():
                break
            trial = active.copy()
            trial[np.flatnonzero(active)[drop]] = False
            for _attempt in range(_RESTORE_ROUNDS):
                kept = _Sequence(full.name, full.order[trial], full.axis[trial])
                new_poses, _ = self.poses(targets, kept, start, fine=True)
                new_route = np.vstack([start, new_poses])
                new_path, new_first = self.sample(new_route)
                gone = np.flatnonzero(~trial)
                back = uncovered_targets(full.order[gone], new_path, targets, weeds)
                if not back.any():
                    break
                trial[gone[back]] = True  # put the missed ones back, plan again
            else:
                break  # could not settle: keep the previous, complete plan
            active = trial
            seq, route, path, first = kept, new_route, new_path, new_first
        return seq, route, int((~active).sum())

    def tour(self, targets: Targets, start: np.ndarray, trace: dict) -> np.ndarray:
        """Route (start first) visiting every target: order, poses, local search, pruning."""
        if len(targets) == 0:
            return start[None, :]
        seqs = self.sequences(targets, start)
        if len(seqs) > 1:  # several orders to choose from: price them with a coarse DP
            priced = [(self.poses(targets, q, start, fine=False)[1], i) for i, q in enumerate(seqs)]
            seq = seqs[min(priced)[1]]
        else:
            seq = seqs[0]
        trace["order"] = seq.name
        poses, c = self.poses(targets, seq, start, fine=True)
        route = np.vstack([start, poses])
        seq, route, c, trace["local_search"] = self.improve(targets, seq, route, c)
        seq, route, trace["dropped_targets"] = self.prune(targets, seq, route)
        return route

    def sequences(self, targets: Targets, start: np.ndarray) -> list[_Sequence]:
        out = []
        if self.opt.try_tsp or not self.opt.strip_widths_m:
            order, axis = tsp_order(targets.xy, start[:2])
            out.append(_Sequence("tsp", order, axis))
        for ang in self.opt.strip_angles_deg:
            for w in self.opt.strip_widths_m:
                order, axis = strip_order(
                    targets.xy, start[:2], math.radians(ang), w, 2.0 * self.radius
                )
                out.append(_Sequence(f"strips {w:g} m @ {ang:g} deg", order, axis))
        return out

    # -- corridors -----------------------------------------------------------------------------

    def join_price(self, q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
        """Search cost of joins between pose arrays (inf where a join leaves the field)."""
        q_from, q_to = np.broadcast_arrays(np.asarray(q_from, float), np.asarray(q_to, float))
        c_from = self.guard.clearance(q_from[..., :2].reshape(-1, 2)).reshape(q_from.shape[:-1])
        c_to = self.guard.clearance(q_to[..., :2].reshape(-1, 2)).reshape(q_to.shape[:-1])
        return pair_costs(q_from.copy(), q_to.copy(), c_from, c_to, self.cost, self.guard)

    def best_corridor(
        self, xy: np.ndarray, r: np.ndarray, start: np.ndarray, widths: tuple[float, ...]
    ):
        """Cheapest corridor plan over these widths and the configured directions."""
        opt = self.opt
        best = None
        for ang in opt.corridor_angles_deg:
            for w in widths:
                spec = CorridorSpec(
                    theta=math.radians(ang),
                    width=w,
                    du=opt.corridor_station_m,
                    dv=opt.corridor_lateral_step_m,
                    max_corner_rad=fitting_corner(
                        opt.corridor_station_m,
                        self.radius,
                        math.radians(opt.corridor_max_corner_deg),
                    ),
                    max_slope_rad=math.radians(opt.corridor_max_slope_deg),
                    overlap=opt.corridor_overlap_m,
                    miss_penalty=opt.corridor_miss_penalty,
                )
                cp = corridor_plan(
                    xy,
                    r,
                    start,
                    spec,
                    self.radius,
                    opt.curved_weight,
                    opt.turn_penalty_m,
                    math.radians(opt.turn_min_deg),
                )
                if best is None or cp.cost < best[0].cost:
                    best = (cp, f"{w:g} m @ {ang:g} deg")
        return best

    def _mask(self) -> np.ndarray:
        return self.problem.reachable_mask & (self.problem.weeds.radius > 0)

    def _covered(self, route: np.ndarray) -> np.ndarray:
        """Weeds the route's path covers. Only weeds within their radius of the path's
        bounding box can be, so only those are measured: a chunk spans one component, and
        measuring every weed of a 100 000-weed field for each of its chunks was most of the
        sweep plans' time there. The same answer as measuring all of them."""
        weeds = self.problem.weeds
        path, _ = self.sample(route)
        xy = path.poses[:, :2]
        reach = float(weeds.radius.max(initial=0.0))
        lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
        near = np.flatnonzero(np.all((weeds.xy >= lo) & (weeds.xy <= hi), axis=1))
        out = np.zeros(len(weeds), dtype=bool)
        out[near] = distance_to_polyline(weeds.xy[near], xy) <= weeds.radius[near]
        return out

    def components(self, min_density: float) -> list[np.ndarray]:
        """Weed indices of each dense component at this density level."""
        opt, weeds = self.opt, self.problem.weeds
        idx = np.flatnonzero(self._mask())
        comps = dense_components(weeds.xy[idx], opt.dense_cell_m, min_density, opt.dense_min_weeds)
        return [idx[c] for c in comps]

    def extent(self, comps: list[np.ndarray]) -> tuple[float, float]:
        """Weeds per square metre of the grid cells the components occupy, and their share
        of all the cells any weed occupies."""
        xy, cell = self.problem.weeds.xy, self.opt.dense_cell_m
        mask = self._mask()
        lo = xy[mask].min(axis=0)

        def cells(pts: np.ndarray) -> int:
            return len(np.unique(np.floor((pts - lo) / cell), axis=0))

        swept = sum(cells(xy[c]) for c in comps)
        return sum(len(c) for c in comps) / (swept * cell * cell), swept / cells(xy[mask])

    def chunks(
        self, comps: list[np.ndarray], widths: tuple[float, ...]
    ) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
        """Corridor sweeps of the dense components: route chunks, weeds they cover, specs."""
        weeds = self.problem.weeds
        covered = np.zeros(len(weeds), dtype=bool)
        chunks: list[np.ndarray] = []
        specs: list[str] = []
        if not widths:
            return chunks, covered, specs
        for w in comps:
            cp, name = self.best_corridor(weeds.xy[w], weeds.radius[w], self.start, widths)
            chunks.append(cp.route[1:])
            specs.append(name)
            covered |= self._covered(cp.route[1:])
        return chunks, covered, specs

    def hybrid(
        self, chunks: list[np.ndarray], covered: np.ndarray, trace: dict, *, quick: bool = False
    ) -> np.ndarray:
        """A tour of the weeds no chunk covers, with the chunks spliced into it. ``quick``:
        the tour is only the TSP order with a coarse pose DP, to screen candidates."""
        rest = self._mask() & ~covered
        targets = make_targets(self.problem.weeds, rest)
        if not rest.any():
            route = self.start[None]
        elif quick:
            order, axis = tsp_order(targets.xy, self.start[:2])
            poses, _ = self.poses(targets, _Sequence("tsp", order, axis), self.start, fine=False)
            route = np.vstack([self.start, poses])
        else:
            route = self.tour(targets, self.start, trace)
        trace["tour_targets"] = len(targets)
        return splice(route, chunks, self.join_price)

    def admissible(self, route: np.ndarray) -> bool:
        """Corridor U-turns are not field-checked while planned: a route that leaves the
        field (a tight headland) is dropped; the tour's joins all are checked."""
        return bool(np.all(np.isfinite(self.join_price(route[:-1], route[1:]))))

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


def plan(problem: Problem, params: PlanParams, opt: OptimizedParams | None = None) -> PlanResult:
    """Plan with corridor sweeps where the weeds are dense and a tour for the rest (see the
    module docstring); the cheapest candidate route by the search's own price wins."""
    t0 = time.perf_counter()
    opt = opt or params.optimized
    targets = make_targets(problem.weeds, problem.reachable_mask)
    n_weeds = int((problem.reachable_mask & (problem.weeds.radius > 0)).sum())
    dense = n_weeds >= opt.hybrid_min_weeds
    pl = _Planner(problem, params, _search_weights(opt, dense))
    trace: dict = {"n_targets": len(targets)}
    route = pl.start[None, :]
    if len(targets):
        best = _best_hybrid(pl, _density_levels(pl.opt, n_weeds, dense))
        if best is None or n_weeds <= pl.opt.tour_max_weeds:
            sub = {"builder": "tour"}
            tour = pl.tour(targets, pl.start, sub)
            best = _cheaper(best, _Candidate(pl.price(tour), tour, sub))
        route = best.route
        trace.update(best.trace)
        trace["price"] = round(best.price, 1)
    path, _ = (
        pl.sample(route)
        if len(route) > 1
        else (Path(poses=route.copy(), curvature=np.zeros(1)), None)
    )
    return PlanResult(
        planner="optimized",
        targets=targets,
        route=Route(poses=route),
        path=path,
        unreachable=list(problem.unreachable),
        compute_time_s=time.perf_counter() - t0,
        trace=trace,
    )


@dataclass(frozen=True)
class _Sweep:
    """Corridor sweeps of the dense components at one density level and one corridor width."""

    level: float  # min_density of the components
    width: float  # corridor width, metres
    kind: str  # "narrow" | "wide" | "backbone": plans are screened within one (level, kind)
    chunks: list[np.ndarray]  # route chunks, one per component
    covered: np.ndarray  # (W,) bool: the weeds the chunks cover
    specs: list[str]  # the corridor spec chosen per chunk


@dataclass(frozen=True)
class _Candidate:
    """A complete route, its price (:meth:`_Planner.price`) and its trace section."""

    price: float
    route: np.ndarray
    trace: dict


def _cheaper(best: _Candidate | None, cand: _Candidate) -> _Candidate:
    """The cheaper of the two; the earlier one on a tie."""
    return cand if best is None or cand.price < best.price else best


def _search_weights(opt: OptimizedParams, dense: bool) -> OptimizedParams:
    """Dense surveys are searched and compared on their own weights (length, not energy)."""
    if not dense:
        return opt
    return replace(
        opt,
        curved_weight=opt.dense_curved_weight,
        turn_penalty_m=opt.dense_turn_penalty_m,
        n_neighbours=opt.dense_n_neighbours,
        or_opt_max_chain=opt.dense_or_opt_max_chain,
    )


def _density_levels(opt: OptimizedParams, n_weeds: int, dense: bool) -> tuple[float, ...]:
    """Density thresholds to try: none for a small survey, all of them for a large one (which
    has the time), else the first."""
    if not dense:
        return ()
    if n_weeds >= opt.dense_levels_min_weeds:
        return tuple(opt.dense_min_density)
    return tuple(opt.dense_min_density[:1])


def _best_hybrid(pl: _Planner, levels: tuple[float, ...]) -> _Candidate | None:
    """The cheapest hybrid route over all sweep plans, or None when no plan qualifies.

    Every (density level, corridor width) makes a sweep plan. Plans of one level and one kind
    (narrow / wide, split at corridor_wide_m, and backbone: the wide sweeps of a moderately
    dense level) are screened with a quick tour of what they miss (the corridors' own cost
    misjudges what their misses cost the tour); the best of each level and kind gets the full
    tour, and the final routes compete. The quick tour misranks plans of different kinds and
    levels: no screening across.
    """
    finalists, screened = _screen(pl, _sweep_plans(pl, levels))
    best = None
    finals: list[tuple[float, float, float]] = []
    for sweep, (route, sub) in zip(finalists, _final_tours(pl, finalists), strict=True):
        sub["dense"]["screened"] = screened
        if not pl.admissible(route):
            continue
        price = pl.price(route)
        finals.append((sweep.level, sweep.width, round(price, 1)))
        best = _cheaper(best, _Candidate(price, route, sub))
    if best is not None:
        best.trace["dense"]["finalists"] = finals
    return best


def _final_tour(pl: _Planner, sweep: _Sweep) -> tuple[np.ndarray, dict]:
    """The hybrid route of one finalist sweep plan and its trace section."""
    sub: dict = {
        "builder": "hybrid",
        "dense": {
            "min_density": sweep.level,
            "width_m": sweep.width,
            "chunks": len(sweep.chunks),
            "specs": sweep.specs,
            "swept_share": round(float(sweep.covered.sum()) / len(pl.problem.weeds), 3),
        },
    }
    route = pl.hybrid(sweep.chunks, sweep.covered, sub)
    return route, sub


# The finalists' tours are independent and each is deterministic, so a caller that may start
# processes (the planner itself does no OS work) can have them run in parallel: it installs a
# map with :func:`set_parallel_map` that calls ``job(i)`` for i in range(n) in *forked*
# worker processes (the job reads the planner's state from this module, inherited by fork)
# and returns the results in order. The routes are the same either way.
ParallelMap = Callable[[Callable[[int], object], int], list]
_PARALLEL_MAP: ParallelMap | None = None
_JOB: tuple[_Planner, list[_Sweep]] | None = None


def set_parallel_map(fn: ParallelMap | None) -> ParallelMap | None:
    """Install the map the finalists' tours run through (None: one after the other);
    returns the previous one."""
    global _PARALLEL_MAP
    previous, _PARALLEL_MAP = _PARALLEL_MAP, fn
    return previous


def _final_tour_job(i: int) -> tuple[np.ndarray, dict]:
    assert _JOB is not None
    return _final_tour(_JOB[0], _JOB[1][i])


def _final_tours(pl: _Planner, finalists: list[_Sweep]) -> list[tuple[np.ndarray, dict]]:
    """Every finalist's route and trace, in order; through the parallel map if one is set."""
    global _JOB
    if _PARALLEL_MAP is None or len(finalists) < 2:
        return [_final_tour(pl, sweep) for sweep in finalists]
    _JOB = (pl, finalists)
    try:
        return list(_PARALLEL_MAP(_final_tour_job, len(finalists)))
    finally:
        _JOB = None


def _sweep_plans(pl: _Planner, levels: tuple[float, ...]) -> dict[tuple[float, str], list[_Sweep]]:
    """The sweep plans worth a tour, grouped by (level, kind): those whose chunks cover at
    least ``tour_skip_share`` of the weeds (a backbone, about half by design, is exempt)."""
    opt, n_all = pl.opt, len(pl.problem.weeds)
    groups: dict[tuple[float, str], list[_Sweep]] = {}
    for level in levels:
        comps = pl.components(level)
        for width, kind in _corridor_widths(pl, comps):
            chunks, covered, specs = pl.chunks(comps, (width,))
            share = float(covered.sum()) / max(n_all, 1)
            if not chunks or (share < opt.tour_skip_share and kind != "backbone"):
                continue
            sweep = _Sweep(level, width, kind, chunks, covered, specs)
            groups.setdefault((level, kind), []).append(sweep)
    return groups


def _corridor_widths(pl: _Planner, comps: list[np.ndarray]) -> list[tuple[float, str]]:
    """(width, kind) to sweep these components with; backbone widths where the components are
    moderately dense and spread over enough of the field."""
    opt = pl.opt
    widths = [(w, "wide" if w >= opt.corridor_wide_m else "narrow") for w in opt.corridor_widths_m]
    if comps:
        density, area_share = pl.extent(comps)
        if (
            density <= opt.corridor_backbone_max_density
            and area_share >= opt.corridor_backbone_min_area_share
        ):
            widths += [(w, "backbone") for w in opt.corridor_backbone_widths_m]
    return widths


def _screen(
    pl: _Planner, groups: dict[tuple[float, str], list[_Sweep]]
) -> tuple[list[_Sweep], list[tuple[float, float, float]]]:
    """The best plan of each group by a quick tour (a group of one passes as it is), and the
    (level, width, quick price) of every plan screened."""
    finalists: list[_Sweep] = []
    screened: list[tuple[float, float, float]] = []
    for plans in groups.values():
        if len(plans) > 1:
            priced = []
            for sweep in plans:
                quick = pl.hybrid(sweep.chunks, sweep.covered, {}, quick=True)
                if pl.admissible(quick):
                    priced.append((pl.price(quick), sweep))
                    screened.append((sweep.level, sweep.width, round(priced[-1][0], 1)))
            plans = [min(priced, key=lambda c: c[0])[1]] if priced else []
        finalists += plans
    return finalists, screened
