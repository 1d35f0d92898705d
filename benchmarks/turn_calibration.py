"""What does the thesis count as a turn? Fit the heading-change threshold to its own tables.

    .venv/bin/python benchmarks/turn_calibration.py                 # all 24 datasets (~1 min)
    .venv/bin/python benchmarks/turn_calibration.py --sizes 250,500
    .venv/bin/python benchmarks/turn_calibration.py --optimized       # + sensitivity (~5 min)

The thesis publishes a turn count per row but never defines a turn. Our behavioral planner
follows its algorithm, so counting the curved runs of our behavioral paths whose heading
change is at least T should give the published counts (chapter 6, Table 2) for the right T.
The thesis's lawnmower turns follow from its energy column (energy = route + 23.55 m x turns,
reference README) and give an independent check. For each T this prints the rms and mean
of log(ours / thesis) over the rows. ``planner.metrics.THESIS_TURN_MIN_DEG`` is the T with
the smallest behavioral rms; ``energy_thesis`` and ``field_time_thesis_s`` count those turns.
Only the thesis's tables and our behavioral and lawnmower paths enter the fit.

``--optimized`` also plans each dataset with ``optimized`` and prints, for each T, on how many
rows its thesis-model energy (route + 23.55 m per turn of >= T) meets the issue's target of
0.8 x the thesis's graph-search energy: how much the verdict hangs on the threshold.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.config import load_params  # noqa: E402
from mission.reference import behavioral_table, comparison_table  # noqa: E402
from planner.datasets import CASES, SIZES, thesis_problem  # noqa: E402
from planner.metrics import THESIS_TURN_MIN_DEG, run_turns  # noqa: E402
from planner.pipeline import run_planner  # noqa: E402

THRESHOLDS_DEG = (15, 30, 45, 60, 75, 90, 105, 115, 120, 125, 135, 150, 165, 180)


def run_headings(outcome, turning_radius_m: float) -> np.ndarray:
    """|heading change| (degrees) of every curved run of a planned path, as the metrics see it."""
    return np.degrees(run_turns(outcome.result.path, turning_radius_m))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--cases", default=",".join(map(str, CASES)))
    ap.add_argument(
        "--optimized", action="store_true", help="also check the optimized E_thesis target per T"
    )
    args = ap.parse_args()
    params = load_params(None, None)
    R = params.robot.turning_radius_m
    per_turn = (params.robot.curved_energy_factor - 1.0) * params.robot.thesis_turn_curve_m
    beh_ref, cmp_ref = behavioral_table(), comparison_table()["lawnmower"]
    graph_ref = comparison_table()["graph_search"]
    rows, optimized = [], []
    for n in (int(v) for v in args.sizes.split(",")):
        for case in (int(v) for v in args.cases.split(",")):
            problem = thesis_problem(n, case, params)
            lm = cmp_ref[(n, case)]
            rows.append(
                (
                    n,
                    case,
                    run_headings(run_planner(problem, params, "behavioral"), R),
                    beh_ref[(n, case)].turns,
                    run_headings(run_planner(problem, params, "lawnmower"), R),
                    (lm.energy - lm.route_m) / per_turn,
                )
            )
            if args.optimized:
                out = run_planner(problem, params, "optimized")
                target = 0.8 * graph_ref[(n, case)].energy
                optimized.append((out.metrics.route_length_m, run_headings(out, R), target))
            print(f"planned {n}/{case}", file=sys.stderr, flush=True)

    def log_errors(col: int, ref: int, t: float) -> np.ndarray:
        return np.array([np.log(max(int(np.sum(r[col] >= t - 1e-9)), 1) / r[ref]) for r in rows])

    print("| T (deg) | behavioral rms | behavioral mean | lawnmower rms | lawnmower mean |")
    print("|---|---|---|---|---|")
    for t in THRESHOLDS_DEG:
        b, lm = log_errors(2, 3, t), log_errors(4, 5, t)
        print(
            f"| {t} | {np.sqrt(np.mean(b**2)):.2f} | {b.mean():+.2f} "
            f"| {np.sqrt(np.mean(lm**2)):.2f} | {lm.mean():+.2f} |"
        )
    t = THESIS_TURN_MIN_DEG
    print(
        f"\nPer row at T = {t:g} deg (THESIS_TURN_MIN_DEG), ours vs the thesis; >= 15 deg in brackets:\n"
    )
    print("| points | case | behavioral | thesis | lawnmower | thesis (from energy) |")
    print("|---|---|---|---|---|---|")
    for n, case, bh, bref, lh, lref in rows:
        print(
            f"| {n} | {case} | {int(np.sum(bh >= t - 1e-9))} ({int(np.sum(bh >= 15 - 1e-9))}) "
            f"| {bref} | {int(np.sum(lh >= t - 1e-9))} ({int(np.sum(lh >= 15 - 1e-9))}) | {lref:.0f} |"
        )
    if optimized:
        print("\n`optimized`, thesis-model energy target (<= 0.8 x thesis graph search) per T:\n")
        print("| T (deg) | rows met | largest energy / target |")
        print("|---|---|---|")
        for t in THRESHOLDS_DEG:
            ratio = [
                (route + per_turn * np.sum(h >= t - 1e-9)) / target
                for route, h, target in optimized
            ]
            print(f"| {t} | {sum(r <= 1.0 for r in ratio)}/{len(ratio)} | {max(ratio):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
