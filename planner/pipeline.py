"""One planning run: weeds cut off from the start -> planner -> coverage repair -> clearance
(obstacles and field edge) -> reverse spurs (weeds no forward turn reaches) -> metrics ->
independent validation.

Every planner goes through this, so every plan is repaired, cleared, measured and judged the
same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import shapely

from planner.areas import add_sweeps, collapse, expand_areas, planning_view
from planner.geometry import COVER_EPS_M, within_reach
from planner.metrics import Metrics, compute_metrics
from planner.obstacles import clear_route
from planner.obstacles.components import mark_disconnected
from planner.obstacles.cspace import grown_obstacles, mark_unreachable
from planner.params import PlanParams
from planner.path import path_through
from planner.registry import get_planner
from planner.repair import repair_coverage
from planner.runout import add_run_out
from planner.spurs import add_spurs
from planner.types import Path, PlanResult, Problem, Route, Targets, Unreachable
from planner.validate import ValidationReport, turn_room, validate
from planner.waypoints import Waypoint, waypoints_from_path


@dataclass(frozen=True)
class PlanOutcome:
    result: PlanResult
    metrics: Metrics
    validation: ValidationReport | None  # None: the caller validates (run_planner's validate)
    waypoints: list[Waypoint]


def route_sample_indices(route: Route, path: Path) -> np.ndarray:
    """Index of the path sample at each route pose (the path passes through them exactly)."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(path.xy).query(route.poses[:, :2])
    return np.asarray(idx, dtype=np.intp)


def _missed(path: Path, problem: Problem, listed) -> np.ndarray:
    """Weeds that must be covered (not listed unreachable) and that the path misses."""
    skip = {u.weed_index for u in listed} | {u.weed_index for u in problem.unreachable}
    idx = np.array([i for i in range(len(problem.weeds)) if i not in skip], dtype=np.intp)
    if len(idx) == 0:
        return idx
    hit, _ = within_reach(problem.weeds.xy[idx], problem.weeds.radius[idx], path.xy)
    return idx[~hit]


def _no_turn_room(
    missed: np.ndarray, problem: Problem, params: PlanParams, spurs_tried: bool
) -> list[Unreachable]:
    """Missed weeds that no radius-R turn can reach (the validator's ``no_turn_room`` rule,
    applied with its own geometry); with spurs on, no reverse spur reached them either."""
    if len(missed) == 0:
        return []
    free = problem.field
    grown = grown_obstacles(problem, params)
    if grown is not None:
        free = free.difference(grown)
    room = turn_room(free, params.robot.turning_radius_m)
    d = (
        shapely.distance(room, shapely.points(problem.weeds.xy[missed]))
        if not room.is_empty
        else None
    )
    detail = "no circle of the turning radius in the free space comes within r_i"
    if spurs_tried:
        detail += ", and no reverse spur (straight in and back out) reaches it"
    out = []
    for k, i in enumerate(missed.tolist()):
        if d is None or d[k] > problem.weeds.radius[i] + COVER_EPS_M:
            out.append(Unreachable(i, problem.weeds.ids[i], "no_turn_room", detail))
    return out


def run_planner(
    problem: Problem, params: PlanParams, planner: str = "behavioral", *, validate_path: bool = True
) -> PlanOutcome:
    """Plan, patch any coverage gap the smoothing left, clear the path of obstacles and the
    field edge, run out straight past the end (``planner.runout``), then measure and validate.

    ``compute_time_s`` covers planning, repair, clearance, spurs and the run-out; validation is the judge,
    not the work. ``validate_path=False`` leaves the verdict to the caller (``mission plan``
    judges the path as the plan file holds it, once). Weeds the clearance step could not reach are given reverse spurs
    (``obstacles.reverse_spurs``); those still missed because no radius-R turn fits where they
    are are listed unreachable ("no_turn_room"), a reason the validator re-checks.

    A turning radius the field barely holds is not refused (a straight pass needs no turn;
    ``mission plan`` warns with :func:`~planner.problem.turn_room_warnings`). Before any
    planner runs, weeds that lie only in parts of the free space the start cannot reach (a
    wall across the field, a start ringed in by obstacles) are listed unreachable ("disconnected",
    :mod:`planner.obstacles.components`), so every planner plans the start's part only.
    """
    original = problem
    expansion = expand_areas(problem, params.robot)
    if expansion is not None:
        problem = expansion.problem  # area targets -> sweep points (planner.areas)
        if problem.obstacles is not None:  # sweep points no tool position reaches, listed
            problem = mark_unreachable(problem, params)  # before planning (as weeds are)
    plan_fn = get_planner(planner)
    t0 = time.perf_counter()
    problem = mark_disconnected(problem, params)
    if expansion is None:
        raw = plan_fn(problem, params)
    else:  # the planner plans the point weeds, the area rows follow (planner.areas)
        raw = add_sweeps(
            _plan_points(plan_fn, planning_view(expansion, problem), params, planner),
            expansion,
            problem,
            params,
        )
    route, path = raw.route, raw.path
    raw.route = raw.path = None  # type: ignore[assignment]  # not kept alive past its repair
    route, path, repaired, added = repair_coverage(route, path, problem, raw.targets, params)
    route, path, clearance = clear_route(route, path, problem, params)
    trace = {**raw.trace, "clearance": clearance}
    missed = _missed(path, problem, raw.unreachable)
    spurs_on = params.obstacles.reverse_spurs
    if spurs_on and len(missed):
        route, path, trace["spurs"] = add_spurs(route, path, problem, params, missed)
        missed = np.asarray(trace["spurs"]["failed"], dtype=np.intp)  # spurs keep the rest
    route, path, trace["run_out"] = add_run_out(route, path, problem, params)
    no_room = _no_turn_room(missed, problem, params, spurs_on)
    compute_time = time.perf_counter() - t0
    result = replace(
        raw,
        route=route,
        path=path,
        unreachable=[*raw.unreachable, *no_room],
        compute_time_s=compute_time,
        trace=trace,
        repaired_weeds=list(repaired),
        repair_length_m=float(added),
    )
    planned = replace(problem, unreachable=tuple(result.unreachable))
    if expansion is not None:
        result = collapse(result, expansion, original)
    problem = replace(original, unreachable=tuple(result.unreachable))
    metrics = compute_metrics(
        path,
        problem,
        params.robot,
        n_targets=len(result.targets),
        n_unreachable=len(result.unreachable),
        compute_time_s=compute_time,
    )
    report = validate(path, problem, params, result.unreachable) if validate_path else None
    # (the sweep points, not their area weeds, are what the legs must pass)
    waypoints = mission_waypoints(path, route, planned, params, list(planned.unreachable))
    return PlanOutcome(result=result, metrics=metrics, validation=report, waypoints=waypoints)


