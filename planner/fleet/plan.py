"""Plan a fleet: K robots share one field's weeds; the objective is the makespan.

The split (docs/fleet.md): strips across the field's longer axis (:mod:`planner.fleet.strips`),
first cut at equal weed counts, then re-cut where each robot's measured field time says the
work lies (``rebalance_rounds`` rounds; the best makespan is kept), then evened by local moves
of one seam of the slowest robot (``refine_rounds``, :func:`shed_work`). Each robot's share is
planned phase by phase by the chosen planner through the ordinary pipeline and joined
(:mod:`planner.fleet.combine`). The fleet is then judged by the independent separation check
(:mod:`planner.fleet.separation`) on the timed plans, and by the seam timing rule the split
relies on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import shapely
from shapely.geometry import LineString, Point
from shapely.ops import nearest_points

from planner import dubins
from planner.fleet.combine import Part, combine
from planner.fleet.separation import (
    DEFAULT_SEPARATION_M,
    SeparationReport,
    Track,
    antenna_xy,
    check_separation_value,
    check_tracks,
    footprint_radius,
)
from planner.fleet.strips import (
    Strips,
    band_width,
    choose_axis,
    clamp_seams,
    min_strip_m,
    part_holding,
    quantile_seams,
)
from planner.fleet.timing import sample_times
from planner.obstacles.components import mark_disconnected
from planner.obstacles.cspace import grown_obstacles
from planner.params import PlanParams
from planner.path import PATH_STEP_M
from planner.pipeline import PlanOutcome, run_planner
from planner.types import Pose, Problem, Unreachable, Weeds


class FleetError(ValueError):
    """The fleet cannot be planned as asked (bad starts, a field too narrow, ...)."""


@dataclass(frozen=True)
class FleetSettings:
    separation_m: float = DEFAULT_SEPARATION_M  # antenna to antenna, while driving together
    footprint_radius_m: float | None = None  # None: the disk holding the tool footprint
    margin_m: float = 0.5  # on top of the separation: tracking error, corner cuts
    overhang_m: float | None = None  # e, how far past a seam a path may go (None: R)
    timing_slack: float = 0.25  # the seam's W phase must end by E start / (1 + slack)
    rebalance_rounds: int = 4  # plans of the whole fleet (the first at equal weed counts)
    repair_rounds: int = 4  # more, with the seams whose timing failed moved (docs/fleet.md)
    refine_rounds: int = 10  # last: one seam of the slowest robot moved, two robots replanned


@dataclass
class RobotPlan:
    index: int  # 0-based
    weeds: np.ndarray  # indices into the fleet problem's weeds
    problem: Problem  # the robot's: whole field, its weeds, its start
    outcome: PlanOutcome
    times: np.ndarray  # per path sample, s (planner.fleet.timing)
    phases: list[dict]  # name, weeds, t_start_s, t_end_s

    @property
    def field_time_s(self) -> float:
        return float(self.outcome.metrics.field_time_s)

    strip: int = 0  # the strip (0-based, along the axis) this robot works
    antenna_to_tool_m: float = 0.0

    def track(self) -> Track:
        """The antenna's timed track (parked at the end after its field time)."""
        poses = self.outcome.result.path.poses
        return Track(self.times, antenna_xy(poses, self.antenna_to_tool_m))


@dataclass
class FleetPlan:
    robots: list[RobotPlan]
    strips: Strips
    separation: SeparationReport
    seams: list[dict]  # per seam: W end (east robot), E start (west robot), ok
    lost: list[int]  # reachable weeds no robot's plan covers (indices into the problem)
    rounds: list[float] = field(default_factory=list)  # makespan of each round
    settings: FleetSettings = field(default_factory=FleetSettings)

    @property
    def makespan_s(self) -> float:
        return max(r.field_time_s for r in self.robots)

    @property
    def timing_ok(self) -> bool:
        return all(s["ok"] for s in self.seams)

    @property
    def plans_ok(self) -> bool:
        return all(r.outcome.validation.ok for r in self.robots)

    @property
    def ok(self) -> bool:
        return self.separation.ok and self.timing_ok and not self.lost and self.plans_ok


