"""Behavioral planner on all 24 thesis datasets, beside chapter 6 Table 2.

    .venv/bin/python benchmarks/plan_bench.py            # prints the table, updates docs/benchmarks.md
    .venv/bin/python benchmarks/plan_bench.py --sizes 250,500 --no-docs

Targets (benchmark, not tests): 100 % coverage everywhere; compute time <= 1/5 of the thesis's;
route length <= 1.15 x the thesis's for the same size and case.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mission.bench import behavioral_vs_thesis_table, machine_info, replace_section, run_bench  # noqa: E402
from mission.config import load_params  # noqa: E402
from planner.datasets import CASES, SIZES  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--cases", default=",".join(map(str, CASES)))
    ap.add_argument("--no-docs", action="store_true", help="do not update docs/benchmarks.md")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="parameter override, as for `mission plan` (implies --no-docs)",
    )
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    cases = [int(c) for c in args.cases.split(",")]
    rows = run_bench(
        ["behavioral"], [(n, c) for n in sizes for c in cases], load_params(None, args.overrides)
    )
    cmd = "python benchmarks/plan_bench.py" + (
        "" if args.sizes == ",".join(map(str, SIZES)) else f" --sizes {args.sizes}"
    )
    body = (
        "## Behavioral planner vs thesis (chapter 6, Table 2)\n\n"
        f"Command: `{cmd}` (or `make bench`)\n\nMeasured on: {machine_info()}\n\n"
        "Thesis figures in parentheses. Targets: compute ≤ 1/5 of the thesis's (ratio ≤ 0.2), route ≤ 1.15 × "
        "the thesis's, 100 % coverage. `energy` is ours from the actual geometry (straight + 4 × curved); "
        "the thesis model (route + 3 × 7.85 m × turns) is beside the thesis's figure.\n\n"
        + behavioral_vs_thesis_table(rows)
        + "\n"
    )
    print(body)
    if not args.no_docs and not args.overrides:
        replace_section(ROOT / "docs" / "benchmarks.md", "plan_bench", body)
    return 0 if all(r.valid for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
