"""``mission run --resume`` takes over a vehicle the interrupted run left armed in HOLD only
once it is seen standing; one still moving, or armed in another mode, is refused as any armed
vehicle is (docs/run.md, "Interrupted missions"). CompanionLoop's take-over decision on a
scripted vehicle: the link only records, the clock is the test's."""

from __future__ import annotations

import pytest
from _plans import plan_document
from test_run_speed import RecordingLink

from link.mavlink import mavutil
from link.mavlink.connection import Target
from link.mavlink.modes import Role, custom_mode
from mission.errors import MissionError
from mission.run.loop import CompanionLoop

mavlink = mavutil.mavlink
ARDUPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA


def _plan():
    wps = [{"x": float(x), "y": 0.0, "speed_mps": 0.8, "curved": False} for x in range(0, 11)]
    return plan_document(
        {
            "origin": {"lat": 45.8, "lon": 15.96, "alt": 0.0},
            "robot": {"robot": {"tool_width_m": 0.6, "tool_length_m": 0.3}},
            "weeds": [{"id": "W0", "x": 5.0, "y": 0.0}],
            "unreachable": [],
            "waypoints": wps,
            "metrics": {"field_time_s": 15.0},
        }
    )


class ScriptedVehicle:
    """The vehicle as the loop's pump would see it: each pump advances the clock 10 ms and
    feeds one GNSS fix at ``speed_at(t)`` heading east; ``armed_until`` disarms it."""

    def __init__(self, loop: CompanionLoop, speed_at, mode: int, armed_until: float = 1e9):
        self.loop, self.speed_at, self.armed_until = loop, speed_at, armed_until
        self.t, self.x = 0.0, 0.0
        loop.vehicle.armed, loop.vehicle.mode = True, mode
        loop.now = self.now  # the Deadline reads the loop's clock: the test's
        loop._pump = self.pump
        for _ in range(20):  # the filter settles on the initial motion
            self.pump(0.01)

    def now(self) -> float:
        return self.t

    def pump(self, _timeout_s: float) -> None:
        self.t += 0.01
        v = self.speed_at(self.t)
        self.x += v * 0.01
        self.loop.estimator.update_fix(self.t, self.x, 0.0, 0.02, v)
        self.loop.estimator.update_heading(self.t, 0.0)
        if self.t >= self.armed_until:
            self.loop.vehicle.armed = False


def _loop() -> CompanionLoop:
    target = Target(1, 1, ARDUPILOT, mavlink.MAV_TYPE_GROUND_ROVER)
    loop = CompanionLoop(RecordingLink(), target, _plan(), "unused.mcap")
    loop.takeover = True
    return loop


HOLD = custom_mode(ARDUPILOT, Role.HOLD)
AUTO = custom_mode(ARDUPILOT, Role.MISSION)


def test_a_vehicle_standing_in_hold_is_taken_over_after_half_a_second_of_its_time():
    loop = _loop()
    vehicle = ScriptedVehicle(loop, lambda t: 0.0, HOLD)
    t0 = vehicle.t
    loop._take_over()
    assert vehicle.t - t0 == pytest.approx(0.5, abs=0.02)
    assert [e[2] for e in loop._opening_events] == ["mission"]
    assert "took over" in loop._opening_events[0][1]


def test_a_vehicle_armed_in_hold_but_moving_is_refused():
    loop = _loop()
    ScriptedVehicle(loop, lambda t: 0.6, HOLD)
    with pytest.raises(MissionError, match="HOLD.*and moving"):
        loop._take_over()
    assert loop._opening_events == []


def test_a_vehicle_that_stops_within_the_wait_is_still_refused_once_seen_moving():
    """Seen moving at any point of the half second: refused (a rover still braking in HOLD is
    not the standing rover an interrupted run leaves)."""
    loop = _loop()
    ScriptedVehicle(loop, lambda t: 0.4 if t < 0.3 else 0.0, HOLD)
    with pytest.raises(MissionError, match="moving"):
        loop._take_over()


def test_a_vehicle_armed_and_standing_in_auto_is_refused():
    loop = _loop()
    ScriptedVehicle(loop, lambda t: 0.0, AUTO)
    with pytest.raises(MissionError, match="not in HOLD"):
        loop._take_over()


def test_a_vehicle_disarmed_during_the_wait_is_an_ordinary_start():
    loop = _loop()
    vehicle = ScriptedVehicle(loop, lambda t: 0.0, HOLD, armed_until=0.4)
    loop._take_over()
    assert vehicle.t < 0.5
    assert loop._opening_events == []