def _subset(weeds: Weeds, idx: np.ndarray) -> Weeds:
    return Weeds(
        ids=tuple(weeds.ids[i] for i in idx),
        xy=weeds.xy[idx],
        sigma=weeds.sigma[idx],
        radius=weeds.radius[idx],
    )


def _settings_checked(s: FleetSettings, params: PlanParams) -> tuple[float, float]:
    fp = footprint_radius(params.robot) if s.footprint_radius_m is None else s.footprint_radius_m
    why = check_separation_value(s.separation_m, fp)
    if why:
        raise FleetError(why)
    if not (math.isfinite(s.margin_m) and s.margin_m >= 0):
        raise FleetError(f"the margin must be >= 0, got {s.margin_m!r}")
    if s.rebalance_rounds < 1:
        raise FleetError("rebalance_rounds must be at least 1")
    e = params.robot.turning_radius_m if s.overhang_m is None else s.overhang_m
    return fp, e


def default_starts(problem: Problem, strips: Strips, turning_radius_m: float) -> list[Pose]:
    """One start per robot on the field's low edge across the strips (south for strips
    across x, west for strips across y), one turning radius inside, facing into the field:
    robot 1 in the middle of its core, every other robot in the middle of its W zone."""
    fld = problem.field
    minx, miny, maxx, maxy = fld.bounds
    inner = fld.buffer(-turning_radius_m)
    out = []
    for k in range(strips.robots):
        a, b = strips.bounds(k)
        if k == 0:
            west, east = strips.region(0, "C")
            u = 0.5 * (max(west, a) + min(east, b))
        else:
            u = a + 0.5 * strips.band_m
        lo, hi = strips.region(k, "W" if k else "C")
        room = strips.clip(inner if not inner.is_empty else fld, lo, hi)
        if room.is_empty:
            room = strips.clip(fld, lo, hi)
        wanted = Point(u, miny) if strips.axis == 0 else Point(minx, u)
        p = nearest_points(room, wanted)[0]
        yaw = math.pi / 2 if strips.axis == 0 else 0.0
        out.append(Pose(float(p.x), float(p.y), yaw))
    return out


def _transit(
    pose: np.ndarray, region, grown, u_target: float, axis: int, radius: float
) -> np.ndarray | None:
    """Dubins samples from ``pose`` to a pose ``u_target`` along the axis inside ``region``
    (clear of the grown obstacles): the shortest of a few candidates, or None."""
    best = None
    minx, miny, maxx, maxy = region.bounds
    v0 = float(pose[1 - axis])
    vlo, vhi = (miny, maxy) if axis == 0 else (minx, maxx)
    vs = [min(max(v0, vlo + radius), vhi - radius), 0.5 * (vlo + vhi)]
    vs += list(np.linspace(vlo + radius, vhi - radius, 5))
    shapely.prepare(region)
    for v in vs:
        for yaw in (0.0, math.pi / 2, -math.pi / 2, math.pi):
            q1 = np.array([u_target, v, yaw]) if axis == 0 else np.array([v, u_target, yaw])
            sol = dubins.shortest(pose, q1, radius)
            if best is not None and float(sol.length) >= best[0]:
                continue
            samples, _ = dubins.sample(pose, int(sol.word), sol.segments, radius, PATH_STEP_M)
            line = LineString(samples[:, :2]) if len(samples) > 1 else Point(samples[0, :2])
            if not region.buffer(1e-6).covers(line):
                continue
            if grown is not None and grown.intersects(line):
                continue
            best = (float(sol.length), samples)
    return None if best is None else best[1]


