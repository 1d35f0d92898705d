"""`mission export --format qgc|waypoints|geojson -o FILE`: the plan for other tools."""

from __future__ import annotations

import argparse

from mission.atomic import atomic_write_text
from mission.exports import render
from mission.mission_items import DEFAULT_FENCE_MARGIN_M, read_plan


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="export the plan as QGC .plan, .waypoints or GeoJSON",
        description="qgc: QGroundControl .plan (mission, geoFence, plannedHomePosition); "
        "waypoints: QGC WPL 110 for QGC, Mission Planner, MAVProxy; "
        "geojson: path, waypoints, weeds, field and obstacles.",
    )
    p.add_argument("--plan", default="plan.json", help="plan file (default ./plan.json)")
    p.add_argument("--format", required=True, choices=("qgc", "waypoints", "geojson"))
    p.add_argument("-o", "--output", required=True, metavar="FILE")
    p.add_argument(
        "--firmware",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="firmware type written into a .plan (default ardupilot)",
    )
    p.add_argument(
        "--fence-margin",
        type=float,
        default=DEFAULT_FENCE_MARGIN_M,
        metavar="M",
        help="fence margin for the .plan geoFence, m",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    plan = read_plan(args.plan)
    options = (
        {"firmware": args.firmware, "fence_margin_m": args.fence_margin}
        if args.format == "qgc"
        else {}
    )
    atomic_write_text(args.output, render(plan, args.format, **options))
    print(f"wrote {args.output} ({args.format})")
    return 0