def _plan_points(plan_fn, problem: Problem, params: PlanParams, name: str) -> PlanResult:
    """The planner on the point weeds; a survey of area targets only starts the rows from
    the start pose."""
    if (problem.reachable_mask & (problem.weeds.radius > 0)).any():
        return plan_fn(problem, params)
    start = problem.start.as_array()[None, :]
    return PlanResult(
        planner=name,
        targets=Targets(np.zeros((0, 2)), np.zeros(0), ()),
        route=Route(start),
        path=path_through(start, params.robot.turning_radius_m),
        unreachable=list(problem.unreachable),
    )


def mission_waypoints(
    path: Path, route: Route, problem: Problem, params: PlanParams, listed: list[Unreachable]
) -> list[Waypoint]:
    """The autopilot's waypoints: through every route pose, and through both ends of the path
    piece nearest to any weed the straight legs would otherwise miss.

    The legs are chords of the path, up to 5 cm inside its arcs, so a weed the path covers at
    the edge of its radius can lie outside them; a leg along that very piece is as close to
    the weed as the path (the executed-mission check, docs/metrics.md, needs no more). The
    path, and with it every metric, is unchanged.
    """
    through = route_sample_indices(route, path)
    waypoints = waypoints_from_path(path, params.robot, through=through)
    pieces = _pieces_for_missed_weeds(waypoints, path, problem, listed)
    if len(pieces):
        through = np.unique(np.concatenate([through, pieces, pieces + 1]))
        waypoints = waypoints_from_path(path, params.robot, through=through)
    return waypoints


def _pieces_for_missed_weeds(
    waypoints: list[Waypoint], path: Path, problem: Problem, listed: list[Unreachable]
) -> np.ndarray:
    """Index of the path piece nearest to each weed the path covers but the legs miss."""
    from scipy.spatial import cKDTree

    from planner.geometry import point_segment_distance

    skip = {u.weed_index for u in listed} | {u.weed_index for u in problem.unreachable}
    idx = np.array([i for i in range(len(problem.weeds)) if i not in skip], dtype=np.intp)
    if len(idx) == 0 or len(waypoints) < 2 or len(path.xy) < 2:
        return np.zeros(0, dtype=np.intp)
    legs = np.array([(w.x, w.y) for w in waypoints], dtype=float)
    xy, radius = problem.weeds.xy[idx], problem.weeds.radius[idx]
    on_path, _ = within_reach(xy, radius, path.xy)
    on_legs, _ = within_reach(xy, radius, legs)
    need = np.flatnonzero(on_path & ~on_legs)
    if len(need) == 0:
        return np.zeros(0, dtype=np.intp)
    tree = cKDTree(path.xy)
    out = []
    last = len(path.xy) - 2
    for i in need.tolist():
        _, near = tree.query(xy[i], k=min(16, len(path.xy)))
        cand = np.unique(np.clip(np.concatenate([near - 1, near]), 0, last))
        d = point_segment_distance(
            np.repeat(xy[i : i + 1], len(cand), axis=0), path.xy[cand], path.xy[cand + 1]
        )
        out.append(int(cand[np.argmin(d)]))
    return np.asarray(out, dtype=np.intp)