def _robot(
    k: int,
    problem: Problem,
    idx: np.ndarray,
    start: Pose,
    strips: Strips,
    params: PlanParams,
    planner: str,
    grown,
) -> RobotPlan:
    """Plan robot k's weeds phase by phase (W, transit, C, E) and join them."""
    from planner.path import path_through

    robot_problem = Problem(
        weeds=_subset(problem.weeds, idx),
        field=problem.field,
        start=start,
        obstacles=problem.obstacles,
    )
    u = strips.u_of(robot_problem.weeds.xy)
    zones = strips.zone(k, u)
    pose = start.as_array()
    parts: list[Part] = []
    radius = params.robot.turning_radius_m
    for phase in ("W", "C", "E"):
        lo, hi = strips.region(k, phase)
        if phase == "C" and k > 0 and pose[strips.axis] < lo:
            region = part_holding(
                strips.clip(problem.field, strips.region(k, "W")[0], hi), pose[0], pose[1]
            )
            target = min(lo + radius + 0.5, 0.5 * (lo + hi))
            samples = (
                None
                if region is None
                else _transit(pose, region, grown, target, strips.axis, radius)
            )
            if samples is None:
                raise FleetError(
                    f"robot {k + 1}: no drivable transit from its seam zone into its core"
                )
            tp = path_through(samples[[0, -1]], radius)
            parts.append(Part("transit", tp, np.zeros(0, dtype=np.intp)))
            pose = tp.poses[-1].copy()
        mine = np.flatnonzero(zones == phase)
        if len(mine) == 0:
            continue
        region = part_holding(strips.clip(problem.field, lo, hi), pose[0], pose[1])
        if region is None:
            raise FleetError(f"robot {k + 1}: its {phase} region holds no part of the field")
        sub = Problem(
            weeds=_subset(robot_problem.weeds, mine),
            field=region,
            start=Pose(float(pose[0]), float(pose[1]), float(pose[2])),
            obstacles=problem.obstacles,
        )
        outcome = run_planner(sub, params, planner)
        parts.append(Part(phase, outcome.result.path, mine, outcome))
        pose = outcome.result.path.poses[-1].copy()
    if not parts:
        raise FleetError(f"robot {k + 1} has no weeds: fewer robots would do")
    outcome, starts = combine(parts, robot_problem, params, planner)
    times = sample_times(outcome.result.path, params.robot)
    ends = [*starts[1:], len(times) - 1]
    phases = [
        {
            "phase": p.name,
            "weeds": len(p.weeds),
            "t_start_s": round(float(times[s]), 3),
            "t_end_s": round(float(times[e]), 3),
        }
        for p, s, e in zip(parts, starts, ends, strict=True)
    ]
    return RobotPlan(
        k, idx, robot_problem, outcome, times, phases, k, params.robot.antenna_to_tool_m
    )


def _seam_checks(robots: list[RobotPlan], slack: float) -> list[dict]:
    """Each seam: the east robot's W phase (and transit) must be over well before the west
    robot begins its E phase, by the factor 1 + slack on the east robot's time."""
    out = []
    for j in range(len(robots) - 1):
        west, east = robots[j], robots[j + 1]
        e_start = next((p["t_start_s"] for p in west.phases if p["phase"] == "E"), None)
        w_end = max(
            (p["t_end_s"] for p in east.phases if p["phase"] in ("W", "transit")), default=0.0
        )
        if e_start is None:  # the west robot never works at this seam
            e_start = math.inf
        ok = e_start >= (1.0 + slack) * w_end
        out.append(
            {
                "seam": j + 1,
                "east_robot_leaves_s": round(w_end, 3),
                "west_robot_arrives_s": None if math.isinf(e_start) else round(e_start, 3),
                "ok": bool(ok),
            }
        )
    return out


# Before any plan: a weed in a seam zone costs about this many core weeds (narrow zones
# need more turning per weed); afterwards the rates are measured.
SEAM_COST_GUESS = 2.0


