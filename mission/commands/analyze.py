"""`mission analyze`: how well a run followed its plan, and which weeds were removed."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mission.errors import InputError
from planner.plandoc import PlanDocument


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze",
        help="analyse run logs: path following (cross-track, ATE, RPE, heading) and weed outcomes",
        description="Read one or more run logs (MCAP, as `mission run` writes them) and measure "
        "the driven trajectory against the planned path and what happened to every weed. "
        "The log carries its plan; --plan overrides it. Several logs give a comparison table "
        "and one result for the mission over all of them (weeds matched by id: a resumed run, "
        "battery parts, several robots). "
        "Definitions: docs/analysis.md. Exit 2 for a file that is not a readable run log.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="run log(s), .mcap")
    p.add_argument("--plan", help="plan file to analyse against instead of the one in the log")
    p.add_argument(
        "--truth",
        help="TRUE weed positions (as mission sim --truth takes them), matched by id: the "
        "camera's refinement error for area targets",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help='print JSON (one object, or {"runs": [...]} for several logs; both with '
        '"mission", the result over all of them)',
    )
    p.add_argument(
        "--report", metavar="DIR", help="write a Markdown report with PNG plots into DIR"
    )
    p.add_argument(
        "--smooth",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="RTS-smooth the GNSS fixes before measuring (default: on)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from replay.analysis import analyze, json_ready
    from replay.chain import chain_result
    from replay.logformat import RunLogError, read_run_log
    from replay.report import comparison_table, mission_text, render_report, summary_text

    plan = None
    if args.plan:
        from mission.planfile import load_plan

        plan = load_plan(args.plan)
    analyses, logs = [], []
    for name in args.logs:
        try:
            log = read_run_log(name, require_plan=plan is None)
            if plan is None and log.plan is not None:
                from mission.planfile import check_plan_document
                from replay.logformat import TOPIC_PLAN_JSON

                # The logged copy is as untrusted as any plan.json: the same checks.
                check_plan_document(log.plan, f"{name} ({TOPIC_PLAN_JSON})")
            if plan is not None and log.plan is not None and not _same_plan(plan, log.plan):
                log.warnings.append(
                    f"{args.plan} is not the plan this run logged; analysing against it as asked"
                )
            truth = None
            if args.truth:
                truth = _truth(args.truth, plan, log)
            a = analyze(log, plan, smooth=args.smooth, truth=truth)
            if args.plan:
                a.summary["plan_source"] = str(args.plan)
            analyses.append(a)
            if log.plan is None and plan is not None:
                log.plan = plan.to_dict()  # (the chain reads each log's own plan)
            logs.append(log)
        except RunLogError as exc:
            raise InputError(str(exc).removeprefix(f"{name}: "), file=name) from None

    for a in analyses:
        for w in a.summary["warnings"]:
            print(f"mission analyze: warning: {w}", file=sys.stderr)

    mission = json_ready(chain_result(logs))
    # a chain: several logs, or one run with a resumed or revisit pass
    chained = len(logs) > 1 or any(
        len(log.passes) > 1 or log.metadata.get("continues") for log in logs
    )
    if args.json:
        out = [json_ready(a.summary) for a in analyses]
        doc = {**out[0], "mission": mission} if len(out) == 1 else {"runs": out}
        if len(out) > 1:
            doc["mission"] = mission
        print(json.dumps(doc, indent=2))
    else:
        print("\n\n".join(summary_text(a) for a in analyses))
        if len(analyses) > 1:
            print()
            print(comparison_table([a.summary for a in analyses]))
        if chained:
            print()
            print(mission_text(mission))

    if args.report:
        from mission.atomic import write_files

        out_dir = Path(args.report)
        files = render_report(
            analyses, mission=mission if chained and any(len(g.passes) for g in logs) else None
        )
        write_files([(out_dir / fname, data) for fname, data in files.items()])
        if not args.json:
            print(f"report written to {out_dir / 'report.md'}")
    return 0


def _same_plan(a: PlanDocument, logged: dict) -> bool:
    """Same path and same weeds: enough to tell a different plan from the logged one (the
    log's copy compared as the log holds it, which may be any JSON object)."""
    return a.path.to_dict() == logged.get("path") and [w.id for w in a.weeds] == [
        w.get("id") for w in logged.get("weeds", [])
    ]


def _truth(path: str, plan, log) -> dict[int, tuple[float, float]]:
    """True positions by plan index, in the plan's frame (mission sim's reader)."""
    from mission.commands.sim import _true_weeds
    from mission.geo import EnuFrame
    from mission.planfile import plan_origin
    from planner.plandoc import PlanDocument

    doc = plan if plan is not None else PlanDocument.from_dict(log.plan)
    ids = [str(w.id) for w in doc.weeds]
    return _true_weeds(path, EnuFrame(plan_origin(doc)), ids)
