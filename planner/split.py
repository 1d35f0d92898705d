"""Runs that fit a battery: one planned mission cut into parts of at most M minutes each.

The whole mission is planned once (any planner, through the pipeline), and its path is the
order the weeds are taken in. The split walks that path: each weed belongs to the part whose
slice of the path covers it first, and a part is a consecutive run of weeds in that order. A
part drives from where the robot stands (the start pose for part 1, the depot afterwards) to
a pose on the planned path a little before its first weed, along the planned path past its
last weed, and back to the depot. The two transit legs are planned by the obstacle machinery
(:class:`~planner.obstacles.detour.JoinPlanner`: direct Dubins, visibility detours, other
headings at the depot, lattice), so they keep the safe margin and stay in the field; the slice
in between is the planned path sample for sample, reverse spurs included (a cut is never put
inside a spur).

Field time is the plan metrics' own model (:func:`planner.metrics.compute_metrics`:
straight at v_straight, curved and reverse at v_curved, a stop per cusp), measured on each
part's whole path, transit legs included. Parts are cut greedily: the longest run of weeds
whose estimated time fits (the slice's time from prefix sums, the transits by their shortest
Dubins length at the straight speed, a lower bound), then the longest one that fits when built
and measured (a bisection below the estimate). The greedy cut leaves its remainder to the
last part, so the cut is then done again to a bound a little over the mean part, as long as
that needs no more parts: the runs come out even, each with a margin under M for what a real
run takes longer than planned. A weed whose own round trip does not fit is an
error (:class:`SplitError`), as is a depot outside the field, in a keep-out zone or cut off
from the start.

Each part is a complete plan outcome for a sub-problem holding that part's weeds only (part 1
also lists the mission's unreachable weeds, with their reasons), judged by the same
:func:`planner.validate.validate` as every plan, so a run of part k triggers only its own weeds
even where its transit passes over others. The robot ends every part at the depot with the
heading its return leg arrives in; the next part starts from exactly that pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import shapely

from planner import dubins
from planner.geometry import COVER_EPS_M, discrete_curvature, point_segment_distance
from planner.metrics import CURVED_FRACTION, Metrics, compute_metrics
from planner.motion import cusp_samples, reverse_pieces
from planner.obstacles.components import free_parts, mark_disconnected, start_part
from planner.obstacles.cspace import ObstacleSpace, grown_obstacles
from planner.obstacles.detour import Join, JoinPlanner
from planner.params import PlanParams
from planner.pipeline import PlanOutcome, mission_waypoints, route_sample_indices
from planner.types import Path, PlanResult, Pose, Problem, Route, Targets, Unreachable, Weeds
from planner.validate import validate

LEAD_M = 1.0  # a part joins the planned path this far (arc length) before its first weed
LAG_M = 1.0  # and leaves it this far past its last weed
CUT_TRIES = 4  # cuts tried per end, each CUT_STEP_M farther out, when a transit cannot join
CUT_STEP_M = 1.0
CUSP_CLEAR_M = 0.5  # a cut keeps this far (arc length) from a cusp: the cusp's straight
DEPOT_TOL_M = 1e-6  # the depot may lie this far outside the free space (on its boundary)
BALANCE_FACTORS = (1.03, 1.08, 1.15, 1.25)  # x the mean part: bounds tried to even parts out


class SplitError(ValueError):
    """The mission cannot be split as asked; ``option`` names the option at fault."""

    def __init__(self, message: str, option: str | None = None) -> None:
        super().__init__(message)
        self.option = option


@dataclass(frozen=True)
class Part:
    """One part: its sub-problem and outcome, which weeds of the mission it holds, and the
    samples ``span`` = [first, last] of the mission's path it drives between the transits."""

    number: int  # 1-based
    weeds: tuple[int, ...]  # indices into the mission's weeds (reachable ones only)
    problem: Problem
    outcome: PlanOutcome
    span: tuple[int, int]

    @property
    def end(self) -> Pose:
        x, y, yaw = self.outcome.result.path.poses[-1]
        return Pose(float(x), float(y), float(yaw))

    @property
    def field_time_s(self) -> float:
        return self.outcome.metrics.field_time_s


@dataclass(frozen=True)
class Split:
    parts: tuple[Part, ...]
    depot: tuple[float, float]
    max_run_s: float
    unsplit: Metrics  # the mission's own plan, for the overhead
    unreachable: tuple[Unreachable, ...]  # of the mission (listed in part 1)
    cut_to_s: float | None = None  # the lower bound the parts were evened out to, if any

    @property
    def field_time_s(self) -> float:
        return float(sum(p.field_time_s for p in self.parts))

    @property
    def route_length_m(self) -> float:
        return float(sum(p.outcome.metrics.route_length_m for p in self.parts))