def phase_rates(robots: list[RobotPlan]) -> dict[str, float]:
    """Field time per weed of each phase kind, pooled over the robots (transits count to
    W, the work they follow)."""
    t = {"W": 0.0, "C": 0.0, "E": 0.0}
    n = {"W": 0, "C": 0, "E": 0}
    for r in robots:
        for kind, dt, weeds in _phase_work(r):
            t[kind] += dt
            n[kind] += weeds
    core = t["C"] / n["C"] if n["C"] else 1.0
    return {k: (t[k] / n[k] if n[k] else SEAM_COST_GUESS * core) for k in t}


def _phase_work(r: RobotPlan) -> list[tuple[str, float, int]]:
    return [
        ("W" if p["phase"] == "transit" else p["phase"], p["t_end_s"] - p["t_start_s"], p["weeds"])
        for p in r.phases
    ]


def local_factors(
    u: np.ndarray, strips: Strips, robots: list[RobotPlan], rates: dict[str, float]
) -> np.ndarray:
    """Per weed: how much dearer than the pooled rate of its zone the weeds of its robot's
    phase came out (sparse weeds cost more time each than clustered ones), so the next
    seams weigh where the work really is."""
    owner = strips.owner(u)
    out = np.ones(len(u))
    for r in robots:
        mine = np.flatnonzero(owner == r.strip)
        zones = strips.zone(r.strip, u[mine])
        t = {"W": 0.0, "C": 0.0, "E": 0.0}
        n = {"W": 0, "C": 0, "E": 0}
        for kind, dt, weeds in _phase_work(r):
            t[kind] += dt
            n[kind] += weeds
        for z in ("W", "C", "E"):
            if n[z] and rates[z] > 0:
                out[mine[zones == z]] = (t[z] / n[z]) / rates[z]
    return out


def _time_quantiles(u: np.ndarray, strips: Strips, robots: list[RobotPlan], k: int) -> list[float]:
    """Seams at equal shares of the measured time, each weed weighted by its robot's field
    time per weed."""
    owner = strips.owner(u)
    weight = np.ones(len(u))
    for r in robots:
        mine = owner == r.strip
        if mine.any():
            weight[mine] = r.field_time_s / mine.sum()
    return quantile_seams(u, weight, k)


def predicted_times(
    u: np.ndarray, strips: Strips, rates: dict[str, float], factor: np.ndarray | None = None
) -> list[float]:
    """Each robot's field time if every weed costs its zone's rate (times its factor)."""
    owner = strips.owner(u)
    f = np.ones(len(u)) if factor is None else factor
    out = []
    for k in range(strips.robots):
        mine = owner == k
        zones = strips.zone(k, u[mine])
        fk = f[mine]
        out.append(float(sum(rates[z] * fk[zones == z].sum() for z in ("W", "C", "E"))))
    return out


def balanced_seams(
    u: np.ndarray,
    seams: list[float],
    strips: Strips,
    rates: dict[str, float],
    min_width: float,
    pinned: list[tuple[float, float]],
    factor: np.ndarray | None = None,
    step_m: float = 0.25,
    passes: int = 20,
) -> list[float]:
    """Seams that minimise the predicted makespan (:func:`predicted_times`): coordinate
    descent, each seam moved on a ``step_m`` grid to balance its two neighbours, until no
    seam moves. A seam through sparse weeds is cheap (fewer seam-zone weeds), so this also
    steers seams into the gaps between clusters."""
    out = list(seams)
    k = len(out) + 1
    factor = np.ones(len(u)) if factor is None else factor

    def pair_cost(j: int, c: float) -> float:
        trial = out.copy()
        trial[j] = c
        s = replace(strips, seams=tuple(trial))
        lo_, hi_ = (s.lo if j == 0 else trial[j - 1]), (s.hi if j == k - 2 else trial[j + 1])
        sel = (u > lo_) & (u <= hi_) if j else (u <= hi_)
        times = predicted_times(u[sel], s, rates, factor[sel])
        return max(times[j], times[j + 1])

    for _ in range(passes):
        moved = False
        for j in range(k - 1):
            west = (strips.lo if j == 0 else out[j - 1]) + min_width
            east = (strips.hi if j == k - 2 else out[j + 1]) - min_width
            west, east = max(west, pinned[j][0]), min(east, pinned[j][1])
            if east < west:
                continue
            grid = np.arange(west, east + 1e-9, step_m)
            costs = [pair_cost(j, float(c)) for c in grid]
            best = float(grid[int(np.argmin(costs))])
            if abs(best - out[j]) > 1e-9 and min(costs) < pair_cost(j, out[j]) - 1e-9:
                out[j] = best
                moved = True
        if not moved:
            break
    return out


