"""``python -m link.sim``: the simulated rover with plain numbers (no plan, no robot file).

``mission sim`` is the front end that reads plan.json / robot.toml; this one is for poking
at the vehicle by hand, so the robot's numbers are given on its command line (the values of
robot.toml's [robot] section; link/ keeps no copy of them). Weed truth: ``--weeds FILE`` with
``{"weeds": [[lat, lon], ...]}`` (index = position in the list).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from geodesy import TopocentricFrame
from link.errors import LinkInputError
from link.jsonio import get_list, numbers, read_json
from link.mavlink.heading import plan_yaw_from_heading_deg
from link.sim.app import add_arguments, options_from_args, robot_from_args, serve


def _weed_truth(path: Path, frame: TopocentricFrame) -> dict[int, tuple[float, float]]:
    """Weed index (position in the file's list) -> true ENU (x, y); LinkInputError (exit 2)
    naming the file and the entry when the file is not ``{"weeds": [[lat, lon], ...]}``."""
    source = str(path)
    truth = {}
    for i, entry in enumerate(get_list(read_json(path), "weeds", source)):
        lat, lon = numbers(entry, 2, source, f"weeds[{i}]")
        if not -90.0 <= lat <= 90.0:
            raise LinkInputError(
                f"latitude {lat} outside [-90, 90]", file=source, field=f"weeds[{i}]"
            )
        x, y, _ = frame.to_enu(lat, lon)
        truth[i] = (float(x), float(y))
    return truth


ROBOT_FLAGS = ("--turning-radius", "--speed", "--tool-width", "--tool-length")
ROBOT_HINT = (
    "the robot's numbers have no defaults here: take them from your robot.toml's [robot] "
    "section (configs/robot.toml lists the defaults), or run `mission sim`, which reads them "
    "from robot.toml or the plan"
)


class _Parser(argparse.ArgumentParser):
    """Says where the required robot numbers come from when they are missing."""

    def error(self, message: str) -> NoReturn:
        head, _, names = message.partition(":")
        if head == "the following arguments are required" and set(ROBOT_FLAGS) & set(
            names.replace(",", " ").split()
        ):
            message = f"{message}; {ROBOT_HINT}"
        super().error(message)


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="python -m link.sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--start-lat", type=float, required=True, help="degrees")
    p.add_argument("--start-lon", type=float, required=True, help="degrees")
    p.add_argument(
        "--start-heading", type=float, default=0.0, help="degrees clockwise from north (compass)"
    )
    p.add_argument("--weeds", type=Path, help='JSON {"weeds": [[lat, lon], ...]}')
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        o = options_from_args(args, robot_from_args(args))
        frame = TopocentricFrame(args.start_lat, args.start_lon)
        truth = {}
        if args.weeds:
            truth = _weed_truth(args.weeds, frame)
        return serve(o, frame, (0.0, 0.0), plan_yaw_from_heading_deg(args.start_heading), truth)
    except (ValueError, OSError) as exc:
        print(f"link.sim: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
