"""`mission download CONNECTION`: read the autopilot's mission (or fence) back."""

from __future__ import annotations

import argparse
import math
import sys

from link.mavlink.items import INT32_MAX, Cmd, MissionType
from mission.atomic import atomic_write_text
from mission.commands.upload import add_link_arguments, check_mavlink1, open_client
from mission.errors import EXIT_FAILURE, InputError
from mission.exports import downloaded_wpl


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "download",
        help="download the mission from an autopilot",
        description=__doc__.splitlines()[0],
    )
    add_link_arguments(p)
    p.add_argument("--fence", action="store_true", help="download the fence instead")
    p.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="FILE",
        help="write the mission as QGC WPL 110 (.waypoints; with a home line for PX4); "
        "default: a table on stdout. Not with --fence",
    )
    p.set_defaults(func=run)


def _row(it) -> str:
    try:
        name = Cmd(it.command).name
    except ValueError:
        name = str(it.command)
    return (
        f"{it.seq:5d} {name:<36} frame {it.frame:<2d} {it.lat:12.7f} {it.lon:12.7f} "
        f"{it.z:8.2f}  p1 {it.param1:g} p2 {it.param2:g}"
    )


def impossible(it) -> str | None:
    """Why a downloaded item's position cannot be a place on earth, or None.

    Only items in a global frame carry a position in x/y (others carry parameters there). A
    vehicle with corrupt storage, or a foreign GCS, can hold latitudes past 90 degrees, the
    "unset" INT32_MAX, or a NaN altitude; uploading such a file again would fly nowhere.
    """
    if not it.has_position:
        return None
    problems = []
    if it.x == INT32_MAX or it.y == INT32_MAX:
        problems.append("latitude/longitude unset or NaN")
    else:
        if not -90.0 <= it.lat <= 90.0:
            problems.append(f"latitude {it.lat:g} outside [-90, 90]")
        if not -180.0 <= it.lon <= 180.0:
            problems.append(f"longitude {it.lon:g} outside [-180, 180]")
    if not math.isfinite(it.z):
        problems.append(f"altitude {it.z}")
    return "; ".join(problems) or None


def run(args: argparse.Namespace) -> int:
    if args.fence and args.output:
        # A .waypoints file is a mission: the readers would fly fence vertices as waypoints.
        raise InputError(
            "-o writes a mission (.waypoints); a fence cannot be written that way. "
            "Drop -o to print the fence, or use `mission export --format qgc`"
        )
    check_mavlink1(args, fence=args.fence)
    mtype = MissionType.FENCE if args.fence else MissionType.MISSION
    with open_client(args) as client:
        items = client.download(mtype)
        has_home = client.target.is_ardupilot
    flagged = {it.seq: why for it in items if (why := impossible(it))}
    if args.output:
        atomic_write_text(args.output, downloaded_wpl(items, has_home=has_home))
        print(f"wrote {len(items)} items to {args.output}")
    else:
        for it in items:
            print(_row(it) + ("  !! impossible position" if it.seq in flagged else ""))
    for seq, why in flagged.items():
        print(f"mission download: warning: item {seq}: {why}", file=sys.stderr)
    if flagged:
        print(
            f"mission download: {len(flagged)} item(s) at an impossible position; "
            "the vehicle's mission is not usable as it is",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return 0
