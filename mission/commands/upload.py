"""`mission upload CONNECTION`: put plan.json's mission (and optionally its fence) on the autopilot.

Also holds the link options and the error translation that `download` and `clear` share.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Iterator

from link.mavlink.connection import MavLink, Target, parse_connection
from link.mavlink.errors import LinkError
from link.mavlink.items import MissionResult, MissionType
from link.mavlink.mission_client import MissionClient
from link.mavlink.signing import SigningKey
from mission.errors import InputError, MissionError, link_errors
from mission.mission_items import (
    DEFAULT_FENCE_MARGIN_M,
    plan_fence_items,
    plan_mission_items,
    read_plan,
)
from planner.plandoc import PlanDocument

SIGNING_ENV = "MISSION_SIGNING_KEY"
# Answers to MISSION_COUNT itself: ArduPilot has not touched its stored mission yet.
_REFUSED_UP_FRONT = frozenset(
    {MissionResult.NO_SPACE, MissionResult.DENIED, MissionResult.UNSUPPORTED}
)


def add_link_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "connection",
        metavar="CONNECTION",
        help="pymavlink connection: udp:HOST:PORT (listen), udpout:HOST:PORT, "
        "tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyUSB0 (with --baud) or DEVICE,BAUD",
    )
    p.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    p.add_argument(
        "--target-system",
        type=int,
        default=None,
        metavar="ID",
        help="autopilot system id (default: the first autopilot heard)",
    )
    p.add_argument("--target-component", type=int, default=None, metavar="ID")
    p.add_argument(
        "--source-system",
        type=int,
        default=255,
        metavar="ID",
        help="our system id (default 255, a ground station)",
    )
    p.add_argument(
        "--signing-key",
        default=None,
        metavar="KEY",
        help=f"MAVLink 2 signing: 64 hex digits, or a passphrase hashed with SHA-256 "
        f"as QGroundControl does (default: ${SIGNING_ENV} if set)",
    )
    p.add_argument(
        "--mavlink1",
        action="store_true",
        help="send MAVLink 1 frames: mission only (no signing, no fence: ArduPilot "
        "refuses fence and rally transfers over MAVLink 1)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the HEARTBEAT, and at most without progress (10)",
    )
    p.add_argument(
        "--retries",
        type=int,
        default=10,
        help="consecutive retransmissions before a transfer fails (10)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def check_mavlink1(args: argparse.Namespace, *, fence: bool) -> None:
    """--mavlink1 with a fence or rally transfer: refused before connecting (exit 2).

    ArduPilot answers UNSUPPORTED to any non-mission transfer over MAVLink 1
    (MissionItemProtocol::mavlink2_requirement_met: "Need mavlink2 for item transfer").
    """
    if getattr(args, "mavlink1", False) and fence:
        raise InputError(
            "--mavlink1 carries the mission only: fence and rally transfers need "
            "MAVLink 2 (ArduPilot refuses them over MAVLink 1)"
        )


def _signing_key(args: argparse.Namespace) -> SigningKey | None:
    text = args.signing_key if args.signing_key is not None else os.environ.get(SIGNING_ENV)
    if text is None:
        return None
    try:
        return SigningKey.parse(text)
    except ValueError as exc:
        raise InputError(f"--signing-key: {exc}") from None


def check_link_args(args: argparse.Namespace) -> None:
    """The link options' usage errors (exit 2), before any file is read or socket opened."""
    if args.timeout <= 0:
        raise InputError("--timeout must be positive")
    if args.retries < 0:
        raise InputError("--retries must be >= 0")
    try:
        parse_connection(args.connection, args.baud)
    except ValueError as exc:
        raise InputError(f"CONNECTION: {exc}") from None


@contextlib.contextmanager
def open_client(args: argparse.Namespace) -> Iterator[MissionClient]:
    """Open the link, wait for the autopilot, yield a client; LinkError -> MissionError
    (:func:`~mission.errors.link_errors`), also for what the caller does with the client."""
    check_link_args(args)
    key = _signing_key(args)
    with link_errors():
        link = MavLink(
            args.connection,
            baud=args.baud,
            source_system=args.source_system,
            signing_key=key,
            mavlink1=args.mavlink1,
        )
        try:
            target = link.wait_heartbeat(args.timeout, args.target_system, args.target_component)
            print(
                f"connected to {describe(target)} on {args.connection}"
                f"{' (signed)' if link.signed else ''}",
                file=sys.stderr,
            )
            yield MissionClient(
                link,
                target,
                retries=args.retries,
                timeout_s=args.timeout,
                progress=False if args.no_progress else None,
                statustext=lambda t: print(f"vehicle: {t}", file=sys.stderr),
            )
        finally:
            link.close()


