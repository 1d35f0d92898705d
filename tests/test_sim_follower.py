"""Mission execution like ArduPilot's: every waypoint reached in order, tracking tolerance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from link.mavlink.items import Cmd, Frame, MissionItem
from link.sim.follower import FollowerConfig, MissionExecutor
from link.sim.vehicle import Car, CarLimits, CarState

M_PER_DEG = 111_320.0  # a flat test frame: lat -> north, lon -> east


def to_enu(lat: float, lon: float) -> tuple[float, float]:
    return lon * M_PER_DEG, lat * M_PER_DEG


def wp(seq: int, x: float, y: float) -> MissionItem:
    return MissionItem(
        seq=seq,
        command=Cmd.NAV_WAYPOINT,
        frame=Frame.GLOBAL_RELATIVE_ALT,
        x=int(round(y / M_PER_DEG * 1e7)),
        y=int(round(x / M_PER_DEG * 1e7)),
    )


def speed(seq: int, v: float) -> MissionItem:
    return MissionItem(
        seq=seq, command=Cmd.DO_CHANGE_SPEED, frame=Frame.MISSION, param1=1.0, param2=v, param3=-1.0
    )


def drive(items, start=(0.0, 0.0, 0.0), limit_s=200.0, dt=0.02, config=None, car_radius=2.0):
    ex = MissionExecutor(config or FollowerConfig())
    ex.load(items, to_enu)
    car = Car(CarLimits(turning_radius_m=car_radius), CarState(*start))
    events = [(0.0, e) for e in ex.start(None, start[:2])]
    traj, speeds, t = [], [], 0.0
    while t < limit_s and not ex.complete:
        s = car.state
        v, k, ev = ex.update(s.pose(), s.speed)
        events += [(t, e) for e in ev]
        car.step(dt, v, k)
        t += dt
        traj.append((car.state.x, car.state.y))
        speeds.append(car.state.speed)
    return ex, events, np.array(traj), np.array(speeds), car


def _dist_to_polyline(p, poly) -> float:
    best = math.inf
    for a, b in zip(poly, poly[1:], strict=False):
        a, b = np.asarray(a, float), np.asarray(b, float)
        d = b - a
        t = np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0)
        best = min(best, float(np.hypot(*(a + t * d - p))))
    return best


SQUARE = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)]


def test_square_mission_reaches_every_item_in_order_within_tolerance() -> None:
    items = [wp(0, 0, 0), speed(1, 0.8)] + [wp(i + 2, *p) for i, p in enumerate(SQUARE)]
    ex, events, traj, _, car = drive(items)
    assert ex.complete
    reached = [e.seq for _, e in events if getattr(e, "kind", "") == "reached"]
    assert reached == [2, 3, 4, 5]  # each NAV item once, in order; home and DO never
    poly = [(0.0, 0.0), *SQUARE]
    corners = np.array(poly)
    errs = np.array([_dist_to_polyline(p, poly) for p in traj])
    near_corner = (
        np.min(np.hypot(*(traj[:, None, :] - corners[None]).transpose(2, 0, 1)), axis=1) < 7.0
    )
    assert errs[~near_corner].max() < 0.05  # straights: on the line
    assert errs.max() < 2.0  # corners: rounded by the 2 m turning radius, no wandering
    assert math.dist((car.state.x, car.state.y), SQUARE[-1]) < 0.3  # stops on the last one


def test_dense_arc_is_tracked_and_no_waypoint_is_skipped() -> None:
    # 10 m straight, then a left 3/4 circle of radius 2.5 m sampled 0.9 m apart (a plan's arc).
    r, pts = 2.5, [(float(x), 0.0) for x in range(2, 11, 2)]
    pts += [(10 + r * math.sin(a), r - r * math.cos(a)) for a in np.arange(0.36, 4.7, 0.36)]
    items = [wp(0, 0, 0)] + [wp(i + 1, *p) for i, p in enumerate(pts)]
    ex, events, traj, _, _ = drive(items, config=FollowerConfig(wp_radius_m=0.25))
    reached = [e.seq for _, e in events if getattr(e, "kind", "") == "reached"]
    assert reached == list(range(1, len(pts) + 1))
    on_arc = traj[:, 0] > 10.5
    radial = np.hypot(traj[on_arc, 0] - 10, traj[on_arc, 1] - r) - r
    assert np.abs(radial).max() < 0.12
    assert abs(np.mean(radial)) < 0.04


def _planned_u_turns(robot):
    """Lawnmower-like rows and turns (the loop benchmark's worst case), as the planner's waypoints."""
    from planner.path import path_through
    from planner.waypoints import waypoints_from_path

    # one-weed rows (0.1 m stubs) whose ends are 5 m apart along the rows: the joins are
    # full-lock arcs of opposite senses, where the steering has to swing from lock to lock
    rows = [(0.0, 0.0, 0.0), (10.0, 0.0, 0.0), (10.1, 0.0, 0.0), (5.0, 4.2, math.pi)]
    rows += [(4.9, 4.2, math.pi), (10.0, 8.4, 0.0), (14.0, 8.4, 0.0)]
    path = path_through(np.array(rows), robot.turning_radius_m)
    items, seq, v = [wp(0, 0, 0)], 1, None
    for w in waypoints_from_path(path, robot):
        if w.speed_mps != v:
            items.append(speed(seq, w.speed_mps))
            seq, v = seq + 1, w.speed_mps
        items.append(wp(seq, w.x, w.y))
        seq += 1
    return path, items


def test_steering_reserve_lets_the_follower_hold_full_lock_arcs() -> None:
    # A plan's arcs are at the planning radius; a car that can turn no tighter cannot correct
    # an outward drift on them, and the error lasts into the next row's start (where a
    # lawnmower's first weed sits). The default 5 % reserve gives the follower authority.
    from planner.params import RobotParams

    peak = {}
    for reserve in (0.0, RobotParams().steering_reserve):
        robot = RobotParams(steering_reserve=reserve)
        path, items = _planned_u_turns(robot)
        ex, _, traj, _, _ = drive(items, car_radius=robot.vehicle_turning_radius_m)
        assert ex.complete
        planned = path.poses[:, :2]
        err = np.min(np.hypot(*(traj[::5, None, :] - planned[None]).transpose(2, 0, 1)), axis=1)
        peak[reserve] = float(err.max())
    with_reserve = peak[RobotParams().steering_reserve]
    assert with_reserve < 0.07
    assert with_reserve < 0.75 * peak[0.0]  # full lock leaves the follower no authority


def test_do_change_speed_runs_when_the_nav_item_before_it_becomes_active() -> None:
    items = [
        wp(0, 0, 0),
        speed(1, 0.6),
        wp(2, 10, 0),
        wp(3, 20, 0),
        speed(4, 0.3),
        wp(5, 30, 0),
        wp(6, 40, 0),
    ]
    ex, events, traj, speeds, _ = drive(items)
    kinds = [(e.kind, e.seq) for _, e in events if e.kind in ("current", "speed")]
    assert kinds[:2] == [("speed", 1), ("current", 2)]
    i = kinds.index(("current", 3))
    assert kinds[i + 1] == ("speed", 4)  # ArduPilot: DO after seq 3 starts with seq 3
    mid1 = (traj[:, 0] > 4) & (traj[:, 0] < 8)
    mid2 = (traj[:, 0] > 13) & (traj[:, 0] < 18)
    assert speeds[mid1].max() == pytest.approx(0.6, abs=1e-6)
    assert speeds[mid2].max() < 0.35


def test_set_current_restarts_from_that_item() -> None:
    items = [wp(0, 0, 0)] + [wp(i + 1, 5.0 * (i + 1), 0.0) for i in range(4)]
    ex = MissionExecutor(FollowerConfig())
    ex.load(items, to_enu)
    ev = ex.start(None, (0.0, 0.0))
    assert [e.seq for e in ev if e.kind == "current"] == [1]
    ev = ex.set_current(3, (1.0, 0.0))
    assert ex.current == 3 and [e.seq for e in ev if e.kind == "current"] == [3]
    assert not MissionExecutor().start(None, (0, 0))[0].text == ""  # no mission: a refusal
