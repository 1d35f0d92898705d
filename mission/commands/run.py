"""`mission run [CONNECTION]`: drive plan.json's mission and trigger the tool at every weed.

The companion computer's loop (docs/run.md): upload and verify the mission (in segments if
the vehicle holds fewer items), arm, start, follow the telemetry, estimate the tool's
position, trigger the tool over CAN as each planned weed comes under it, log everything to
an MCAP file, and print a summary. Ctrl-C (or SIGTERM) puts the vehicle in HOLD and closes
the log cleanly.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys

from mission.errors import InputError, MissionError
from planner.plandoc import PlanDocument

DEFAULT_CONNECTION = "udpout:127.0.0.1:14550"  # `mission sim`'s default listening port


def add_parser(subparsers) -> None:
    from mission.commands.upload import add_certify_arguments, add_link_arguments

    p = subparsers.add_parser(
        "run",
        help="drive the mission, trigger the tool, log the run",
        description=__doc__.splitlines()[0],
    )
    add_link_arguments(p)
    for action in p._actions:  # CONNECTION is optional here: the simulator's default port
        if action.dest == "connection":
            action.nargs, action.default = "?", DEFAULT_CONNECTION
            action.help = f"{action.help} (default {DEFAULT_CONNECTION})"
    p.add_argument("--plan", default="plan.json", help="plan file (default ./plan.json)")
    p.add_argument(
        "--can",
        required=True,
        metavar="SPEC",
        help="the tool's CAN bus: socketcan:can0, slcan:socket://HOST:PORT, "
        "slcan:/dev/ttyACM0, virtual:NAME",
    )
    p.add_argument(
        "--log",
        default="run.mcap",
        metavar="FILE",
        help="run log (MCAP; never overwritten; default ./run.mcap)",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--force",
        action="store_true",
        help="drive the plan even if it fails validation (logged in the MCAP and the summary)",
    )
    add_certify_arguments(p)
    r = p.add_argument_group("interrupted missions (docs/run.md)")
    r.add_argument(
        "--resume",
        action="append",
        default=[],
        metavar="LOG",
        help="continue the mission of these earlier run logs (repeatable; a log cut by a "
        "crash is read up to its cut): weeds they report extracted are done, the rest is "
        "planned from the vehicle's pose and driven",
    )
    r.add_argument(
        "--revisit",
        type=int,
        default=1,
        metavar="N",
        help="clean-up passes at the end for the weeds not reported extracted, each planned "
        "from where the rover stopped (default 1; 0: none)",
    )
    g = p.add_argument_group("loop")
    g.add_argument(
        "--capacity",
        type=int,
        metavar="N",
        help="mission items the vehicle holds (default: ask it by uploading)",
    )
    g.add_argument("--no-verify", action="store_true", help="do not read uploads back")
    g.add_argument(
        "--extraction-time",
        type=float,
        default=0.2,
        metavar="S",
        help="how long the tool works on one weed, s (0.2)",
    )
    g.add_argument(
        "--stale-after",
        type=float,
        default=0.5,
        metavar="S",
        help="pause triggering when the last GNSS fix is older than this, s (0.5)",
    )
    g.add_argument(
        "--ack-timeout",
        type=float,
        default=0.05,
        metavar="S",
        help="first re-send timeout for a trigger, s; adapted to the measured round trip (0.05)",
    )
    g.add_argument("--max-resends", type=int, default=2, help="re-sends per trigger (2)")
    g.add_argument(
        "--latency",
        type=float,
        default=0.0,
        metavar="S",
        help="extra delay to compensate, e.g. the GNSS fix latency, s (0)",
    )
    g.add_argument(
        "--margin",
        type=float,
        default=0.03,
        metavar="M",
        help="clearance kept from the tool footprint's front and back edge, m",
    )
    g.add_argument(
        "--immediate-tool",
        action="store_true",
        help="the tool acts on receipt (it cannot measure its travel): trigger each weed at "
        "the moment it is under the tool (default: ahead of it, with the distance to go)",
    )
    g.add_argument(
        "--weed-speed",
        type=float,
        default=0.6,
        metavar="MPS",
        help="pass weeds at most this fast (MAV_CMD_DO_CHANGE_SPEED), m/s; 0 = the plan's "
        "speed throughout (0.6)",
    )
    g.add_argument(
        "--max-time",
        type=float,
        metavar="S",
        help="give up (HOLD) after this long on the vehicle clock "
        "(default 3 x the plan's field time + 120 s)",
    )
    g.add_argument(
        "--segments",
        type=int,
        metavar="N",
        help="drive only the first N mission segments of a plan larger than the vehicle holds: "
        "HOLD at the hand-over to segment N + 1 and end the run (a partial run; exit 0)",
    )
    g.add_argument(
        "--min-removal",
        type=float,
        metavar="PCT",
        help="exit 1 when fewer than PCT %% of the reachable weeds were extracted (as the tool "
        "reports); default: no target",
    )
    g.add_argument(
        "--no-lockstep",
        action="store_true",
        help="never report progress to a simulator that offers lockstep (docs/run.md)",
    )
    g.add_argument(
        "--continue-on-tool-fault",
        action="store_true",
        help="keep driving when the tool latches FAULT (default: HOLD and stop)",
    )
    p.set_defaults(func=run)


def _config(args: argparse.Namespace):
    from mission.run.loop import LoopConfig

    for name in ("extraction_time", "stale_after", "ack_timeout"):
        if not getattr(args, name) > 0:
            raise InputError(f"--{name.replace('_', '-')} must be positive")
    if args.max_resends < 0 or args.latency < 0 or args.margin < 0:
        raise InputError("--max-resends, --latency and --margin must be >= 0")
    if args.weed_speed < 0:
        raise InputError("--weed-speed must be >= 0 (0: the plan's speed)")
    if args.min_removal is not None and not 0 <= args.min_removal <= 100:
        raise InputError("--min-removal must be a percentage, 0 .. 100")
    if args.capacity is not None and args.capacity < 3:
        raise InputError("--capacity must be at least 3")
    if args.segments is not None and args.segments < 1:
        raise InputError("--segments must be at least 1")
    if args.revisit < 0:
        raise InputError("--revisit must be >= 0 (0: no clean-up pass)")
    return LoopConfig(
        extraction_time_s=args.extraction_time,
        margin_m=args.margin,
        stale_after_s=args.stale_after,
        ack_timeout_s=args.ack_timeout,
        max_resends=args.max_resends,
        extra_latency_s=args.latency,
        capacity=args.capacity,
        verify=not args.no_verify,
        max_time_s=args.max_time,
        max_segments=args.segments,
        hold_on_tool_fault=not args.continue_on_tool_fault,
        trigger_ahead_s=None if args.immediate_tool else LoopConfig.trigger_ahead_s,
        weed_speed_mps=args.weed_speed or None,
        lockstep=not args.no_lockstep,
        revisits=args.revisit,
    )


def _mission(plan: PlanDocument, *, ardupilot: bool):
    """The whole mission exactly as the loop uploads it (before any cut into segments)."""
    from mission.run.segments import plan_segments

    try:
        return list(plan_segments(plan, 10**9, ardupilot=ardupilot)[0].items)
    except ValueError as exc:  # a plan without waypoints
        raise InputError(str(exc)) from None


def _raise_interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from link.can.bus import open_bus, parse_can_spec
    from mission.commands.upload import check_acceptance_radius, check_plan, open_client
    from mission.mission_items import read_plan
    from mission.run.loop import CompanionLoop

    # Usage errors first, then the plan (the order `mission upload` checks them in).
    config = _config(args)
    check_acceptance_radius(args)
    try:
        spec = parse_can_spec(args.can)
    except ValueError as exc:
        raise InputError(str(exc)) from None
    if Path(args.log).exists():
        raise InputError(
            "a log already exists there; it is never overwritten (choose another "
            "--log or move it away)",
            file=args.log,
        )
    plan = read_plan(args.plan)
    prior = None
    if args.resume:
        from mission.run.resume import read_prior_runs

        prior = read_prior_runs(args.resume, plan, args.log)
        if not prior.remaining:
            print(
                f"mission run: {prior.describe()}: every weed the plan covers is done; "
                "nothing to drive",
                file=sys.stderr,
            )
            return 0
    # The loop's own whole-mission items, judged before anything is opened (ArduPilot's;
    # PX4's are judged again once the vehicle has said what it is).
    cert = check_plan(
        plan,
        args.plan,
        force=args.force,
        items=_mission(plan, ardupilot=True),
        acceptance_radius_m=args.acceptance_radius,
        action="driving",
    )
    robot = plan.robot.robot  # before connecting (see CompanionLoop)
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    loop = None
    try:
        with open_client(args) as client:
            if not client.target.is_ardupilot:
                cert = check_plan(
                    plan,
                    args.plan,
                    force=args.force,
                    ardupilot=False,
                    items=_mission(plan, ardupilot=False),
                    acceptance_radius_m=args.acceptance_radius,
                    action="driving",
                )
            loop = CompanionLoop(
                client.link,
                client.target,
                plan,
                args.log,
                config,
                retries=args.retries,
                timeout_s=args.timeout,
                robot=robot,
            )
            loop.acceptance_radius_m = args.acceptance_radius
            loop.takeover = prior is not None
            if prior is None and not cert.ok:
                loop.note_forced(cert.summary().splitlines()[0])
            loop.preflight()  # a busy vehicle is refused before the tool's bus is touched
            if prior is not None:
                from mission.run.resume import resume_plan

                _, cert = resume_plan(
                    loop,
                    prior,
                    where=args.plan,
                    force=args.force,
                    acceptance_radius_m=args.acceptance_radius,
                    mission_items=_mission,
                )
                if not cert.ok:
                    loop.note_forced(cert.summary().splitlines()[0])
            try:
                bus = open_bus(spec)
            except OSError as exc:
                raise MissionError(str(exc)) from None
            try:
                summary = loop.run(bus)
            finally:
                with contextlib.suppress(Exception):
                    bus.shutdown()
    except (KeyboardInterrupt, MissionError):
        if loop is not None and loop.summary.end:
            print("\n".join(loop.summary.lines()), file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, old)
    if args.json:
        import json

        print(json.dumps(summary.as_dict()))
    else:
        print("\n".join(summary.lines()))
    return _check_removal(summary, args.min_removal)


def _check_removal(summary, min_pct: float | None) -> int:
    """1 (with a message) when the removal rate the tool reports is below ``min_pct``."""
    if min_pct is None:
        return 0
    pct = summary.removal_pct()
    if pct + 1e-9 >= min_pct:
        return 0
    print(
        f"mission run: removal {pct:.1f} % of the reachable weeds is below the target "
        f"{min_pct:g} % (--min-removal): {pct * summary.reachable / 100:.0f} of the "
        f"{summary.reachable} extracted, {summary.late_triggers} late triggers",
        file=sys.stderr,
    )
    return 1
