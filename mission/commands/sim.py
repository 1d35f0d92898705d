"""`mission sim`: the software-in-the-loop rover (MAVLink vehicle + CAN extraction tool).

This front end does the I/O: robot numbers from robot.toml (or the plan's robot block), the
frame origin and start pose from the plan (or --origin / --start-*), and the TRUE weed
positions from --weeds. Everything else is :mod:`link.sim`. See docs/sim.md.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mission.errors import InputError, MissionError, link_errors
from planner.plandoc import PlanDocument

if TYPE_CHECKING:
    from link.sim.app import SimRobot
    from planner.params import RobotParams


def add_parser(sub: argparse._SubParsersAction) -> None:
    from link.sim.app import add_arguments

    p = sub.add_parser(
        "sim",
        help="run a simulated ArduPilot rover (MAVLink) with the extraction tool (CAN)",
        description="A separate process that behaves like an ArduPilot Rover over MAVLink and "
        "hosts the simulated extraction tool on CAN, all on one simulated clock (--speedup). "
        "Prints 'READY mavlink=... [can=...]' once listening; runs until SIGTERM/SIGINT, "
        "--duration or --exit-when-done.",
    )
    p.add_argument(
        "--plan",
        help="plan.json: origin, start pose, robot block and (without --weeds) the weed positions",
    )
    p.add_argument("--robot", help="robot.toml (default: the plan's robot block, else defaults)")
    p.add_argument(
        "--weeds",
        "--truth",
        dest="weeds",
        help="TRUE weed positions: a JSON file with a 'weeds' list of "
        "{id, lat, lon} (a plan.json qualifies) or a survey CSV/GeoJSON; matched to "
        "the plan's weeds by id (default: the plan's own weeds; an area target's, a "
        "drone fix the plan sweeps, drawn from its position and sigma with --seed)",
    )
    cam = p.add_argument_group("camera (docs/sim.md)")
    cam.add_argument(
        "--camera",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="simulate the weed camera on the CAN bus (default: on when the plan has area targets)",
    )
    cam.add_argument(
        "--camera-detect",
        type=float,
        default=0.98,
        metavar="P",
        help="share of the weeds in view the camera detects on a pass (default 0.98)",
    )
    cam.add_argument(
        "--camera-noise",
        type=float,
        default=0.02,
        metavar="M",
        help="1-sigma position error of a detection per axis, metres (default 0.02)",
    )
    p.add_argument("--origin", help="LAT,LON[,ALT] of the ENU frame (default: the plan's)")
    p.add_argument("--start-lat", type=float, help="start latitude, degrees")
    p.add_argument("--start-lon", type=float, help="start longitude, degrees")
    p.add_argument(
        "--start-heading",
        type=float,
        help="start heading, degrees clockwise from north (default: the plan's)",
    )
    add_arguments(p, robot_numbers=False)
    g = p.add_argument_group("fleet (docs/sim.md, 'A fleet')")
    g.add_argument(
        "--robots",
        type=int,
        metavar="K",
        help="K rovers, one per plan of --fleet DIR, system ids 1..K, each on its own ports "
        "(port + 10 x (k - 1)); reports their closest approach",
    )
    g.add_argument("--fleet", metavar="DIR", help="the output of mission plan --robots K")
    p.set_defaults(func=run, sim_parser=p)


def _true_weeds(path: str, frame, plan_ids: list[str] | None) -> dict[int, tuple[float, float]]:
    """Weed index (the plan's list order, else the file's) -> true ENU (x, y)."""
    ids: list[str] = []
    lats: list[float] = []
    lons: list[float] = []
    p = Path(path)
    if p.suffix.lower() == ".json":
        from mission.jsonio import parse_json

        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read weeds: {exc}", file=path) from None
        doc = parse_json(text, path)  # deep nesting, huge integers: exit 2, not a traceback
        weeds = doc.get("weeds") if isinstance(doc, dict) else None
        if not isinstance(weeds, list):
            raise InputError("expected an object with a 'weeds' list", file=path, column="weeds")
        for i, w in enumerate(weeds):
            try:
                lat, lon = float(w["lat"]), float(w["lon"])
                if not (math.isfinite(lat) and math.isfinite(lon)):
                    raise ValueError("not finite")
                ids.append(str(w.get("id", i)))
                lats.append(lat)
                lons.append(lon)
            except (AttributeError, KeyError, TypeError, ValueError, OverflowError):
                raise InputError(
                    "must be an object with numeric lat and lon", file=path, column=f"weeds[{i}]"
                ) from None
    else:
        from mission.survey import read_survey

        s = read_survey(path)
        ids = [str(s.ids[i]) for i in range(len(s))]
        lats, lons = [float(v) for v in s.lat], [float(v) for v in s.lon]
    return _weeds_in_frame(ids, lats, lons, frame, plan_ids, path)


def _weeds_in_frame(
    ids: list[str],
    lats: list[float],
    lons: list[float],
    frame,
    plan_ids: list[str] | None,
    path: str,
) -> dict[int, tuple[float, float]]:
    """The weeds (id, lat, lon) in ``frame``, keyed as :func:`_true_weeds` says: one
    conversion of all of them (a field's 10^5 weeds one by one took most of the start-up)."""
    x, y, _ = frame.to_enu(np.asarray(lats, dtype=float), np.asarray(lons, dtype=float))
    pairs = list(zip(np.atleast_1d(x).tolist(), np.atleast_1d(y).tolist(), strict=True))
    xy = dict(zip(ids, pairs, strict=True))
    if plan_ids is None:
        return {i: xy[wid] for i, wid in enumerate(ids)}
    missing = [w for w in plan_ids if w not in xy]
    if len(missing) == len(plan_ids) and plan_ids:
        raise InputError(
            f"none of the plan's weed ids are in the weeds file (first: {plan_ids[0]!r})", file=path
        )
    return {i: xy[w] for i, w in enumerate(plan_ids) if w in xy}


def _area_targets(plan: PlanDocument) -> list[int]:
    """Indices of the plan's area targets (drone fixes it sweeps, planner.areas)."""
    from mission.planfile import plan_problem

    problem, _ = plan_problem(plan)
    import numpy as np

    return np.flatnonzero(problem.weeds.area_mask & problem.reachable_mask).tolist()


def draw_truth(plan: PlanDocument, areas: list[int], seed: int) -> dict[int, tuple[float, float]]:
    """A true position for each area target: its fix plus an isotropic Gaussian of its
    sigma per axis (what the survey's sigma says), seeded; a point weed's truth stays its
    fix."""
    rng = np.random.default_rng(seed)
    out = {}
    for i in areas:
        w = plan.weeds[i]
        dx, dy = rng.normal(0.0, w.sigma, 2)
        out[i] = (float(w.x + dx), float(w.y + dy))
    return out


def sim_robot(robot: RobotParams) -> SimRobot:
    """The simulator's robot from the planner's (its numbers' one home, planner/params.py):
    the car turns R x (1 - steering_reserve), its top speed is 1.5 x the fastest planned."""
    from link.sim.app import SimRobot

    return SimRobot(
        turning_radius_m=robot.vehicle_turning_radius_m,
        cruise_speed_mps=robot.v_straight_mps,
        max_speed_mps=1.5 * max(robot.v_straight_mps, robot.v_curved_mps),
        tool_width_m=robot.tool_width_m,
        tool_length_m=robot.tool_length_m,
        antenna_to_tool_m=robot.antenna_to_tool_m,
    )


def run(args: argparse.Namespace) -> int:
    from link.mavlink.heading import plan_yaw_from_heading_deg
    from link.sim.app import options_from_args, serve
    from mission.config import load_params
    from mission.geo import EnuFrame, Origin

    if args.robots is not None or args.fleet:
        from mission.commands.sim_fleet import run_fleet_sim

        if args.robots is None:
            raise InputError("--fleet needs --robots K")
        return run_fleet_sim(args)
    plan: PlanDocument | None = None
    if args.plan:
        from mission.planfile import load_plan, plan_origin

        plan = load_plan(args.plan)
    if args.robot or plan is None:
        params = load_params(args.robot)
    else:
        params = plan.robot  # checked by load_plan, errors naming the file

    if args.origin:
        origin = Origin.parse(args.origin)
    elif plan is not None:
        origin = plan_origin(plan)
    elif args.start_lat is not None and args.start_lon is not None:
        origin = Origin(args.start_lat, args.start_lon)
    else:
        raise InputError("give --plan, or --origin / --start-lat and --start-lon")
    frame = EnuFrame(origin)

    if (args.start_lat is None) != (args.start_lon is None):
        raise InputError("--start-lat and --start-lon go together")
    if args.start_lat is not None:
        x, y, _ = frame.to_enu(args.start_lat, args.start_lon)
        start_xy = (float(x), float(y))
    elif plan is not None:
        if args.origin:  # the plan's start is in the plan's frame: carry it over geodetically
            pf = EnuFrame(plan_origin(plan))
            lat, lon, _ = pf.to_geodetic(plan.start.x, plan.start.y)
            x, y, _ = frame.to_enu(lat, lon)
            start_xy = (float(x), float(y))
        else:
            start_xy = (float(plan.start.x), float(plan.start.y))
    else:
        start_xy = (0.0, 0.0)
    if args.start_heading is not None:
        start_yaw = plan_yaw_from_heading_deg(args.start_heading)
    elif plan is not None:
        start_yaw = float(plan.start.yaw)
    else:
        start_yaw = plan_yaw_from_heading_deg(0.0)

    plan_ids = [str(w.id) for w in plan.weeds] if plan is not None else None
    areas = _area_targets(plan) if plan is not None and not args.origin else []
    if args.weeds:
        truth = _true_weeds(args.weeds, frame, plan_ids)
    elif plan is not None:  # the plan's own weeds, as load_plan read and checked them
        ws = plan.weeds
        ids = [str(w.id) for w in ws]
        lats, lons = [float(w.lat) for w in ws], [float(w.lon) for w in ws]
        truth = _weeds_in_frame(ids, lats, lons, frame, plan_ids, args.plan)
        truth.update(draw_truth(plan, areas, args.seed))
    else:
        truth = {}

    try:
        o = options_from_args(args, sim_robot(params.robot))
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if args.camera or (args.camera is None and areas):
        from link.sim.camera import CameraModel

        r = params.robot
        try:
            o.camera = CameraModel(
                r.camera_width_m,
                r.camera_length_m,
                r.camera_offset_m,
                p_detect=args.camera_detect,
                noise_m=args.camera_noise,
                seed=args.seed,
            )
        except ValueError as exc:
            raise InputError(str(exc)) from None
    try:
        with link_errors():
            return serve(o, frame, start_xy, start_yaw, truth)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    except OSError as exc:
        raise MissionError(str(exc)) from None