def describe(target: Target) -> str:
    return f"{target.name} (system {target.system}, component {target.component})"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "upload",
        help="upload plan.json's mission to an autopilot",
        description=__doc__.splitlines()[0],
    )
    add_link_arguments(p)
    p.add_argument("--plan", default="plan.json", help="plan file (default ./plan.json)")
    p.add_argument(
        "--verify",
        action="store_true",
        help="download the mission again and compare it item by item",
    )
    p.add_argument(
        "--fence",
        action="store_true",
        help="also upload the field as inclusion and obstacles as exclusion polygons",
    )
    p.add_argument(
        "--fence-margin",
        type=float,
        default=DEFAULT_FENCE_MARGIN_M,
        metavar="M",
        help=f"position error the fence tolerates around the path, m ({DEFAULT_FENCE_MARGIN_M})",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="upload even if the plan fails validation or the vehicle is armed in AUTO",
    )
    add_certify_arguments(p)
    p.set_defaults(func=run)


def _upload(client: MissionClient, items, mission_type: int, what: str, verify: bool) -> int:
    stats = client.upload(items, mission_type)
    rtt = f", round trip {stats.srtt_s * 1000:.1f} ms" if stats.srtt_s is not None else ""
    print(
        f"uploaded {len(items)} {what} items in {stats.duration_s:.1f} s "
        f"({stats.retransmissions} retransmissions{rtt})"
    )
    if not verify:
        return 0
    diffs = client.verify(items, mission_type)
    if diffs:
        for d in diffs[:20]:
            print(f"  {d}", file=sys.stderr)
        raise MissionError(f"verification failed: {len(diffs)} differences in the {what}")
    print(f"verified {len(items)} {what} items: no differences")
    return 0


def add_certify_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the shared plan check (mission.certify), for upload and run."""
    from planner.legs import DEFAULT_ACCEPTANCE_RADIUS_M

    p.add_argument(
        "--acceptance-radius",
        type=float,
        default=None,
        metavar="M",
        help="the vehicle's waypoint acceptance radius (ArduPilot WP_RADIUS, PX4 NAV_ACC_RAD) "
        "the check assumes for corner cutting, m (default: the plan's, as `mission plan` "
        f"certified it; {DEFAULT_ACCEPTANCE_RADIUS_M:g} for older plans); set the vehicle's "
        "to this or less",
    )


def check_acceptance_radius(args: argparse.Namespace) -> None:
    r = args.acceptance_radius
    if r is not None and not (r >= 0 and r < float("inf")):
        raise InputError(f"--acceptance-radius must be a finite number >= 0, got {r}")


def check_plan(
    plan: PlanDocument,
    path: str,
    *,
    force: bool,
    ardupilot: bool = True,
    items=None,
    acceptance_radius_m: float | None = None,
    action: str = "uploading",
):
    """The shared check (mission.certify: the path, the items as sent, the file's agreement)
    on the plan; refuse an invalid one unless ``force``. Returns the certificate.

    The file may have been edited, or written by an older planner, since it was validated.
    """
    from mission.certify import require_valid

    return require_valid(
        plan,
        path,
        force=force,
        action=action,
        ardupilot=ardupilot,
        items=items,
        acceptance_radius_m=acceptance_radius_m,
    )


def check_vehicle_idle(target: Target, *, force: bool) -> None:
    """Refuse to replace the mission of a vehicle armed in AUTO (unless --force).

    ArduPilot rewrites its stored mission item by item while it drives it, and PX4 switches
    to the new mission at once.
    """
    if not (target.armed and target.in_auto):
        if target.armed:
            print(f"warning: {target.name} is armed", file=sys.stderr)
        return
    if not force:
        raise MissionError(
            f"{target.name} is armed and driving its mission (AUTO); stop it first, or --force"
        )
    print(f"warning: {target.name} is armed in AUTO; uploading anyway (--force)", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    check_link_args(args)
    check_mavlink1(args, fence=args.fence)
    check_acceptance_radius(args)
    plan = read_plan(args.plan)
    # Judged before connecting, on the very items an ArduPilot gets (PX4's are re-judged below).
    ardupilot_items = plan_mission_items(plan, ardupilot=True)
    check_plan(
        plan,
        args.plan,
        force=args.force,
        items=ardupilot_items,
        acceptance_radius_m=args.acceptance_radius,
    )
    fence = None
    if args.fence:
        fence = plan_fence_items(plan, margin_m=args.fence_margin)
    with open_client(args) as client:
        check_vehicle_idle(client.target, force=args.force)
        if client.target.is_ardupilot:
            items = ardupilot_items
        else:
            items = plan_mission_items(plan, ardupilot=False)
            check_plan(
                plan,
                args.plan,
                force=args.force,
                ardupilot=False,
                items=items,
                acceptance_radius_m=args.acceptance_radius,
            )
        if fence is not None:
            # Fence first: a failed fence upload must not leave a new mission under an old fence.
            _upload(client, fence, MissionType.FENCE, "fence", args.verify)
        try:
            _upload(client, items, MissionType.MISSION, "mission", args.verify)
        except (LinkError, KeyboardInterrupt) as exc:
            refused = getattr(exc, "result", None) in _REFUSED_UP_FRONT
            if client.target.is_ardupilot and not refused:
                print(
                    "ArduPilot writes each item as it arrives: its mission may now be partial. "
                    "Upload again, or `mission clear`.",
                    file=sys.stderr,
                )
            raise
    return 0
