"""`optimized`'s turn penalty on surveys that are not benchmark rows: a held-out check.

    .venv/bin/python benchmarks/penalty_sweep.py                  # penalties 1,3,6 (~1 min)
    .venv/bin/python benchmarks/penalty_sweep.py --penalties 1,2,4

``optimized.turn_penalty_m`` shapes the search on small surveys (energy + a price per bend).
Choosing it on the thesis datasets alone would tune it to the rows it is judged on, so this
plans 12 random surveys (81-325 weeds, uniform or 1-4 Gaussian clusters plus 20 % uniform,
40-80 m fields, fixed seeds) with each penalty and prints energy, field time and route per
survey and in total. Every plan must validate.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from shapely.geometry import box

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from planner.params import PlanParams  # noqa: E402
from planner.pipeline import run_planner  # noqa: E402
from planner.problem import make_problem  # noqa: E402
from planner.types import Pose, Problem  # noqa: E402

N_SURVEYS = 12


def survey(seed: int, params: PlanParams) -> tuple[Problem, str]:
    """A random small survey; the same seed gives the same survey."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(80, 400))
    size = float(rng.choice([40, 60, 80]))
    k = int(rng.integers(0, 5))
    if k == 0:
        xy = rng.uniform(2, size - 2, (n, 2))
    else:
        centres = rng.uniform(8, size - 8, (k, 2))
        label = rng.integers(0, k, n)
        xy = np.clip(centres[label] + rng.normal(0, rng.uniform(2, 6), (n, 2)), 1, size - 1)
        m = n // 5
        xy[:m] = rng.uniform(1, size - 1, (m, 2))
    field = box(-6, -6, size + 6, size + 6)
    start = Pose(size / 2, -5, np.pi / 2)
    problem = make_problem([f"w{i}" for i in range(n)], xy, None, field, start, params.robot)
    return problem, f"{n} weeds, {size:.0f} m, {'uniform' if k == 0 else f'{k} clusters'}"


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--penalties", default="1,3,6", help="comma-separated turn penalties, m")
    args = ap.parse_args()
    try:
        penalties = [float(v) for v in args.penalties.split(",")]
    except ValueError:
        print(
            f"penalty_sweep: --penalties expects numbers, got {args.penalties!r}", file=sys.stderr
        )
        return 2
    base = PlanParams()
    totals = {p: np.zeros(3) for p in penalties}
    print("| survey | " + " | ".join(f"{p:g} m: energy / field time s" for p in penalties) + " |")
    print("|---" * (len(penalties) + 1) + "|")
    for seed in range(N_SURVEYS):
        problem, name = survey(seed, base)
        cells = []
        for p in penalties:
            params = replace(base, optimized=replace(base.optimized, turn_penalty_m=p))
            out = run_planner(problem, params, "optimized")
            if not out.validation.ok:
                print(f"penalty_sweep: invalid plan: {out.validation.summary()}", file=sys.stderr)
                return 1
            m = out.metrics
            totals[p] += [m.energy, m.field_time_s, m.route_length_m]
            cells.append(f"{m.energy:.0f} / {m.field_time_s:.0f}")
        print(f"| {seed}: {name} | " + " | ".join(cells) + " |", flush=True)
    print()
    for p, (energy, field_time, route) in totals.items():
        print(
            f"penalty {p:g} m: energy {energy:.0f}, field time {field_time:.0f} s, route {route:.0f} m"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
