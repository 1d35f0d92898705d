"""Optimized planner vs the thesis's graph search and our own ``graph``, on the thesis datasets;
and on 10 ha fields of 10 000 - 200 000 clustered weeds against our ``behavioral``.

    .venv/bin/python benchmarks/optimized_bench.py                      # all 24 datasets
    .venv/bin/python benchmarks/optimized_bench.py --sizes 250,500 --cases 1,2
    .venv/bin/python benchmarks/optimized_bench.py --sizes 4000 --cases 1 \
        --set optimized.corridor_backbone_widths_m=[]           # a variant, as `mission plan --set`
    .venv/bin/python benchmarks/optimized_bench.py --field 20000,100000   # 316 m x 316 m fields

Thesis datasets, targets of issue 18 per dataset: route <= 0.7 x the thesis's graph-search
route (2000/1, a published typo: our graph's), compute <= 0.5 x the thesis's behavioral
compute time; beside them the thesis-model energy / the thesis's graph-search energy, our
actual-geometry energy and turns / our graph's on the same data (the earlier targets: <= 0.8),
100 % coverage. Compute is the pipeline's wall time (planner, repair, clearance, metrics);
CPU time (this process and the planner's worker processes) is printed beside it because the
machine may be shared.

Fields (``--field``): the thesis's case 4 (20 % uniform, 80 % in 10 Gaussian clusters) scaled
from 120 m to 316 m (10 ha), start (158, 1) at 120 deg; target: optimized route <= 0.5 x
behavioral route. Planner compute only (``plan``), wall and CPU.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from shapely.geometry import box

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.config import load_params  # noqa: E402
from mission.errors import InputError  # noqa: E402
from mission.reference import behavioral_table, comparison_table  # noqa: E402
from mission.workers import fork_map  # noqa: E402
from planner import registry as planners  # noqa: E402
from planner.datasets import (  # noqa: E402
    CASES,
    CLUSTERS,
    FIELD_SIZE_M,
    SIZES,
    UNIFORM_SHARE,
    thesis_problem,
)
from planner.optimized import set_parallel_map  # noqa: E402
from planner.params import PlanParams  # noqa: E402
from planner.pipeline import run_planner  # noqa: E402
from planner.problem import make_problem  # noqa: E402
from planner.types import Pose  # noqa: E402

HEADER = (
    "| points | case | route m | ÷ thesis graph (≤ 0.7) | E_thesis ÷ thesis graph "
    "| energy ÷ our graph | turns ÷ our graph | coverage | valid "
    "| compute s | ÷ thesis behavioral (≤ 0.5) | cpu s | cpu ÷ thesis behavioral |"
)
FIELD_HEADER = (
    "| weeds | builder | tour targets | route m | behavioral route m | ÷ behavioral (≤ 0.5) "
    "| compute s | cpu s | behavioral compute s |"
)
FIELD_M = 316.0  # 10 ha


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (the planner tours its
    finalists in worker processes)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def row(n: int, case: int, params: PlanParams, thesis_graph, thesis_beh) -> tuple[str, bool]:
    problem = thesis_problem(n, case, params)
    graph = run_planner(problem, params, "graph").metrics
    cpu0 = _cpu()
    out = run_planner(problem, params, "optimized")
    cpu = _cpu() - cpu0
    m = out.metrics
    tg = thesis_graph[(n, case)]
    route_ref = tg.route_m if tg.route_m is not None else graph.route_length_m
    r_route = m.route_length_m / route_ref
    r_eth = m.energy_thesis / tg.energy
    r_e = m.energy / graph.energy
    r_turns = m.turns / max(graph.turns, 1)
    beh = thesis_beh[(n, case)].compute_s
    ok = out.validation.ok and m.coverage == 1.0
    text = (
        f"| {n} | {case} | {m.route_length_m:.0f} | {r_route:.2f} | {r_eth:.2f} "
        f"| {r_e:.2f} | {r_turns:.2f} | {100 * m.coverage:.1f} % "
        f"| {'yes' if out.validation.ok else 'NO'} | {m.compute_time_s:.2f} "
        f"| {m.compute_time_s / beh:.2f} | {cpu:.2f} | {cpu / beh:.2f} |"
    )
    return text, ok


def field_problem(n: int, params: PlanParams):
    """n weeds on a 316 m square: the thesis's case 4 clusters scaled to it (seed n)."""
    k = FIELD_M / FIELD_SIZE_M
    clusters = tuple((x * k, y * k, s * k) for x, y, s in CLUSTERS[4])
    rng = np.random.default_rng(n)
    xy = np.zeros((0, 2))
    n_uniform = int(round(UNIFORM_SHARE * n))
    parts = [rng.random((n_uniform, 2)) * FIELD_M]
    per = (n - n_uniform) // len(clusters)
    for i, (mx, my, sigma) in enumerate(clusters):
        want = per + (1 if i < (n - n_uniform) - per * len(clusters) else 0)
        got = np.zeros((0, 2))
        while len(got) < want:  # redraw the points that fall outside the field
            p = np.array([mx, my]) + sigma * rng.standard_normal((want - len(got), 2))
            got = np.vstack([got, p[np.all((p >= 0.0) & (p <= FIELD_M), axis=1)]])
        parts.append(got)
    xy = np.round(np.vstack(parts), 6)
    margin = params.field.headland_margin_m
    return make_problem(
        [str(i + 1) for i in range(n)],
        xy,
        None,
        box(-margin, -margin, FIELD_M + margin, FIELD_M + margin),
        Pose(FIELD_M / 2, 1.0, math.radians(120.0)),
        params.robot,
    )


