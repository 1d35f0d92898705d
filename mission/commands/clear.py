"""`mission clear CONNECTION`: delete the autopilot's mission (and/or fence)."""

from __future__ import annotations

import argparse
import sys

from link.mavlink.errors import TransferError
from link.mavlink.items import MissionResult, MissionType
from mission.commands.upload import add_link_arguments, check_mavlink1, open_client

_NAMES = {
    MissionType.MISSION: "mission",
    MissionType.FENCE: "fence",
    MissionType.RALLY: "rally points",
}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "clear", help="clear the mission on an autopilot", description=__doc__.splitlines()[0]
    )
    add_link_arguments(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fence", action="store_true", help="clear the fence instead")
    g.add_argument("--all", action="store_true", help="clear mission, fence and rally points")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_mavlink1(args, fence=args.fence or args.all)
    if args.all:
        # One by one: ArduPilot has no handler for MAV_MISSION_TYPE_ALL and answers UNSUPPORTED
        # (GCS_Common.cpp, handle_mission_clear_all); PX4 accepts either form.
        types = [MissionType.MISSION, MissionType.FENCE, MissionType.RALLY]
    else:
        types = [MissionType.FENCE if args.fence else MissionType.MISSION]
    cleared = []
    with open_client(args) as client:
        for mtype in types:
            try:
                client.clear(mtype)
            except TransferError as exc:
                if mtype == MissionType.MISSION or exc.result != MissionResult.UNSUPPORTED:
                    raise
                print(f"the vehicle has no {_NAMES[mtype]} to clear ({exc})", file=sys.stderr)
                continue
            cleared.append(_NAMES[mtype])
    print(f"cleared the {', '.join(cleared)}")
    return 0
