"""`mission validate`: check a plan file with the independent geometry validator."""

from __future__ import annotations

import argparse

from mission.errors import EXIT_FAILURE


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check a plan: continuity, spacing, curvature, heading, coverage, clearance, field",
        description="Re-check a plan file with the same validator every planner is judged by. "
        "Exits 0 when the plan is valid, 1 when it is not, 2 when the file is unreadable.",
    )
    p.add_argument("--plan", default="plan.json", help="plan file (default: ./plan.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mission.config import params_from_dict
    from mission.planfile import load_plan, plan_path, plan_problem
    from planner.validate import validate

    plan = load_plan(args.plan)
    params = params_from_dict(plan["robot"])
    problem, unreachable = plan_problem(plan)
    path = plan_path(plan)
    report = validate(path, problem, params, unreachable)
    status = "valid" if report.ok else "INVALID"
    print(
        f"{args.plan}: {status} — {len(path.poses)} path samples, {len(problem.weeds)} weeds, "
        f"{len(unreachable)} listed unreachable"
    )
    print(report.summary())
    return 0 if report.ok else EXIT_FAILURE