def shed_work(fleet: FleetPlan, u: np.ndarray, shares=(1.0, 0.5, 0.25, 1.5)) -> list[list[float]]:
    """Seams that move work from the slowest robot to a neighbour, the faster neighbour
    first: the number of weeds that would even the pair at each robot's time per weed
    (times each of ``shares``), moved across the seam between them."""
    strips = fleet.strips
    by_strip = {r.strip: r for r in fleet.robots}
    slow = max(range(strips.robots), key=lambda j: by_strip[j].field_time_s)
    owner = strips.owner(u)
    mine = np.sort(u[owner == slow])
    rate = {j: by_strip[j].field_time_s / max(int((owner == j).sum()), 1) for j in by_strip}
    out = []
    near = [j for j in (slow - 1, slow + 1) if 0 <= j < strips.robots]
    for n in sorted(near, key=lambda j: by_strip[j].field_time_s):
        if len(mine) < 2:
            continue
        gap = by_strip[slow].field_time_s - by_strip[n].field_time_s
        for share in shares:
            m = int(round(share * gap / (rate[slow] + rate[n])))
            m = min(max(m, 1), len(mine) - 1)
            seams = list(strips.seams)
            if n < slow:  # the slow strip's first m weeds go west
                seams[n] = float(0.5 * (mine[m - 1] + mine[m]))
            else:  # its last m weeds go east
                seams[slow] = float(0.5 * (mine[-m - 1] + mine[-m]))
            out.append(seams)
    return out


def areas_unplanned(problem: Problem) -> Problem:
    """The problem with its area targets (drone fixes, :mod:`planner.areas`) listed
    unreachable ("uncertainty", the point-weed rule: r_i <= 0): a fleet's strips and seams
    split point weeds; sweeping a confidence disk across a seam is not supported yet."""
    area = np.flatnonzero(problem.weeds.area_mask & problem.reachable_mask)
    if len(area) == 0:
        return problem
    w = problem.weeds
    added = tuple(
        Unreachable(
            weed_index=int(i),
            weed_id=w.ids[i],
            reason="uncertainty",
            detail=(
                f"area target (sigma {float(w.sigma[i]):.3f} m, r_i = {float(w.radius[i]):.3f} m "
                "<= 0): a fleet plan does not sweep drone fixes yet; plan them with one robot"
            ),
        )
        for i in area
    )
    merged = tuple(sorted(problem.unreachable + added, key=lambda u: u.weed_index))
    return replace(problem, unreachable=merged)


