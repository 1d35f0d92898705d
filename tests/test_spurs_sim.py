"""The simulated rover drives a reverse spur: DO_SET_REVERSE from plan_mission_items, a stop
at each cusp, backwards to the next waypoint with the yaw unchanged, then forwards again."""

from __future__ import annotations

import numpy as np
import pytest
from _plans import complete_plan

from link.sim.follower import FollowerConfig, MissionExecutor
from link.sim.vehicle import Car, CarLimits, CarState
from mission.geo import EnuFrame, Origin
from mission.mission_items import plan_mission_items

ORIGIN = Origin(45.0, 7.0, 0.0)
FRAME = EnuFrame(ORIGIN)


def _plan() -> dict:
    """East 0 -> 10 m, a spur on to 14 m and back to 10 m (reverse), then on east to 20 m."""
    legs = [(0.0, False), (5.0, False), (10.0, False), (14.0, True), (10.0, False), (20.0, False)]
    x = np.array([p for p, _ in legs])
    lat, lon, _ = FRAME.to_geodetic(x, np.zeros_like(x), np.zeros_like(x))
    return complete_plan(
        {
            "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon, "alt": ORIGIN.alt},
            "waypoints": [
                {
                    "seq": i,
                    "lat": float(lat[i]),
                    "lon": float(lon[i]),
                    "x": float(x[i]),
                    "y": 0.0,
                    "speed_mps": 0.4 if rev else 0.8,
                    "curved": False,
                    "reverse": rev,
                }
                for i, (_, rev) in enumerate(legs)
            ],
        }
    )


def _to_enu(lat: float, lon: float) -> tuple[float, float]:
    e, n, _ = FRAME.to_enu(lat, lon, 0.0)
    return float(e), float(n)


def test_rover_reverses_out_of_the_spur_without_turning():
    items = plan_mission_items(_plan(), ardupilot=True)
    ex = MissionExecutor(FollowerConfig())
    ex.load(items, _to_enu)
    car = Car(CarLimits(turning_radius_m=2.0), CarState(0.0, 0.0, 0.0))
    events = list(ex.start(None, (0.0, 0.0)))
    xs, speeds, yaws, reverse_at = [], [], [], []
    for _ in range(20_000):  # 400 s at 20 ms: bounded
        if ex.complete:
            break
        s = car.state
        v, k, ev = ex.update(s.pose(), s.speed)
        events += ev
        car.step(0.02, v, k, reverse_ok=True)
        xs.append(car.state.x)
        speeds.append(car.state.speed)
        yaws.append(car.state.yaw)
        reverse_at.append(ex.reverse)
    assert ex.complete
    xs, speeds, yaws = np.array(xs), np.array(speeds), np.array(yaws)
    reached = [e.seq for e in events if e.kind == "reached"]
    nav = [i for i, it in enumerate(items) if it.command == 16][1:]  # without home
    assert reached == nav  # every waypoint once, in order, the cusps included
    back = np.flatnonzero(speeds < 0)
    assert len(back)
    assert xs[: back[0]].max() == pytest.approx(14.0, abs=0.05)  # to the spur's end, stopped
    assert xs[back].min() == pytest.approx(10.0, abs=0.05)  # backwards to its start
    assert np.ptp(xs[back]) > 3.9
    assert speeds.min() >= -0.4 - 1e-9  # at the reverse (curved) speed
    assert np.abs(yaws).max() < 0.05  # facing east throughout: no turn, no U-turn
    assert xs[-1] == pytest.approx(20.0, abs=0.05)
    # it stopped at each cusp: the speed passes through zero where the direction flips
    flips = np.flatnonzero(np.diff(np.sign(speeds)) != 0)
    assert all(abs(speeds[i]) < 0.1 for i in flips)


def test_simulated_rover_drives_the_spur_mission_and_reports_its_course():
    from geodesy import TopocentricFrame
    from link.mavlink import mavutil
    from link.sim.clock import SimClock
    from link.sim.gnss import GnssConfig
    from link.sim.rover import Mode, Rover, RoverConfig

    mavlink = mavutil.mavlink
    frame = TopocentricFrame(ORIGIN.lat, ORIGIN.lon, ORIGIN.alt)
    rover = Rover(RoverConfig(gnss=GnssConfig(sigma_m=0.0)), frame, SimClock(1.0))
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)

    def wire(msg):
        return mavlink.MAVLink(None).parse_buffer(msg.pack(gcs))[0]

    items = plan_mission_items(_plan(), ardupilot=True)
    out = rover.handle(wire(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0)))
    for _ in range(4 * len(items)):
        reqs = [m for m in out if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        if not reqs:
            break
        out = rover.handle(wire(items[reqs[-1].seq].to_message(1, 1)))
    arm = mavlink.MAVLink_command_long_message(
        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    rover.handle(wire(arm))
    rover.handle(wire(mavlink.MAVLink_set_mode_message(1, 1, Mode.AUTO)))
    packer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    courses = []
    for _ in range(20_000):  # 400 s at 20 ms: bounded
        for m in rover.step(0.02):
            m.pack(packer)  # every message fits its wire fields (no negative ground speed)
            if m.get_type() == "GPS_RAW_INT" and m.cog != 65535:
                courses.append(m.cog)
        if rover.mission_done:
            break
    assert rover.mission_done
    nav = [i for i, it in enumerate(items) if it.command == 16][1:]
    assert rover.reached == nav
    assert rover.true_pose()[0] == pytest.approx(20.0, abs=0.05)
    assert {round(c / 100) % 360 for c in courses} >= {90, 270}  # east, and east reversing
