"""`mission clear CONNECTION`: delete the autopilot's mission (and/or fence)."""

from __future__ import annotations

import argparse

from link.mavlink.items import MissionType
from mission.commands.upload import add_link_arguments, open_client

MAV_MISSION_TYPE_ALL = 255


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("clear", help="clear the mission on an autopilot",
                              description=__doc__.splitlines()[0])
    add_link_arguments(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--fence", action="store_true", help="clear the fence instead")
    g.add_argument("--all", action="store_true", help="clear mission, fence and rally points")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    mtype = MAV_MISSION_TYPE_ALL if args.all else MissionType.FENCE if args.fence else MissionType.MISSION
    with open_client(args) as client:
        client.clear(mtype)
    what = "mission, fence and rally points" if args.all else "fence" if args.fence else "mission"
    print(f"cleared the {what}")
    return 0