def check_depot(problem: Problem, params: PlanParams, depot: tuple[float, float]) -> None:
    """The depot must lie in the field, out of every keep-out zone grown by the safe margin,
    and in the part of the free space the start is in (else no part could return to it)."""
    x, y = depot
    if not all(math.isfinite(v) for v in depot):
        raise SplitError(f"the depot ({x}, {y}) is not finite", "--depot")
    point = shapely.Point(x, y)
    if problem.field.distance(point) > DEPOT_TOL_M:
        raise SplitError(f"the depot ({x:.2f}, {y:.2f}) lies outside the field", "--depot")
    grown = grown_obstacles(problem, params)
    if grown is None or grown.is_empty:
        return
    if grown.contains(point):
        raise SplitError(
            f"the depot ({x:.2f}, {y:.2f}) lies inside an obstacle grown by the "
            f"{params.obstacles.safe_margin_m:g} m safe margin",
            "--depot",
        )
    parts = free_parts(problem.field.difference(grown))
    if parts and start_part(parts, problem.start).distance(point) > DEPOT_TOL_M:
        raise SplitError(
            f"the depot ({x:.2f}, {y:.2f}) is cut off from the start by keep-out zones",
            "--depot",
        )


def check_bound(
    problem: Problem, params: PlanParams, depot: tuple[float, float], max_run_s: float
) -> None:
    """Before planning: a weed whose round trip cannot fit even on straight lines at the
    straight speed (from the start or the depot, back to the depot) is refused now.

    Only weeds the planner cannot list unreachable count: reachable now, not cut off from
    the start, and with room for a radius-R turn for certain (2R + r_i from the free space's
    boundary), so this never refuses what the split would accept."""
    problem = mark_disconnected(problem, params)
    reach = np.flatnonzero(problem.reachable_mask)
    if len(reach) == 0:
        return
    free = problem.field
    grown = grown_obstacles(problem, params)
    if grown is not None and not grown.is_empty:
        free = free.difference(grown)
    room = shapely.distance(free.boundary, shapely.points(problem.weeds.xy[reach]))
    reach = reach[room > 2.0 * params.robot.turning_radius_m + problem.weeds.radius[reach]]
    if len(reach) == 0:
        return
    xy = problem.weeds.xy[reach]
    back = np.hypot(*(xy - np.asarray(depot)).T)
    out = np.minimum(back, np.hypot(*(xy - [problem.start.x, problem.start.y]).T))
    need = (out + back) / params.robot.v_straight_mps
    worst = int(np.argmax(need))
    if need[worst] > max_run_s:
        raise SplitError(
            f"--max-run-min {max_run_s / 60:g} is shorter than the round trip to weed "
            f"{problem.weeds.ids[reach[worst]]} (at least {need[worst] / 60:.2f} min: "
            f"{out[worst] + back[worst]:.0f} m at the straight speed, back to the depot)",
            "--max-run-min",
        )


def split_mission(
    problem: Problem,
    params: PlanParams,
    outcome: PlanOutcome,
    *,
    max_run_s: float,
    depot: tuple[float, float] | None = None,
    balance: bool = True,
) -> Split:
    """Cut ``outcome`` (the plan of ``problem``) into parts of at most ``max_run_s`` seconds
    of field time, each ending at ``depot`` (default: the start position); ``balance``: as
    few parts as the greedy cut needs, evened out (:func:`_balanced`). SplitError when that
    cannot be done."""
    if not (math.isfinite(max_run_s) and max_run_s > 0.0):
        raise SplitError(f"the run time must be a positive number, got {max_run_s}")
    area = problem.weeds.area_mask & problem.reachable_mask
    if area.any():  # (a region's sweep rows would be cut between parts: not supported yet)
        shown = ", ".join(problem.weeds.ids[i] for i in np.flatnonzero(area)[:5])
        raise SplitError(
            f"{int(area.sum())} weed(s) are area targets ({shown}): a plan that sweeps drone "
            "fixes cannot be split into battery parts yet; plan without the split, or with "
            "--set robot.area_confidence=0 (they are then listed unreachable)",
            "--max-run-min",
        )
    if depot is None:
        depot = (float(problem.start.x), float(problem.start.y))
    check_depot(problem, params, depot)
    splitter = _Splitter(problem, params, outcome, depot, float(max_run_s))
    split = splitter.run()
    return _balanced(splitter, split) if balance else split