def plan_fleet(
    problem: Problem,
    params: PlanParams,
    k: int,
    *,
    planner: str = "behavioral",
    starts: list[Pose] | None = None,
    settings: FleetSettings = FleetSettings(),
) -> FleetPlan:
    """Split the problem's reachable weeds among ``k`` robots and plan each one's share.

    ``starts``: one per robot, robot i is the i-th given and works the strip its start lies
    in by order along the axis; default :func:`default_starts`.
    Raises :class:`FleetError` for settings or starts that cannot work.
    """
    if k < 1:
        raise FleetError(f"--robots must be at least 1, got {k}")
    if starts is not None and len(starts) != k:
        raise FleetError(f"{len(starts)} starts given for {k} robots")
    fp, overhang = _settings_checked(settings, params)
    problem = mark_disconnected(problem, params)  # as run_planner does for one robot
    problem = areas_unplanned(problem)
    reach = np.flatnonzero(problem.reachable_mask)
    if len(reach) < k:
        raise FleetError(f"{len(reach)} reachable weeds cannot be shared by {k} robots")
    axis = choose_axis(problem.field)
    minx, miny, maxx, maxy = problem.field.bounds
    lo, hi = (minx, maxx) if axis == 0 else (miny, maxy)
    band = band_width(settings.separation_m, settings.margin_m, overhang)
    width = min_strip_m(band, params.robot.turning_radius_m)
    u_all = problem.weeds.xy[reach, axis]

    order = list(range(k))
    pinned = [(-math.inf, math.inf)] * (k - 1)
    if starts is not None:
        su = [s.x if axis == 0 else s.y for s in starts]
        order = sorted(range(k), key=lambda i: su[i])  # strip j is robot order[j]
        us = [su[i] for i in order]
        pinned = [(us[j] + band, us[j + 1] + overhang) for j in range(k - 1)]
    grown = grown_obstacles(problem, params)

    seams = quantile_seams(u_all, np.ones(len(u_all)), k)
    rates = {"W": SEAM_COST_GUESS, "C": 1.0, "E": SEAM_COST_GUESS}
    if k > 1:
        try:
            seams = clamp_seams(seams, lo, hi, width, pinned)
        except ValueError as exc:
            raise FleetError(str(exc)) from None
        template = Strips(axis, lo, hi, tuple(seams), band, overhang)
        seams = balanced_seams(u_all, seams, template, rates, width, pinned)
    best: FleetPlan | None = None
    rounds: list[float] = []
    failures: list[str] = []
    tried_seams: list[list[float]] = []
    cache: dict[tuple, RobotPlan] = {}

    def attempt(seams: list[float]) -> tuple[FleetPlan | None, list[RobotPlan]]:
        try:
            seams = clamp_seams(seams, lo, hi, width, pinned) if k > 1 else []
        except ValueError as exc:
            raise FleetError(str(exc)) from None
        strips = Strips(axis, lo, hi, tuple(seams), band, overhang)
        strip_starts = (
            default_starts(problem, strips, params.robot.turning_radius_m)
            if starts is None
            else [starts[i] for i in order]
        )
        owner = strips.owner(u_all)
        try:
            robots = []
            for j in range(k):
                # a robot's plan depends only on its own strip (bounds, start): replan only
                # the robots whose strip changed
                key = (j, *(round(b, 9) for b in strips.bounds(j)))
                if key not in cache:
                    cache[key] = _robot(
                        j, problem, reach[owner == j], strip_starts[j], strips, params, planner,
                        grown,
                    )  # fmt: skip
                robots.append(cache[key])
        except FleetError as exc:
            if k == 1:
                raise
            failures.append(str(exc))  # these seams do not work: the next round moves them
            return None, []
        rounds.append(max(r.field_time_s for r in robots))
        tried_seams.append(list(strips.seams))
        return _judge(robots, strips, problem, settings, fp), robots

    def keep(judged: FleetPlan | None) -> None:
        nonlocal best
        # a fleet that passes every check beats a faster one that does not
        if judged is not None and (
            best is None or (not judged.ok, judged.makespan_s) < (not best.ok, best.makespan_s)
        ):
            best = judged

    for i in range(settings.rebalance_rounds):
        judged, robots = attempt(seams)
        keep(judged)
        if k == 1:
            break
        if judged is None:
            shift = 0.5 * band * (1 if i % 2 == 0 else -1)
            seams = [c + shift for c in seams]
            continue
        rates = phase_rates(robots)
        factor = local_factors(u_all, judged.strips, robots, rates)
        seams = balanced_seams(
            u_all, list(judged.strips.seams), judged.strips, rates, width, pinned, factor
        )
        tried = {tuple(round(c, 6) for c in f) for f in tried_seams}
        if tuple(round(c, 6) for c in seams) in tried:
            # the descent is stuck (a seam in a dense cluster moves the time steeply): cut at
            # equal shares of each robot's measured time per weed instead
            seams = _time_quantiles(u_all, judged.strips, robots, k)
            if tuple(round(c, 6) for c in seams) in tried:
                break  # nothing new to plan
    # Seams whose timing slack failed sit in heavy seam zones: move them by half a band at a
    # time, either way, and keep the first fleet that passes.
    for step in (0.5, -0.5, 1.0, -1.0)[: settings.repair_rounds]:
        if best is None or best.ok or k == 1:
            break
        bad = {s["seam"] - 1 for s in best.seams if not s["ok"]}
        if not bad:
            break
        moved = [c + step * band if j in bad else c for j, c in enumerate(best.strips.seams)]
        # the moved seams stay on their new side; the others rebalance around them
        pins = [
            ((max(p[0], m), p[1]) if step > 0 else (p[0], min(p[1], m))) if j in bad else p
            for j, (p, m) in enumerate(zip(pinned, moved, strict=True))
        ]
        rates = phase_rates(best.robots)
        factor = local_factors(u_all, best.strips, best.robots, rates)
        try:
            moved = clamp_seams(moved, lo, hi, width, pins)
        except ValueError:
            continue
        template = replace(best.strips, seams=tuple(moved))
        keep(attempt(balanced_seams(u_all, moved, template, rates, width, pins, factor))[0])
    # Last, local moves: the slowest robot sheds work to a neighbour across one seam; only
    # those two robots are planned again, and the move is kept when the fleet is faster.
    proposed: set[tuple[float, ...]] = set()  # includes proposals whose plan failed
    for _ in range(settings.refine_rounds if k > 1 else 0):
        if best is None:
            break
        tried = proposed | {tuple(round(c, 6) for c in f) for f in tried_seams}
        proposal = None
        for seams in shed_work(best, u_all):
            try:
                seams = clamp_seams(seams, lo, hi, width, pinned)
            except ValueError:
                continue
            if tuple(round(c, 6) for c in seams) not in tried:
                proposal = seams
                break
        if proposal is None:
            break
        proposed.add(tuple(round(c, 6) for c in proposal))
        keep(attempt(proposal)[0])
    if best is None:
        raise FleetError("; ".join(dict.fromkeys(failures)))
    best.rounds = rounds
    if starts is not None:  # back to the order the starts were given in
        by_robot = {order[j]: best.robots[j] for j in range(k)}
        best.robots = [by_robot[i] for i in range(k)]
        for i, r in enumerate(best.robots):
            r.index = i
        best.separation = _separation(best.robots, settings, fp)
    return best


def _separation(robots: list[RobotPlan], s: FleetSettings, fp: float) -> SeparationReport:
    return check_tracks([r.track() for r in robots], s.separation_m, fp)


def _judge(
    robots: list[RobotPlan], strips: Strips, problem: Problem, s: FleetSettings, fp: float
) -> FleetPlan:
    covered = set()
    lost = []
    for r in robots:
        missed = {u.weed_index for u in r.outcome.result.unreachable}
        missed |= {int(i) for i in np.flatnonzero(~_covered(r))}
        for j, g in enumerate(r.weeds.tolist()):
            if j in missed:
                lost.append(g)
            else:
                covered.add(g)
    reach = set(np.flatnonzero(problem.reachable_mask).tolist())
    lost = sorted(set(lost) | (reach - covered))
    return FleetPlan(
        robots=robots,
        strips=strips,
        separation=_separation(robots, s, fp),
        seams=_seam_checks(robots, s.timing_slack),
        lost=lost,
        settings=replace(s, footprint_radius_m=fp),
    )


def _covered(r: RobotPlan) -> np.ndarray:
    from planner.metrics import covered_mask

    return covered_mask(r.outcome.result.path.xy, r.problem)
