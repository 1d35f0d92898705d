"""``python -m link.sim``: the simulated rover with plain numbers (no plan, no robot file).

``mission sim`` is the front end that reads plan.json / robot.toml; this one is for poking
at the vehicle by hand. Weed truth: ``--weeds FILE`` with ``{"weeds": [[lat, lon], ...]}``
(index = position in the list).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from geodesy import TopocentricFrame
from link.mavlink.heading import plan_yaw_from_heading_deg
from link.sim.app import add_arguments, options_from_args, serve


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m link.sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--start-lat", type=float, required=True, help="degrees")
    p.add_argument("--start-lon", type=float, required=True, help="degrees")
    p.add_argument(
        "--start-heading", type=float, default=0.0, help="degrees clockwise from north (compass)"
    )
    p.add_argument("--weeds", type=Path, help='JSON {"weeds": [[lat, lon], ...]}')
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        o = options_from_args(args)
        frame = TopocentricFrame(args.start_lat, args.start_lon)
        truth = {}
        if args.weeds:
            data = json.loads(args.weeds.read_text())
            for i, (lat, lon) in enumerate(data["weeds"]):
                x, y, _ = frame.to_enu(lat, lon)
                truth[i] = (float(x), float(y))
        return serve(o, frame, (0.0, 0.0), plan_yaw_from_heading_deg(args.start_heading), truth)
    except (ValueError, KeyError, OSError) as exc:
        print(f"link.sim: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
