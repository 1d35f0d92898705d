"""Planners on the five obstacle sets (thesis chapter 7), beside chapter 7 Table 2.

    .venv/bin/python benchmarks/obstacle_bench.py              # prints the table, updates docs/benchmarks.md
    .venv/bin/python benchmarks/obstacle_bench.py --sets 1,2 --no-docs

Each run is planner.pipeline.run_planner: plan -> coverage repair -> clear_route (final-path
clearance and field containment) -> metrics -> independent validation. Compute time covers
planning, repair and clear_route. Variants:

* ``behavioral``: the behavioral planner as it is, made admissible by clear_route only;
* ``behavioral+alg7-11``: the thesis's obstacle variant (planner.behavioral.thesis: Algorithm 10
  on every straight move, Algorithm 11 for the tail), then clear_route.

Targets (benchmark, not tests): zero clearance violations and 100 % coverage of the reachable
weeds on every set; compute time <= 1/10 of the thesis's (set 4: <= 9.4 s).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.bench import machine_info, replace_section  # noqa: E402
from mission.reference import obstacles_table  # noqa: E402
from planner.datasets import obstacle_problem  # noqa: E402
from planner.params import PlanParams  # noqa: E402
from planner.pipeline import run_planner  # noqa: E402

VARIANTS = {  # label -> registry name
    "behavioral": "behavioral",
    "behavioral+alg7-11": "behavioral-thesis",
}


def run_one(set_id: int, variant: str, params: PlanParams) -> dict:
    problem = obstacle_problem(set_id, params)
    c0 = time.process_time()
    outcome = run_planner(problem, params, VARIANTS[variant])
    cpu = time.process_time() - c0
    report = outcome.validation
    counts = report.counts()
    reasons = [u.reason for u in outcome.result.unreachable]
    trace = outcome.result.trace
    return {
        "set": set_id,
        "variant": variant,
        "metrics": outcome.metrics.as_dict(),
        "cpu_s": cpu,  # includes validation, which compute_time_s does not
        "valid": report.ok,
        "violations": "" if report.ok else report.summary().splitlines()[0],
        "clearance_violations": counts.get("clearance", 0),
        "field_violations": counts.get("outside_field", 0),
        "min_clearance_m": report.min_clearance_m,
        "inside": reasons.count("inside_obstacle"),
        "outside": reasons.count("outside_field"),
        "no_room": reasons.count("no_turn_room"),
        "uncovered": len(report.uncovered),
        "replanned": sum(trace.get("clearance", {}).get("pieces", {}).values()),
    }


def table(rows: list[dict]) -> str:
    ref = obstacles_table()
    head = (
        "| set | variant | compute s (thesis) | ratio | CPU s | route m (thesis) | turns ≥15° | turns ≥120° (thesis) "
        "| field time s (thesis) | energy (thesis model vs thesis) | coverage | min clearance m "
        "| clearance viol. | unreachable (in obstacle / outside field / no turn room) | pieces replanned "
        "| valid | targets met |"
    )
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for r in rows:
        t = ref[r["set"]]
        m = r["metrics"]
        ratio = m["compute_time_s"] / t.compute_s
        met = [
            "compute ✓" if ratio <= 0.1 else "compute ✗",
            "clearance ✓" if r["clearance_violations"] == 0 else "clearance ✗",
            "coverage ✓" if m["coverage"] >= 1.0 else "coverage ✗",
        ]
        clr = "—" if r["min_clearance_m"] is None else f"{r['min_clearance_m']:.3f}"
        lines.append(
            f"| {r['set']} | {r['variant']} | {m['compute_time_s']:.2f} ({t.compute_s:.2f}) "
            f"| {ratio:.3f} | {r['cpu_s']:.2f} | {m['route_length_m']:.0f} ({t.route_m:.0f}) "
            f"| {m['turns']} | {m['turns_thesis']} ({t.turns}) "
            f"| {m['field_time_s']:.0f} ({t.field_time_s:.0f}) "
            f"| {m['energy']:.0f} ({m['energy_thesis']:.0f} vs {t.energy:.0f}) "
            f"| {100 * m['coverage']:.2f} % | {clr} | {r['clearance_violations']} "
            f"| {r['inside'] + r['outside'] + r['no_room']} ({r['inside']} / {r['outside']} / {r['no_room']}) "
            f"| {r['replanned']} "
            f"| {'yes' if r['valid'] else 'NO: ' + r['violations']} | {', '.join(met)} |"
        )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sets", default="1,2,3,4,5")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    args = ap.parse_args()
    sets = [int(s) for s in args.sets.split(",")]
    variants = args.variants.split(",")
    params = PlanParams()
    load0 = os.getloadavg()[0]
    rows = []
    for v in variants:
        for s in sets:
            rows.append(run_one(s, v, params))
            print(
                f"set {s} {v}: {rows[-1]['metrics']['compute_time_s']:.2f} s, "
                f"valid {rows[-1]['valid']}",
                file=sys.stderr,
            )
    cmd = "python benchmarks/obstacle_bench.py"
    if args.sets != "1,2,3,4,5":
        cmd += f" --sets {args.sets}"
    if args.variants != ",".join(VARIANTS):
        cmd += f" --variants {args.variants}"
    body = (
        "## Obstacle sets vs thesis (chapter 7, Table 2)\n\n"
        f"Command: `{cmd}`\n\nMeasured on: {machine_info()}; load average "
        f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end (wall-clock compute "
        "times grow with it; the CPU column is this process's own time)\n\n"
        "2000 clustered weeds, area [-2, 0]-[90, 120] m, start (60, 1) at 45°, safe margin 1.4 m. "
        "Thesis figures in parentheses. Each run: planner -> coverage repair -> `clear_route` "
        "(see docs/obstacles.md) -> metrics -> validation; compute time covers all three steps. "
        "`behavioral` is the behavioral planner unchanged, made admissible by `clear_route`; "
        "`behavioral+alg7-11` adds the thesis's Algorithm 10 on every straight move and "
        "Algorithm 11 for the tail. Coverage is of the reachable weeds; min clearance is the "
        "validator's distance from the sampled path to the raw obstacles. Targets: zero clearance "
        "violations, 100 % coverage, compute ≤ 1/10 of the thesis's (ratio ≤ 0.1).\n\n"
        + table(rows)
        + "\n"
    )
    print(body)
    if not args.no_docs:
        replace_section(ROOT / "docs" / "benchmarks.md", "obstacle_bench", body)
    return 0 if all(r["valid"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
