"""`mission plan SURVEY`: a drivable coverage path from a GNSS weed survey."""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from shapely.geometry import Point, Polygon

from mission.errors import EXIT_FAILURE, InputError
from planner.plandoc import AutopilotSettings, PlanDocument, PlanVerdict
from planner.registry import DEFAULT_PLANNER, PLANNERS
from planner.types import Pose

if TYPE_CHECKING:
    from mission.certify import SentMission
    from planner.validate import ValidationReport


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="plan a coverage path from a weed survey",
        description="Plan a drivable coverage path that brings the tool over every reachable weed. "
        "Writes plan.json (see docs/plan-format.md).",
    )
    p.add_argument(
        "survey",
        help="weed survey: CSV (lat/lon, x/y or easting/northing), GeoJSON points, or points "
        "in a Shapefile (.shp, zipped .zip), GeoPackage (.gpkg) or KML/KMZ in any CRS "
        "(docs/survey-format.md)",
    )
    p.add_argument(
        "-o", "--output", default="plan.json", help="plan file to write (default: ./plan.json)"
    )
    p.add_argument(
        "--planner",
        default=DEFAULT_PLANNER,
        choices=sorted(PLANNERS),
        help=f"planning strategy (default: {DEFAULT_PLANNER}); see docs/planners.md",
    )
    p.add_argument(
        "--origin",
        help="local frame origin LAT,LON[,ALT], e.g. --origin -37.81,144.96 (default: south-west "
        "corner of the weeds; without ALT, the weeds' median height when the survey has "
        "heights, else 0)",
    )
    p.add_argument(
        "--far-origin",
        action="store_true",
        help="plan although weeds lie more than 20 km from the origin (up to 200 km; the "
        "frame's metres are then slightly off ground metres, docs/geometry.md)",
    )
    p.add_argument(
        "--crs",
        help="CRS of easting/northing columns, e.g. EPSG:32633 (a GIS survey's own CRS is used; "
        "--crs only for one without, e.g. a Shapefile without .prj)",
    )
    p.add_argument(
        "--layer",
        metavar="NAME",
        help="the survey's layer in a GIS file with several (GeoPackage, KML folders)",
    )
    p.add_argument(
        "--id-field",
        metavar="NAME",
        help="GIS survey attribute holding the weed id (default: 'id', else 1, 2, …)",
    )
    p.add_argument(
        "--sigma-field",
        metavar="NAME",
        help="GIS survey attribute holding the 1-sigma uncertainty in m (default: 'sigma', "
        "'h_acc' or 'accuracy', else 0)",
    )
    p.add_argument(
        "--field",
        help="field boundary: GeoJSON Polygon (WGS84), or one polygon in a Shapefile, "
        "GeoPackage or KML/KMZ; default: weeds' bounding box + headland",
    )
    p.add_argument("--field-layer", metavar="NAME", help="the field's layer in a GIS file")
    p.add_argument(
        "--obstacles",
        help="keep-out zones: GeoJSON (Polygon/MultiPolygon features, WGS84), or polygons in a "
        "Shapefile, GeoPackage or KML/KMZ",
    )
    p.add_argument("--obstacles-layer", metavar="NAME", help="the obstacles' layer in a GIS file")
    p.add_argument(
        "--start",
        help="start pose X,Y,YAW_DEG in ENU metres, yaw CCW from east, e.g. --start -5,3,-90 "
        "(default: middle of the field's south edge, heading north)",
    )
    p.add_argument(
        "--robot", help="robot/planner parameters TOML (default: configs/robot.toml values)"
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one parameter, e.g. --set robot.turning_radius_m=2.5 (repeatable)",
    )
    p.add_argument(
        "--acceptance-radius",
        type=float,
        default=None,
        metavar="M",
        help="the vehicle's waypoint acceptance radius (ArduPilot WP_RADIUS, PX4 NAV_ACC_RAD) "
        "the plan is certified for and stored with (validate/upload/run default to it); "
        "default: 0.25 m, or the largest radius below it whose corner cuts fit the tracking "
        "margin (a warning says so)",
    )
    p.add_argument("--plot", metavar="PNG", help="also draw the plan to this PNG")
    p.add_argument(
        "--geojson",
        metavar="FILE",
        help="also write the plan as GeoJSON (path, weeds, field, obstacles)",
    )
    p.add_argument(
        "--write-invalid",
        action="store_true",
        help="when the plan fails validation, still write it (and its plot) beside the "
        "outputs as *.invalid.json / *.invalid.png for inspection; exit status stays 1",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    p.add_argument(
        "--timings",
        action="store_true",
        help="print the wall and CPU time of each stage (read, plan, build, check, write) "
        "to stderr",
    )
    from mission.battery import add_arguments as add_battery_arguments
    from mission.commands.plan_fleet import add_fleet_arguments

    add_battery_arguments(p)  # --max-run-min, --depot, --out-dir (mission/battery.py)
    add_fleet_arguments(p)  # --robots K (with --out-dir DIR): a fleet (docs/fleet.md)
    p.set_defaults(func=run)


def parse_start(text: str) -> Pose:
    parts = text.split(",")
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, yaw_deg = (float(v) for v in parts)
    except ValueError:
        raise InputError(f"--start expects X,Y,YAW_DEG (three numbers), got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, y, yaw_deg)):
        raise InputError(f"--start values must be finite, got {text!r}")
    return Pose(x, y, math.radians(yaw_deg))


def default_start(field: Polygon, turning_radius: float) -> Pose:
    """Middle of the field's south edge, one turning radius inside, heading north.

    Inside the field even for odd shapes: the point of the field shrunk by R nearest to
    the middle of the bounding box's south side.
    """
    minx, miny, maxx, _ = field.bounds
    wanted = Point((minx + maxx) / 2.0, miny)
    inner = field.buffer(-turning_radius)
    region = inner if not inner.is_empty else field
    from shapely.ops import nearest_points

    p = nearest_points(region, wanted)[0]
    return Pose(float(p.x), float(p.y), math.pi / 2.0)


def run(args: argparse.Namespace) -> int:
    from mission.commands.upload import check_acceptance_radius
    from mission.config import load_params, params_to_dict
    from mission.fieldio import check_weeds_in_field, default_field, read_field, read_obstacles
    from mission.geo import FRAME_RADIUS_M, EnuFrame, Origin, check_extent, origin_distances
    from mission.planfile import build_plan
    from mission.stopwatch import NoStopwatch, Stopwatch
    from mission.survey import read_survey
    from planner.pipeline import run_planner
    from planner.problem import make_problem, turn_room_warnings

    watch = Stopwatch() if getattr(args, "timings", False) else NoStopwatch()
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    check_acceptance_radius(args)
    from mission.atomic import check_output
    from mission.battery import check_arguments as check_battery_arguments
    from mission.commands.plan_fleet import check_fleet_args

    check_fleet_args(args)  # a fleet writes DIR/robot-k.json and DIR/fleet.json instead
    split = check_battery_arguments(args)  # runs that fit a battery: DIR/part-*.json
    several = split or args.robots is not None
    for target in () if several else (args.output, args.plot, args.geojson):
        if target:
            check_output(target)  # before minutes of planning, not after
    for option, value, needs in (
        ("--field-layer", args.field_layer, args.field),
        ("--obstacles-layer", args.obstacles_layer, args.obstacles),
    ):
        if value is not None and not needs:
            raise InputError(f"{option} needs {option.removesuffix('-layer')} FILE")
    params = load_params(args.robot, args.overrides)
    origin = Origin.parse(args.origin) if args.origin else None
    no_alt = origin is not None and len(str(args.origin).split(",")) == 2
    survey = read_survey(
        args.survey,
        origin=origin,
        crs=args.crs,
        origin_alt_from_weeds=no_alt,
        layer=args.layer,
        id_field=args.id_field,
        sigma_field=args.sigma_field,
    )
    frame = EnuFrame(survey.origin)
    warnings: list[str] = []
    for w in check_extent(
        survey.origin,
        survey.lat,
        survey.lon,
        survey.ids,
        allow_far=args.far_origin,
        source=str(args.survey),
    ):
        warnings.append(w)
        print(f"warning: {args.survey}: {w}", file=sys.stderr)  # even with -q: it matters
    far = bool(
        args.far_origin
        and len(survey.ids)
        and origin_distances(survey.origin, survey.lat, survey.lon).max() > FRAME_RADIUS_M
    )

    if args.field:
        field_notes: list[str] = []
        field = read_field(args.field, frame, field_notes, layer=args.field_layer)
        check_weeds_in_field(survey, field, args.field)
        warnings.extend(field_notes)
        for w in field_notes:
            say(f"warning: {args.field}: {w}")
    else:
        field = default_field(survey.xy, params.field.headland_margin_m)
    what_field = f"the field of {args.field}" if args.field else "the default field"
    for w in turn_room_warnings(field, params):
        warnings.append(f"{w} ({what_field})")
        say(f"warning: {w} ({what_field})")
    obstacles = None
    obstacle_names: tuple[str, ...] = ()
    obstacle_polygons: tuple = ()
    if args.obstacles:
        obs = read_obstacles(args.obstacles, frame, field, layer=args.obstacles_layer)
        obstacles, obstacle_names, obstacle_polygons = obs.geometry, obs.names, obs.polygons
        warnings.extend(obs.warnings)
        for w in obs.warnings:
            say(f"warning: {args.obstacles}: {w}")

    start = (
        parse_start(args.start)
        if args.start
        else default_start(field, params.robot.turning_radius_m)
    )
    what = (
        "start pose" if args.start else "the default start pose (middle of the field's south edge)"
    )
    hint = "" if args.start else "; pass --start X,Y,YAW_DEG"
    if not field.covers(Point(start.x, start.y)):
        raise InputError(
            f"{what} ({start.x:.2f}, {start.y:.2f}) lies outside the field{hint}",
            column="--start" if args.start else None,
        )
    if obstacles is not None:
        from planner.obstacles.cspace import grow

        grown = grow(obstacles, params.obstacles.safe_margin_m)
        if grown.contains(Point(start.x, start.y)):
            raise InputError(
                f"{what} ({start.x:.2f}, {start.y:.2f}) lies inside an obstacle grown by the "
                f"{params.obstacles.safe_margin_m:g} m safe margin{hint}",
                column="--start" if args.start else None,
            )

    problem = make_problem(
        survey.ids, survey.xy, survey.sigma, field, start, params.robot, obstacles
    )
    if obstacles is not None:
        from planner.obstacles import mark_unreachable

        problem = mark_unreachable(problem, params)

    if split:  # the depot and --max-run-min, before minutes of planning
        from mission.battery import check_before_planning

        check_before_planning(args, problem, params)
    # what every plan document of this survey carries (one plan, a fleet's, a battery's parts)
    doc_args = dict(
        origin=survey.origin,
        params_dict=params_to_dict(params),
        survey_source=str(args.survey),
        obstacle_polygons=obstacle_polygons,
        obstacle_names=obstacle_names,
        warnings=warnings,
        far_origin=far,
    )
    if args.robots is not None:  # a fleet: the split, one plan per robot, fleet.json
        from mission.commands.plan_fleet import run_fleet

        inputs = dict(doc_args, weed_lat=survey.lat, weed_lon=survey.lon)
        return run_fleet(args, problem, params, inputs)

    say(f"planning {len(survey.ids)} weeds from {args.survey} with the {args.planner} planner …")
    watch.lap("read")  # the survey, field and obstacles, and the problem built from them
    if args.planner == "optimized":  # its independent final tours run in worker processes
        from mission.workers import fork_map
        from planner.optimized import set_parallel_map

        set_parallel_map(fork_map)
    # The path is judged once, below, as the plan file holds it (certify).
    outcome = run_planner(problem, params, args.planner, validate_path=False)
    watch.lap("plan")  # planner, repair, clearance, spurs, run-out, metrics, validation, waypoints
    from planner.geometry import clear_polyline_cache

    clear_polyline_cache()  # the planner's path index: the plan's path is judged from the file
    plan = build_plan(outcome, problem, weed_lat=survey.lat, weed_lon=survey.lon, **doc_args)
    if not split:
        outcome = None  # only the battery split reads it again: the plan document has it all
    watch.lap("build")
    # The check `validate`, `upload` and `run` make (the path, the mission as sent, the
    # file's own agreement): a plan written here is one they accept. The mission items do
    # not depend on the acceptance radius: built once for both.
    from mission.certify import certify, decode_mission
    from mission.mission_items import plan_mission_items

    # decoded at once: the item list (10^5 MissionItem objects) is not kept through the check
    sent = decode_mission(plan_mission_items(plan, ardupilot=True), ardupilot=True)
    radius, note = choose_acceptance_radius(plan, args.acceptance_radius, sent)
    plan = with_acceptance_radius(plan, radius)
    cert = certify(plan, sent=sent)
    report = cert.path
    plan = with_verdict(plan, report)
    clear_polyline_cache()  # the index of the plan's path, several times its coordinates
    watch.lap("certify")
    if not report.ok or not cert.ok:
        if args.write_invalid:
            from mission.atomic import write_files
            from mission.planfile import dumps_plan

            bad = FsPath(args.output).with_suffix(".invalid.json")
            rejected: list[tuple[FsPath, bytes | str]] = [(bad, dumps_plan(plan))]
            if args.plot:
                from mission.plot import render_plan

                title = f"INVALID: {cert.summary().splitlines()[0][:90]}"
                rejected.append(
                    (FsPath(args.plot).with_suffix(".invalid.png"), render_plan(plan, title=title))
                )
            write_files(rejected)
            where = f"the rejected plan is in {bad}"
        else:
            where = "nothing written (--write-invalid keeps the rejected plan for inspection)"
        print(
            f"mission plan: the plan failed validation; {where}.\n{cert.summary()}",
            file=sys.stderr,
        )
        if note and not cert.executed.ok:
            print(f"  {note}", file=sys.stderr)
        return EXIT_FAILURE
    if note:
        print(f"warning: {note}", file=sys.stderr)  # even with -q: the vehicle must match
    if split:  # runs that fit a battery: the parts and their index instead of one plan
        from mission.battery import write_parts

        def part_doc(part_outcome, part_problem, weeds):
            return build_plan(
                part_outcome,
                part_problem,
                weed_lat=survey.lat[weeds],
                weed_lon=survey.lon[weeds],
                **doc_args,
            )

        return write_parts(args, problem, params, outcome, plan, part_doc)

    # Render every output, then write them all or none (mission.atomic.write_files).
    from mission.atomic import write_files
    from mission.planfile import dumps_plan

    outputs: list[tuple[str, bytes | str]] = [(args.output, dumps_plan(plan))]
    if args.plot:
        from mission.plot import render_plan

        outputs.append((args.plot, render_plan(plan)))
    if args.geojson:
        from mission.exports import render

        outputs.append((args.geojson, render(plan, "geojson")))
    write_files(outputs)
    watch.lap("write")
    watch.report()
    if not args.quiet:
        print_summary(plan, FsPath(args.output), args)
    return 0


def choose_acceptance_radius(
    plan: PlanDocument, requested: float | None, sent: SentMission | None = None
) -> tuple[float, str]:
    """The acceptance radius to certify and store the plan with, and a note for the user.

    ``--acceptance-radius`` is taken as given. Otherwise the default (0.25 m), lowered to the
    largest radius whose corner cuts fit the tracking margin (a small ``tracking_margin_m``
    is allowed; the plan is then valid for a vehicle set to that radius). When the wire's
    rounding alone exceeds the margin no radius helps, and the note says so.
    """
    from mission.certify import fit_acceptance_radius, wire_rounding_m
    from planner.legs import DEFAULT_ACCEPTANCE_RADIUS_M

    fitted = fit_acceptance_radius(plan, sent=sent)
    margin = plan.robot.robot.tracking_margin_m
    if fitted is None:
        q = wire_rounding_m([float(w.lat) for w in plan.waypoints])
        note = (
            f"robot.tracking_margin_m {margin:g} m is less than the {q * 1000:.1f} mm the "
            "wire's 1e-7 degree rounding can move a waypoint, which the check charges to it: "
            f"no acceptance radius makes the mission as sent valid; raise it to >= {q:.3f} m"
        )
        return (DEFAULT_ACCEPTANCE_RADIUS_M if requested is None else requested), note
    if requested is not None:
        if requested > fitted:
            return requested, (
                f"--acceptance-radius {requested:g} m cuts corners deeper than the "
                f"{margin:g} m tracking margin allows; {fitted:g} m or less would"
            )
        return requested, ""
    if fitted < DEFAULT_ACCEPTANCE_RADIUS_M:
        return fitted, (
            f"acceptance radius lowered to {fitted:g} m (from {DEFAULT_ACCEPTANCE_RADIUS_M:g}) "
            f"so that corner cuts fit robot.tracking_margin_m {margin:g} m; set the vehicle's "
            "WP_RADIUS / NAV_ACC_RAD to it or less (stored in the plan as "
            "autopilot.acceptance_radius_m)"
        )
    return DEFAULT_ACCEPTANCE_RADIUS_M, ""


def with_verdict(plan: PlanDocument, report: ValidationReport) -> PlanDocument:
    """The plan with the path validator's verdict on its own path (``validation``)."""
    return replace(
        plan,
        validation=PlanVerdict(
            ok=report.ok,
            violations=len(report.violations),
            min_clearance_m=report.min_clearance_m,
            summary=report.summary(),
        ),
        omitted=plan.omitted - {"validation"},
    )


def with_acceptance_radius(plan: PlanDocument, radius: float) -> PlanDocument:
    """The plan with ``autopilot.acceptance_radius_m`` (written after ``start``,
    docs/plan-format.md)."""
    return replace(
        plan,
        autopilot=AutopilotSettings(acceptance_radius_m=radius),
        omitted=plan.omitted - {"autopilot"},
    )


def print_summary(plan: PlanDocument, output: FsPath, args: argparse.Namespace) -> None:
    m = plan.metrics
    lines = [
        f"plan: {output}  (planner {plan.planner}, origin {plan.origin.lat:.7f}, {plan.origin.lon:.7f})",
        f"  weeds {m['weeds']}  targets {m['targets']}  unreachable {m['unreachable']}  "
        f"coverage {100 * m['coverage']:.2f} %",
        f"  route {m['route_length_m']:.1f} m  (straight {m['straight_length_m']:.1f} m, "
        f"curved {m['curved_length_m']:.1f} m)  turns {m['turns']}",
        f"  field time {m['field_time_s'] / 60:.1f} min  energy {m['energy']:.0f}  "
        f"compute {m['compute_time_s']:.2f} s  waypoints {len(plan.waypoints)}",
    ]
    if m.get("cusps"):
        lines.append(
            f"  reverse spurs: {m['cusps'] // 2} ({m['reverse_length_m']:.1f} m backwards, "
            f"{m['cusps']} stops; needs an autopilot that reverses in missions: ArduPilot Rover)"
        )
    if m.get("repaired_weeds"):
        lines.append(f"  repaired {len(m['repaired_weeds'])} weeds (+{m['repair_length_m']:.1f} m)")
    for u in plan.unreachable[:5]:
        lines.append(f"  unreachable {u.id}: {u.reason} {u.detail}")
    if len(plan.unreachable) > 5:
        lines.append(f"  … and {len(plan.unreachable) - 5} more unreachable (see plan.json)")
    if args.plot:
        lines.append(f"  plot: {args.plot}")
    if args.geojson:
        lines.append(f"  geojson: {args.geojson}")
    print("\n".join(lines))