def field_row(n: int, params: PlanParams) -> str:
    problem = field_problem(n, params)
    cpu0, t0 = _cpu(), time.perf_counter()
    res = planners.get_planner("optimized")(problem, params)
    wall, cpu = time.perf_counter() - t0, _cpu() - cpu0
    ours = _length(res.path.poses)
    # the optimized figures first (stderr), in case the behavioral plan does not finish
    print(f"{n} weeds: optimized {ours:.0f} m, {wall:.1f} s wall, {cpu:.1f} s cpu", file=sys.stderr)
    beh = planners.get_planner("behavioral")(problem, params)
    theirs = _length(beh.path.poses)
    return (
        f"| {n} | {res.trace.get('builder')} | {res.trace.get('tour_targets', '–')} "
        f"| {ours:.0f} | {theirs:.0f} | {ours / theirs:.2f} | {wall:.1f} | {cpu:.1f} "
        f"| {beh.compute_time_s:.1f} |"
    )


def _length(poses: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T)))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--cases", default=",".join(map(str, CASES)))
    ap.add_argument("--field", help="weed counts of 316 m x 316 m fields, e.g. 20000,100000")
    ap.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="override a parameter for every planner of the run (repeatable)",
    )
    args = ap.parse_args()
    set_parallel_map(fork_map)  # as `mission plan` does: finalists' tours in worker processes
    try:
        params = load_params(None, args.set)
    except InputError as exc:
        print(f"optimized_bench: {exc}", file=sys.stderr)
        return 2
    if args.set:
        print("with " + ", ".join(args.set))
    if args.field:
        print(FIELD_HEADER)
        print("|---" * 9 + "|")
        for n in (int(x) for x in args.field.split(",")):
            print(field_row(n, params), flush=True)
        return 0
    thesis_graph = comparison_table()["graph_search"]
    thesis_beh = behavioral_table()
    print(HEADER)
    print("|---" * 13 + "|")
    all_ok = True
    for n in (int(s) for s in args.sizes.split(",")):
        for case in (int(c) for c in args.cases.split(",")):
            text, ok = row(n, case, params, thesis_graph, thesis_beh)
            all_ok &= ok
            print(text, flush=True)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
