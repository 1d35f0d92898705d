"""`mission plan SURVEY --robots K --out-dir DIR`: one plan per robot of a fleet, and
DIR/fleet.json (docs/fleet.md).

The survey, field and obstacles are read exactly as for one robot (mission/commands/plan.py);
this module takes over once the problem is built: the split and the plans
(:mod:`planner.fleet`), one complete plan file per robot with only its weeds, each checked
like any plan (`validate`, `upload`, `run` accept it), and the fleet's own record.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from datetime import UTC, datetime
from pathlib import Path as FsPath

import numpy as np
from shapely.geometry import Point

from mission.errors import EXIT_FAILURE, InputError
from planner.types import Pose

FLEET_FORMAT = "weed-mission-fleet"
FLEET_VERSION = 1


def add_fleet_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("fleet (docs/fleet.md)")
    g.add_argument(
        "--robots",
        type=int,
        metavar="K",
        help="plan for K robots on the field: writes DIR/robot-1.json … robot-K.json and "
        "DIR/fleet.json (needs --out-dir)",
    )
    g.add_argument(
        "--starts",
        metavar="X,Y,YAW;…",
        help="the robots' start poses, ENU metres and degrees CCW from east, ';' between "
        "robots (default: spaced along the field's south edge, or its west edge when the "
        "field is taller than wide)",
    )
    g.add_argument(
        "--separation",
        type=float,
        default=None,
        metavar="M",
        help="the least distance between two robots' antennas while they drive (default 3 m)",
    )
    g.add_argument(
        "--footprint-radius",
        type=float,
        default=None,
        metavar="M",
        help="each robot as a disk of this radius around its antenna (default: the disk "
        "holding the tool footprint of the robot configuration)",
    )
    # --out-dir DIR is shared with the battery split (mission/battery.py defines it)


def parse_starts(text: str, k: int) -> list[Pose]:
    """``X,Y,YAW;X,Y,YAW;…`` (degrees), exactly ``k`` of them."""
    items = [s.strip() for s in text.split(";")]
    if items and items[-1] == "":
        items = items[:-1]
    if len(items) != k:
        raise InputError(
            f"--starts gives {len(items)} poses for {k} robots (X,Y,YAW_DEG, ';' between robots)",
            column="--starts",
        )
    out = []
    for i, item in enumerate(items):
        parts = item.split(",")
        try:
            if len(parts) != 3:
                raise ValueError
            x, y, yaw = (float(v) for v in parts)
        except ValueError:
            raise InputError(
                f"--starts pose {i + 1} {item!r}: expected X,Y,YAW_DEG (three numbers)",
                column="--starts",
            ) from None
        if not all(math.isfinite(v) for v in (x, y, yaw)):
            raise InputError(f"--starts pose {i + 1} {item!r}: values must be finite")
        out.append(Pose(x, y, math.radians(yaw)))
    return out


def check_fleet_args(args: argparse.Namespace) -> None:
    """Usage errors before any file is read (exit 2)."""
    fleet_only = [
        ("--starts", args.starts),
        ("--separation", args.separation),
        ("--footprint-radius", args.footprint_radius),
    ]
    if args.robots is None:
        for name, value in fleet_only:
            if value is not None:
                raise InputError(f"{name} needs --robots K")
        return
    for name, value in (
        ("--plot", args.plot),
        ("--geojson", args.geojson),
        ("--write-invalid", args.write_invalid),
    ):
        if value:
            raise InputError(f"{name} is for one plan; with --robots run it on DIR/robot-k.json")
    if args.robots < 1:
        raise InputError(f"--robots must be at least 1, got {args.robots}")
    if not args.out_dir:
        raise InputError("--robots needs --out-dir DIR (one plan per robot and fleet.json)")
    if args.starts is not None:
        parse_starts(args.starts, args.robots)
    for name, value in fleet_only[1:]:
        if value is not None and not (math.isfinite(value) and value >= 0):
            raise InputError(f"{name} must be a distance >= 0, got {value:g}")
    from mission.atomic import check_output

    out = FsPath(args.out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("--out-dir is not a directory", file=str(out))
    for k in range(args.robots):
        check_output(out / f"robot-{k + 1}.json")
    check_output(out / "fleet.json")


def _check_start(pose: Pose, i: int, field, grown) -> None:
    where = f"--starts pose {i + 1} ({pose.x:.2f}, {pose.y:.2f})"
    if not field.covers(Point(pose.x, pose.y)):
        raise InputError(f"{where} lies outside the field", column="--starts")
    if grown is not None and grown.contains(Point(pose.x, pose.y)):
        raise InputError(f"{where} lies inside an obstacle grown by the safe margin")


def run_fleet(args: argparse.Namespace, problem, params, plan_inputs: dict) -> int:
    """Plan, check and write the fleet. ``plan_inputs``: what build_plan needs besides the
    outcome (origin, weed lat/lon for every survey weed, …)."""
    from mission.atomic import write_files
    from mission.certify import certify
    from mission.commands.plan import choose_acceptance_radius, with_acceptance_radius
    from mission.planfile import build_plan, dumps_plan
    from planner.fleet import FleetError, FleetSettings, plan_fleet
    from planner.fleet.plan import areas_unplanned
    from planner.obstacles.cspace import grown_obstacles

    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr))
    k = args.robots
    starts = parse_starts(args.starts, k) if args.starts else None
    if starts:
        grown = grown_obstacles(problem, params)
        for i, s in enumerate(starts):
            _check_start(s, i, problem.field, grown)
    settings = FleetSettings(
        **({"separation_m": args.separation} if args.separation is not None else {}),
        footprint_radius_m=args.footprint_radius,
    )
    areas = np.flatnonzero(problem.weeds.area_mask & problem.reachable_mask)
    problem = areas_unplanned(problem)  # listed in fleet.json as the robots' plans miss them
    if len(areas):
        shown = [problem.weeds.ids[i] for i in areas]
        print(
            f"warning: {len(shown)} weed(s) are area targets ({', '.join(shown[:5])}): a fleet "
            "plan does not sweep drone fixes yet; they are listed unreachable (plan them with "
            "one robot)",
            file=sys.stderr,
        )
    say(f"planning {len(problem.weeds)} weeds for {k} robots with the {args.planner} planner …")
    try:
        fleet = plan_fleet(
            problem, params, k, planner=args.planner, starts=starts, settings=settings
        )
    except FleetError as exc:
        raise InputError(str(exc), column="--robots") from None

    out = FsPath(args.out_dir)
    lat, lon = plan_inputs.pop("weed_lat"), plan_inputs.pop("weed_lon")
    docs, problems = [], []
    for r in fleet.robots:
        plan = build_plan(
            r.outcome, r.problem, weed_lat=lat[r.weeds], weed_lon=lon[r.weeds], **plan_inputs
        )
        radius, note = choose_acceptance_radius(plan, args.acceptance_radius)
        plan = with_acceptance_radius(plan, radius)
        cert = certify(plan)
        if not cert.ok:
            problems.append(f"robot {r.index + 1}: {cert.summary().splitlines()[0]}")
        if note:
            print(f"warning: robot {r.index + 1}: {note}", file=sys.stderr)
        docs.append(plan)
    record = fleet_record(fleet, problem, args, [d.metrics for d in docs])
    if not fleet.separation.ok:
        problems.append(f"separation: {fleet.separation.summary()}")
    if not fleet.timing_ok:
        problems.append(f"seam timing: {[s for s in fleet.seams if not s['ok']]}")
    if fleet.lost:
        ids = [problem.weeds.ids[i] for i in fleet.lost[:5]]
        problems.append(f"{len(fleet.lost)} reachable weeds no robot covers (first: {ids})")
    if problems:
        print("mission plan: the fleet failed its checks; nothing written.", file=sys.stderr)
        for line in problems:
            print(f"  {line}", file=sys.stderr)
        return EXIT_FAILURE
    outputs: list[tuple[FsPath, bytes | str]] = [
        (out / f"robot-{i + 1}.json", dumps_plan(d)) for i, d in enumerate(docs)
    ]
    outputs.append((out / "fleet.json", json.dumps(record, indent=1) + "\n"))
    write_files(outputs)
    if not args.quiet:
        print(summary_text(record, out))
    return 0


def fleet_record(fleet, problem, args: argparse.Namespace, metrics: list[dict]) -> dict:
    """The content of fleet.json (docs/fleet.md, "fleet.json")."""
    from mission import __version__

    ids = problem.weeds.ids
    axis = "x" if fleet.strips.axis == 0 else "y"
    robots = []
    for r, m in zip(fleet.robots, metrics, strict=True):
        robots.append(
            {
                "robot": r.index + 1,
                "plan": f"robot-{r.index + 1}.json",
                "strip": r.strip + 1,
                "start": {
                    "x": r.problem.start.x,
                    "y": r.problem.start.y,
                    "yaw": r.problem.start.yaw,
                },
                "field_time_s": round(float(m["field_time_s"]), 3),
                "route_length_m": round(float(m["route_length_m"]), 3),
                "phases": r.phases,
                "weeds": [ids[i] for i in r.weeds.tolist()],
            }
        )
    times = [x["field_time_s"] for x in robots]
    return {
        "format": FLEET_FORMAT,
        "version": FLEET_VERSION,
        "generator": f"weed-mission {__version__}",
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "survey": {"source": str(args.survey), "weeds": len(ids)},
        "planner": args.planner,
        "robots": len(robots),
        "makespan_s": max(times),
        "field_time_s": times,
        "split": {
            "axis": axis,
            "seams_m": [round(c, 3) for c in fleet.strips.seams],
            "band_m": fleet.strips.band_m,
            "overhang_m": fleet.strips.overhang_m,
            "rounds_makespan_s": [round(t, 3) for t in fleet.rounds],
        },
        "separation": {
            **fleet.separation.as_dict(),
            "model": "antenna tracks timed by the plan metrics' speed model, parked at the "
            "start before and at the end after (docs/fleet.md)",
        },
        "seams": fleet.seams,
        "unreachable": [{"id": u.weed_id, "reason": u.reason} for u in problem.unreachable],
        "plan": robots,
        "ok": fleet.ok,
    }


def summary_text(record: dict, out: FsPath) -> str:
    sep = record["separation"]
    closest = sep["closest"]
    lines = [
        f"fleet: {out}/fleet.json  ({record['robots']} robots, planner {record['planner']}, "
        f"strips across {record['split']['axis']})",
        f"  makespan {record['makespan_s'] / 60:.1f} min",
    ]
    for r in record["plan"]:
        lines.append(
            f"  robot {r['robot']}: {r['plan']}  weeds {len(r['weeds'])}  field time "
            f"{r['field_time_s'] / 60:.1f} min  route {r['route_length_m']:.0f} m"
        )
    if closest:
        lines.append(
            f"  closest approach {closest['distance_m']:.2f} m (robots {closest['robots']}, "
            f"t = {closest['t_s']:.0f} s) >= separation {sep['separation_m']:g} m"
        )
    return "\n".join(lines)
