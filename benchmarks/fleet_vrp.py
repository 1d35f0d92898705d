"""Fleet split by min-max vehicle routing (PyVRP, MIT), a comparison for the strips (issue 19).

The reachable weeds are pooled into square cells (a cell: its weeds' centroid, a service time
of its weed count x the single robot's field time per weed); K vehicles start at the fleet's
own starts and need not return (zero cost back to the depot); travel is the straight distance
at ``v_straight_mps``. Min-max by bisection on the vehicles' shift duration: the least shift
for which PyVRP finds a feasible solution in its time limit. Each vehicle's cells give its
robot's weeds, planned by the same planner on the whole field from its start (no phases: a
VRP split has no seams), then the makespan and the separation check (planner.fleet) of the
timed plans. Needs ``pip install pyvrp`` (not a dependency of the package).

    python benchmarks/fleet_vrp.py [--cases 4] [--robots 4] [--cell 6] [--limit 10] [--weeds 10000]
"""

from __future__ import annotations

import argparse
import math
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu() -> float:
    me = resource.getrusage(resource.RUSAGE_SELF)
    return me.ru_utime + me.ru_stime


def _cells(xy: np.ndarray, cell_m: float) -> tuple[np.ndarray, list[np.ndarray]]:
    keys = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.ravel()
    members = [np.flatnonzero(inv == c) for c in range(inv.max() + 1)]
    return np.array([xy[m].mean(axis=0) for m in members]), members


def _solve(starts, centres, service, v, shift, limit_s, seed=1):
    from pyvrp import Model
    from pyvrp.stop import MaxRuntime

    m = Model()
    locs = [m.add_location(float(s.x), float(s.y)) for s in starts]
    locs += [m.add_location(float(x), float(y)) for x, y in centres]
    depots = [m.add_depot(loc) for loc in locs[: len(starts)]]
    for loc, d in zip(locs[len(starts) :], service, strict=True):
        m.add_client(loc, service_duration=int(d))
    for d in depots:
        m.add_vehicle_type(1, start_depot=d, end_depot=d, shift_duration=int(shift))
    xy = np.array([*(np.array([s.x, s.y]) for s in starts), *centres])
    dist = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) / v
    nd = len(depots)
    for i, a in enumerate(locs):
        for j, b in enumerate(locs):
            if i != j:
                t = 0 if j < nd else int(round(dist[i, j]))  # open routes: back for free
                m.add_edge(a, b, distance=t, duration=t)
    res = m.solve(stop=MaxRuntime(limit_s), seed=seed, display=False)
    sol = res.best
    if not sol.is_feasible():
        return None
    out = [[] for _ in starts]
    for r in sol.routes():
        out[r.vehicle_type()] = [a.idx for a in r.schedule() if a.is_client()]
    return out


def vrp_fleet(problem, params, starts, planner: str, t1: float, cell_m: float, limit_s: float):
    from planner.fleet.plan import _subset
    from planner.fleet.separation import Track, antenna_xy, check_tracks, footprint_radius
    from planner.fleet.timing import sample_times
    from planner.pipeline import run_planner
    from planner.types import Problem

    reach = np.flatnonzero(problem.reachable_mask)
    centres, members = _cells(problem.weeds.xy[reach], cell_m)
    per_weed = t1 / len(reach)
    service = np.array([len(m) * per_weed for m in members])
    k = len(starts)
    v = params.robot.v_straight_mps
    lo, hi = service.sum() / k, 2.0 * service.sum() / k
    best = None
    for _ in range(7):  # bisection on the shift
        mid = 0.5 * (lo + hi)
        routes = _solve(starts, centres, service, v, mid, limit_s)
        if routes is None:
            lo = mid
        else:
            hi, best = mid, routes
    if best is None:
        raise SystemExit("no feasible VRP split")
    robots = []
    for j, cells in enumerate(best):
        idx = reach[np.concatenate([members[c] for c in cells])] if cells else reach[:0]
        sub = Problem(_subset(problem.weeds, idx), problem.field, starts[j], problem.obstacles)
        out = run_planner(sub, params, planner)
        robots.append(out)
    tracks = [
        Track(
            sample_times(o.result.path, params.robot),
            antenna_xy(o.result.path.poses, params.robot.antenna_to_tool_m),
        )
        for o in robots
    ]
    sep = check_tracks(tracks, 3.0, footprint_radius(params.robot))
    return hi, robots, sep


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="behavioral")
    ap.add_argument("--cases", default="4")
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--cell", type=float, default=6.0)
    ap.add_argument("--weeds", type=int, default=10_000)
    ap.add_argument("--limit", type=float, default=10.0, help="PyVRP seconds per solve")
    args = ap.parse_args()
    from planner.datasets import thesis_problem
    from planner.fleet.plan import default_starts
    from planner.fleet.strips import Strips, band_width, choose_axis, quantile_seams
    from planner.params import PlanParams
    from planner.pipeline import run_planner

    params = PlanParams()
    print(
        "| case | K | cells | VRP shift h | makespan h | × single | robots' field time h "
        "| closest approach m | separation 3 m | CPU s | wall s |\n"
        "|---:|---:|---:|---:|---:|---:|---|---:|---|---:|---:|"
    )
    for case in (int(c) for c in args.cases.split(",")):
        problem = thesis_problem(args.weeds, case, params)
        t1 = run_planner(problem, params, args.planner).metrics.field_time_s
        axis = choose_axis(problem.field)
        minx, miny, maxx, maxy = problem.field.bounds
        lo, hi = (minx, maxx) if axis == 0 else (miny, maxy)
        seams = quantile_seams(problem.weeds.xy[:, axis], np.ones(len(problem.weeds)), args.robots)
        band = band_width(3.0, 0.5, params.robot.turning_radius_m)
        strips = Strips(axis, lo, hi, tuple(seams), band, params.robot.turning_radius_m)
        starts = default_starts(problem, strips, params.robot.turning_radius_m)
        c0, w0 = _cpu(), time.perf_counter()
        shift, robots, sep = vrp_fleet(
            problem, params, starts, args.planner, t1, args.cell, args.limit
        )
        cpu, wall = _cpu() - c0, time.perf_counter() - w0
        times = [o.metrics.field_time_s for o in robots]
        ms = max(times)
        ncells = len(_cells(problem.weeds.xy[problem.reachable_mask], args.cell)[1])
        d = sep.closest.distance_m if sep.closest else math.inf
        print(
            f"| {case} | {args.robots} | {ncells} | {shift / 3600:.2f} | {ms / 3600:.2f} | "
            f"**{ms / t1:.3f}** | {', '.join(f'{t / 3600:.2f}' for t in times)} | {d:.2f} | "
            f"{'ok' if sep.ok else 'FAILS'} | {cpu:.0f} | {wall:.0f} |",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
