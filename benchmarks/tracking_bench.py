"""Path tracking of the simulated rover on a plan, with and without a steering reserve.

    .venv/bin/python benchmarks/tracking_bench.py [--planner lawnmower] [--reserves 0,0.05]

Plans the loop benchmark's 60-weed thesis-like survey, then drives the plan's waypoints with
the simulator's own follower and car (`link.sim.follower`, `link.sim.vehicle`) on the true
pose, without GNSS noise, once per steering reserve (the car turns at R x (1 - reserve), the
plan's arcs are at R). Prints the cross-track error of the driven track from the planned path:
what the reserve buys on full-lock arcs (docs/configuration.md, `steering_reserve`).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import shapely

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from loop_bench import plan, thesis_like  # noqa: E402

from link.mavlink.items import Cmd, MissionItem  # noqa: E402
from link.sim.follower import MissionExecutor  # noqa: E402
from link.sim.vehicle import Car, CarLimits, CarState  # noqa: E402
from mission.planfile import load_plan  # noqa: E402
from planner.plandoc import PlanDocument, Waypoint  # noqa: E402

# MISSION_ITEM_INT carries degrees x 1e7; this flat frame stores metres x 1e5 there
# (10 um steps), so the "degrees" the follower reads are metres / 100
_M_PER_DEG = 100.0
_DT_S = 0.02
_MAX_STEPS = 2_000_000


def _items(waypoints: Sequence[Waypoint]) -> list[MissionItem]:
    items = [MissionItem(0, Cmd.NAV_WAYPOINT)]
    speed = None
    for wp in waypoints:
        if wp.speed_mps != speed:
            speed = wp.speed_mps
            items.append(MissionItem(len(items), Cmd.DO_CHANGE_SPEED, param2=speed))
        x, y = round(wp.x / _M_PER_DEG * 1e7), round(wp.y / _M_PER_DEG * 1e7)
        items.append(MissionItem(len(items), Cmd.NAV_WAYPOINT, x=x, y=y))
    return items


def drive(plan: PlanDocument, car_radius_m: float) -> np.ndarray:
    """The driven track (N, 2) of the plan's waypoints with a car of this radius."""
    ex = MissionExecutor()
    ex.load(_items(plan.waypoints), lambda lat, lon: (lat * _M_PER_DEG, lon * _M_PER_DEG))
    s = plan.start
    car = Car(CarLimits(turning_radius_m=car_radius_m), CarState(s.x, s.y, s.yaw))
    ex.start(None, (car.state.x, car.state.y))
    track = []
    for _ in range(_MAX_STEPS):
        v, k, _ = ex.update(car.state.pose(), car.state.speed)
        if ex.complete:
            break
        car.step(_DT_S, v, k, reverse_ok=True)
        track.append((car.state.x, car.state.y))
    return np.array(track)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="lawnmower")
    ap.add_argument("--reserves", default="0,0.05")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        survey = thesis_like(Path(tmp))
        path, why = plan(survey, args.planner, False, Path(tmp))
        if path is None:
            print(f"planning failed: {why}", file=sys.stderr)
            return 1
        plan_doc = load_plan(path)
    radius = float(plan_doc.robot.robot.turning_radius_m)
    planned = shapely.LineString(plan_doc.path.poses[:, :2])
    print(f"{survey.name}, planner {args.planner}, plan radius {radius:g} m, no GNSS noise")
    print("| steering reserve | car radius m | cross-track mean m | p95 m | max m |")
    print("|---|---|---|---|---|")
    for reserve in (float(r) for r in args.reserves.split(",")):
        track = drive(plan_doc, radius * (1.0 - reserve))
        err = shapely.distance(shapely.points(track), planned)
        print(
            f"| {reserve:g} | {radius * (1 - reserve):.2f} | {err.mean():.3f} "
            f"| {np.percentile(err, 95):.3f} | {err.max():.3f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
