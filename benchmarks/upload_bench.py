"""Mission upload over emulated links; prints a Markdown table for docs/benchmarks.md.

Scenarios (loopback only: client, link emulator and vehicle-side server on 127.0.0.1):

* ``loss``: N items, 10 % packet loss each way; upload, then --verify (download + compare).
  Target: zero differences.
* ``radio``: N items over a 57 600-baud serial bottleneck with 5 ms one-way latency, no loss.
  Target: upload time <= 1.5 x the lock-step minimum

      T_min = sum over items of ((request_bytes + item_bytes) * 10 / baud + 2 * latency)

  i.e. items x (request + item frame bytes x 10 / baud + round-trip latency), with the exact
  MAVLink 2 frame length of every request and item (8N1 serial: 10 bits per byte).

The vehicle side behaves like the chosen autopilot (link/mavlink/mission_server.py). Losses are
repaired by the client's repeats after its RTO (the item window, docs/mavlink.md), or by the
vehicle's own re-request (PX4 every 250 ms, ArduPilot every 1 s) where that comes first.

Usage: python benchmarks/upload_bench.py [--items 2000] [--flavour px4 ardupilot] [--seed 1]
       [--write-docs]   (replace the "upload_bench" section of docs/benchmarks.md)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from link.lossy import LinkProfile, LossyProxy  # noqa: E402
from link.mavlink import mavutil  # noqa: E402
from link.mavlink.connection import MavLink  # noqa: E402
from link.mavlink.items import Cmd, Frame, MissionItem  # noqa: E402
from link.mavlink.mission_client import MissionClient  # noqa: E402
from link.mavlink.mission_server import ServerConfig, ServerRunner  # noqa: E402

mavlink = mavutil.mavlink


def synthetic_mission(n: int) -> list[MissionItem]:
    """Waypoints on a line with a speed change every 10 items, like a real plan.

    Item 0 is a waypoint: ArduPilot holds its home there (and returns its own on download).
    """
    out = []
    for i in range(n):
        if i % 10 == 5:
            out.append(
                MissionItem(
                    i,
                    Cmd.DO_CHANGE_SPEED,
                    frame=Frame.MISSION,
                    param1=1.0,
                    param2=0.4 if i % 20 else 0.8,
                    param3=-1.0,
                )
            )
        else:
            out.append(MissionItem(i, Cmd.NAV_WAYPOINT, x=451234567 + 97 * i, y=71234567 + 131 * i))
    return out


def lockstep_minimum(items: list[MissionItem], legacy: bool, baud: int, latency_s: float) -> float:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    total = 0.0
    for it in items:
        req_cls = (
            mavlink.MAVLink_mission_request_message
            if legacy
            else mavlink.MAVLink_mission_request_int_message
        )
        req = len(req_cls(255, 190, it.seq, 0).pack(mav))
        item = len(it.to_message(1, 1).pack(mav))
        total += (req + item) * 10.0 / baud + 2.0 * latency_s
    return total


def run_case(items, flavour, prof, seed, verify):
    with (
        ServerRunner(
            ServerConfig(flavour=flavour, capacity=len(items) + 10),
            lifetime_s=900.0,
            heartbeat_interval_s=1.0,
        ) as vehicle,
        LossyProxy(
            ("127.0.0.1", vehicle.port), up=prof, down=prof, seed=seed, lifetime_s=900.0
        ) as proxy,
    ):
        with MavLink(proxy.address) as link:
            target = link.wait_heartbeat(10.0)
            client = MissionClient(link, target, progress=False, timeout_s=30.0)
            stats = client.upload(items)
            diffs = None
            t_verify = None
            if verify:
                t0 = time.monotonic()
                diffs = client.verify(items)
                t_verify = time.monotonic() - t0
        return stats, diffs, t_verify, proxy.stats, vehicle.server.stats.rerequests


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=2000)
    ap.add_argument(
        "--flavour", choices=("px4", "ardupilot"), nargs="+", default=["px4", "ardupilot"]
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--loss", type=float, default=0.10)
    ap.add_argument("--baud", type=int, default=57600)
    ap.add_argument("--latency-ms", type=float, default=5.0)
    ap.add_argument(
        "--write-docs",
        action="store_true",
        help="write the table into docs/benchmarks.md (section upload_bench)",
    )
    args = ap.parse_args(argv)
    items = synthetic_mission(args.items)
    rows = []
    for flavour in args.flavour:
        rows += flavour_rows(items, flavour, args)

    import pymavlink

    from mission.bench import machine_info, replace_section

    args_text = " ".join(argv if argv is not None else sys.argv[1:])
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    lines = [
        f"### Mission upload ({args.items} items, {', '.join(args.flavour)} flavour, "
        f"seed {args.seed})",
        "",
        f"Machine: {machine_info()}, pymavlink {getattr(pymavlink, '__version__', '?')}, "
        f"load average at the end {load} (1 / 5 / 15 min)  ",
        f"Command: `python benchmarks/upload_bench.py {args_text}`",
        "",
        "T_min = sum over items of ((request_bytes + item_bytes) x 10 / baud + 2 x one-way latency)",
        "",
        "| flavour | link | upload | reference | result | transfer | verdict |",
        "|---|---|---|---|---|---|---|",
        *("| " + " | ".join(r) + " |" for r in rows),
    ]
    body = "\n".join(lines)
    print(body)
    if args.write_docs:
        doc = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
        replace_section(doc, "upload_bench", body)
    return 0 if all(r[-1] == "PASS" for r in rows) else 1


def flavour_rows(items: list[MissionItem], flavour: str, args) -> list[tuple[str, ...]]:
    """The loss row and the radio row for one vehicle flavour."""
    legacy = flavour == "ardupilot"
    rows = []
    prof = LinkProfile(loss=args.loss)
    stats, diffs, t_verify, ps, rereq = run_case(items, flavour, prof, args.seed, verify=True)
    lost = ps.up.lost + ps.down.lost
    for d in diffs[:5]:
        print(f"difference: {d}", file=sys.stderr)
    rows.append(
        (
            flavour,
            f"{args.loss:.0%} loss each way, upload + verify",
            f"{stats.duration_s:.1f} s",
            f"verify {t_verify:.1f} s",
            f"{len(diffs)} differences",
            f"{lost} frames lost, {rereq} vehicle re-requests, "
            f"{stats.retransmissions} client repeats",
            "PASS" if not diffs else "FAIL",
        )
    )

    latency = args.latency_ms / 1000.0
    prof = LinkProfile(baud=args.baud, latency_s=latency)
    stats, _, _, ps, rereq = run_case(items, flavour, prof, args.seed, verify=False)
    t_min = lockstep_minimum(items, legacy, args.baud, latency)
    ratio = stats.duration_s / t_min
    rows.append(
        (
            flavour,
            f"{args.baud} baud, {args.latency_ms:g} ms one-way, no loss",
            f"{stats.duration_s:.1f} s",
            f"lock-step minimum {t_min:.1f} s",
            f"ratio {ratio:.2f} (target <= 1.5)",
            f"{rereq} vehicle re-requests, {stats.retransmissions} client repeats, "
            f"srtt {stats.srtt_s * 1000:.1f} ms",
            "PASS" if ratio <= 1.5 else "FAIL",
        )
    )

    return rows


if __name__ == "__main__":
    raise SystemExit(main())