def _balanced(splitter: _Splitter, split: Split) -> Split:
    """The same number of parts, each shorter: the greedy cut again to a bound a little over
    the mean part (raised step by step while it needs more parts), so that the last part is
    not a short remainder and every run keeps a margin under M. Never more parts, never a
    part over M; the greedy split when no lower bound keeps the count."""
    k = len(split.parts)
    if k < 2:
        return split
    mean = split.field_time_s / k
    for factor in BALANCE_FACTORS:
        bound = factor * mean
        if bound >= split.max_run_s:
            break
        splitter.max_run_s = bound
        try:
            trial = splitter.run()
        except SplitError:
            continue
        if len(trial.parts) == k:
            return replace(trial, max_run_s=split.max_run_s, cut_to_s=bound)
    return split


@dataclass
class _Built:
    part: Part
    fits: bool


class _Splitter:
    """The greedy cut of one mission (see the module docstring)."""

    def __init__(
        self,
        problem: Problem,
        params: PlanParams,
        outcome: PlanOutcome,
        depot: tuple[float, float],
        max_run_s: float,
    ) -> None:
        self.problem, self.params, self.outcome = problem, params, outcome
        self.max_run_s = max_run_s
        res = outcome.result
        self.path = res.path
        self.poses = np.asarray(res.path.poses, dtype=float)
        self.rev = reverse_pieces(res.path)
        self.R = params.robot.turning_radius_m
        h = np.hypot(*np.diff(self.poses[:, :2], axis=0).T)
        self.s = np.concatenate([[0.0], np.cumsum(h)])  # arc length at each sample
        self.elapsed = np.concatenate([[0.0], np.cumsum(self._piece_times(h))])
        self.cusp_s = self.s[cusp_samples(self.rev)]
        self.unreachable = _all_unreachable(problem, res.unreachable)
        listed = {u.weed_index for u in self.unreachable}
        todo = np.array([i for i in range(len(problem.weeds)) if i not in listed], dtype=np.intp)
        self.first = self._first_pieces(todo)
        self.order = todo[np.argsort(self.first[todo], kind="stable")]
        self.route_idx = route_sample_indices(res.route, res.path)
        space = ObstacleSpace.of(problem, params)
        self.joins = JoinPlanner(space, params)
        self.depot = np.array([*depot, self._depot_yaw(depot)], dtype=float)

    # -------------------------------------------------------------- the path as measured

    def _piece_times(self, h: np.ndarray) -> np.ndarray:
        """Each piece's share of the field time (the metrics' model; cusp stops on the piece
        after the cusp): for the estimates only, parts are measured whole."""
        robot = self.params.robot
        if len(h) == 0:
            return h
        kappa = np.abs(discrete_curvature(self.poses[:, :2]))
        slow = (kappa > CURVED_FRACTION / self.R) | self.rev
        t = h / np.where(slow, robot.v_curved_mps, robot.v_straight_mps)
        cusps = cusp_samples(self.rev)
        t[cusps] += robot.cusp_stop_s
        return t

    def _first_pieces(self, todo: np.ndarray) -> np.ndarray:
        """For every weed to cover, the first path piece within its r_i (the validator's
        coverage, point to segment); -1 for the others."""
        from scipy.spatial import cKDTree

        first = np.full(len(self.problem.weeds), -1, dtype=np.intp)
        if len(todo) == 0:
            return first
        xy = self.poses[:, :2]
        a, b = xy[:-1], xy[1:]
        h_max = float(np.hypot(*(b - a).T).max()) if len(a) else 0.0
        tree = cKDTree(xy)
        weeds = self.problem.weeds
        for i in todo.tolist():
            near = tree.query_ball_point(weeds.xy[i], float(weeds.radius[i]) + h_max + 1e-9)
            pieces = np.unique(np.clip(np.concatenate([np.asarray(near) - 1, near]), 0, None))
            pieces = pieces[pieces < len(a)]
            d = point_segment_distance(weeds.xy[i], a[pieces], b[pieces])
            hit = pieces[d <= weeds.radius[i] + COVER_EPS_M]
            if len(hit) == 0:  # the plan was validated: this cannot happen
                raise ValueError(f"weed {weeds.ids[i]} is not covered by the planned path")
            first[i] = int(hit.min())
        return first

    def _depot_yaw(self, depot: tuple[float, float]) -> float:
        """The heading to arrive at the depot in when nothing forces another: the start's at
        the start position, else towards the field's middle; one that can drive on."""
        st = self.problem.start
        if math.hypot(depot[0] - st.x, depot[1] - st.y) < 1e-6:
            wanted = float(st.yaw)
        else:
            c = self.problem.field.representative_point()
            wanted = math.atan2(c.y - depot[1], c.x - depot[0])
        yaws = wanted + np.radians(np.arange(0, 360, 15))
        poses = np.column_stack([np.broadcast_to(depot, (len(yaws), 2)), yaws])
        free = ~self.joins.trapped_many(poses)
        if not free[0] and free.any():
            off = np.abs(dubins.wrap_angle(yaws - wanted))
            return float(yaws[np.flatnonzero(free)[np.argmin(off[free])]])
        return wanted

    def _forward_at(self, j: int, *, leaving: bool) -> bool:
        """Sample j can be a cut: the path is driven forward on both sides of it (or at its
        end), so a forward transit joins it without a cusp, and no cusp is near (a cusp must
        stay on a straight, which a transit's arc ending there would bend)."""
        n = len(self.rev)
        before = j == 0 or not self.rev[j - 1]
        after = j >= n or not self.rev[j]
        clear = len(self.cusp_s) == 0 or np.abs(self.cusp_s - self.s[j]).min() > CUSP_CLEAR_M
        return before and after and clear and (j < n if leaving else j > 0)

    def _cut_before(self, piece: int, extra_m: float = 0.0) -> int | None:
        """The sample to join the path at, LEAD_M (+ extra) before ``piece``."""
        j = int(np.searchsorted(self.s, self.s[piece] - LEAD_M - extra_m, side="right")) - 1
        j = max(j, 0)
        while j > 0 and not self._forward_at(j, leaving=True):
            j -= 1
        return j if self._forward_at(j, leaving=True) else None

    def _cut_after(self, piece: int, extra_m: float = 0.0) -> int | None:
        """The sample to leave the path at, LAG_M (+ extra) past the end of ``piece``."""
        last = len(self.s) - 1
        j = int(np.searchsorted(self.s, self.s[piece + 1] + LAG_M + extra_m, side="left"))
        j = min(j, last)
        while j < last and not self._forward_at(j, leaving=False):
            j += 1
        return j if self._forward_at(j, leaving=False) else None

    # -------------------------------------------------------------------- the greedy cut

    def run(self) -> Split:
        parts: list[Part] = []
        start = self.problem.start.as_array()
        pos, n = 0, len(self.order)
        while pos < n:
            part = self._next_part(len(parts) + 1, start, pos)
            parts.append(part)
            pos += len(part.weeds)
            start = part.outcome.result.path.poses[-1].copy()
        if not parts:  # nothing to cover: one part from the start back to the depot
            parts.append(self._empty_part(start))
        return Split(
            parts=tuple(parts),
            depot=(float(self.depot[0]), float(self.depot[1])),
            max_run_s=self.max_run_s,
            unsplit=self.outcome.metrics,
            unreachable=tuple(self.unreachable),
        )

    def _estimates(self, start: np.ndarray, c0: int, pos: int) -> np.ndarray:
        """Estimated field time of the parts from ``start`` over weeds pos..b, for every b."""
        v = self.params.robot.v_straight_mps
        ends = np.array(
            [self._cut_after(int(self.first[w])) or len(self.s) - 1 for w in self.order[pos:]]
        )
        dep = 0.0 if c0 == 0 else float(dubins.distance(start, self.poses[c0], self.R)) / v
        back = dubins.distance(
            self.poses[ends], np.broadcast_to(self.depot, (len(ends), 3)), self.R
        )
        return dep + (self.elapsed[ends] - self.elapsed[c0]) + back / v

    def _next_part(self, number: int, start: np.ndarray, pos: int) -> Part:
        """The longest run of weeds from ``pos`` on that fits, as a built part."""
        w0 = int(self.order[pos])
        c0 = 0 if number == 1 else self._cut_before(int(self.first[w0]))
        if c0 is None:
            c0 = 0
        est = self._estimates(start, c0, pos)
        fit = np.flatnonzero(est <= self.max_run_s)
        hi = pos + (int(fit.max()) if len(fit) else 0)
        built = self._build(number, start, pos, hi)
        if built is not None and built.fits:
            return built.part
        lo_ok: Part | None = None
        lo, top = pos, hi - 1  # bisect for the largest run that fits, below the estimate
        while lo <= top:
            mid = (lo + top) // 2
            b = self._build(number, start, pos, mid)
            if b is not None and b.fits:
                lo_ok, lo = b.part, mid + 1
            else:
                top = mid - 1
        if lo_ok is not None:
            return lo_ok
        weed = self.problem.weeds.ids[w0]
        single = built if hi == pos else self._build(number, start, pos, pos)
        if single is None:
            raise SplitError(
                f"no valid part reaches weed {weed} from "
                + ("the start" if number == 1 else f"the depot ({self.depot[0]:.2f}, "
                   f"{self.depot[1]:.2f})")
                + " and returns: no transit keeping the safe margin inside the field was "
                "found, or the validator refused it",
                "--depot",
            )  # fmt: skip
        need = single.part.field_time_s
        raise SplitError(
            f"--max-run-min {self.max_run_s / 60:g} is shorter than the round trip to weed "
            f"{weed} ({need / 60:.2f} min of field time from "
            + ("the start" if number == 1 else "the depot")
            + f" and back to the depot); allow at least {math.ceil(need / 6) / 10:.1f} min",
            "--max-run-min",
        )

    def _build(self, number: int, start: np.ndarray, pos: int, end: int) -> _Built | None:
        """Part ``number`` over weeds order[pos..end] from ``start``, the first that passes
        the validator; None when none does (CUT_TRIES cuts, each CUT_STEP_M farther out, at
        either end: a transit that cannot join, or a part the validator refuses)."""
        chunk = self.order[pos : end + 1]
        f0, f1 = int(self.first[chunk[0]]), int(self.first[chunk[-1]])
        for dep_cut, dep in self._departures(number, start, f0):
            for k in range(CUT_TRIES):
                c1 = self._cut_after(f1, k * CUT_STEP_M)
                if c1 is None:
                    break
                back = self.joins.join(self.poses[c1], self.depot, free_heading=True)
                if back is None:
                    continue
                part = self._part(number, start, chunk, dep_cut, c1, dep, back)
                if part.outcome.validation.ok:
                    return _Built(part, part.field_time_s <= self.max_run_s + 1e-9)
        return None

    def _departures(self, number: int, start: np.ndarray, f0: int):
        """(cut, transit) candidates onto the planned path before piece ``f0``: part 1 starts
        on it (the path begins at the start pose), later parts join it from ``start``."""
        if number == 1:
            yield 0, None
            return
        for k in range(CUT_TRIES):
            c0 = self._cut_before(f0, k * CUT_STEP_M)
            if c0 is None:
                return
            dep = self.joins.join(start, self.poses[c0])
            if dep is not None:
                yield c0, dep

    # ------------------------------------------------------------------ one part, whole

    def _part(
        self,
        number: int,
        start: np.ndarray,
        chunk: np.ndarray,
        c0: int,
        c1: int,
        dep: Join | None,
        back: Join,
    ) -> Part:
        path = self._stitch(c0, c1, dep, back)
        route = self._route(c0, c1, dep, back)
        weeds = tuple(sorted(int(i) for i in chunk))
        listed = self.unreachable if number == 1 else []
        sub, unreachable, index = _sub_problem(self.problem, weeds, listed, start)
        targets = _sub_targets(self.outcome.result.targets, index)
        metrics = compute_metrics(
            path,
            sub,
            self.params.robot,
            n_targets=len(targets),
            n_unreachable=len(unreachable),
            compute_time_s=0.0,
        )
        report = validate(path, sub, self.params, unreachable)
        waypoints = mission_waypoints(path, route, sub, self.params, unreachable)
        result = PlanResult(
            planner=self.outcome.result.planner,
            targets=targets,
            route=route,
            path=path,
            unreachable=list(unreachable),
            trace={"behaviors": []},
        )
        outcome = PlanOutcome(
            result=result, metrics=metrics, validation=report, waypoints=waypoints
        )
        return Part(number, weeds, sub, outcome, (c0, c1))

    def _stitch(self, c0: int, c1: int, dep: Join | None, back: Join) -> Path:
        """Departure transit + the planned path's samples c0..c1 + the return transit."""
        pieces_p, pieces_k, pieces_r = [], [], []
        if dep is not None:
            pieces_p.append(dep.samples[:-1])
            pieces_k.append(dep.curvature[:-1])
            pieces_r.append(np.zeros(len(dep.samples) - 1, dtype=bool))
        pieces_p.append(self.poses[c0:c1])
        pieces_k.append(np.asarray(self.path.curvature, dtype=float)[c0:c1])
        pieces_r.append(self.rev[c0:c1])
        pieces_p.append(back.samples)
        pieces_k.append(back.curvature)
        pieces_r.append(np.zeros(len(back.samples), dtype=bool))
        rev = np.concatenate(pieces_r)
        return Path(
            poses=np.concatenate(pieces_p),
            curvature=np.concatenate(pieces_k),
            reverse=rev if rev.any() else None,
        )

    def _route(self, c0: int, c1: int, dep: Join | None, back: Join) -> Route:
        """The part's route: the transits' poses and the mission's route poses in between."""
        inner = self.outcome.result.route.poses[(self.route_idx > c0) & (self.route_idx < c1)]
        inner = inner[np.argsort(self.route_idx[(self.route_idx > c0) & (self.route_idx < c1)])]
        head = dep.poses[:-1] if dep is not None else self.poses[:1]
        poses = np.vstack([head, self.poses[c0], inner, self.poses[c1], back.poses[1:]])
        keep = np.concatenate([[True], np.hypot(*np.diff(poses[:, :2], axis=0).T) > 1e-9])
        return Route(poses[keep])

    def _empty_part(self, start: np.ndarray) -> Part:
        back = self.joins.join(start, self.depot, free_heading=True)
        if back is None:
            raise SplitError("no drivable path from the start to the depot", "--depot")
        sub, unreachable, _ = _sub_problem(self.problem, (), self.unreachable, start)
        path = Path(back.samples, back.curvature)
        route = Route(back.poses)
        metrics = compute_metrics(
            path, sub, self.params.robot, n_targets=0, n_unreachable=len(unreachable),
            compute_time_s=0.0,
        )  # fmt: skip
        result = PlanResult(
            self.outcome.result.planner,
            Targets(np.zeros((0, 2)), np.zeros(0), ()),
            route,
            path,
            list(unreachable),
            trace={"behaviors": []},
        )
        outcome = PlanOutcome(
            result,
            metrics,
            validate(path, sub, self.params, unreachable),
            mission_waypoints(path, route, sub, self.params, unreachable),
        )
        return Part(1, (), sub, outcome, (0, 0))


