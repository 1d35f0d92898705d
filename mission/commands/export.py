"""`mission export --format qgc|waypoints|geojson|gpkg|kml|poses -o FILE`: the plan for other
tools."""

from __future__ import annotations

import argparse

from mission.atomic import atomic_open, write_files
from mission.mission_items import DEFAULT_FENCE_MARGIN_M, read_plan

# mission.gisexport.GIS_FORMATS, named here so that building the command line does not import
# pyogrio (GDAL) for every command; tests/test_export_gis.py checks the two agree.
GIS_FORMATS = ("gpkg", "kml")


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="export the plan as QGC .plan, .waypoints, GeoJSON, GeoPackage, KML or the "
        "sampled path as CSV",
        description="qgc: QGroundControl .plan (mission, geoFence, plannedHomePosition); "
        "waypoints: QGC WPL 110 for QGC, Mission Planner, MAVProxy; "
        "geojson: path, waypoints, weeds, field and obstacles; "
        "gpkg: a GeoPackage for QGIS, kml: for Google Earth, each with the layers field, "
        "obstacles, path, waypoints, weeds and unreachable (with the reason), in EPSG:4326; "
        "poses: the sampled path as CSV x,y,yaw in the plan frame (samples <= 0.10 m apart, "
        "docs/plan-format.md).",
    )
    p.add_argument("--plan", default="plan.json", help="plan file (default ./plan.json)")
    p.add_argument(
        "--format", required=True, choices=("qgc", "waypoints", "geojson", *GIS_FORMATS, "poses")
    )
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
    if args.format == "poses":
        from mission.posesexport import write_poses_csv

        with atomic_open(args.output, "w", encoding="ascii", newline="") as fh:
            rows = write_poses_csv(plan.path.poses, fh)
        print(f"wrote {args.output} (poses: {rows} samples)")
        return 0
    options = (
        {"firmware": args.firmware, "fence_margin_m": args.fence_margin}
        if args.format == "qgc"
        else {}
    )
    if args.format in GIS_FORMATS:
        from mission.gisexport import render_gis

        content: str | bytes = render_gis(plan, args.format)
    else:
        from mission.exports import render

        content = render(plan, args.format, **options)
    write_files([(args.output, content)])
    print(f"wrote {args.output} ({args.format})")
    return 0
