"""`mission validate`: check a plan file with the independent geometry validator."""

from __future__ import annotations

import argparse
import sys

from mission.errors import EXIT_FAILURE


def add_parser(sub: argparse._SubParsersAction) -> None:
    from planner.legs import DEFAULT_ACCEPTANCE_RADIUS_M

    p = sub.add_parser(
        "validate",
        help="check a plan: its path, the mission as the autopilot gets it, the file's agreement",
        description="Re-check a plan file: the path with the validator every planner is judged "
        "by, the MAVLink mission as uploaded (straight legs between the waypoints as sent, "
        "corners cut within the acceptance radius), and that the file's lat/lon and x, y agree "
        "(docs/metrics.md). `mission upload` and `mission run` run the same check. "
        "Exits 0 when the plan is valid, 1 when it is not, 2 when the file is unreadable.",
    )
    p.add_argument("--plan", default="plan.json", help="plan file (default: ./plan.json)")
    p.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="judge the mission items as built for this autopilot (default ardupilot)",
    )
    p.add_argument(
        "--acceptance-radius",
        type=float,
        default=None,
        metavar="M",
        help="the vehicle's waypoint acceptance radius (WP_RADIUS / NAV_ACC_RAD) assumed for "
        "corner cutting, m (default: the plan's, as `mission plan` certified it; "
        f"{DEFAULT_ACCEPTANCE_RADIUS_M:g} for older plans)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mission.certify import certify
    from mission.commands.upload import check_acceptance_radius
    from mission.planfile import load_plan

    check_acceptance_radius(args)
    plan = load_plan(args.plan)
    cert = certify(
        plan, ardupilot=args.autopilot == "ardupilot", acceptance_radius_m=args.acceptance_radius
    )
    for w in cert.warnings:
        print(f"warning: {args.plan}: {w}", file=sys.stderr)
    status = "valid" if cert.ok else "INVALID"
    print(
        f"{args.plan}: {status} — {len(plan.path.poses)} path samples, "
        f"{len(plan.weeds)} weeds, {len(plan.unreachable)} listed unreachable, "
        f"{len(plan.waypoints)} waypoints"
    )
    print(cert.summary())
    return 0 if cert.ok else EXIT_FAILURE