def _all_unreachable(problem: Problem, listed: list[Unreachable]) -> list[Unreachable]:
    """The problem's and the plan's unreachable weeds, once each, in weed order."""
    by_index = {u.weed_index: u for u in problem.unreachable}
    for u in listed:
        by_index.setdefault(u.weed_index, u)
    return [by_index[i] for i in sorted(by_index)]


def _sub_problem(
    problem: Problem,
    weeds: tuple[int, ...],
    unreachable: list[Unreachable],
    start: np.ndarray,
) -> tuple[Problem, tuple[Unreachable, ...], dict[int, int]]:
    """The problem of one part: its weeds (and the listed unreachable ones) in survey order,
    starting at ``start``; the unreachable entries re-indexed, and mission -> part index."""
    keep = sorted({*weeds, *(u.weed_index for u in unreachable)})
    index = {w: k for k, w in enumerate(keep)}
    w = problem.weeds
    idx = np.asarray(keep, dtype=np.intp)
    sub_weeds = Weeds(
        ids=tuple(w.ids[i] for i in keep),
        xy=w.xy[idx].reshape(-1, 2),
        sigma=w.sigma[idx],
        radius=w.radius[idx],
    )
    listed = tuple(replace(u, weed_index=index[u.weed_index]) for u in unreachable)
    pose = Pose(float(start[0]), float(start[1]), float(start[2]))
    sub = replace(problem, weeds=sub_weeds, start=pose, unreachable=listed)
    return sub, listed, index


def _sub_targets(targets: Targets, index: dict[int, int]) -> Targets:
    """The mission's targets restricted to one part's weeds (a target's guarantee holds for
    any subset of its members); targets left without a member are dropped."""
    keep, members = [], []
    for k, m in enumerate(targets.members):
        mine = tuple(index[j] for j in m if j in index)
        if mine:
            keep.append(k)
            members.append(mine)
    idx = np.asarray(keep, dtype=np.intp)
    return Targets(
        xy=np.asarray(targets.xy, dtype=float)[idx].reshape(-1, 2),
        radius=np.asarray(targets.radius, dtype=float)[idx],
        members=tuple(members),
    )


__all__ = ["Part", "Split", "SplitError", "check_bound", "check_depot", "split_mission"]
