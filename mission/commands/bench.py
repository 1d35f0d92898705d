"""`mission bench`: planners on the thesis datasets, as a Markdown table with ratios."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mission.errors import EXIT_FAILURE, InputError
from planner.registry import PLANNERS

COMPARISON_NOTES = """Ratios: `route / thesis` and `energy_thesis / thesis` compare with the thesis's chapter 9
Table 1 row for the same size and case (graph → its graph search, lawnmower → its lawnmower,
behavioral → its behavioral, optimized → its graph search; 2000/case 1 graph-search route is a
typo and shows —); `/ our graph` and `/ our behavioral` compare with our own planners on the same
data in the same run. `energy` is from the actual geometry (straight + 4 × curved);
`energy_thesis` is the thesis's model (route + 3 × 7.85 m × turns) with our measured turns of
≥ 120° (the thesis's turns: that threshold reproduces its published counts on our behavioral
paths, docs/metrics.md); `turns` and `turns / our graph` count every bend of ≥ 15°."""


def _int_list(text: str, name: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{name} expects comma-separated integers, got {text!r}") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="run planners on the thesis datasets and print a Markdown comparison table",
        description="Runs the chosen planners on the regenerated thesis datasets (docs/datasets.md) and "
        "prints route, straight/curved, turns, field time, energy, compute time and coverage, with ratios "
        "to the thesis's published rows and to our own graph and behavioral planners in the same run.",
    )
    p.add_argument(
        "--planners",
        default="behavioral,graph,lawnmower,optimized",
        help="comma-separated planners (default: all)",
    )
    p.add_argument(
        "--sizes",
        default="250,500,2000,4000,6000,10000",
        help="dataset sizes (default: all six; empty for none)",
    )
    p.add_argument("--cases", default="1,2,3,4", help="distribution cases (default: 1,2,3,4)")
    p.add_argument(
        "--obstacle-sets",
        default="",
        help="also the obstacle sets, e.g. 1,2,3,4,5 (docs/datasets.md; compared with chapter 7 Table 2)",
    )
    p.add_argument("--robot", help="parameters TOML (default: configs/robot.toml values)")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE"
    )
    p.add_argument(
        "--plots", metavar="DIR", help="write bar/line plots of each metric against dataset size"
    )
    p.add_argument(
        "-o", "--output", metavar="FILE.md", help="also write the table to this Markdown file"
    )
    p.add_argument(
        "--docs",
        metavar="FILE.md",
        help="replace this run's section (<!-- BEGIN bench -->) in a Markdown file, e.g. docs/benchmarks.md",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mission.atomic import atomic_write_text
    from mission.bench import BenchCase, comparison_table, machine_info, run_bench
    from mission.config import load_params
    from planner.datasets import CASES, SIZES

    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    for p in planners:
        if p not in PLANNERS:
            raise InputError(
                f"unknown planner {p!r}; choose from {', '.join(PLANNERS)}", column="--planners"
            )
    sizes = _int_list(args.sizes, "--sizes")
    cases = _int_list(args.cases, "--cases")
    for n in sizes:
        if n not in SIZES:
            raise InputError(
                f"no thesis dataset of {n} points (sizes: {', '.join(map(str, SIZES))})",
                column="--sizes",
            )
    for c in cases:
        if c not in CASES:
            raise InputError(f"no case {c} (cases: {', '.join(map(str, CASES))})", column="--cases")
    obstacle_sets = _int_list(args.obstacle_sets, "--obstacle-sets")
    for k in obstacle_sets:
        if k not in range(1, 6):
            raise InputError(f"no obstacle set {k} (sets: 1-5)", column="--obstacle-sets")
    params = load_params(args.robot, args.overrides)
    datasets = [BenchCase("thesis", n, c) for n in sizes for c in cases]
    datasets += [BenchCase("obstacles", 2000, k) for k in obstacle_sets]
    rows = run_bench(planners, datasets, params, progress=not args.no_progress)
    command = (
        "mission bench " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["bench"] else "mission bench"
    )
    text = f"Measured on: {machine_info()}\n\nCommand: `{command}`\n\n{comparison_table(rows)}\n"
    print(text)
    if args.output:
        atomic_write_text(args.output, text)
    if args.docs:
        from mission.bench import replace_section

        replace_section(
            Path(args.docs),
            "bench",
            "## Planner comparison (`mission bench`)\n\n" + COMPARISON_NOTES + "\n\n" + text,
        )
    if args.plots:
        from mission.bench_plots import write_bench_plots

        for f in write_bench_plots(rows, Path(args.plots)):
            print(f"plot: {f}", file=sys.stderr)
    return 0 if all(r.valid for r in rows) else EXIT_FAILURE
