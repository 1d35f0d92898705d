"""Optimized planner vs the thesis's graph search and our own ``graph``, on the thesis datasets.

    .venv/bin/python benchmarks/optimized_bench.py                      # all 24 datasets
    .venv/bin/python benchmarks/optimized_bench.py --sizes 250,500 --cases 1,2
    .venv/bin/python benchmarks/optimized_bench.py --sizes 4000 --cases 1 \
        --set optimized.corridor_backbone_widths_m=[]           # a variant, as `mission plan --set`

Targets (issue "optimized"), per dataset: route <= 0.80 x thesis graph-search route (2000/1,
a published typo: 0.80 x our graph); thesis-model energy <= 0.80 x thesis graph-search energy;
actual-geometry energy and turns <= 0.80 x our graph on the same data; 100 % coverage; compute
time <= the thesis's behavioral compute time. Each row prints the ratio to its target (<= 1
meets it); CPU time is printed beside wall time because the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.config import load_params  # noqa: E402
from mission.errors import InputError  # noqa: E402
from mission.reference import behavioral_table, comparison_table  # noqa: E402
from planner.datasets import CASES, SIZES, thesis_problem  # noqa: E402
from planner.params import PlanParams  # noqa: E402
from planner.pipeline import run_planner  # noqa: E402

HEADER = (
    "| points | case | route m (÷target) | E_thesis (÷target) | energy (÷0.8 graph) "
    "| turns (÷0.8 graph) | coverage | valid | compute s (÷thesis) | cpu s |"
)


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
    r_route = m.route_length_m / (0.8 * route_ref)
    r_eth = m.energy_thesis / (0.8 * tg.energy)
    r_e = m.energy / (0.8 * graph.energy)
    r_turns = m.turns / (0.8 * max(graph.turns, 1))
    r_time = m.compute_time_s / thesis_beh[(n, case)].compute_s
    ok = out.validation.ok and m.coverage == 1.0
    text = (
        f"| {n} | {case} | {m.route_length_m:.0f} ({r_route:.2f}) | {m.energy_thesis:.0f} "
        f"({r_eth:.2f}) | {m.energy:.0f} ({r_e:.2f}) | {m.turns} ({r_turns:.2f}) "
        f"| {100 * m.coverage:.1f} % | {'yes' if out.validation.ok else 'NO'} "
        f"| {m.compute_time_s:.2f} ({r_time:.2f}) | {cpu:.2f} |"
    )
    return text, ok


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--cases", default=",".join(map(str, CASES)))
    ap.add_argument(
        "--set",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="override a parameter for every planner of the run (repeatable)",
    )
    args = ap.parse_args()
    try:
        params = load_params(None, args.set)
    except InputError as exc:
        print(f"optimized_bench: {exc}", file=sys.stderr)
        return 2
    if args.set:
        print("with " + ", ".join(args.set))
    thesis_graph = comparison_table()["graph_search"]
    thesis_beh = behavioral_table()
    print(HEADER)
    print("|---" * 10 + "|")
    all_ok = True
    for n in (int(s) for s in args.sizes.split(",")):
        for case in (int(c) for c in args.cases.split(",")):
            text, ok = row(n, case, params, thesis_graph, thesis_beh)
            all_ok &= ok
            print(text, flush=True)
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
